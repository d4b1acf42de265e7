"""Maps users already have: occupancy grids and polygon files as workspace sources.

Scenario keys (table ``[workspace]``, see ``docs/maps.md``):

- ``map = "office.yaml"``: a ROS ``map_server`` map (YAML + PGM/PNG image);
- ``map = "room.map"``: a Moving AI benchmark map, with optional ``resolution`` (m per cell,
  default 1) and ``origin`` (``[x, y]`` or ``[x, y, yaw_rad]`` of the lower-left corner, default
  ``[0, 0]``);
- ``obstacles_file = "obstacles.geojson"`` or ``.wkt``: obstacle polygons (holes allowed).

From Python, ``map`` may also be an occupancy grid in memory shaped like ROS
``nav_msgs/OccupancyGrid`` (a mapping or an object with ``info`` and ``data``;
:func:`grid_from_occupancy_msg`).

Relative file names resolve against the scenario file's folder. For a grid map the boundary is
the map's outer rectangle and the obstacles are the blocked cells (occupied *and unknown*),
merged into few axis-aligned rectangles that cover them exactly (:func:`grid_rectangles`).

Every reader bounds its work by a :class:`~corral.limits.Limits` (``limits=``): file sizes
before reading, image and grid sizes from headers before any cell is read, nesting, counts of
values, polygons and vertices before parsing or validating. A grid of more than
``max_grid_cells`` cells is coarsened conservatively (:func:`coarsen_grid`) with a warning.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import MapError
from ..geometry.hpoly import readonly
from ..limits import DEFAULT_LIMITS, Limits
from ..tolerance import DEFAULT_TOL, Tolerance
from .files import short_repr
from .grid import (
    OccupancyGrid,
    cell_rectangles,
    coarsen_factor,
    coarsen_grid,
    grid_rectangles,
    min_rectangles,
    rectangle_polygons,
)
from .movingai import read_movingai
from .msg import grid_from_occupancy_msg, is_occupancy_msg
from .polyfile import read_polygon_file
from .ros import read_ros_map

__all__ = [
    "OccupancyGrid",
    "grid_rectangles",
    "cell_rectangles",
    "min_rectangles",
    "coarsen_factor",
    "coarsen_grid",
    "rectangle_polygons",
    "read_movingai",
    "read_ros_map",
    "read_polygon_file",
    "read_grid",
    "grid_from_occupancy_msg",
    "workspace_grid",
    "load_map_workspace",
    "load_obstacles_file",
    "MAP_SUFFIXES",
]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: File suffixes accepted by ``map = ...`` and the reader of each.
MAP_SUFFIXES = {".yaml": "ros", ".yml": "ros", ".map": "movingai"}


def _coerce_number(v: Any, key: str, src: str, *, positive: bool = False) -> float:
    ok = not isinstance(v, bool) and isinstance(v, int | float)
    if ok:
        try:
            ok = math.isfinite(float(v))
        except OverflowError:
            ok = False
    if not ok:
        raise MapError(f"expected a finite number, got {short_repr(v)}", key=key, source=src)
    if positive and not v > 0:
        raise MapError(f"must be > 0, got {v!r}", key=key, source=src)
    return float(v)


def read_grid(path: Path, *, resolution: Any = None, origin: Any = None,
              key_prefix: str = "workspace.", limits: Limits = DEFAULT_LIMITS
              ) -> OccupancyGrid:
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
    limits : Limits
        Bounds on the file sizes and on the pixels (``max_map_pixels``) the file may hold.

    Returns
    -------
    OccupancyGrid
        At the file's own resolution (not coarsened: :func:`workspace_grid` does that).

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
        return read_ros_map(path, key=key, limits=limits)
    res = 1.0 if resolution is None else _coerce_number(
        resolution, f"{key_prefix}resolution", src, positive=True)
    if origin is None:
        o = [0.0, 0.0]
    else:
        if not isinstance(origin, list | tuple) or len(origin) not in (2, 3):
            raise MapError(f"expected [x, y] or [x, y, yaw_rad], got {short_repr(origin)}",
                           key=f"{key_prefix}origin", source=src)
        o = [_coerce_number(v, f"{key_prefix}origin", src) for v in origin]
    return read_movingai(path, resolution=res, origin=o, key=key, limits=limits)


def workspace_grid(grid: OccupancyGrid, *, key: str, limits: Limits = DEFAULT_LIMITS
                   ) -> OccupancyGrid:
    """``grid``, coarsened conservatively if it has more than ``limits.max_grid_cells`` cells.

    The factor is the smallest integer ``k`` that brings the grid within the limit; a coarse
    cell is blocked when any of its ``k × k`` fine cells is (:func:`coarsen_grid`), so every
    plan on the coarse grid is collision-free on the fine one. Logged as a warning.
    """
    rows, cols = grid.shape
    if rows * cols <= limits.max_grid_cells:
        return grid
    k = coarsen_factor(grid.shape, limits.max_grid_cells)
    coarse = coarsen_grid(grid, k)
    log.warning("%s [%s]: %d x %d cells at %g m is more than Limits.max_grid_cells = %d; "
                "coarsened conservatively by %d to %d x %d cells at %g m (a coarse cell is "
                "blocked if any of its cells is blocked or unknown)", grid.source, key, cols,
                rows, grid.resolution, limits.max_grid_cells, k, coarse.shape[1],
                coarse.shape[0], coarse.resolution)
    return coarse


def load_map_workspace(
    table: Mapping[str, Any],
    base_dir: Path,
    *,
    key_prefix: str = "workspace.",
    tol: Tolerance = DEFAULT_TOL,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[FloatArray, list[FloatArray], list[tuple[FloatArray, ...]]]:
    """Workspace geometry from the occupancy grid named by ``table["map"]``.

    Parameters
    ----------
    table : mapping
        The scenario's ``[workspace]`` table: ``map`` (path, relative to ``base_dir``), and for
        Moving AI maps optional ``resolution`` (m) and ``origin`` (m, m[, rad]). ``map`` may
        instead be a ``nav_msgs/OccupancyGrid``-shaped message in memory (a mapping or an
        object with ``info`` and ``data``, :func:`grid_from_occupancy_msg`).
    base_dir : Path
        Folder of the scenario file.
    key_prefix : str
        Prefix of the keys named in errors (``"workspace."``).
    tol : Tolerance
        ``tol.angle`` bounds the tilt of a message's origin quaternion; grids' rectangles are
        exact.
    limits : Limits
        ``max_input_bytes``, ``max_yaml_bytes``, ``max_map_pixels``, ``max_nesting`` bound the
        reading; a grid of more than ``max_grid_cells`` cells is coarsened conservatively
        (:func:`workspace_grid`); more than ``max_obstacles`` rectangles is an error (refused
        from a lower bound before the rectangles are made when it can be).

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
        Unknown extension, unreadable, too large or invalid files or messages, a map without
        free cells, more rectangles than ``limits.max_obstacles``.
    """
    key = f"{key_prefix}map"
    name = table["map"]
    if isinstance(name, str | os.PathLike) and not isinstance(name, bytes):
        if not str(name):
            raise MapError("expected a file name, got ''", key=key)
        path = Path(name)
        if not path.is_absolute():
            path = Path(base_dir) / path
        src = str(path)
        grid = read_grid(path, resolution=table.get("resolution"), origin=table.get("origin"),
                         key_prefix=key_prefix, limits=limits)
    elif is_occupancy_msg(name):
        for extra in ("resolution", "origin"):
            if table.get(extra) is not None:
                raise MapError(f"`{extra}` of an OccupancyGrid message comes from its `info`; "
                               "remove it from the workspace", key=f"{key_prefix}{extra}")
        grid = grid_from_occupancy_msg(name, limits=limits, key=key, tol=tol)
        src = grid.source
    else:
        raise MapError(f"expected a file name or an OccupancyGrid message (with `info` and "
                       f"`data`), got {short_repr(name)}", key=key)
    grid = workspace_grid(grid, key=key, limits=limits)
    if grid.blocked.all():
        raise MapError("every cell of the map is blocked (occupied or unknown): no free space",
                       key=key, source=src)
    at_least = min_rectangles(grid.blocked)
    if at_least > limits.max_obstacles:
        raise MapError(f"the blocked cells need at least {at_least:,} rectangles (a quarter of "
                       f"their convex corners), more than Limits.max_obstacles = "
                       f"{limits.max_obstacles:,}: the map is too fragmented (noise?); clean "
                       "it or coarsen it", key=key, source=src)
    rects = grid_rectangles(grid.blocked)
    if len(rects) > limits.max_obstacles:
        raise MapError(f"the blocked cells make {len(rects):,} rectangles, more than "
                       f"Limits.max_obstacles = {limits.max_obstacles:,}: the map is too "
                       "fragmented (noise?); clean it or coarsen it", key=key, source=src)
    obstacles = rectangle_polygons(grid, rects)
    rows, cols = grid.shape
    log.info("map %s: %d x %d cells at %g m, %d blocked cells -> %d rectangles", src, cols, rows,
             grid.resolution, int(grid.blocked.sum()), len(rects))
    return readonly(grid.boundary()), obstacles, [() for _ in obstacles]


def load_obstacles_file(
    path: Path, *, key: str, tol: Tolerance = DEFAULT_TOL, limits: Limits = DEFAULT_LIMITS
) -> tuple[list[FloatArray], list[tuple[FloatArray, ...]]]:
    """Obstacle polygons (with holes) from a GeoJSON or WKT file.

    Parameters
    ----------
    path : Path
        Already resolved against the scenario's folder.
    key : str
        Scenario key named in errors (``"workspace.obstacles_file"``).
    tol : Tolerance
    limits : Limits
        File size, nesting, value, polygon and vertex bounds (:func:`read_polygon_file`).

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
    ext, holes = read_polygon_file(Path(path), key=key, tol=tol, limits=limits)
    log.info("obstacles file %s: %d polygons, %d holes", path, len(ext),
             sum(len(h) for h in holes))
    return ext, holes
