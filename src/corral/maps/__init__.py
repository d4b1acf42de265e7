"""Maps users already have: occupancy grids and polygon files as workspace sources.

Scenario keys (table ``[workspace]``, see ``docs/maps.md``):

- ``map = "office.yaml"``: a ROS ``map_server`` map (YAML + PGM/PNG image);
- ``map = "room.map"``: a Moving AI benchmark map, with optional ``resolution`` (m per cell,
  default 1) and ``origin`` (``[x, y]`` or ``[x, y, yaw_rad]`` of the lower-left corner, default
  ``[0, 0]``);
- ``obstacles_file = "obstacles.geojson"`` or ``.wkt``: obstacle polygons (holes allowed).

Relative file names resolve against the scenario file's folder. For a grid map the boundary is
the map's outer rectangle and the obstacles are the blocked cells (occupied *and unknown*),
merged into few axis-aligned rectangles that cover them exactly (:func:`grid_rectangles`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import MapError
from ..geometry.hpoly import readonly
from ..tolerance import DEFAULT_TOL, Tolerance
from .grid import OccupancyGrid, cell_rectangles, grid_rectangles, rectangle_polygons
from .movingai import read_movingai
from .polyfile import read_polygon_file
from .ros import read_ros_map

__all__ = [
    "OccupancyGrid",
    "grid_rectangles",
    "cell_rectangles",
    "rectangle_polygons",
    "read_movingai",
    "read_ros_map",
    "read_polygon_file",
    "read_grid",
    "load_map_workspace",
    "load_obstacles_file",
    "MAP_SUFFIXES",
]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: File suffixes accepted by ``map = ...`` and the reader of each.
MAP_SUFFIXES = {".yaml": "ros", ".yml": "ros", ".map": "movingai"}


def _coerce_number(v: Any, key: str, src: str, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise MapError(f"expected a finite number, got {v!r}", key=key, source=src)
    if positive and not v > 0:
        raise MapError(f"must be > 0, got {v!r}", key=key, source=src)
    return float(v)


def read_grid(path: Path, *, resolution: Any = None, origin: Any = None,
              key_prefix: str = "workspace.") -> OccupancyGrid:
    """Read an occupancy grid, choosing the reader by the file suffix.

    Parameters
    ----------
    path : Path
        ``.yaml``/``.yml`` (ROS map_server) or ``.map`` (Moving AI).
    resolution : float, optional
        Moving AI only: cell side, m (default 1).
    origin : sequence of float, optional
        Moving AI only: ``[x, y]`` or ``[x, y, yaw]`` of the lower-left corner (m, rad).
    key_prefix : str
        Prefix of the scenario keys named in errors.

    Raises
    ------
    MapError
    """
    key = f"{key_prefix}map"
    src = str(path)
    kind = MAP_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise MapError(f"unknown map file type {path.suffix or '(none)'!r}; expected "
                       f"{', '.join(MAP_SUFFIXES)} (ROS map_server YAML or Moving AI .map)",
                       key=key, source=src)
    if kind == "ros":
        for extra in ("resolution", "origin"):
            if (resolution if extra == "resolution" else origin) is not None:
                raise MapError(f"`{extra}` of a ROS map comes from its YAML file; remove it from "
                               "the scenario", key=f"{key_prefix}{extra}", source=src)
        return read_ros_map(path, key=key)
    res = 1.0 if resolution is None else _coerce_number(
        resolution, f"{key_prefix}resolution", src, positive=True)
    if origin is None:
        o = [0.0, 0.0]
    else:
        if not isinstance(origin, list | tuple) or len(origin) not in (2, 3):
            raise MapError(f"expected [x, y] or [x, y, yaw_rad], got {origin!r}",
                           key=f"{key_prefix}origin", source=src)
        o = [_coerce_number(v, f"{key_prefix}origin", src) for v in origin]
    return read_movingai(path, resolution=res, origin=o, key=key)


def load_map_workspace(
    table: Mapping[str, Any],
    base_dir: Path,
    *,
    key_prefix: str = "workspace.",
    tol: Tolerance = DEFAULT_TOL,
) -> tuple[FloatArray, list[FloatArray], list[tuple[FloatArray, ...]]]:
    """Workspace geometry from the occupancy grid named by ``table["map"]``.

    Parameters
    ----------
    table : mapping
        The scenario's ``[workspace]`` table: ``map`` (path, relative to ``base_dir``), and for
        Moving AI maps optional ``resolution`` (m) and ``origin`` (m, m[, rad]).
    base_dir : Path
        Folder of the scenario file.
    key_prefix : str
        Prefix of the keys named in errors (``"workspace."``).
    tol : Tolerance
        Unused by grids (their rectangles are exact); accepted for a uniform interface.

    Returns
    -------
    boundary : (4, 2) ndarray
        The map's outer rectangle, counter-clockwise, world frame, m.
    obstacles : list of (4, 2) ndarray
        Rectangles covering exactly the blocked (occupied or unknown) cells.
    holes : list of tuple
        Empty tuples, one per obstacle.

    Raises
    ------
    MapError
        Unknown extension, unreadable or invalid files, a map without free cells.
    """
    del tol
    name = table["map"]
    if not isinstance(name, str) or not name:
        raise MapError(f"expected a file name, got {name!r}", key=f"{key_prefix}map")
    path = Path(name)
    if not path.is_absolute():
        path = Path(base_dir) / path
    grid = read_grid(path, resolution=table.get("resolution"), origin=table.get("origin"),
                     key_prefix=key_prefix)
    if grid.blocked.all():
        raise MapError("every cell of the map is blocked (occupied or unknown): no free space",
                       key=f"{key_prefix}map", source=str(path))
    rects = grid_rectangles(grid.blocked)
    obstacles = rectangle_polygons(grid, rects)
    rows, cols = grid.shape
    log.info("map %s: %d x %d cells at %g m, %d blocked cells -> %d rectangles", path, cols, rows,
             grid.resolution, int(grid.blocked.sum()), len(rects))
    return readonly(grid.boundary()), obstacles, [() for _ in obstacles]


def load_obstacles_file(
    path: Path, *, key: str, tol: Tolerance = DEFAULT_TOL
) -> tuple[list[FloatArray], list[tuple[FloatArray, ...]]]:
    """Obstacle polygons (with holes) from a GeoJSON or WKT file.

    Parameters
    ----------
    path : Path
        Already resolved against the scenario's folder.
    key : str
        Scenario key named in errors (``"workspace.obstacles_file"``).
    tol : Tolerance

    Returns
    -------
    exteriors : list of (k, 2) ndarray
        Counter-clockwise outer rings, m.
    holes : list of tuple of (k, 2) ndarray
        Holes of each polygon.

    Raises
    ------
    MapError
    """
    ext, holes = read_polygon_file(Path(path), key=key, tol=tol)
    log.info("obstacles file %s: %d polygons, %d holes", path, len(ext),
             sum(len(h) for h in holes))
    return ext, holes
