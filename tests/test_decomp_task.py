"""A task's whole decomposition in one compiled call (corral.cspace.fastsub.decompose_steps):
bit for bit the step-by-step compiled path and the Python path, a step that gives up redone in
Python mid-task, and the entry point's argument checks."""

from __future__ import annotations

import numpy as np
import pytest

import corral.cspace.fastsub as fastsub
from corral.cspace.decompose import (
    _from_flat,
    _to_flat,
    decompose_flat,
    make_piece,
    subtract_all,
)
from corral.geometry import hpoly
from corral.geometry.hpoly import LP_DECISION_GUARD_REL, VERTEX_MERGE_REL
from corral.tolerance import DEFAULT_TOL as TOL
from corral.tolerance import REL_FEAS

from .conftest import assert_bounded_memory, box_flat_args, record_paper_tasks

KW = dict(feas=TOL.feas, min_radius=TOL.min_radius, rel_feas=REL_FEAS,
          guard_rel=LP_DECISION_GUARD_REL, merge_rel=VERTEX_MERGE_REL)
I4 = np.eye(4)


def _box(lo, hi):
    """The rows of the box lo <= z <= hi."""
    return np.vstack([I4, -I4]), np.concatenate([np.asarray(hi, float), -np.asarray(lo, float)])


def _obstacle(rng, *, touching=False):
    """A random convex C-obstacle: a box, some with extra random rows; ``touching``: a face
    exactly on the base's face z_0 = 1 (degenerate vertex signs)."""
    c = rng.uniform(-1.0, 1.0, 4)
    h = rng.uniform(0.1, 0.8, 4)
    G, f = _box(c - h, c + h)
    if touching:
        f[4] = -1.0  # -z_0 <= -1: the obstacle starts on the base's face
    k = int(rng.integers(0, 3))
    if k:
        R = rng.normal(size=(k, 4))
        R /= np.linalg.norm(R, axis=1)[:, None]
        G = np.vstack([G, R])
        f = np.concatenate([f, R @ c + rng.uniform(0.05, 0.6, k)])
    return G, f


def _cases():
    rng = np.random.default_rng(2026)
    cases = []
    for t in range(40):
        base = make_piece(*_box(-np.ones(4), np.ones(4)), tol=TOL)
        n = int(rng.integers(1, 7))
        obs = [_obstacle(rng, touching=(t % 5 == 0 and i == 0)) for i in range(n)]
        if t % 7 == 0:
            obs.insert(1, obs[0])  # the same obstacle twice
        if t % 11 == 0:
            obs.append(_box(-2 * np.ones(4), 2 * np.ones(4)))  # swallows every piece
            obs.append(_obstacle(rng))  # never reached
        cases.append((base, obs))
    return cases


def _step_by_step(base, obstacles, redone=None):
    """The former loop: one compiled step a call, Python where a step gives up (those steps'
    indices appended to ``redone``)."""
    flat = _to_flat([base])
    for s, (G, f) in enumerate(obstacles):
        res, _ = fastsub.subtract_flat(flat, G, f, **KW)
        if res is None and redone is not None:
            redone.append(s)
        flat = _to_flat(subtract_all(_from_flat(flat), G, f, tol=TOL)) if res is None else res
        if len(flat[6]) == 0:
            break
    return flat


def _python(base, obstacles):
    pieces = [base]
    for G, f in obstacles:
        pieces = subtract_all(pieces, G, f, tol=TOL)
        if not pieces:
            break
    return _to_flat(pieces)


def _same_flat(F, H):
    for x, y in zip(F, H, strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()


def test_one_call_is_the_step_by_step_path_bit_for_bit():
    """Random boxes cut by random obstacles (faces on the base's, repeated obstacles, one that
    swallows everything part-way): every array is the former per-step path's, bit for bit,
    and the pieces tile the same set as the Python path's (same count, same arrays)."""
    n_pieces = 0
    for base, obs in _cases():
        out = decompose_flat(base, obs, tol=TOL)
        _same_flat(out, _step_by_step(base, obs))
        _same_flat(out, _python(base, obs))
        assert all(not a.flags.writeable for a in out)
        n_pieces += len(out[6])
    assert n_pieces > 200  # the cases cut real pieces


def test_the_steps_stop_at_a_step_that_gives_up_and_resume_after_it():
    """An obstacle leaving a slab exactly 2 min_radius thick (its candidate's radius is the
    decision radius: the compiled step gives up) between ordinary ones: decompose_steps stops
    there with the pieces before it; decompose_flat redoes that step in Python and runs the
    rest compiled; the result is the Python path's bit for bit."""
    rng = np.random.default_rng(7)
    base = make_piece(*_box(-np.ones(4), np.ones(4)), tol=TOL)
    w = 2 * TOL.min_radius
    slab = (np.vstack([I4, -I4]), np.array([2.0, 2, 2, 2, 1 - w, 2, 2, 2]))  # x >= -1 + w
    before = [_obstacle(rng) for _ in range(2)]
    after = [_obstacle(rng) for _ in range(2)]
    obs = before + [slab] + after
    res, stop, n_lp = fastsub.decompose_steps(_to_flat([base]), obs, 0, **KW)
    assert stop == len(before) and res is not None and n_lp > 0
    _same_flat(res, _step_by_step(base, before))
    res0, stop0, _ = fastsub.decompose_steps(_to_flat([base]), [slab] + after, 0, **KW)
    assert res0 is None and stop0 == 0  # no step finished: the input is the state
    hpoly.lp_counts(reset=True)
    out = decompose_flat(base, obs, tol=TOL)
    counts = hpoly.lp_counts(reset=True)
    redone: list[int] = []
    _same_flat(out, _step_by_step(base, obs, redone))
    assert redone[0] == len(before) and counts.get("compiled_steps_redone") == len(redone)
    _same_flat(out, _python(base, obs))
    # resuming after the slab's step runs compiled up to the next step that gives up (the
    # slab's thin neighbour may make a later one give up too), as the per-step path did
    mid = _to_flat(subtract_all(_from_flat(res), *slab, tol=TOL))
    res2, stop2, _ = fastsub.decompose_steps(mid, obs, stop + 1, **KW)
    assert stop2 == (redone[1] if len(redone) > 1 else len(obs))
    _same_flat(res2 if res2 is not None else mid, _step_by_step(base, obs[:stop2]))


def test_no_obstacle_and_start_at_the_end_run_no_step():
    base = make_piece(*_box(-np.ones(4), np.ones(4)), tol=TOL)
    flat = _to_flat([base])
    res, stop, n_lp = fastsub.decompose_steps(flat, [], 0, **KW)
    assert res is None and stop == 0 and n_lp == 0
    res, stop, _ = fastsub.decompose_steps(flat, [_box(-np.ones(4), np.ones(4))] * 2, 2, **KW)
    assert res is None and stop == 2
    out = decompose_flat(base, [], tol=TOL)
    _same_flat(out, flat)
    assert not np.may_share_memory(out[0], base.A)  # never the base's own arrays


def _bad_decompose_calls():
    import corral.cspace._fastsub as cf

    A4, b8, ra, V, va, C, R, tol = box_flat_args()
    good = (A4, b8)
    return [
        (TypeError, cf.decompose, (A4, b8, ra, V, va, C, R, [good, [A4, b8]], 0) + tol),
        (TypeError, cf.decompose, (A4, b8, ra, V, va, C, R, [good, (A4,)], 0) + tol),
        (TypeError, cf.decompose, (A4, b8, ra, V, va, C, R, 5, 0) + tol),
        (TypeError, cf.decompose, (A4, b8, ra, V, va, C, R, [(A4.astype(np.float32), b8)], 0)
         + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, C, R, [(np.zeros((8, 3)), b8)], 0)
         + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, C, R, [(A4, b8[:7])], 0) + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, C, R, [(np.asfortranarray(
            np.ones((4, 4))), np.ones(4))], 0) + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, C, R, [good], 2) + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, C, R, [good], -1) + tol),
        (ValueError, cf.decompose, (A4, b8, np.array([0, 9], np.int64), V, va, C, R, [good],
                                    0) + tol),
        (ValueError, cf.decompose, (A4, b8, ra, V, va, np.zeros((2, 4)), R, [good], 0) + tol),
        (TypeError, cf.decompose, (A4.tolist(), b8, ra, V, va, C, R, [good], 0) + tol),
    ]


def test_decompose_refuses_bad_arguments():
    for exc, fn, args in _bad_decompose_calls():
        with pytest.raises(exc):
            fn(*args)


def test_decompose_does_not_leak_on_bad_or_good_calls():
    """10^4 bad calls and 10^3 good ones (a real cut): the traced memory does not grow and the
    peak RSS stays within a few MiB (a result, a reference or a buffer not released on a path
    would show)."""

    calls = _bad_decompose_calls()
    base = make_piece(*_box(-np.ones(4), np.ones(4)), tol=TOL)
    flat = _to_flat([base])
    obs = [_box(-0.5 * np.ones(4), 0.5 * np.ones(4)), _box(np.zeros(4), 2 * np.ones(4))]

    def good():
        fastsub.decompose_steps(flat, obs, 0, **KW)

    assert_bounded_memory(calls, good)


def test_every_step_given_up_is_the_compiled_result(monkeypatch):
    """Every task of examples/paper.toml: decompose_flat with every compiled call giving up at
    once (so each step is subtract_all's) gives the compiled result bit for bit (the former
    test_smalllp check, which patched the per-step subtract_flat, now through the task-level
    call that decompose_flat makes)."""
    from corral.cspace import decompose as dmod

    sc, calls = record_paper_tasks(monkeypatch, (dmod, "decompose_flat"))
    monkeypatch.setattr(fastsub, "decompose_steps",
                        lambda flat, obstacles, start, **kw: (None, start, 0))
    hpoly.lp_counts(reset=True)
    for base, obstacles, out in calls[::7]:
        _same_flat(decompose_flat(base, obstacles, tol=sc.tol), out)
    assert hpoly.lp_counts(reset=True).get("compiled_steps_redone", 0) > 10


def _reference_merge(V, codes, merge_rel):
    """ck_merge_copies as stated: grid keys rint(v / (merge_rel max(1, max |V|))), a stable
    sort by (key, code), of each run of equal keys the first copy."""
    scale = max([1.0] + [abs(float(x)) for x in V.ravel()])
    unit = scale * merge_rel
    keys = [tuple(int(np.rint(float(x) / unit)) for x in row) for row in V]
    order = sorted(range(len(V)), key=lambda i: (keys[i], int(codes[i])))  # stable
    out, last = [], None
    for i in order:
        if keys[i] != last:
            out.append(V[i])
        last = keys[i]
    return np.array(out).reshape(-1, V.shape[1])


@pytest.mark.parametrize("d", [3, 4, 5])
def test_merge_copies_is_its_statement_bit_for_bit(d):
    """The compiled merge (d = 4 has its own record sort) against its plain statement: copies
    of one vertex that differ in the last bits (one grid point, the lowest code kept), equal
    grid keys under different codes, repeated codes (the stable order decides), negative and
    large coordinates."""
    from corral.geometry.smalllp import merge_copies

    rng = np.random.default_rng(90 + d)
    for trial in range(60):
        k = int(rng.integers(1, 40))
        base = rng.choice([-3.0, -1.0, 0.0, 0.5, 1.0, 250.0], size=(max(1, k // 3), d))
        V = base[rng.integers(0, len(base), k)].copy()
        V += rng.choice([0.0, 1e-15, -1e-15, 1e-13], size=V.shape) * (trial % 3 != 0)
        V[rng.random(k) < 0.2] += rng.normal(size=d)  # some distinct vertices
        codes = rng.integers(0, 5 if trial % 2 else 10**6, k).astype(np.int64)
        got = merge_copies(np.ascontiguousarray(V), codes, VERTEX_MERGE_REL)
        ref = _reference_merge(V, codes, VERTEX_MERGE_REL)
        assert got.shape == ref.shape and got.tobytes() == ref.tobytes()
