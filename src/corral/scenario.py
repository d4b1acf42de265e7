"""Scenario files: TOML in, validated frozen dataclasses out.

The schema is a public interface (see ``docs/scenario.md``). :func:`load_scenario` reads a file;
:func:`scenario_from_dict` validates an already-parsed mapping. Every problem is reported as a
:class:`~corral.errors.ScenarioError` that names the file and the key.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.validation import explain_validity

from .errors import ScenarioError
from .geometry.hpoly import readonly
from .geometry.polygon import clean_ring, convex_pieces, halfplanes, is_convex
from .geometry.rect import blocked_region, clearance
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
]

FloatArray = NDArray[np.float64]
CONTROLLERS = ("formation", "voronoi", "navigation")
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
        return shapely.union_all(list(self.obstacle_polygons)) if self.obstacles else Polygon()

    @cached_property
    def free(self) -> Polygon | MultiPolygon:
        """The boundary's inside minus the obstacles: where a point may be."""
        return self.boundary_polygon.difference(self.obstacle_union)

    @cached_property
    def blocked(self):
        """Obstacles and the outside of the boundary, as one prepared shapely geometry."""
        return blocked_region(self.boundary_polygon, list(self.obstacle_polygons))

    @cached_property
    def hull_rows(self) -> tuple[FloatArray, FloatArray]:
        """Half-planes ``G p <= e`` of the boundary's convex hull."""
        hull = self.boundary_polygon.convex_hull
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
        S = shapely.box(W0, H0, W1, H1)
        # the band lo <= w + h <= hi, clipped to a square that holds the box
        big = 2.0 * (W1 + H1 + 1.0)
        top = min(hi, 2.0 * big)
        band = Polygon([(lo - big, big), (big, lo - big), (big, top - big), (top - big, big)])
        S = S.intersection(band)
        if S.is_empty or S.area <= 0:
            return readonly(np.zeros((0, 2)))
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
    """

    robots: int = 9
    radius: float = 0.15
    controller: str = "formation"


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything corral needs to plan: workspace, abstraction, start, goal, costs, group."""

    name: str
    workspace: Workspace
    abstraction: Abstraction
    start: State
    goal: State
    costs: Costs = field(default_factory=Costs)
    group: Group = field(default_factory=Group)
    source: str | None = None
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @cached_property
    def tol(self) -> Tolerance:
        """Tolerances scaled to this scene (:func:`scene_tolerance` of the boundary)."""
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
        }, sort_keys=True).encode())
        return h.hexdigest()

    def with_(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced (``start``, ``goal``, ``costs`` ...)."""
        return replace(self, **changes)


# --------------------------------------------------------------------------------------------
# parsing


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
            return _Reader({}, self.key(k) + ".")
        v = self.data[k]
        if not isinstance(v, Mapping):
            raise ScenarioError(f"expected a table, got {type(v).__name__}", key=self.key(k))
        return _Reader(v, self.key(k) + ".")

    def get(self, k: str, default: Any = ...) -> Any:
        if k not in self.data:
            if default is ...:
                raise ScenarioError("missing key", key=self.key(k))
            return default
        return self.data[k]

    def number(self, k: str, default: Any = ..., *, positive: bool = False,
               nonneg: bool = False) -> float:
        v = self.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ScenarioError(f"expected a number, got {v!r}", key=self.key(k))
        v = float(v)
        if not math.isfinite(v):
            raise ScenarioError(f"expected a finite number, got {v!r}", key=self.key(k))
        if positive and not v > 0:
            raise ScenarioError(f"must be > 0, got {v!r}", key=self.key(k))
        if nonneg and v < 0:
            raise ScenarioError(f"must be >= 0, got {v!r}", key=self.key(k))
        return v

    def integer(self, k: str, default: Any = ..., *, positive: bool = False) -> int:
        v = self.get(k, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ScenarioError(f"expected an integer, got {v!r}", key=self.key(k))
        if positive and v <= 0:
            raise ScenarioError(f"must be > 0, got {v!r}", key=self.key(k))
        return int(v)

    def string(self, k: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.get(k, default)
        if not isinstance(v, str):
            raise ScenarioError(f"expected a string, got {v!r}", key=self.key(k))
        if choices is not None and v not in choices:
            raise ScenarioError(f"must be one of {', '.join(choices)}; got {v!r}", key=self.key(k))
        return v

    def interval(self, k: str, default: Any = ..., *, positive: bool = True,
                 finite: bool = False) -> tuple[float, float]:
        v = self.get(k, default)
        if (not isinstance(v, list | tuple) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int | float) for x in v)):
            raise ScenarioError(f"expected [min, max], got {v!r}", key=self.key(k))
        lo, hi = float(v[0]), float(v[1])
        if math.isnan(lo) or math.isnan(hi) or not math.isfinite(lo):
            raise ScenarioError(f"bounds must be numbers with a finite minimum, got {v!r}",
                                key=self.key(k))
        if finite and not math.isfinite(hi):
            raise ScenarioError(f"maximum must be finite, got {hi!r}", key=self.key(k))
        if positive and not lo > 0:
            raise ScenarioError(f"minimum must be > 0, got {lo!r}", key=self.key(k))
        if hi < lo:
            raise ScenarioError(f"max {hi!r} is below min {lo!r}", key=self.key(k))
        return lo, hi


def _coords(v: Any, key: str) -> FloatArray:
    try:
        P = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError("expected a list of [x, y] pairs", key=key) from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise ScenarioError("expected a list of [x, y] pairs", key=key)
    if not np.all(np.isfinite(P)):
        raise ScenarioError("coordinates must be finite", key=key)
    return P


def _polygon(v: Any, key: str, tol: Tolerance) -> FloatArray:
    """A validated polygon: closing, repeated and collinear vertices removed (within
    ``tol.feas``), counter-clockwise whatever the given orientation.

    Rejected (ScenarioError naming ``key``): fewer than 3 distinct vertices; all vertices on
    one line (zero area); self-intersecting or self-touching rings (shapely's reason); a ring
    whose mean thickness (area / half the perimeter) is at most ``tol.feas``.
    """
    P = clean_ring(_coords(v, key), tol=tol)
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


def _state(r: _Reader) -> State:
    return State(
        x=r.number("x"),
        y=r.number("y"),
        theta=math.radians(r.number("theta_deg", 0.0)),
        w=r.number("width", positive=True),
        h=r.number("height", positive=True),
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the file and the key for every problem found.
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ScenarioError("file not found", source=str(path)) from None
    except IsADirectoryError:
        raise ScenarioError("is a directory, not a scenario file", source=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}", source=str(path)) from None
    try:
        return scenario_from_dict(data, source=str(path), base_dir=path.parent)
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
) -> Scenario:
    """Validate a parsed scenario mapping (the TOML schema) into a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        As produced by ``tomllib``.
    source : str, optional
        Named in error messages.
    base_dir : path, optional
        Relative map and polygon file names are resolved against it.
    tol : Tolerance, optional
        Tolerances for cleaning and validating polygons. Default: :data:`DEFAULT_TOL` scaled
        to the boundary's extent (the rule of :attr:`Scenario.tol`), so that a scene in
        millimetres or in map coordinates is cleaned with the same relative tolerances.
    """
    top = _Reader(data)
    name = top.string("name", "scenario")
    ws = top.table("workspace")
    base = Path(base_dir) if base_dir is not None else Path(".")

    # ---- workspace geometry: explicit polygons, an occupancy map, or a polygon file
    obstacles: list[FloatArray] = []
    holes: list[tuple[FloatArray, ...]] = []
    boundary: FloatArray | None = None
    if "boundary" in ws.data:
        raw_boundary = _coords(ws.get("boundary"), ws.key("boundary"))
        tol = _scene_tol(raw_boundary, tol)
        boundary = _polygon(raw_boundary, ws.key("boundary"), tol)
    if "map" in ws.data:
        from .maps import load_map_workspace  # maps layer: optional, imported when asked

        map_boundary, map_obs, map_holes = load_map_workspace(ws.data, base,
                                                              key_prefix=ws.prefix, tol=tol)
        if boundary is None:
            boundary = map_boundary
            tol = _scene_tol(boundary, tol)
        obstacles.extend(map_obs)
        holes.extend(map_holes)
    if boundary is None:
        raise ScenarioError("missing key (give `boundary` or `map`)", key=ws.key("boundary"))
    raw_obs = ws.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError("expected a list of polygons", key=ws.key("obstacles"))
    for i, o in enumerate(raw_obs):
        obstacles.append(_polygon(o, f"{ws.key('obstacles')}[{i}]", tol))
        holes.append(())
    if "obstacles_file" in ws.data:
        from .maps import load_obstacles_file

        f_obs, f_holes = load_obstacles_file(base / ws.string("obstacles_file"),
                                             key=ws.key("obstacles_file"), tol=tol)
        obstacles.extend(f_obs)
        holes.extend(f_holes)
    clearance_m = ws.number("clearance", 0.0, nonneg=True)
    max_obs = ws.integer("max_obstacles_per_district", 8, positive=True)

    d = ws.get("districts", "auto")
    districts: tuple[FloatArray, ...] | None
    if d == "auto":
        districts = None
    elif isinstance(d, list) and d:
        districts = tuple(_polygon(p, f"{ws.key('districts')}[{i}]", tol) for i, p in enumerate(d))
    else:
        raise ScenarioError('expected "auto" or a non-empty list of convex polygons',
                            key=ws.key("districts"))

    workspace = Workspace(
        boundary=readonly(boundary),
        obstacles=tuple(readonly(o) for o in obstacles),
        obstacle_holes=tuple(tuple(readonly(h) for h in hs) for hs in holes),
        districts=None if districts is None else tuple(readonly(p) for p in districts),
        clearance=clearance_m,
        max_obstacles_per_district=max_obs,
    )
    if districts is not None:
        _check_districts(workspace, ws.key("districts"), tol)

    # ---- abstraction
    ab = top.table("abstraction")
    slice_deg = ab.number("slice_deg", positive=True)
    n = 360.0 / slice_deg
    if abs(n - round(n)) > 1e-9 * n or slice_deg > 120.0:
        raise ScenarioError("360 must be a multiple of slice_deg, and slice_deg <= 120 (at least 3 "
                            f"slices); got {slice_deg!r}", key=ab.key("slice_deg"))
    abstraction = Abstraction(
        slice_deg=slice_deg,
        slice_offset_deg=ab.number("slice_offset_deg", 0.0),
        width=ab.interval("width", finite=True),
        height=ab.interval("height", finite=True),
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

    # ---- start and goal
    start = _state(top.table("start"))
    goal = _state(top.table("goal"))

    co = top.table("costs", required=False)
    costs = Costs(
        lateral=co.number("lateral", 1.0, nonneg=True),
        rotation=co.number("rotation", 1.0, nonneg=True),
        kind=co.string("kind", "unit", COST_KINDS),  # type: ignore[arg-type]
        theta_scale=co.number("theta_scale", 1.0, positive=True),
    )
    gr = top.table("group", required=False)
    group = Group(
        robots=gr.integer("robots", 9, positive=True),
        radius=gr.number("radius", 0.15, positive=True),
        controller=gr.string("controller", "formation", CONTROLLERS),
    )
    scen = Scenario(name=name, workspace=workspace, abstraction=abstraction, start=start,
                    goal=goal, costs=costs, group=group, source=source, raw=_plain(data))
    for which in ("start", "goal"):
        _check_state(scen, which)
    return scen


def _plain(data: Any) -> Any:
    if isinstance(data, Mapping):
        return {k: _plain(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_plain(v) for v in data]
    return data


def _check_state(scen: Scenario, which: str) -> None:
    s: State = getattr(scen, which)
    ab = scen.abstraction
    if not ab.shape_ok(s.w, s.h, tol=scen.tol):
        raise ScenarioError(
            f"shape (width={s.w:g}, height={s.h:g}) violates the shape constraints "
            f"width {list(ab.width)}, height {list(ab.height)}, w_plus_h {list(ab.w_plus_h)}",
            key=f"{which}.width")
    gap = float(clearance(s.as_array()[None, :], scen.workspace.blocked)[0])
    if gap < scen.workspace.clearance - scen.tol.feas:
        what = "collides with an obstacle or leaves the boundary" if gap <= 0 else (
            f"is only {gap:.4g} from an obstacle or the boundary; clearance is "
            f"{scen.workspace.clearance:g}")
        raise ScenarioError(f"the {which} rectangle {what}", key=f"{which}.x")


def _check_districts(ws: Workspace, key: str, tol: Tolerance) -> None:
    polys = [Polygon(p) for p in ws.districts or ()]
    for i, P in enumerate(ws.districts or ()):
        if not is_convex(P, tol=tol):
            raise ScenarioError("district is not convex", key=f"{key}[{i}]")
    area_tol = tol.feas * max(1.0, ws.boundary_polygon.length)
    for i in range(len(polys)):
        for j in range(i + 1, len(polys)):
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
