"""Reading map and obstacle files: one place that turns I/O failures into :class:`MapError`."""

from __future__ import annotations

from pathlib import Path

from ..errors import MapError

__all__ = ["read_text"]


def read_text(path: Path, what: str, *, key: str | None = None, encoding: str = "utf-8") -> str:
    """The text of ``path``, or a :class:`MapError` naming the file and the scenario key.

    Parameters
    ----------
    path : Path
    what : str
        What the file is, for the message (``"map file"``, ``"polygon file"``).
    key : str, optional
        The scenario key that named the file.
    encoding : str
        Decoding is strict: undecodable bytes are an error.
    """
    try:
        return path.read_text(encoding=encoding, errors="strict")
    except FileNotFoundError:
        raise MapError(f"{what} not found", key=key, source=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot read the {what}: {exc}", key=key, source=str(path)) from None
