"""Moving AI benchmark maps (``.map``, octile text format).

Format (N. Sturtevant, "Benchmarks for Grid-Based Pathfinding", IEEE TCIAIG 2012)::

    type octile
    height H
    width W
    map
    <H rows of W characters>

``.`` and ``G`` are free; every other terrain (``@ O T S W`` ...) is blocked. Row 0 of the file
is the **top** of the map: with corral's y axis pointing up, file row ``r`` covers
``y in [(H-1-r)·res, (H-r)·res]`` above the origin, and column ``c`` covers
``x in [c·res, (c+1)·res]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import MapError
from ..limits import DEFAULT_LIMITS, Limits
from .files import read_bytes
from .grid import OccupancyGrid

__all__ = ["FREE_TERRAIN", "read_movingai"]

#: Characters of passable terrain; anything else is an obstacle.
FREE_TERRAIN = frozenset(".G")

#: Header lines read before ``map`` (``type``, ``height``, ``width`` and blank lines): a format
#: property, which also keeps a file of millions of blank lines from being scanned line by line.
_MAX_HEADER_LINES = 16


def read_movingai(path: Path, *, resolution: float = 1.0, origin: ArrayLike = (0.0, 0.0),
                  key: str | None = None, limits: Limits = DEFAULT_LIMITS) -> OccupancyGrid:
    """Read a Moving AI ``.map`` file.

    Parameters
    ----------
    path : Path
    resolution : float
        Cell side, m.
    origin : (2,) or (3,) array_like
        World position (m) of the map's lower-left corner, optionally with a yaw (rad).
    key : str, optional
        Scenario key named in errors.
    limits : Limits
        ``max_input_bytes`` bounds the file (checked before reading), ``max_map_pixels`` the
        header's ``height`` × ``width`` (checked before the rows are read).

    Returns
    -------
    OccupancyGrid

    Raises
    ------
    MapError
        Unreadable or too large file, wrong header, missing or ragged rows, empty map,
        non-ASCII bytes.
    """
    src = str(path)
    data = read_bytes(path, "map file", key=key, limit=limits.max_input_bytes)
    header: dict[str, str] = {}
    pos = 0
    n = 0
    while True:
        if pos >= len(data) or n >= _MAX_HEADER_LINES:
            within = f" in the first {n} lines" if n >= _MAX_HEADER_LINES else ""
            raise MapError(f"no `map` line{within}: not a Moving AI map (header `type octile`, "
                           "`height H`, `width W`, `map`)", key=key, source=src)
        nl = data.find(b"\n", pos, pos + 256)
        raw = data[pos: (nl if nl >= 0 else min(len(data), pos + 256))]
        pos = nl + 1 if nl >= 0 else len(data)
        n += 1
        try:
            line = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise MapError(f"line {n}: not ASCII text: not a Moving AI map", key=key,
                           source=src) from None
        if not line:
            continue
        if line == "map":
            break
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width") or nl < 0:
            raise MapError(f"line {n}: not a Moving AI header line (expected `type octile`, "
                           f"`height H`, `width W`, then `map`), got {line[:40]!r}",
                           key=key, source=src)
        header[parts[0]] = parts[1]
    missing = [k for k in ("type", "height", "width") if k not in header]
    if missing:
        raise MapError(f"header lacks {', '.join(missing)}", key=key, source=src)
    if header["type"] != "octile":
        raise MapError(f"unsupported map type {header['type'][:40]!r} (only `octile`)",
                       key=key, source=src)
    try:
        H, W = int(header["height"]), int(header["width"])
    except ValueError:
        raise MapError(f"height and width must be integers, got {header['height'][:40]!r} "
                       f"and {header['width'][:40]!r}", key=key, source=src) from None
    if H <= 0 or W <= 0:
        raise MapError(f"empty map (height {H}, width {W})", key=key, source=src)
    if H * W > limits.max_map_pixels:
        raise MapError(f"header says {H} x {W} = {H * W:,} cells, more than "
                       f"Limits.max_map_pixels = {limits.max_map_pixels:,}", key=key,
                       source=src)
    chars = _rows(data, pos, H, W, src, key)
    free = np.zeros((H, W), bool)
    for ch in FREE_TERRAIN:
        free |= chars == ord(ch)
    del chars
    np.logical_not(free, out=free)
    return OccupancyGrid.from_top_down(free, resolution, origin, source=src)


_NL = ord("\n")
#: Byte values that ``str.strip`` removes (ASCII whitespace), as a lookup table.
_WS = np.zeros(256, bool)
_WS[list(b" \t\n\r\v\f\x1c\x1d\x1e\x1f")] = True


def _rstrip_len(body: np.ndarray) -> int:
    """Length of ``body`` without its trailing whitespace (scanned in 1 MiB chunks from the
    end, so trailing padding of any size costs no more than one byte of memory a byte)."""
    end = body.size
    while end > 0:
        lo = max(0, end - (1 << 20))
        nonws = np.flatnonzero(~_WS[body[lo:end]])
        if nonws.size:
            return lo + int(nonws[-1]) + 1
        end = lo
    return 0


def _rows(data: bytes, pos: int, H: int, W: int, src: str, key: str | None) -> np.ndarray:
    """The ``(H, W)`` terrain bytes of the map rows that start at byte ``pos`` of ``data``.

    Rows end in ``\\n`` (a ``\\r`` before it is dropped); whitespace-only lines at the end
    are ignored. Checked without splitting the text into Python strings: a map of 64 million
    cells takes about two bytes of memory per cell here.
    """
    line0 = data[:pos].count(b"\n")  # header lines
    if b"\r" in data[pos:]:
        data = data[:pos] + data[pos:].replace(b"\r\n", b"\n")
    body = np.frombuffer(data, dtype=np.uint8, offset=pos)
    if body.size and int(body.max()) >= 128:
        at = pos + int(np.argmax(body >= 128))
        raise MapError(f"byte {at} is not ASCII ({data[at:at + 1]!r}): not a Moving AI map",
                       key=key, source=src)
    # drop whitespace-only lines at the end: cut after the row holding the last non-blank byte
    last = _rstrip_len(body)
    nl = data.find(b"\n", pos + last)
    body = body[: (nl - pos) if nl >= 0 else body.size]
    nrows = int(np.count_nonzero(body == _NL)) + (1 if body.size else 0)
    if nrows != H:
        raise MapError(f"header says height {H} but the file has {nrows} map rows",
                       key=key, source=src)
    L = W + 1
    # rows 0 .. m-1 as an (m, W + 1) view (row bytes, then its newline): no copy
    m = min(H - 1, body.size // L)
    view = np.lib.stride_tricks.as_strided(body, shape=(m, L), strides=(L, 1), writeable=False)
    ok = (view[:, W] == _NL) & ~(view[:, :W] == _NL).any(axis=1)
    if m == H - 1 and ok.all() and body.size == H * L - 1:
        out = np.empty((H, W), np.uint8)
        out[: H - 1] = view[:, :W]
        out[H - 1] = body[(H - 1) * L:]
        return out
    # some row has the wrong length: the first one is the first row not ok (or row m)
    r = int(np.argmin(ok)) if not ok.all() else m
    s0 = r * L
    e0 = data.find(b"\n", pos + s0, pos + body.size)
    length = (e0 - pos if e0 >= 0 else body.size) - s0
    raise MapError(f"map row {r} (line {line0 + r + 1}) has {length} characters, "
                   f"expected width {W}", key=key, source=src)
