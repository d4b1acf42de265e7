"""The array paths of :mod:`corral.certify` compute what the per-item code computed, bit for
bit: the HiGHS models of a batch, the cells' proved boxes, the sampled states, and check (f)'s
pre-acceptance (which may only skip a state whose exact clearance passes). Each test compares
with a copy of the former code (below) on genuine and hostile inputs."""

from __future__ import annotations

import dataclasses
import math

import highspy
import numpy as np
import pytest
import shapely

import corral.certify as C
from corral.geometry.rect import clearance, rectangles
from corral.planning.store import load_graph, save_graph

from .conftest import forge_stored
from .test_certify_same import _hostile


@pytest.fixture(scope="module")
def graphs(small_planned, tmp_path_factory):
    """(scenario, [graph]): the genuine file and hostile ones (test_certify_same's)."""
    sc = small_planned.scenario
    d = tmp_path_factory.mktemp("fast")
    good = save_graph(d / "good.npz", small_planned.graph)
    return sc, [load_graph(good, sc)] + [
        load_graph(forge_stored(good, d / f"h{seed}.npz", _hostile(seed)), sc)
        for seed in range(6)]

# ----------------------------------------------------------------- the former code, copied


def _old_model(part):
    """The arguments of ``passModel`` as ``_Solver._batch`` made them (np.vstack)."""
    inf = highspy.kHighsInf
    d = len(part[0].c)
    k = len(part)
    Ms, lo_r, up_r = [], [], []
    for lp in part if any(lp.E is not None for lp in part) else ():
        if lp.E is None or lp.e is None or not len(lp.E):
            Ms.append(lp.M)
            lo_r.append(np.full(len(lp.M), -inf))
            up_r.append(lp.u)
            continue
        Ms.append(np.vstack([lp.M, lp.E]))
        lo_r.append(np.concatenate([np.full(len(lp.M), -inf), lp.e]))
        up_r.append(np.concatenate([lp.u, lp.e]))
    if not Ms:
        Ms = [lp.M for lp in part]
        lo_r = [np.full(sum(len(x) for x in Ms), -inf)]
        up_r = [lp.u for lp in part]
    M = np.vstack(Ms)
    nrows = np.array([len(x) for x in Ms])
    owner = np.repeat(np.arange(k), nrows)
    nr = len(M)
    index = (owner[:, None] * d + np.arange(d)[None, :]).astype(np.int32).ravel()
    start = np.arange(0, nr * d + 1, d, dtype=np.int32)
    C_ = np.vstack([lp.c for lp in part])
    LO = np.vstack([lp.lo for lp in part])
    UP = np.vstack([lp.up for lp in part])
    return (k * d, nr, nr * d, int(highspy.MatrixFormat.kRowwise), 1, 0.0, -C_.ravel(),
            LO.ravel(), UP.ravel(), np.concatenate(lo_r), np.concatenate(up_r), start, index,
            np.ascontiguousarray(M).ravel(), np.zeros(k * d, np.int32))


def _old_states(sc, cell_slice, As, bs, ids, centers, samples, rng):
    """The sampled states as ``_samples`` drew them, cell by cell."""
    lo, up = sc.lo, sc.up
    chunks = []
    for i in ids:
        A, b, c, k = As[i], bs[i], centers[i], int(cell_slice[i])
        sl = sc.slices[k]
        D = rng.normal(size=(samples, 4))
        D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
        Ab = np.vstack([A, np.eye(4), -np.eye(4)])
        bb = np.concatenate([b, up, -lo])
        AD = D @ Ab.T
        slack = np.maximum(bb - Ab @ c, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(AD > 0, slack / AD, np.inf)
        smax = np.min(ratio, axis=1)
        smax = np.where(np.isfinite(smax), smax, 0.0)
        frac = np.where(np.arange(samples) % 2 == 0, 1.0 - 1e-9, rng.uniform(size=samples))
        Z = c + (smax * frac)[:, None] * D
        th = rng.uniform(sl.lo, sl.hi, samples)
        th[0] = sl.lo
        if samples > 1:
            th[1] = sl.hi
        chunks.append(np.column_stack([Z[:, :2], th, np.maximum(Z[:, 2:], 0.0)]))
    return np.vstack(chunks)


class _Recorder:
    """A HiGHS instance that keeps the arguments of every passModel."""

    def __init__(self, h, log):
        self._h, self._log = h, log

    def __getattr__(self, k):
        return getattr(self._h, k)

    def passModel(self, *a):
        self._log.append(a)
        return self._h.passModel(*a)


# ----------------------------------------------------------------- the tests


def _key(args):
    return tuple(a.dtype.str + repr(a.shape) + a.tobytes().hex() if isinstance(a, np.ndarray)
                 else repr(a) for a in args)


def test_a_batch_passes_highs_the_model_the_vstack_code_made(graphs):
    """Every batch of a certification (cells, rows, boxes, C-obstacles, exit regions with
    equality rows) reaches HiGHS as the arrays the former code made for it, byte for byte:
    every chunk of every solve, and nothing else but single LPs of them."""
    sc, gs = graphs
    seen = 0
    for g in gs[:4]:
        log, calls = [], []
        w = C._Work(C._Scene.of(sc), C._Solver(sc.tol.feas))
        w.solver.h = _Recorder(w.solver.h, log)
        real = w.solver.solve

        def solve(lps, real=real, calls=calls):
            calls.append(list(lps))
            return real(lps)

        w.solver.solve = solve
        cells = g.cspace.cells
        C._cells(w, np.array([c.slice for c in cells], np.int64),
                 [np.asarray(c.A, float) for c in cells], [np.asarray(c.b, float) for c in cells],
                 2, np.random.default_rng(0))
        for t in range(0, len(g.edges), 7):  # per-edge code: LPs with equality rows
            C._graph_edge(w, g, g.edges[t])
        chunks = {_key(_old_model(lps[i:i + C._CHUNK])) for lps in calls
                  for i in range(0, len(lps), C._CHUNK)}
        single = {_key(_old_model([lp])) for lps in calls for lp in lps}
        got = [_key(a) for a in log]
        assert chunks <= set(got) and set(got) <= chunks | single
        assert len(got) >= sum(-(-len(lps) // C._CHUNK) for lps in calls)
        seen += len(got)
    assert seen > 10


def test_the_proved_boxes_are_the_per_lp_min_and_max(graphs, monkeypatch):
    """The boxes handed to the C-obstacle check are, bit for bit (zeros' signs included),
    ``min(up_j, bound)`` and ``max(lo_j, -bound)`` applied LP by LP as before."""
    sc, gs = graphs
    got = {}
    solves = []
    real_solve = C._Solver.solve

    def solve(self, lps):
        out = real_solve(self, lps)
        solves.append((list(lps), out))
        return out

    def cob(work, cell_slice, As, bs, ids, box):
        got.update({i: box[i].copy() for i in box})

    monkeypatch.setattr(C._Solver, "solve", solve)
    monkeypatch.setattr(C, "_cobstacles", cob)
    monkeypatch.setattr(C, "_samples", lambda *a: None)
    checked = 0
    for g in gs:
        got.clear()
        solves.clear()
        w = C._Work(C._Scene.of(sc), C._Solver(sc.tol.feas))
        cells = g.cspace.cells
        As = [np.asarray(c.A, float) for c in cells]
        bs = [np.asarray(c.b, float) for c in cells]
        C._cells(w, np.array([c.slice for c in cells], np.int64), As, bs, 0,
                 np.random.default_rng(0))
        lps, sols = max(solves, key=lambda t: len(t[0]))  # the rows and boxes
        of = {id(A): i for i, A in enumerate(As)}
        lo, up = w.scene.lo, w.scene.up
        want = {i: np.vstack([lo, up]).copy() for i in got}
        for lp, s in zip(lps, sols, strict=True):
            nz = np.flatnonzero(lp.c)
            if len(nz) != 1 or abs(lp.c[nz[0]]) != 1.0:
                continue
            i, j = of[id(lp.M)], int(nz[0])
            if lp.c[j] > 0:
                want[i][1, j] = min(want[i][1, j], s.bound)
            else:
                want[i][0, j] = max(want[i][0, j], -s.bound)
        assert got.keys() == want.keys()
        for i in got:
            assert got[i].tobytes() == want[i].tobytes(), i
            checked += 1
    assert checked > 100


def test_the_sampled_states_are_the_per_cell_ones(graphs, monkeypatch):
    """The chords, fractions and angles on blocks of cells: the same states, byte for byte,
    as the per-cell loop drew (the same generator calls in the same order)."""
    sc, gs = graphs
    seen = []
    monkeypatch.setattr(C, "_sample_clearance",
                        lambda scene, S: seen.append(S.copy()) or np.full(len(S), math.inf))
    for K in (1, 2, 8):
        for g in gs[:3]:
            seen.clear()
            w = C._Work(C._Scene.of(sc), C._Solver(sc.tol.feas))
            cells = g.cspace.cells
            sl = np.array([c.slice for c in cells], np.int64)
            As = [np.asarray(c.A, float) for c in cells]
            bs = [np.asarray(c.b, float) for c in cells]
            ids = np.arange(0, len(cells), 3)
            centers = np.array([np.asarray(c.center, float) for c in cells])
            C._samples(w, sl, As, bs, ids, centers, K, np.random.default_rng(K))
            want = _old_states(w.scene, sl, As, bs, ids, centers, K, np.random.default_rng(K))
            assert len(seen) == 1 and seen[0].tobytes() == want.tobytes()


def _hostile_states(sc, n, rng):
    """States at, just inside and just outside the clearance of the obstacles' and the
    boundary's edges (axis-aligned and rotated), inside obstacles, covering them, and
    degenerate (zero width or height)."""
    m, feas = sc.workspace.clearance, sc.tol.feas
    out = []
    polys = list(sc.workspace.obstacle_polygons) + [sc.workspace.boundary_polygon]
    for _ in range(n):
        P = polys[int(rng.integers(len(polys)))]
        xy = np.asarray(P.exterior.coords)[:-1]
        a = xy[int(rng.integers(len(xy)))]
        w, h = rng.uniform(0.0, 3.0, 2) * (rng.uniform() > 0.1)
        gap = m + rng.choice([-2 * feas, -feas, -0.5 * feas, 0.0, 0.5 * feas, feas, 2 * feas,
                              1e-7, 1e-3, -1e-3, -m - 1.0, 0.3, 1.0])
        th = rng.choice([0.0, math.pi / 2, rng.uniform(-math.pi, math.pi)])
        # a rectangle whose right side is `gap` left of the corner a (axis-aligned: exact)
        out.append([a[0] - gap - w / 2, a[1], th, w, h])
    return np.array(out)


def test_a_pre_accepted_sample_clears_and_a_measured_one_is_the_exact_distance(small_planned):
    sc = small_planned.scenario
    scene = C._Scene.of(sc)
    S = _hostile_states(sc, 3000, np.random.default_rng(3))
    # collapsed and thin rectangles (GEOS's prepared test misjudges some points: w = h = 0)
    for t, wh in enumerate([(0, 0), (0, 1), (1, 0), (1e-12, 1), (1e-9, 1e-9), (1e-5, 2)]):
        S[t::7, 3:] = wh
    # states anywhere in the room; one covering the room, one inside an obstacle
    rng = np.random.default_rng(5)
    free = np.column_stack([rng.uniform(0, 16, 1000), rng.uniform(0, 9, 1000),
                            rng.uniform(-4, 4, 1000), rng.uniform(0.05, 1.0, (1000, 2))])
    S = np.vstack([S, free, [[8.0, 4.5, 0.0, 40.0, 40.0], [10.5, 6.0, 0.0, 0.1, 0.1]]])
    d = C._sample_clearance(scene, S)
    exact = clearance(S, sc.workspace.blocked)
    lim = scene.margin - scene.tol.feas
    pre = np.isinf(d) & ~np.isinf(exact)
    assert np.all(exact[np.isinf(d)] >= lim)
    meas = ~np.isinf(d)
    assert np.array_equal(d[meas], exact[meas], equal_nan=True)
    assert np.array_equal(d < lim, exact < lim)
    assert pre.sum() > 100 and (exact < lim).sum() > 100 and (meas & (exact >= lim)).sum() > 50


def test_no_pre_acceptance_without_a_margin_to_spare(small_planned, monkeypatch):
    """With no clearance and no rounding slack the threshold is not positive: every state
    is measured. With no clearance but the slack, what is pre-accepted still clears."""
    sc = small_planned.scenario
    S = _hostile_states(sc, 300, np.random.default_rng(4))
    exact = clearance(S, sc.workspace.blocked)
    scene = dataclasses.replace(C._Scene.of(sc), margin=0.0)
    d = C._sample_clearance(scene, S)
    assert np.all(exact[np.isinf(d)] >= -scene.tol.feas) and np.isinf(d).sum() > 10
    monkeypatch.setattr(C, "_SAMPLE_REL", 0.0)
    assert np.array_equal(C._sample_clearance(scene, S), exact)


def test_the_report_is_the_one_with_every_sample_measured(graphs, monkeypatch):
    sc, gs = graphs
    fast = [C.certify_graph(sc, g, samples=8).to_dict() for g in gs]
    monkeypatch.setattr(C, "_sample_clearance",
                        lambda scene, S: np.asarray(shapely.distance(
                            rectangles(S), scene.scenario.workspace.blocked), float))
    slow = [C.certify_graph(sc, g, samples=8).to_dict() for g in gs]
    for a, b in zip(fast, slow, strict=True):
        a.pop("seconds")
        b.pop("seconds")
        assert a == b


@pytest.mark.parametrize("K", [0, 1])
def test_few_samples(small_planned, K):
    rep = C.certify_graph(small_planned.scenario, small_planned.graph, samples=K)
    assert rep.ok and rep.samples == K * (len(small_planned.cspace.cells) - rep.empty_cells)


def _old_solve(solver, lps):
    """``_Solver.solve`` as it was: ``_batch`` chunk by chunk, LP by LP after a failure."""
    out = []
    for i in range(0, len(lps), C._CHUNK):
        part = lps[i:i + C._CHUNK]
        res = solver._batch(part)
        if res is None:
            res = []
            for lp in part:
                r = solver._batch([lp])
                res.extend(r if r is not None else [solver._alone_failed(lp)])
        out.extend(res)
    return out


def test_plain_lps_get_the_chunk_by_chunk_solutions(graphs):
    """The LPs without equality rows (cells, rows, boxes), solved in groups, with empty and
    contradictory cells among them (a chunk that is not optimal, then LP by LP): the same
    bounds, values, points, flags and LP count, bit for bit, as chunk by chunk."""
    sc, gs = graphs
    scene = C._Scene.of(sc)
    lps = []
    rng = np.random.default_rng(11)
    for g in gs:
        for c in g.cspace.cells:
            A, b = np.asarray(c.A, float), np.asarray(c.b, float)
            if rng.uniform() < 0.03:  # contradictory rows: infeasible
                A, b = np.vstack([A, [1.0, 0, 0, 0], [-1.0, 0, 0, 0]]), np.append(b, [-1.0, -1.0])
            for cc in (np.eye(4)[int(rng.integers(4))], -np.eye(4)[int(rng.integers(4))],
                       rng.normal(size=4)):
                lps.append(C._LP(A, b, cc, scene.lo, scene.up))
    lps = lps[:C._CHUNK * C._GROUP + 3 * C._CHUNK + 5]  # more than a group, a short tail
    new, old = C._Solver(sc.tol.feas), C._Solver(sc.tol.feas)
    a, b = new.solve(lps), _old_solve(old, lps)
    assert new.count == old.count and len(a) == len(b) == len(lps)
    for s, t in zip(a, b, strict=True):
        assert (s.bound, s.value, s.feasible, s.infeasible) == (t.bound, t.value, t.feasible,
                                                                t.infeasible) or (
            s.value is None and t.value is None)
        assert (s.x is None and t.x is None) or s.x.tobytes() == t.x.tobytes()
    assert sum(s.infeasible for s in a) > 5 and sum(s.feasible for s in a) > 100
