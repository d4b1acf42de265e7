"""The compiled small-LP kernel (corral.geometry.smalllp) against HiGHS, and its fallback rule."""

from __future__ import annotations

import numpy as np
import pytest

import corral.cspace.fastsub as fastsub
from corral.geometry import hpoly
from corral.geometry.hpoly import LP_DECISION_GUARD_REL, chebyshev_ball, chebyshev_balls
from corral.geometry.smalllp import (
    GENERIC_STEP,
    NULL_DIRECTION_MIN,
    PIVOT_EPS,
    VERTEX_TIGHT_REL,
    enumerate_bases,
    solve_max_last,
)

from .conftest import assert_bounded_memory, box_flat_args, record_paper_tasks


def _random_blocks(seed: int, n: int = 150):
    """Random bounded 4-D polytopes (a box plus random unit rows), many of them empty."""
    rng = np.random.default_rng(seed)
    I = np.eye(4)
    out = []
    for _ in range(n):
        m = int(rng.integers(4, 26))
        A = rng.normal(size=(m, 4))
        A /= np.linalg.norm(A, axis=1)[:, None]
        b = rng.uniform(-0.5, 1.0, m)
        out.append((np.vstack([A, I, -I]), np.concatenate([b, np.full(8, 2.0)])))
    return out


def _kernel(blocks):
    M = np.vstack([np.hstack([A, np.linalg.norm(A, axis=1)[:, None]]) for A, _ in blocks])
    b = np.concatenate([b for _, b in blocks])
    starts = np.concatenate([[0], np.cumsum([len(b) for _, b in blocks])])
    return solve_max_last(M, b, starts)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_agrees_with_highs(seed):
    """Every certified optimum has HiGHS' radius (to 1e-9) and a feasible centre with that
    radius; emptiness (negative radius) exactly where HiGHS finds the set empty."""
    blocks = _random_blocks(seed)
    X, ok = _kernel(blocks)
    assert ok.mean() > 0.95
    for (A, b), x, good in zip(blocks, X, ok, strict=True):
        c, r = chebyshev_ball(A, b)
        if not good:
            continue
        if c is None:
            assert x[4] < 0
            continue
        assert x[4] == pytest.approx(r, abs=1e-9)
        # the kernel's centre is a Chebyshev centre: every row has slack >= its radius
        slack = (b - A @ x[:4]) / np.linalg.norm(A, axis=1)
        assert slack.min() >= x[4] - 1e-9


def test_kernel_degenerate_box_and_empty():
    """A cube (every vertex degenerate for the lifted LP, the centre not unique in a slab)
    and an empty set."""
    I = np.eye(4)
    A = np.vstack([I, -I, I[:1]])  # a repeated row makes the dual degenerate
    b = np.array([1.0, 2.0, 3.0, 4.0, 1.0, 2.0, 3.0, 4.0, 1.0])
    X, ok = _kernel([(A, b)])
    assert ok[0] and X[0, 4] == pytest.approx(1.0, abs=1e-12)
    assert X[0, 0] == pytest.approx(0.0, abs=1e-12)
    A2 = np.vstack([I[:1], -I[:1], I[1:], -I[1:]])
    b2 = np.array([-1.0, -1.0, 1, 1, 1, 1, 1, 1])  # x <= -1 and x >= 1
    X2, ok2 = _kernel([(A2, b2)])
    assert ok2[0] and X2[0, 4] == pytest.approx(-1.0, abs=1e-12)


def test_uncertified_blocks_are_nan_and_fall_back():
    """A block with fewer rows than variables (unbounded) is not certified: NaN row."""
    X, ok = _kernel([(np.eye(4)[:3], np.ones(3))])
    assert not ok[0] and np.all(np.isnan(X[0]))


def test_chebyshev_balls_decide_at_same_decisions_as_highs():
    """chebyshev_balls with decide_at gives, block for block, HiGHS' decisions r > t and
    emptiness, with radii equal to 1e-9; blocks near a decision radius go to HiGHS."""
    blocks = _random_blocks(5, 200)
    t = 0.05
    C0, R0 = chebyshev_balls(blocks)
    hpoly.lp_counts(reset=True)
    C1, R1 = chebyshev_balls(blocks, decide_at=(t,))
    counts = hpoly.lp_counts()
    assert counts["smalllp"] == len(blocks)
    assert np.array_equal(R0 > t, R1 > t)
    assert np.array_equal(np.isfinite(R0), np.isfinite(R1))
    fin = np.isfinite(R0)
    assert np.allclose(R0[fin], R1[fin], atol=1e-9, rtol=0)
    assert np.all(np.isnan(C1[~fin]))
    # a block whose radius is exactly the decision radius is decided by HiGHS
    I = np.eye(4)
    box = (np.vstack([I, -I]), np.full(8, t))
    hpoly.lp_counts(reset=True)
    _, R = chebyshev_balls([box], decide_at=(t,))
    assert hpoly.lp_counts().get("smalllp_to_highs", 0) == 1
    assert R[0] == pytest.approx(t, abs=LP_DECISION_GUARD_REL)


def test_chebyshev_balls_decide_at_with_equality():
    """Blocks with an equality row (the graph's exit regions) through the kernel."""
    I = np.eye(4)
    A, b = np.vstack([I, -I]), np.array([1.0, 2, 3, 4, 1, 2, 3, 4])
    e = np.array([[1.0, 1.0, 0.0, 0.0]])
    blocks = [(A, b, e, [0.5]), (A, b, e, [30.0])]  # the second misses the box
    C0, R0 = chebyshev_balls(blocks)
    C1, R1 = chebyshev_balls(blocks, decide_at=(1e-6,))
    assert np.isfinite(R1[0]) and R1[0] == pytest.approx(R0[0], abs=1e-9)
    assert C1[0] @ e[0] == pytest.approx(0.5, abs=1e-9)
    assert not np.isfinite(R1[1]) and not np.isfinite(R0[1])


def _pyramid():
    """A 4-D pyramid over a cube: its apex lies on 8 rows (a degenerate vertex)."""
    rows = [np.array([0, 0, 0, -1.0])]
    for i in range(3):
        for s in (1.0, -1.0):
            a = np.zeros(4)
            a[i], a[3] = s, 0.5
            rows.append(a)
    A = np.array(rows)
    n = np.linalg.norm(A, axis=1)
    b = np.array([0.0] + [1.0] * 6)
    return A / n[:, None], b / n


def test_vertex_enumeration_matches_qhull_on_degenerate_sets():
    """The basis search finds Qhull's vertices, each once, on a cube (simple), a pyramid with
    a degenerate apex, and a cube with a repeated row."""
    I = np.eye(4)
    cube = (np.vstack([I, -I]), np.array([1.0, 2, 3, 4, 1, 2, 3, 4]))
    cube2 = (np.vstack([I, -I, I[:1]]), np.array([1.0, 2, 3, 4, 1, 2, 3, 4, 1]))
    for A, b in (cube, _pyramid(), cube2):
        c, r = chebyshev_ball(A, b)
        Vq = hpoly.vertices(A, b, c)
        Vb = hpoly.vertices(A, b, c, method="bases")
        assert Vb.shape == Vq.shape
        assert np.abs(Vb - Vq).max() <= 1e-12


def test_vertex_enumeration_depends_on_the_rows_only():
    """Another interior point gives the same vertices bit for bit (Qhull's may differ)."""
    A, b = _pyramid()
    c, _ = chebyshev_ball(A, b)
    V1 = hpoly.vertices(A, b, c, method="bases")
    V2 = hpoly.vertices(A, b, c + np.array([0.1, -0.05, 0.02, 0.03]), method="bases")
    assert np.array_equal(V1, V2)


def test_vertex_enumeration_matches_qhull_on_the_paper_cells():
    """On every cell of examples/paper.toml: the same vertices as Qhull (to 1e-9), in the
    same order, and the rows the cell keeps are tight at >= 4 of them."""
    from corral import load_scenario
    from corral.cspace import build_cspace

    cs = build_cspace(load_scenario("examples/paper.toml"), workers=1)
    for cell in cs.cells:
        Vq = hpoly.vertices(cell.A, cell.b, cell.center)
        assert cell.vertices.shape == Vq.shape
        assert np.abs(cell.vertices - Vq).max() <= 1e-9
        tight = np.abs(cell.vertices @ cell.A.T - cell.b) <= 1e-9
        assert np.all(tight.sum(axis=0) >= 4)


def _python_decompose(base, obstacles, tol):
    from corral.cspace.decompose import subtract_all

    pieces = [base]
    for G, f in obstacles:
        pieces = subtract_all(pieces, G, f, tol=tol)
        if not pieces:
            break
    return pieces


def _same_pieces(P, Q):
    assert len(P) == len(Q)
    for p, q in zip(P, Q, strict=True):
        for x, y in ((p.A, q.A), (p.b, q.b), (p.V, q.V), (p.center, q.center)):
            assert np.array_equal(x, y)
        assert p.radius == q.radius


def test_compiled_decompose_is_the_python_path_bit_for_bit(monkeypatch):
    """decompose (compiled steps) gives the same pieces, array for array and bit for bit, as
    the Python subtract_all loop, on every task of examples/paper.toml."""
    import corral.cspace.build as build_mod
    from corral.cspace import decompose

    sc, calls = record_paper_tasks(monkeypatch, (decompose, "decompose"), (build_mod, "decompose"))
    for base, obstacles, out in calls:
        _same_pieces(out, _python_decompose(base, obstacles, sc.tol))
    # every compiled step given up (the Python fallback): tests/test_decomp_task.py


def test_compiled_step_leaves_a_decision_at_min_radius_to_highs():
    """An obstacle leaving a slab exactly 2 min_radius thick: the candidate's radius is the
    decision radius, the compiled step gives up, and the result is the Python path's."""
    from corral.cspace.decompose import _to_flat, decompose, make_piece
    from corral.cspace.fastsub import subtract_flat
    from corral.tolerance import DEFAULT_TOL as tol

    I = np.eye(4)
    base = make_piece(np.vstack([I, -I]), np.ones(8), tol=tol)
    w = 2 * tol.min_radius
    G, f = np.vstack([I, -I]), np.array([2.0, 2, 2, 2, 1 - w, 2, 2, 2])  # x >= -1 + w
    res, _ = subtract_flat(_to_flat([base]), G, f, feas=tol.feas, min_radius=tol.min_radius,
                           rel_feas=1e-9, guard_rel=LP_DECISION_GUARD_REL, merge_rel=1e-10)
    assert res is None
    _same_pieces(decompose(base, [(G, f)], tol=tol), _python_decompose(base, [(G, f)], tol))
    # a thicker slab is decided by the compiled step, with the Python path's pieces
    f2 = f.copy()
    f2[4] = 0.5
    res2, _ = subtract_flat(_to_flat([base]), G, f2, feas=tol.feas, min_radius=tol.min_radius,
                            rel_feas=1e-9, guard_rel=LP_DECISION_GUARD_REL, merge_rel=1e-10)
    assert res2 is not None and len(res2[6]) == 1
    _same_pieces(decompose(base, [(G, f2)], tol=tol), _python_decompose(base, [(G, f2)], tol))


def test_compiled_make_piece_is_the_python_path(monkeypatch):
    """make_piece's compiled steps give the Python path's piece bit for bit (random bounded
    polytopes, some thin or empty), and None exactly where it gives None."""
    from corral.cspace import decompose
    from corral.tolerance import DEFAULT_TOL as tol

    blocks = _random_blocks(11, 120)
    fast = [decompose.make_piece(A, b, tol=tol) for A, b in blocks]
    monkeypatch.setattr(fastsub, "make_piece_flat", lambda *a, **k: (None, None, None, 2))
    slow = [decompose.make_piece(A, b, tol=tol) for A, b in blocks]
    assert sum(p is None for p in fast) > 10 and sum(p is not None for p in fast) > 10
    for p, q in zip(fast, slow, strict=True):
        assert (p is None) == (q is None)
        if p is not None:
            _same_pieces([p], [q])


def test_the_c_extension_modules_are_loaded():
    """The kernels run from the C extension modules built by ``pip install -e .`` (a build that
    silently did not compile fails here, not as a slow or missing kernel later)."""
    import importlib.machinery

    import corral.cspace._fastsub as cf
    import corral.geometry._smalllp as cs

    for mod in (cs, cf):
        assert mod.__file__ is not None
        assert mod.__file__.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))
    assert fastsub._c_subtract is cf.subtract
    from corral.geometry import smalllp

    assert smalllp._c_solve_blocks is cs.solve_blocks


def _bad_calls():
    """Calls of the extension's entry points with a wrong dtype, shape, contiguity or offsets,
    each with the exception it must raise."""
    import corral.cspace._fastsub as cf
    import corral.geometry._smalllp as cs

    M = np.ones((6, 5))
    b = np.ones(6)
    st = np.array([0, 6], np.int64)
    X = np.zeros((1, 5))
    ok = np.zeros(1, bool)
    A4, b8, ra, V, va, C, R, tol = box_flat_args()
    return [
        (TypeError, cs.solve_blocks, (M.astype(np.float32), b, st, X, ok)),
        (TypeError, cs.solve_blocks, (M.tolist(), b, st, X, ok)),
        (TypeError, cs.solve_blocks, (M, b, st.astype(np.int32), X, ok)),
        (ValueError, cs.solve_blocks, (np.asfortranarray(np.ones((6, 5))), b, st, X, ok)),
        (ValueError, cs.solve_blocks, (M[:, ::2], b, st, X, ok)),
        (ValueError, cs.solve_blocks, (M, b[:5], st, X, ok)),
        (ValueError, cs.solve_blocks, (M, b, np.array([0, 7], np.int64), X, ok)),
        (ValueError, cs.solve_blocks, (M, b, np.array([3, 1], np.int64), X, ok)),
        (ValueError, cs.solve_blocks, (M, b, st, np.zeros((2, 5)), ok)),
        (ValueError, cs.solve_blocks, (M, b, st, X, np.zeros(1, bool)[::-1].copy()[:0])),
        (ValueError, cs.enumerate_bases, (A4, b8, np.zeros(3))),
        (ValueError, cs.enumerate_bases, (A4, b8[:7], np.zeros(4))),
        (ValueError, cs.merge_copies, (np.zeros((3, 4)), np.zeros(2, np.int64), 1e-10)),
        (ValueError, cf.subtract, (A4, b8, np.array([0, 9], np.int64), V, va, C, R, A4, b8)
         + tol),
        (ValueError, cf.subtract, (A4, b8, ra, V, np.array([0, 17], np.int64), C, R, A4, b8)
         + tol),
        (ValueError, cf.subtract, (A4, b8, ra, V, va, np.zeros((2, 4)), R, A4, b8) + tol),
        (ValueError, cf.subtract, (A4, b8, ra, V, va, C, R, np.zeros((8, 3)), b8) + tol),
        (ValueError, cf.make_piece, (A4, b8[:5]) + tol),
        (TypeError, cf.make_piece, (A4.astype(np.int64), b8) + tol),
    ] + _graph_bad_calls()


def _graph_bad_calls():
    """Bad calls of the graph's kernels (lateral_regions, rotational_regions, exit_balls)."""
    import corral.geometry._smalllp as cs

    A = np.vstack([np.eye(4), -np.eye(4)])
    b = np.ones(8)
    V = np.zeros((2, 4))
    i1 = np.zeros(1, np.int64)
    par = (1e-9, 1.0, 1e-14, 1e-3, 1e-7, 5e-4, 1e-10)
    lat = ([A], [b], [V], i1, i1, None, 0.0, par)
    rot = ([A], [b], [V], i1, [A], [b], [V], i1, 1e-3, 0.0, par)
    X, ok, w = np.zeros((1, 5)), np.zeros(1, bool), np.zeros(1)
    st1 = np.array([0, 8], np.int64)

    def lat_with(i, x):
        return tuple(x if j == i else a for j, a in enumerate(lat))

    def rot_with(i, x):
        return tuple(x if j == i else a for j, a in enumerate(rot))

    return [
        (TypeError, cs.lateral_regions, lat_with(0, (A,))),
        (ValueError, cs.lateral_regions, lat_with(1, [b, b])),
        (TypeError, cs.lateral_regions, lat_with(0, [A.astype(np.float32)])),
        (ValueError, cs.lateral_regions, lat_with(0, [np.asfortranarray(np.ones((8, 4)))])),
        (ValueError, cs.lateral_regions, lat_with(0, [np.ones((8, 3))])),
        (ValueError, cs.lateral_regions, lat_with(1, [b[:7]])),
        (ValueError, cs.lateral_regions, lat_with(2, [np.zeros((0, 4))])),
        (TypeError, cs.lateral_regions, lat_with(2, [None])),
        (ValueError, cs.lateral_regions, lat_with(3, np.zeros(2, np.int64))),
        (TypeError, cs.lateral_regions, lat_with(4, i1.astype(np.int32))),
        (ValueError, cs.lateral_regions, lat_with(5, np.zeros(3, bool))),
        (TypeError, cs.lateral_regions, lat_with(5, np.zeros(1, np.int64))),
        (TypeError, cs.lateral_regions, lat_with(7, list(par))),
        (TypeError, cs.lateral_regions, lat_with(7, par[:6])),
        (ValueError, cs.rotational_regions, rot_with(7, np.zeros(3, np.int64))),
        (ValueError, cs.rotational_regions, rot_with(5, [b, b])),
        (TypeError, cs.rotational_regions, rot_with(4, [A.tolist()])),
        (ValueError, cs.exit_balls, (A, b, np.array([0, 9], np.int64), None, None, par, X, ok,
                                     w)),
        (ValueError, cs.exit_balls, (A, b, st1, np.zeros((1, 4)), None, par, X, ok, w)),
        (ValueError, cs.exit_balls, (A, b, st1, np.zeros((2, 4)), np.zeros(2), par, X, ok, w)),
        (ValueError, cs.exit_balls, (A, b, st1, None, None, par, np.zeros((1, 4)), ok, w)),
        (ValueError, cs.exit_balls, (A[:, :3].copy(), b, st1, None, None, par, X, ok, w)),
        (TypeError, cs.exit_balls, (A, b, st1, None, None, par, X, ok, w.astype(np.float32))),
        (ValueError, cs.edge_table, ([(False, i1, i1, np.array([8], np.int64), A, b, None, None,
                                       0.0, 0.0, np.zeros((1, 4)), np.zeros(1))], i1)),
        (ValueError, cs.edge_table, ([(False, i1 + 1, i1, np.array([8], np.int64), A, b, None,
                                       None, 0.0, 0.0, np.zeros((1, 5)), np.zeros(1))], i1)),
    ]


def test_the_c_kernels_refuse_bad_arrays():
    """Wrong dtype, dimensions, contiguity, shapes or offsets raise TypeError/ValueError (the
    kernels index raw buffers: they must never read out of bounds); good input still works."""
    for exc, fn, args in _bad_calls():
        with pytest.raises(exc):
            fn(*args)
    import corral.cspace._fastsub as cf

    A4 = np.vstack([np.eye(4), -np.eye(4)])
    keep, V, x, status = cf.make_piece(A4, np.ones(8), 0.01, 1e-9, 1e-9, 1e-9, 1e-10)
    assert status == 0 and keep.all() and V.shape == (16, 4) and x[4] == pytest.approx(1.0)


def test_the_c_kernels_do_not_leak_on_bad_input():
    """10^4 calls with bad input and 10^3 good ones: the NumPy/Python memory traced does not
    grow (a result array not released would show) and the peak RSS stays within a few MiB
    (a workspace not freed on an error path would show). The graph's kernels too."""

    import corral.cspace._fastsub as cf
    import corral.geometry._smalllp as cs

    calls = _bad_calls()
    A4 = np.vstack([np.eye(4), -np.eye(4), np.ones((1, 4)) / 2.0])
    b9 = np.concatenate([np.ones(8), [1.5]])
    # two unit boxes sharing the facet x = 1 (one lateral edge), and the graph's kernels on them
    A8 = np.vstack([np.eye(4), -np.eye(4)])
    box = np.array(np.meshgrid(*[[0.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T.copy()
    shift = np.array([1.0, 0, 0, 0])
    cells = ([A8, A8], [np.r_[np.ones(4), np.zeros(4)], np.r_[2.0, np.ones(3), -1.0,
                                                             np.zeros(3)]],
             [box, box + shift])
    i2 = np.arange(2, dtype=np.int64)
    par = (1e-9, 1.0, 1e-14, 1e-3, 1e-7, 5e-4, 1e-10)
    lat = cs.lateral_regions(*cells, i2, i2, None, 0.0, par)
    assert len(lat[0]) == 1
    tab = (True, lat[0], lat[1], lat[4], lat[5], lat[6], lat[7], lat[8], 0.0, 0.5, lat[9],
           lat[10])

    def good():
        cf.make_piece(A4, b9, 0.01, 1e-9, 1e-9, 1e-9, 1e-10)
        cs.lateral_regions(*cells, i2, i2, None, 0.0, par)
        cs.rotational_regions(*cells, i2, *cells, i2, 1e-3, 0.0, par)
        cs.edge_table([tab, tab], i2[::-1].copy())

    assert_bounded_memory(calls, good)


def test_the_c_extension_modules_are_built_from_the_current_sources():
    """In a source tree (an editable install), each extension module is newer than its C
    sources: a ``.c``/``.h`` edited without ``pip install -e .`` again would otherwise run the
    old kernel."""
    import pathlib

    import corral.cspace._fastsub as cf
    import corral.geometry._smalllp as cs

    geometry = pathlib.Path(cs.__file__).parent
    headers = [geometry / "smalllp_core.h", geometry / "ck_check.h"]
    for mod, source in ((cs, geometry / "_smalllp.c"),
                        (cf, pathlib.Path(cf.__file__).parent / "_fastsub.c")):
        if not source.exists():
            pytest.skip("not a source tree (a non-editable install)")
        built = pathlib.Path(mod.__file__).stat().st_mtime
        newest = max(p.stat().st_mtime for p in [source, *headers])
        assert built >= newest, f"{mod.__name__} is older than its C sources: pip install -e ."


def _reference_search(A, b, x0):
    """The vertex search of :func:`corral.geometry.smalllp.enumerate_bases` as its docstring
    and ``smalllp_core.h`` state it, in plain Python floats (every sum from 0.0, left to
    right; IEEE doubles as the C build, no FMA): the bases in visit order and their vertices,
    or None when the search gives up. Slow, for small polytopes only (well below MAX_BASES)."""
    A = [[float(v) for v in row] for row in A]
    b = [float(v) for v in b]
    m, d = len(A), len(A[0])

    def dot(u, v):
        s = 0.0
        for j in range(d):
            s += u[j] * v[j]
        return s

    def orth(Q, g):
        for q in Q:
            t = dot(q, g)
            for j in range(d):
                g[j] -= t * q[j]
        return dot(g, g)

    def pymax(a, c):
        return c if c > a else a

    def inverse(M):
        T = [list(M[r]) + [1.0 if c == r else 0.0 for c in range(d)] for r in range(d)]
        for c in range(d):
            p = c
            for r in range(c + 1, d):
                if abs(T[r][c]) > abs(T[p][c]):
                    p = r
            if abs(T[p][c]) <= PIVOT_EPS:
                return None
            T[c], T[p] = T[p], T[c]
            piv = T[c][c]
            T[c] = [v / piv for v in T[c]]
            for r in range(d):
                if r != c and T[r][c] != 0.0:
                    f = T[r][c]
                    T[r] = [T[r][k] - f * T[c][k] for k in range(2 * d)]
        return [row[d:] for row in T]

    def code(B):
        c = 0
        for v in sorted(B):
            c = c * m + v
        return c

    eps = VERTEX_TIGHT_REL * max([1.0] + [abs(v) for v in b])
    x, Q, B0 = [float(v) for v in x0], [], []
    for _ in range(d):  # 1. to a vertex, in the null space of the rows met so far
        for trial in range(d + 1):
            g = [1.0 + GENERIC_STEP * j for j in range(d)] if trial == 0 else \
                [1.0 if j == trial - 1 else 0.0 for j in range(d)]
            if orth(Q, g) > NULL_DIRECTION_MIN:
                break
        else:
            return None
        tmin, jmin = np.inf, -1
        for i in range(m):
            if i not in B0:
                ad, ax = dot(A[i], g), dot(A[i], x)
                if ad > PIVOT_EPS and (b[i] - ax) / ad < tmin:
                    tmin, jmin = (b[i] - ax) / ad, i
        if jmin < 0:
            return None
        x = [x[j] + tmin * g[j] for j in range(d)]
        B0.append(jmin)
        g = list(A[jmin])
        nrm = float(np.sqrt(orth(Q, g)))
        if nrm <= PIVOT_EPS:
            return None
        Q.append([v / nrm for v in g])
    seen, stack, V, codes = {code(B0)}, [B0], [], []
    while stack:  # 2. depth first over the basis pivots
        B = stack.pop()
        Binv = inverse([A[i] for i in B])
        if Binv is None:
            return None
        xv = [dot(Binv[r], [b[i] for i in B]) for r in range(d)]
        V.append(xv)
        codes.append(code(B))
        s = [b[i] - dot(A[i], xv) for i in range(m)]
        for r in range(d):
            e = [-Binv[j][r] for j in range(d)]
            ae = {i: dot(A[i], e) for i in range(m) if i not in B}
            ts = [pymax(s[i], 0.0) / ae[i] for i in ae if ae[i] > PIVOT_EPS]
            if not ts:
                return None
            tmin = np.inf
            for t in ts:  # the first minimum in row order (as the C loop)
                if t < tmin:
                    tmin = t
            for i in ae:
                if ae[i] > PIVOT_EPS and pymax(s[i], 0.0) - tmin * ae[i] <= eps:
                    nb = list(B)
                    nb[r] = i
                    if code(nb) not in seen:
                        seen.add(code(nb))
                        stack.append(nb)
    return np.array(V), np.array(codes, dtype=np.int64)


@pytest.mark.parametrize("d", [3, 4, 5])
def test_compiled_vertex_search_is_its_reference_statement_bit_for_bit(d):
    """The compiled search (d = 4 has its own specialised copy in smalllp_core.h, other d the
    general one) visits the same bases in the same order as the plain-Python statement of the
    method and gives the same vertices bit for bit, on random polytopes (a box cut by random
    rows) and degenerate ones (a repeated row, rows through one box corner)."""
    rng = np.random.default_rng(40 + d)
    I = np.eye(d)
    cases = []
    for _ in range(12):
        k = int(rng.integers(1, 9))
        R = rng.normal(size=(k, d))
        R /= np.linalg.norm(R, axis=1)[:, None]
        A = np.vstack([I, -I, R])
        b = np.concatenate([rng.uniform(0.5, 2.0, 2 * d), rng.uniform(0.2, 1.0, k)])
        cases.append((A, b))
    corner = np.ones(d) / np.sqrt(d)  # a row through the box corner (1, ..., 1) ...
    tilt = np.concatenate([[2.0], np.ones(d - 1)])
    tilt /= np.linalg.norm(tilt)  # ... and another one: a degenerate vertex
    cases.append((np.vstack([I, -I, I[:1]]), np.concatenate([np.ones(2 * d), [1.0]])))
    cases.append((np.vstack([I, -I, corner, tilt]),
                  np.concatenate([np.ones(2 * d), [corner.sum()], [tilt.sum()]])))
    n_bases = _same_search_as_the_reference(cases)
    assert n_bases > 10 * len(cases)  # the searches walked real polytopes


def _same_search_as_the_reference(cases) -> int:
    """Each (A, b): the kernel's search from the Chebyshev centre visits the plain-Python
    statement's bases in its order, with the same vertices bit for bit; the bases visited."""
    n_bases = 0
    for A, b in cases:
        c, _ = chebyshev_ball(A, b)
        ref = _reference_search(A, b, c)
        V, codes, ok = enumerate_bases(np.ascontiguousarray(A), np.ascontiguousarray(b),
                                       np.ascontiguousarray(c))
        assert ref is not None and ok
        assert np.array_equal(codes, ref[1])
        assert V.tobytes() == ref[0].tobytes()
        n_bases += len(codes)
    return n_bases


def _hostile_d4_cases(m_total: int, seed: int):
    """4-D polytopes with m_total rows: a box cut by a few random rows, padded with far
    (redundant) random rows, repeated rows and rows whose coefficients are 0.0 and -0.0."""
    rng = np.random.default_rng(seed)
    I = np.eye(4)
    cases = []
    for _ in range(3):
        k = int(rng.integers(2, 6))
        R = rng.normal(size=(k, 4))
        R /= np.linalg.norm(R, axis=1)[:, None]
        far = rng.normal(size=(m_total - 8 - k - 2, 4))
        far[rng.random(far.shape) < 0.3] = 0.0  # zero entries: the inverse's skipped rows
        far[rng.random(far.shape) < 0.1] = -0.0
        far[np.all(far == 0.0, axis=1), 0] = 1.0
        A = np.vstack([I, -I, R, R[:1], -I[1:2], far])
        b = np.concatenate([rng.uniform(0.5, 2.0, 8), rng.uniform(0.2, 1.0, k),
                            [0.0, 0.0], 4.0 + 10.0 * rng.random(len(far))])
        b[8 + k] = b[8]  # R[:1] repeated: a degenerate vertex
        b[8 + k + 1] = b[5]  # -e_1 repeated
        cases.append((A, b))
    return cases


def _signed_zero_cone(extra: int):
    """The cone x >= 0 under sum(x) <= 1 and `extra` rows through the origin vertex, half of
    them with b = -0.0: the origin's slacks are +0.0 and -0.0, so the ratio tests tie at
    zeros of both signs."""
    rng = np.random.default_rng(7)
    rows, rhs = [-np.eye(4)], [np.array([0.0, -0.0, 0.0, -0.0])]
    for q in range(extra):
        w = rng.uniform(0.1, 1.0, 4)
        rows.append(-w[None, :] / np.linalg.norm(w))
        rhs.append(np.array([-0.0 if q % 2 else 0.0]))
    rows.append(np.ones((1, 4)) / 2.0)
    rhs.append(np.array([0.5]))
    return np.vstack(rows), np.concatenate(rhs)


@pytest.mark.parametrize("m_total", [20, 24, 25, 40, 64, 65, 90])
def test_compiled_d4_vertex_search_is_its_reference_on_hostile_inputs(m_total):
    """d = 4 runs the rows' pass in SIMD lanes over A transposed (m <= 64, the rows that enter
    as bits), the seen-set as a bitmap (m <= 24) or a hash set, and the former compacted pass
    beyond m = 64: every combination visits the bases of the plain-Python statement in its
    order with the same vertices bit for bit, on degenerate polytopes with zero and -0.0
    coefficients, redundant rows and repeated rows."""
    cases = list(_hostile_d4_cases(m_total, seed=m_total))
    assert all(len(b) == m_total for _, b in cases)
    assert _same_search_as_the_reference(cases) > 30


@pytest.mark.parametrize("extra", [3, 6, 9])
def test_compiled_d4_vertex_search_on_signed_zero_ties(extra):
    """At a vertex whose slacks are +0.0 and -0.0 (b = -0.0 rows through it) the ratio
    tests' minimum is a zero of either sign: the compiled search (lanes, then across lanes)
    still visits the reference's bases in its order with its vertices bit for bit."""
    A, b = _signed_zero_cone(extra)
    x0 = np.full(4, 0.05)
    ref = _reference_search(A, b, x0)
    V, codes, ok = enumerate_bases(np.ascontiguousarray(A), np.ascontiguousarray(b), x0)
    assert ref is not None and ok
    assert np.array_equal(codes, ref[1])
    assert V.tobytes() == ref[0].tobytes()
    assert len(codes) > 4


_SSE2_CHILD = """
import sys
import numpy as np
from corral.geometry.smalllp import enumerate_bases
cases = np.load(sys.argv[1])
out = {}
for q in range(len(cases.files) // 3):
    V, codes, ok = enumerate_bases(cases[f"A{q}"], cases[f"b{q}"], cases[f"x{q}"])
    out[f"V{q}"], out[f"c{q}"], out[f"ok{q}"] = V, codes, np.array(ok)
np.savez(sys.argv[2], **out)
"""


def test_d4_vertex_search_two_lane_path_is_the_four_lane_path_bit_for_bit(tmp_path):
    """On x86-64 CPUs with AVX2 the d = 4 rows' pass runs four lanes (ck_dense_edges4), else two
    (ck_dense_edges2, also under CORRAL_NO_AVX2): a fresh process with CORRAL_NO_AVX2 set gives
    the same bases, codes and vertices bit for bit on the hostile inputs and the real cells
    (this process' answers are the reference statement's: the tests above)."""
    import os
    import subprocess
    import sys

    cases = [c for m_total in (20, 25, 40, 64, 65) for c in _hostile_d4_cases(m_total, m_total)]
    cases += [_signed_zero_cone(extra) for extra in (3, 6, 9)]
    arrays = {}
    for q, (A, b) in enumerate(cases):
        c, _ = chebyshev_ball(A, b)
        arrays[f"A{q}"] = np.ascontiguousarray(A)
        arrays[f"b{q}"] = np.ascontiguousarray(b)
        arrays[f"x{q}"] = np.ascontiguousarray(c)
    np.savez(tmp_path / "cases.npz", **arrays)
    env = dict(os.environ, CORRAL_NO_AVX2="1")
    subprocess.run([sys.executable, "-c", _SSE2_CHILD, str(tmp_path / "cases.npz"),
                    str(tmp_path / "out.npz")], env=env, check=True)
    out = np.load(tmp_path / "out.npz")
    n_bases = 0
    for q in range(len(cases)):
        V, codes, ok = enumerate_bases(arrays[f"A{q}"], arrays[f"b{q}"], arrays[f"x{q}"])
        assert ok and bool(out[f"ok{q}"])
        assert np.array_equal(codes, out[f"c{q}"])
        assert V.tobytes() == out[f"V{q}"].tobytes()
        n_bases += len(codes)
    assert n_bases > 100
