/*
 * smalllp_core.h -- the small-LP kernel and the vertex search of corral.geometry.smalllp, in C.
 *
 * Included (static functions, no Python) by the two extension modules that use it:
 * corral/geometry/_smalllp.c (corral.geometry._smalllp) and corral/cspace/_fastsub.c
 * (corral.cspace._fastsub), so that the geometry layer does not depend on cspace.
 *
 * Why hand-written C: every cell and graph build solves thousands of LPs with n = 5 variables
 * and 10-60 rows and enumerates the vertices of thousands of 4-D polytopes. HiGHS spends
 * ~0.1-0.3 ms per LP in set-up and Qhull ~0.1 ms per polytope; no library solves or enumerates
 * at a few microseconds each, which is what these loops do.
 *
 * Method (the docstrings of smalllp.py hold the full statement):
 *  - ck_solve_block: maximise x[n-1] subject to M x <= b (rows lo:hi) through its dual
 *    min b.y s.t. M^T y = e_n, y >= 0, by a dense two-phase tableau simplex (Dantzig's rule,
 *    lowest index on ties, Bland's rule after bland_after iterations); the primal point solves
 *    the n basic rows (Gaussian elimination, partial pivoting); the answer is certified
 *    (primal feasibility, dual feasibility, zero gap) or reported as not certified.
 *  - ck_enumerate_bases: from an interior point to a vertex (moving in the null space of the
 *    rows met so far), then a depth-first search over basis pivots (one row leaves, each row
 *    tight at the end of the edge may enter), the bases seen kept in an open-addressing set of
 *    their codes (sorted row indices as digits in base m).
 *  - ck_merge_copies: vertices merged on a grid, sorted by grid key then basis code.
 *
 * Exactness: the operations are the ones of the former numba kernels (ea53f10), in the same order
 * (every sum accumulated left to right). Build with -ffp-contract=off (no FMA contraction) and
 * without -ffast-math (setup.py), so the answers are the same bit for bit. Where a loop runs
 * two entries at a time (ck_v2d) each entry still gets the scalar operations; where a value is
 * no longer computed (ck_inverse4's finished columns) nothing reads it; where a test moved
 * (every edge's ratio test before any edge's entering rows) it reads the same values and
 * decides in the same order; where d = 4 runs two or four rows at a time (ck_dense_edges2,
 * ck_dense_edges4 for AVX2 without FMA; A transposed) each lane gets the scalar operations of
 * its row, and the one value taken in another order (an edge's ratio-test minimum, per lane
 * then across lanes) can differ only in the sign of a zero, which no decision reads
 * (tests/test_smalllp.py holds the plain-Python statement of the vertex search and compares
 * visit order and vertices bit for bit, also on hostile d = 4 inputs for each of the paths,
 * and the two-lane path with the four-lane one).
 *
 * The tolerances are parameters (ck_params, set once from the Python constants of
 * corral.geometry.smalllp), not literals here.
 *
 * Memory: every buffer lives in a ck_ws workspace (grown with realloc, freed by the caller with
 * ck_ws_free); functions return CK_OK, CK_GIVEUP (the caller asks HiGHS/Qhull) or CK_NOMEM.
 */
#ifndef CORRAL_SMALLLP_CORE_H
#define CORRAL_SMALLLP_CORE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__) || defined(__x86_64__)
#include <immintrin.h> /* SSE2 (the x86-64 baseline) and, per function, AVX2 intrinsics */
#endif

#define CK_OK 1
#define CK_GIVEUP 0
#define CK_NOMEM (-1)

/* The vertex search for d = 4 (every search of the C-space build, m <= 20 rows there):
   its rows' pass in SIMD lanes with the rows that enter as the bits of one uint64 per edge
   for m <= CK_DENSE_M (the former compacted pass beyond), and its seen-set a bitmap over the
   basis codes (m^4 bits: 41 KiB at m = 24, cleared per search) for m <= CK_BITMAP_M (the
   hash set beyond). */
#define CK_DENSE_M 64
#ifndef CK_BITMAP_M
#define CK_BITMAP_M 24
#endif

typedef struct {
    double pivot_eps;          /* PIVOT_EPS */
    double ratio_tie;          /* RATIO_TIE */
    double cert_feas_rel;      /* CERT_FEAS_REL */
    double cert_gap_rel;       /* CERT_GAP_REL */
    double generic_step;       /* GENERIC_STEP */
    double null_direction_min; /* NULL_DIRECTION_MIN */
    double vertex_tight_rel;   /* VERTEX_TIGHT_REL */
    int64_t bland_after;       /* BLAND_AFTER */
    int64_t max_iter;          /* MAX_ITER */
    int64_t max_bases;         /* MAX_BASES */
    int set;                   /* 1 once set from Python */
} ck_params;

/* A growable buffer of doubles or int64s. */
typedef struct {
    void *p;
    size_t cap; /* elements */
} ck_buf;

static int ck_reserve(ck_buf *bf, size_t n, size_t elsize)
{
    if (n <= bf->cap)
        return 1;
    size_t cap = bf->cap ? bf->cap : 16;
    while (cap < n)
        cap *= 2;
    void *q = realloc(bf->p, cap * elsize);
    if (!q)
        return 0;
    bf->p = q;
    bf->cap = cap;
    return 1;
}

#define CK_D(bf) ((double *)(bf).p)
#define CK_I(bf) ((int64_t *)(bf).p)

/* Every buffer of one kernel call (one allocation each, reused across the call). */
typedef struct {
    /* solve_block */
    ck_buf T, cost, basis, B, x, res, isb, cB;
    /* enumerate_bases */
    ck_buf ex, eB0, eQ, eisact, edv, eg, estack, estc, eV, ecodes, etmp, etable, eAB, ebB, eBinv,
        ework, eB, exv, ee, es, eaes, einb, esB, ecrow, ecnt, etms, eoff, ebits, edAT, edb, edP,
        edAE, edoff, edK;
    size_t estack_rows, eV_rows, etable_len; /* logical sizes (len() of the former arrays) */
    /* merge_copies */
    ck_buf mkey, morder, mfirst, mout, mrec;
} ck_ws;

#define CK_NBUF(ws) (sizeof(ck_ws) / sizeof(ck_buf))

static void ck_ws_free(ck_ws *ws)
{
    ck_buf *all[] = {&ws->T, &ws->cost, &ws->cB, &ws->basis, &ws->B, &ws->x, &ws->res, &ws->isb, &ws->ex,
                     &ws->eB0, &ws->eQ, &ws->eisact, &ws->edv, &ws->eg, &ws->estack, &ws->estc, &ws->eV,
                     &ws->ecodes, &ws->etmp, &ws->etable, &ws->eAB, &ws->ebB, &ws->eBinv,
                     &ws->ework, &ws->eB, &ws->exv, &ws->ee, &ws->es, &ws->eaes, &ws->einb, &ws->esB,
                     &ws->ecrow, &ws->ecnt, &ws->etms, &ws->eoff, &ws->ebits, &ws->edAT,
                     &ws->edb, &ws->edP, &ws->edAE, &ws->edoff, &ws->edK,
                     &ws->mkey, &ws->morder, &ws->mfirst, &ws->mout, &ws->mrec};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) {
        free(all[i]->p);
        all[i]->p = NULL;
        all[i]->cap = 0;
    }
}

/* a . b accumulated from 0.0 left to right (the former kernels' order); d = 4 (every call of the
   C-space build) unrolled, the same operations. */
static inline double ck_dot(const double *a, const double *b, int64_t d)
{
    double s = 0.0;
    if (d == 4) {
        s += a[0] * b[0];
        s += a[1] * b[1];
        s += a[2] * b[2];
        s += a[3] * b[3];
        return s;
    }
    for (int64_t j = 0; j < d; j++)
        s += a[j] * b[j];
    return s;
}

/* Python's max(a, b) for floats: a unless b > a. */
static inline double ck_pymax(double a, double b) { return b > a ? b : a; }

/* Partial pivoting at column c of the first n rows of T (row stride w): swap into row c the
   row of rows c..n-1 with the largest |T[r, c]| (the first on ties); 0 when below pivot_eps. */
static inline int ck_partial_pivot(double *T, int64_t w, int64_t c, int64_t n, const ck_params *P)
{
    int64_t p = c;
    for (int64_t r = c + 1; r < n; r++)
        if (fabs(T[r * w + c]) > fabs(T[p * w + c]))
            p = r;
    if (fabs(T[p * w + c]) <= P->pivot_eps)
        return 0;
    if (p != c) {
        for (int64_t k = 0; k < w; k++) {
            double tmp = T[c * w + k];
            T[c * w + k] = T[p * w + k];
            T[p * w + k] = tmp;
        }
    }
    return 1;
}

/* Remove from g (length d) its components along the orthonormal rows Q[:k] (stride d), one
   after the other (Gram-Schmidt); return the squared norm of what is left. */
static inline double ck_orthogonalise(const double *Q, int64_t k, double *g, int64_t d)
{
    for (int64_t q = 0; q < k; q++) {
        double dot = 0.0;
        for (int64_t j = 0; j < d; j++)
            dot += Q[q * d + j] * g[j];
        for (int64_t j = 0; j < d; j++)
            g[j] -= dot * Q[q * d + j];
    }
    double nrm = 0.0;
    for (int64_t j = 0; j < d; j++)
        nrm += g[j] * g[j];
    return nrm;
}

/* Two doubles (a GCC/Clang vector extension: SSE2 on x86-64, NEON or scalar code elsewhere):
   element-wise IEEE operations, each lane the scalar expression's bits (no FMA contraction
   under setup.py's flags). */
typedef double ck_v2d __attribute__((vector_size(16)));
typedef int64_t ck_vi2 __attribute__((vector_size(16))); /* ck_v2d's lane masks */

/* v in both lanes (its bits: not 0.0 + v, which turns -0.0 into 0.0). */
static inline __attribute__((always_inline)) ck_v2d ck_v2set(double v) { return (ck_v2d){v, v}; }

/* Pivot the tableau T (n rows, W columns) on T[r, col]: two columns at a time (the same
   operation on each entry as one at a time: T[r, k] / piv, T[q, k] - f T[r, k]). */
static void ck_pivot(double *T, int64_t n, int64_t W, int64_t r, int64_t col)
{
    double piv = T[r * W + col];
    double *Tr = T + r * W;
    const ck_v2d pv = {piv, piv};
    int64_t k2 = W & ~(int64_t)1;
    for (int64_t k = 0; k < k2; k += 2) {
        ck_v2d v;
        memcpy(&v, Tr + k, sizeof(v));
        v /= pv;
        memcpy(Tr + k, &v, sizeof(v));
    }
    if (k2 < W)
        Tr[k2] /= piv;
    for (int64_t q = 0; q < n; q++) {
        double *Tq = T + q * W;
        if (q != r && Tq[col] != 0.0) {
            double f = Tq[col];
            const ck_v2d fv = {f, f};
            for (int64_t k = 0; k < k2; k += 2) {
                ck_v2d a, c;
                memcpy(&a, Tq + k, sizeof(a));
                memcpy(&c, Tr + k, sizeof(c));
                a -= fv * c;
                memcpy(Tq + k, &a, sizeof(a));
            }
            if (k2 < W)
                Tq[k2] -= f * Tr[k2];
        }
    }
}

/* The body of ck_solve_block (below), inlined into it for n = 5 and for any n. */
static inline __attribute__((always_inline)) int
ck_solve_block_n(const double *M, int64_t n, const double *b, double *X, int64_t lo, int64_t hi,
                 ck_ws *ws, const ck_params *P)
{
    int64_t m = hi - lo;
    if (m < n)
        return CK_GIVEUP;
    double scale = 1.0;
    for (int64_t i = lo; i < hi; i++)
        if (fabs(b[i]) > scale)
            scale = fabs(b[i]);
    /* tableau of the dual in standard form: n rows (M^T y = e_n), columns 0..m-1 the y's,
       m..m+n-1 the artificials, m+n the right-hand side */
    int64_t W = m + n + 1;
    if (!ck_reserve(&ws->T, (size_t)(n * W), sizeof(double))
        || !ck_reserve(&ws->cost, (size_t)(m + n), sizeof(double))
        || !ck_reserve(&ws->basis, (size_t)n, sizeof(int64_t))
        || !ck_reserve(&ws->B, (size_t)(n * (n + 1)), sizeof(double))
        || !ck_reserve(&ws->x, (size_t)n, sizeof(double))
        || !ck_reserve(&ws->res, (size_t)n, sizeof(double))
        || !ck_reserve(&ws->isb, (size_t)(m + n), 1)
        || !ck_reserve(&ws->cB, (size_t)n, sizeof(double)))
        return CK_NOMEM;
    double *T = CK_D(ws->T);
    double *cost = CK_D(ws->cost);
    int64_t *basis = CK_I(ws->basis);
    memset(T, 0, sizeof(double) * (size_t)(n * W));
    for (int64_t j = 0; j < n; j++) {
        for (int64_t i = 0; i < m; i++)
            T[j * W + i] = M[(lo + i) * n + j];
        T[j * W + m + j] = 1.0;
    }
    T[(n - 1) * W + W - 1] = 1.0; /* c = e_n >= 0: the artificials start feasible */
    char *isb = (char *)ws->isb.p; /* isb[k]: column k is basic (bookkeeping of basis[]) */
    memset(isb, 0, (size_t)(m + n));
    for (int64_t j = 0; j < n; j++) {
        basis[j] = m + j;
        isb[m + j] = 1;
    }
    memset(cost, 0, sizeof(double) * (size_t)(m + n));
    for (int phase = 0; phase < 2; phase++) {
        if (phase == 0) {
            for (int64_t i = 0; i < m; i++)
                cost[i] = 0.0;
            for (int64_t j = 0; j < n; j++)
                cost[m + j] = 1.0;
        } else {
            /* drive artificials still basic (at level 0) out of the basis */
            for (int64_t r = 0; r < n; r++) {
                if (basis[r] >= m) {
                    int64_t best = -1;
                    double bv = 0.0;
                    for (int64_t i = 0; i < m; i++) {
                        double v = fabs(T[r * W + i]);
                        if (v > bv + P->pivot_eps) {
                            bv = v;
                            best = i;
                        }
                    }
                    if (best < 0)
                        return CK_GIVEUP; /* M^T rank deficient: unbounded primal direction */
                    ck_pivot(T, n, W, r, best);
                    isb[basis[r]] = 0;
                    basis[r] = best;
                    isb[best] = 1;
                }
            }
            for (int64_t i = 0; i < m; i++)
                cost[i] = b[lo + i];
            for (int64_t j = 0; j < n; j++)
                cost[m + j] = 0.0;
        }
        int64_t ncols = phase == 0 ? m + n : m; /* phase 2: artificials never re-enter */
        double cmax = 1.0;
        for (int64_t i = 0; i < ncols; i++)
            if (fabs(cost[i]) > cmax)
                cmax = fabs(cost[i]);
        int64_t it = 0;
        double *cB = CK_D(ws->cB); /* cost[basis[r]], read once per iteration */
        for (;;) {
            for (int64_t r = 0; r < n; r++)
                cB[r] = cost[basis[r]];
            /* reduced costs d_k = cost_k - cost_B . T[:, k] */
            int64_t enter = -1;
            double dbest = -P->pivot_eps * cmax;
            for (int64_t k = 0; k < ncols; k++) {
                if (isb[k])
                    continue;
                double dk = cost[k];
                if (n == 5) { /* every LP of the C-space build: the same terms in order */
                    dk -= cB[0] * T[k];
                    dk -= cB[1] * T[W + k];
                    dk -= cB[2] * T[2 * W + k];
                    dk -= cB[3] * T[3 * W + k];
                    dk -= cB[4] * T[4 * W + k];
                } else {
                    for (int64_t r = 0; r < n; r++)
                        dk -= cB[r] * T[r * W + k];
                }
                if (it >= P->bland_after) {
                    if (dk < -P->pivot_eps * cmax) {
                        enter = k;
                        break;
                    }
                } else if (dk < dbest) {
                    dbest = dk;
                    enter = k;
                }
            }
            if (enter < 0)
                break;
            /* ratio test (lowest basis index on ties: Bland-compatible) */
            int64_t leave = -1;
            double best = INFINITY;
            for (int64_t r = 0; r < n; r++) {
                double a = T[r * W + enter];
                if (a > P->pivot_eps) {
                    double t = T[r * W + W - 1] / a;
                    if (t < best - P->ratio_tie
                        || (t <= best + P->ratio_tie && leave >= 0 && basis[r] < basis[leave])) {
                        best = t;
                        leave = r;
                    }
                }
            }
            if (leave < 0)
                return CK_GIVEUP; /* dual unbounded: cannot happen with a free radius */
            ck_pivot(T, n, W, leave, enter);
            isb[basis[leave]] = 0;
            basis[leave] = enter;
            isb[enter] = 1;
            it += 1;
            if (it > P->max_iter)
                return CK_GIVEUP;
        }
        if (phase == 0) {
            double infeas = 0.0;
            for (int64_t r = 0; r < n; r++)
                if (basis[r] >= m)
                    infeas += T[r * W + W - 1];
            if (infeas > P->cert_gap_rel)
                return CK_GIVEUP; /* dual infeasible: primal unbounded */
        }
    }
    /* primal point: the n basic rows are tight, M_B x = b_B (Gaussian elimination, partial
       pivoting) */
    double *B = CK_D(ws->B);
    int64_t w = n + 1;
    for (int64_t r = 0; r < n; r++) {
        for (int64_t j = 0; j < n; j++)
            B[r * w + j] = M[(lo + basis[r]) * n + j];
        B[r * w + n] = b[lo + basis[r]];
    }
    for (int64_t c = 0; c < n; c++) {
        if (!ck_partial_pivot(B, w, c, n, P))
            return CK_GIVEUP;
        for (int64_t r = c + 1; r < n; r++) {
            double f = B[r * w + c] / B[c * w + c];
            for (int64_t k = c; k < n + 1; k++)
                B[r * w + k] -= f * B[c * w + k];
        }
    }
    double *x = CK_D(ws->x);
    for (int64_t c = n - 1; c >= 0; c--) {
        double s = B[c * w + n];
        for (int64_t k = c + 1; k < n; k++)
            s -= B[c * w + k] * x[k];
        x[c] = s / B[c * w + c];
    }
    /* certificate: primal feasibility, dual feasibility (y >= 0, M^T y = e_n), zero gap */
    double feas = P->cert_feas_rel * scale;
    for (int64_t i = lo; i < hi; i++) {
        double s = -b[i];
        for (int64_t j = 0; j < n; j++)
            s += M[i * n + j] * x[j];
        if (s > feas)
            return CK_GIVEUP;
    }
    double dual_val = 0.0;
    double *res = CK_D(ws->res);
    for (int64_t j = 0; j < n; j++)
        res[j] = 0.0;
    for (int64_t r = 0; r < n; r++) {
        double y = T[r * W + W - 1];
        if (y < -feas)
            return CK_GIVEUP;
        int64_t i = lo + basis[r];
        dual_val += y * b[i];
        for (int64_t j = 0; j < n; j++)
            res[j] += y * M[i * n + j];
    }
    res[n - 1] -= 1.0;
    for (int64_t j = 0; j < n; j++)
        if (fabs(res[j]) > P->cert_gap_rel * scale)
            return CK_GIVEUP;
    if (fabs(dual_val - x[n - 1]) > P->cert_gap_rel * scale)
        return CK_GIVEUP;
    for (int64_t j = 0; j < n; j++)
        X[j] = x[j];
    return CK_OK;
}

/* One block: rows lo:hi of M (row stride n = number of variables) and b; the certified point
   into X (length n). CK_OK when certified, CK_GIVEUP when not, CK_NOMEM. */
static int ck_solve_block(const double *M, int64_t n, const double *b, double *X, int64_t lo,
                          int64_t hi, ck_ws *ws, const ck_params *P)
{
    if (n == 5)
        return ck_solve_block_n(M, 5, b, X, lo, hi, ws, P);
    return ck_solve_block_n(M, n, b, X, lo, hi, ws, P);
}

/* Gauss-Jordan inverse of A (n, n) with partial pivoting into out, workspace T (n, 2n). */
static inline int ck_inverse_into(const double *A, int64_t n, double *T, double *out,
                           const ck_params *P)
{
    int64_t w = 2 * n;
    for (int64_t r = 0; r < n; r++) {
        for (int64_t c = 0; c < n; c++) {
            T[r * w + c] = A[r * n + c];
            T[r * w + n + c] = 0.0;
        }
        T[r * w + n + r] = 1.0;
    }
    for (int64_t c = 0; c < n; c++) {
        if (!ck_partial_pivot(T, w, c, n, P))
            return 0;
        ck_pivot(T, n, w, c, c);  /* the same operations as the simplex's pivot */
    }
    for (int64_t r = 0; r < n; r++)
        for (int64_t c = 0; c < n; c++)
            out[r * n + c] = T[r * w + n + c];
    return 1;
}

/* ck_inverse_into for n = 4 (every basis of the C-space's vertex searches): the same
   operations on [A | I] (4 x 8, local, two columns to a ck_v2d), the rows swapped by pointer,
   except those whose result nobody reads: at pivot column c, the column pairs wholly <= c are
   skipped, and the columns <= c in the pairs kept (which partial pivoting and the later pivots
   never read again) get values nobody reads. A row whose entry at column c is 0.0 keeps its
   bits, as the former code that skipped it: it subtracts +0.0 (the product masked to zero
   bits), and x - (+0.0) is x bit for bit for every x (-0.0 included). Every value read later
   is the same bits as ck_inverse_into's. */
static inline __attribute__((always_inline)) int ck_inverse4(const double *A, double *out,
                                                             const ck_params *P)
{
    ck_v2d S[4][4];
    ck_v2d *T[4];
    for (int r = 0; r < 4; r++) {
        S[r][0] = (ck_v2d){A[r * 4 + 0], A[r * 4 + 1]};
        S[r][1] = (ck_v2d){A[r * 4 + 2], A[r * 4 + 3]};
        S[r][2] = (ck_v2d){r == 0 ? 1.0 : 0.0, r == 1 ? 1.0 : 0.0};
        S[r][3] = (ck_v2d){r == 2 ? 1.0 : 0.0, r == 3 ? 1.0 : 0.0};
        T[r] = S[r];
    }
    const ck_v2d zero = ck_v2set(0.0);
#define CK_INV_STEP(c)                                                                        \
    {                                                                                         \
        const int h = (c) >> 1, l = (c) & 1, k0 = ((c) + 1) >> 1;                             \
        int p = c;                                                                            \
        double best = fabs(T[c][h][l]);                                                      \
        for (int r = c + 1; r < 4; r++) {                                                     \
            const double v = fabs(T[r][h][l]);                                                \
            const int gt = v > best; /* the first largest: a select, not a branch */          \
            p = gt ? r : p;                                                                   \
            best = gt ? v : best;                                                             \
        }                                                                                     \
        if (best <= P->pivot_eps)                                                             \
            return 0;                                                                         \
        ck_v2d *tr = T[c];                                                                    \
        T[c] = T[p];                                                                          \
        T[p] = tr;                                                                            \
        ck_v2d *Tc = T[c];                                                                    \
        const double piv = Tc[h][l];                                                          \
        const ck_v2d pv = ck_v2set(piv);                                                      \
        for (int k = k0; k < 4; k++)                                                          \
            Tc[k] /= pv;                                                                      \
        for (int q = 0; q < 4; q++) {                                                         \
            if (q == c)                                                                       \
                continue;                                                                     \
            ck_v2d *Tq = T[q];                                                                \
            const ck_v2d fv = ck_v2set(Tq[h][l]);                                             \
            const ck_vi2 nz = fv != zero;                                                     \
            for (int k = k0; k < 4; k++)                                                      \
                Tq[k] -= (ck_v2d)((ck_vi2)(fv * Tc[k]) & nz);                                 \
        }                                                                                     \
    }
    CK_INV_STEP(0)
    CK_INV_STEP(1)
    CK_INV_STEP(2)
    CK_INV_STEP(3)
#undef CK_INV_STEP
    for (int r = 0; r < 4; r++)
        memcpy(out + r * 4, &T[r][2], 4 * sizeof(double));
    return 1;
}

/* Row indices a (length d) sorted ascending in place (insertion sort: a basis has d rows, 4 in
   the C-space, all distinct). */
static inline void ck_sort_rows(int64_t *a, int64_t d)
{
    for (int64_t i = 1; i < d; i++) {
        int64_t v = a[i];
        int64_t k = i - 1;
        while (k >= 0 && a[k] > v) {
            a[k + 1] = a[k];
            k -= 1;
        }
        a[k + 1] = v;
    }
}

/* The code of basis B (length d) with position skip replaced by row extra (skip = -1: B
   itself): its sorted row indices as digits in base m (insertion sort in tmp). */
static inline int64_t ck_basis_code(const int64_t *B, int64_t d, int64_t skip, int64_t extra,
                             int64_t m, int64_t *tmp)
{
    for (int64_t i = 0; i < d; i++)
        tmp[i] = i == skip ? extra : B[i];
    ck_sort_rows(tmp, d);
    int64_t code = 0;
    for (int64_t i = 0; i < d; i++)
        code = code * m + tmp[i];
    return code;
}

/* B (length d) sorted ascending into out. */
static inline __attribute__((always_inline)) void ck_sorted(const int64_t *B, int64_t d, int64_t *out)
{
    for (int64_t i = 0; i < d; i++)
        out[i] = B[i];
    ck_sort_rows(out, d);
}

/* ck_basis_code of the basis whose sorted rows are sB with row `leave` replaced by row
   `enter` (not in the basis): the same integer, by one pass over sB instead of a sort. */
static inline __attribute__((always_inline)) int64_t ck_swap_code(const int64_t *sB, int64_t d, int64_t leave, int64_t enter,
                            int64_t m)
{
    int64_t code = 0;
    int placed = 0;
    for (int64_t i = 0; i < d; i++) {
        int64_t v = sB[i];
        if (v == leave)
            continue;
        if (!placed && enter < v) {
            code = code * m + enter;
            placed = 1;
        }
        code = code * m + v;
    }
    if (!placed)
        code = code * m + enter;
    return code;
}

/* Insert the non-negative key into the open-addressing set table (-1 = empty, len a power of
   two); 0 when it was there already. Knuth's multiplicative hash, wrapping (unsigned). */
static inline __attribute__((always_inline)) int ck_hash_add(int64_t *table, size_t len,
                                                             int64_t key)
{
    uint64_t mask = (uint64_t)len - 1;
    uint64_t h = (((uint64_t)(key ^ (key >> 13))) * 2654435761ULL) & mask;
    for (;;) {
        int64_t k = table[h];
        if (k == key)
            return 0;
        if (k < 0) {
            table[h] = key;
            return 1;
        }
        h = (h + 1) & mask;
    }
}

/* The vertex search's per-basis pass over the rows for d = 4 (ck_enumerate_bases_d), L rows
   at a time in the lanes of VD (GCC/Clang vector extensions, VI its lane masks: all bits set
   where a comparison holds): ck_dense_edges2 (two lanes, SSE2 on x86-64) and, on x86-64 CPUs
   with AVX2, ck_dense_edges4 (four lanes, a separate function compiled for AVX2 but not FMA:
   every lane the same IEEE additions, multiplications and divisions as the scalar code, so the
   same bits; tests/test_smalllp.py compares both paths). AT (4 x mp) is A transposed,
   zero-padded to mp rows (a multiple of L), bp b zero-padded, offm -1 on the rows off the
   basis (0 on the basis' and the padding's), xv the vertex, e the edge directions (rows). Per
   row i: p_i = max(b_i - a_i . xv, 0) and a_i . e_r (each dot product accumulated from 0.0 in
   the order of ck_dot, so every lane gets the bits of the scalar code); the edge r approaches
   row i (dK) when a_i . e_r > pivot_eps and i is off the basis. Out: tms[r], the minimum over
   the approached rows of p_i / (a_i . e_r) (INFINITY if none), and hitm[r], the approached
   rows (bit i) with p_i - tms[r] (a_i . e_r) <= eps (the rows that may enter).

   The minimum is taken per lane and then across lanes, not in row order: the same value,
   except that a tie of +0.0 and -0.0 may give the other zero. Nothing reads that sign: tms[r]
   is compared with INFINITY and enters only p_i - tms[r] (a_i . e_r) <= eps, where a zero
   tms[r] of either sign gives p_i itself for p_i != 0 (or NaN for a non-finite product) and a
   zero for p_i = +-0, the same decision.

   MIN(t, tm) is t < tm ? t : tm per lane (minpd's definition), MASK the lanes' sign bits
   (movmskpd); a macro, so that the two widths share one text. */
#define CK_VLD(VT, p)                                                                         \
    __extension__({                                                                           \
        VT v_;                                                                                \
        memcpy(&v_, (p), sizeof(v_));                                                         \
        v_;                                                                                   \
    })
#define CK_VSET(VT, L, x)                                                                     \
    __extension__({                                                                           \
        VT r_;                                                                                \
        const double x_ = (x);                                                                \
        for (int l_ = 0; l_ < (L); l_++)                                                      \
            r_[l_] = x_; /* its bits (not 0.0 + x, which turns -0.0 into 0.0) */              \
        r_;                                                                                   \
    })
#define CK_VSEL(VD, VI, k, t, f) ((VD)(((VI)(t) & (k)) | ((VI)(f) & ~(k)))) /* t where k */
#define CK_DENSE_EDGES_BODY(VD, VI, L, MIN, MASK)                                             \
    {                                                                                         \
        const VD zero = CK_VSET(VD, L, 0.0), one = CK_VSET(VD, L, 1.0);                       \
        const VD pe = CK_VSET(VD, L, pivot_eps), ev = CK_VSET(VD, L, eps);                    \
        const VD inf = CK_VSET(VD, L, INFINITY);                                              \
        const VD x0 = CK_VSET(VD, L, xv[0]), x1 = CK_VSET(VD, L, xv[1]);                      \
        const VD x2 = CK_VSET(VD, L, xv[2]), x3 = CK_VSET(VD, L, xv[3]);                      \
        VD er[4][4];                                                                          \
        for (int r = 0; r < 4; r++)                                                           \
            for (int j = 0; j < 4; j++)                                                       \
                er[r][j] = CK_VSET(VD, L, e[r * 4 + j]);                                      \
        /* the ratio tests in the same pass: the quotient where the edge approaches (the      \
           denominator 1.0 elsewhere: no spurious division by zero), else INFINITY, which     \
           never replaces tm */                                                               \
        VD tm[4] = {inf, inf, inf, inf};                                                      \
        for (size_t i0 = 0; i0 < mp; i0 += (L)) {                                             \
            const VD a0 = CK_VLD(VD, AT + i0), a1 = CK_VLD(VD, AT + mp + i0);                 \
            const VD a2 = CK_VLD(VD, AT + 2 * mp + i0), a3 = CK_VLD(VD, AT + 3 * mp + i0);    \
            VD sx = zero;                                                                     \
            sx += a0 * x0;                                                                    \
            sx += a1 * x1;                                                                    \
            sx += a2 * x2;                                                                    \
            sx += a3 * x3;                                                                    \
            VD p = CK_VLD(VD, bp + i0) - sx;                                                  \
            p = CK_VSEL(VD, VI, zero > p, zero, p); /* ck_pymax(p, 0.0) */                    \
            memcpy(dP + i0, &p, sizeof(p));                                                   \
            const VI off = CK_VLD(VI, offm + i0);                                             \
            for (int r = 0; r < 4; r++) {                                                     \
                VD ae = zero;                                                                 \
                ae += a0 * er[r][0];                                                          \
                ae += a1 * er[r][1];                                                          \
                ae += a2 * er[r][2];                                                          \
                ae += a3 * er[r][3];                                                          \
                const VI k = (ae > pe) & off;                                                 \
                memcpy(dAE + (size_t)r * mp + i0, &ae, sizeof(ae));                           \
                memcpy(dK + (size_t)r * mp + i0, &k, sizeof(k));                              \
                const VD t = CK_VSEL(VD, VI, k, p / CK_VSEL(VD, VI, k, ae, one), inf);        \
                tm[r] = MIN(t, tm[r]);                                                        \
            }                                                                                 \
        }                                                                                     \
        VD tv[4];                                                                             \
        for (int r = 0; r < 4; r++) {                                                         \
            double t = tm[r][0];                                                              \
            for (int l = 1; l < (L); l++)                                                     \
                t = tm[r][l] < t ? tm[r][l] : t;                                              \
            tms[r] = t;                                                                       \
            tv[r] = CK_VSET(VD, L, t);                                                        \
        }                                                                                     \
        /* the entering rows */                                                               \
        for (size_t i0 = 0; i0 < mp; i0 += (L)) {                                             \
            const VD p = CK_VLD(VD, dP + i0);                                                 \
            for (int r = 0; r < 4; r++) {                                                     \
                const VI k = CK_VLD(VI, dK + (size_t)r * mp + i0);                            \
                const VD ae = CK_VLD(VD, dAE + (size_t)r * mp + i0);                          \
                const VI hit = k & (p - tv[r] * ae <= ev);                                    \
                hitm[r] |= (uint64_t)MASK(hit) << i0;                                         \
            }                                                                                 \
        }                                                                                     \
    }
#define CK_DENSE_EDGES_ARGS                                                                   \
    (const double *AT, const double *bp, const int64_t *offm, size_t mp, const double *xv,    \
     const double *e, double pivot_eps, double eps, double *dP, double *dAE, int64_t *dK,     \
     double *tms, uint64_t *hitm)

#if defined(__SSE2__)
#define CK_MIN2(t, tm) ((ck_v2d)_mm_min_pd((__m128d)(t), (__m128d)(tm)))
#define CK_MASK2(h) ((unsigned)_mm_movemask_pd((__m128d)(h)))
#else
#define CK_MIN2(t, tm) CK_VSEL(ck_v2d, ck_vi2, (t) < (tm), t, tm)
#define CK_MASK2(h) ((unsigned)(((h)[0] & 1) | (((h)[1] & 1) << 1)))
#endif
static inline __attribute__((always_inline)) void ck_dense_edges2 CK_DENSE_EDGES_ARGS
CK_DENSE_EDGES_BODY(ck_v2d, ck_vi2, 2, CK_MIN2, CK_MASK2)

#if defined(__GNUC__) && defined(__x86_64__)
#define CK_HAVE_AVX2_PATH 1
typedef double ck_v4d __attribute__((vector_size(32)));
typedef int64_t ck_vi4 __attribute__((vector_size(32)));
#define CK_MIN4(t, tm) ((ck_v4d)_mm256_min_pd((__m256d)(t), (__m256d)(tm)))
#define CK_MASK4(h) ((unsigned)_mm256_movemask_pd((__m256d)(h)))
/* not inlined: called from the default-target search (the AVX2 code stays in here) */
static __attribute__((target("avx2"), noinline)) void ck_dense_edges4 CK_DENSE_EDGES_ARGS
CK_DENSE_EDGES_BODY(ck_v4d, ck_vi4, 4, CK_MIN4, CK_MASK4)

/* Whether to run ck_dense_edges4: the CPU has AVX2 (and the OS its registers), unless the
   environment sets CORRAL_NO_AVX2 (the tests' way to compare the two paths). Decided once
   (threads that race to decide store the same value: relaxed atomics). */
static int ck_use_avx2(void)
{
    static int use = -1;
    int u = __atomic_load_n(&use, __ATOMIC_RELAXED);
    if (u < 0) {
        __builtin_cpu_init();
        u = __builtin_cpu_supports("avx2") && !getenv("CORRAL_NO_AVX2");
        __atomic_store_n(&use, u, __ATOMIC_RELAXED);
    }
    return u;
}
#else
#define CK_HAVE_AVX2_PATH 0
#endif

/* The body of ck_enumerate_bases (below), inlined into it twice: once with d = 4 (every
   search of the C-space build, so that the compiler unrolls the loops over d), once for any d.
   The same operations in the same order either way (no FP reassociation: setup.py's flags). */
static inline __attribute__((always_inline)) int
ck_enumerate_bases_d(const double *A, int64_t m, int64_t d, const double *b, const double *x0,
                     ck_ws *ws, int64_t *nout_p, const ck_params *P)
{
    *nout_p = 0;
    if (m < d + 1)
        return CK_GIVEUP;
    double scale = 1.0;
    for (int64_t i = 0; i < m; i++)
        if (fabs(b[i]) > scale)
            scale = fabs(b[i]);
    double eps = P->vertex_tight_rel * scale;
    size_t ud = (size_t)d, um = (size_t)m;
    if (!ck_reserve(&ws->ex, ud, 8) || !ck_reserve(&ws->eB0, ud, 8)
        || !ck_reserve(&ws->eQ, ud * ud, 8) || !ck_reserve(&ws->eisact, um, 1)
        || !ck_reserve(&ws->edv, ud, 8) || !ck_reserve(&ws->eg, ud, 8)
        || !ck_reserve(&ws->etmp, ud, 8) || !ck_reserve(&ws->eAB, ud * ud, 8)
        || !ck_reserve(&ws->ebB, ud, 8) || !ck_reserve(&ws->eBinv, ud * ud, 8)
        || !ck_reserve(&ws->ework, 2 * ud * ud, 8) || !ck_reserve(&ws->eB, ud, 8)
        || !ck_reserve(&ws->exv, ud, 8) || !ck_reserve(&ws->ee, ud * ud, 8)
        || !ck_reserve(&ws->es, um * ud, 8) || !ck_reserve(&ws->eaes, um * ud, 8)
        || !ck_reserve(&ws->esB, ud, 8) || !ck_reserve(&ws->ecrow, um * ud, 8)
        || !ck_reserve(&ws->ecnt, ud, 8)
        || !ck_reserve(&ws->etms, ud, 8) || !ck_reserve(&ws->einb, um, 1)
        || !ck_reserve(&ws->eoff, um, 8))
        return CK_NOMEM;
    double *x = CK_D(ws->ex);
    int64_t *B0 = CK_I(ws->eB0);
    double *Q = CK_D(ws->eQ);
    char *isact = (char *)ws->eisact.p;
    double *dv = CK_D(ws->edv);
    double *g = CK_D(ws->eg);
    memcpy(x, x0, sizeof(double) * ud);
    memset(Q, 0, sizeof(double) * ud * ud);
    memset(isact, 0, um);
    /* 1. from x0 to a vertex: move in the null space of the rows met so far */
    for (int64_t step = 0; step < d; step++) {
        int found = 0;
        for (int64_t trial = 0; trial < d + 1; trial++) {
            for (int64_t j = 0; j < d; j++)
                g[j] = 0.0;
            if (trial == 0) {
                for (int64_t j = 0; j < d; j++)
                    g[j] = 1.0 + P->generic_step * (double)j; /* a fixed generic direction */
            } else {
                g[trial - 1] = 1.0;
            }
            double nrm = ck_orthogonalise(Q, step, g, d);
            if (nrm > P->null_direction_min) {
                memcpy(dv, g, sizeof(double) * ud);
                found = 1;
                break;
            }
        }
        if (!found)
            return CK_GIVEUP;
        double tmin = INFINITY;
        int64_t jmin = -1;
        for (int64_t i = 0; i < m; i++) {
            if (isact[i])
                continue;
            double ad = 0.0, ax = 0.0;
            for (int64_t j = 0; j < d; j++) {
                ad += A[i * d + j] * dv[j];
                ax += A[i * d + j] * x[j];
            }
            if (ad > P->pivot_eps) {
                double t = (b[i] - ax) / ad;
                if (t < tmin) {
                    tmin = t;
                    jmin = i;
                }
            }
        }
        if (jmin < 0)
            return CK_GIVEUP; /* unbounded */
        for (int64_t j = 0; j < d; j++)
            x[j] += tmin * dv[j];
        isact[jmin] = 1;
        B0[step] = jmin;
        /* orthonormalise the new row against Q */
        memcpy(g, A + jmin * d, sizeof(double) * ud);
        double nrm = sqrt(ck_orthogonalise(Q, step, g, d));
        if (nrm <= P->pivot_eps)
            return CK_GIVEUP;
        for (int64_t j = 0; j < d; j++)
            Q[step * d + j] = g[j] / nrm;
    }
    /* 2. search over the feasible bases: the same capacities and limits as the former kernel
       (output and stack doubled from 64 up to max_bases, the seen-set at half full) */
    size_t cap = 64;
    ws->estack_rows = 64;
    ws->etable_len = 256;
    if (!ck_reserve(&ws->estack, ws->estack_rows * ud, 8)
        || !ck_reserve(&ws->estc, ws->estack_rows, 8) || !ck_reserve(&ws->eV, cap * ud, 8)
        || !ck_reserve(&ws->ecodes, cap, 8) || !ck_reserve(&ws->etable, ws->etable_len, 8))
        return CK_NOMEM;
    int64_t *tmp = CK_I(ws->etmp);
    int64_t *table = CK_I(ws->etable);
    int64_t nseen = 1;
    /* d = 4 and m <= CK_BITMAP_M: the seen-set as a bitmap over the codes (< m^4), cleared
       per search */
    uint64_t *bits = NULL;
    if (d == 4 && m <= CK_BITMAP_M) {
        size_t nw = ((size_t)(m * m * m * m) + 63) / 64;
        if (!ck_reserve(&ws->ebits, nw, 8))
            return CK_NOMEM;
        bits = (uint64_t *)ws->ebits.p;
        memset(bits, 0, nw * 8);
    } else {
        for (size_t i = 0; i < ws->etable_len; i++)
            table[i] = -1;
    }
    /* each basis on the stack with its code (pushed with the code its push computed: the
       same integer as ck_basis_code of the rows) */
    int64_t code0 = ck_basis_code(B0, d, -1, 0, m, tmp);
    if (bits)
        bits[code0 >> 6] |= (uint64_t)1 << (code0 & 63);
    else
        ck_hash_add(table, ws->etable_len, code0);
    memcpy(CK_I(ws->estack), B0, sizeof(int64_t) * ud);
    CK_I(ws->estc)[0] = code0;
    size_t top = 1;
    int64_t nout = 0;
    /* d = 4: the basis' small arrays as locals (kept in registers or on the stack, apart from
       the heap buffers the compiler must otherwise assume they alias) */
    double l_AB[16], l_bB[4], l_Binv[16], l_xv[4], l_e[16];
    double *AB = d == 4 ? l_AB : CK_D(ws->eAB), *bB = d == 4 ? l_bB : CK_D(ws->ebB);
    double *Binv = d == 4 ? l_Binv : CK_D(ws->eBinv);
    double *work = CK_D(ws->ework), *xv = d == 4 ? l_xv : CK_D(ws->exv);
    double *e = d == 4 ? l_e : CK_D(ws->ee);
    /* per edge r (row r of d x m): the rows it approaches, max(s_i, 0), a_i . e_r */
    double *cp = CK_D(ws->es), *cae = CK_D(ws->eaes);
    int64_t *crow = CK_I(ws->ecrow);
    /* per edge: the count of rows it approaches and its ratio test's minimum (locals for
       d <= 8, which the compiler keeps apart from the heap buffers) */
    int64_t ncl[8];
    double tml[8];
    int64_t *nc = d <= 8 ? ncl : CK_I(ws->ecnt);
    double *tms = d <= 8 ? tml : CK_D(ws->etms);
    int64_t *B = CK_I(ws->eB), *sB = CK_I(ws->esB);
    char *inb = (char *)ws->einb.p; /* the rows of the basis: set, read, cleared per basis */
    int64_t *offr = CK_I(ws->eoff); /* the rows off the basis, ascending */
    memset(inb, 0, um);
    const double pivot_eps = P->pivot_eps;
    /* d = 4 and m <= CK_DENSE_M (the bits of one row set per edge): the rows' pass in lanes
       (ck_dense_edges) over A transposed once here */
    const int dense = d == 4 && m <= CK_DENSE_M;
#if CK_HAVE_AVX2_PATH
    const int lanes4 = dense && ck_use_avx2();
#else
    const int lanes4 = 0;
#endif
    const size_t lanes = lanes4 ? 4 : 2;
    const size_t mp = (um + lanes - 1) / lanes * lanes;
    double *AT = NULL, *bp = NULL, *dP = NULL, *dAE = NULL;
    int64_t *offm = NULL, *dK = NULL;
    if (dense) {
        if (!ck_reserve(&ws->edAT, 4 * mp, 8) || !ck_reserve(&ws->edb, mp, 8)
            || !ck_reserve(&ws->edP, mp, 8) || !ck_reserve(&ws->edAE, 4 * mp, 8)
            || !ck_reserve(&ws->edoff, mp, 8) || !ck_reserve(&ws->edK, 4 * mp, 8))
            return CK_NOMEM;
        AT = CK_D(ws->edAT);
        bp = CK_D(ws->edb);
        dP = CK_D(ws->edP);
        dAE = CK_D(ws->edAE);
        offm = CK_I(ws->edoff);
        dK = CK_I(ws->edK);
        for (size_t i = 0; i < mp; i++) {
            for (size_t j = 0; j < 4; j++)
                AT[j * mp + i] = i < um ? A[i * 4 + j] : 0.0;
            bp[i] = i < um ? b[i] : 0.0;
            offm[i] = i < um ? -1 : 0;
        }
    }
    int64_t pw[5] = {0, 0, 0, 0, 0}; /* d = 4: pw[p] = m^(3 - p), the basis code's digits */
    if (d == 4) {
        pw[3] = 1;
        pw[2] = m;
        pw[1] = m * m;
        pw[0] = m * m * m;
    }
    while (top > 0) {
        top -= 1;
        int64_t *stack = CK_I(ws->estack);
        for (int64_t r = 0; r < d; r++) {
            B[r] = stack[top * ud + (size_t)r];
            for (int64_t j = 0; j < d; j++)
                AB[r * d + j] = A[B[r] * d + j];
            bB[r] = b[B[r]];
        }
        if (!(d == 4 ? ck_inverse4(AB, Binv, P) : ck_inverse_into(AB, d, work, Binv, P)))
            return CK_GIVEUP;
        for (int64_t r = 0; r < d; r++) {
            xv[r] = 0.0;
            for (int64_t j = 0; j < d; j++)
                xv[r] += Binv[r * d + j] * bB[j];
        }
        if ((size_t)nout >= cap) {
            if ((int64_t)cap >= P->max_bases)
                return CK_GIVEUP;
            cap *= 2;
            if (!ck_reserve(&ws->eV, cap * ud, 8) || !ck_reserve(&ws->ecodes, cap, 8))
                return CK_NOMEM;
        }
        memcpy(CK_D(ws->eV) + (size_t)nout * ud, xv, sizeof(double) * ud);
        CK_I(ws->ecodes)[nout] = CK_I(ws->estc)[top];
        nout += 1;
        /* the edge directions e_r = -Binv[:, r] (off row B[r], along the other d - 1 rows) as
           rows of e; for every row i off the basis its slack s_i = b_i - a_i . xv and
           a_i . e_r, all r at once (each dot product in the former order); per edge r, the rows
           that the edge approaches (a_i . e_r > pivot_eps) in row order, with max(s_i, 0) and
           a_i . e_r: the ratio test and the entering rows then read only those (the same
           values, compared in the same order as a pass over all rows) */
        for (int64_t r = 0; r < d; r++)
            for (int64_t j = 0; j < d; j++)
                e[r * d + j] = -Binv[j * d + r];
        uint64_t hitm[4] = {0, 0, 0, 0}; /* dense: per edge, the rows that enter (bit i) */
        if (dense) {
            for (int64_t r = 0; r < 4; r++)
                offm[B[r]] = 0;
            for (int64_t r = 0; r < 4; r++)
                nc[r] = 0;
#if CK_HAVE_AVX2_PATH
            if (lanes4)
                ck_dense_edges4(AT, bp, offm, mp, xv, e, pivot_eps, eps, dP, dAE, dK, tms, hitm);
            else
#endif
                ck_dense_edges2(AT, bp, offm, mp, xv, e, pivot_eps, eps, dP, dAE, dK, tms, hitm);
            for (int64_t r = 0; r < 4; r++)
                offm[B[r]] = -1;
        } else {
            for (int64_t r = 0; r < d; r++) {
                inb[B[r]] = 1;
                nc[r] = 0;
            }
            int64_t noff = 0;
            for (int64_t i = 0; i < m; i++) {
                offr[noff] = i;
                noff += !inb[i];
            }
            for (int64_t q = 0; q < noff; q++) {
                const int64_t i = offr[q];
                double pi = ck_pymax(b[i] - ck_dot(A + i * d, xv, d), 0.0);
                for (int64_t r = 0; r < d; r++) {
                    /* written at the next free slot always, kept (the count advanced) only when
                       the edge approaches row i: no branch to mispredict */
                    double ae = ck_dot(A + i * d, e + r * d, d);
                    int64_t k = r * m + nc[r];
                    crow[k] = i;
                    cae[k] = ae;
                    cp[k] = pi;
                    nc[r] += ae > pivot_eps;
                }
            }
            for (int64_t r = 0; r < d; r++)
                inb[B[r]] = 0;
            /* the ratio test of every edge first (the divisions of all edges back to back, not
               each waiting for the previous edge's entering rows); each edge's minimum over its
               rows in row order as before, and an unbounded edge still reported in edge order */
            for (int64_t r = 0; r < d; r++) {
                double tmin = INFINITY;
                const int64_t k0 = r * m, k1 = r * m + nc[r];
                for (int64_t k = k0; k < k1; k++) {
                    double t = cp[k] / cae[k];
                    tmin = t < tmin ? t : tmin;
                }
                tms[r] = tmin;
            }
        }
        /* the basis sorted once: the codes of its neighbours by one removal and insertion.
           d = 4: by rank (sB[rank r] = B[r]; the rows are distinct), and per edge the other
           three rows sorted (rem), so that a neighbour's code (ck_swap_code's integer) is a
           sum without branches */
        int64_t rank[4] = {0, 0, 0, 0};
        if (d == 4) {
            for (int r = 0; r < 4; r++) {
                rank[r] = (B[0] < B[r]) + (B[1] < B[r]) + (B[2] < B[r]) + (B[3] < B[r]);
                sB[rank[r]] = B[r];
            }
        } else {
            ck_sorted(B, d, sB);
        }
        for (int64_t r = 0; r < d; r++) {
            int64_t rem[3] = {0, 0, 0};
            if (d == 4) {
                for (int t = 0; t < 3; t++)
                    rem[t] = sB[t + (t >= rank[r])];
            }
            const int64_t k0 = r * m, k1 = r * m + nc[r];
            const double tmin = tms[r];
            if (tmin == INFINITY)
                return CK_GIVEUP; /* unbounded edge */
            uint64_t hm = hitm[r];
            int64_t k = k0;
            for (;;) {
                int64_t i;
                if (dense) {
                    if (!hm)
                        break;
                    i = (int64_t)__builtin_ctzll(hm); /* the rows in ascending order */
                    hm &= hm - 1;
                } else {
                    if (k >= k1)
                        break;
                    i = crow[k];
                    int tight = cp[k] - tmin * cae[k] <= eps;
                    k += 1;
                    if (!tight)
                        continue;
                }
                {
                    int64_t c;
                    if (d == 4) {
                        /* the digits in sorted order: rem[t] at position t + (rem[t] > i),
                           i after the rem[t] below it (all distinct: i is off the basis) */
                        int64_t g0 = rem[0] > i, g1 = rem[1] > i, g2 = rem[2] > i;
                        c = rem[0] * pw[g0] + rem[1] * pw[1 + g1] + rem[2] * pw[2 + g2]
                            + i * pw[3 - g0 - g1 - g2];
                    } else {
                        c = ck_swap_code(sB, d, B[r], i, m);
                    }
                    int isnew;
                    if (bits) {
                        /* d = 4, m^4 small: the seen-set as a bitmap over the codes (the same
                           membership as the hash set) */
                        uint64_t w = bits[c >> 6], bit = (uint64_t)1 << (c & 63);
                        isnew = !(w & bit);
                        bits[c >> 6] = w | bit;
                    } else {
                        if ((size_t)(2 * (nseen + 1)) > ws->etable_len) {
                            /* grow the seen-set: a new table of twice the length, old keys in
                               slot order (as before) */
                            size_t nl = 2 * ws->etable_len;
                            int64_t *grown = malloc(sizeof(int64_t) * nl);
                            if (!grown)
                                return CK_NOMEM;
                            for (size_t q = 0; q < nl; q++)
                                grown[q] = -1;
                            for (size_t q = 0; q < ws->etable_len; q++)
                                if (table[q] >= 0)
                                    ck_hash_add(grown, nl, table[q]);
                            free(ws->etable.p);
                            ws->etable.p = grown;
                            ws->etable.cap = nl;
                            ws->etable_len = nl;
                            table = grown;
                        }
                        isnew = ck_hash_add(table, ws->etable_len, c);
                    }
                    if (top >= ws->estack_rows) {
                        if (!isnew)
                            continue; /* no push, no room to write one */
                        if ((int64_t)ws->estack_rows >= P->max_bases)
                            return CK_GIVEUP;
                        ws->estack_rows *= 2;
                        if (!ck_reserve(&ws->estack, ws->estack_rows * ud, 8)
                            || !ck_reserve(&ws->estc, ws->estack_rows, 8))
                            return CK_NOMEM;
                    }
                    /* the neighbour written at the top always, pushed (top advanced) only when
                       new: no branch to mispredict */
                    int64_t *st = CK_I(ws->estack);
                    for (int64_t j = 0; j < d; j++)
                        st[top * ud + (size_t)j] = B[j];
                    st[top * ud + (size_t)r] = i;
                    CK_I(ws->estc)[top] = c;
                    nseen += isnew;
                    top += (size_t)isnew;
                }
            }
        }
    }
    *nout_p = nout;
    return CK_OK;
}

/* All feasible bases of the bounded polytope {A x <= b} (A (m, d), x0 strictly inside): the
   vertices into ws->eV (*nout rows of d) and their codes into ws->ecodes. */
static int ck_enumerate_bases(const double *A, int64_t m, int64_t d, const double *b,
                              const double *x0, ck_ws *ws, int64_t *nout_p,
                              const ck_params *P)
{
    if (d == 4)
        return ck_enumerate_bases_d(A, m, 4, b, x0, ws, nout_p, P);
    return ck_enumerate_bases_d(A, m, d, b, x0, ws, nout_p, P);
}

/* Whether row a of (key, codes) sorts before row b (key rows of d). */
static inline __attribute__((always_inline)) int
ck_key_less(const int64_t *key, int64_t d, const int64_t *codes, int64_t a, int64_t b)
{
    for (int64_t j = 0; j < d; j++)
        if (key[a * d + j] != key[b * d + j])
            return key[a * d + j] < key[b * d + j];
    return codes[a] < codes[b];
}

/* The body of ck_merge_copies (below), inlined into it for d = 4 and for any d. */
static inline __attribute__((always_inline)) int
ck_merge_copies_d(const double *V, int64_t k, int64_t d, const int64_t *codes, double merge_rel,
                  ck_ws *ws, int64_t *n_p)
{
    size_t uk = (size_t)k, ud = (size_t)d;
    *n_p = 0;
    if (!ck_reserve(&ws->mkey, uk * ud + 1, 8) || !ck_reserve(&ws->morder, uk + 1, 8)
        || !ck_reserve(&ws->mfirst, uk + 1, 1) || !ck_reserve(&ws->mout, uk * ud + 1, 8))
        return CK_NOMEM;
    double scale = 1.0;
    for (size_t i = 0; i < uk * ud; i++) {
        double a = fabs(V[i]);
        scale = a > scale ? a : scale;
    }
    double unit = scale * merge_rel;
    int64_t *key = CK_I(ws->mkey);
    for (size_t i = 0; i < uk * ud; i++)
        key[i] = (int64_t)rint(V[i] / unit);
    if (d == 4) {
        /* the same insertion sort on records (key, code, index) moved by value: no index
           indirection in the comparisons; the same order (the same comparisons, stable) */
        typedef struct {
            int64_t k0, k1, k2, k3, code, idx;
        } rec;
        if (!ck_reserve(&ws->mrec, uk + 1, sizeof(rec)))
            return CK_NOMEM;
        rec *R = (rec *)ws->mrec.p;
        for (int64_t i = 0; i < k; i++)
            R[i] = (rec){key[4 * i], key[4 * i + 1], key[4 * i + 2], key[4 * i + 3], codes[i], i};
        for (int64_t i = 1; i < k; i++) {
            rec o = R[i];
            int64_t p = i - 1;
            for (; p >= 0; p--) {
                const rec *q = &R[p];
                int less = o.k0 != q->k0   ? o.k0 < q->k0
                           : o.k1 != q->k1 ? o.k1 < q->k1
                           : o.k2 != q->k2 ? o.k2 < q->k2
                           : o.k3 != q->k3 ? o.k3 < q->k3
                                           : o.code < q->code;
                if (!less)
                    break;
                R[p + 1] = R[p];
            }
            R[p + 1] = o;
        }
        double *out = CK_D(ws->mout);
        int64_t n = 0;
        for (int64_t i = 0; i < k; i++) {
            if (i == 0 || R[i].k0 != R[i - 1].k0 || R[i].k1 != R[i - 1].k1
                || R[i].k2 != R[i - 1].k2 || R[i].k3 != R[i - 1].k3) {
                memcpy(out + (size_t)n * 4, V + (size_t)R[i].idx * 4, sizeof(double) * 4);
                n += 1;
            }
        }
        *n_p = n;
        return CK_OK;
    }
    /* insertion sort by (key, code): lexicographic on the grid key, the lowest basis code
       first among equal keys; stable and short (tens of vertices) */
    int64_t *order = CK_I(ws->morder);
    for (int64_t i = 0; i < k; i++)
        order[i] = i;
    for (int64_t i = 1; i < k; i++) {
        int64_t o = order[i];
        int64_t p = i - 1;
        while (p >= 0 && ck_key_less(key, d, codes, o, order[p])) {
            order[p + 1] = order[p];
            p -= 1;
        }
        order[p + 1] = o;
    }
    double *out = CK_D(ws->mout);
    int64_t n = 0;
    for (int64_t i = 0; i < k; i++) {
        int same = i > 0;
        if (same) {
            for (int64_t j = 0; j < d; j++) {
                if (key[order[i] * d + j] != key[order[i - 1] * d + j]) {
                    same = 0;
                    break;
                }
            }
        }
        if (!same) {
            memcpy(out + (size_t)n * ud, V + (size_t)order[i] * ud, sizeof(double) * ud);
            n += 1;
        }
    }
    *n_p = n;
    return CK_OK;
}

/* The vertices V (k, d; one per basis) merged on the grid merge_rel x max(1, max |V|) and
   sorted by grid key; of each group the copy of the lowest basis code. The result into
   ws->mout (*n_p rows of d). V must not alias ws->mout. (d = 4, every merge of the C-space
   build, inlined with the loops over d unrolled; the same operations.) */
static int ck_merge_copies(const double *V, int64_t k, int64_t d, const int64_t *codes,
                           double merge_rel, ck_ws *ws, int64_t *n_p)
{
    if (d == 4)
        return ck_merge_copies_d(V, k, 4, codes, merge_rel, ws, n_p);
    return ck_merge_copies_d(V, k, d, codes, merge_rel, ws, n_p);
}

#endif /* CORRAL_SMALLLP_CORE_H */
