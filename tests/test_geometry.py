"""The geometry core: polytopes, polygons, the over-approximating box and C-obstacle rows,
checked against exact polygon geometry (shapely)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from corral.cspace.rows import cobstacle_rows, workspace_rows
from corral.cspace.slices import make_slices, tight_kappa_ok
from corral.geometry import Polytope
from corral.geometry.polygon import clean_ring, convex_pieces, halfplanes, is_convex
from corral.geometry.rect import rectangle_corners
from corral.scenario import Abstraction
from corral.tolerance import DEFAULT_TOL


def test_polytope_is_immutable_and_derives_data():
    P = Polytope(np.vstack([np.eye(4), -np.eye(4)]), 2 * np.ones(8))
    with pytest.raises(ValueError):
        P.A[0, 0] = 5.0
    with pytest.raises(AttributeError):
        P.A = np.zeros((1, 4))  # type: ignore[misc]
    assert P.radius == pytest.approx(2.0)
    assert len(P.vertices) == 16
    assert P.volume == pytest.approx(4.0**4)


def test_clean_ring_orientation_duplicates_and_collinear():
    cw = [[0, 0], [0, 1], [0, 1], [1, 1], [1, 0.5], [1, 0], [0, 0]]
    V = clean_ring(cw)
    assert len(V) == 4
    assert Polygon(V).exterior.is_ccw


@pytest.mark.parametrize("poly", [
    Polygon([(0, 0), (4, 0), (4, 4), (3, 4), (3, 1), (0, 1)]),
    Polygon([(0, 0), (4, 0), (4, 4), (0, 4)], holes=[[(1, 1), (2, 1), (2, 2), (1, 2)]]),
    Polygon([(0, 0), (2, 1), (4, 0), (3, 2), (4, 4), (2, 3), (0, 4), (1, 2)]),
])
def test_convex_pieces_cover_exactly(poly):
    pieces = convex_pieces(poly)
    polys = [Polygon(p) for p in pieces]
    assert all(is_convex(p) for p in pieces)
    union = shapely.union_all(polys)
    assert union.symmetric_difference(poly).area < 1e-9
    assert sum(p.area for p in polys) == pytest.approx(poly.area)  # disjoint interiors


def _abstraction(wmin, wmax, hmin, hmax, slice_deg):
    return Abstraction(slice_deg=slice_deg, width=(wmin, wmax), height=(hmin, hmax))


@settings(max_examples=200, deadline=None)
@given(
    slice_deg=st.sampled_from([5, 10, 20, 30, 45, 60, 90, 120]),
    w=st.floats(0.05, 6), h=st.floats(0.05, 6), frac=st.floats(0, 1), k=st.integers(0, 71),
)
def test_box_contains_every_rectangle_of_its_slice(slice_deg, w, h, frac, k):
    """κ rule: the box of slice k contains the true rectangle for every θ in the slice, for
    every shape the rows allow (thin rectangles and large slices included)."""
    ab = _abstraction(0.05, 6, 0.05, 6, slice_deg)
    slices = make_slices(ab, tol=DEFAULT_TOL)
    sl = slices[k % len(slices)]
    theta = sl.lo + frac * (sl.hi - sl.lo)
    C = rectangle_corners([0, 0, theta, w, h])
    W, H = sl.M @ np.array([w, h])
    local = C @ sl.axes.T
    assert np.all(np.abs(local[:, 0]) <= W + 1e-12)
    assert np.all(np.abs(local[:, 1]) <= H + 1e-12)


def test_kappa_rule_uses_cos_only_when_ratios_allow():
    d = math.radians(10)
    assert tight_kappa_ok(_abstraction(2.1, 5.9, 2.1, 5.9, 20), d, tol=DEFAULT_TOL)
    assert not tight_kappa_ok(_abstraction(0.1, 5.9, 2.1, 5.9, 20), d,
                              tol=DEFAULT_TOL)  # w/h can be tiny
    # cos δ would be wrong for a thin rectangle: at φ = atan(h/w) inside the slice its
    # projection on r1 is the half-diagonal, more than the "tight" half-extent
    w, h = 4.0, 0.1
    sl = make_slices(_abstraction(0.1, 5.9, 0.1, 5.9, 20), tol=DEFAULT_TOL)[3]
    phi = math.atan2(h, w)
    C = rectangle_corners([0, 0, sl.mid + phi, w, h])
    along_r1 = np.max(np.abs(C @ sl.axes[0]))
    W_tight = (w / 2) * math.cos(d) + (h / 2) * math.sin(d)
    assert along_r1 > W_tight + 1e-3
    assert sl.kappa == 1.0
    W = (sl.M @ np.array([w, h]))[0]
    assert along_r1 <= W


def _random_convex(rng, n=None):
    n = n or int(rng.integers(3, 8))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(0.2, 2.0)
    P = np.column_stack([np.cos(ang), np.sin(ang)]) * r * rng.uniform(0.3, 1.0, (n, 1))
    P = P + rng.uniform(-3, 3, 2)
    hull = Polygon(P).convex_hull
    return clean_ring(np.asarray(hull.exterior.coords))


@pytest.mark.parametrize("seed", range(6))
def test_cobstacle_rows_are_sound_against_exact_geometry(seed):
    """A state outside CO_k(B) (some row violated) has its true rectangle at distance >= m
    from B for every θ of the slice."""
    rng = np.random.default_rng(seed)
    slice_deg = [10, 20, 45, 90, 120, 30][seed]
    ab = _abstraction(0.1, 4.0, 0.1, 4.0, slice_deg)
    slices = make_slices(ab, tol=DEFAULT_TOL)
    m = 0.05
    n_free = n_hit = 0
    for _ in range(15):
        B = _random_convex(rng)
        PB = Polygon(B)
        sl = slices[int(rng.integers(len(slices)))]
        A, b = cobstacle_rows(B, sl, m, tol=DEFAULT_TOL)
        Z = np.column_stack([rng.uniform(-6, 6, (300, 2)), rng.uniform(0.1, 4.0, (300, 2))])
        slack = Z @ A.T - b
        free = np.any(slack > 1e-9, axis=1)
        for frac in (0.0, 0.37, 1.0):
            th = sl.lo + frac * (sl.hi - sl.lo)
            S = np.column_stack([Z[:, :2], np.full(len(Z), th), Z[:, 2:]])
            R = shapely.polygons(rectangle_corners(S))
            dist = shapely.distance(R, PB)
            assert np.all(dist[free] >= m - 1e-9), "model-free state too close to obstacle"
        n_free += int(free.sum())
        n_hit += int((~free).sum())
    assert n_free > 0 and n_hit > 0  # both sides exercised


def test_workspace_rows_keep_box_inside():
    ab = _abstraction(0.5, 3.0, 0.5, 3.0, 30)
    sl = make_slices(ab, tol=DEFAULT_TOL)[1]
    G = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    e = np.array([10.0, 0, 5, 0])
    A, b = workspace_rows(G, e, sl, 0.1, tol=DEFAULT_TOL)
    rng = np.random.default_rng(3)
    Z = np.column_stack([rng.uniform(0, 10, 2000), rng.uniform(0, 5, 2000),
                         rng.uniform(0.5, 3, (2000, 2))])
    ok = np.all(Z @ A.T <= b, axis=1)
    assert ok.any()
    box = shapely.box(0.1, 0.1, 9.9, 4.9)
    for frac in (0, 0.5, 1):
        th = sl.lo + frac * (sl.hi - sl.lo)
        S = np.column_stack([Z[ok, :2], np.full(ok.sum(), th), Z[ok, 2:]])
        R = shapely.polygons(rectangle_corners(S))
        assert np.all(shapely.covers(box, R))


# ---- the LP core: HiGHS through highspy, batched Chebyshev balls, stable vertex order ----

def _random_polytope(rng, m, d=4, empty=False):
    """m random unit rows around the origin (bounded: a box is added), optionally emptied."""
    A = rng.normal(size=(m, d))
    b = rng.uniform(0.2, 1.5, m)
    I = np.eye(d)
    A = np.vstack([A, I, -I])
    b = np.concatenate([b, np.full(2 * d, 2.0)])
    if empty:  # a row and its opposite, shifted apart
        A = np.vstack([A, I[:1], -I[:1]])
        b = np.concatenate([b, [-0.5], [-0.5]])
    return A, b


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 12))
def test_chebyshev_balls_match_single_solves(seed, n):
    from corral.geometry.hpoly import chebyshev_ball, chebyshev_balls

    rng = np.random.default_rng(seed)
    blocks = []
    for _ in range(n):
        A, b = _random_polytope(rng, int(rng.integers(3, 12)), empty=bool(rng.random() < 0.3))
        if rng.random() < 0.3:  # inside a hyperplane through the interior
            a = rng.normal(size=4)
            a /= np.linalg.norm(a)
            blocks.append((A, b, a[None, :], [float(rng.uniform(-0.1, 0.1))]))
        else:
            blocks.append((A, b))
    C, R = chebyshev_balls(blocks, chunk=int(rng.integers(1, 6)))
    for blk, c, r in zip(blocks, C, R, strict=True):
        eq = (blk[2], blk[3]) if len(blk) > 2 else (None, None)
        c1, r1 = chebyshev_ball(blk[0], blk[1], A_eq=eq[0], b_eq=eq[1])
        if c1 is None or r1 < 1e-7:  # empty or flat: both say "no ball"
            assert not r > 1e-6
            continue
        assert r == pytest.approx(r1, abs=1e-7)
        A, b = np.asarray(blk[0]), np.asarray(blk[1])
        assert np.all(A @ c + r * np.linalg.norm(A, axis=1) <= b + 1e-6) or eq[0] is not None
        assert np.all(A @ c <= b + 1e-7)
        if eq[0] is not None:
            assert abs(float(eq[0][0] @ c) - eq[1][0]) <= 1e-7


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_chebyshev_ball_agrees_with_linprog(seed):
    from scipy.optimize import linprog

    from corral.geometry.hpoly import chebyshev_ball

    rng = np.random.default_rng(seed)
    A, b = _random_polytope(rng, 8, empty=bool(rng.random() < 0.3))
    n = np.linalg.norm(A, axis=1)
    res = linprog(np.r_[np.zeros(4), -1.0], A_ub=np.column_stack([A, n]), b_ub=b,
                  bounds=[(None, None)] * 4 + [(0, None)], method="highs")
    c, r = chebyshev_ball(A, b)
    if res.status == 2:
        assert c is None and r == -np.inf
    else:
        assert res.status == 0 and r == pytest.approx(-res.fun, abs=1e-8)


def test_lp_counts_count_and_reset():
    from corral.geometry.hpoly import chebyshev_ball, chebyshev_balls, lp_counts

    lp_counts(reset=True)
    A, b = _random_polytope(np.random.default_rng(0), 5)
    chebyshev_ball(A, b)
    chebyshev_balls([(A, b)] * 5, chunk=2)
    c = lp_counts(reset=True)
    assert c["highs"] == 1 and c["highs_batch"] == 3 and c["highs_batch_blocks"] == 5
    assert lp_counts() == {}


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_vertex_order_does_not_depend_on_the_interior_point(seed):
    """Degenerate polytopes (boxes cut by random rows): the vertex list, order included, is
    the same from two different interior points."""
    from corral.geometry.hpoly import chebyshev_ball, vertices

    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, 4).round(1)
    hi = lo + rng.uniform(0.5, 2, 4).round(1)
    I = np.eye(4)
    a = rng.normal(size=4)
    a /= np.linalg.norm(a)
    mid = (lo + hi) / 2
    A = np.vstack([I, -I, a])
    b = np.concatenate([hi, -lo, [a @ mid + 0.2]])
    c, r = chebyshev_ball(A, b)
    assert r > 0.1
    V1 = vertices(A, b, c)
    V2 = vertices(A, b, c + 0.5 * r * rng.uniform(-1, 1, 4) / 2)
    assert V1.shape == V2.shape and len(V1) >= 16
    np.testing.assert_allclose(V1, V2, atol=1e-9)


def test_chebyshev_ball_falls_back_to_linprog(monkeypatch):
    from corral.geometry import hpoly

    A, b = _random_polytope(np.random.default_rng(5), 6)
    c0, r0 = hpoly.chebyshev_ball(A, b)
    monkeypatch.setattr(hpoly, "_highs_ball", lambda *a: (None, "failed"))
    hpoly.lp_counts(reset=True)
    c1, r1 = hpoly.chebyshev_ball(A, b)
    assert hpoly.lp_counts()["linprog"] >= 1
    assert r1 == pytest.approx(r0, abs=1e-8)
    Ae, be = _random_polytope(np.random.default_rng(6), 6, empty=True)
    assert hpoly.chebyshev_ball(Ae, be)[0] is None  # infeasible, through linprog too


def _mixed_obstacles(rng, n):
    """Convex obstacles of 3 to 8 vertices and axis-aligned rectangles (whose edge normals
    repeat the box axes at a slice centred on 0: rows the dedupe merges)."""
    from scipy.spatial import ConvexHull

    out = []
    for i in range(n):
        if i % 3 == 0:
            x, y = rng.uniform(-5, 5, 2)
            a, b = rng.uniform(0.1, 2, 2)
            out.append(np.array([[x, y], [x + a, y], [x + a, y + b], [x, y + b]]))
        else:
            P = rng.uniform(-3, 3, (int(rng.integers(3, 9)), 2)) + rng.uniform(-5, 5, 2)
            out.append(P[ConvexHull(P).vertices])  # counter-clockwise
    return out


def test_dedupe_rows_merges_to_the_tightest_offset_in_first_order():
    from corral.cspace.rows import dedupe_rows

    # dedupe: duplicates merged to the tightest offset, first-occurrence order kept
    A = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0]])
    b = np.array([3.0, 2, 1, 5, 4])
    Ad, bd = dedupe_rows(A, b, tol=DEFAULT_TOL)
    np.testing.assert_array_equal(Ad, A[[0, 1, 3]])
    np.testing.assert_array_equal(bd, [1.0, 2, 5])


def test_cobstacle_rows_many_is_cobstacle_rows_bit_for_bit():
    from corral.cspace.rows import cobstacle_rows_many

    rng = np.random.default_rng(3)
    obs = _mixed_obstacles(rng, 40)
    ab = Abstraction(slice_deg=90, slice_offset_deg=-45, width=(0.3, 0.9), height=(0.3, 0.9))
    for s in list(make_slices(ab, tol=DEFAULT_TOL)) + list(
            make_slices(_abstraction(0.5, 3.0, 0.5, 3.0, 30), tol=DEFAULT_TOL)):
        got = cobstacle_rows_many(obs, s, 0.05, tol=DEFAULT_TOL)
        assert len(got) == len(obs)
        for B, (A1, b1) in zip(obs, got, strict=True):
            A0, b0 = cobstacle_rows(B, s, 0.05, tol=DEFAULT_TOL)
            assert A1.shape == A0.shape and b1.shape == b0.shape
            assert np.array_equal(A0, A1) and np.array_equal(b0, b1)  # every bit
            assert not A1.flags.writeable and not b1.flags.writeable
            assert A1.flags.c_contiguous
    # the rectangles' rows at the slice centred on 0 were merged (4 + 4 -> 4)
    s0 = make_slices(ab, tol=DEFAULT_TOL)[0]
    assert len(cobstacle_rows_many(obs[:1], s0, 0.05, tol=DEFAULT_TOL)[0][1]) == 4
    assert cobstacle_rows_many([], s0, 0.05, tol=DEFAULT_TOL) == []


def test_slice_rows_memoises_per_slice_and_pickles_empty():
    import pickle

    from corral.cspace.rows import SliceRows, clear_row_cache

    rng = np.random.default_rng(4)
    obs = _mixed_obstacles(rng, 12)
    sl = make_slices(_abstraction(0.5, 3.0, 0.5, 3.0, 30), tol=DEFAULT_TOL)
    store = SliceRows(obs, 0.05, tol=DEFAULT_TOL, prefetch=np.arange(12))
    first = store.cobstacles(sl[1], [5, 2])
    for j, (A, b) in zip([5, 2], first, strict=True):
        A0, b0 = cobstacle_rows(obs[j], sl[1], 0.05, tol=DEFAULT_TOL)
        assert np.array_equal(A, A0) and np.array_equal(b, b0)
    # the first task of the slice computed every prefetched obstacle; later ones reuse them
    assert set(store._co[sl[1].index]) == set(range(12))
    again = store.cobstacles(sl[1], [2, 7])
    assert again[0][0] is first[1][0]
    # another slice: other rows
    assert not np.array_equal(store.cobstacles(sl[2], [2])[0][0], first[1][0])
    # without prefetch only the asked ones
    lone = SliceRows(obs, 0.05, tol=DEFAULT_TOL)
    lone.cobstacles(sl[0], [3])
    assert set(lone._co[sl[0].index]) == {3}
    # workspace rows: workspace_rows' values, memoised
    G = np.array([[1.0, 0], [0, 1], [-1, 0], [0, -1]])
    e = np.array([10.0, 10, 0, 0])
    Aw, bw = store.workspace(sl[1], G, e)
    Aw0, bw0 = workspace_rows(G, e, sl[1], 0.05, tol=DEFAULT_TOL)
    assert np.array_equal(Aw, Aw0) and np.array_equal(bw, bw0)
    assert store.workspace(sl[1], G, e)[0] is Aw
    # a worker's copy starts empty; clear_row_cache empties every live store
    copy = pickle.loads(pickle.dumps(store))
    assert copy._co == {} and copy.prefetch == list(range(12))
    clear_row_cache()
    assert store._co == {} and store._ws == {}


def _clean_ring_per_vertex(coords, tol):
    """clean_ring with its repeated-vertex test one vertex at a time (as it was written)."""
    P = np.asarray(coords, dtype=float).reshape(-1, 2)
    if len(P) > 1 and np.allclose(P[0], P[-1], atol=tol.feas, rtol=0):
        P = P[:-1]
    keep = np.ones(len(P), bool)
    for i in range(1, len(P)):
        if np.linalg.norm(P[i] - P[i - 1]) <= tol.feas:
            keep[i] = False
    P = P[keep]
    if len(P) > 1 and np.linalg.norm(P[0] - P[-1]) <= tol.feas:
        P = P[:-1]
    return clean_ring(P, tol=tol)  # no repeats left: only the collinear and orientation steps


def test_clean_ring_repeated_vertices_at_the_tolerance():
    """Consecutive vertices about tol.feas apart (a few ulps either side): merged or kept
    exactly as the per-vertex np.linalg.norm test decides."""
    feas = DEFAULT_TOL.feas
    rng = np.random.default_rng(5)
    merged = kept = 0
    for _ in range(400):
        P = rng.uniform(-3, 3, (int(rng.integers(3, 9)), 2))
        P = P[np.argsort(np.arctan2(*(P - P.mean(axis=0)).T[::-1]))]  # a star-shaped ring
        j = int(rng.integers(0, len(P)))
        a = rng.uniform(0, 2 * np.pi)
        step = feas * (1 + int(rng.integers(-3, 4)) * 2.0**-52)
        Q = np.insert(P, j + 1, P[j] + step * np.array([math.cos(a), math.sin(a)]), axis=0)
        V = clean_ring(Q)
        np.testing.assert_array_equal(V, _clean_ring_per_vertex(Q, DEFAULT_TOL))
        if np.linalg.norm(Q[j + 1] - Q[j]) <= feas:
            merged += 1
        else:
            kept += 1
    assert merged > 20 and kept > 20  # both sides of the threshold were exercised
    assert len(clean_ring([[0, 0], [0, 0], [1, 0], [1, 0], [1, 1], [0, 1]])) == 4
    # exactly tol.feas apart: merged (the test is <=)
    V = clean_ring([[0, 0], [0, -feas], [2, 0], [2, 2], [0, 2]])
    assert len(V) == 4 and not any(np.array_equal(v, [0, -feas]) for v in V)


def test_relevant_obstacles_many_is_one_query_per_district():
    from shapely.strtree import STRtree

    from corral.cspace.districts import relevant_obstacles, relevant_obstacles_many

    rng = np.random.default_rng(6)
    obs = [Polygon(o) for o in _mixed_obstacles(rng, 30)]
    tree = STRtree(obs)
    ds = [Polygon(shapely.box(x, y, x + 2, y + 3)) for x, y in rng.uniform(-9, 12, (25, 2))]
    got = relevant_obstacles_many(ds, tree, 0.7)
    assert len(got) == len(ds)
    for d, g in zip(ds, got, strict=True):
        ref = relevant_obstacles(d, tree, 0.7)
        assert g.dtype == ref.dtype and np.array_equal(g, ref)
    assert any(len(g) == 0 for g in got) and any(len(g) > 1 for g in got)
    assert relevant_obstacles_many([], tree, 0.7) == []



def _clean_ring_reference(coords, tol):
    """clean_ring as it was first written (np.allclose, a per-vertex loop, np.roll, errstate)."""
    P = np.asarray(coords, dtype=float).reshape(-1, 2)
    if len(P) > 1 and np.allclose(P[0], P[-1], atol=tol.feas, rtol=0):
        P = P[:-1]
    keep = np.ones(len(P), bool)
    for i in range(len(P)):
        if np.linalg.norm(P[i] - P[i - 1]) <= tol.feas and i > 0:
            keep[i] = False
    P = P[keep]
    if len(P) > 1 and np.linalg.norm(P[0] - P[-1]) <= tol.feas:
        P = P[:-1]
    changed = True
    while changed and len(P) > 3:
        changed = False
        prev = np.roll(P, 1, axis=0)
        nxt = np.roll(P, -1, axis=0)
        chord = nxt - prev
        rel = P - prev
        cross = rel[:, 0] * chord[:, 1] - rel[:, 1] * chord[:, 0]
        clen2 = np.einsum("ij,ij->i", chord, chord)
        along = np.einsum("ij,ij->i", rel, chord)
        with np.errstate(divide="ignore", invalid="ignore"):
            dist = np.abs(cross) / np.sqrt(clen2)
        coll = (clen2 > 0) & (dist <= tol.feas) & (along > 0) & (along < clen2)
        if np.any(coll):
            P = np.delete(P, int(np.flatnonzero(coll)[0]), axis=0)
            changed = True
    area2 = np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    if area2 < 0:
        P = P[::-1]
    return P


def test_clean_ring_is_the_reference_on_hostile_rings():
    """Closing copies about tol.feas off, collinear and repeated vertices, spikes, inf and NaN
    coordinates: the same vertices, bit for bit, and the same kinds of warning as the
    reference."""
    import warnings

    rng = np.random.default_rng(8)
    feas = DEFAULT_TOL.feas
    for _ in range(3000):
        k = int(rng.integers(1, 10))
        P = rng.uniform(-3, 3, (k, 2))
        r = rng.random()
        if r < 0.2 and k > 1:
            P[-1] = P[0] + rng.uniform(-2 * feas, 2 * feas, 2)
        elif r < 0.35 and k > 2:
            P[1] = (P[0] + P[2]) / 2 + rng.uniform(-feas, feas, 2)
        elif r < 0.45:
            P[rng.integers(0, k), rng.integers(0, 2)] = rng.choice([np.inf, -np.inf, np.nan])
        elif r < 0.55 and k > 2:
            P[2] = P[0]
        elif r < 0.7:
            P = np.vstack([P, P[:1]])
        with warnings.catch_warnings(record=True) as w0:
            warnings.simplefilter("always")
            ref = _clean_ring_reference(P, DEFAULT_TOL)
        with warnings.catch_warnings(record=True) as w1:
            warnings.simplefilter("always")
            got = clean_ring(P, tol=DEFAULT_TOL)
        assert got.shape == ref.shape and np.array_equal(got, ref, equal_nan=True)
        # the same kinds of warning (the vectorised steps warn once where a loop warned per
        # vertex)
        assert {str(w.message) for w in w1} == {str(w.message) for w in w0}
    # a closing copy exactly tol.feas off in each coordinate (√2 tol.feas away): closed
    P = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [feas, -feas]])
    assert len(_clean_ring_reference(P, DEFAULT_TOL)) == len(clean_ring(P)) == 4


def _clean_ring_numpy(coords, tol):
    """clean_ring on its NumPy path whatever the ring's size (the plain-Python path off)."""
    import corral.geometry.polygon as pg

    old = pg._SMALL_RING
    pg._SMALL_RING = -1
    try:
        return pg.clean_ring(coords, tol=tol)
    finally:
        pg._SMALL_RING = old


def test_clean_ring_small_rings_in_python_are_the_numpy_path_bit_for_bit():
    """The plain-Python path of short rings against the NumPy path on hostile rings: vertices
    a few ulps either side of tol.feas from their neighbour or from the chord of theirs,
    closing copies, spikes, exact grids (zero areas), nearly collinear rings whose area sign
    is decided by rounding, 1e-9 to 1e9 m scales, up to the path's size limit."""
    import corral.geometry.polygon as pg

    rng = np.random.default_rng(11)
    feas = DEFAULT_TOL.feas
    dropped = reversed_ = 0
    for _ in range(6000):
        k = int(rng.integers(1, pg._SMALL_RING + 1))
        P = rng.uniform(-3, 3, (k, 2)) * 10.0 ** int(rng.integers(-9, 9))
        r = rng.random()
        if r < 0.1 and k > 1:
            P[-1] = P[0] + rng.uniform(-2 * feas, 2 * feas, 2)
        elif r < 0.3 and k > 2:
            j = int(rng.integers(1, k - 1))
            d = P[j + 1] - P[j - 1]
            n = np.array([-d[1], d[0]]) / (np.hypot(*d) or 1.0)
            off = feas * (1 + int(rng.integers(-4, 5)) * 2.0**-50)
            P[j] = P[j - 1] + rng.random() * d + off * n
        elif r < 0.4 and k > 1:
            j = int(rng.integers(0, k - 1))
            a = rng.uniform(0, 2 * np.pi)
            step = feas * (1 + int(rng.integers(-4, 5)) * 2.0**-52)
            P[j + 1] = P[j] + step * np.array([math.cos(a), math.sin(a)])
        elif r < 0.5 and k > 2:
            P[2] = P[0]
        elif r < 0.6:
            P = np.vstack([P, P[:1]])
        elif r < 0.75:
            x = np.sort(rng.uniform(-1, 1, k))
            P = np.column_stack([x, 0.3 * x + 1e-17 * rng.standard_normal(k)])
        elif r < 0.85:
            P = np.round(P * 4) / 4
        ref = _clean_ring_numpy(P, DEFAULT_TOL)
        got = clean_ring(P, tol=DEFAULT_TOL)
        assert got.dtype == ref.dtype and got.shape == ref.shape
        assert np.ascontiguousarray(got).tobytes() == np.ascontiguousarray(ref).tobytes()
        dropped += len(got) < len(P) - (r >= 0.5 and r < 0.6)
        reversed_ += len(got) > 1 and len(P) > 1 and np.array_equal(got[0], P[-1])
    assert dropped > 500 and reversed_ > 500  # both kinds of decision were exercised
    # over the size limit, non-finite or huge coordinates: the NumPy path itself
    big = np.column_stack([np.cos(np.arange(40) / 6.4), np.sin(np.arange(40) / 6.4)])
    assert np.array_equal(clean_ring(big), _clean_ring_numpy(big, DEFAULT_TOL))
    huge = np.array([[0, 0], [1e200, 0], [1e200, 1e200], [0, 1e200]])
    with np.errstate(over="ignore", invalid="ignore"):  # the NumPy path overflows, warned
        assert np.array_equal(clean_ring(huge), _clean_ring_numpy(huge, DEFAULT_TOL))


def test_pairwise_sum_is_numpys_sum():
    from corral.geometry.polygon import _pairwise_sum

    rng = np.random.default_rng(12)
    for n in list(range(0, 40)) + [127, 128, 129, 200, 300, 1000]:
        for _ in range(20):
            v = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 17, n)
            assert _pairwise_sum(v.tolist()) == np.sum(v)
            assert math.copysign(1, _pairwise_sum([-0.0] * n)) == math.copysign(
                1, np.sum(np.full(n, -0.0)))


def test_to_shapely_many_is_polygon_of_each_ring():
    from corral.geometry.polygon import to_shapely, to_shapely_many

    rng = np.random.default_rng(13)
    rings = [rng.uniform(-5, 5, (int(rng.integers(3, 9)), 2)) for _ in range(30)]
    rings += [np.vstack([r, r[:1]]) for r in rings[:5]]  # already closed
    rings += [[[0, 0], [1, 0], [0, 1]]]  # a list
    got = to_shapely_many(rings)
    assert got.dtype == object and len(got) == len(rings)
    for g, r in zip(got, rings, strict=True):
        assert shapely.to_wkb(g) == shapely.to_wkb(to_shapely(r))
    assert len(to_shapely_many([])) == 0
    for few in (rings[:1], rings[1:3], rings[-3:]):  # the per-ring path and the bulk one
        got = to_shapely_many(few)
        assert got.dtype == object and got.shape == (len(few),)
        assert [shapely.to_wkb(g) for g in got] == [shapely.to_wkb(to_shapely(r)) for r in few]


def test_cobstacle_rows_many_bytes_on_hostile_obstacles():
    """cobstacle_rows_many against cobstacle_rows compared as bytes (signed zeros too) on
    obstacles far from the origin, tiny and large ones, 3 to 16 vertices, rectangles
    rotated onto the slices' axes (rows merged by the dedupe), mixed in one batch."""
    from scipy.spatial import ConvexHull

    from corral.cspace.rows import cobstacle_rows_many

    rng = np.random.default_rng(31)
    ab = _abstraction(0.5, 3.0, 0.5, 3.0, 45)
    slices = make_slices(ab, tol=DEFAULT_TOL)
    obs = []
    for i in range(60):
        c = rng.uniform(-1, 1, 2) * 10.0 ** int(rng.integers(0, 6))
        size = 10.0 ** float(rng.uniform(-3, 2))
        if i % 4 == 0:  # a rectangle at a slice's mid-angle: its normals are the box axes
            a = slices[int(rng.integers(0, len(slices)))].mid
            R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            obs.append(np.array([[0, 0], [2, 0], [2, 1], [0, 1]]) * size @ R.T + c)
        else:
            P = rng.uniform(-1, 1, (int(rng.integers(3, 17)), 2)) * size
            obs.append(P[ConvexHull(P).vertices] + c)
    for s in slices:
        got = cobstacle_rows_many(obs, s, 0.05, tol=DEFAULT_TOL)
        for B, (A1, b1) in zip(obs, got, strict=True):
            A0, b0 = cobstacle_rows(B, s, 0.05, tol=DEFAULT_TOL)
            assert A1.shape == A0.shape and A1.tobytes() == A0.tobytes()
            assert b1.shape == b0.shape and b1.tobytes() == b0.tobytes()


def test_halfplanes_small_polygons_in_python_are_the_numpy_path_bit_for_bit():
    """halfplanes' plain-Python path against its NumPy steps, compared as bytes (signed zeros
    too): random convex polygons, axis-aligned boxes through the origin (offsets and normal
    components of zero, either sign), far, tiny and huge ones, zero-length edges (the NumPy
    path, with its warning)."""
    import warnings

    from scipy.spatial import ConvexHull

    def numpy_path(V):
        V = np.asarray(V, float)
        E = np.roll(V, -1, axis=0) - V
        G = np.column_stack([E[:, 1], -E[:, 0]])
        G /= np.linalg.norm(G, axis=1, keepdims=True)
        return G, np.einsum("ij,ij->i", G, V)

    rng = np.random.default_rng(41)
    polys = [np.array([[-3.0, 0.0], [2.0, 0.0], [2.0, 1.0], [-3.0, 1.0]]),
             np.array([[0.0, -0.0], [-0.0, -2.0], [1.0, -2.0], [1.0, 0.0]])[::-1],
             np.array([[-1.0, -1.0], [0.0, -1.0], [0.0, 0.0], [-1.0, 0.0]])]
    for _ in range(3000):
        r = rng.random()
        if r < 0.3:
            x0, y0 = rng.integers(-3, 3, 2).astype(float)
            a, b = rng.integers(1, 4, 2).astype(float)
            polys.append(np.array([[x0, y0], [x0 + a, y0], [x0 + a, y0 + b], [x0, y0 + b]]))
        else:
            P = rng.uniform(-1, 1, (int(rng.integers(3, 20)), 2))
            P = P[ConvexHull(P).vertices] * 10.0 ** int(rng.integers(-8, 8))
            polys.append(P + rng.uniform(-1, 1, 2) * 10.0 ** int(rng.integers(0, 7)))
    polys.append(np.array([[1e200, 0.0], [2e200, 0.0], [2e200, 1e200]]))  # huge: NumPy path
    for V in polys:
        with np.errstate(over="ignore", invalid="ignore"):  # the huge one overflows, warned
            G0, e0 = numpy_path(V)
            G1, e1 = halfplanes(V)
        assert G1.shape == G0.shape and G1.tobytes() == G0.tobytes()
        assert e1.shape == e0.shape and e1.tobytes() == e0.tobytes()
    assert any(np.signbit(halfplanes(V)[0]).any() and (halfplanes(V)[0] == 0).any()
               for V in polys[:3])  # signed zeros were exercised
    # a zero-length edge: NaN rows and NumPy's warning, as before
    Z = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        G, e = halfplanes(Z)
    assert np.isnan(G[1]).all() and any("invalid value" in str(x.message) for x in w)
