"""build_inputs (corral.cspace.build): its per-C-space memo, and inputs equal to a fresh
make's bit for bit, never stale."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from corral import scenario_from_dict
from corral.cspace import build
from corral.cspace.build import build_cspace, build_inputs
from corral.cspace.rows import clear_row_cache
from corral.pipeline import plan_scenario, planning_scenario
from corral.scenario import State
from corral.tolerance import Tolerance

from .conftest import small_dict


def same_inputs(a: build.BuildInputs, b: build.BuildInputs) -> bool:
    """The same slices, districts, obstacles, relevant obstacles, hull and numbers, bit for
    bit."""
    def eq(x, y):
        x, y = np.asarray(x), np.asarray(y)
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()

    return (len(a.slices) == len(b.slices)
            and all(eq(s.M, t.M) and eq(s.axes, t.axes) and (s.lo, s.hi, s.kappa)
                    == (t.lo, t.hi, t.kappa) for s, t in zip(a.slices, b.slices, strict=True))
            and len(a.districts) == len(b.districts)
            and all(eq(x, y) for x, y in zip(a.districts, b.districts, strict=True))
            and len(a.obstacles) == len(b.obstacles)
            and all(eq(x, y) for x, y in zip(a.obstacles, b.obstacles, strict=True))
            and len(a.relevant) == len(b.relevant)
            and all(eq(x, y) for x, y in zip(a.relevant, b.relevant, strict=True))
            and eq(a.hull[0], b.hull[0]) and eq(a.hull[1], b.hull[1])
            and a.abstraction == b.abstraction and a.clearance == b.clearance
            and a.reach == b.reach and a.tol == b.tol)


def fresh(sc, tol=None):
    return build._make_inputs(sc, tol or sc.tol)


def test_memo_returns_the_same_inputs_for_the_same_cspace():
    clear_row_cache()
    sc = scenario_from_dict(small_dict())
    a = build_inputs(sc)
    assert same_inputs(a, fresh(sc))
    assert build_inputs(sc) is a
    # another start, goal or costs: the same C-space, the same inputs
    other = sc.with_(start=State(3.0, 3.0, 0.0, 3.3, 3.8), goal=State(12.0, 4.0, 0.1, 2.5, 4.0))
    assert other.cspace_hash == sc.cspace_hash and build_inputs(other) is a
    # the same scenario loaded again (another object): the same key
    assert build_inputs(scenario_from_dict(small_dict())) is a
    # a tolerance passed explicitly is part of the key
    tight = dataclasses.replace(sc.tol, feas=sc.tol.feas / 2)
    b = build_inputs(sc, tol=tight)
    assert b is not a and b.tol == tight and same_inputs(b, fresh(sc, tight))
    assert build_inputs(sc, tol=sc.tol) is a
    # clear_row_cache forgets them
    clear_row_cache()
    c = build_inputs(sc)
    assert c is not a and same_inputs(c, a)


@pytest.mark.parametrize("change", ["obstacle", "boundary", "clearance", "slice_deg", "width",
                                    "districts", "max_obstacles", "tolerance"])
def test_a_changed_scenario_never_gets_stale_inputs(change):
    """Every input of the C-space changed in turn after the original's inputs are memoised:
    the changed scenario's inputs are a fresh make's, not the original's."""
    clear_row_cache()
    d = small_dict()
    sc = scenario_from_dict(d)
    a = build_inputs(sc)
    ws = d["workspace"]
    if change == "obstacle":
        ws["obstacles"][0] = [[5.5, 0], [5.9, 0], [5.9, 4.9], [5.5, 4.9]]
    elif change == "boundary":
        ws["boundary"] = [[0, 0], [17, 0], [17, 9], [0, 9]]
    elif change == "clearance":
        ws["clearance"] = 0.06
    elif change == "slice_deg":
        d["abstraction"]["slice_deg"] = 30
        d["abstraction"]["slice_offset_deg"] = -15
    elif change == "width":
        d["abstraction"]["width"] = [2.1, 5.8]
    elif change == "districts":
        ws["districts"] = [[[0, 0], [8, 0], [8, 9], [0, 9]], [[8, 0], [16, 0], [16, 9], [8, 9]]]
    elif change == "max_obstacles":
        ws["max_obstacles_per_district"] = 1
    sc2 = scenario_from_dict(d, tol=Tolerance(feas=2e-9)) if change == "tolerance" \
        else scenario_from_dict(d)
    assert sc2.cspace_hash != sc.cspace_hash
    b = build_inputs(sc2)
    assert b is not a and same_inputs(b, fresh(sc2))
    assert not same_inputs(b, a) or change == "tolerance"
    assert build_inputs(sc) is a  # the original's are still there


def test_memo_is_bounded_and_the_full_build_keeps_nothing():
    clear_row_cache()
    sc = scenario_from_dict(small_dict())
    first = build_inputs(sc)
    for i in range(build._INPUTS_MAX):
        d = small_dict()
        d["workspace"]["clearance"] = 0.05 + 0.001 * (i + 1)
        build_inputs(scenario_from_dict(d))
    assert len(build._INPUTS) == build._INPUTS_MAX
    assert build_inputs(sc) is not first  # the least recently used went first
    clear_row_cache()
    assert not build._INPUTS
    cs = build_cspace(sc, workers=1)
    assert not build._INPUTS and cs.cells


def test_second_lazy_query_reuses_inputs_and_plans_the_same():
    """A second query on the same scenario: the memoised inputs (and their task rows), and
    the same plan as a cold one, bit for bit."""
    clear_row_cache()
    sc = scenario_from_dict(small_dict())
    ps = planning_scenario(sc)[0]
    cold = plan_scenario(sc, lazy=True)
    key = (ps.cspace_hash, ps.tol)
    assert key in build._INPUTS
    kept = build._INPUTS[key]
    warm = plan_scenario(sc, lazy=True)
    assert build._INPUTS[key] is kept
    for p in (cold, warm):
        assert p.plan is not None
    np.testing.assert_array_equal(cold.plan.waypoints(), warm.plan.waypoints())
    assert cold.plan.cost == warm.plan.cost and cold.plan.route == warm.plan.route
    assert [c.A.tobytes() for c in cold.cspace.cells] == [c.A.tobytes() for c in warm.cspace.cells]


def test_district_polygons_are_the_districts():
    clear_row_cache()
    sc = scenario_from_dict(small_dict())
    inputs = build_inputs(sc)
    polys = inputs.district_polygons
    assert len(polys) == len(inputs.districts)
    for P, d in zip(polys, inputs.districts, strict=True):
        assert shapely.to_wkb(P) == shapely.to_wkb(shapely.Polygon(d))


def _slices_reference(abstraction, tol):
    """make_slices as it was first written (one Slice(...) and one axes array per slice)."""
    import math

    from corral.cspace.slices import Slice, tight_kappa_ok, wrap_angle
    from corral.geometry.hpoly import readonly

    q, d = abstraction.num_slices, abstraction.slice_width
    off = float(wrap_angle(abstraction.slice_offset, -math.pi))
    delta = d / 2.0
    kappa = math.cos(delta) if tight_kappa_ok(abstraction, delta, tol=tol) else 1.0
    sig = math.sin(min(delta, math.pi / 2))
    M = readonly([[kappa / 2, sig / 2], [sig / 2, kappa / 2]])
    out = []
    for k in range(q):
        lo = off + k * d
        mid = lo + delta
        axes = readonly([[math.cos(mid), math.sin(mid)], [-math.sin(mid), math.cos(mid)]])
        out.append(Slice(index=k, lo=lo, hi=lo + d, kappa=kappa, M=M, axes=axes))
    return out


@pytest.mark.parametrize("slice_deg,offset", [(10, 0), (20, -10), (30, 7.5), (90, 45),
                                              (120, -200), (360, 0), (7.2, 3.3)])
def test_make_slices_is_the_reference(slice_deg, offset):
    from corral.cspace.slices import make_slices
    from corral.scenario import Abstraction
    from corral.tolerance import DEFAULT_TOL

    ab = Abstraction(slice_deg=slice_deg, slice_offset_deg=offset, width=(1.0, 3.0),
                     height=(1.0, 3.0), w_plus_h=(2.5, 5.0))
    got, ref = make_slices(ab, tol=DEFAULT_TOL), _slices_reference(ab, DEFAULT_TOL)
    assert len(got) == len(ref) == ab.num_slices
    for s, t in zip(got, ref, strict=True):
        assert type(s) is type(t) and repr(s) == repr(t)
        assert (s.index, s.lo, s.hi, s.kappa, s.mid, s.half) == (t.index, t.lo, t.hi, t.kappa,
                                                                  t.mid, t.half)
        for x, y in ((s.M, t.M), (s.axes, t.axes)):
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
            assert x.flags.c_contiguous
            with pytest.raises(ValueError, match="read-only"):
                x[0, 0] = 1.0
        with pytest.raises(dataclasses.FrozenInstanceError):
            s.lo = 0.0  # type: ignore[misc]


def test_lazy_rows_prefetch_a_small_scene_and_give_the_same_pieces(monkeypatch):
    """At most TASK_PREFETCH_MAX relevant obstacles: a slice's first lazy task computes the
    rows of all of them; the pieces are those of a store that computes each task's own rows
    only (the threshold 0), and of the full build's store, bit for bit."""
    from corral.cspace.build import task_pieces

    clear_row_cache()
    sc = scenario_from_dict(small_dict())
    inputs = fresh(sc)
    ids = sorted(set(np.concatenate(inputs.relevant).tolist()))
    assert 0 < len(ids) <= build.TASK_PREFETCH_MAX
    store = inputs._task_rows
    assert store.prefetch == ids
    monkeypatch.setattr(build, "TASK_PREFETCH_MAX", 0)
    lone = fresh(sc)
    assert lone._task_rows.prefetch is None
    tasks = [(0, 0), (0, len(inputs.districts) - 1), (3, 0)]
    for k, di in tasks:
        a, b = task_pieces(inputs, k, di), task_pieces(lone, k, di)
        full = build._cell_task(inputs.shared, (k, di))
        for x, y, z in zip(a.flat, b.flat, full.flat, strict=True):
            assert x.tobytes() == y.tobytes() == z.tobytes() and x.shape == y.shape == z.shape
    assert set(store._co[0]) == set(ids)  # the first task of slice 0 computed every one
    assert set(lone._task_rows._co[0]) == {int(i) for di in (0, len(inputs.districts) - 1)
                                          for i in inputs.relevant[di]}


def test_contains_angle_of_a_float_is_the_array_answer():
    """A Python float θ (the scalar path) and the same θ as an array: the same answers, on
    random angles, on the slice borders and a few ulps either side of them (tol.angle), far
    turns away and at ±0."""
    import math

    from corral.cspace.slices import make_slices
    from corral.scenario import Abstraction
    from corral.tolerance import DEFAULT_TOL

    ab = Abstraction(slice_deg=30, slice_offset_deg=-15, width=(1.0, 3.0), height=(1.0, 3.0))
    rng = np.random.default_rng(51)
    thetas = rng.uniform(-20, 20, 400).tolist() + [0.0, -0.0, math.pi, -math.pi, 1e6]
    for sl in make_slices(ab, tol=DEFAULT_TOL):
        for edge in (sl.lo, sl.hi):
            for turns in (-3, 0, 2):
                x = edge + turns * 2 * math.pi
                for ulps in (-3, -1, 0, 1, 3):
                    thetas.append(x + ulps * (DEFAULT_TOL.angle + 1e-16))
                    thetas.append(float(np.nextafter(x, x + ulps)))
    flips = 0
    for sl in make_slices(ab, tol=DEFAULT_TOL):
        got = [sl.contains_angle(t, tol=DEFAULT_TOL) for t in thetas]
        ref = sl.contains_angle(np.array(thetas), tol=DEFAULT_TOL).tolist()
        assert all(type(g) is bool for g in got) and got == ref
        assert [bool(sl.contains_angle(np.float64(t), tol=DEFAULT_TOL)) for t in thetas] == ref
        flips += sum(a != b for a, b in zip(ref, ref[1:], strict=False))
    assert flips > 100  # both answers, near the borders too


def test_the_memos_evict_safely_from_many_threads():
    """``table.remember`` (the slice tables', build_inputs' and the group layouts' memos)
    from 8 threads with 50 keys each and a tiny switch interval: no thread fails and the memo
    keeps its limit. The former unlocked eviction (``memo.pop(next(iter(memo)))``) raised
    "dictionary changed size during iteration" or KeyError in most threads of this test."""
    import sys
    import threading

    from corral.table import remember

    memo: dict = {}
    errors: list[str] = []

    def work(t: int) -> None:
        try:
            for i in range(20000):
                remember(memo, (t, i % 50), i, 8)
        except Exception as exc:  # noqa: BLE001 - any failure is the test's finding
            errors.append(repr(exc))

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(t,)) for t in range(8)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    finally:
        sys.setswitchinterval(old)
    assert errors == [] and len(memo) == 8
