"""The subtraction step of :mod:`corral.cspace.decompose`, compiled (numba, ``cache=True``).

:func:`subtract_flat` does what :func:`corral.cspace.decompose.subtract_all` does for a list
of pieces held as flat arrays, in one compiled call: the vertex-sign tests, the order of the
cutting rows, the overlap and candidate LPs (:mod:`corral.geometry.smalllp`'s certified
kernel), the vertices of the new pieces (the basis search) and their irredundant rows. It
gives up (``ok = False``) wherever the Python path would ask HiGHS (an LP the kernel cannot
certify, a radius near 0 or ``min_radius``) or Qhull (a basis search that gives up); the
caller then runs the Python path for that step, so every decision is the same.

Flat pieces: rows ``A[ra[i]:ra[i+1]]``, ``b[...]``; vertices ``V[va[i]:va[i+1]]``;
``C[i]`` the Chebyshev centre, ``R[i]`` the radius.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..geometry.smalllp import enumerate_bases, merge_copies, solve_block

__all__ = ["Flat", "subtract_flat", "make_piece_flat"]

#: Flat pieces: (A, b, ra, V, va, C, R), see the module docstring.
Flat = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64],
             NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]


@njit(cache=True, nogil=True, error_model="numpy")
def _near_decision(b, m, radius, guard_rel, min_radius):  # pragma: no cover - compiled
    """The radius of an LP on rows ``b[:m]`` lies within ``guard_rel × max(1, max |b|)`` of 0
    or of ``min_radius``: HiGHS must decide it (the fallback rule of the module notes)."""
    scale = 1.0
    for q in range(m):
        if abs(b[q]) > scale:
            scale = abs(b[q])
    g = guard_rel * scale
    return abs(radius) <= g or abs(radius - min_radius) <= g


@njit(cache=True, nogil=True, error_model="numpy")
def _grow2(buf, n, need):  # pragma: no cover - compiled
    if n + need <= buf.shape[0]:
        return buf
    cap = max(2 * buf.shape[0], n + need)
    out = np.empty((cap, buf.shape[1]))
    out[:n] = buf[:n]
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _grow1(buf, n, need):  # pragma: no cover - compiled
    if n + need <= buf.shape[0]:
        return buf
    cap = max(2 * buf.shape[0], n + need)
    out = np.empty(cap)
    out[:n] = buf[:n]
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def _subtract(A, b, ra, V, va, C, R, G, f, feas, min_radius, rel_feas, guard_rel,
              merge_rel):  # pragma: no cover - compiled
    n = len(ra) - 1
    r = G.shape[0]
    d = G.shape[1]
    Gn = np.empty(r)
    for j in range(r):
        s2 = 0.0
        for k in range(d):
            s2 += G[j, k] * G[j, k]
        Gn[j] = np.sqrt(s2)
    oA = np.empty((max(16, 2 * len(b)), d))
    ob = np.empty(oA.shape[0])
    ora = np.zeros(n * max(1, r) + 2, np.int64)  # piece starts (at most max(1, r) per piece)
    nra = 1
    oV = np.empty((max(16, 2 * V.shape[0]), d))
    ova = np.zeros(len(ora), np.int64)
    oC = np.empty((max(4, 2 * n), d))
    oR = np.empty(oC.shape[0])
    na = 0
    nv = 0
    npc = 0
    lpM = np.empty((len(b) + r + 1, d + 1))
    lpb = np.empty(len(b) + r + 1)
    x = np.empty(d + 1)
    nlp = 0
    for i in range(n):
        lo, hi = ra[i], ra[i + 1]
        mp = hi - lo
        vlo, vhi = va[i], va[i + 1]
        k = vhi - vlo
        # s[v, j] = V_v . g_j - f_j: > 0 outside row j
        smin = np.full(r, np.inf)
        smax = np.full(r, -np.inf)
        for v in range(vlo, vhi):
            for j in range(r):
                acc = 0.0
                for q in range(d):
                    acc += V[v, q] * G[j, q]
                t = acc - f[j]
                if t < smin[j]:
                    smin[j] = t
                if t > smax[j]:
                    smax[j] = t
        keep_whole = False
        for j in range(r):
            if smin[j] >= -feas:
                keep_whole = True
                break
        ncut = 0
        for j in range(r):
            if smax[j] > feas:
                ncut += 1
        if not keep_whole and ncut == 0:
            continue  # inside O
        if not keep_whole:
            # rows of the piece with their norms, once
            for q in range(mp):
                s2 = 0.0
                for c in range(d):
                    lpM[q, c] = A[lo + q, c]
                    s2 += A[lo + q, c] * A[lo + q, c]
                lpM[q, d] = np.sqrt(s2)
                lpb[q] = b[lo + q]
            # overlap test: rows of the piece and of O
            for j in range(r):
                for c in range(d):
                    lpM[mp + j, c] = G[j, c]
                lpM[mp + j, d] = Gn[j]
                lpb[mp + j] = f[j]
            nlp += 1
            if not solve_block(lpM, lpb, x, 0, mp + r):
                return oA, ob, ora, oV, ova, oC, oR, nlp, False
            if _near_decision(lpb, mp + r, x[d], guard_rel, min_radius):
                return oA, ob, ora, oV, ova, oC, oR, nlp, False
            if not x[d] > min_radius:
                keep_whole = True  # a thin overlap: the piece stays whole
        if keep_whole:
            need = mp
            oA = _grow2(oA, na, need)
            ob = _grow1(ob, na, need)
            oA[na:na + mp] = A[lo:hi]
            ob[na:na + mp] = b[lo:hi]
            na += mp
            ora[nra] = na
            oV = _grow2(oV, nv, k)
            oV[nv:nv + k] = V[vlo:vhi]
            nv += k
            ova[nra] = nv
            nra += 1
            oC = _grow2(oC, npc, 1)
            oR = _grow1(oR, npc, 1)
            oC[npc] = C[i]
            oR[npc] = R[i]
            npc += 1
            continue
        # cutting rows, the one leaving most of the piece outside first (steps of feas,
        # ties in row order)
        cut = np.empty(ncut, np.int64)
        negfar = np.empty(ncut)
        q = 0
        for j in range(r):
            if smax[j] > feas:
                cut[q] = j
                negfar[q] = -np.rint(smax[j] / feas)
                q += 1
        for a in range(1, ncut):  # stable insertion sort on negfar (numba's sorts compile slowly)
            cj = cut[a]
            nf = negfar[a]
            p = a - 1
            while p >= 0 and negfar[p] > nf:
                cut[p + 1] = cut[p]
                negfar[p + 1] = negfar[p]
                p -= 1
            cut[p + 1] = cj
            negfar[p + 1] = nf
        for ci in range(ncut):
            j = cut[ci]
            # rows: the piece's, -g_j, then g of the earlier cutting rows
            for c in range(d):
                lpM[mp, c] = -G[j, c]
            lpM[mp, d] = Gn[j]
            lpb[mp] = -f[j]
            for p in range(ci):
                jj = cut[p]
                for c in range(d):
                    lpM[mp + 1 + p, c] = G[jj, c]
                lpM[mp + 1 + p, d] = Gn[jj]
                lpb[mp + 1 + p] = f[jj]
            m = mp + 1 + ci
            nlp += 1
            if not solve_block(lpM, lpb, x, 0, m):
                return oA, ob, ora, oV, ova, oC, oR, nlp, False
            if _near_decision(lpb, m, x[d], guard_rel, min_radius):
                return oA, ob, ora, oV, ova, oC, oR, nlp, False
            if not x[d] > min_radius:
                continue
            Am = lpM[:m, :d].copy()
            bm = lpb[:m].copy()
            cen = x[:d].copy()
            Vb, codes, good = enumerate_bases(Am, bm, cen)
            if not good:
                return oA, ob, ora, oV, ova, oC, oR, nlp, False
            Vm = merge_copies(Vb, codes, merge_rel)
            kv = Vm.shape[0]
            thr = 1.0
            for q in range(m):
                if abs(bm[q]) > thr:
                    thr = abs(bm[q])
            thr = max(feas, rel_feas * thr)
            oA = _grow2(oA, na, m)
            ob = _grow1(ob, na, m)
            for q in range(m):
                cnt = 0
                for v in range(kv):
                    acc = 0.0
                    for c in range(d):
                        acc += Vm[v, c] * Am[q, c]
                    if abs(acc - bm[q]) <= thr:
                        cnt += 1
                if cnt >= d:
                    oA[na] = Am[q]
                    ob[na] = bm[q]
                    na += 1
            ora[nra] = na
            oV = _grow2(oV, nv, kv)
            oV[nv:nv + kv] = Vm
            nv += kv
            ova[nra] = nv
            nra += 1
            oC = _grow2(oC, npc, 1)
            oR = _grow1(oR, npc, 1)
            oC[npc] = cen
            oR[npc] = x[d]
            npc += 1
    return (oA[:na].copy(), ob[:na].copy(), ora[:nra].copy(), oV[:nv].copy(),
            ova[:nra].copy(), oC[:npc].copy(), oR[:npc].copy(), nlp, True)


def subtract_flat(flat: Flat, G: NDArray[np.float64], f: NDArray[np.float64], *, feas: float,
                  min_radius: float, rel_feas: float, guard_rel: float, merge_rel: float
                  ) -> tuple[Flat | None, int]:
    """One subtraction step on flat pieces (see the module docstring).

    Returns
    -------
    flat, n_lp
        ``flat`` = (A, b, ra, V, va, C, R) of the new pieces, or ``None`` when the compiled
        path gives up (the caller runs :func:`corral.cspace.decompose.subtract_all`
        instead); ``n_lp`` the LPs it solved.
    """
    A, b, ra, V, va, C, R = flat
    out = _subtract(A, b, np.asarray(ra, np.int64), V, np.asarray(va, np.int64), C, R,
                    np.ascontiguousarray(G, dtype=np.float64),
                    np.ascontiguousarray(f, dtype=np.float64), float(feas), float(min_radius),
                    float(rel_feas), float(guard_rel), float(merge_rel))
    if not out[-1]:
        return None, int(out[-2])
    return out[:-2], int(out[-2])


@njit(cache=True, nogil=True, error_model="numpy")
def _make_piece(A, b, min_radius, feas, rel_feas, guard_rel,
                merge_rel):  # pragma: no cover - compiled
    """LP, vertices and irredundant rows of ``{A z <= b}``; status 0 = a piece, 1 = thinner
    than ``min_radius``, 2 = given up (the caller asks HiGHS or Qhull)."""
    m, d = A.shape
    M = np.empty((m, d + 1))
    for q in range(m):
        s2 = 0.0
        for c in range(d):
            M[q, c] = A[q, c]
            s2 += A[q, c] * A[q, c]
        M[q, d] = np.sqrt(s2)
    x = np.empty(d + 1)
    keep = np.zeros(m, np.bool_)
    V = np.zeros((0, d))
    if not solve_block(M, b, x, 0, m):
        return keep, V, x, 2
    scale = 1.0
    for q in range(m):
        if abs(b[q]) > scale:
            scale = abs(b[q])
    g = guard_rel * scale
    if abs(x[d]) <= g or abs(x[d] - min_radius) <= g:
        return keep, V, x, 2
    if not x[d] > min_radius:
        return keep, V, x, 1
    Vb, codes, good = enumerate_bases(A, b, x[:d].copy())
    if not good:
        return keep, V, x, 2
    V = merge_copies(Vb, codes, merge_rel)
    thr = max(feas, rel_feas * scale)
    for q in range(m):
        cnt = 0
        for v in range(V.shape[0]):
            acc = 0.0
            for c in range(d):
                acc += V[v, c] * A[q, c]
            if abs(acc - b[q]) <= thr:
                cnt += 1
        keep[q] = cnt >= d
    return keep, V, x, 0


def make_piece_flat(A: NDArray[np.float64], b: NDArray[np.float64], *, min_radius: float,
                    feas: float, rel_feas: float, guard_rel: float, merge_rel: float):
    """:func:`corral.cspace.decompose.make_piece`'s steps compiled.

    Returns
    -------
    (keep, V, x, status)
        ``keep`` the irredundant rows, ``V`` the vertices, ``x`` = (centre, radius); status
        0: a piece, 1: thinner than ``min_radius`` (decided), 2: given up (ask the Python
        path).
    """
    keep, V, x, status = _make_piece(np.ascontiguousarray(A, dtype=np.float64),
                                     np.ascontiguousarray(b, dtype=np.float64),
                                     float(min_radius), float(feas), float(rel_feas),
                                     float(guard_rel), float(merge_rel))
    return keep, V, x, int(status)
