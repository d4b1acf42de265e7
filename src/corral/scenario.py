"""Scenario files: TOML in, validated frozen dataclasses out.

The format is a public interface (``docs/scenario.md``; its JSON Schema ships as
``corral/scenario.schema.json``). :func:`load_scenario` reads a file; :func:`scenario_from_dict`
validates an already-parsed mapping, which may also hold data as robotics code holds it (shapely
polygons, NumPy arrays, ``[x, y, θ, w, h]`` states). Every problem is reported as a
:class:`~corral.errors.ScenarioError` that names the file and the key: unknown keys and tables
(with the nearest valid key), wrong types, values out of range, and inputs beyond the bounds of
:class:`~corral.limits.Limits` (file size, nesting, vertices, obstacles, districts, robots,
slices, coordinates, the scene's scale), so that any input is refused within seconds.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import logging
import math
import numbers
import os
import reprlib
import stat
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, TypedDict, cast

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.validation import explain_validity

from .errors import ScenarioError
from .geometry.hpoly import readonly
from .geometry.polygon import clean_ring, convex_pieces, halfplanes, is_convex
from .geometry.rect import blocked_region, clearance, penetrates
from .limits import DEFAULT_LIMITS, Limits
from .tolerance import DEFAULT_TOL, Tolerance

log = logging.getLogger(__name__)

__all__ = [
    "State",
    "Workspace",
    "Abstraction",
    "Costs",
    "Group",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
    "scene_tolerance",
    "SCENARIO_KEYS",
    "CONTROL_KEYS",
    "control_values",
]

FloatArray = NDArray[np.float64]
CONTROLLERS = ("formation", "voronoi", "navigation")
KINEMATICS = ("holonomic", "unicycle")
#: Defaults of a differential-drive group without ``max_speed`` / ``max_turn_rate`` (m/s,
#: rad/s: a small indoor robot) and of its look-ahead distance ε as a fraction of r.
UNICYCLE_MAX_SPEED = 0.5
UNICYCLE_MAX_TURN_RATE = 2.0
LOOKAHEAD_FRACTION = 0.5
COST_KINDS = ("unit", "metric")


@dataclass(frozen=True)
class State:
    """A state of the abstraction.

    Attributes
    ----------
    x, y : float
        Centre, world frame, m.
    theta : float
        Orientation, rad, counter-clockwise from the world x-axis.
    w, h : float
        Full width (body x) and height (body y), m.
    """

    x: float
    y: float
    theta: float
    w: float
    h: float

    def as_array(self) -> FloatArray:
        """``[x, y, theta, w, h]``."""
        return np.array([self.x, self.y, self.theta, self.w, self.h], dtype=float)

    def to_dict(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "theta": self.theta, "width": self.w, "height": self.h}


@dataclass(frozen=True, eq=False)
class Workspace:
    """The 2-D environment.

    Attributes
    ----------
    boundary : (k, 2) ndarray
        The workspace polygon, counter-clockwise, m.
    obstacles : tuple of (k, 2) ndarray
        Obstacle polygons as given (possibly non-convex), counter-clockwise.
    obstacle_holes : tuple of tuple of (k, 2) ndarray
        Holes of each obstacle (from polygon files); empty tuples for plain polygons.
    districts : tuple of (k, 2) ndarray, or None
        Convex districts tiling the boundary; ``None`` means "auto".
    clearance : float
        Required gap between the rectangle and any obstacle or the boundary, m.
    max_obstacles_per_district : int
        Bound used by automatic districts.
    """

    boundary: FloatArray
    obstacles: tuple[FloatArray, ...]
    districts: tuple[FloatArray, ...] | None
    clearance: float
    obstacle_holes: tuple[tuple[FloatArray, ...], ...] = ()
    max_obstacles_per_district: int = 8

    @cached_property
    def boundary_polygon(self) -> Polygon:
        return Polygon(self.boundary)

    @cached_property
    def obstacle_polygons(self) -> tuple[Polygon, ...]:
        holes = self.obstacle_holes or tuple(() for _ in self.obstacles)
        return tuple(Polygon(o, holes=list(h)) for o, h in zip(self.obstacles, holes, strict=True))

    @cached_property
    def obstacle_union(self) -> Polygon | MultiPolygon:
        """The union of the obstacles (an empty Polygon when there are none)."""
        if not self.obstacles:
            return Polygon()
        # the stubs type every set operation as BaseGeometry; a union of polygons is polygonal
        return cast(Polygon | MultiPolygon, shapely.union_all(list(self.obstacle_polygons)))

    @cached_property
    def free(self) -> Polygon | MultiPolygon:
        """The boundary's inside minus the obstacles: where a point may be."""
        # the stubs type difference as BaseGeometry; polygon minus polygons is polygonal
        return cast(Polygon | MultiPolygon,
                    self.boundary_polygon.difference(self.obstacle_union))

    @cached_property
    def blocked(self):
        """Obstacles and the outside of the boundary, as one prepared shapely geometry."""
        return blocked_region(self.boundary_polygon, list(self.obstacle_polygons))

    @cached_property
    def hull_rows(self) -> tuple[FloatArray, FloatArray]:
        """Half-planes ``G p <= e`` of the boundary's convex hull."""
        hull = self.boundary_polygon.convex_hull
        assert isinstance(hull, Polygon)  # the boundary has positive area (checked on load)
        G, e = halfplanes(clean_ring(np.asarray(hull.exterior.coords),
                                     tol=scene_tolerance(self.boundary)))
        return readonly(G), readonly(e)

    @cached_property
    def convex_obstacles(self) -> tuple[FloatArray, ...]:
        """Convex pieces of every obstacle and of (boundary hull minus boundary), clipped to the
        hull, in a deterministic order. Their union is the blocked part of the hull, up to
        ``feas`` (:func:`scene_tolerance`): dents thinner than it are filled and leftovers
        thinner than it dropped (see :func:`~corral.geometry.polygon.convex_pieces`)."""
        hull = self.boundary_polygon.convex_hull
        tol = scene_tolerance(self.boundary)
        pieces: list[FloatArray] = []
        inside = self.boundary_polygon
        for i, poly in enumerate(self.obstacle_polygons):
            if poly.intersection(inside).area <= tol.feas * poly.length:
                log.warning("obstacle %d (workspace.obstacles[%d]) lies outside the boundary "
                            "(or only touches it) and is ignored", i + 1, i)
            clipped = poly.intersection(hull)
            if clipped.is_empty:
                continue
            pieces.extend(convex_pieces(_polygonal(clipped), tol=tol))
        outside = hull.difference(self.boundary_polygon)
        if not outside.is_empty and outside.area > 0:
            pieces.extend(convex_pieces(_polygonal(outside), tol=tol))
        return tuple(readonly(p) for p in pieces if len(p) >= 3)

    @cached_property
    def length_scale(self) -> float:
        minx, miny, maxx, maxy = self.boundary_polygon.bounds
        return float(max(maxx - minx, maxy - miny))


def _polygonal(geom):
    """Keep only the polygonal parts of a shapely result."""
    parts = [p for p in shapely.get_parts(geom) if isinstance(p, Polygon) and p.area > 0]
    return shapely.MultiPolygon(parts) if len(parts) != 1 else parts[0]


@dataclass(frozen=True)
class Abstraction:
    """The rectangle's θ-slices and shape constraints (METHOD.md sections 1-2).

    Attributes
    ----------
    slice_deg : float
        Δθ in degrees; 360 is a multiple of it.
    slice_offset_deg : float
        Slices start at this angle (degrees).
    width, height : tuple of float
        ``(min, max)`` of w and h, m.
    w_plus_h : tuple of float
        ``(min, max)`` of w + h, m (``(0, inf)`` when absent).
    """

    slice_deg: float
    width: tuple[float, float]
    height: tuple[float, float]
    w_plus_h: tuple[float, float] = (0.0, math.inf)
    slice_offset_deg: float = 0.0

    @property
    def num_slices(self) -> int:
        return int(round(360.0 / self.slice_deg))

    @property
    def slice_width(self) -> float:
        """Δθ in rad."""
        return math.radians(self.slice_deg)

    @property
    def slice_offset(self) -> float:
        """Offset in rad."""
        return math.radians(self.slice_offset_deg)

    def shape_rows(self) -> tuple[FloatArray, FloatArray]:
        """Rows ``H_s s <= K_s`` over ``s = (w, h)``, unit normals (infinite bounds omitted)."""
        r2 = 1.0 / math.sqrt(2.0)
        rows = [
            ([-1.0, 0.0], -self.width[0]),
            ([1.0, 0.0], self.width[1]),
            ([0.0, -1.0], -self.height[0]),
            ([0.0, 1.0], self.height[1]),
            ([-r2, -r2], -self.w_plus_h[0] * r2),
            ([r2, r2], self.w_plus_h[1] * r2),
        ]
        rows = [(a, k) for a, k in rows if math.isfinite(k)]
        H = np.array([a for a, _ in rows], float)
        K = np.array([k for _, k in rows], float)
        return H, K

    def shape_ok(self, w: float, h: float, *, tol: Tolerance = DEFAULT_TOL) -> bool:
        H, K = self.shape_rows()
        return bool(np.all(H @ np.array([w, h]) <= K + tol.feas))

    @cached_property
    def shape_vertices(self) -> FloatArray:
        """Vertices of the shape polygon S (counter-clockwise), m."""
        W0, W1 = self.width
        H0, H1 = self.height
        lo, hi = self.w_plus_h
        S: BaseGeometry = shapely.box(W0, H0, W1, H1)
        # the band lo <= w + h <= hi, clipped to a square that holds the box
        big = 2.0 * (W1 + H1 + 1.0)
        top = min(hi, 2.0 * big)
        band = Polygon([(lo - big, big), (big, lo - big), (big, top - big), (top - big, big)])
        S = S.intersection(band)
        if S.is_empty or S.area <= 0:
            return readonly(np.zeros((0, 2)))
        assert isinstance(S, Polygon)  # convex ∩ convex of positive area: one convex polygon
        return readonly(clean_ring(np.asarray(S.exterior.coords)))


@dataclass(frozen=True)
class Costs:
    """Transition costs of the cell graph (METHOD.md section 5).

    Attributes
    ----------
    lateral : float
        Per cell-to-cell transition within a slice (``kind="unit"``), or weight of the
        metric length (``kind="metric"``).
    rotation : float
        Per slice change (unit), or weight of the rotation (metric).
    kind : {"unit", "metric"}
        ``"unit"``: the paper's counts; ``"metric"``: distance in (x, y, w, h) between the
        vertex means of consecutive cells, plus ``rotation * theta_scale * |Δθ|``.
    theta_scale : float
        Length ℓ_θ (m per rad) that makes θ comparable to lengths.
    """

    lateral: float = 1.0
    rotation: float = 1.0
    kind: Literal["unit", "metric"] = "unit"
    theta_scale: float = 1.0


@dataclass(frozen=True)
class Group:
    """The robots.

    Attributes
    ----------
    robots : int
        Number N of robots.
    radius : float
        Robot disc radius r, m.
    controller : {"formation", "voronoi", "navigation"}
    kinematics : {"holonomic", "unicycle"}
        ``holonomic``: every robot is a velocity-controlled point (ṗ = u); ``unicycle``:
        differential drive, ``ṗ = v (cos φ, sin φ)``, ``φ̇ = ω`` (docs/robots.md,
        "Differential-drive robots").
    max_speed : float or None
        Largest robot speed ``|v|`` (unicycle) or ``|ṗ|`` (holonomic), m/s; ``None``:
        holonomic robots as fast as the plan needs, unicycles :data:`UNICYCLE_MAX_SPEED`.
    max_turn_rate : float or None
        Largest ``|ω|``, rad/s, unicycles only; ``None``: :data:`UNICYCLE_MAX_TURN_RATE`.
    lookahead : float or None
        Distance ε (m) of the controlled point ahead of a unicycle's axle centre; ``None``:
        :data:`LOOKAHEAD_FRACTION` · r. Holonomic robots: 0.
    """

    robots: int = 9
    radius: float = 0.15
    controller: str = "formation"
    kinematics: str = "holonomic"
    max_speed: float | None = None
    max_turn_rate: float | None = None
    lookahead: float | None = None

    @property
    def unicycle(self) -> bool:
        return self.kinematics == "unicycle"

    @property
    def lookahead_distance(self) -> float:
        """ε, m: ``lookahead`` (default :data:`LOOKAHEAD_FRACTION` · r) for unicycles, 0 for
        holonomic robots."""
        if not self.unicycle:
            return 0.0
        return LOOKAHEAD_FRACTION * self.radius if self.lookahead is None else self.lookahead

    @property
    def speed_limit(self) -> float | None:
        """``max_speed`` with the unicycle default; ``None`` for unbounded holonomic robots."""
        if self.unicycle and self.max_speed is None:
            return UNICYCLE_MAX_SPEED
        return self.max_speed

    @property
    def turn_rate_limit(self) -> float:
        """``max_turn_rate`` with the unicycle default (rad/s); ``inf`` for holonomic robots."""
        if not self.unicycle:
            return math.inf
        return UNICYCLE_MAX_TURN_RATE if self.max_turn_rate is None else self.max_turn_rate

    @property
    def command_radius(self) -> float | None:
        """Radius (m/s) of the disc of admissible velocities u of the controlled point:
        ``min(v_max, ε ω_max)`` for unicycles, ``v_max`` for holonomic robots (``None`` when
        unbounded)."""
        if self.unicycle:
            v = self.speed_limit
            assert v is not None  # unicycles always have a speed limit
            return min(v, self.lookahead_distance * self.turn_rate_limit)
        return self.max_speed


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything corral needs to plan: workspace, abstraction, start, goal, costs, group.

    ``raw`` is the mapping as given (the ``[control]`` table is read from it by
    :func:`corral.control.control_config`); ``tolerance`` the ``tol=`` given to
    :func:`scenario_from_dict`, if any (:attr:`tol` then returns it).
    """

    name: str
    workspace: Workspace
    abstraction: Abstraction
    start: State
    goal: State
    costs: Costs = field(default_factory=Costs)
    group: Group = field(default_factory=Group)
    source: str | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)
    tolerance: Tolerance | None = field(default=None, repr=False)

    @cached_property
    def tol(self) -> Tolerance:
        """Tolerances of this scene: the ``tolerance`` given to :func:`scenario_from_dict`
        (``tol=``), else :func:`scene_tolerance` of the boundary."""
        if self.tolerance is not None:
            return self.tolerance
        return scene_tolerance(self.workspace.boundary)

    @cached_property
    def cspace_hash(self) -> str:
        """SHA-256 of everything the C-space depends on: the loaded workspace geometry (so a
        changed map file changes it), districts, clearance and the abstraction."""
        ws, ab = self.workspace, self.abstraction
        h = hashlib.sha256()
        h.update(b"corral-cspace-v1")
        for arr in (ws.boundary, *ws.obstacles, *(x for hs in ws.obstacle_holes for x in hs)):
            h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
            h.update(b"|")
        h.update(json.dumps({
            "districts": None if ws.districts is None else [d.tolist() for d in ws.districts],
            "clearance": ws.clearance, "max_obs": ws.max_obstacles_per_district,
            "holes": [len(x) for x in ws.obstacle_holes],
            "abstraction": [ab.slice_deg, ab.slice_offset_deg, list(ab.width), list(ab.height),
                            [ab.w_plus_h[0], str(ab.w_plus_h[1])]],
            # only when given, so that the hashes of scenes with the default rule stay as they were
            **({} if self.tolerance is None else {"tol": dataclasses.asdict(self.tolerance)}),
        }, sort_keys=True).encode())
        return h.hexdigest()

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (``start``, ``goal``, ``costs`` ...)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------------------------
# the format: every key of every table

#: ``[control]`` (read by :func:`corral.control.control_config`): the kind of every value.
#: ``"positive"``: a finite number > 0; ``"fraction"``: a number in (0, 1); ``"bool"``;
#: ``"limit"``: one of :data:`CONTROL_LIMITS`.
CONTROL_KEYS: dict[str, str] = {
    "speed": "positive",
    "theta_scale": "positive",
    "gain": "positive",
    "limit": "limit",
    "blend": "bool",
    "blend_time": "positive",
    "goal_tolerance": "positive",
    "sample_dt": "positive",
    "max_step": "positive",
    "rho_fraction": "fraction",
    "eps_fraction": "fraction",
}

#: The values of ``control.limit``.
CONTROL_LIMITS = ("norm", "axis")

_STATE_KEYS = ("x", "y", "theta_deg", "width", "height")

#: Every key of every table of the scenario format (``""``: the top level). The loader refuses
#: any other key, naming it and the nearest valid one; ``scenario.schema.json`` has exactly
#: these keys (tests/test_strict_scenario.py checks both, and the docs).
SCENARIO_KEYS: dict[str, tuple[str, ...]] = {
    "": ("name", "workspace", "abstraction", "start", "goal", "costs", "group", "control"),
    "workspace": ("boundary", "obstacles", "districts", "clearance",
                  "max_obstacles_per_district", "map", "resolution", "origin", "obstacles_file"),
    "abstraction": ("slice_deg", "slice_offset_deg", "width", "height", "w_plus_h"),
    "start": _STATE_KEYS,
    "goal": _STATE_KEYS,
    "costs": ("lateral", "rotation", "kind", "theta_scale"),
    "group": ("robots", "radius", "controller", "kinematics", "max_speed", "max_turn_rate",
              "lookahead"),
    "control": tuple(CONTROL_KEYS),
}

#: Keys of ``[workspace]`` that only an occupancy grid (``map``) reads.
_MAP_ONLY = ("resolution", "origin")

_HINTS = {"theta_deg": " (degrees; an [x, y, θ, w, h] array takes θ in rad)"}


# --------------------------------------------------------------------------------------------
# parsing


class _ShortRepr(reprlib.Repr):
    """Reprs for messages: never the whole of a large value, and no ``ValueError`` for integers
    beyond Python's digit limit."""

    def repr_int(self, x: int, level: int) -> str:
        if x.bit_length() > 128:
            return f"<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>"
        return super().repr_int(x, level)

    def repr_ndarray(self, x: np.ndarray, level: int) -> str:
        return f"<array of shape {x.shape}>"

    def repr_instance(self, x: Any, level: int) -> str:
        if isinstance(x, BaseGeometry):
            return f"<{x.geom_type} of {int(shapely.get_num_coordinates(x))} vertices>"
        return super().repr_instance(x, level)


_SHORT = _ShortRepr()
_SHORT.maxstring = 40
_SHORT.maxother = 40


def _show(v: Any) -> str:
    """A short repr of ``v`` for an error message."""
    return _SHORT.repr(v)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)


class _Bound(TypedDict):
    """The ``max_abs``/``max_what`` keywords of :func:`_number` for one kind of number."""

    max_abs: float
    max_what: str


def _number(v: Any, key: str, *, positive: bool = False, nonneg: bool = False,
            max_abs: float | None = None, max_what: str = "") -> float:
    """``v`` as a finite float, or a ScenarioError naming ``key``."""
    if not _is_real(v):
        raise ScenarioError(f"expected a number, got {_show(v)}", key=key)
    try:
        x = float(v)
    except OverflowError:
        raise ScenarioError(f"number too large: {_show(v)}", key=key) from None
    if not math.isfinite(x):
        raise ScenarioError(f"expected a finite number, got {x!r}", key=key)
    if positive and not x > 0:
        raise ScenarioError(f"must be > 0, got {x!r}", key=key)
    if nonneg and x < 0:
        raise ScenarioError(f"must be >= 0, got {x!r}", key=key)
    if max_abs is not None and abs(x) > max_abs:
        raise ScenarioError(f"{x:g} is out of range: at most {max_abs:g} in magnitude{max_what}",
                            key=key)
    return x


def _unknown(k: Any, known: tuple[str, ...], prefix: str, *, is_table: bool) -> ScenarioError:
    """The error for a key outside the format: names it and the nearest valid key."""
    name = str(k)
    if len(name) > 60:
        name = name[:57] + "..."
    near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = (f"; did you mean `{near[0]}`{_HINTS.get(near[0], '')}?" if near
            else f"; expected one of: {', '.join(known)}")
    if not prefix:
        return ScenarioError(f"`{name}`: unknown {'table' if is_table else 'key'}{hint}", key=name)
    return ScenarioError(f"`{name}`: unknown key in [{prefix[:-1]}]{hint}", key=prefix + name)


def _strict(data: Mapping[str, Any], known: tuple[str, ...], prefix: str) -> None:
    """Refuse the first key of ``data`` that is not in ``known``."""
    for k, v in data.items():
        if k not in known:
            raise _unknown(k, known, prefix, is_table=isinstance(v, Mapping))


class _Reader:
    """Typed access to a nested mapping that reports the dotted key on error."""

    def __init__(self, data: Mapping[str, Any], prefix: str = ""):
        self.data = data
        self.prefix = prefix

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def table(self, k: str, *, required: bool = True) -> _Reader:
        if k not in self.data:
            if required:
                raise ScenarioError("missing table", key=self.key(k))
            r = _Reader({}, self.key(k) + ".")
        else:
            v = self.data[k]
            if not isinstance(v, Mapping):
                raise ScenarioError(f"expected a table, got {_show(v)}", key=self.key(k))
            r = _Reader(v, self.key(k) + ".")
        _strict(r.data, SCENARIO_KEYS[k], r.prefix)
        return r

    def get(self, k: str, default: Any = ...) -> Any:
        if k not in self.data:
            if default is ...:
                raise ScenarioError("missing key", key=self.key(k))
            return default
        return self.data[k]

    def number(self, k: str, default: Any = ..., *, positive: bool = False,
               nonneg: bool = False, max_abs: float | None = None, max_what: str = "") -> float:
        return _number(self.get(k, default), self.key(k), positive=positive, nonneg=nonneg,
                       max_abs=max_abs, max_what=max_what)

    def integer(self, k: str, default: Any = ..., *, positive: bool = False,
                maximum: int | None = None, max_what: str = "") -> int:
        v = self.get(k, default)
        if not _is_int(v):
            raise ScenarioError(f"expected an integer, got {_show(v)}", key=self.key(k))
        v = int(v)
        if positive and v <= 0:
            raise ScenarioError(f"must be > 0, got {v!r}", key=self.key(k))
        if maximum is not None and v > maximum:
            raise ScenarioError(f"{_show(v)} is more than {maximum}{max_what}", key=self.key(k))
        return v

    def string(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.get(k, default)
        if not isinstance(v, str):
            raise ScenarioError(f"expected a string, got {_show(v)}", key=self.key(k))
        if choices is not None and v not in choices:
            raise ScenarioError(f"must be one of {', '.join(choices)}; got {_show(v)}",
                                key=self.key(k))
        return v

    def interval(self, k: str, default: Any = ..., *, positive: bool = True,
                 finite: bool = False, max_hi: float | None = None,
                 max_what: str = "") -> tuple[float, float]:
        v = self.get(k, default)
        if isinstance(v, np.ndarray):
            v = v.tolist() if v.ndim == 1 else v
        if (not isinstance(v, list | tuple) or len(v) != 2 or not all(_is_real(x) for x in v)):
            raise ScenarioError(f"expected [min, max], got {_show(v)}", key=self.key(k))
        try:
            lo, hi = float(v[0]), float(v[1])
        except OverflowError:
            raise ScenarioError(f"number too large in {_show(v)}", key=self.key(k)) from None
        if math.isnan(lo) or math.isnan(hi) or not math.isfinite(lo):
            raise ScenarioError(f"bounds must be numbers with a finite minimum, got {_show(v)}",
                                key=self.key(k))
        if finite and not math.isfinite(hi):
            raise ScenarioError(f"maximum must be finite, got {hi!r}", key=self.key(k))
        if positive and not lo > 0:
            raise ScenarioError(f"minimum must be > 0, got {lo!r}", key=self.key(k))
        if hi < lo:
            raise ScenarioError(f"max {hi!r} is below min {lo!r}", key=self.key(k))
        if max_hi is not None and math.isfinite(hi) and hi > max_hi:
            raise ScenarioError(f"maximum {hi:g} is out of range: at most {max_hi:g}{max_what}",
                                key=self.key(k))
        return lo, hi


def control_values(table: Any, *, prefix: str = "control.") -> dict[str, Any]:
    """The validated values of a ``[control]`` table (the keys given, nothing filled in).

    The scenario loader calls it, so ``corral plan`` refuses what ``corral run`` would;
    :class:`corral.control.ControlConfig` checks its own values with it.

    Parameters
    ----------
    table : mapping
        ``{key: value}`` with the keys of :data:`CONTROL_KEYS`.
    prefix : str
        Prefix of the keys named in errors.

    Returns
    -------
    dict
        Numbers as float, ``blend`` as bool, ``limit`` as str.

    Raises
    ------
    ScenarioError
        Naming ``control.<key>``: unknown keys (with the nearest valid key), wrong types,
        values out of range.
    """
    if not isinstance(table, Mapping):
        raise ScenarioError(f"expected a table, got {_show(table)}", key=prefix.rstrip("."))
    known = tuple(CONTROL_KEYS)
    out: dict[str, Any] = {}
    for k, v in table.items():
        kind = CONTROL_KEYS.get(k) if isinstance(k, str) else None
        if kind is None:
            raise _unknown(k, known, prefix, is_table=False)
        key = prefix + k
        if kind == "bool":
            if not isinstance(v, bool | np.bool_):
                raise ScenarioError(f"expected true or false, got {_show(v)}", key=key)
            out[k] = bool(v)
        elif kind == "limit":
            if not isinstance(v, str):
                raise ScenarioError(f"expected a string, got {_show(v)}", key=key)
            if v not in CONTROL_LIMITS:
                raise ScenarioError(f"must be one of {', '.join(CONTROL_LIMITS)}; got {_show(v)}",
                                    key=key)
            out[k] = v
        else:
            x = _number(v, key)
            if kind == "positive" and not x > 0:
                raise ScenarioError(f"must be a finite number > 0, got {x!r}", key=key)
            if kind == "fraction" and not 0 < x < 1:
                raise ScenarioError(f"must be in (0, 1), got {x!r}", key=key)
            out[k] = x
    return out


def _nested_key(key: str, part: str, depth: int) -> str:
    """The key named for a nested value: the table and key, not every index below them."""
    if depth > 2:
        return key
    if part.startswith("["):
        return key + part
    return f"{key}.{part}" if key else part


def _check_nesting(data: Mapping[str, Any], limit: int) -> None:
    """Refuse lists and tables nested deeper than ``limit`` (an occupancy-grid ``map`` object
    is left to :mod:`corral.maps`)."""
    stack: list[tuple[Any, int, str]] = [(data, 1, "")]
    while stack:
        v, depth, key = stack.pop()
        if depth > limit:
            raise ScenarioError(f"lists and tables nested more than {limit} levels deep "
                                "(Limits.max_nesting)", key=key or None)
        if isinstance(v, Mapping):
            for k, x in v.items():
                if isinstance(x, Mapping | list | tuple) and not (key == "workspace"
                                                                  and k == "map"):
                    stack.append((x, depth + 1, _nested_key(key, str(k), depth)))
        else:
            for i, x in enumerate(v):
                if isinstance(x, Mapping | list | tuple):
                    stack.append((x, depth + 1, _nested_key(key, f"[{i}]", depth)))


class _Budget:
    """Counts vertices and obstacles against the limits as polygons are read."""

    def __init__(self, limits: Limits):
        self.limits = limits
        self.vertices = 0

    def vertices_of(self, n: int, key: str) -> None:
        if n > self.limits.max_polygon_vertices:
            raise ScenarioError(f"{n} vertices, more than the {self.limits.max_polygon_vertices} "
                                "a polygon may have (Limits.max_polygon_vertices)", key=key)
        self.vertices += n
        if self.vertices > self.limits.max_total_vertices:
            raise ScenarioError(f"the polygons have more than {self.limits.max_total_vertices} "
                                "vertices together (Limits.max_total_vertices)", key=key)

    def obstacles(self, n: int, key: str) -> None:
        if n > self.limits.max_obstacles:
            raise ScenarioError(f"{n} obstacles, more than the {self.limits.max_obstacles} a "
                                "scenario may have (Limits.max_obstacles)", key=key)


def _coords(v: Any, key: str, limits: Limits = DEFAULT_LIMITS) -> FloatArray:
    """``v`` (a list of ``[x, y]`` pairs or a (k, 2) array) as a float array, bounded first."""
    if isinstance(v, np.ndarray):
        n = v.shape[0] if v.ndim else -1
    elif isinstance(v, list | tuple):
        n = len(v)
    else:
        raise ScenarioError(f"expected a list of [x, y] pairs, got {_show(v)}", key=key)
    if n > limits.max_polygon_vertices:
        raise ScenarioError(f"{n} vertices, more than the {limits.max_polygon_vertices} a "
                            "polygon may have (Limits.max_polygon_vertices)", key=key)
    try:
        P = np.asarray(v, dtype=float)
    except OverflowError:
        raise ScenarioError("a coordinate is too large for a float", key=key) from None
    except (TypeError, ValueError):
        raise ScenarioError("expected a list of [x, y] pairs", key=key) from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise ScenarioError("expected a list of [x, y] pairs", key=key)
    if not np.all(np.isfinite(P)):
        raise ScenarioError("coordinates must be finite", key=key)
    big = float(np.max(np.abs(P))) if P.size else 0.0
    if big > limits.max_coordinate:
        raise ScenarioError(f"coordinate {big:g} is beyond ±{limits.max_coordinate:g} "
                            "(Limits.max_coordinate)", key=key)
    return P


def _polygon(v: Any, key: str, tol: Tolerance, limits: Limits = DEFAULT_LIMITS,
             budget: _Budget | None = None) -> FloatArray:
    """A validated polygon: closing, repeated and collinear vertices removed (within
    ``tol.feas``), counter-clockwise whatever the given orientation.

    Rejected (ScenarioError naming ``key``): more vertices than the limits allow; fewer than 3
    distinct vertices; all vertices on one line (zero area); self-intersecting or self-touching
    rings (shapely's reason); a ring whose mean thickness (area / half the perimeter) is at
    most ``tol.feas``.
    """
    raw = _coords(v, key, limits)
    if budget is not None:
        budget.vertices_of(len(raw), key)
    P = clean_ring(raw, tol=tol)
    if len(P) < 3:
        raise ScenarioError("a polygon needs at least 3 distinct, non-collinear vertices "
                            f"(got {len(P)} distinct)", key=key)
    perimeter = float(np.sum(np.linalg.norm(P - np.roll(P, 1, axis=0), axis=1)))
    if shapely.MultiPoint(P).convex_hull.area <= 0.5 * tol.feas * perimeter:
        raise ScenarioError("polygon has zero area: its vertices lie on one line", key=key)
    poly = Polygon(P)
    if not poly.is_valid:
        raise ScenarioError(f"invalid polygon: {explain_validity(poly)}", key=key)
    if poly.area <= 0.5 * tol.feas * perimeter:
        raise ScenarioError(f"polygon has zero area (area {poly.area:.3g}, thinner than "
                            f"{tol.feas:.3g})", key=key)
    return P


#: A polygon as read: its outer ring, its holes (rings), and the key that names it.
_Part = tuple[Any, list[Any], str]


def _geometry_parts(g: BaseGeometry, key: str, budget: _Budget) -> list[_Part]:
    """The polygons of a shapely Polygon or MultiPolygon (z dropped), bounded first."""
    if not isinstance(g, Polygon | MultiPolygon):
        raise ScenarioError(f"expected a shapely Polygon or MultiPolygon, got a {g.geom_type}",
                            key=key)
    n = int(shapely.get_num_coordinates(g))
    if n > budget.limits.max_total_vertices:
        raise ScenarioError(f"{n} vertices, more than the {budget.limits.max_total_vertices} a "
                            "scenario may have (Limits.max_total_vertices)", key=key)
    if g.is_empty:
        raise ScenarioError(f"empty {g.geom_type}", key=key)
    if not g.is_valid:
        raise ScenarioError(f"invalid {g.geom_type}: {explain_validity(g)}", key=key)
    polys = [(g, key)] if isinstance(g, Polygon) else [
        (p, f"{key}.geoms[{j}]") for j, p in enumerate(g.geoms)]
    return [(np.asarray(p.exterior.coords)[:, :2],
             [np.asarray(r.coords)[:, :2] for r in p.interiors], k) for p, k in polys]


def _polygon_list(v: Any, key: str, noun: str, budget: _Budget, most: int,
                  limit_name: str) -> list[_Part]:
    """The polygons of a list (of ``[x, y]`` lists, (k, 2) arrays, shapely Polygons or
    MultiPolygons), an (n, k, 2) array, or a shapely Polygon or MultiPolygon; at most
    ``most`` of them (counted before any is read)."""

    def count(n: int) -> None:
        if n > most:
            raise ScenarioError(f"{n} {noun}, more than the {most} a scenario may have "
                                f"(Limits.{limit_name})", key=key)

    if isinstance(v, MultiPolygon):
        count(len(v.geoms))
    if isinstance(v, BaseGeometry):
        return _geometry_parts(v, key, budget)
    if isinstance(v, np.ndarray):
        if v.ndim != 3 or v.shape[2] != 2:
            raise ScenarioError("expected a list of polygons (a list of (k, 2) arrays, or an "
                                f"(n, k, 2) array); got an array of shape {v.shape}", key=key)
        count(v.shape[0])
        return [(v[i], [], f"{key}[{i}]") for i in range(v.shape[0])]
    if not isinstance(v, list | tuple):
        raise ScenarioError(f"expected a list of polygons, got {_show(v)}", key=key)
    count(len(v))
    out: list[_Part] = []
    for i, p in enumerate(v):
        k = f"{key}[{i}]"
        if isinstance(p, BaseGeometry):
            if isinstance(p, MultiPolygon):
                count(len(out) + len(p.geoms))
            out.extend(_geometry_parts(p, k, budget))
        else:
            out.append((p, [], k))
    count(len(out))
    return out


def _with_holes(part: _Part, tol: Tolerance, budget: _Budget
                ) -> tuple[FloatArray, tuple[FloatArray, ...]]:
    ext, rings, key = part
    P = _polygon(ext, key, tol, budget.limits, budget)
    H = tuple(_polygon(h, f"{key}.interiors[{j}]", tol, budget.limits, budget)
              for j, h in enumerate(rings))
    if H:
        poly = Polygon(P, holes=list(H))
        if not poly.is_valid:
            raise ScenarioError(f"invalid polygon with holes: {explain_validity(poly)}", key=key)
    return P, H


#: Rounding floor: ``feas`` is kept at least this many units in the last place of the largest
#: coordinate, so that a scene far from the origin is never judged below its own rounding.
ROUNDING_ULPS = 64.0


def scene_tolerance(boundary: ArrayLike, base: Tolerance = DEFAULT_TOL) -> Tolerance:
    """The tolerances of a scene with this boundary.

    ``base`` scaled to a tenth of the boundary's extent ``L`` (so a scene in millimetres keeps
    the relative tolerances of the same scene in metres), but never finer than the rounding
    of the coordinates: with ``C`` the largest ``|coordinate|``, the scale is at least the one
    that makes ``feas = ROUNDING_ULPS · eps · C``. A 16 m scene near the origin gets
    ``feas = 1.6e-9`` m; the same scene at a 5·10⁵ m offset ``feas ≈ 7e-9`` m; in UTM-like
    coordinates (``C ~ 5·10⁶`` m, where a double resolves about 1e-9 m) ``feas ≈ 7e-8`` m and
    ``min_radius ≈ 7e-5`` m. Without the floor a scene at 5·10⁶ m had ``feas`` at the
    rounding of its coordinates and exit regions that failed their own membership checks.

    Parameters
    ----------
    boundary : (k, 2) array_like
        Workspace boundary, m (any length unit).
    base : Tolerance
        The tolerances at ``length == base.length``.
    """
    B = np.asarray(boundary, float).reshape(-1, 2)
    if len(B) == 0:
        return base
    extent = float(np.max(np.ptp(B, axis=0))) / 10.0
    floor = ROUNDING_ULPS * float(np.finfo(float).eps) * float(np.max(np.abs(B)))
    length = max(extent, floor * base.length / base.feas)
    return base.scaled(length) if length > 0 else base


def _scene_tol(boundary: FloatArray, tol: Tolerance) -> Tolerance:
    """:func:`scene_tolerance` when ``tol`` is the default; a tolerance given by the caller is
    kept."""
    return scene_tolerance(boundary) if tol is DEFAULT_TOL else tol


#: Keys naming the parts of a state in errors: the table form, and the array form.
_TABLE_KEYS = {"x": "x", "y": "y", "w": "width", "h": "height"}
_ARRAY_KEYS = {"x": "[0]", "y": "[1]", "w": "[3]", "h": "[4]"}


def _state(top: _Reader, which: str, limits: Limits) -> tuple[State, dict[str, str]]:
    """``[start]``/``[goal]``: a table (θ as ``theta_deg``), or ``[x, y, θ, w, h]`` in memory
    (a list, tuple, array or :class:`State`; θ in rad). Also the keys that name its parts."""
    if which not in top.data:
        raise ScenarioError("missing table", key=which)
    v = top.data[which]
    turns = limits.max_scene_ratio
    xy: _Bound = {"max_abs": limits.max_coordinate, "max_what": " (Limits.max_coordinate)"}
    if isinstance(v, Mapping):
        r = top.table(which)
        state = State(
            x=r.number("x", **xy),
            y=r.number("y", **xy),
            theta=math.radians(r.number("theta_deg", 0.0, max_abs=360.0 * turns,
                                        max_what=f" degrees ({turns:g} turns)")),
            w=r.number("width", positive=True),
            h=r.number("height", positive=True),
        )
        return state, {part: f"{which}.{name}" for part, name in _TABLE_KEYS.items()}
    if isinstance(v, State):
        v = v.as_array()
    if isinstance(v, np.ndarray) and v.ndim != 1 and v.size == 5:
        v = v.reshape(-1)
    if (not isinstance(v, list | tuple | np.ndarray) or (isinstance(v, np.ndarray) and v.ndim != 1)
            or len(v) != 5):
        raise ScenarioError("expected a table (x, y, theta_deg, width, height) or "
                            f"[x, y, theta_rad, w, h]; got {_show(v)}", key=which)
    k = [f"{which}[{i}]" for i in range(5)]
    state = State(
        x=_number(v[0], k[0], **xy),
        y=_number(v[1], k[1], **xy),
        theta=_number(v[2], k[2], max_abs=2.0 * math.pi * turns,
                      max_what=f" rad ({turns:g} turns)"),
        w=_number(v[3], k[3], positive=True),
        h=_number(v[4], k[4], positive=True),
    )
    return state, {part: f"{which}{index}" for part, index in _ARRAY_KEYS.items()}


def _read_toml(path: Path, limits: Limits) -> dict[str, Any]:
    """Parse a TOML file: size checked before reading, strict UTF-8, bounded nesting."""
    src = str(path)
    cap = limits.max_scenario_bytes
    too_big = f"a scenario file may have at most {cap} bytes (Limits.max_scenario_bytes)"
    def unreadable(exc: Exception) -> ScenarioError:
        if isinstance(exc, FileNotFoundError):
            return ScenarioError("file not found", source=src)
        return ScenarioError(f"cannot read the file: {getattr(exc, 'strerror', None) or exc}",
                             source=src)

    try:
        st = os.stat(path)
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        raise unreadable(exc) from None
    if stat.S_ISDIR(st.st_mode):
        raise ScenarioError("is a directory, not a scenario file", source=src)
    if not stat.S_ISREG(st.st_mode):  # a FIFO blocks the read, /dev/zero never ends
        raise ScenarioError("not a regular file", source=src)
    if st.st_size > cap:
        raise ScenarioError(f"file is {st.st_size} bytes; {too_big}", source=src)
    try:
        with path.open("rb") as f:
            blob = f.read(cap + 1)
    except OSError as exc:
        raise unreadable(exc) from None
    if len(blob) > cap:
        raise ScenarioError(f"file is longer than {cap} bytes; {too_big}", source=src)
    try:
        text = blob.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"not UTF-8 text: byte 0x{blob[exc.start]:02x} at offset "
                            f"{exc.start} (TOML files are UTF-8)", source=src) from None
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}", source=src) from None
    except RecursionError:
        raise ScenarioError("not valid TOML: lists or tables nested too deeply (more than "
                            f"{limits.max_nesting} levels are refused)", source=src) from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        what = (f"an integer of more than {sys.get_int_max_str_digits()} digits"
                if "digits" in str(exc) else str(exc))
        raise ScenarioError(f"not valid TOML: {what}", source=src) from None


def load_scenario(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> Scenario:
    """Read and validate a TOML scenario file.

    Parameters
    ----------
    path : str or Path
    limits : Limits, optional
        Bounds on the input (file size, nesting, vertices, obstacles, ...).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the file and the key for every problem found.
    """
    path = Path(path)
    data = _read_toml(path, limits)
    try:
        return scenario_from_dict(data, source=str(path), base_dir=path.parent, limits=limits)
    except ScenarioError as exc:
        if exc.source is None:
            raise exc.with_source(str(path)) from None
        raise


def scenario_from_dict(
    data: Mapping[str, Any],
    *,
    source: str | None = None,
    base_dir: str | Path | None = None,
    tol: Tolerance = DEFAULT_TOL,
    limits: Limits = DEFAULT_LIMITS,
) -> Scenario:
    """Validate a parsed scenario mapping (the TOML format) into a :class:`Scenario`.

    Besides what TOML gives, values may be data as robotics code holds it
    (``docs/scenario.md``, "Data in memory"): ``workspace.boundary`` a shapely Polygon (its holes
    become obstacles) or a (k, 2) array; ``workspace.obstacles`` a shapely Polygon or
    MultiPolygon, an (n, k, 2) array, or a list of (k, 2) arrays and shapely polygons (holes
    kept); ``workspace.districts`` likewise (no holes); ``start`` and ``goal`` a sequence,
    array or :class:`State` ``[x, y, θ, w, h]`` with θ in **rad**; ``workspace.map`` an
    occupancy-grid object, handed to :func:`corral.maps.load_map_workspace` unchanged. Numbers
    may be NumPy scalars.

    Parameters
    ----------
    data : mapping
        As produced by ``tomllib``.
    source : str, optional
        Named in error messages.
    base_dir : path, optional
        Relative map and polygon file names are resolved against it.
    tol : Tolerance, optional
        Tolerances for cleaning and validating polygons, kept as :attr:`Scenario.tol`. Default:
        :data:`DEFAULT_TOL` scaled to the boundary's extent (:func:`scene_tolerance`), so that
        a scene in millimetres or in map coordinates is cleaned with the same relative
        tolerances.
    limits : Limits, optional
        Bounds on the input: nesting, vertices per polygon and in total, obstacles, districts,
        robots, the smallest slice, coordinates and lengths against the scene's extent.

    Raises
    ------
    ScenarioError
        Naming the key: unknown keys and tables (with the nearest valid key), missing or
        mistyped values, invalid geometry, values beyond ``limits``, a start or goal outside
        the boundary, in collision or outside the shape constraints.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"expected a table of tables, got {_show(data)}")
    _check_nesting(data, limits.max_nesting)
    _strict(data, SCENARIO_KEYS[""], "")
    given_tol = None if tol is DEFAULT_TOL else tol
    budget = _Budget(limits)
    top = _Reader(data)
    name = top.string("name", "scenario")
    ws = top.table("workspace")
    base = Path(base_dir) if base_dir is not None else Path(".")
    workspace, tol, length = _workspace(ws, base, tol, limits, budget)
    abstraction = _abstraction(top.table("abstraction"), limits, length)
    start, start_keys = _state(top, "start", limits)
    goal, goal_keys = _state(top, "goal", limits)
    costs = _costs(top.table("costs", required=False), length)
    group = _group(top.table("group", required=False), limits, length)
    _check_lookahead(group, start, top.key("group.lookahead"))
    # [control]: read by corral.control, validated here so that every command refuses it
    control = control_values(data.get("control", {}))
    for k in ("theta_scale", "goal_tolerance"):
        if k in control:
            _number(control[k], f"control.{k}", **length)
    scen = Scenario(name=name, workspace=workspace, abstraction=abstraction, start=start,
                    goal=goal, costs=costs, group=group, source=source, raw=_plain(data),
                    tolerance=given_tol)
    _check_state(scen, "start", start_keys)
    _check_state(scen, "goal", goal_keys)
    return scen


@dataclass
class _Obstacles:
    """Obstacle polygons and their holes as the ``[workspace]`` sources add them."""

    polygons: list[FloatArray] = field(default_factory=list)
    holes: list[tuple[FloatArray, ...]] = field(default_factory=list)

    def extend(self, polygons: Any, holes: Any) -> None:
        self.polygons.extend(polygons)
        self.holes.extend(holes)


def _workspace(ws: _Reader, base: Path, tol: Tolerance, limits: Limits, budget: _Budget
               ) -> tuple[Workspace, Tolerance, _Bound]:
    """The ``[workspace]`` table: the boundary (explicit or from a map), the obstacles (the
    boundary's holes, the map's, the listed ones, a polygon file's), clearance and districts;
    with the scene's tolerance (scaled to the boundary unless given) and the bound on lengths
    (``Limits.max_scene_ratio`` times the boundary's extent)."""
    obs = _Obstacles()
    if "map" not in ws.data:
        for k in _MAP_ONLY:
            if k in ws.data:
                raise ScenarioError(f"`{k}` is only read with `map` (an occupancy grid); "
                                    "remove it or add `map`", key=ws.key(k))
    boundary: FloatArray | None = None
    if "boundary" in ws.data:
        boundary, tol = _boundary(ws, tol, limits, budget, obs)
    if "map" in ws.data:
        boundary, tol = _map_obstacles(ws, base, boundary, tol, limits, budget, obs)
    if boundary is None:
        raise ScenarioError("missing key (give `boundary` or `map`)", key=ws.key("boundary"))
    scale = limits.max_scene_ratio * float(np.max(np.ptp(boundary, axis=0)))
    length: _Bound = {"max_abs": scale, "max_what": f" ({limits.max_scene_ratio:g} times the "
                                                    "boundary's extent, Limits.max_scene_ratio)"}
    _listed_obstacles(ws, base, tol, limits, budget, obs)
    clearance_m = ws.number("clearance", 0.0, nonneg=True, **length)
    max_obs = ws.integer("max_obstacles_per_district", 8, positive=True,
                         maximum=limits.max_obstacles, max_what=" (Limits.max_obstacles)")
    districts = _districts(ws, tol, limits, budget)
    workspace = Workspace(
        boundary=readonly(boundary),
        obstacles=tuple(readonly(o) for o in obs.polygons),
        obstacle_holes=tuple(tuple(readonly(h) for h in hs) for hs in obs.holes),
        districts=None if districts is None else tuple(readonly(p) for p in districts),
        clearance=clearance_m,
        max_obstacles_per_district=max_obs,
    )
    if districts is not None:
        _check_districts(workspace, ws.key("districts"), tol)
    return workspace, tol, length


def _boundary(ws: _Reader, tol: Tolerance, limits: Limits, budget: _Budget,
              obs: _Obstacles) -> tuple[FloatArray, Tolerance]:
    """``workspace.boundary`` (a ring, an array or one shapely polygon, whose holes become
    obstacles in ``obs``) and the scene tolerance scaled to it."""
    bkey = ws.key("boundary")
    bholes: list[Any] = []
    bv = ws.get("boundary")
    if isinstance(bv, BaseGeometry):
        parts = _geometry_parts(bv, bkey, budget)
        if len(parts) != 1:
            raise ScenarioError(f"a MultiPolygon of {len(parts)} parts: the workspace is one "
                                "polygon (pass one part, e.g. the largest; its holes become "
                                "obstacles)", key=bkey)
        bv, bholes, _ = parts[0]
    raw_boundary = _coords(bv, bkey, limits)
    tol = _scene_tol(raw_boundary, tol)
    boundary = _polygon(raw_boundary, bkey, tol, limits, budget)
    # a hole of the boundary is space the rectangle must avoid: an obstacle
    for j, h in enumerate(bholes):
        obs.extend([_polygon(h, f"{bkey}.interiors[{j}]", tol, limits, budget)], [()])
    return boundary, tol


def _map_obstacles(ws: _Reader, base: Path, boundary: FloatArray | None, tol: Tolerance,
                   limits: Limits, budget: _Budget, obs: _Obstacles
                   ) -> tuple[FloatArray, Tolerance]:
    """``workspace.map``: its obstacles into ``obs``; its boundary when none is given."""
    from .maps import load_map_workspace  # maps layer: optional, imported when asked

    map_boundary, map_obs, map_holes = load_map_workspace(ws.data, base, key_prefix=ws.prefix,
                                                          tol=tol, limits=limits)
    if boundary is None:
        boundary = map_boundary
        tol = _scene_tol(boundary, tol)
    budget.obstacles(len(obs.polygons) + len(map_obs), ws.key("map"))
    budget.vertices += sum(len(o) for o in map_obs)
    if budget.vertices > limits.max_total_vertices:
        raise ScenarioError(f"the map gives {budget.vertices} vertices, more than "
                            f"{limits.max_total_vertices} (Limits.max_total_vertices)",
                            key=ws.key("map"))
    obs.extend(map_obs, map_holes)
    return boundary, tol


def _listed_obstacles(ws: _Reader, base: Path, tol: Tolerance, limits: Limits, budget: _Budget,
                      obs: _Obstacles) -> None:
    """``workspace.obstacles`` and ``workspace.obstacles_file`` into ``obs``."""
    parts = _polygon_list(ws.get("obstacles", []), ws.key("obstacles"), "obstacles", budget,
                          limits.max_obstacles - len(obs.polygons), "max_obstacles")
    for part in parts:
        P, H = _with_holes(part, tol, budget)
        obs.extend([P], [H])
    if "obstacles_file" in ws.data:
        from .maps import load_obstacles_file

        fkey = ws.key("obstacles_file")
        f_obs, f_holes = load_obstacles_file(base / ws.string("obstacles_file"), key=fkey, tol=tol,
                                             limits=limits)
        budget.obstacles(len(obs.polygons) + len(f_obs), fkey)
        for P, H in zip(f_obs, f_holes, strict=True):
            budget.vertices_of(len(P) + sum(len(h) for h in H), fkey)
        obs.extend(f_obs, f_holes)


def _districts(ws: _Reader, tol: Tolerance, limits: Limits, budget: _Budget
               ) -> tuple[FloatArray, ...] | None:
    """``workspace.districts``: ``None`` for ``"auto"``, else convex polygons without holes."""
    d = ws.get("districts", "auto")
    dkey = ws.key("districts")
    if isinstance(d, str) and d == "auto":
        return None
    if isinstance(d, str) or (isinstance(d, list | tuple | np.ndarray) and len(d) == 0):
        raise ScenarioError('expected "auto" or a non-empty list of convex polygons', key=dkey)
    dparts = _polygon_list(d, dkey, "districts", budget, limits.max_districts, "max_districts")
    for _, rings, k in dparts:
        if rings:
            raise ScenarioError("a district has holes; districts are convex polygons", key=k)
    return tuple(_polygon(p, k, tol, limits, budget) for p, _, k in dparts)


def _abstraction(ab: _Reader, limits: Limits, length: _Bound) -> Abstraction:
    """The ``[abstraction]`` table: θ-slices (360 a multiple of ``slice_deg``, at least 3, at
    most ``360 / Limits.min_slice_deg``) and shape constraints with a set of positive area."""
    slice_deg = ab.number("slice_deg", positive=True)
    if slice_deg < limits.min_slice_deg:
        raise ScenarioError(f"slice_deg {slice_deg:g} is below {limits.min_slice_deg:g}, the "
                            f"finest slicing allowed (Limits.min_slice_deg: at most "
                            f"{360.0 / limits.min_slice_deg:g} slices)", key=ab.key("slice_deg"))
    n = 360.0 / slice_deg
    if abs(n - round(n)) > 1e-9 * n or slice_deg > 120.0:
        raise ScenarioError("360 must be a multiple of slice_deg, and slice_deg <= 120 (at least 3 "
                            f"slices); got {slice_deg!r}", key=ab.key("slice_deg"))
    turns = limits.max_scene_ratio
    scale = length["max_abs"]
    abstraction = Abstraction(
        slice_deg=slice_deg,
        slice_offset_deg=ab.number("slice_offset_deg", 0.0, max_abs=360.0 * turns,
                                   max_what=f" degrees ({turns:g} turns)"),
        width=ab.interval("width", finite=True, max_hi=scale, max_what=length["max_what"]),
        height=ab.interval("height", finite=True, max_hi=scale, max_what=length["max_what"]),
        w_plus_h=ab.interval("w_plus_h", [0.0, math.inf], positive=False),
    )
    if len(abstraction.shape_vertices) < 3:
        for k in ("width", "height"):
            lo, hi = getattr(abstraction, k)
            if lo == hi:
                raise ScenarioError(f"min equals max ({lo:g}): the shapes (w, h) form a set of "
                                    "zero area; give a range, e.g. [min, 1.01 * min]",
                                    key=ab.key(k))
        raise ScenarioError("the shape constraints (width, height, w_plus_h) leave no shape with "
                            "positive area", key=ab.key("w_plus_h"))
    return abstraction


def _costs(co: _Reader, length: _Bound) -> Costs:
    """The ``[costs]`` table."""
    return Costs(
        lateral=co.number("lateral", 1.0, nonneg=True),
        rotation=co.number("rotation", 1.0, nonneg=True),
        # string() returns str; with choices=COST_KINDS it is one of Costs.kind's literals
        kind=co.string("kind", "unit", COST_KINDS),  # type: ignore[arg-type]
        theta_scale=co.number("theta_scale", 1.0, positive=True, **length),
    )


def _optional_positive(gr: _Reader, k: str, **bound: Any) -> float | None:
    """``[group] k`` as a positive number, or ``None`` when absent."""
    return None if k not in gr.data else gr.number(k, positive=True, **bound)


def _group(gr: _Reader, limits: Limits, length: _Bound) -> Group:
    """The ``[group]`` table: robots, radius, controller and the robots' kinematics and limits
    (``max_turn_rate`` and ``lookahead`` for unicycles only; the look-ahead point must leave a
    disc of admissible velocities, docs/robots.md "Differential-drive robots")."""
    group = Group(
        robots=gr.integer("robots", 9, positive=True, maximum=limits.max_robots,
                          max_what=" (Limits.max_robots)"),
        radius=gr.number("radius", 0.15, positive=True, **length),
        controller=gr.string("controller", "formation", CONTROLLERS),
        kinematics=gr.string("kinematics", "holonomic", KINEMATICS),
        max_speed=_optional_positive(gr, "max_speed"),
        max_turn_rate=_optional_positive(gr, "max_turn_rate"),
        lookahead=_optional_positive(gr, "lookahead", **length),
    )
    if not group.unicycle:
        for k in ("max_turn_rate", "lookahead"):
            if k in gr.data:
                raise ScenarioError('only for kinematics = "unicycle" (holonomic robots turn '
                                    "freely and are driven at their centre)", key=gr.key(k))
    return group


def _check_lookahead(group: Group, start: State, key: str) -> None:
    """A unicycle's controlled point is ε ahead of its disc: the start rectangle must hold a
    disc of radius ``r + ε`` (docs/robots.md, "Differential-drive robots")."""
    if not group.unicycle:
        return
    need = 2.0 * (group.radius + group.lookahead_distance)
    if need >= min(start.w, start.h):
        eps = group.lookahead_distance
        raise ScenarioError(f"robots of radius {group.radius:g} m driven {eps:g} m ahead need a "
                            f"rectangle wider than 2 (r + ε) = {need:g} m; the start is "
                            f"{start.w:g} × {start.h:g} m", key=key)


def _plain(data: Any, key: str = "") -> Any:
    """Tables as dicts, lists as lists; other values (arrays, geometries, a map object) as
    given."""
    if key == "workspace.map":
        return data
    if isinstance(data, Mapping):
        return {k: _plain(v, f"{key}.{k}" if key else str(k)) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_plain(v, "-") for v in data]
    return data


def _check_state(scen: Scenario, which: str, keys: dict[str, str]) -> None:
    """The state's centre inside the boundary, its shape inside the shape constraints, its true
    rectangle at least the clearance from every obstacle and from the boundary."""
    s: State = getattr(scen, which)
    ws, ab = scen.workspace, scen.abstraction
    minx, miny, maxx, maxy = ws.boundary_polygon.bounds
    outside = (f"the {which} rectangle's centre ({s.x:g}, {s.y:g}) is outside the workspace "
               f"boundary (x in [{minx:g}, {maxx:g}], y in [{miny:g}, {maxy:g}])")
    if not minx <= s.x <= maxx:
        raise ScenarioError(outside, key=keys["x"])
    if not miny <= s.y <= maxy:
        raise ScenarioError(outside, key=keys["y"])
    if not shapely.intersects_xy(ws.boundary_polygon, s.x, s.y):
        raise ScenarioError(outside, key=keys["x"])
    if not ab.shape_ok(s.w, s.h, tol=scen.tol):
        raise ScenarioError(
            f"shape (width={s.w:g}, height={s.h:g}) violates the shape constraints "
            f"width {list(ab.width)}, height {list(ab.height)}, w_plus_h {list(ab.w_plus_h)}",
            key=keys["w"])
    gap = float(clearance(s.as_array()[None, :], ws.blocked)[0])
    # a gap of 0 is also an overlap: with clearance 0 touching is allowed, overlapping is not
    if gap < ws.clearance - scen.tol.feas or (
            gap <= 0 and bool(penetrates(s.as_array()[None, :], ws.blocked, scen.tol.feas)[0])):
        what = "collides with an obstacle or leaves the boundary" if gap <= 0 else (
            f"is only {gap:.4g} from an obstacle or the boundary; clearance is "
            f"{ws.clearance:g}")
        raise ScenarioError(f"the {which} rectangle {what}", key=keys["x"])


def _check_districts(ws: Workspace, key: str, tol: Tolerance) -> None:
    polys = [Polygon(p) for p in ws.districts or ()]
    for i, P in enumerate(ws.districts or ()):
        if not is_convex(P, tol=tol):
            raise ScenarioError("district is not convex", key=f"{key}[{i}]")
    area_tol = tol.feas * max(1.0, ws.boundary_polygon.length)
    # only pairs whose bounding boxes meet (a tree query): thousands of districts stay fast
    pairs = shapely.STRtree(polys).query(polys, predicate="intersects")
    for i, j in sorted({(int(a), int(b)) for a, b in pairs.T if a < b}):
        ov = polys[i].intersection(polys[j]).area
        if ov > area_tol:
            raise ScenarioError(f"districts {i + 1} and {j + 1} overlap (area {ov:.4g})",
                                key=key)
    union = shapely.union_all(polys)
    gap = ws.boundary_polygon.difference(union).area
    spill = union.difference(ws.boundary_polygon).area
    if gap > area_tol:
        raise ScenarioError(f"districts do not cover the boundary (uncovered area {gap:.4g})",
                            key=key)
    if spill > area_tol:
        raise ScenarioError(f"districts reach outside the boundary (area {spill:.4g})", key=key)
