"""Per-cell vector fields to the planned exit regions, and the :class:`FeedbackPlan` (METHOD.md 6).

Coordinates
-----------
A state is ``(x, y, θ, w, h)`` (m, rad, m, m). Inside a cell of slice k the controller works in
the *scaled local* coordinates ``z = (x, y, ℓ_θ θ_loc, w, h)`` (all in m), where ℓ_θ is
``ControlConfig.theta_scale`` (m/rad) and ``θ_loc`` is θ wrapped into
``[mid_k − π, mid_k + π)`` so that the slice is the interval ``[lo_k, hi_k]``. The 5-D cell is
``{A5 z <= b5}``: the rows of its 4-D polytope P (with a zero θ column) and the two θ rows.

The field of a cell with a successor
------------------------------------
Exit facet ``a·z = β`` (unit normal ``a`` pointing out of the cell) and exit region E inside it:

- lateral edge: the shared hyperplane ``normal·z4 = offset`` (negated when leaving from the
  edge's ``v`` cell), ``E = (P ∩ Q) × Θ^k``;
- rotational edge: ``θ = θ_b`` (the slice's upper border when the successor is slice k+1, else
  its lower border), ``E = (P ∩ P') × {θ_b}``.

``e`` is E's Chebyshev centre inside the hyperplane with radius ``r_E`` (lateral:
``min(r_4, ℓ_θ Δθ/2)``: the ball of a product is the smaller ball). With
``t = (I − a aᵀ)(z − e)``, ``s = |t|/ρ`` and ``σ(s) = cos(π s)`` for ``s < 1``, ``−1`` beyond
(continuous, C¹, σ(0) = 1, σ < 0 for s > 1/2, |σ| <= 1)::

    V(z) = (e − z) + ε σ(s) a,   ρ = rho_fraction · r_E,
    ε = eps_fraction · min_{j ≠ exit, a_j·a ≠ 0} (b_j − a_j·e) / |a_j·a|.

Guarantees (proved in METHOD.md 6, checked by the tests): on every non-exit facet
``a_j·V = −(b_j − a_j·e) + ε σ a_j·a < 0`` (invariance); ``t' = −t`` and ``d' = −d − εσ`` for
``d = β − a·z``, so the exit hyperplane is reached only where ``s <= 1/2``, i.e. inside the ball
of radius ρ/2 < r_E around e, which lies in E; V has no zero in the cell (a zero needs
``t = 0``, then ``z = e + ε a`` lies outside). The goal cell uses ``V = g − z``.

The applied velocity is ``u = λ(z) k V(z)`` with gain k and ``λ = min(1, speed / |k V|)`` (norm
limit) or ``min(1, speed / max_i |k V_i|)`` (axis limit): a positive multiple of V, so every
path (and every guarantee above) is unchanged; only time is reparametrised.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import __version__
from ..errors import ControlError, GeometryError
from ..geometry.angles import TWO_PI, remainder_near, wrap_near
from ..geometry.hpoly import readonly
from ..planning.plan import Plan
from ..policy import EDGE_KINDS, Policy, scenario_hash
from ..table import (
    KIND_EXIT,
    KIND_GOAL,
    KIND_NONE,
    THETA,
    cell_field,
    cell_table,
    field,
    pack,
    sigma,
    speed_limited,
)
from ..tolerance import FACET_MATCH, Tolerance
from .config import ControlConfig

__all__ = ["CellField", "FeedbackPlan", "build_feedback", "policy_from_feedback", "sigma",
           "TWO_PI"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


def _lift(A4: FloatArray) -> FloatArray:
    """Rows over z4 = (x, y, w, h) as rows over z = (x, y, ℓθ, w, h) (zero θ column)."""
    A4 = np.atleast_2d(A4)
    return np.column_stack([A4[:, :2], np.zeros(len(A4)), A4[:, 2:]])


@dataclass(frozen=True, eq=False)
class CellField:
    """The precomputed field of one cell, in scaled local coordinates (see the module notes).

    Attributes
    ----------
    cell : int
    kind : {"exit", "goal"}
    successor, edge : int
        Successor cell and edge index (-1 for a goal cell).
    edge_kind : {"lateral", "rotational", ""}
    A, b : ndarray
        5-D rows of the cell ``A z <= b`` (m); the last two rows are θ ≥ lo, θ <= hi.
    exit_row : int
        Row of ``A`` that is the exit facet (-1 for a goal cell).
    a : (5,) ndarray
        Unit outward normal of the exit facet; ``beta``: its offset (m).
    EA, Eb : ndarray
        Rows of the exit region inside the exit hyperplane (5-D, m).
    e : (5,) ndarray
        Centre of the exit region (or the goal ``g``), m.
    r_exit, rho, eps : float
        r_E, ρ and ε, m.
    lo, hi : float
        The slice, rad (θ_loc is taken in ``[mid − π, mid + π)``).
    """

    cell: int
    kind: Literal["exit", "goal"]
    successor: int
    edge: int
    edge_kind: str
    A: FloatArray
    b: FloatArray
    exit_row: int
    a: FloatArray
    beta: float
    EA: FloatArray
    Eb: FloatArray
    e: FloatArray
    r_exit: float
    rho: float
    eps: float
    lo: float
    hi: float

    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @cached_property
    def nonexit(self) -> NDArray[np.bool_]:
        """Mask of the rows that are not the exit facet."""
        m = np.ones(len(self.b), bool)
        if self.exit_row >= 0:
            m[self.exit_row] = False
        return readonly(m, dtype=bool)

    def raw_field(self, Z: FloatArray) -> FloatArray:
        """The unlimited, unit-gain field V at scaled points ``Z`` (n, 5), m: the field law
        :func:`corral.table.field` with gain 1 and no speed limit."""
        Z = np.atleast_2d(np.asarray(Z, float))
        n = len(Z)
        kind = np.full(n, KIND_GOAL if self.kind == "goal" else KIND_EXIT, np.int64)
        return field(kind, np.broadcast_to(self.e, (n, 5)), np.broadcast_to(self.a, (n, 5)),
                     np.full(n, self.rho), np.full(n, self.eps), Z, gain=1.0, speed=math.inf,
                     limit="norm")


@dataclass(frozen=True, eq=False)
class FeedbackPlan:
    """The abstraction's feedback controller over the goal's component of the cell graph.

    Build it with :func:`build_feedback`. ``velocity``/``velocity_batch`` return
    ``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (m/s, rad/s) for physical states ``(x, y, θ, w, h)``; a state on
    shared boundaries is assigned to the containing cell of least cost-to-go, then least index.

    Attributes
    ----------
    plan : Plan
    config : ControlConfig
    fields : tuple of CellField or None
        One per cell; ``None`` outside the goal's component.
    tol : Tolerance
    """

    plan: Plan
    config: ControlConfig
    fields: tuple[CellField | None, ...]
    tol: Tolerance

    # ---------------------------------------------------------------- coordinates
    @property
    def theta_scale(self) -> float:
        return self.config.theta_scale

    def to_z(self, cell: int, states: ArrayLike) -> FloatArray:
        """Scaled local coordinates (n, 5) of physical states in ``cell``'s slice."""
        S = np.atleast_2d(np.asarray(states, float))
        f = self.fields[cell]
        if f is None:
            raise ControlError(f"cell {cell} is not in the goal's component")
        Z = S.copy()
        mid = f.mid
        Z[:, THETA] = self.theta_scale * wrap_near(S[:, THETA], mid)
        return Z

    def from_z(self, Z: ArrayLike) -> FloatArray:
        """Physical states (θ = θ_loc, not wrapped further) from scaled coordinates."""
        S = np.array(np.atleast_2d(Z), float)
        S[:, THETA] /= self.theta_scale
        return S

    # ---------------------------------------------------------------- fields
    def limit(self, V: FloatArray) -> FloatArray:
        """Apply gain and speed limit to unit-gain fields ``V`` (n, 5), scaled m/s."""
        cfg = self.config
        return speed_limited(cfg.gain * V, cfg.speed, cfg.limit)

    def field_z(self, cell: int, Z: ArrayLike) -> FloatArray:
        """Applied velocity (scaled, m/s) of ``cell``'s field at scaled local points (n, 5):
        the field law :func:`corral.table.field` on the policy's table."""
        if self.fields[cell] is None:
            raise ControlError(f"cell {cell} is not in the goal's component")
        return cell_field(self.policy, cell, Z)

    def cell_velocity(self, cell: int, states: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (n, 5) of ``cell``'s field at physical states (the cell's mode,
        whether or not the states lie in it): :func:`corral.table.cell_velocity`."""
        if self.fields[cell] is None:
            raise ControlError(f"cell {cell} is not in the goal's component")
        return self.policy.cell_velocity(cell, states)

    # ---------------------------------------------------------------- point location
    @cached_property
    def policy(self) -> Policy:
        """This plan as a :class:`corral.policy.Policy` (plain arrays). The queries below
        (``locate``, ``cell_of``, ``velocity``, ``velocity_batch``) are answered by it, so an
        exported and reloaded policy gives exactly the same answers."""
        return policy_from_feedback(self)

    def to_policy(self, *, name: str = "") -> Policy:
        """This plan as a :class:`corral.policy.Policy` named ``name`` (what
        :func:`corral.policy.export_policy` writes: a :class:`corral.policy.PolicySource`)."""
        return policy_from_feedback(self, name=name) if name else self.policy

    def locate(self, states: ArrayLike) -> NDArray[np.intp]:
        """The controlling cell of each physical state (n, 5); -1 outside the goal's component.

        Among the cells that contain the state (closed, within ``tol.feas``/``tol.angle``) the
        one of least cost-to-go wins, then the least index.
        """
        return self.policy.locate(states)

    def cell_of(self, state: ArrayLike) -> int:
        """The controlling cell of one state, -1 when it is outside the goal's component."""
        return self.policy.cell_of(state)

    def velocity_batch(self, states: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (n, 5) at physical states; NaN rows outside the goal's
        component. Vectorised over all states at once."""
        return self.policy.velocity_batch(states)

    def velocity(self, state: ArrayLike) -> FloatArray:
        """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` at one physical state (m/s, rad/s).

        Raises
        ------
        ControlError
            When the state is in no cell of the goal's component.
        """
        return self.policy.velocity(state)

    # ---------------------------------------------------------------- bounds
    def cell_vertices_z(self, cell: int) -> FloatArray:
        """Vertices (scaled local) of the 5-D cell P × Θ^k."""
        f = self.fields[cell]
        assert f is not None
        V4 = self.plan.graph.cspace.cells[cell].vertices
        out = []
        for th in (f.lo, f.hi):
            V = np.column_stack([V4[:, :2], np.full(len(V4), self.theta_scale * th), V4[:, 2:]])
            out.append(V)
        return np.vstack(out)

    def exit_time_bound(self, cell: int) -> float:
        """Upper bound (s) on the time from any state of ``cell`` to its exit (goal cell: to
        within ``goal_tolerance`` of the goal) under the unblended field.

        In field time τ (unit gain, no limit): ``s = s0 e^{−τ}`` reaches 1/3 (σ >= 1/2) by
        ``ln(max(1, 3 s0))``; meanwhile ``d <= max(d0, ε)``; then ``d' <= −d − ε/2`` crosses 0
        within ``ln(1 + 2 d/ε)``. Real time is τ / (k λ) with
        ``λ >= min(1, speed / (k · max|V|))`` and ``|V| <= max_v |e − v| + ε`` on the cell.
        """
        f = self.fields[cell]
        if f is None:
            return math.inf
        cfg = self.config
        V = self.cell_vertices_z(cell)
        D = V - f.e
        vmax = float(np.max(np.linalg.norm(D, axis=1)))
        if f.kind == "goal":
            tau = math.log(max(1.0, vmax / cfg.goal_tolerance))
            return tau / cfg.gain * max(1.0, cfg.gain * vmax / cfg.speed)
        T = D - np.outer(D @ f.a, f.a)
        s0 = float(np.max(np.linalg.norm(T, axis=1))) / f.rho
        d0 = float(np.max(f.beta - V @ f.a))
        tau = math.log(max(1.0, 3.0 * s0)) + math.log1p(2.0 * max(d0, f.eps) / f.eps)
        return tau / cfg.gain * max(1.0, cfg.gain * (vmax + f.eps) / cfg.speed)

    def route_time_bound(self, cell: int) -> float:
        """Upper bound (s) on the time from any state of ``cell`` to the goal, blending
        windows included."""
        total = 0.0
        c = cell
        while c >= 0:
            total += self.exit_time_bound(c) + (self.config.blend_time if self.config.blend
                                                else 0.0)
            c = int(self.plan.successor[c])
        return total


def _exit_geometry(plan: Plan, cell: int, cfg: ControlConfig, tol: Tolerance):
    """(A5, b5, exit_row, a, beta, EA, Eb, e, r_E) of a cell with a successor."""
    g = plan.graph
    cs = g.cspace
    C = cs.cells[cell]
    sl = cs.slices[C.slice]
    L = cfg.theta_scale
    A5 = np.vstack([_lift(C.A), [[0, 0, -1, 0, 0], [0, 0, 1, 0, 0]]]).astype(float)
    b5 = np.concatenate([C.b, [-L * sl.lo, L * sl.hi]])
    succ = int(plan.successor[cell])
    edge = g.edges[int(plan.successor_edge[cell])]
    reg = edge.region
    if edge.kind == "lateral":
        sign = 1.0 if cell == edge.u else -1.0
        assert reg.normal is not None  # a lateral region has a normal
        a = _lift(sign * reg.normal)[0]
        beta = sign * reg.offset
        dev = np.abs(A5 @ a - 1.0) + np.abs(b5 - beta) / max(1.0, abs(beta))
        row = int(np.argmin(dev))
        # the graph made the edge only within this match (tolerance.opposite_rows)
        if not (np.max(np.abs(A5[row] - a)) <= FACET_MATCH * tol.match
                and abs(b5[row] - beta) <= FACET_MATCH * tol.feas):
            raise GeometryError(f"cell {cell}: exit hyperplane of edge {edge.index} is not a "
                                "facet of the cell")
        EA = np.vstack([_lift(reg.A), A5[-2:]])
        Eb = np.concatenate([reg.b, b5[-2:]])
        c4 = reg.center[[0, 1, 3, 4]]
        e = np.array([c4[0], c4[1], L * sl.mid, c4[2], c4[3]])
        r_E = min(float(reg.radius), L * sl.half)
    else:
        q = len(cs.slices)
        up = cs.cells[succ].slice == (C.slice + 1) % q
        row = len(b5) - 1 if up else len(b5) - 2
        th_b = sl.hi if up else sl.lo
        a = A5[row].copy()
        beta = float(b5[row])
        EA = _lift(reg.A)
        Eb = np.asarray(reg.b, float)
        c4 = reg.center[[0, 1, 3, 4]]
        e = np.array([c4[0], c4[1], L * th_b, c4[2], c4[3]])
        r_E = float(reg.radius)
    if r_E <= tol.min_radius:
        raise GeometryError(f"cell {cell}: exit region of edge {edge.index} is too thin")
    if np.any(A5 @ e > b5 + tol.feas) or np.any(EA @ e > Eb + tol.feas):
        raise GeometryError(f"cell {cell}: exit centre of edge {edge.index} not in the region")
    return A5, b5, row, a, float(beta), EA, Eb, e, r_E, succ, edge


def build_feedback(plan: Plan, config: ControlConfig, *, tol: Tolerance | None = None
                   ) -> FeedbackPlan:
    """Precompute the field of every cell in the goal's component.

    Parameters
    ----------
    plan : Plan
    config : ControlConfig
    tol : Tolerance, optional
        Defaults to the C-space's.

    Returns
    -------
    FeedbackPlan
    """
    cs = plan.graph.cspace
    tol = tol or cs.tol
    L = config.theta_scale
    fields: list[CellField | None] = []
    goal = plan.goal.as_array()
    for C in cs.cells:
        i = C.index
        sl = cs.slices[C.slice]
        if not np.isfinite(plan.cost_to_go[i]):
            fields.append(None)
            continue
        if plan.successor[i] < 0:  # a goal cell
            A5 = np.vstack([_lift(C.A), [[0, 0, -1, 0, 0], [0, 0, 1, 0, 0]]]).astype(float)
            b5 = np.concatenate([C.b, [-L * sl.lo, L * sl.hi]])
            th = remainder_near(goal[THETA], sl.mid)
            g = np.array([goal[0], goal[1], L * th, goal[3], goal[4]])
            fields.append(CellField(
                cell=i, kind="goal", successor=-1, edge=-1, edge_kind="",
                A=readonly(A5), b=readonly(b5), exit_row=-1, a=readonly(np.zeros(5)),
                beta=0.0, EA=readonly(np.zeros((0, 5))), Eb=readonly(np.zeros(0)),
                e=readonly(g), r_exit=0.0, rho=0.0, eps=0.0, lo=sl.lo, hi=sl.hi))
            continue
        A5, b5, row, a, beta, EA, Eb, e, r_E, succ, edge = _exit_geometry(plan, i, config, tol)
        others = np.ones(len(b5), bool)
        others[row] = False
        dots = A5[others] @ a
        dist = b5[others] - A5[others] @ e
        use = np.abs(dots) > tol.match
        if not np.any(use):  # pragma: no cover - a bounded cell has an opposite facet
            raise GeometryError(f"cell {i}: no facet bounds ε")
        if np.any(dist[use] <= 0):
            raise GeometryError(f"cell {i}: exit centre lies on another facet")
        eps_max = float(np.min(dist[use] / np.abs(dots[use])))
        fields.append(CellField(
            cell=i, kind="exit", successor=succ, edge=edge.index, edge_kind=edge.kind,
            A=readonly(A5), b=readonly(b5), exit_row=row, a=readonly(a), beta=beta,
            EA=readonly(EA), Eb=readonly(Eb), e=readonly(e), r_exit=r_E,
            rho=config.rho_fraction * r_E, eps=config.eps_fraction * eps_max,
            lo=sl.lo, hi=sl.hi))
    n = sum(f is not None for f in fields)
    log.info("feedback plan: fields for %d of %d cells", n, len(fields))
    return FeedbackPlan(plan=plan, config=config, fields=tuple(fields), tol=tol)


def policy_from_feedback(fp: FeedbackPlan, *, name: str = "") -> Policy:
    """The :class:`corral.policy.Policy` of a feedback plan (arrays copied from its fields and
    C-space); ``name`` is stored as the policy's name (e.g. the scenario's).

    It lives here, above :mod:`corral.policy`, so that the policy (NumPy only) names nothing
    of the control layer: the control layer builds a policy and answers its queries through it.
    """

    plan = fp.plan
    cs = plan.graph.cspace
    cfg = fp.config
    cells = cs.cells
    n = len(cells)
    # the C-space's table (cells, slices, boxes), extended below by the plan and the fields
    tol = fp.tol
    ct = (cs.table if (tol.feas, tol.angle) == (cs.tol.feas, cs.tol.angle) else
          cell_table(cells, [s.lo for s in cs.slices], [s.hi for s in cs.slices],
                     tol_feas=tol.feas, tol_angle=tol.angle))
    kind = np.zeros(n, np.int64)
    ekind = np.zeros(n, np.int64)
    erow = np.full(n, -1, np.int64)
    a = np.zeros((n, 5))
    beta = np.zeros(n)
    e = np.zeros((n, 5))
    r_e = np.zeros(n)
    rho = np.zeros(n)
    eps = np.zeros(n)
    succ = np.full(n, -1, np.int64)
    sedge = np.full(n, -1, np.int64)
    EA: list[FloatArray] = []
    Eb: list[FloatArray] = []
    for i, f in enumerate(fp.fields):
        if f is None:
            EA.append(np.zeros((0, 5)))
            Eb.append(np.zeros(0))
            continue
        kind[i] = KIND_EXIT if f.kind == "exit" else KIND_GOAL
        ekind[i] = EDGE_KINDS[f.edge_kind]
        erow[i] = f.exit_row
        a[i], beta[i], e[i] = f.a, f.beta, f.e
        r_e[i], rho[i], eps[i] = f.r_exit, f.rho, f.eps
        succ[i], sedge[i] = f.successor, f.edge
        EA.append(np.asarray(f.EA, float).reshape(-1, 5))
        Eb.append(np.asarray(f.Eb, float).reshape(-1))
    ex_A, ex_start = pack(EA, 5)
    ex_b, _ = pack(Eb)
    cost = np.where(kind != KIND_NONE, np.asarray(plan.cost_to_go, float), np.inf)
    costs = {k: getattr(plan.costs, k) for k in ("lateral", "rotation", "kind", "theta_scale")}
    goal = plan.goal.as_array()
    return Policy(
        name=name, cspace_hash=cs.cspace_hash,
        scenario_hash=scenario_hash(cs.cspace_hash, goal, costs, cfg.to_dict()),
        corral_version=__version__, theta_scale=float(cfg.theta_scale), gain=float(cfg.gain),
        speed=float(cfg.speed), limit=cfg.limit, goal_tolerance=float(cfg.goal_tolerance),
        blend=bool(cfg.blend), blend_time=float(cfg.blend_time),
        tol_feas=float(fp.tol.feas), tol_angle=float(fp.tol.angle),
        slice_lo=ct.slice_lo, slice_hi=ct.slice_hi, goal=goal, cell_slice=ct.cell_slice,
        cell_row_start=ct.cell_row_start, cell_A=ct.cell_A, cell_b=ct.cell_b,
        cell_box=ct.cell_box,
        cost_to_go=cost, successor=succ, successor_edge=sedge, field_kind=kind,
        exit_kind=ekind, exit_row=erow, exit_normal=a, exit_offset=beta, exit_center=e,
        exit_radius=r_e, rho=rho, eps=eps,
        exit_region_row_start=ex_start, exit_region_A=ex_A, exit_region_b=ex_b)
