"""Occupancy grids in memory, shaped like ROS ``nav_msgs/OccupancyGrid`` (no ROS needed).

A message is a mapping or any object (a ROS 1/ROS 2 message, a ``SimpleNamespace``) with

- ``info.resolution``: m per cell (> 0, finite);
- ``info.width``, ``info.height``: cells (positive integers);
- ``info.origin``: the pose of cell (0, 0)'s outer corner in the world, ``position.x/y/z``
  (m; ``z`` is ignored) and ``orientation`` a quaternion ``x, y, z, w``: a rotation about
  the vertical axis only, turned into the yaw ``2·atan2(z, w)``;
- ``data``: ``width × height`` integers, row-major, **row 0 at the origin** (the bottom row,
  smallest y of the map frame: the ROS convention, unlike image files), values ``-1`` unknown
  and ``0 … 100`` occupancy in percent.

The classification is the one the ROS YAML reader (:mod:`corral.maps.ros`) applies: a cell is
free only when its occupancy ``p = value / 100`` is below ``free_thresh`` (the map_server
default 0.196, so values 0 … 19 are free); occupied, partial and unknown (-1) cells are
obstacles. The message is exactly a ``raw``-mode map image (value = occupancy percent, 255 =
unknown) turned bottom-up, and a ``map_server``-loaded ``trinary`` map (0 free, 100 occupied,
-1 unknown) gives the same grid as the YAML file it came from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import MapError
from ..geometry.hpoly import readonly
from ..limits import DEFAULT_LIMITS, Limits
from ..tolerance import DEFAULT_TOL, Tolerance
from .files import short_repr
from .grid import OccupancyGrid

__all__ = ["grid_from_occupancy_msg", "is_occupancy_msg", "DEFAULT_FREE_THRESH"]

#: map_server's default ``free_thresh`` (probability).
DEFAULT_FREE_THRESH = 0.196

_MISSING = object()


def _get(obj: Any, name: str) -> Any:
    """``obj[name]`` for a mapping, else ``getattr(obj, name)``; ``_MISSING`` if absent."""
    if isinstance(obj, Mapping):
        return obj.get(name, _MISSING)
    return getattr(obj, name, _MISSING)


def is_occupancy_msg(obj: Any) -> bool:
    """Whether ``obj`` is to be read as an OccupancyGrid message: a mapping, or an object with
    ``info`` or ``data`` (the missing one is then named in the error)."""
    if isinstance(obj, str | bytes):
        return False
    if isinstance(obj, Mapping):
        return True
    return _get(obj, "info") is not _MISSING or _get(obj, "data") is not _MISSING


def _field(obj: Any, name: str, key: str) -> Any:
    v = _get(obj, name)
    if v is _MISSING:
        raise MapError(f"missing `{name}` (an OccupancyGrid message needs info.resolution, "
                       "info.width, info.height, info.origin and data)", key=f"{key}.{name}")
    return v


def _real(v: Any, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise MapError(f"expected a finite number, got {short_repr(v)}", key=key)
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise MapError(f"expected a finite number, got {short_repr(v)}", key=key)
    return f


def _count(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or int(v) <= 0:
        raise MapError(f"expected a positive integer (cells), got {short_repr(v)}", key=key)
    return int(v)


def _yaw(q: Any, key: str, tol: Tolerance) -> float:
    """Yaw (rad) of the quaternion ``q``; a rotation about another axis is refused."""
    x, y, z, w = (_real(_field(q, c, key), f"{key}.{c}") for c in ("x", "y", "z", "w"))
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if norm == 0.0:
        raise MapError("the zero quaternion is not a rotation (a map without rotation has "
                       "w = 1)", key=key)
    tilt = 2.0 * math.atan2(math.hypot(x, y), math.hypot(z, w))  # angle of the z axis, rad
    if tilt > tol.angle:
        raise MapError(f"not a planar rotation: it tilts the map's z axis by "
                       f"{math.degrees(tilt):.3g} degrees (x = {x!r}, y = {y!r}); only "
                       "rotations about the vertical axis (x = y = 0) are supported", key=key)
    return 2.0 * math.atan2(z, w)


def _cells(data: Any, n: int, key: str) -> np.ndarray:
    """``data`` as an (n,) int16 array, checked (length first, then type and range)."""
    try:
        length = len(data)
    except TypeError:
        raise MapError(f"expected a sequence of {n:,} integers, got "
                       f"{type(data).__name__}", key=key) from None
    if length != n:
        raise MapError(f"has {length:,} values, expected info.width × info.height = {n:,}",
                       key=key)
    buffer: Any = None
    if isinstance(data, bytes | bytearray):  # ROS 1 may give int8[] as raw bytes
        buffer = np.frombuffer(data, dtype=np.int8)
    elif isinstance(data, np.ndarray):
        buffer = data
    else:
        try:
            buffer = memoryview(data)  # array.array("b") (ROS 2), memoryview, ...
        except TypeError:
            buffer = None
    if buffer is not None:
        a = np.asarray(buffer)
        if a.dtype.kind not in "iu":
            raise MapError(f"expected integers, got an array of {a.dtype}", key=key)
        if a.ndim != 1:
            raise MapError(f"expected a flat (row-major) sequence, got shape {a.shape}", key=key)
    elif isinstance(data, Sequence):
        kinds = set(map(type, data))
        bad = [t for t in kinds if t is bool or not issubclass(t, int | np.integer)]
        if bad:
            raise MapError(f"expected integers, got {bad[0].__name__} values", key=key)
        try:
            a = np.fromiter(data, dtype=np.int64, count=n)
        except OverflowError:
            raise MapError("values must lie in -1 ... 100", key=key) from None
    else:
        raise MapError(f"expected a sequence of integers, got {type(data).__name__}", key=key)
    lo, hi = int(a.min()), int(a.max())
    if lo < -1 or hi > 100:
        i = int(np.argmax((a < -1) | (a > 100)))
        raise MapError(f"values must be -1 (unknown) or 0 ... 100 (occupancy, %); value "
                       f"{int(a[i])} at index {i}", key=key)
    return a.astype(np.int16, copy=False)


def grid_from_occupancy_msg(
    msg: Any,
    *,
    free_thresh: float = DEFAULT_FREE_THRESH,
    limits: Limits = DEFAULT_LIMITS,
    key: str = "workspace.map",
    tol: Tolerance = DEFAULT_TOL,
    source: str = "<OccupancyGrid message>",
) -> OccupancyGrid:
    """An :class:`OccupancyGrid` from a ``nav_msgs/OccupancyGrid``-shaped message.

    Parameters
    ----------
    msg : mapping or object
        ``info.resolution`` (m), ``info.width``, ``info.height`` (cells), ``info.origin``
        (pose: ``position.x/y`` in m, ``orientation`` a quaternion about the vertical axis),
        ``data`` (``width × height`` int8 values, row-major, row 0 at the origin; -1
        unknown, 0 … 100 occupancy %). Mappings and attribute objects may be mixed.
    free_thresh : float
        Occupancy probability below which a cell is free (map_server's ``free_thresh``,
        default 0.196): free iff ``0 <= value < 100 · free_thresh``.
    limits : Limits
        ``max_map_pixels`` bounds ``width × height`` (checked before ``data`` is touched).
    key : str
        The scenario key of the message; errors name ``key.info.width`` and so on.
    tol : Tolerance
        ``tol.angle`` (rad): the largest tilt of the map plane accepted from the quaternion.
    source : str
        Named as the grid's source.

    Returns
    -------
    OccupancyGrid
        Blocked = not free (occupied, partial or unknown), bottom row first, origin
        ``(x, y, yaw)``.

    Raises
    ------
    MapError
        A missing or invalid field, a non-planar or zero quaternion, ``data`` of the wrong
        length, type or range, or more cells than ``limits.max_map_pixels``.
    """
    ft = _real(free_thresh, "free_thresh")
    if not 0.0 <= ft <= 1.0:
        raise MapError(f"free_thresh must lie in [0, 1], got {ft!r}", key="free_thresh")
    info = _field(msg, "info", key)
    ik = f"{key}.info"
    res = _real(_field(info, "resolution", ik), f"{ik}.resolution")
    if not res > 0:
        raise MapError(f"must be > 0 (m per cell), got {res!r}", key=f"{ik}.resolution")
    W = _count(_field(info, "width", ik), f"{ik}.width")
    H = _count(_field(info, "height", ik), f"{ik}.height")
    if W * H > limits.max_map_pixels:
        raise MapError(f"{W} x {H} = {W * H:,} cells, more than Limits.max_map_pixels = "
                       f"{limits.max_map_pixels:,}", key=f"{ik}.width")
    origin = _field(info, "origin", ik)
    ok = f"{ik}.origin"
    pos = _field(origin, "position", ok)
    x = _real(_field(pos, "x", f"{ok}.position"), f"{ok}.position.x")
    y = _real(_field(pos, "y", f"{ok}.position"), f"{ok}.position.y")
    z = _get(pos, "z")
    if z is not _MISSING:
        _real(z, f"{ok}.position.z")
    yaw = _yaw(_field(origin, "orientation", ok), f"{ok}.orientation", tol)
    cells = _cells(_field(msg, "data", key), W * H, f"{key}.data")
    blocked = ~((cells >= 0) & (cells < 100.0 * ft))
    del cells
    return OccupancyGrid(blocked=readonly(blocked.reshape(H, W), dtype=bool), resolution=res,
                         origin=readonly([x, y, yaw]), source=source)
