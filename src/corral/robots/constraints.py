"""Shape constraints a robot group puts on the abstraction (METHOD.md sections 1 and 7).

The planner may choose any shape ``s = (w, h)`` allowed by the abstraction's rows
``H_s s ≤ K_s`` (the polygon ``S``), so the group must fit in *every* shape of ``S``:

- grid (``formation``, ``navigation``): the x-pitch of the grid is ``λ_x (w − 2r)/(n_c − 1)``,
  so spacing ``d_min`` needs ``w ≥ 2r + (n_c − 1) d_min / λ_x`` (likewise ``h``; with
  ``λ = 1`` this is METHOD.md's ``w ≥ (n_c − 1)·d_min + 2r``), hence also
  ``w + h ≥ 4r + ((n_c − 1)/λ_x + (n_r − 1)/λ_y) d_min``. These rows are exact (necessary and
  sufficient for the grid).
- coverage (``voronoi``): the inner box ``(w − 2r)(h − 2r)`` must hold N robots at spacing
  ``d_min``. Bound used: the hexagonal packing area ``(w − 2r)(h − 2r) ≥ (√3/2)·N·d_min²``
  (a regular hexagon of area ``(√3/2) d²`` per robot; a centroidal Voronoi configuration is
  asymptotically hexagonal, Fejes Tóth/Gersho). It is an area rule, not a packing proof: near
  the walls the true capacity differs by ``O(perimeter / d_min)`` robots (Groemer's inequality
  ``N ≤ 2A/(√3 d²) + P/(2d) + 1`` is the necessary version). Since ``(w − 2r)(h − 2r)`` is
  quasi-concave, its minimum over ``S`` is at a vertex of ``S``. The linear rows implied are
  ``w + h ≥ 4r + 2√A_req`` (AM-GM) and, given the largest allowed ``h`` (``w``),
  ``w ≥ 2r + A_req/(h_max − 2r)`` (``h`` likewise); they are necessary, not sufficient.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon

from ..scenario import Abstraction, Group
from ..tolerance import REL_FEAS, Tolerance
from .controllers import (
    CONTROLLERS,
    default_spread,
    formation_targets,
    grid_shape,
    jittered_grid,
    spacing_scale,
)
from .frame import RobotError

__all__ = [
    "ShapeRequirement",
    "grid_requirement",
    "coverage_requirement",
    "group_requirement",
    "choose_grid",
    "check_group_fits",
    "GroupLayout",
    "group_layout",
    "describes_group",
]

FloatArray = NDArray[np.float64]
_HEX = math.sqrt(3.0) / 2.0


@dataclass(frozen=True)
class ShapeRequirement:
    """Lower bounds a group puts on the shape ``(w, h)``, m (m² for the area).

    Attributes
    ----------
    controller : str
    robots : int
    radius, d_min : float
        m.
    grid : (int, int) or None
        ``(n_c, n_r)`` for the grid controllers.
    width_min, height_min, w_plus_h_min : float
        Linear rows ``w ≥ width_min``, ``h ≥ height_min``, ``w + h ≥ w_plus_h_min``.
    inner_area_min : float
        ``(w − 2r)(h − 2r) ≥ inner_area_min`` (coverage only; 0 for grids).
    """

    controller: str
    robots: int
    radius: float
    d_min: float
    grid: tuple[int, int] | None
    width_min: float
    height_min: float
    w_plus_h_min: float
    inner_area_min: float = 0.0

    def rows(self) -> tuple[FloatArray, FloatArray]:
        """The linear rows as ``H s ≤ K`` over ``s = (w, h)`` (unit normals), like
        :meth:`corral.scenario.Abstraction.shape_rows`."""
        r2 = 1.0 / math.sqrt(2.0)
        H = np.array([[-1.0, 0.0], [0.0, -1.0], [-r2, -r2]])
        K = np.array([-self.width_min, -self.height_min, -self.w_plus_h_min * r2])
        return H, K

    def violations(self, w: float, h: float, *, tol: Tolerance) -> list[str]:
        """What the shape ``(w, h)`` (m) violates, in words; empty when it fits."""
        out = []
        if w < self.width_min - tol.feas:
            out.append(f"width {w:.4g} < {self.width_min:.4g}")
        if h < self.height_min - tol.feas:
            out.append(f"height {h:.4g} < {self.height_min:.4g}")
        if w + h < self.w_plus_h_min - tol.feas:
            out.append(f"w + h {w + h:.4g} < {self.w_plus_h_min:.4g}")
        area = max(w - 2 * self.radius, 0.0) * max(h - 2 * self.radius, 0.0)
        if self.inner_area_min > 0 and area < self.inner_area_min - tol.feas * (w + h):
            out.append(f"inner area {area:.4g} m² < {self.inner_area_min:.4g} m² "
                       f"(hexagonal packing of {self.robots} robots at spacing {self.d_min:g})")
        return out


def grid_requirement(n: int, radius: float, d_min: float, grid: tuple[int, int] | None = None,
                     spread: float | tuple[float, float] = 1.0,
                     controller: str = "formation") -> ShapeRequirement:
    """Rows for an ``n_c × n_r`` grid of ``n`` robots of radius ``radius`` at spacing ``d_min``
    (m): ``w ≥ 2r + (n_c − 1) d_min / λ_x``, likewise ``h``, and their sum."""
    _check(n, radius, d_min)
    nc, nr = grid if grid is not None else grid_shape(n)
    lx, ly = np.broadcast_to(np.asarray(spread, dtype=float), (2,))
    wmin = 2 * radius + (nc - 1) * d_min / lx
    hmin = 2 * radius + (nr - 1) * d_min / ly
    return ShapeRequirement(controller, n, radius, d_min, (nc, nr), float(wmin), float(hmin),
                            float(wmin + hmin))


def coverage_requirement(n: int, radius: float, d_min: float,
                         abstraction: Abstraction | None = None) -> ShapeRequirement:
    """Rows for Voronoi coverage: inner area ``≥ (√3/2) n d_min²`` and the linear rows it
    implies (with the abstraction's largest ``w``, ``h`` when given; see the module notes)."""
    _check(n, radius, d_min)
    area = _HEX * n * d_min**2 if n > 1 else 0.0
    wmin = hmin = 2 * radius
    if abstraction is not None and area > 0:
        hmax, wmax = abstraction.height[1], abstraction.width[1]
        if wmax > 2 * radius and hmax > 2 * radius:
            wmin = 2 * radius + area / (hmax - 2 * radius)
            hmin = 2 * radius + area / (wmax - 2 * radius)
        else:
            wmin, hmin = max(wmin, wmax), max(hmin, hmax)
    return ShapeRequirement("voronoi", n, radius, d_min, None, float(wmin), float(hmin),
                            float(max(4 * radius + 2 * math.sqrt(area), wmin + hmin)),
                            float(area))


def group_requirement(group: Group, controller: str | None = None, d_min: float | None = None,
                      *, abstraction: Abstraction | None = None,
                      grid: tuple[int, int] | None = None,
                      spread: float | tuple[float, float] | None = None) -> ShapeRequirement:
    """The :class:`ShapeRequirement` of ``group`` under ``controller`` (default
    ``group.controller``); ``d_min`` defaults to ``2 r`` (touching discs)."""
    ctrl = controller if controller is not None else group.controller
    if ctrl not in CONTROLLERS:
        raise RobotError(f"unknown controller {ctrl!r}")
    d = 2 * group.radius if d_min is None else float(d_min)
    if ctrl == "voronoi":
        return coverage_requirement(group.robots, group.radius, d, abstraction)
    if grid is None:
        grid = (choose_grid(group.robots, abstraction, group.radius, d, ctrl, spread)
                if abstraction is not None else grid_shape(group.robots))
    lam = default_spread(ctrl, grid) if spread is None else spread
    return grid_requirement(group.robots, group.radius, d, grid, lam, ctrl)


def choose_grid(n: int, abstraction: Abstraction | None, radius: float, d_min: float,
                controller: str = "formation",
                spread: float | tuple[float, float] | None = None) -> tuple[int, int]:
    """The grid ``(n_c, n_r)`` with ``n_c n_r ≥ n`` that fits every shape of the abstraction
    with the most room (largest worst-case slack of the width and height rows over the
    vertices of ``S``); without an abstraction, :func:`grid_shape`.

    All ``n_c = 1..n`` (with ``n_r = ceil(n / n_c)``) are scored at once with NumPy.
    """
    if abstraction is None or len(abstraction.shape_vertices) == 0:
        return grid_shape(n)
    nc = np.arange(1, n + 1)
    nr = -(-n // nc)
    V = np.asarray(abstraction.shape_vertices)
    if spread is None:
        lx = np.where(nc > 1, (nc - 1) / nc, 1.0) if controller == "navigation" else 1.0
        ly = np.where(nr > 1, (nr - 1) / nr, 1.0) if controller == "navigation" else 1.0
    else:
        lx, ly = np.broadcast_to(np.asarray(spread, dtype=float), (2,))
    wreq = 2 * radius + (nc - 1) * d_min / lx
    hreq = 2 * radius + (nr - 1) * d_min / ly
    slack = np.minimum(V[:, 0].min() - wreq, V[:, 1].min() - hreq)
    best = int(np.argmax(slack))
    return int(nc[best]), int(nr[best])


def check_group_fits(abstraction: Abstraction, group: Group, controller: str | None = None,
                     d_min: float | None = None, *, grid: tuple[int, int] | None = None,
                     spread: float | tuple[float, float] | None = None,
                     tol: Tolerance) -> list[str]:
    """Problems, in words, with putting ``group`` in every shape the abstraction allows.

    Checks every vertex of the shape polygon ``S`` against :func:`group_requirement` (linear
    rows: their minimum over ``S`` is at a vertex; the coverage area is quasi-concave, so also),
    and that ``d_min ≥ 2r``. An empty list means the group fits every allowed shape. The CLI
    decides whether a problem is a warning or an error.

    Parameters
    ----------
    abstraction : Abstraction
    group : Group
    controller : str, optional
        Default ``group.controller``.
    d_min : float, optional
        Required centre-to-centre spacing, m; default ``2 r``.
    grid, spread : optional
        As in :func:`~corral.robots.simulate.simulate_group`.
    tol : Tolerance
    """
    ctrl = controller if controller is not None else group.controller
    d = 2 * group.radius if d_min is None else float(d_min)
    problems: list[str] = []
    if d < 2 * group.radius - tol.feas:
        problems.append(f"d_min {d:g} is below 2 × radius {2 * group.radius:g}: discs may "
                        "overlap")
    V = np.asarray(abstraction.shape_vertices)
    if len(V) == 0:
        return [*problems, "the abstraction allows no shape"]
    req = group_requirement(group, ctrl, d, abstraction=abstraction, grid=grid, spread=spread)
    what = (f"{ctrl} of {group.robots} robots (radius {group.radius:g}, spacing {d:g}"
            + (f", grid {req.grid[0]} x {req.grid[1]}" if req.grid else "") + ")")
    for w, h in V:
        v = req.violations(float(w), float(h), tol=tol)
        if v:
            problems.append(f"{what} does not fit the allowed shape (w={w:.4g}, h={h:.4g}): "
                            + "; ".join(v))
    return problems


def _check(n: int, radius: float, d_min: float) -> None:
    if n < 1 or not radius > 0 or not d_min >= 0:
        raise RobotError(f"need robots >= 1, radius > 0, d_min >= 0; got {n}, {radius}, {d_min}")


# --------------------------------------------------------------------------------------------
# the group's layout and the rows it adds to the scenario's (spacing as an invariant)


@dataclass(frozen=True, eq=False)
class GroupLayout:
    """How a group is laid out, and the shape rows that make its spacing a guarantee.

    Every controller starts from an ``n_c × n_r`` grid (:func:`jittered_grid`) and keeps its
    discs apart at every shape of :attr:`abstraction` (formation: each robot stays in its own
    box around its grid point; voronoi and navigation: :func:`safe_step`), provided the grid's
    pitch at the smallest allowed shape is at least ``2r``: the rows
    ``w ≥ 2r + (n_c − 1)·2r/λ_x`` and ``h ≥ 2r + (n_r − 1)·2r/λ_y`` (docs/robots.md,
    "Spacing"). :func:`group_layout` picks the grid (either orientation) that fits every shape
    the scenario's rows allow; when none does, it picks the one whose rows keep the most of the
    shape polygon and :attr:`abstraction` is the scenario's abstraction with those rows added.

    Attributes
    ----------
    controller : str
    robots : int
    radius : float
        The radius the spacing and containment are kept for, m: the robot radius r, plus the
        look-ahead ε for unicycles (their controlled point carries a disc of radius r + ε).
    grid : (int, int)
        ``(n_c, n_r)``.
    spread : (float, float)
        ``λ`` of the grid (:func:`~corral.robots.controllers.default_spread`).
    requirement : ShapeRequirement
        The grid's rows at spacing ``2r``.
    user : Abstraction
        The scenario's abstraction.
    abstraction : Abstraction
        What the planner must use: ``user`` with the group's rows added (``user`` itself when
        it already fits).
    tightened : bool
        ``abstraction`` is not ``user``: the group's rows cut the user's shape polygon.
    """

    controller: str
    robots: int
    radius: float
    grid: tuple[int, int]
    spread: tuple[float, float]
    requirement: ShapeRequirement
    user: Abstraction
    abstraction: Abstraction
    tightened: bool

    @property
    def half_min(self) -> FloatArray:
        """``A_min = (w_min/2 − r, h_min/2 − r)`` over the shapes :attr:`abstraction` allows, m
        (the smallest w and h of the shape polygon, at its vertices)."""
        V = np.asarray(self.abstraction.shape_vertices)
        return np.array([V[:, 0].min(), V[:, 1].min()]) / 2.0 - self.radius

    @property
    def scale(self) -> FloatArray:
        """``σ = A_min / (2r)``: the spacing coordinates of
        :func:`~corral.robots.controllers.safe_step`."""
        return spacing_scale(self.half_min, self.radius)

    def targets(self) -> FloatArray:
        """The grid's normalised points ``ξ_j`` (``(N, 2)``)."""
        return formation_targets(self.robots, self.grid, self.spread)

    def initial_zeta(self, rng: np.random.Generator) -> FloatArray:
        """A random spaced start (``(N, 2)``, normalised), see
        :func:`~corral.robots.controllers.jittered_grid`."""
        return jittered_grid(self.robots, self.grid, self.spread, self.scale, rng)

    def rows_text(self) -> str:
        """The rows the planner uses, e.g. ``0.9 ≤ w ≤ 2, 0.8 ≤ h ≤ 2, 1.7 ≤ w + h ≤ 3.2``."""
        ab = self.abstraction

        def rng_(lo: float, hi: float, v: str) -> str:
            return f"{lo:.4g} ≤ {v}" + (f" ≤ {hi:.4g}" if math.isfinite(hi) else "")

        parts = [rng_(*ab.width, "w"), rng_(*ab.height, "h")]
        lo, hi = ab.w_plus_h
        if lo > 0 or math.isfinite(hi):
            parts.append(rng_(lo, hi, "w + h"))
        return ", ".join(parts)

    def added_text(self) -> str:
        """The rows the group added (``w ≥ 0.9``), empty when not tightened."""
        if not self.tightened:
            return ""
        out = []
        if self.abstraction.width[0] != self.user.width[0]:
            out.append(f"w ≥ {self.abstraction.width[0]:.4g}")
        if self.abstraction.height[0] != self.user.height[0]:
            out.append(f"h ≥ {self.abstraction.height[0]:.4g}")
        return ", ".join(out)

    def describe(self) -> str:
        """One line: the group, its grid and whether it tightened the rows."""
        who = (f"{self.controller} of {self.robots} robots (radius {self.radius:g}), grid "
               f"{self.grid[0]} x {self.grid[1]}")
        if self.tightened:
            return (f"{who}: the group's rows {self.added_text()} tightened the scenario's; "
                    f"planning with {self.rows_text()}")
        return f"{who}: fits every shape the scenario's rows allow ({self.rows_text()})"

    def to_dict(self) -> dict[str, Any]:
        """For ``plan.json`` (``"group"``)."""
        ab = self.abstraction
        return {
            "controller": self.controller, "robots": self.robots, "radius": self.radius,
            "grid": list(self.grid), "spread": list(self.spread),
            "width_min": self.requirement.width_min, "height_min": self.requirement.height_min,
            "tightened": self.tightened,
            "rows": {"width": list(ab.width), "height": list(ab.height),
                     "w_plus_h": [ab.w_plus_h[0],
                                  ab.w_plus_h[1] if math.isfinite(ab.w_plus_h[1]) else None]},
            "rows_added": self.added_text(),
        }


def _grid_rows(n: int, radius: float, controller: str
               ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
    """Candidate grids (one per row count: the fewest columns for it) and their rows."""
    # (columns, the fewest rows for them) for every row count, sorted, in plain ints: NumPy's
    # unique would import numpy.ma (~8-16 ms of a fresh process's first plan)
    rows = {-(-n // k) for k in range(1, n + 1)}
    pairs = sorted({(-(-n // r), -(-n // -(-n // r))) for r in rows})
    keep = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    nc, nr = keep[:, 0], keep[:, 1]
    if controller == "navigation":  # λ = (k − 1)/k: (k − 1)/λ = k (a single line: 0)
        kx, ky = np.where(nc > 1, nc, 0), np.where(nr > 1, nr, 0)
    else:
        kx, ky = nc - 1, nr - 1
    wreq = np.asarray(2 * radius + kx * (2 * radius), dtype=np.float64)
    hreq = np.asarray(2 * radius + ky * (2 * radius), dtype=np.float64)
    return nc, nr, wreq, hreq


def describes_group(raw: Any) -> bool:
    """Does a scenario's mapping describe its robots (a ``[group]`` table, or no mapping at all:
    a :class:`~corral.scenario.Scenario` built in code)? A scene loaded without ``[group]``
    plans the abstraction alone: the default group's rows are not added (its runs still
    simulate the default group, with spacing guaranteed only if it fits)."""
    return not raw or "group" in raw


def group_layout(abstraction: Abstraction, group: Group, controller: str | None = None, *,
                 tol: Tolerance) -> GroupLayout:
    """The grid and the rows that make ``group``'s spacing a guarantee in ``abstraction``.

    Candidates: for every row count ``n_r``, the fewest columns ``n_c = ceil(N / n_r)`` (both
    orientations appear). A candidate *fits* when its rows hold at every vertex of the
    scenario's shape polygon ``S`` (within ``tol.feas``); among those the one with the largest
    worst slack is chosen and the rows are the scenario's. Otherwise the candidate whose rows
    leave the largest area of ``S`` is chosen (ties: the largest slack) and its rows are added
    (only the ones that cut ``S``).

    Raises
    ------
    RobotError
        Unknown controller, or no candidate leaves a shape of positive area: the group cannot
        keep its spacing in any shape the scenario allows (the caller names the keys).
    """
    ctrl = controller if controller is not None else group.controller
    if ctrl not in CONTROLLERS:
        raise RobotError(f"unknown controller {ctrl!r}")
    # a unicycle is controlled through a point ε ahead of its axle: that point carries the
    # disc of radius r + ε (docs/robots.md, "Differential-drive robots")
    n, r = int(group.robots), float(group.radius) + float(group.lookahead_distance)
    _check(n, r, 2 * r)
    V = np.asarray(abstraction.shape_vertices)
    if len(V) == 0:
        raise RobotError("the abstraction allows no shape")
    nc, nr, wreq, hreq = _grid_rows(n, r, ctrl)
    wmin, hmin = float(V[:, 0].min()), float(V[:, 1].min())
    slack = np.minimum(wmin - wreq, hmin - hreq)
    fits = slack >= -tol.feas
    S = Polygon(V)
    if np.any(fits):
        best = int(np.argmax(np.where(fits, slack, -np.inf)))
    else:
        big = 2.0 * float(V.max()) + 1.0
        area = np.array([S.intersection(shapely.box(w, h, big, big)).area
                         for w, h in zip(wreq, hreq, strict=True)])
        if not np.max(area) > 0:
            i = int(np.argmax(slack))
            raise RobotError(
                f"{n} robots of radius {r:g} ({ctrl}) keep their spacing 2r = {2 * r:g} in no "
                f"shape the abstraction allows: the loosest grid, {nc[i]} x {nr[i]}, needs "
                f"w ≥ {wreq[i]:.4g} and h ≥ {hreq[i]:.4g} (the rows allow w ≤ "
                f"{V[:, 0].max():.4g}, h ≤ {V[:, 1].max():.4g})")
        top = np.flatnonzero(area >= np.max(area) * (1.0 - REL_FEAS))
        best = int(top[np.argmax(slack[top])])
    grid = (int(nc[best]), int(nr[best]))
    lam = default_spread(ctrl, grid)
    req = grid_requirement(n, r, 2 * r, grid, lam, ctrl)
    ab = abstraction
    if req.width_min > wmin + tol.feas:
        ab = dataclasses.replace(ab, width=(req.width_min, ab.width[1]))
    if req.height_min > hmin + tol.feas:
        ab = dataclasses.replace(ab, height=(req.height_min, ab.height[1]))
    return GroupLayout(ctrl, n, r, grid, (float(lam[0]), float(lam[1])), req, abstraction, ab,
                       ab is not abstraction)
