"""The runtime core (issue 13): ``corral.table``'s one point location (with its one tie-break
rule), its one field law, the packing helper, and that the C-space, the policy and the feedback
plan all answer through them.

The point location is checked against a brute-force reference written independently here (every
cell's rows, closed, within ``tol_feas``; θ in the closed slice within ``tol_angle``; matrix
products, not the module's ordered sums) on hand-made tables whose cells are boxes sharing faces
and overlapping, so that states on facets, on slice borders and in several cells (ties) are
exact cases, not accidents of rounding.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import corral.table as table
from corral.control import build_feedback, control_config
from corral.errors import ControlError
from corral.table import (
    KIND_EXIT,
    KIND_GOAL,
    CellTable,
    cell_table,
    containing,
    field,
    locate,
    locate_one,
    pack,
    split,
)

TOL_FEAS = 1e-9
TOL_ANGLE = 1e-9


# -------------------------------------------------------------------- hand-made tables
@dataclasses.dataclass
class _Box:
    """A 4-D box as a cell (the attributes :func:`corral.table.cell_table` reads)."""

    lo: np.ndarray
    hi: np.ndarray
    slice: int

    @property
    def A(self):
        return np.vstack([np.eye(4), -np.eye(4)])

    @property
    def b(self):
        return np.concatenate([self.hi, -self.lo])

    @property
    def vertices(self):
        c = np.array(np.meshgrid(*[[0, 1]] * 4, indexing="ij")).reshape(4, -1).T
        return self.lo + c * (self.hi - self.lo)

    @property
    def center(self):
        return 0.5 * (self.lo + self.hi)


def _boxes(q):
    """Per slice: a 2 × 2 grid of unit boxes in (x, y) sharing faces, plus one box overlapping
    all four (so states lie in 1, 2 or several cells); w, h in [0.5, 1.5]."""
    out = []
    for k in range(q):
        for gx in range(2):
            for gy in range(2):
                out.append(_Box(np.array([gx, gy, 0.5, 0.5], float),
                                np.array([gx + 1, gy + 1, 1.5, 1.5], float), k))
        out.append(_Box(np.array([0.5, 0.5, 0.5, 0.5]), np.array([1.5, 1.5, 1.0, 1.0]), k))
    return out


def _slices(q, uniform):
    if uniform:
        lo = -math.pi + np.arange(q) * (2 * math.pi / q)
        return lo, lo + 2 * math.pi / q
    lo = np.array([-math.pi, -1.0, 0.5])[:q]  # q = 3, widths not equal
    hi = np.append(lo[1:], math.pi)
    return lo, hi


def _table(q, uniform, cost):
    lo, hi = _slices(q, uniform)
    return cell_table(_boxes(q), lo, hi, tol_feas=TOL_FEAS, tol_angle=TOL_ANGLE, cost_to_go=cost)


def reference_locate(tab: CellTable, S):
    """Brute force: every cell's rows (matrix products), closed, within the tolerances; least
    cost, then least index; cells of infinite cost never."""
    out = np.full(len(S), -1)
    for n, s in enumerate(S):
        best = None
        if not np.all(np.isfinite(s)):
            continue
        for i in range(tab.num_cells):
            if not np.isfinite(tab.cost_to_go[i]):
                continue
            k = tab.cell_slice[i]
            t = (s[2] - tab.slice_lo[k]) % (2 * math.pi)
            if not (t <= tab.slice_hi[k] - tab.slice_lo[k] + tab.tol_angle
                    or t >= 2 * math.pi - tab.tol_angle):
                continue
            A, b = tab.cell_rows(i)
            if np.all(A @ s[[0, 1, 3, 4]] <= b + tab.tol_feas):
                key = (tab.cost_to_go[i], i)
                best = key if best is None or key < best else best
        if best is not None:
            out[n] = best[1]
    return out


def reference_containing(tab, S):
    M = np.zeros((len(S), tab.num_cells), bool)
    for n, s in enumerate(S):
        for i in range(tab.num_cells):
            one = CellTable(**{**{f.name: getattr(tab, f.name)
                                  for f in dataclasses.fields(CellTable)},
                               "cost_to_go": np.where(np.arange(tab.num_cells) == i,
                                                      tab.cost_to_go, np.inf)})
            M[n, i] = reference_locate(one, s[None])[0] == i
    return M


# coordinates on the boxes' faces (0, 0.5, 1, 1.5, 2), just inside/outside the tolerance, or any
_EDGE = [0.0, 0.5, 1.0, 1.5, 2.0]
coord = st.one_of(st.sampled_from(_EDGE),
                  st.sampled_from(_EDGE).map(lambda v: v + 0.5 * TOL_FEAS),
                  st.sampled_from(_EDGE).map(lambda v: v + TOL_FEAS),  # exactly b + tol: in
                  st.sampled_from(_EDGE).map(lambda v: v - TOL_FEAS),
                  st.sampled_from(_EDGE).map(lambda v: v - 2 * TOL_FEAS),
                  st.floats(-0.25, 2.25))
size = st.one_of(st.sampled_from([0.5, 1.0, 1.5, 1.5 + 2 * TOL_FEAS, 0.5 - 0.5 * TOL_FEAS]),
                 st.floats(0.25, 1.75))


def _theta(q, uniform):
    lo, _ = _slices(q, uniform)
    border = st.sampled_from(lo.tolist() + [math.pi]).flatmap(
        lambda b: st.sampled_from([b, b + 0.5 * TOL_ANGLE, b - 0.5 * TOL_ANGLE, b + 1e-6,
                                   b - 1e-6, b + 2 * math.pi, b - 4 * math.pi]))
    return st.one_of(border, st.floats(-10.0, 10.0))


def _case(q, uniform):
    costs = st.lists(st.sampled_from([0.0, 1.0, 2.0, math.inf]), min_size=5 * q,
                     max_size=5 * q)
    states = st.lists(st.tuples(coord, coord, _theta(q, uniform), size, size),
                      min_size=1, max_size=12)
    return st.tuples(costs, states)


@pytest.mark.parametrize("q, uniform", [(4, True), (3, False), (8, True)])
def test_locate_agrees_with_brute_force(q, uniform):
    """Random states incl. facets, tolerance edges and slice borders, random costs with ties
    and infinite costs: batch, batch of one and the all-cells mask agree with the reference."""

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(_case(q, uniform))
    def check(case):
        cost, states = case
        tab = _table(q, uniform, np.array(cost))
        S = np.array(states, float)
        want = reference_locate(tab, S)
        assert np.array_equal(locate(tab, S), want)
        assert [locate_one(tab, s.tolist()) for s in S] == want.tolist()
        assert np.array_equal(containing(tab, S), reference_containing(tab, S))

    check()


def test_the_batch_containment_sum_is_the_ordered_sum():
    """The batch path's einsum computes ((a₀x + a₁y) + a₂w) + a₃h exactly (the one-state
    path's and the grid's order): if a NumPy build fused or reordered it, batch and batch of
    one could disagree within an ulp of a facet, and this fails."""
    rng = np.random.default_rng(11)
    Z = rng.normal(size=(3000, 4)) * rng.uniform(0.1, 100, (3000, 1))
    AT = rng.normal(size=(4, 187))
    bf = rng.normal(size=187)
    P = table._ordered(Z, AT)
    assert np.array_equal(table.outside(Z, AT, bf), P > bf)
    assert np.array_equal(table.outside(Z, AT, P[17]), P > P[17])  # on the boundary: exact
    x, y, w, h = Z[17].tolist()
    assert np.array_equal(((x * AT[0] + y * AT[1]) + w * AT[2]) + h * AT[3], P[17])
    assert [a0 * x + a1 * y + a2 * w + a3 * h for a0, a1, a2, a3 in AT.T.tolist()] == \
        P[17].tolist()  # the one-state path's plain floats
    # the grid's pairs: each point against its own cell's rows
    ATp = rng.normal(size=(3000, 4, 9))
    bfp = rng.normal(size=(3000, 9))
    Pp = np.stack([table._ordered(Z[i:i + 1], ATp[i])[0] for i in range(3000)])
    assert np.array_equal(table._outside_pairs(Z, ATp, bfp), Pp > bfp)


def test_the_grid_prefilter_changes_no_answer(monkeypatch):
    rng = np.random.default_rng(3)
    S = np.column_stack([rng.uniform(-0.2, 2.2, (4000, 2)), rng.uniform(-7, 7, 4000),
                         rng.uniform(0.3, 1.7, (4000, 2))])
    S[:500, :2] = rng.choice(_EDGE, (500, 2))  # on faces
    cost = rng.choice([0.0, 1.0, 2.0], 20)
    plain = _table(4, True, cost)
    assert all(g is None for g in plain._grids)  # 40 rows per slice: no grid
    monkeypatch.setattr(table, "_GRID_MIN_ROWS", 0)
    gridded = _table(4, True, cost)
    assert all(g is not None for g in gridded._grids)
    got = locate(gridded, S)
    assert np.array_equal(got, locate(plain, S))
    assert np.array_equal(got[:300], reference_locate(plain, S[:300]))


def test_tie_break_least_cost_then_least_index():
    """The documented rule on exact ties: a state in several cells goes to the least
    cost-to-go, then to the least index; infinite cost: never; a C-space (all costs 0): the
    least index."""
    s = np.array([[1.0, 1.0, 0.1, 1.0, 1.0]])  # the shared corner of the 4 boxes + the 5th
    inside = [0, 1, 2, 3, 4]  # slice of θ = 0.1 with q = 4: slice 2 → cells 10..14
    k = 2
    ids = [5 * k + i for i in inside]
    cost = np.full(20, 5.0)
    assert locate(_table(4, True, cost), s)[0] == ids[0]  # equal costs: least index
    cost[ids[3]] = 1.0
    assert locate(_table(4, True, cost), s)[0] == ids[3]  # least cost
    cost[ids[1]] = 1.0
    assert locate(_table(4, True, cost), s)[0] == ids[1]  # equal least costs: least index
    cost[[ids[1], ids[3]]] = math.inf
    assert locate(_table(4, True, cost), s)[0] == ids[0]
    cost[:] = math.inf
    assert locate(_table(4, True, cost), s)[0] == -1
    assert locate(_table(4, True, None), s)[0] == ids[0]  # a C-space: least index
    # on a slice border (θ = 0, between slices 1 and 2): cells of both slices compete
    b = np.array([[1.0, 1.0, 0.0, 1.0, 1.0]])
    cost = np.full(20, 3.0)
    assert locate(_table(4, True, cost), b)[0] == 5  # least index: slice 1's first cell
    cost[12] = 2.0
    assert locate(_table(4, True, cost), b)[0] == 12
    assert sorted(np.flatnonzero(containing(_table(4, True, cost), b)[0])) == list(range(5, 15))


def test_non_finite_and_bad_states():
    tab = _table(4, True, None)
    S = np.array([[np.nan, 1, 0, 1, 1], [1, 1, np.inf, 1, 1], [1, 1, 0.1, 1, 1]])
    assert locate(tab, S).tolist() == [-1, -1, 10]
    assert locate_one(tab, [math.nan, 1.0, 0.0, 1.0, 1.0]) == -1
    assert not containing(tab, S[:2]).any()
    for bad in ([[1, 2, 3]], [["a"] * 5], [[1, 2], [3]]):
        with pytest.raises(ControlError):
            locate(tab, bad)


# -------------------------------------------------------------------- the field law
def reference_field(kind, e, a, rho, eps, z, gain, speed, limit):
    """METHOD.md 6, written from the formulas: V = (e − z) + ε σ(|t|/ρ) a with
    t = (I − a aᵀ)(z − e), σ(s) = cos(π s) for s < 1, −1 beyond; the goal V = e − z;
    u = λ k V, λ = min(1, speed / |k V|) (norm) or min(1, speed / max_i |k V_i|) (axis)."""
    V = e - z
    if kind == KIND_EXIT:
        t = (np.eye(5) - np.outer(a, a)) @ (z - e)
        s = np.linalg.norm(t) / rho
        V = V + eps * (math.cos(math.pi * s) if s < 1 else -1.0) * a
    U = gain * V
    n = np.linalg.norm(U) if limit == "norm" else np.max(np.abs(U))
    return U * min(1.0, speed / n) if n > 0 else U


vec5 = st.lists(st.floats(-5, 5), min_size=5, max_size=5).map(np.array)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([KIND_EXIT, KIND_GOAL]), vec5, vec5, vec5,
                          st.floats(0.05, 3), st.floats(0.01, 2)), min_size=1, max_size=8),
       st.floats(0.1, 5), st.floats(0.05, 4), st.sampled_from(["norm", "axis"]))
def test_field_law_is_the_formula_and_one_is_a_batch_of_one(rows, gain, speed, limit):
    kind = np.array([r[0] for r in rows], np.int64)
    e = np.array([r[1] for r in rows])
    a = np.array([r[2] for r in rows])
    nrm = np.linalg.norm(a, axis=1)
    a = np.where(nrm[:, None] > 1e-3, a / np.maximum(nrm, 1e-3)[:, None], np.eye(5)[0])
    z = np.array([r[3] for r in rows])
    rho = np.array([r[4] for r in rows])
    eps = np.array([r[5] for r in rows])
    U = field(kind, e, a, rho, eps, z, gain=gain, speed=speed, limit=limit)
    for i in range(len(rows)):
        want = reference_field(kind[i], e[i], a[i], rho[i], eps[i], z[i], gain, speed, limit)
        assert np.allclose(U[i], want, rtol=1e-12, atol=1e-12)
        one = field(int(kind[i]), e[i].tolist(), a[i].tolist(), float(rho[i]), float(eps[i]),
                    z[i].tolist(), gain=gain, speed=speed, limit=limit)
        assert np.array_equal(np.array(one), U[i])  # the same bits
    sp = np.max(np.abs(U), axis=1) if limit == "axis" else np.linalg.norm(U, axis=1)
    assert np.all(sp <= speed * (1 + 1e-12))


# -------------------------------------------------------------------- packing
def test_pack_and_split_round_trip():
    parts = [np.arange(6.0).reshape(3, 2), np.zeros((0, 2)), np.ones((1, 2))]
    flat, off = pack(parts, 2)
    assert flat.shape == (4, 2) and off.tolist() == [0, 3, 3, 4]
    back = split(flat, off)
    assert all(np.array_equal(x, y) for x, y in zip(back, parts, strict=True))
    flat1, off1 = pack([np.array([1.0]), np.array([2.0, 3.0])])
    assert flat1.tolist() == [1.0, 2.0, 3.0] and off1.tolist() == [0, 1, 3]
    empty, off0 = pack([], 4)
    assert empty.shape == (0, 4) and off0.tolist() == [0]
    for bad in ([1, 3, 4], [0, 3, 5], [0, 3, 2, 4]):
        with pytest.raises(ValueError):
            split(flat, bad)
    starts, lens = [5, 0, 9, 2], [2, 0, 3, 1]
    want = [i for s0, n in zip(starts, lens, strict=True) for i in range(s0, s0 + n)]
    assert table.ranges(starts, lens).tolist() == want


# -------------------------------------------------------------------- one core for all
@pytest.fixture(scope="module")
def small_fp(small_planned):
    return build_feedback(small_planned.plan, control_config(small_planned.scenario))


def _sample(fp, rng, n=3000):
    cs = fp.plan.graph.cspace
    out = [np.array([e.region.center for e in fp.plan.graph.edges])]  # on facets and borders
    for c in cs.cells:
        V = c.vertices
        Z4 = rng.dirichlet(np.full(len(V), 0.5), 3) @ V
        sl = cs.slices[c.slice]
        th = rng.uniform(sl.lo, sl.hi, 3) + 2 * np.pi * rng.integers(-1, 2, 3)
        out.append(np.column_stack([Z4[:, :2], th, Z4[:, 2:]]))
    out.append(rng.uniform([-1, -1, -7, 1.5, 1.5], [17, 10, 7, 6.5, 6.5], (n, 5)))
    return np.vstack(out)


def test_cspace_and_policy_share_one_table_and_one_locate(small_fp):
    """The C-space's table is the policy's cells (the same rows, slices and boxes); the
    C-space's point location is the policy's with all costs 0, and the policy's is the
    C-space table's with the plan's costs (bit for bit)."""
    cs = small_fp.plan.graph.cspace
    pol = small_fp.policy
    ct = cs.table
    for name in ("slice_lo", "slice_hi", "cell_slice", "cell_row_start", "cell_A", "cell_b",
                 "cell_box"):
        assert np.array_equal(getattr(ct, name), getattr(pol, name)), name
    assert not np.any(ct.cost_to_go) and ct.tol_feas == pol.tol_feas
    S = _sample(small_fp, np.random.default_rng(5))
    with_plan_costs = dataclasses.replace(ct, cost_to_go=pol.cost_to_go)
    assert np.array_equal(locate(with_plan_costs, S), pol.locate(S))
    comp = np.isfinite(pol.cost_to_go)
    assert comp.any()
    got = cs.locate(S)
    cand = [cs.cells_of_state(s) for s in S]
    assert got.tolist() == [min(c) if c else -1 for c in cand]  # least index
    # restricted to the goal's component with equal costs, the policy's routine is the same
    zero = dataclasses.replace(ct, cost_to_go=np.where(comp, 0.0, np.inf))
    want = [min((i for i in c if comp[i]), default=-1) for c in cand]
    assert locate(zero, S).tolist() == want
    if comp.all():
        assert np.array_equal(got, locate(zero, S))
    # every winner holds its state, and the all-cells variant agrees with the winners
    M = containing(ct, S)
    hit = got >= 0
    assert np.all(M[np.flatnonzero(hit), got[hit]]) and not np.any(M[~hit])
    assert np.array_equal(np.where(M.any(axis=1), np.argmax(M, axis=1), -1), got)
    for s in S[:: 97]:
        assert cs.cells_of_state(s) == np.flatnonzero(containing(ct, s)[0]).tolist()


def test_batch_of_one_is_the_batch(small_fp):
    """Policy.velocity / cell_of (plain floats) give exactly the bits of velocity_batch /
    locate; FeedbackPlan.field_z and cell_velocity are the same law."""
    pol = small_fp.policy
    S = _sample(small_fp, np.random.default_rng(8), n=300)
    cells = pol.locate(S)
    V = pol.velocity_batch(S)
    for i in range(0, len(S), 7):
        assert pol.cell_of(S[i]) == cells[i]
        if cells[i] >= 0:
            assert np.array_equal(pol.velocity(S[i]), V[i])
            assert np.array_equal(small_fp.cell_velocity(int(cells[i]), S[i])[0], V[i])
    ok = np.flatnonzero(cells >= 0)[:50]
    for i in ok:
        c = int(cells[i])
        Z = small_fp.to_z(c, S[i])
        U = small_fp.field_z(c, Z)[0]
        f = small_fp.fields[c]
        want = reference_field(KIND_GOAL if f.kind == "goal" else KIND_EXIT, f.e, f.a,
                               f.rho or 1.0, f.eps, Z[0], small_fp.config.gain,
                               small_fp.config.speed, small_fp.config.limit)
        assert np.allclose(U, want, rtol=1e-12, atol=1e-12)
        # a runtime's own gain and speed: the same law with those parameters
        U2 = table.cell_field(pol, c, Z, gain=2.0, speed=math.inf)
        U1 = table.cell_field(pol, c, Z, gain=1.0, speed=math.inf, limit="axis")
        assert np.array_equal(U2, 2.0 * U1) and np.array_equal(U, table.cell_field(pol, c, Z)[0])
