"""Writing files so that readers never see half of one: the one atomic write of corral.

A leaf (standard library only): :mod:`corral.policy` (which a robot runs with NumPy only), the
C-space store, the viewer, the check figure and the CLI's output folders all write through it.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_file", "umask", "open_to_umask"]


def umask() -> int:
    """The process's file-mode creation mask (read without changing it for long)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def open_to_umask(path: str | os.PathLike[str], *, directory: bool) -> None:
    """Give ``path`` the mode a plain ``open``/``mkdir`` would have given it (``0o666`` or
    ``0o777`` less the umask): ``tempfile.mkdtemp`` makes 0700 folders, which would otherwise
    become the user's output folder as they are."""
    os.chmod(path, (0o777 if directory else 0o666) & ~umask())


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Write ``path`` through a binary file object, atomically.

    The data goes to a fresh hidden file next to ``path`` (opened with ``O_EXCL`` and mode
    ``0o666``, so the umask applies as for a plain ``open``), which replaces ``path`` by one
    ``os.replace`` when the block ends without an exception, after the data reached the disk
    (``fsync``: a manifest written after its files must not survive them in a crash). On any
    exception (an ``OSError`` such as a full disk, an interruption) the temporary file is
    removed and ``path`` is left as it was; the exception propagates for the caller to type.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    tmp = parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
