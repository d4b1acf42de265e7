"""Why there is no path: where the start's component ends, what blocks, and whether a finer
θ-slice would help (docs/explain.md).

Three questions, answered from the planning result and exact workspace geometry (shapely):

1. *Where does the start's component end?* The districts its cells' centres lie in, and the
   *frontier doorways*: boundaries shared by a reached and an unreached district.
2. *Which passage blocks, and how narrow is it?* Let ``s_min`` be the smallest side (w or h)
   the shape rows allow and ``m`` the clearance. A rectangle with sides ``≥ s_min`` that keeps
   ``m`` from every obstacle contains the disc of radius ``s_min / 2`` around its centre, so its
   centre keeps ``ρ = s_min / 2 + m`` from everything blocked. Every collision-free motion
   therefore moves the centre inside the eroded free space ``F_ρ = {p : dist(p, blocked) ≥ ρ}``.
   If the start and goal centres lie in different parts of ``F_ρ``, no motion at all exists:
   the geometry closes the way, and no slice width can open it. The passage itself is the
   bottleneck of the widest way: the largest ``ρ*`` keeping the two centres connected in
   ``F_ρ*`` (bisection), located where the start's part of ``F_ρ`` is closest to the rest just
   above ``ρ*``; its width is measured exactly as the distance between the two convex obstacle
   pieces on either side. The group would need a side ``≤ width − 2 m`` there.
3. *Would a finer slice help?* When the width does not block, the cells of the over-approximated
   boxes may still not connect. The C-space is rebuilt at ``slice_deg / f`` for the given
   factors (keeping the old slice middles as middles), on the districts that meet the start's
   part of ``F_ρ`` (no route can use any other), and planned again. A route there is a route of
   the full C-space at that slice width.

The erosion uses shapely's buffer, whose arcs are chords inside the true circles: the computed
``F_ρ`` contains the exact one, so "disconnected" is never claimed wrongly by the discretisation.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from ..cspace.build import build_cspace
from ..errors import GeometryError, NoPathCertificate, NoPathError
from ..geometry.hpoly import readonly
from ..geometry.polygon import clean_ring, halfplanes
from ..scenario import Scenario
from ..tolerance import Tolerance
from .graph import CellGraph, build_graph
from .plan import plan_route

__all__ = ["Doorway", "Passage", "Refinement", "GroupCause", "Explanation", "explain_no_path",
           "bottleneck", "min_side"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: Segments per quarter circle of shapely's buffer arcs in the erosion. A discretisation of
#: circles, not a tolerance: chords lie inside the true arcs, so the eroded set is a superset of
#: the exact one (by at most ρ (1 - cos(π / 128)) ≈ 3e-4 ρ across).
QUAD_SEGS = 32

#: Bisection on ρ* stops at this relative width: it only locates the bottleneck (its width is
#: then measured exactly from the obstacle pieces).
PINCH_REL = 1e-3
#: Slivers of ``F_lo \\ F_hi`` along the boundaries are at most ``hi - lo`` thick; the neck is
#: what stays after removing ``F_hi`` grown by this many times ``hi - lo``.
NECK_MARGIN = 4.0

Verdict = Literal["group", "geometry", "slices", "unknown"]


@dataclass(frozen=True, eq=False)
class Doorway:
    """A boundary shared by two districts.

    Attributes
    ----------
    districts : (int, int)
        District numbers (1-based); for a frontier doorway the first is reached by the start's
        component and the second is not.
    segment : (2, 2) ndarray
        End points of the shared boundary, world frame, m.
    open_width : float
        Length of its part not inside an obstacle, m (what a point could cross).
    disc_fits : bool
        Whether a centre on it can keep ``ρ = s_min / 2 + m`` from everything blocked.
    """

    districts: tuple[int, int]
    segment: FloatArray
    open_width: float
    disc_fits: bool

    @property
    def name(self) -> str:
        return f"{self.districts[0]}|{self.districts[1]}"

    def to_dict(self) -> dict[str, Any]:
        return {"districts": list(self.districts), "segment": self.segment.tolist(),
                "open_width": self.open_width, "disc_fits": self.disc_fits}


@dataclass(frozen=True, eq=False)
class Passage:
    """The bottleneck of the widest way between the start and goal centres.

    Attributes
    ----------
    segment : (2, 2) ndarray
        The shortest segment between the two obstacle pieces that form it, m.
    width : float
        Its length: the free width of the passage, m.
    point : (2,) ndarray
        Where the eroded free space pinches (approximately the segment's middle), m.
    district : int or None
        The district containing ``point``.
    doorway : (int, int) or None
        The frontier doorway nearest ``point``, when within the box's reach of it.
    doorway_distance : float
        Distance from ``point`` to that doorway, m (``inf`` when none).
    needed_side : float
        ``width − 2 m``: the group's narrower side must be at most this to pass, m.
    min_side : float
        The smallest side the shape rows allow, m.
    """

    segment: FloatArray
    width: float
    point: FloatArray
    district: int | None
    doorway: tuple[int, int] | None
    doorway_distance: float
    needed_side: float
    min_side: float

    @property
    def too_narrow(self) -> bool:
        """The group cannot shrink enough to pass (``needed_side < min_side``)."""
        return self.needed_side < self.min_side

    def to_dict(self) -> dict[str, Any]:
        return {"segment": self.segment.tolist(), "width": self.width,
                "point": self.point.tolist(), "district": self.district,
                "doorway": None if self.doorway is None else list(self.doorway),
                "doorway_distance": self.doorway_distance,
                "needed_side": self.needed_side, "min_side": self.min_side,
                "too_narrow": self.too_narrow}


@dataclass(frozen=True)
class Refinement:
    """The finer-slice check: the C-space rebuilt at finer slices on the involved districts.

    Attributes
    ----------
    tried : tuple of (slice_deg, slice_offset_deg, cells)
        Every rebuild, in order (degrees; cells built).
    opened : (slice_deg, slice_offset_deg) or None
        The coarsest slice width tried that gives a path.
    districts : tuple of int
        The districts rebuilt (numbers of the original scenario).
    seconds : float
        Time spent, s.
    skipped : str or None
        Why the check did not run.
    """

    tried: tuple[tuple[float, float, int], ...] = ()
    opened: tuple[float, float] | None = None
    districts: tuple[int, ...] = ()
    seconds: float = 0.0
    skipped: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"tried": [{"slice_deg": d, "slice_offset_deg": o, "cells": c}
                          for d, o, c in self.tried],
                "opened": None if self.opened is None else
                {"slice_deg": self.opened[0], "slice_offset_deg": self.opened[1]},
                "districts": list(self.districts), "seconds": self.seconds,
                "skipped": self.skipped}


@dataclass(frozen=True)
class GroupCause:
    """The group's part in a "no path" answer.

    Attributes
    ----------
    rows : str
        The group, its grid and the rows it added, in words.
    user_route : bool
        With the scenario's own shape rows a route exists: the group's rows removed every one.
    """

    rows: str
    user_route: bool

    def to_dict(self) -> dict[str, Any]:
        return {"rows": self.rows, "user_route": self.user_route}


@dataclass(frozen=True, eq=False)
class Explanation:
    """Why there is no path, in numbers (``to_dict``) and words (``text``).

    Attributes
    ----------
    reason : str
        The certificate's reason (``disconnected``, ``start_uncovered``, ``goal_uncovered``).
    start_component_size, goal_component_size : int
        Cells in the start's and the goal's components.
    start_districts, goal_districts : tuple of int
        Districts reached by each component.
    num_districts : int
    frontier : tuple of Doorway
        Doorways (shared district boundaries not wholly inside obstacles) between a district
        the start's component reaches and one it does not.
    slice_deg, slice_offset_deg : float
        The scenario's slices, degrees.
    min_side : float
        Smallest side the shape rows allow, m.
    clearance : float
        m.
    disc_radius : float
        ``ρ = min_side / 2 + clearance``, m.
    separated : bool
        The start and goal centres lie in different parts of the free space even for a point.
    geometry_blocks : bool
        No collision-free motion of any allowed rectangle joins start and goal (proof: the
        centres are in different parts of ``F_ρ``).
    passage : Passage or None
        The bottleneck of the widest way, when it is narrower than the start and goal spots.
    refinement : Refinement or None
    footprint, goal_footprint : shapely geometry
        Union of the centre projections of the start's (goal's) component's cells, m.
    verdict : {"group", "geometry", "slices", "unknown"}
        ``group``: the rows the robot group needs close the way (the scenario's rows alone
        leave a route); ``geometry``: the geometry closes the way; ``slices``: a finer slice
        opens it; ``unknown``: neither shown.
    group : GroupCause or None
        Set when the group's rows tightened the scenario's.
    """

    reason: str
    start_component_size: int
    goal_component_size: int
    start_districts: tuple[int, ...]
    goal_districts: tuple[int, ...]
    num_districts: int
    frontier: tuple[Doorway, ...]
    slice_deg: float
    slice_offset_deg: float
    min_side: float
    clearance: float
    disc_radius: float
    separated: bool
    geometry_blocks: bool
    passage: Passage | None
    refinement: Refinement | None
    footprint: BaseGeometry
    goal_footprint: BaseGeometry
    group: GroupCause | None = None

    @property
    def verdict(self) -> Verdict:
        if self.group is not None and self.group.user_route:
            return "group"
        if self.geometry_blocks:
            return "geometry"
        if self.refinement is not None and self.refinement.opened is not None:
            return "slices"
        return "unknown"

    @property
    def finer_slice_helps(self) -> bool | None:
        """True: a finer slice opens it; False: the geometry closes it; None: not known."""
        return {"group": False, "geometry": False, "slices": True,
                "unknown": None}[self.verdict]

    def doorway(self, a: int, b: int) -> Doorway | None:
        """The frontier doorway between districts ``a`` and ``b`` (either order), if any."""
        for d in self.frontier:
            if set(d.districts) == {a, b}:
                return d
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "finer_slice_helps": self.finer_slice_helps,
            "reason": self.reason,
            "start_component_size": self.start_component_size,
            "goal_component_size": self.goal_component_size,
            "start_districts": list(self.start_districts),
            "goal_districts": list(self.goal_districts),
            "districts": self.num_districts,
            "frontier_doorways": [d.to_dict() for d in self.frontier],
            "slice_deg": self.slice_deg,
            "slice_offset_deg": self.slice_offset_deg,
            "min_side": self.min_side,
            "clearance": self.clearance,
            "disc_radius": self.disc_radius,
            "separated": self.separated,
            "geometry_blocks": self.geometry_blocks,
            "passage": None if self.passage is None else self.passage.to_dict(),
            "refinement": None if self.refinement is None else self.refinement.to_dict(),
            "footprint_area": float(self.footprint.area),
            "goal_footprint_area": float(self.goal_footprint.area),
            "group": None if self.group is None else self.group.to_dict(),
            "text": self.text,
        }

    @cached_property
    def text(self) -> str:
        """The explanation in words (a few sentences, one per line)."""
        lines = ["No path from the start to the goal."]
        dl = _district_list
        if self.reason == "start_uncovered":
            lines.append("The start state lies in no cell: the over-approximating box of its "
                         f"{self.slice_deg:g}° θ-slice does not fit where the start is.")
        elif self.reason == "goal_uncovered":
            lines.append("The goal state lies in no cell: the over-approximating box of its "
                         f"{self.slice_deg:g}° θ-slice does not fit where the goal is.")
        if self.start_component_size:
            lines.append(
                f"The start's component ({self.start_component_size} cells) reaches "
                f"{dl(self.start_districts)} of {self.num_districts}; the goal's "
                f"({self.goal_component_size} cells) reaches {dl(self.goal_districts)}.")
        if self.frontier:
            doors = ", ".join(
                f"{d.name} ({d.open_width:.3f} m open"
                + ("" if d.disc_fits else ", too narrow for the group") + ")"
                for d in self.frontier[:10])
            if len(self.frontier) > 10:
                doors += f" and {len(self.frontier) - 10} more"
            lines.append(f"It reaches doorway{'s' if len(self.frontier) > 1 else ''} {doors} "
                         "but crosses none.")
        p = self.passage
        if self.separated:
            lines.append("The start and the goal lie in separate parts of the workspace: no "
                         "opening joins them, even for a point.")
        elif p is not None:
            where = _where(p)
            a, b = p.segment
            span = f"between ({a[0]:.3f}, {a[1]:.3f}) and ({b[0]:.3f}, {b[1]:.3f})"
            if p.too_narrow:
                lines.append(
                    f"The passage that blocks is {where}, {span}: {p.width:.3f} m wide. With "
                    f"clearance {self.clearance:g} m the group would need a side (w or h) "
                    f"≤ {p.needed_side:.3f} m there; its shape rows let it shrink only to "
                    f"{p.min_side:.3f} m.")
            else:
                lines.append(
                    f"The narrowest passage on the widest way is {where}, {span}: "
                    f"{p.width:.3f} m wide. A group with a side ≤ {p.needed_side:.3f} m fits "
                    f"across it (the shape rows allow {p.min_side:.3f} m): its width does not "
                    "block.")
        else:
            lines.append("No passage on the way is narrower than the start's and the goal's "
                         "spots.")
        r = self.refinement
        g = self.group
        if g is not None and g.user_route:
            lines.append(
                f"The robot group closes it: {g.rows}. Those rows remove every route; with "
                "the scenario's rows alone a route exists (the robots' spacing would not be "
                "guaranteed on it). Fewer or smaller robots, or looser shape rows, open it.")
        elif g is not None:
            lines.append(f"The robot group's rows were added ({g.rows}); the scenario's rows "
                         "alone leave no route either.")
        if self.verdict == "group":
            pass
        elif self.verdict == "geometry":
            lines.append(
                "A finer slice_deg cannot help: the geometry closes it (no path of the centre "
                f"keeps {self.disc_radius:.3f} m, half the smallest side plus the clearance, "
                "from every obstacle).")
        elif self.verdict == "slices":
            assert r is not None and r.opened is not None
            lines.append(
                f"A finer slice_deg would open it: with slice_deg = {r.opened[0]:g}° "
                f"(slice_offset_deg = {r.opened[1]:g}°) there is a path (districts "
                f"{_nums(r.districts)} rebuilt). The θ-slice over-approximation, not the "
                f"geometry, closes it at {self.slice_deg:g}°.")
        elif r is not None and r.skipped:
            lines.append(f"Finer slices were not tried: {r.skipped}.")
        elif r is not None and r.tried:
            lines.append(
                f"Finer slices down to {r.tried[-1][0]:g}° did not open it (districts "
                f"{_nums(r.districts)} rebuilt). Not proven blocked: the group's length at a "
                "turn, or the over-approximation at a still finer slice, may close it.")
        return "\n".join(lines)


def _nums(xs: Sequence[int], limit: int = 10) -> str:
    """``1, 2, 3``; long lists shortened to their first ``limit`` numbers and the count."""
    if not xs:
        return "none"
    if len(xs) > limit:
        return ", ".join(str(x) for x in xs[:limit]) + f", ... ({len(xs)} in all)"
    return ", ".join(str(x) for x in xs)


def _district_list(xs: Sequence[int]) -> str:
    if not xs:
        return "no district"
    return f"district{'s' if len(xs) > 1 else ''} {_nums(xs)}"


def _where(p: Passage) -> str:
    door = None if p.doorway is None else f"{p.doorway[0]}|{p.doorway[1]}"
    if door is not None and p.doorway_distance <= 0.5 * p.width:
        return f"at doorway {door}"
    inside = f"inside district {p.district}" if p.district is not None else "on the way"
    return inside if door is None else f"{inside}, beyond doorway {door}"


# --------------------------------------------------------------------------------------------
# geometry


def min_side(scenario: Scenario) -> float:
    """The smallest side (w or h, m) any shape allowed by the shape rows has.

    ``min(w, h)`` is concave, so its minimum over the shape polygon is at a vertex.
    """
    V = scenario.abstraction.shape_vertices
    return float(np.min(V))


def _blocked_pieces(scenario: Scenario, obstacles: Sequence[FloatArray]) -> list[Polygon]:
    """Convex pieces whose union is everything blocked near the workspace: the convex obstacle
    pieces (which include the boundary's hull minus the boundary) and, for every hull edge, a
    slab outside it."""
    ws = scenario.workspace
    hull_polygon = ws.boundary_polygon.convex_hull
    assert isinstance(hull_polygon, Polygon)  # the boundary has positive area
    hull = clean_ring(np.asarray(hull_polygon.exterior.coords))
    G, _ = halfplanes(hull)
    big = 10.0 * ws.length_scale
    out = [Polygon(o) for o in obstacles]
    for i in range(len(hull)):
        a, b = hull[i], hull[(i + 1) % len(hull)]
        out.append(Polygon([a, b, b + big * G[i], a + big * G[i]]))
    return out


class _Erosion:
    """The free space of a point and its erosions ``F_ρ``, with part lookup."""

    def __init__(self, scenario: Scenario):
        ws = scenario.workspace
        self.tol = scenario.tol
        self.free = ws.free
        self._cache: dict[float, list[BaseGeometry]] = {}

    def parts(self, rho: float) -> list[BaseGeometry]:
        if rho not in self._cache:
            g = self.free if rho <= 0 else self.free.buffer(-rho, quad_segs=QUAD_SEGS)
            self._cache[rho] = [p for p in shapely.get_parts(g) if not p.is_empty]
        return self._cache[rho]

    def part_of(self, rho: float, xy: FloatArray) -> int | None:
        """Index of the part of ``F_ρ`` holding the point (within ``tol.min_radius``)."""
        parts = self.parts(rho)
        if not parts:
            return None
        d = shapely.distance(np.asarray(parts, dtype=object), Point(xy))
        i = int(np.argmin(d))
        return i if d[i] <= self.tol.min_radius else None

    def connected(self, rho: float, a: FloatArray, b: FloatArray) -> bool:
        i, j = self.part_of(rho, a), self.part_of(rho, b)
        return i is not None and i == j


def _pinch(er: _Erosion, a: FloatArray, b: FloatArray, rho_cap: float,
           ) -> tuple[float, FloatArray] | None:
    """The bottleneck radius ``ρ*`` of the widest way from ``a`` to ``b`` and a point in the
    bottleneck, or None when the way is at least ``rho_cap`` wide everywhere (or there is none).

    Bisection brackets ``ρ*`` in ``[lo, hi]``. The neck is what ``F_lo`` has and ``F_hi`` lacks,
    away from ``F_hi`` (the rest of ``F_lo \\ F_hi`` is a sliver at most ``hi - lo`` thick along
    every boundary), and near both the start's part of ``F_hi`` and the parts it was joined to.
    """
    if er.connected(rho_cap, a, b) or not er.connected(0.0, a, b):
        return None
    lo, hi = 0.0, rho_cap
    while hi - lo > max(er.tol.min_radius, PINCH_REL * hi):
        mid = 0.5 * (lo + hi)
        if er.connected(mid, a, b):
            lo = mid
        else:
            hi = mid
    eps = hi - lo
    parts_hi = er.parts(hi)
    s, w = er.part_of(hi, a), er.part_of(lo, a)
    if s is None or w is None:
        return None
    whole = er.parts(lo)[w]
    others = [p for i, p in enumerate(parts_hi)
              if i != s and whole.intersects(p.representative_point())]
    if not others:
        return None
    mine, rest = parts_hi[s], shapely.union_all(others)
    cover = shapely.union_all(parts_hi).buffer(NECK_MARGIN * eps, quad_segs=QUAD_SEGS)
    necks = [g for g in shapely.get_parts(whole.difference(cover))
             if g.distance(mine) <= 2 * NECK_MARGIN * eps
             and g.distance(rest) <= 2 * NECK_MARGIN * eps]
    if necks:
        neck = max(necks, key=lambda g: g.area)
        return lo, np.asarray(neck.representative_point().coords[0])
    line = shapely.shortest_line(mine, rest)  # fallback: the gap between the two sides
    return lo, np.asarray(line.coords).mean(axis=0)


def _passage_width(pieces: Sequence[Polygon], point: FloatArray, tol: Tolerance,
                   ) -> tuple[float, FloatArray] | None:
    """Exact width at ``point``: the distance between its nearest blocked piece and the
    nearest piece on the opposite side, and the shortest segment between them."""
    pt = Point(point)
    arr = np.asarray(pieces, dtype=object)
    d = shapely.distance(arr, pt)
    near = [np.asarray(shapely.shortest_line(pt, q).coords)[1] for q in pieces]
    i = int(np.argmin(d))
    u = near[i] - point
    opposite = [j for j in range(len(pieces)) if float((near[j] - point) @ u) < 0.0]
    if not opposite:
        return None
    j = min(opposite, key=lambda k: d[k])
    width = float(shapely.distance(pieces[i], pieces[j]))
    # draw the width through the point when that is the narrowest segment (parallel faces,
    # two corners); else the shortest segment between the two pieces
    seg = np.array([near[i], near[j]])
    if abs(float(np.linalg.norm(seg[1] - seg[0])) - width) > tol.feas:
        seg = np.asarray(shapely.shortest_line(pieces[i], pieces[j]).coords)
    return width, seg


def bottleneck(scenario: Scenario, a: ArrayLike, b: ArrayLike, *,
               erosion: _Erosion | None = None) -> tuple[float, FloatArray, FloatArray] | None:
    """The narrowest place on the widest way between two points of the free workspace.

    Parameters
    ----------
    scenario : Scenario
        Its boundary and obstacles (clearance not included).
    a, b : (2,) array_like
        Two points, m (e.g. the start and goal centres).

    Returns
    -------
    (width, segment, point) or None
        ``width`` (m): the exact distance between the two convex obstacle pieces on either
        side; ``segment`` (2, 2): a segment of that length across the passage; ``point`` (2,):
        where the free space pinches. None when no place on the way is narrower than twice
        the distance from ``a`` or ``b`` to the nearest obstacle, or ``a`` and ``b`` are not
        connected at all.
    """
    er = erosion if erosion is not None else _Erosion(scenario)
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    blocked = scenario.workspace.blocked
    rho_cap = min(float(shapely.distance(blocked, Point(a))),
                  float(shapely.distance(blocked, Point(b)))) - scenario.tol.min_radius
    pinch = _pinch(er, a, b, rho_cap)
    if pinch is None:
        return None
    p = pinch[1]
    got = _passage_width(_blocked_pieces(scenario, scenario.workspace.convex_obstacles), p,
                         scenario.tol)
    if got is None:
        return None
    return got[0], readonly(got[1]), readonly(p)


def _doorways(districts: Sequence[FloatArray], obstacles: BaseGeometry, fit: BaseGeometry,
              tol) -> list[Doorway]:
    polys = [Polygon(d) for d in districts]
    tree = shapely.STRtree(polys)
    out = []
    for i, P in enumerate(polys):
        for j in sorted(int(x) for x in tree.query(P, predicate="intersects")):
            if j <= i:
                continue
            inter = P.intersection(polys[j])
            lines = [g for g in shapely.get_parts(inter) if g.geom_type == "LineString"]
            if not lines or sum(g.length for g in lines) <= tol.min_radius:
                continue
            C = np.vstack([np.asarray(g.coords) for g in lines])
            # the two extreme points along the segment's direction
            d = C[-1] - C[0] if np.linalg.norm(C[-1] - C[0]) > 0 else C.max(0) - C.min(0)
            t = C @ d
            seg = np.array([C[np.argmin(t)], C[np.argmax(t)]])
            line = LineString(seg)
            out.append(Doorway((i + 1, j + 1), readonly(seg),
                               float(line.difference(obstacles).length),
                               bool(line.intersects(fit))))
    return out


def _footprint(graph: CellGraph, cells: Sequence[int]) -> BaseGeometry:
    if not cells:
        return Polygon()
    cs = graph.cspace
    V = [cs.cells[c].vertices[:, :2] for c in cells]
    idx = np.repeat(np.arange(len(V)), [len(v) for v in V])
    hulls = shapely.convex_hull(shapely.multipoints(np.vstack(V), indices=idx))
    return shapely.union_all(hulls)


# --------------------------------------------------------------------------------------------
# the finer-slice check


def _refine(scenario: Scenario, districts: Sequence[FloatArray], involved: Sequence[int],
            factors: Sequence[int]) -> Refinement:
    t0 = time.perf_counter()
    ab = scenario.abstraction
    ws = scenario.workspace
    sub = tuple(districts[i - 1] for i in involved)
    tried: list[tuple[float, float, int]] = []
    opened = None
    for f in factors:
        deg = ab.slice_deg / f
        # keep the old slice middles as middles: offset + Δ/2 - Δ'/2
        off = ab.slice_offset_deg + 0.5 * ab.slice_deg - 0.5 * deg
        sc = scenario.with_(abstraction=dataclasses.replace(ab, slice_deg=deg,
                                                            slice_offset_deg=off),
                            workspace=dataclasses.replace(ws, districts=sub))
        try:
            cs = build_cspace(sc)
        except GeometryError:
            tried.append((deg, off, 0))
            continue
        tried.append((deg, off, len(cs.cells)))
        log.info("explain: slice_deg %g on %d districts: %d cells", deg, len(sub), len(cs.cells))
        try:
            plan_route(build_graph(cs), sc.start, sc.goal, sc.costs)
        except NoPathError:
            continue
        opened = (deg, off)
        break
    return Refinement(tuple(tried), opened, tuple(involved), time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------


def explain_no_path(
    scenario: Scenario,
    graph: CellGraph,
    certificate: NoPathCertificate,
    *,
    refine: Sequence[int] = (2, 4),
    max_refine_districts: int | None = 64,
    user_scenario: Scenario | None = None,
    group_rows: str = "",
) -> Explanation:
    """Explain a :class:`~corral.errors.NoPathCertificate` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
    graph : CellGraph
        The graph the certificate came from.
    certificate : NoPathCertificate
    refine : sequence of int
        Slice refinement factors to try, in order (``slice_deg / f``); empty: skip the check.
    max_refine_districts : int or None
        Skip the finer-slice check when more districts than this are involved (its cost grows
        with them); None: no limit.
    user_scenario : Scenario, optional
        The scenario as the user gave it, when ``scenario`` is it with the group's rows added
        (:func:`corral.pipeline.planning_scenario`). Then the user's rows alone are planned
        too: a route there means the group's rows removed every route (verdict ``group``).
    group_rows : str
        The group and its rows, in words (``GroupLayout.describe()``), for the text.

    Returns
    -------
    Explanation
    """
    cs = graph.cspace
    tol = scenario.tol
    ws = scenario.workspace
    cells = cs.cells
    start_comp = sorted(certificate.start_component)
    goal_comp = sorted(certificate.goal_component)
    start_d = tuple(sorted({cells[c].district for c in start_comp}))
    goal_d = tuple(sorted({cells[c].district for c in goal_comp}))
    s_min = min_side(scenario)
    m = ws.clearance
    rho = 0.5 * s_min + m
    a = np.array([scenario.start.x, scenario.start.y])
    b = np.array([scenario.goal.x, scenario.goal.y])

    er = _Erosion(scenario)
    separated = not er.connected(0.0, a, b)
    geometry_blocks = separated or not er.connected(rho, a, b)

    obstacles = ws.obstacle_union
    fit = shapely.union_all(er.parts(rho)) if er.parts(rho) else Polygon()
    doors = _doorways(cs.districts, obstacles, fit, tol)
    reached = set(start_d)
    frontier = []
    for d in doors:
        i, j = d.districts
        # a shared boundary wholly inside obstacles is a wall, not a doorway
        if (i in reached) != (j in reached) and d.open_width > tol.min_radius:
            if j in reached:
                d = Doorway((j, i), readonly(d.segment[::-1]), d.open_width, d.disc_fits)
            frontier.append(d)
    frontier.sort(key=lambda d: d.districts)

    passage = None
    neck = None if separated else bottleneck(scenario, a, b, erosion=er)
    if neck is not None:
        width, seg, p = neck
        in_d = [i + 1 for i, D in enumerate(cs.districts)
                if Polygon(D).distance(Point(p)) <= tol.feas]
        reach = float(cs.stats.get("reach", math.inf))
        dist = [LineString(d.segment).distance(Point(p)) for d in frontier]
        k = int(np.argmin(dist)) if dist else -1
        near = k >= 0 and dist[k] <= reach
        passage = Passage(readonly(seg), width, readonly(p), in_d[0] if in_d else None,
                          frontier[k].districts if near else None,
                          float(dist[k]) if near else math.inf, width - 2.0 * m, s_min)

    group = None
    if user_scenario is not None:
        group = GroupCause(group_rows, _user_route(user_scenario))
    refinement = None
    if group is not None and group.user_route:
        refinement = Refinement(skipped="the group's rows close the way")
    elif not geometry_blocks:
        part = er.part_of(rho, a)
        region = er.parts(rho)[part] if part is not None else ws.boundary_polygon
        involved = [k + 1 for k, D in enumerate(cs.districts)
                    if Polygon(D).distance(region) <= tol.feas]
        if not refine:
            refinement = Refinement(skipped="not asked for")
        elif max_refine_districts is not None and len(involved) > max_refine_districts:
            refinement = Refinement(districts=tuple(involved),
                                    skipped=f"{len(involved)} districts are involved, more "
                                            f"than the limit of {max_refine_districts}")
        else:
            refinement = _refine(scenario, cs.districts, involved, refine)

    return Explanation(
        reason=str(certificate.extra.get("reason", "disconnected")),
        start_component_size=len(start_comp), goal_component_size=len(goal_comp),
        start_districts=start_d, goal_districts=goal_d, num_districts=len(cs.districts),
        frontier=tuple(frontier), slice_deg=scenario.abstraction.slice_deg,
        slice_offset_deg=scenario.abstraction.slice_offset_deg, min_side=s_min, clearance=m,
        disc_radius=rho, separated=separated, geometry_blocks=geometry_blocks, passage=passage,
        refinement=refinement, footprint=_footprint(graph, start_comp),
        goal_footprint=_footprint(graph, goal_comp), group=group)


def _user_route(user: Scenario) -> bool:
    """Is there a route with the user's shape rows alone (the whole C-space rebuilt)?"""
    t0 = time.perf_counter()
    try:
        plan_route(build_graph(build_cspace(user)), user.start, user.goal, user.costs)
    except (NoPathError, GeometryError):
        return False
    finally:
        log.info("explain: the scenario's own rows planned in %.2f s", time.perf_counter() - t0)
    return True
