"""Reading map and obstacle files: one place that turns I/O failures into :class:`MapError`.

Every map input is size-checked here *before* it is read (``Limits.max_input_bytes``), decoded
strictly (undecodable bytes are a :class:`MapError` naming the byte offset), and every value
that an error message shows goes through :func:`short_repr`, so that neither a huge file nor a
huge parsed value can make an error message (or the time to format it) large.
"""

from __future__ import annotations

import os
import reprlib
import stat
from pathlib import Path
from typing import Any

from ..errors import MapError
from ..limits import DEFAULT_LIMITS, Limits

__all__ = ["read_text", "read_bytes", "check_file_size", "short_repr", "MiB"]

#: Bytes per MiB (for messages).
MiB = 2**20

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


def short_repr(value: Any) -> str:
    """A repr of ``value`` of at most a few hundred characters, whatever its size or depth.

    Error messages show offending values through this, never through ``repr``: formatting a
    shared-reference structure (YAML aliases) or a 16-million-entry list in full would take
    gigabytes.
    """
    try:
        return _REPR.repr(value)
    except Exception:  # a user object whose __repr__ fails
        return f"<{type(value).__name__}>"


def _size_text(n: int) -> str:
    return f"{n / MiB:.1f} MiB" if n >= MiB else f"{n} bytes"


def check_file_size(path: Path, what: str, *, key: str | None = None,
                    limit: int, limit_name: str = "max_input_bytes",
                    source: str | None = None) -> int:
    """The size of ``path`` in bytes, or a :class:`MapError` if it exceeds ``limit``.

    Parameters
    ----------
    path : Path
    what : str
        What the file is, for the message.
    key : str, optional
        The scenario key that named the file.
    limit : int
        Largest allowed size, bytes.
    limit_name : str
        The :class:`~corral.limits.Limits` field named in the message.
    source : str, optional
        The file named as the error's source (default ``path``).
    """
    src = str(path) if source is None else source
    try:
        st = os.stat(path)
        size = st.st_size
    except FileNotFoundError:
        raise MapError(f"{what} not found", key=key, source=src) from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        raise MapError(f"cannot read the {what}: {getattr(exc, 'strerror', None) or exc}",
                       key=key, source=src) from None
    if not stat.S_ISREG(st.st_mode):
        # a FIFO would block the read, /dev/zero would fill the limit with zeros
        raise MapError(f"the {what} is not a regular file", key=key, source=src)
    if size > limit:
        raise MapError(f"the {what} is {_size_text(size)}, more than Limits.{limit_name} = "
                       f"{_size_text(limit)}", key=key, source=src)
    return size


def read_bytes(path: Path, what: str, *, key: str | None = None, limit: int,
               limit_name: str = "max_input_bytes") -> bytes:
    """The bytes of ``path``, checked against ``limit`` before and while reading.

    Raises
    ------
    MapError
        Missing or unreadable file, or larger than ``limit`` bytes (a file that grows while
        it is read is cut off at ``limit + 1`` bytes and refused).
    """
    check_file_size(path, what, key=key, limit=limit, limit_name=limit_name)
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise MapError(f"{what} not found", key=key, source=str(path)) from None
    except OSError as exc:
        raise MapError(f"cannot read the {what}: {exc.strerror or exc}", key=key,
                       source=str(path)) from None
    if len(data) > limit:
        raise MapError(f"the {what} is more than Limits.{limit_name} = {_size_text(limit)}",
                       key=key, source=str(path))
    return data


def read_text(path: Path, what: str, *, key: str | None = None, encoding: str = "utf-8",
              limits: Limits = DEFAULT_LIMITS, max_bytes: int | None = None,
              limit_name: str = "max_input_bytes") -> str:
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
    limits : Limits
        ``max_input_bytes`` bounds the file size, checked before reading.
    max_bytes : int, optional
        A smaller size bound for this kind of file (named ``limit_name`` in the message).
    limit_name : str
        The :class:`~corral.limits.Limits` field behind ``max_bytes``.
    """
    if max_bytes is None:
        max_bytes, limit_name = limits.max_input_bytes, "max_input_bytes"
    else:
        max_bytes = min(max_bytes, limits.max_input_bytes)
    data = read_bytes(path, what, key=key, limit=max_bytes, limit_name=limit_name)
    try:
        return data.decode(encoding, errors="strict")
    except UnicodeDecodeError as exc:
        bad = data[exc.start: exc.start + 4]
        raise MapError(f"the {what} is not valid {encoding.upper()} text: byte {exc.start} "
                       f"({bad!r}...): {exc.reason}", key=key, source=str(path)) from None
