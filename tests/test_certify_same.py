"""The fast paths of :mod:`corral.certify` decide as the per-edge code does: an edge that
``_edges_pre_accepted`` skips is one ``_graph_edge`` (the loop body as it was) accepts with
no LP, and the whole report is the same with and without the skip, on genuine and on
hostile files (rows, centres, radii, normals, offsets, θ ranges pushed to and past the
tolerances, cells swapped, rows dropped; the digest recomputed so that the loader reads
them)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import corral.certify as C
from corral.planning.store import load_graph, save_graph

from .conftest import forge_stored

# deltas at and around the tolerances the edge checks use (feas 1e-9, match 1e-8, angle 1e-9,
# and 10 times those), on both sides, and plainly wrong ones
_DELTAS = (0.0, 4e-10, -9e-10, 1e-9, 1.1e-9, -2e-9, 9e-9, 1e-8, -1.1e-8, 9.9e-8, 1e-7,
           1.2e-7, -5e-7, 1e-6, 1e-3, -0.3, 2.0)


_tampered = forge_stored


def _hostile(seed):
    """A change of many edges (and a few cells) at once, each by a delta of _DELTAS."""
    def change(d):
        rng = np.random.default_rng(seed)
        m = len(d["edge_u"])
        for t in rng.choice(m, size=max(1, m // 4), replace=False):
            dl = _DELTAS[int(rng.integers(len(_DELTAS)))]
            what = int(rng.integers(9))
            lo, hi = d["edge_rows_off"][t], d["edge_rows_off"][t + 1]
            if what == 0 and hi > lo:
                r = int(rng.integers(lo, hi))
                d["edge_A"][r, int(rng.integers(4))] += dl
            elif what == 1 and hi > lo:
                d["edge_b"][int(rng.integers(lo, hi))] += dl
            elif what == 2:
                d["edge_center"][t, int(rng.integers(5))] += dl
            elif what == 3:
                d["edge_radius"][t] = d["edge_radius"][t] * (1 + dl) + dl
            elif what == 4 and d["edge_kind"][t] == 0:
                d["edge_normal"][t, int(rng.integers(4))] += dl
            elif what == 5 and d["edge_kind"][t] == 0:
                d["edge_offset"][t] += dl
            elif what == 6:
                d["edge_theta"][t, int(rng.integers(2))] += dl
            elif what == 7:
                u = int(d["edge_u"][t])
                r0, r1 = d["cell_rows_off"][u], d["cell_rows_off"][u + 1]
                d["cell_b"][int(rng.integers(r0, r1))] += dl
            else:
                u = int(d["edge_v"][t])
                r0, r1 = d["cell_rows_off"][u], d["cell_rows_off"][u + 1]
                d["cell_A"][int(rng.integers(r0, r1)), int(rng.integers(4))] += dl
    return change


@pytest.fixture(scope="module")
def graphs(small_planned, tmp_path_factory):
    """(scenario, [graph]): the genuine file and hostile ones, loaded (EdgeTable edges)."""
    sc = small_planned.scenario
    d = tmp_path_factory.mktemp("same")
    good = save_graph(d / "good.npz", small_planned.graph)
    out = [load_graph(good, sc)]
    for seed in range(6):
        out.append(load_graph(_tampered(good, d / f"h{seed}.npz", _hostile(seed)), sc))
    return sc, out


def _work(sc):
    return C._Work(C._Scene.of(sc), C._Solver(sc.tol.feas))


def test_a_pre_accepted_edge_is_one_the_per_edge_check_accepts_without_an_lp(graphs):
    sc, gs = graphs
    seen = refused = 0
    for g in gs:
        acc = C._edges_pre_accepted(_work(sc), g, g.edges)
        for t in range(len(g.edges)):
            w = _work(sc)
            C._graph_edge(w, g, g.edges[t])
            if acc[t]:
                assert not w.violations and w.solver.count == 0, t
                seen += 1
            refused += bool(w.violations)
    assert seen > 0 and refused > 20  # both sides of the test were exercised


def test_the_report_is_the_per_edge_report(graphs, monkeypatch):
    sc, gs = graphs
    fast = [C.certify_graph(sc, g, samples=2).to_dict() for g in gs]
    monkeypatch.setattr(C, "_edges_pre_accepted",
                        lambda work, graph, E: np.zeros(len(E), bool))
    slow = [C.certify_graph(sc, g, samples=2).to_dict() for g in gs]
    for a, b in zip(fast, slow, strict=True):
        a.pop("seconds")
        b.pop("seconds")
        assert a == b
    assert fast[0]["ok"] and sum(not r["ok"] for r in fast) >= 4


def test_a_graph_of_edge_objects_takes_the_per_edge_path(small_planned):
    """Edges as a tuple of Edge objects (not a table): every edge by _graph_edge."""
    from corral.planning.graph import CellGraph

    sc = small_planned.scenario
    g = small_planned.graph
    tup = CellGraph(g.cspace, tuple(g.edges))
    a, b = C.certify_graph(sc, tup, samples=0).to_dict(), C.certify_graph(
        sc, g, samples=0).to_dict()
    a.pop("seconds")
    b.pop("seconds")
    assert a == b and a["ok"]


def test_non_finite_numbers_pre_accept_nothing_the_per_edge_check_refuses(small_planned):
    """NaN and ±inf in a table made in memory (the loader refuses some of them): the skip
    raises no warning and takes only edges the per-edge check accepts with no LP."""
    import warnings

    from corral.planning.graph import CellGraph, EdgeTable

    sc = small_planned.scenario
    g = small_planned.graph
    E = g.edges
    arr = {k: np.array(getattr(E, k)) for k in ("u", "v", "lateral", "rows", "A", "b",
                                                 "normal", "offset", "theta", "center",
                                                 "radius")}
    rng = np.random.default_rng(7)
    m = len(E)
    for t in rng.choice(m, size=m // 3, replace=False):
        bad = (np.nan, np.inf, -np.inf)[int(rng.integers(3))]
        key = ("A", "b", "normal", "offset", "theta", "center", "radius")[int(rng.integers(7))]
        a = arr[key]
        if key in ("A", "b"):
            lo, hi = arr["rows"][t], arr["rows"][t + 1]
            if hi > lo:
                i = int(rng.integers(lo, hi))
                if a.ndim == 2:
                    a[i, int(rng.integers(4))] = bad
                else:
                    a[i] = bad
        elif a.ndim == 2:
            a[t, int(rng.integers(a.shape[1]))] = bad
        else:
            a[t] = bad
    h = CellGraph(g.cspace, EdgeTable(**arr))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        acc = C._edges_pre_accepted(_work(sc), h, h.edges)
    refused = 0
    with np.errstate(all="ignore"):
        for t in range(m):
            w = _work(sc)
            C._graph_edge(w, h, h.edges[t])
            if acc[t]:
                assert not w.violations and w.solver.count == 0, t
            refused += bool(w.violations)
    assert refused >= m // 4 and acc.sum() >= m // 2


# -- the C-obstacle prune: the per-piece loop as it was (a copy), the same LPs -------------

def _old_cobstacles(work, cell_slice, As, bs, ids, box):
    """(a): prune the (cell, piece) pairs by a proved distance bound, then one LP per pair
    left: ``max t`` with ``z`` in the cell and ``t`` of slack inside every C-obstacle row.

    The prune: a state of C-obstacle ``CO_k(B)`` has ``|r_i·(c − o)| <= ρ + m + W`` (or H)
    along both box axes (o, ρ: a centre and radius of B), so
    ``|c − o| <= √2 (ρ + m) + hypot(W, H)``; W, H grow with (w, h), so the cell's largest
    (w, h) (its proved box) bounds them."""
    sc, tol, solver = work.scene, work.scene.tol, work.solver
    T = sc.T
    lps = []
    tags2 = []
    for i in ids.tolist():
        k = int(cell_slice[i])
        bx = box[int(i)]
        wh = np.maximum(bx[1, 2:], 0.0)
        reach = float(np.hypot(*(sc.slices[k].M @ wh)))
        if len(sc.pieces):
            gap = np.maximum(np.maximum(bx[0, :2] - sc.piece_center,
                                        sc.piece_center - bx[1, :2]), 0.0)
            dist = np.hypot(gap[:, 0], gap[:, 1])
            near = np.flatnonzero(dist <= math.sqrt(2.0) * (sc.piece_radius + sc.margin)
                                  + reach + tol.feas)
        else:
            near = np.zeros(0, np.intp)
        A, b = As[i], bs[i]
        A0 = np.column_stack([A, np.zeros(len(A))])
        for j in near.tolist():
            G, f = sc.co_rows(k, int(j))
            # a row of the C-obstacle with the cell's whole box on its outer side separates
            # them (the box's least value of g·z is a sum of per-coordinate minima)
            low = np.sum(np.minimum(G * bx[0], G * bx[1]), axis=1)
            if np.any(low >= f):
                work.pruned += 1
                continue
            M = np.vstack([A0, np.column_stack([G, np.ones(len(G))])])
            # the variables' box: the cell's proved box (it holds the whole cell), which
            # keeps the duality bound's box term small
            lps.append(C._LP(M, np.concatenate([b, f]), np.array([0, 0, 0, 0, 1.0]),
                           np.append(bx[0], -T), np.append(bx[1], T)))
            tags2.append((int(i), int(j)))
    work.pairs += len(lps)
    sols = solver.solve(lps)
    hit = set()
    for (i, j), s, lp in zip(tags2, sols, lps, strict=True):
        if s.bound <= tol.feas:
            continue
        s = solver.tighten(lp, s)
        if s.bound <= tol.feas:
            continue
        k = int(cell_slice[i])
        if i in hit:
            continue
        hit.add(i)
        if s.x is not None and s.feasible:
            G, f = sc.co_rows(k, j)
            z = s.x[:4]
            depth = float(np.min(f - G @ z))
            if depth > tol.feas:
                wit, d = C._witness(sc, z, k)
                real = ((f"its true rectangle at the witness is {d:.4g} m from the blocked "
                         f"region (clearance {sc.margin:g} m)" if d > 0 else
                         "its true rectangle at the witness overlaps the blocked region")
                        if d < sc.margin - tol.feas
                        else "the true rectangle at the witness clears it, but the slice's "
                        "over-approximating box does not: the cell is not proved safe")
                work.add("cobstacle", i, k, f"meets the C-obstacle of convex obstacle piece "
                         f"{j} (workspace.convex_obstacles[{j}]) "
                         f"({depth:.3g} m deep); {real}", witness=wit, value=depth)
                continue
        work.add("uncertified", i, k, f"the C-obstacle of obstacle piece {j} could not be "
                 "proved disjoint from the cell")



def test_the_cobstacle_lps_are_those_of_the_per_piece_prune(graphs, monkeypatch):
    """The prune over all near pieces' rows at once keeps exactly the pairs the per-piece
    loop (copied above from the code before it) kept: the same LP arrays, in order, and the
    same report."""
    sc, gs = graphs
    seen = []
    real = C._Solver.solve

    def recording(self, lps):
        seen[-1].append([(lp.M.tobytes(), lp.u.tobytes(), lp.c.tobytes(), lp.lo.tobytes(),
                          lp.up.tobytes()) for lp in lps])
        return real(self, lps)

    monkeypatch.setattr(C._Solver, "solve", recording)
    reports = []
    for cob in (C._cobstacles, _old_cobstacles):
        monkeypatch.setattr(C, "_cobstacles", cob)
        seen.append([])
        reports.append([C.certify_graph(sc, g, samples=0).to_dict() for g in gs[:4]])
    for a, b in zip(*reports, strict=True):
        a.pop("seconds")
        b.pop("seconds")
        assert a == b
    assert seen[0] == seen[1] and sum(r["pairs"] for r in reports[0]) > 0
