"""Automatic districts (corral.cspace.districts): tiling, bounded obstacles, scaling."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box
from shapely.strtree import STRtree

from corral.cspace.districts import auto_districts, relevant_obstacles
from corral.geometry.polygon import is_convex
from corral.tolerance import DEFAULT_TOL

REACH = 1.1  # m: about the reach of a 0.9 x 0.9 m rectangle over a 90° slice


def lattice_obstacles(side: float, pitch: float = 4.0, seed: int = 0) -> list[np.ndarray]:
    """One jittered 0.6-1.5 m square (some rotated) per pitch x pitch cell of [0, side]^2."""
    rng = np.random.default_rng(seed)
    n = int(side // pitch)
    out = []
    for i in range(n):
        for j in range(n):
            c = (np.array([i, j]) + 0.5) * pitch + rng.uniform(-0.5, 0.5, 2)
            a = rng.uniform(0, np.pi) * ((i + j) % 2)
            w = rng.uniform(0.6, 1.5)
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            out.append(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * w / 2 @ R.T + c)
    return out


def relevant_counts(districts, obstacles, reach):
    tree = STRtree([Polygon(o) for o in obstacles])
    return [len(relevant_obstacles(Polygon(d), tree, reach)) for d in districts]


def assert_tiling(districts, boundary: Polygon) -> None:
    polys = [Polygon(d) for d in districts]
    for d in districts:
        assert is_convex(d, tol=DEFAULT_TOL)
        assert Polygon(d).exterior.is_ccw
    assert sum(p.area for p in polys) == pytest.approx(boundary.area, rel=1e-9)
    assert shapely.union_all(polys).symmetric_difference(boundary).area == pytest.approx(
        0.0, abs=1e-6 * boundary.area)


def test_large_map_has_bounded_obstacles_per_district():
    side, max_obs = 100.0, 8
    obs = lattice_obstacles(side)
    assert len(obs) >= 600  # hundreds of pieces
    B = box(0, 0, side, side)
    D = auto_districts(B, obs, REACH, max_obs, tol=DEFAULT_TOL)
    assert_tiling(D, B)
    counts = relevant_counts(D, obs, REACH)
    # at this density a 2*reach district sees at most ~4 obstacles, so the bound holds everywhere
    assert max(counts) <= max_obs
    assert len(D) > len(obs) / max_obs / 2  # it did split, into many districts


def test_bound_or_minimum_size_when_too_dense():
    obs = lattice_obstacles(30.0, pitch=2.0)
    B = box(0, 0, 30, 30)
    D = auto_districts(B, obs, REACH, 1, tol=DEFAULT_TOL)
    assert_tiling(D, B)
    for d, n in zip(D, relevant_counts(D, obs, REACH), strict=True):
        minx, miny, maxx, maxy = Polygon(d).bounds
        assert n <= 1 or max(maxx - minx, maxy - miny) <= 2 * REACH + 1e-9
    # bounded by the local density (obstacles meeting a 4*reach square), not by the map
    tree = STRtree([Polygon(o) for o in obs])
    local = max(len(tree.query(box(x, y, x + 4 * REACH, y + 4 * REACH)))
                for x in np.arange(0, 30, 1.0) for y in np.arange(0, 30, 1.0))
    assert max(relevant_counts(D, obs, REACH)) <= local < len(obs) / 10


def test_district_count_grows_linearly_with_area():
    n = {}
    for side in (50.0, 100.0):
        obs = lattice_obstacles(side)
        n[side] = len(auto_districts(box(0, 0, side, side), obs, REACH, 8, tol=DEFAULT_TOL))
    assert 3.0 <= n[100.0] / n[50.0] <= 5.0


def test_cuts_go_through_gaps():
    # five obstacles in a row; the middle one straddles the midpoint x = 10
    xs = [(1, 2), (4, 5), (9.5, 10.5), (14, 15), (17, 18)]
    obs = [np.array(box(a, 1, b, 2).exterior.coords)[:-1] for a, b in xs]
    B = box(0, 0, 20, 4)
    D = auto_districts(B, obs, 0.5, 3, tol=DEFAULT_TOL)
    assert_tiling(D, B)
    assert len(D) == 2
    # every obstacle is relevant to exactly one district: the cut missed them all
    assert sum(relevant_counts(D, obs, 0.5)) == len(obs)


def test_non_convex_boundary_and_determinism():
    L = Polygon([(0, 0), (40, 0), (40, 12), (12, 12), (12, 40), (0, 40)])
    obs = [o for o in lattice_obstacles(40.0) if L.contains(Polygon(o))]
    D1 = auto_districts(L, obs, REACH, 6, tol=DEFAULT_TOL)
    D2 = auto_districts(L, [o.copy() for o in obs], REACH, 6, tol=DEFAULT_TOL)
    assert_tiling(D1, L)
    assert len(D1) == len(D2)
    for a, b in zip(D1, D2, strict=True):
        np.testing.assert_array_equal(a, b)
    assert max(relevant_counts(D1, obs, REACH)) <= 6


def test_relevant_obstacles_include_neighbours_within_reach():
    obs = [box(2.5, 0, 3, 1), box(3.2, 0, 4, 1), box(-1, 0, -0.2, 1)]
    tree = STRtree(obs)
    idx = relevant_obstacles(box(0, 0, 2, 1), tree, 0.6)
    np.testing.assert_array_equal(idx, [0, 2])  # sorted; 1 is 1.2 m away


def test_no_obstacles_one_district_per_convex_piece():
    B = box(0, 0, 10, 5)
    D = auto_districts(B, [], REACH, 8, tol=DEFAULT_TOL)
    assert len(D) == 1
    assert_tiling(D, B)


def _best_cut_numpy(lo, hi, obs_lo, obs_hi, reach):
    """_best_cut as it was first written (np.linspace, one comparison array, np.lexsort)."""
    from corral.cspace.districts import CUT_CANDIDATES

    mid = 0.5 * (lo + hi)
    q = 0.25 * (hi - lo)
    t = np.linspace(mid - q, mid + q, CUT_CANDIDATES)
    if len(obs_lo) == 0:
        return mid
    hits = ((obs_lo[None, :] - reach <= t[:, None])
            & (t[:, None] <= obs_hi[None, :] + reach)).sum(axis=1)
    order = np.lexsort((np.abs(t - mid), hits))
    return float(t[order[0]])


def test_best_cut_is_the_numpy_reference():
    """Plain-Python candidates and counts against np.linspace, the comparison array and
    np.lexsort: the same cut, bit for bit, on random extents (ties, extents touching a
    candidate exactly, none, more than the Python count's limit, degenerate districts)."""
    from corral.cspace.districts import _SMALL_COUNT, CUT_CANDIDATES, _best_cut, _candidates

    rng = np.random.default_rng(21)
    for _ in range(3000):
        lo = float(rng.uniform(-100, 100))
        hi = lo + float(rng.choice([0.0, 1e-12, rng.uniform(0, 50)]))
        n = int(rng.choice([0, 1, 3, _SMALL_COUNT, _SMALL_COUNT + 1, 60]))
        a = rng.uniform(lo - 5, hi + 5, n)
        w = rng.uniform(0, 3, n)
        if rng.random() < 0.3:  # extents on the candidates themselves
            t = np.linspace(0.75 * lo + 0.25 * hi, 0.25 * lo + 0.75 * hi, CUT_CANDIDATES)
            a = t[rng.integers(0, CUT_CANDIDATES, n)] + 0.7
            w = np.zeros(n)
        if rng.random() < 0.3:
            a, w = np.round(a), np.round(w)  # many ties
        reach = float(rng.choice([0.0, 0.7, 1.1]))
        got = _best_cut(lo, hi, a, a + w, reach)
        ref = _best_cut_numpy(lo, hi, a, a + w, reach)
        assert type(got) is float and got == ref and math.copysign(1, got) == math.copysign(1, ref)
        assert _candidates(lo, hi, CUT_CANDIDATES) == np.linspace(lo, hi, CUT_CANDIDATES).tolist()


@pytest.mark.parametrize("seed", [0, 1])
def test_districts_are_the_same_whichever_count_path(monkeypatch, seed):
    """A map's districts with every extent count in Python, with every one in NumPy, and with
    the default split between them (a map's first cuts meet more than _SMALL_COUNT
    obstacles): the same rings, bit for bit."""
    from corral.cspace import districts as D

    obs = lattice_obstacles(60.0, seed=seed)
    boundary = box(0, 0, 60, 60)
    ref = auto_districts(boundary, obs, REACH, 4, tol=DEFAULT_TOL)
    tree = STRtree([Polygon(o) for o in obs])
    first = tree.query(boundary, predicate="dwithin", distance=REACH)
    assert len(first) > D._SMALL_COUNT  # the default run took both paths
    for limit in (-1, 10**9):
        monkeypatch.setattr(D, "_SMALL_COUNT", limit)
        got = auto_districts(boundary, obs, REACH, 4, tol=DEFAULT_TOL)
        assert len(got) == len(ref) > 50
        assert all(a.shape == b.shape and a.tobytes() == b.tobytes()
                   for a, b in zip(got, ref, strict=True))


class _ShuffledTree:
    """An STRtree whose bulk queries answer in a shuffled order (GEOS answers piece by piece;
    auto_districts then takes its fast path): the same pairs, another order."""

    def __init__(self, tree: STRtree, seed: int) -> None:
        self.tree, self.geometries = tree, tree.geometries
        self.rng = np.random.default_rng(seed)

    def query(self, geoms, **kw):
        out = self.tree.query(geoms, **kw)
        if out.ndim == 2:
            out = out[:, self.rng.permutation(out.shape[1])]
        return out


@pytest.mark.parametrize("seed", [0, 1])
def test_districts_do_not_depend_on_the_query_order(seed):
    """The districts with the tree's answers in GEOS' order (by piece: the bisection path)
    and shuffled (the sorting path): the same rings, bit for bit."""
    obs = lattice_obstacles(40.0, seed=seed)
    boundary = box(0, 0, 40, 40)
    tree = STRtree([Polygon(o) for o in obs])
    ref = auto_districts(boundary, obs, REACH, 4, tol=DEFAULT_TOL, tree=tree)
    got = auto_districts(boundary, obs, REACH, 4, tol=DEFAULT_TOL,
                         tree=_ShuffledTree(tree, seed))  # type: ignore[arg-type]
    assert len(got) == len(ref) > 20
    assert all(a.tobytes() == b.tobytes() for a, b in zip(got, ref, strict=True))
