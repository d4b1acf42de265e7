"""A compiled kernel for many small dense linear programmes (the Chebyshev-ball LPs).

Every LP of the C-space build has the form ``maximise x[-1] subject to M x <= b`` with
n = 5 variables (z in R^4 and the radius) and 10-60 rows. HiGHS solves one in ~0.1-0.3 ms,
most of it set-up; this kernel, compiled with numba (``cache=True``: compiled once per machine,
then loaded from ``__pycache__``), solves one in a few microseconds.

Method: the dual ``minimise b . y subject to M^T y = c, y >= 0`` (n equations, m unknowns) by
a dense two-phase tableau simplex (Dantzig's rule with the lowest index on ties, Bland's rule
after :data:`BLAND_AFTER` iterations so that degenerate steps cannot cycle). At the end the n
basic rows of the dual are tight in the primal; the primal point solves those n equations.

Every answer is **certified** before it is returned: the primal point must satisfy every row
to :data:`CERT_FEAS_REL` and the dual multipliers must be non-negative and reproduce ``c``, with
a duality gap below :data:`CERT_GAP_REL` (relative to ``max(1, max |b|)``). A block that fails
any of these (or that ends undecided) is reported as not certified, and the caller solves it
with HiGHS instead (:func:`corral.geometry.hpoly.chebyshev_balls`), as it did before the
kernel. An empty polytope needs no certificate here: the radius is a free variable, so every
block is feasible and an empty one has a negative optimum (certified like any other).

API (stable, for the cell and the graph builds):

* :func:`solve_max_last` -- ``(X, ok) = solve_max_last(M, b, starts)``: block i has rows
  ``starts[i]:starts[i+1]`` of ``M`` (N, n) and ``b`` (N,); ``X[i]`` maximises the last
  variable; ``ok[i]`` says whether it was certified.
* :func:`enumerate_vertices` -- every feasible basis of a bounded polytope and its vertex
  (used by :func:`corral.geometry.hpoly.vertices` with ``method="bases"``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["solve_max_last", "enumerate_vertices", "merged_vertices", "solve_block",
           "enumerate_bases", "merge_copies", "VERTEX_TIGHT_REL", "MAX_BASES",
           "BLAND_AFTER", "MAX_ITER", "CERT_FEAS_REL", "CERT_GAP_REL"]

FloatArray = NDArray[np.float64]

#: Iterations per phase after which Dantzig's rule gives way to Bland's (no cycling).
BLAND_AFTER = 60
#: Iterations per phase after which a block is given up (not certified: HiGHS solves it).
MAX_ITER = 2000
#: Pivot elements and reduced costs smaller than this (relative to the column's or the cost
#: vector's magnitude) count as zero. Numerical, for doubles.
PIVOT_EPS = 1e-11
#: Ratio-test values within this of the minimum count as ties (lowest basis index wins).
RATIO_TIE = 1e-15
#: The vertex search's first direction is (1, 1 + GENERIC_STEP, 1 + 2 GENERIC_STEP, ...):
#: fixed and generic (the golden ratio's fraction), so its path does not depend on the input.
GENERIC_STEP = 0.61803398875
#: A direction whose squared norm after projection is below this is replaced by the next unit
#: vector (the rows met so far span it).
NULL_DIRECTION_MIN = 1e-6
#: Largest row violation of a certified primal point, × max(1, max |b|) (numerical; HiGHS'
#: own primal feasibility tolerance is 1e-7).
CERT_FEAS_REL = 1e-10
#: Largest duality gap and dual residual of a certified answer, × max(1, max |b|).
CERT_GAP_REL = 1e-10


@njit(cache=True, nogil=True, error_model="numpy")
def _partial_pivot(T, c, n):  # pragma: no cover - compiled
    """Partial pivoting at column ``c`` of the first ``n`` rows of ``T``: swap into row ``c``
    (all of ``T``'s columns) the row of rows ``c..n-1`` with the largest ``|T[r, c]|`` (the
    first on ties); False when that is below PIVOT_EPS (singular)."""
    p = c
    for r in range(c + 1, n):
        if abs(T[r, c]) > abs(T[p, c]):
            p = r
    if abs(T[p, c]) <= PIVOT_EPS:
        return False
    if p != c:
        for k in range(T.shape[1]):
            tmp = T[c, k]
            T[c, k] = T[p, k]
            T[p, k] = tmp
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _orthogonalise(Q, k, g):  # pragma: no cover - compiled
    """Remove from ``g`` (in place) its components along the orthonormal rows ``Q[:k]``, one
    row after the other (Gram-Schmidt); return the squared norm of what is left."""
    d = len(g)
    for q in range(k):
        dot = 0.0
        for j in range(d):
            dot += Q[q, j] * g[j]
        for j in range(d):
            g[j] -= dot * Q[q, j]
    nrm = 0.0
    for j in range(d):
        nrm += g[j] * g[j]
    return nrm


@njit(cache=True, nogil=True, error_model="numpy")
def _pivot(T, r, col):  # pragma: no cover - compiled
    """Pivot the tableau ``T`` on ``T[r, col]``: row ``r`` divided by it, ``col`` eliminated
    from every other row (in place; the one pivot of both phases and of the clean-up)."""
    n, W = T.shape
    piv = T[r, col]
    for k in range(W):
        T[r, k] /= piv
    for q in range(n):
        if q != r and T[q, col] != 0.0:
            f = T[q, col]
            for k in range(W):
                T[q, k] -= f * T[r, k]


@njit(cache=True, nogil=True, error_model="numpy")
def solve_block(M, b, X, lo, hi):  # pragma: no cover - compiled
    """Solve one block (rows lo:hi of M, b); write the point into X (length n); True when
    certified. The compiled building block of :func:`solve_max_last` (callable from other
    compiled code)."""
    m = hi - lo
    n = M.shape[1]
    if m < n:
        return False
    scale = 1.0
    for i in range(lo, hi):
        if abs(b[i]) > scale:
            scale = abs(b[i])
    # tableau of the dual in standard form: n rows (equations M^T y = e_n), columns
    # 0..m-1 the y's, m..m+n-1 the artificials, m+n the right-hand side
    W = m + n + 1
    T = np.zeros((n, W))
    for j in range(n):
        for i in range(m):
            T[j, i] = M[lo + i, j]
        T[j, m + j] = 1.0
    T[n - 1, W - 1] = 1.0  # c = e_n >= 0, so the artificials start feasible
    basis = np.empty(n, np.int64)
    for j in range(n):
        basis[j] = m + j
    cost = np.zeros(m + n)
    for phase in range(2):
        if phase == 0:
            for i in range(m):
                cost[i] = 0.0
            for j in range(n):
                cost[m + j] = 1.0
        else:
            # drive artificials still basic (at level 0) out of the basis
            for r in range(n):
                if basis[r] >= m:
                    best = -1
                    bv = 0.0
                    for i in range(m):
                        v = abs(T[r, i])
                        if v > bv + PIVOT_EPS:
                            bv = v
                            best = i
                    if best < 0:
                        return False  # M^T rank deficient: unbounded primal direction
                    _pivot(T, r, best)
                    basis[r] = best
            for i in range(m):
                cost[i] = b[lo + i]
            for j in range(n):
                cost[m + j] = 0.0
        ncols = m + n if phase == 0 else m  # phase 2: artificials never re-enter
        cmax = 1.0
        for i in range(ncols):
            if abs(cost[i]) > cmax:
                cmax = abs(cost[i])
        it = 0
        while True:
            # reduced costs d_k = cost_k - cost_B . T[:, k]
            enter = -1
            dbest = -PIVOT_EPS * cmax
            for k in range(ncols):
                isb = False
                for r in range(n):
                    if basis[r] == k:
                        isb = True
                        break
                if isb:
                    continue
                d = cost[k]
                for r in range(n):
                    d -= cost[basis[r]] * T[r, k]
                if it >= BLAND_AFTER:
                    if d < -PIVOT_EPS * cmax:
                        enter = k
                        break
                elif d < dbest:
                    dbest = d
                    enter = k
            if enter < 0:
                break
            # ratio test (lowest basis index on ties: Bland-compatible)
            leave = -1
            best = np.inf
            for r in range(n):
                a = T[r, enter]
                if a > PIVOT_EPS:
                    t = T[r, W - 1] / a
                    if t < best - RATIO_TIE or (t <= best + RATIO_TIE and leave >= 0
                                                and basis[r] < basis[leave]):
                        best = t
                        leave = r
            if leave < 0:
                return False  # dual unbounded: cannot happen with a free radius
            _pivot(T, leave, enter)
            basis[leave] = enter
            it += 1
            if it > MAX_ITER:
                return False
        if phase == 0:
            infeas = 0.0
            for r in range(n):
                if basis[r] >= m:
                    infeas += T[r, W - 1]
            if infeas > CERT_GAP_REL:
                return False  # dual infeasible: primal unbounded
    # primal point: the n basic rows are tight, M_B x = b_B (Gaussian elimination, partial
    # pivoting)
    B = np.empty((n, n + 1))
    for r in range(n):
        for j in range(n):
            B[r, j] = M[lo + basis[r], j]
        B[r, n] = b[lo + basis[r]]
    for c in range(n):
        if not _partial_pivot(B, c, n):
            return False
        for r in range(c + 1, n):
            f = B[r, c] / B[c, c]
            for k in range(c, n + 1):
                B[r, k] -= f * B[c, k]
    x = np.empty(n)
    for c in range(n - 1, -1, -1):
        s = B[c, n]
        for k in range(c + 1, n):
            s -= B[c, k] * x[k]
        x[c] = s / B[c, c]
    # certificate: primal feasibility, dual feasibility (y >= 0, M^T y = e_n), zero gap
    feas = CERT_FEAS_REL * scale
    for i in range(lo, hi):
        s = -b[i]
        for j in range(n):
            s += M[i, j] * x[j]
        if s > feas:
            return False
    dual_val = 0.0
    res = np.zeros(n)
    for r in range(n):
        y = T[r, W - 1]
        if y < -feas:
            return False
        i = lo + basis[r]
        dual_val += y * b[i]
        for j in range(n):
            res[j] += y * M[i, j]
    res[n - 1] -= 1.0
    for j in range(n):
        if abs(res[j]) > CERT_GAP_REL * scale:
            return False
    if abs(dual_val - x[n - 1]) > CERT_GAP_REL * scale:
        return False
    for j in range(n):
        X[j] = x[j]
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _solve_blocks(M, b, starts, X, ok):  # pragma: no cover - compiled
    for i in range(len(starts) - 1):
        ok[i] = solve_block(M, b, X[i], starts[i], starts[i + 1])


def solve_max_last(M: FloatArray, b: FloatArray, starts: NDArray[np.intp]
                   ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Maximise the last variable of each block ``{M[s:e] x <= b[s:e]}``, x free.

    Parameters
    ----------
    M : (N, n) ndarray
        Rows of all blocks, stacked (for the Chebyshev LP: ``[A, ||a_i||]``).
    b : (N,) ndarray
    starts : (k + 1,) int ndarray
        Block i is rows ``starts[i]:starts[i + 1]``.

    Returns
    -------
    X : (k, n) ndarray
        The certified optimal points (NaN rows where ``ok`` is False).
    ok : (k,) bool ndarray
        Certified (see the module docstring); False blocks need another solver.
    """
    M = np.ascontiguousarray(M, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    st = np.ascontiguousarray(starts, dtype=np.int64)
    k = len(st) - 1
    X = np.full((k, M.shape[1]), np.nan)
    ok = np.zeros(k, np.bool_)
    if k > 0:
        _solve_blocks(M, b, st, X, ok)
    X[~ok] = np.nan
    return X, ok


#: Slack (× ``max(1, max |b|)``) within which a row counts as tight at a vertex when the
#: vertex enumeration (:func:`enumerate_vertices`) looks for the rows that enter a basis.
#: Numerical, for doubles (the merge grid of the vertices is ``VERTEX_MERGE_REL`` = 1e-10).
VERTEX_TIGHT_REL = 1e-11
#: Most bases the vertex enumeration visits before giving up (the caller then asks Qhull).
MAX_BASES = 20000


@njit(cache=True, nogil=True, error_model="numpy")
def _inverse_into(A, T, out):  # pragma: no cover - compiled
    """Gauss-Jordan inverse of A (n, n) with partial pivoting into ``out``, using the
    workspace T (n, 2n); False when a pivot is below PIVOT_EPS."""
    n = A.shape[0]
    for r in range(n):
        for c in range(n):
            T[r, c] = A[r, c]
            T[r, n + c] = 0.0
        T[r, n + r] = 1.0
    for c in range(n):
        if not _partial_pivot(T, c, n):
            return False
        piv = T[c, c]
        for k in range(2 * n):
            T[c, k] /= piv
        for r in range(n):
            if r != c and T[r, c] != 0.0:
                f = T[r, c]
                for k in range(2 * n):
                    T[r, k] -= f * T[c, k]
    for r in range(n):
        for c in range(n):
            out[r, c] = T[r, n + c]
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _basis_code(B, skip, extra, m, tmp):  # pragma: no cover - compiled
    """The code of the basis B with position ``skip`` replaced by row ``extra`` (skip = -1:
    B itself): its sorted row indices as digits in base m (insertion sort in ``tmp``)."""
    d = len(B)
    for i in range(d):
        tmp[i] = extra if i == skip else B[i]
    for i in range(1, d):
        v = tmp[i]
        k = i - 1
        while k >= 0 and tmp[k] > v:
            tmp[k + 1] = tmp[k]
            k -= 1
        tmp[k + 1] = v
    code = 0
    for i in range(d):
        code = code * m + tmp[i]
    return code


@njit(cache=True, nogil=True, error_model="numpy")
def _hash_add(table, key):  # pragma: no cover - compiled
    """Insert the non-negative ``key`` into the open-addressing set ``table`` (-1 = empty,
    length a power of two); False when it was there already."""
    mask = len(table) - 1
    h = ((key ^ (key >> 13)) * 2654435761) & mask  # Knuth; no overflow for codes < 2**32
    while True:
        k = table[h]
        if k == key:
            return False
        if k < 0:
            table[h] = key
            return True
        h = (h + 1) & mask


@njit(cache=True, nogil=True, error_model="numpy")
def enumerate_bases(A, b, x0):  # pragma: no cover - compiled
    """All feasible bases of the bounded polytope {A x <= b} (x0 strictly inside), by a
    search over basis pivots; (vertices (k, d), basis codes (k,), ok)."""
    m, d = A.shape
    empty = np.zeros((0, d))
    none = np.zeros(0, np.int64)
    if m < d + 1:
        return empty, none, False
    scale = 1.0
    for i in range(m):
        if abs(b[i]) > scale:
            scale = abs(b[i])
    eps = VERTEX_TIGHT_REL * scale
    # 1. from x0 to a vertex: move in the null space of the rows met so far
    x = x0.copy()
    B0 = np.empty(d, np.int64)
    Q = np.zeros((d, d))  # orthonormal basis of the met rows
    isact = np.zeros(m, np.bool_)
    for step in range(d):
        dv = np.zeros(d)
        found = False
        for trial in range(d + 1):
            g = np.zeros(d)
            if trial == 0:
                for j in range(d):
                    g[j] = 1.0 + GENERIC_STEP * j  # a fixed generic direction
            else:
                g[trial - 1] = 1.0
            nrm = _orthogonalise(Q, step, g)
            if nrm > NULL_DIRECTION_MIN:
                dv = g
                found = True
                break
        if not found:
            return empty, none, False
        tmin = np.inf
        jmin = -1
        for i in range(m):
            if isact[i]:
                continue
            ad = 0.0
            ax = 0.0
            for j in range(d):
                ad += A[i, j] * dv[j]
                ax += A[i, j] * x[j]
            if ad > PIVOT_EPS:
                t = (b[i] - ax) / ad
                if t < tmin:
                    tmin = t
                    jmin = i
        if jmin < 0:
            return empty, none, False  # unbounded
        for j in range(d):
            x[j] += tmin * dv[j]
        isact[jmin] = True
        B0[step] = jmin
        # orthonormalise the new row against Q
        g = A[jmin].copy()
        nrm = np.sqrt(_orthogonalise(Q, step, g))
        if nrm <= PIVOT_EPS:
            return empty, none, False
        for j in range(d):
            Q[step, j] = g[j] / nrm
    # 2. search over the feasible bases
    cap = 64  # doubled when full, up to MAX_BASES
    stack = np.empty((cap, d), np.int64)
    Vout = np.empty((cap, d))
    codes = np.empty(cap, np.int64)
    tmp = np.empty(d, np.int64)
    table = np.full(256, -1, np.int64)  # the bases seen (codes), grown at half full
    nseen = 1
    _hash_add(table, _basis_code(B0, -1, 0, m, tmp))
    stack[0] = B0
    top = 1
    nout = 0
    AB = np.empty((d, d))
    bB = np.empty(d)
    Binv = np.empty((d, d))
    work = np.empty((d, 2 * d))
    B = np.empty(d, np.int64)
    xv = np.empty(d)
    e = np.empty(d)
    s = np.empty(m)
    aes = np.empty(m)  # a_i . e of the current direction
    inb = np.zeros(m, np.bool_)
    while top > 0:
        top -= 1
        for r in range(d):
            B[r] = stack[top, r]
            for j in range(d):
                AB[r, j] = A[B[r], j]
            bB[r] = b[B[r]]
        if not _inverse_into(AB, work, Binv):
            return empty, none, False
        for r in range(d):
            xv[r] = 0.0
            for j in range(d):
                xv[r] += Binv[r, j] * bB[j]
        if nout >= cap:
            if cap >= MAX_BASES:
                return empty, none, False
            cap *= 2
            Vn = np.empty((cap, d))
            Vn[:nout] = Vout[:nout]
            Vout = Vn
            cn = np.empty(cap, np.int64)
            cn[:nout] = codes[:nout]
            codes = cn
        Vout[nout] = xv
        codes[nout] = _basis_code(B, -1, 0, m, tmp)
        nout += 1
        for i in range(m):
            inb[i] = False
            ax = 0.0
            for j in range(d):
                ax += A[i, j] * xv[j]
            s[i] = b[i] - ax
        for r in range(d):
            inb[B[r]] = True
        for r in range(d):
            for j in range(d):
                e[j] = -Binv[j, r]  # off row B[r], along the other d - 1 rows
            tmin = np.inf
            for i in range(m):
                if inb[i]:
                    continue
                ae = 0.0
                for j in range(d):
                    ae += A[i, j] * e[j]
                aes[i] = ae
                if ae > PIVOT_EPS:
                    t = max(s[i], 0.0) / ae
                    if t < tmin:
                        tmin = t
            if tmin == np.inf:
                return empty, none, False  # unbounded edge
            for i in range(m):
                if inb[i]:
                    continue
                ae = aes[i]
                if ae > PIVOT_EPS and max(s[i], 0.0) - tmin * ae <= eps:
                    c = _basis_code(B, r, i, m, tmp)
                    if 2 * (nseen + 1) > len(table):
                        grown = np.full(2 * len(table), -1, np.int64)
                        for k in table:
                            if k >= 0:
                                _hash_add(grown, k)
                        table = grown
                    if _hash_add(table, c):
                        nseen += 1
                        if top >= len(stack):
                            if len(stack) >= MAX_BASES:
                                return empty, none, False
                            sn = np.empty((2 * len(stack), d), np.int64)
                            sn[:top] = stack[:top]
                            stack = sn
                        for j in range(d):
                            stack[top, j] = B[j]
                        stack[top, r] = i
                        top += 1
    return Vout[:nout].copy(), codes[:nout].copy(), True


@njit(cache=True, nogil=True, error_model="numpy")
def _key_less(key, codes, a, b):  # pragma: no cover - compiled
    """Whether row a of (key, codes) sorts before row b."""
    for j in range(key.shape[1]):
        if key[a, j] != key[b, j]:
            return key[a, j] < key[b, j]
    return codes[a] < codes[b]


@njit(cache=True, nogil=True, error_model="numpy")
def merge_copies(V, codes, merge_rel):  # pragma: no cover - compiled
    """The vertices V (one per basis) merged on the grid ``merge_rel × max(1, max |V|)`` and
    sorted by their grid key; of each group the copy of the lowest basis code is kept."""
    k, d = V.shape
    scale = 1.0
    for i in range(k):
        for j in range(d):
            if abs(V[i, j]) > scale:
                scale = abs(V[i, j])
    unit = scale * merge_rel
    key = np.empty((k, d), np.int64)
    for i in range(k):
        for j in range(d):
            key[i, j] = np.int64(np.rint(V[i, j] / unit))
    # insertion sort by (key, code): lexicographic on the grid key, the lowest basis code
    # first among equal keys (a hand-written loop: numba's sorts take seconds to compile)
    order = np.arange(k)
    for i in range(1, k):
        o = order[i]
        p = i - 1
        while p >= 0 and _key_less(key, codes, o, order[p]):
            order[p + 1] = order[p]
            p -= 1
        order[p + 1] = o
    first = np.zeros(k, np.bool_)
    n = 0
    for i in range(k):
        same = i > 0
        if same:
            for j in range(d):
                if key[order[i], j] != key[order[i - 1], j]:
                    same = False
                    break
        if not same:
            first[i] = True
            n += 1
    out = np.empty((n, d))
    q = 0
    for i in range(k):
        if first[i]:
            out[q] = V[order[i]]
            q += 1
    return out


def enumerate_vertices(A: FloatArray, b: FloatArray, interior: FloatArray
                       ) -> tuple[FloatArray, NDArray[np.int64]] | None:
    """Every feasible basis of the bounded polytope ``{A x <= b}`` and its vertex.

    Parameters
    ----------
    A : (m, d) ndarray
        Unit-normal rows.
    b : (m,) ndarray
    interior : (d,) ndarray
        A point strictly inside (the search starts there).

    Returns
    -------
    (V, codes) or None
        ``V[k]`` solves the d rows of basis k exactly (so it depends on the rows only, not on
        ``interior``); ``codes[k]`` numbers the basis (its sorted row indices in base m). A
        degenerate vertex appears once per basis. ``None`` when the search gave up (an
        unbounded set, a singular basis, more than :data:`MAX_BASES` bases).
    """
    V, codes, ok = enumerate_bases(np.ascontiguousarray(A, dtype=np.float64),
                              np.ascontiguousarray(b, dtype=np.float64),
                              np.ascontiguousarray(interior, dtype=np.float64))
    if not ok:
        return None
    return V, codes


def merged_vertices(A: FloatArray, b: FloatArray, interior: FloatArray,
                    merge_rel: float) -> FloatArray | None:
    """:func:`enumerate_vertices`, each vertex once: the copies of a vertex (one per basis)
    merged on the grid ``merge_rel × max(1, max |V|)`` (of a group, the copy of the lowest
    basis code), sorted lexicographically by grid key. ``None`` when the search gave up."""
    V, codes, ok = enumerate_bases(np.ascontiguousarray(A, dtype=np.float64),
                              np.ascontiguousarray(b, dtype=np.float64),
                              np.ascontiguousarray(interior, dtype=np.float64))
    if not ok:
        return None
    if len(V) == 0:
        return V
    return merge_copies(V, codes, float(merge_rel))
