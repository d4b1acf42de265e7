"""Reading ``.npz`` archives from untrusted files in bounded memory.

A ``.npz`` file is a zip archive of ``.npy`` members. A hostile one can declare members far
larger than the file (a decompression bomb: 1.5 MB that inflate to 1.5 GB), or a ``.npy``
header whose shape asks for more memory than the machine has. :func:`read_npz` decides from
the zip directory and from each member's few header bytes, BEFORE any member is decompressed:

- the file's own size, and the total uncompressed size of the members, are at most
  :attr:`Limits.max_archive_bytes <corral.limits.Limits.max_archive_bytes>`;
- the archive's compression ratio (total uncompressed / total compressed) is at most
  :attr:`~corral.limits.Limits.max_compression_ratio`. It is the archive's ratio, not a
  member's: a sorted index column of a genuine file (``cell_slice``) compresses 90x on a
  1,400-cell map already, and more on larger ones, while the whole archive stays at 3-40x
  (measured on the examples); a bomb is near zlib's 1000x;
- only the expected member names, each once; no object (pickled) dtype;
- each member's shape times its item size equals the member's declared size (so the
  declared sizes, already bounded, bound the arrays), and an optional ``check`` callback
  sees every member's shape and dtype first (the callers check the shapes against each
  other and against the file's own counts).

Only then are the members read, each into an array of exactly its declared size (a member
whose data is longer than declared is cut there; one whose CRC fails is refused).

:func:`nesting_depth` measures a parsed JSON document without recursion (so a document
nested deeper than :attr:`~corral.limits.Limits.max_nesting` is refused, not a stack overflow).

This module needs NumPy and the standard library only (:mod:`corral.policy` uses it).
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import CorralError
from .limits import DEFAULT_LIMITS, Limits

__all__ = ["Member", "inspect_npz", "read_npz", "check_shapes", "nesting_depth"]


@dataclass(frozen=True)
class Member:
    """One ``.npy`` member of an archive, as its header declares it.

    Attributes
    ----------
    name : str
        Without the ``.npy`` suffix.
    shape : tuple of int
    dtype : numpy.dtype
    nbytes : int
        Bytes of the array's data (shape × item size).
    """

    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    nbytes: int


def _fail(error: type[CorralError], path: Path, why: str) -> CorralError:
    return error(f"{path}: {why}")


def _read_header(f, error: type[CorralError], path: Path, name: str) -> tuple:
    """(shape, fortran_order, dtype, header bytes) of a ``.npy`` stream."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(f)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, TypeError, SyntaxError, EOFError, OSError, zlib.error,
            zipfile.BadZipFile) as exc:
        raise _fail(error, path, f"member {name!r} has no readable .npy header ({exc})") from None
    return shape, fortran, dtype, f.tell()


def inspect_npz(path: str | os.PathLike, *, names: Collection[str],
                error: type[CorralError], limits: Limits = DEFAULT_LIMITS,
                required: Collection[str] = ()) -> dict[str, Member]:
    """The members of the archive at ``path``, checked as the module describes; nothing is
    decompressed but each member's header.

    Parameters
    ----------
    path : path-like
    names : collection of str
        The member names allowed (without ``.npy``).
    error : CorralError subclass
        Raised, with a message naming ``path``, for anything refused.
    limits : Limits
    required : collection of str
        Names that must be present.

    Returns
    -------
    dict of str to Member
    """
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise _fail(error, path, "no such file") from None
    except OSError as exc:
        raise _fail(error, path, f"cannot read it ({exc.strerror})") from None
    if path.is_dir():
        raise _fail(error, path, "is a folder, not a file")
    if size > limits.max_archive_bytes:
        raise _fail(error, path, f"the file has {size} bytes, more than the limit "
                                 f"max_archive_bytes = {limits.max_archive_bytes}")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
        raise _fail(error, path, f"not an .npz archive ({exc})") from None
    with zf:
        infos = zf.infolist()
        allowed = set(names)
        seen: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            stem = info.filename[:-4] if info.filename.endswith(".npy") else None
            if stem is None or stem not in allowed:
                raise _fail(error, path, f"unexpected archive member {info.filename!r}")
            if stem in seen:
                raise _fail(error, path, f"archive member {info.filename!r} appears twice")
            seen[stem] = info
        missing = [n for n in required if n not in seen]
        if missing:
            raise _fail(error, path, f"missing archive members {', '.join(missing)}")
        total = sum(i.file_size for i in infos)
        packed = sum(i.compress_size for i in infos)
        if total > limits.max_archive_bytes:
            raise _fail(error, path, f"its members inflate to {total} bytes, more than the "
                                     f"limit max_archive_bytes = {limits.max_archive_bytes}")
        if total > limits.max_compression_ratio * max(packed, 1):
            raise _fail(error, path, f"its members inflate {total / max(packed, 1):.0f}x "
                                     f"({packed} to {total} bytes), more than the limit "
                                     f"max_compression_ratio = {limits.max_compression_ratio:g}"
                                     " (a decompression bomb?)")
        out: dict[str, Member] = {}
        for stem, info in seen.items():
            try:
                with zf.open(info) as f:
                    shape, fortran, dtype, hlen = _read_header(f, error, path, stem)
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
                raise _fail(error, path, f"member {stem!r} is damaged ({exc})") from None
            if dtype.hasobject:
                raise _fail(error, path, f"member {stem!r} holds Python objects (refused)")
            if fortran:
                raise _fail(error, path, f"member {stem!r} is in Fortran order (refused)")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes != info.file_size - hlen:
                raise _fail(error, path, f"member {stem!r} declares shape {shape} of "
                                         f"{dtype} ({nbytes} bytes) but holds "
                                         f"{info.file_size - hlen} bytes")
            out[stem] = Member(stem, tuple(int(s) for s in shape), dtype, nbytes)
    return out


def read_npz(path: str | os.PathLike, *, names: Collection[str], error: type[CorralError],
             limits: Limits = DEFAULT_LIMITS, required: Collection[str] = (),
             check: Callable[[dict[str, Member]], None] | None = None) -> dict[str, NDArray]:
    """The arrays of the archive at ``path``, read only after :func:`inspect_npz` and
    ``check(members)`` (which raises to refuse) accept it.

    Returns
    -------
    dict of str to ndarray
        Writable arrays in the file's dtypes.
    """
    path = Path(path)
    members = inspect_npz(path, names=names, error=error, limits=limits, required=required)
    if check is not None:
        check(members)
    out: dict[str, NDArray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for stem, m in members.items():
                with zf.open(f"{stem}.npy") as f:
                    a = np.lib.format.read_array(f, allow_pickle=False)
                if a.shape != m.shape or a.dtype != m.dtype:  # the file changed under us
                    raise ValueError(f"member {stem!r} changed while being read")
                out[stem] = a
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError) as exc:
        raise _fail(error, path, f"damaged archive ({exc})") from None
    return out


def check_shapes(members: Mapping[str, Member], layout: Mapping[str, tuple[str | int, ...]],
                 fail: Callable[[str], Exception], *, numeric: bool = False) -> dict[str, int]:
    """Check the members' declared shapes against a symbolic layout, before decompressing.

    ``layout`` maps a member's name to its shape, each entry an ``int`` (that size) or a symbol
    (``"n"``, or ``"n+1"`` for one more than ``n``): every symbol must have one size across all
    members, so no array is larger than the file's other arrays say. Members absent from
    ``members`` are skipped (the caller reports missing names).

    Parameters
    ----------
    fail : callable
        Makes the exception to raise from a message (the caller's error type).
    numeric : bool
        Also require integer or float dtypes.

    Returns
    -------
    dict
        The size of every symbol.
    """
    sizes: dict[str, int] = {}
    for name, want in layout.items():
        m = members.get(name)
        if m is None:
            continue
        if len(m.shape) != len(want):
            raise fail(f"array {name!r} has shape {m.shape}, expected {want}")
        if numeric and m.dtype.kind not in "iuf":
            raise fail(f"array {name!r} has dtype {m.dtype}, expected numbers")
        for got, sym in zip(m.shape, want, strict=True):
            if isinstance(sym, int):
                if got != sym:
                    raise fail(f"array {name!r} has shape {m.shape}, expected {want}")
                continue
            key, extra = (sym[:-2], 1) if sym.endswith("+1") else (sym, 0)
            n = got - extra
            if n < 0 or sizes.setdefault(key, n) != n:
                raise fail(f"array {name!r} has shape {m.shape}: its {key!r} size disagrees "
                           f"with the other arrays' ({sizes.get(key)})")
    return sizes


def nesting_depth(doc: object, limit: int) -> int:
    """Depth of nested lists and dicts in a parsed JSON value (a scalar: 0, ``[1]``: 1),
    counted without recursion; stops early and returns ``limit + 1`` once deeper than
    ``limit``."""
    depth = 0
    level = [doc]
    while level:
        nxt: list = []
        for x in level:
            if isinstance(x, dict):
                nxt.extend(v for v in x.values() if isinstance(v, list | dict))
            elif isinstance(x, list):
                nxt.extend(v for v in x if isinstance(v, list | dict))
        if not nxt and not any(isinstance(x, list | dict) for x in level):
            break
        depth += 1
        if depth > limit:
            return limit + 1
        level = nxt
    return depth
