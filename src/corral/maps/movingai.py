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
from .files import read_text
from .grid import OccupancyGrid

__all__ = ["FREE_TERRAIN", "read_movingai"]

#: Characters of passable terrain; anything else is an obstacle.
FREE_TERRAIN = frozenset(".G")


def read_movingai(path: Path, *, resolution: float = 1.0, origin: ArrayLike = (0.0, 0.0),
                  key: str | None = None) -> OccupancyGrid:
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

    Returns
    -------
    OccupancyGrid

    Raises
    ------
    MapError
        Unreadable file, wrong header, missing or ragged rows, empty map.
    """
    src = str(path)
    text = read_text(path, "map file", key=key, encoding="ascii")
    lines = text.splitlines()
    header: dict[str, str] = {}
    n = 0
    while n < len(lines):
        line = lines[n].strip()
        n += 1
        if not line:
            continue
        if line == "map":
            break
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
            raise MapError(f"line {n}: not a Moving AI header line (expected `type octile`, "
                           f"`height H`, `width W`, then `map`), got {line[:40]!r}",
                           key=key, source=src)
        header[parts[0]] = parts[1]
    else:
        raise MapError("no `map` line: not a Moving AI map (header `type octile`, `height H`, "
                       "`width W`, `map`)", key=key, source=src)
    missing = [k for k in ("type", "height", "width") if k not in header]
    if missing:
        raise MapError(f"header lacks {', '.join(missing)}", key=key, source=src)
    if header["type"] != "octile":
        raise MapError(f"unsupported map type {header['type']!r} (only `octile`)",
                       key=key, source=src)
    try:
        H, W = int(header["height"]), int(header["width"])
    except ValueError:
        raise MapError(f"height and width must be integers, got {header['height']!r} and "
                       f"{header['width']!r}", key=key, source=src) from None
    if H <= 0 or W <= 0:
        raise MapError(f"empty map (height {H}, width {W})", key=key, source=src)
    rows = [ln.rstrip("\r\n") for ln in lines[n:]]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != H:
        raise MapError(f"header says height {H} but the file has {len(rows)} map rows",
                       key=key, source=src)
    for r, row in enumerate(rows):
        if len(row) != W:
            raise MapError(f"map row {r} (line {n + r + 1}) has {len(row)} characters, "
                           f"expected width {W}", key=key, source=src)
    chars = np.frombuffer("".join(rows).encode("ascii"), dtype=np.uint8).reshape(H, W)
    free = np.zeros((H, W), bool)
    for ch in FREE_TERRAIN:
        free |= chars == ord(ch)
    return OccupancyGrid.from_top_down(~free, resolution, origin, source=src)
