"""The C-space: cells tile the model's free set exactly, every cell is truly free, exit regions
lie on both cells, on the small fixture, the paper example and generated scenes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from corral import scenario_from_dict
from corral.cspace import build_cspace
from corral.cspace.build import _slice_task
from corral.cspace.coverage import coverage, sample_states, truly_free
from corral.cspace.rows import cobstacle_rows, district_rows, shape_rows4, workspace_rows
from corral.geometry.rect import clearance
from corral.pipeline import plan_scenario
from corral.tolerance import DEFAULT_TOL

from .conftest import small_dict


def model_free(cs, scenario, k, Z4):
    """The model's free set of slice k, from the rows alone (independent of the cells):
    in some district, inside workspace and shape rows, outside every C-obstacle."""
    sl = cs.slices[k]
    As, bs = shape_rows4(scenario.abstraction)
    G, e = scenario.workspace.hull_rows
    Aw, bw = workspace_rows(G, e, sl, cs.clearance, tol=cs.tol)
    ok = np.all(Z4 @ As.T <= bs, axis=1) & np.all(Z4 @ Aw.T <= bw, axis=1)
    ind = np.zeros(len(Z4), bool)
    for D in cs.districts:
        Ad, bd = district_rows(D)
        ind |= np.all(Z4 @ Ad.T <= bd, axis=1)
    ok &= ind
    for B in cs.obstacles:
        A, b = cobstacle_rows(B, sl, cs.clearance, tol=cs.tol)
        ok &= np.any(Z4 @ A.T > b, axis=1)
    return ok


def _sample4(scenario, n, rng):
    S = sample_states(scenario, n, rng)
    return S[:, [0, 1, 3, 4]]


def check_tiling(planned, n=3000, seed=0):
    cs, sc = planned.cspace, planned.scenario
    rng = np.random.default_rng(seed)
    for k in range(len(cs.slices)):
        Z = _sample4(sc, n, rng)
        free = model_free(cs, sc, k, Z)
        counts = cs.cells_containing(Z, k).sum(axis=1)
        assert np.all(counts[free] == 1), f"slice {k}: a free state in {counts[free].max()} cells"
        assert np.all(counts[~free] == 0), f"slice {k}: an occupied state inside a cell"


def sample_in_cells(cs, rng, per_cell=20):
    """Random points inside each cell: convex combinations of its vertices."""
    out, owner = [], []
    for c in cs.cells:
        Wt = rng.dirichlet(np.ones(len(c.vertices)) * 0.3, size=per_cell)
        out.append(Wt @ c.vertices)
        owner.append(np.full(per_cell, c.index))
        out.append(c.vertices)  # the vertices themselves: the extreme states
        owner.append(np.full(len(c.vertices), c.index))
    return np.vstack(out), np.concatenate(owner)


def check_cells_truly_free(planned, seed=0, per_cell=20):
    cs, sc = planned.cspace, planned.scenario
    rng = np.random.default_rng(seed)
    Z, owner = sample_in_cells(cs, rng, per_cell)
    slc = np.array([cs.cells[i].slice for i in owner])
    lo = np.array([cs.slices[k].lo for k in slc])
    hi = np.array([cs.slices[k].hi for k in slc])
    for frac in (0.0, 0.25, 0.5, 0.81, 1.0):
        th = lo + frac * (hi - lo)
        S = np.column_stack([Z[:, :2], th, Z[:, 2:]])
        gap = clearance(S, sc.workspace.blocked)
        worst = int(np.argmin(gap))
        assert gap[worst] >= cs.clearance - cs.tol.feas, (
            f"cell {owner[worst]} state {S[worst]} has clearance {gap[worst]:.6g} < "
            f"{cs.clearance}")
        H, K = sc.abstraction.shape_rows()
        assert np.all(Z[:, 2:] @ H.T <= K + cs.tol.feas)


#: The least step (× tol.feas) across a lateral exit region in check_exit_regions: more than
#: the containment tests' tolerance, so that a step into Q is outside P.
EXIT_STEP_FLOOR = 2.0


def check_exit_regions(planned, samples=5, seed=0):
    g, cs = planned.graph, planned.cspace
    tol = cs.tol
    rng = np.random.default_rng(seed)
    for e in g.edges:
        P, Q = cs.cells[e.u], cs.cells[e.v]
        reg = e.region
        c4 = reg.center[[0, 1, 3, 4]]
        assert P.contains(c4, tol=tol)[0] and Q.contains(c4, tol=tol)[0]
        assert reg.radius > tol.min_radius
        if e.kind == "lateral":
            assert P.slice == Q.slice
            # the region is on the boundary of both: on a facet row of P and of Q
            assert np.min(np.abs(P.A @ c4 - P.b)) <= tol.feas
            assert np.min(np.abs(Q.A @ c4 - Q.b)) <= tol.feas
            assert abs(reg.normal @ c4 - reg.offset) <= tol.feas
            # points of P just inside the exit facet, pushed across, land in Q. The step is
            # 1e-4 r_E (at least EXIT_STEP_FLOOR × tol.feas: min_radius allows regions with
            # 1e-4 r_E below tol.feas, where the containment tests below could not tell the
            # sides apart), or half the distance to the next facet of P (backwards) or of Q
            # (forwards) when a sliver cell is thinner than that along the normal
            step = min(max(1e-4 * reg.radius, EXIT_STEP_FLOOR * tol.feas),
                       0.5 * _reach_along(P, c4, -reg.normal, tol),
                       0.5 * _reach_along(Q, c4, reg.normal, tol))
            assert step > tol.feas, "an exit centre with no room on one side"
            assert Q.contains(c4 + step * reg.normal, tol=tol)[0]
            assert P.contains(c4 - step * reg.normal, tol=tol)[0]
            assert not P.contains(c4 + step * reg.normal, tol=tol)[0]
        else:
            q = len(cs.slices)
            assert (Q.slice - P.slice) % q in (1, q - 1)
            th = reg.theta[0]
            assert bool(cs.slices[P.slice].contains_angle(th, tol=tol))
            assert bool(cs.slices[Q.slice].contains_angle(th, tol=tol))
        # random points of the region lie in both cells
        if e.kind == "lateral":
            pts = _points_in_region(reg.A, reg.b, reg.normal, reg.offset, rng, samples)
        else:
            pts = _points_in_region(reg.A, reg.b, None, 0.0, rng, samples)
        assert np.all(P.contains(pts, tol=tol)) and np.all(Q.contains(pts, tol=tol))


def _reach_along(C, z, u, tol):
    """How far from z (on C's boundary) the ray z + t u stays in cell C: the least t at which
    a row of C that the ray approaches (a . u > 0) and that z does not lie on is reached."""
    rate = C.A @ u
    slack = C.b - C.A @ z
    hit = (rate > 1e-12) & (slack > tol.feas)
    return float(np.min(slack[hit] / rate[hit])) if np.any(hit) else np.inf


def _points_in_region(A, b, normal, offset, rng, n):
    """Random points of {A z <= b} (∩ {normal.z = offset}) by hit-and-run from its centre."""
    from corral.geometry.hpoly import chebyshev_ball

    if normal is None:
        c, _ = chebyshev_ball(A, b)
        basis = np.eye(4)
    else:
        c, _ = chebyshev_ball(A, b, A_eq=normal[None, :], b_eq=[offset])
        basis = np.linalg.svd(normal[None, :])[2][1:]  # 3 directions in the hyperplane
    pts = []
    z = c.copy()
    for _ in range(n):
        d = rng.normal(size=len(basis)) @ basis
        d /= np.linalg.norm(d)
        Ad = A @ d
        slack = b - A @ z
        with np.errstate(divide="ignore", invalid="ignore"):
            t = slack / Ad
        hi = np.min(t[Ad > 1e-15], initial=np.inf)
        lo = np.max(t[Ad < -1e-15], initial=-np.inf)
        z = z + rng.uniform(lo, hi) * d
        pts.append(z.copy())
    return np.array(pts)


def test_small_tiles_free_set(small_planned):
    check_tiling(small_planned)


def test_small_cells_truly_free(small_planned):
    check_cells_truly_free(small_planned)


def test_small_exit_regions(small_planned):
    check_exit_regions(small_planned)
    assert len(small_planned.graph.edges) > 0


def test_paper_tiles_free_set(paper_planned):
    check_tiling(paper_planned, n=2000)


def test_paper_cells_truly_free(paper_planned):
    check_cells_truly_free(paper_planned, per_cell=10)


def test_paper_exit_regions(paper_planned):
    check_exit_regions(paper_planned)


def test_cells_are_immutable(small_planned):
    c = small_planned.cspace.cells[0]
    with pytest.raises(ValueError):
        c.A[0, 0] = 1.0
    with pytest.raises(AttributeError):
        c.radius = 3.0  # type: ignore[misc]


def test_cells_disjoint_interiors_by_lp(small_planned):
    """No two cells of one slice share interior (LP on each pair with overlapping boxes)."""
    from corral.geometry.hpoly import chebyshev_ball

    cs = small_planned.cspace
    for k in range(len(cs.slices)):
        ids = [c.index for c in cs.cells if c.slice == k]
        for i in ids:
            for j in ids:
                if j <= i:
                    continue
                P, Q = cs.cells[i], cs.cells[j]
                if np.any(P.bbox[1] <= Q.bbox[0]) or np.any(Q.bbox[1] <= P.bbox[0]):
                    continue
                _, r = chebyshev_ball(np.vstack([P.A, Q.A]), np.concatenate([P.b, Q.b]))
                assert r <= cs.tol.min_radius, f"cells {i} and {j} overlap (ball {r})"


def test_coverage_is_a_fraction_and_improves_with_finer_slices():
    sc20 = scenario_from_dict(small_dict())
    sc10 = scenario_from_dict(small_dict(abstraction={"slice_deg": 10, "slice_offset_deg": -5}))
    c20 = coverage(build_cspace(sc20), sc20, samples=1500, seed=1)
    c10 = coverage(build_cspace(sc10), sc10, samples=1500, seed=1)
    assert 0.0 < c20.fraction < 1.0 and c20.free == 1500
    assert c10.fraction > c20.fraction


def test_truly_free_agrees_with_clearance():
    sc = scenario_from_dict(small_dict())
    rng = np.random.default_rng(0)
    S = sample_states(sc, 500, rng)
    f = truly_free(sc, S)
    assert f.any() and (~f).any()


def test_slice_task_base_respects_districts():
    sc = scenario_from_dict(small_dict())
    cs = build_cspace(sc)
    sl = cs.slices[0]
    pieces = _slice_task(sl, 1, cs.districts[0], np.arange(0), cs.obstacles,
                         sc.workspace.hull_rows, sc.abstraction, sc.workspace.clearance, cs.tol)
    assert len(pieces) == 1  # no obstacles: the base prism itself



def test_cells_keep_the_frozen_decomposition_arrays_and_copy_writable_ones():
    from corral.cspace.build import Cell
    from corral.cspace.decompose import Piece, decompose, make_piece

    sc = scenario_from_dict(small_dict())
    cs = build_cspace(sc)
    for c in cs.cells:
        for a in (c.A, c.b, c.vertices, c.center):
            assert not a.flags.writeable and a.flags.c_contiguous and a.dtype == np.float64
            assert not (isinstance(a.base, np.ndarray) and a.base.flags.writeable)
    # decompose's pieces are frozen views: a cell keeps them as they are
    base = make_piece(np.vstack([np.eye(4), -np.eye(4)]), np.ones(8), tol=DEFAULT_TOL)
    assert base is not None
    G = np.array([[1.0, 0, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 0], [0, -1, 0, 0]])
    pieces = decompose(base, [(G, np.array([0.2, 0.2, 0.2, 0.2]))], tol=DEFAULT_TOL)
    assert len(pieces) == 4
    cell = Cell.from_piece(pieces[0], index=0, slice=0, district=1)
    assert cell.A is pieces[0].A and cell.vertices is pieces[0].V
    # a writable array, or a read-only view of a writable one, is copied
    A = np.vstack([np.eye(4), -np.eye(4)])
    view = A[:4]
    view.setflags(write=False)
    p = Piece(A=view, b=np.ones(4), V=np.zeros((1, 4)), center=np.zeros(4), radius=1.0)
    cell = Cell.from_piece(p, index=0, slice=0, district=1)
    assert cell.A is not view and not cell.A.flags.writeable and cell.b is not p.b
    A[0, 0] = 7.0
    assert cell.A[0, 0] == 1.0
    # no obstacle: the base's own arrays are the caller's, left writable
    only = decompose(base, [], tol=DEFAULT_TOL)
    assert len(only) == 1 and base.A.flags.writeable
    assert not np.shares_memory(only[0].A, base.A)
    np.testing.assert_array_equal(only[0].A, base.A)
    np.testing.assert_array_equal(only[0].V, base.V)


def test_task_pieces_travel_as_flat_arrays_and_cells_view_them_read_only():
    import pickle

    from corral.cspace.build import _cell_task, build_inputs, cspace_from_tasks
    from corral.cspace.decompose import Pieces

    sc = scenario_from_dict(small_dict())
    ref = build_cspace(sc, workers=1)
    inputs = build_inputs(sc)
    results = [_cell_task(inputs.shared, t) for t in inputs.tasks]
    assert all(isinstance(r, Pieces) for r in results)
    r = max(results, key=len)
    assert len(r) == len(list(r)) == len(r[:]) > 1 and r[-1].radius == r.flat[6][-1]
    assert np.shares_memory(r[0].A, r.flat[0])  # views, not copies
    # what a worker sends back: the 7 arrays only, which arrive writable
    back = [pickle.loads(pickle.dumps(x)) for x in results]
    assert all(x._list is None for x in back) and back[0].flat[0].flags.writeable
    cs = cspace_from_tasks(sc, inputs, list(zip(inputs.tasks, back, strict=True)), seconds=0)
    assert len(cs.cells) == len(ref.cells)
    for c, d in zip(cs.cells, ref.cells, strict=True):
        assert (c.index, c.slice, c.district, c.radius) == (d.index, d.slice, d.district, d.radius)
        for x, y in ((c.A, d.A), (c.b, d.b), (c.vertices, d.vertices), (c.center, d.center)):
            assert np.array_equal(x, y) and not x.flags.writeable
            assert not (isinstance(x.base, np.ndarray) and x.base.flags.writeable)
    assert len(Pieces.empty()) == 0 and not Pieces.empty()


def test_tasks_with_bit_identical_base_rows_share_the_base_piece(monkeypatch):
    """examples/paper.toml's slices come in mirror pairs (θ, -θ) whose box rows are equal
    bit for bit: their tasks of a district make the base once, and every task's pieces are
    those of a task made alone (no memo)."""
    from corral import load_scenario
    from corral.cspace import build as b
    from corral.cspace.rows import SliceRows

    sc = load_scenario("examples/paper.toml")
    inputs = b.build_inputs(sc)
    made = []
    orig = b.make_piece

    def spy(A, bb, *, tol):
        made.append(1)
        return orig(A, bb, tol=tol)

    monkeypatch.setattr(b, "make_piece", spy)
    shared = inputs._shared(SliceRows(inputs.obstacles, inputs.clearance, tol=inputs.tol))
    results = [b._cell_task(shared, t) for t in inputs.tasks]
    assert 0 < len(made) < len(inputs.tasks)  # some bases were shared
    for (k, di), r in zip(inputs.tasks, results, strict=True):
        alone = b._slice_task(inputs.slices[k], di + 1, inputs.districts[di],
                              inputs.relevant[di], inputs.obstacles, inputs.hull,
                              inputs.abstraction, inputs.clearance, inputs.tol)
        assert len(alone) == len(r)
        for x, y in zip(alone.flat, r.flat, strict=True):
            assert np.array_equal(x, y)


def _auto_districts_recursive(boundary, obstacles, reach, max_obstacles, tol):
    """auto_districts as it was written: one piece at a time, depth first (the reference)."""
    import shapely
    from shapely.geometry import Polygon
    from shapely.strtree import STRtree

    from corral.cspace.districts import _best_cut, relevant_obstacles
    from corral.geometry.polygon import clean_ring, convex_pieces

    polys = [Polygon(o) for o in obstacles]
    tree = STRtree(polys)
    bounds = np.array([p.bounds for p in polys], float).reshape(-1, 4)
    out = []

    def split(P):
        minx, miny, maxx, maxy = P.bounds
        idx = relevant_obstacles(P, tree, reach)
        if len(idx) <= max_obstacles or max(maxx - minx, maxy - miny) <= 2.0 * reach:
            out.append(clean_ring(np.asarray(P.exterior.coords), tol=tol))
            return
        ob = bounds[idx]
        if maxx - minx >= maxy - miny:
            m = _best_cut(minx, maxx, ob[:, 0], ob[:, 2], reach)
            halves = [shapely.box(minx - 1, miny - 1, m, maxy + 1),
                      shapely.box(m, miny - 1, maxx + 1, maxy + 1)]
        else:
            m = _best_cut(miny, maxy, ob[:, 1], ob[:, 3], reach)
            halves = [shapely.box(minx - 1, miny - 1, maxx + 1, m),
                      shapely.box(minx - 1, m, maxx + 1, maxy + 1)]
        for H in halves:
            for piece in shapely.get_parts(P.intersection(H)):
                if isinstance(piece, Polygon) and piece.area > tol.feas * max(1.0, piece.length):
                    split(piece)

    for piece in convex_pieces(boundary, tol=tol):
        split(Polygon(piece))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_districts_level_by_level_is_the_recursive_split(seed):
    """The same districts, bit for bit and in the same order, as the depth-first recursion,
    on an L-shaped room (two convex roots) with random obstacles, some dense spots."""
    from shapely.geometry import Polygon

    from corral.cspace.districts import auto_districts

    rng = np.random.default_rng(seed)
    boundary = Polygon([(0, 0), (40, 0), (40, 12), (14, 12), (14, 30), (0, 30)])
    obs = []
    for x, y in rng.uniform([0.5, 0.5], [39, 29], (90, 2)):
        if boundary.contains(Polygon([(x, y), (x + 0.6, y), (x + 0.6, y + 0.6)])):
            a, b = rng.uniform(0.2, 1.2, 2)
            obs.append(np.array([[x, y], [x + a, y], [x + a, y + b], [x, y + b]]))
    for max_obs in (1, 3, 8):
        ref = _auto_districts_recursive(boundary, obs, 0.9, max_obs, DEFAULT_TOL)
        got = auto_districts(boundary, obs, 0.9, max_obs, tol=DEFAULT_TOL)
        assert len(got) == len(ref) > 4
        for g, r in zip(got, ref, strict=True):
            assert g.shape == r.shape and np.array_equal(g, r)

# ---- generated scenes -----------------------------------------------------------------------

@st.composite
def scenes(draw):
    n = draw(st.integers(0, 4))
    obs = []
    for _ in range(n):
        x = draw(st.floats(1.5, 10.5))
        y = draw(st.floats(1.5, 6.5))
        kind = draw(st.sampled_from(["rect", "tri"]))
        a = draw(st.floats(0.2, 1.5))
        b = draw(st.floats(0.2, 1.5))
        if kind == "rect":
            obs.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            obs.append([[x, y], [x + a, y + 0.1 * b], [x + 0.3 * a, y + b]])
    slice_deg = draw(st.sampled_from([30, 45, 60]))
    return {
        "name": "gen",
        "workspace": {"boundary": [[0, 0], [12, 0], [12, 8], [0, 8]], "obstacles": obs,
                      "districts": "auto", "clearance": 0.05},
        "abstraction": {"slice_deg": slice_deg, "slice_offset_deg": -slice_deg / 2,
                        "width": [0.5, 2.0], "height": [0.5, 2.0], "w_plus_h": [1.0, 3.5]},
        "start": {"x": 0.7, "y": 0.7, "theta_deg": 0, "width": 0.6, "height": 0.6},
        "goal": {"x": 11.3, "y": 7.3, "theta_deg": 0, "width": 0.6, "height": 0.6},
    }


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_generated_scenes_cells_match_free_set(d):
    from corral.errors import ScenarioError

    try:
        sc = scenario_from_dict(d)
    except ScenarioError:
        return  # an obstacle drawn over the start or goal: not a scene
    planned = plan_scenario(sc)
    check_tiling(planned, n=400)
    check_cells_truly_free(planned, per_cell=4)
    check_exit_regions(planned)


# ---- fast build: batched subtraction, convex merging, graph vertex tests ------------------

def _pieces_of(cs, k, district):
    from corral.cspace.decompose import Piece

    return [Piece(c.A, c.b, c.vertices, c.center, c.radius) for c in cs.cells
            if c.slice == k and c.district == district]


def test_subtract_all_is_subtract_piece_by_piece(small_planned):
    from corral.cspace.decompose import subtract, subtract_all

    cs = small_planned.cspace
    pieces = [p for k in range(3) for d in range(1, len(cs.districts) + 1)
              for p in _pieces_of(cs, k, d)]
    for B in cs.obstacles:
        G, f = cobstacle_rows(B, cs.slices[0], cs.clearance, tol=cs.tol)
        together = subtract_all(pieces, G, f, tol=cs.tol)
        alone = [q for p in pieces for q in subtract(p, G, f, tol=cs.tol)]
        assert len(together) == len(alone)
        for x, y in zip(together, alone, strict=True):
            np.testing.assert_array_equal(x.A, y.A)
            np.testing.assert_allclose(x.V, y.V, atol=1e-9)



def test_dedupe_rows_keeps_first_occurrences_and_tightest_offsets():
    """dedupe_rows against a plain reference: rows in order of first occurrence, each with the
    smallest offset of its duplicates (normals equal up to tol.match)."""
    from corral.cspace.rows import dedupe_rows

    rng = np.random.default_rng(3)
    base = rng.normal(size=(5, 4))
    base /= np.linalg.norm(base, axis=1)[:, None]
    pick = rng.integers(0, 5, 14)
    A = base[pick] + rng.uniform(-1e-10, 1e-10, (14, 4)) * DEFAULT_TOL.match
    b = rng.uniform(0, 1, 14)
    A2, b2 = dedupe_rows(A, b, tol=DEFAULT_TOL)
    seen: list[int] = []
    for i, p in enumerate(pick):
        if p not in [pick[j] for j in seen]:
            seen.append(i)
    np.testing.assert_array_equal(A2, A[seen])
    np.testing.assert_array_equal(b2, [b[pick == pick[i]].min() for i in seen])
