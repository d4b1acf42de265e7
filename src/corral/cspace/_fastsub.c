/*
 * corral.cspace._fastsub -- the compiled subtraction step and piece construction of
 * corral.cspace.fastsub (a C extension built by setup.py).
 *
 * Method (fastsub.py's docstrings hold the full statement): for each flat piece, the vertex
 * sign tests against the obstacle rows G z <= f; when the piece is cut, the overlap LP, then per
 * cutting row (the one leaving most of the piece outside first) the candidate piece
 * {piece, -g_j z <= -f_j, g_p z <= f_p for the earlier cutting rows p}: its Chebyshev LP, its
 * vertices (the basis search) and its irredundant rows (tight at >= d vertices). Any LP the
 * kernel cannot certify, a radius within guard_rel of 0 or min_radius, or a basis search that
 * gives up makes the step give up (the caller redoes it in Python with HiGHS/Qhull), so every
 * decision is the Python path's. The LP and vertex kernels are smalllp_core.h's (shared with
 * corral.geometry._smalllp; included, so that geometry does not depend on cspace).
 *
 * Why hand-written C: see smalllp_core.h (thousands of tiny LPs and vertex searches per build).
 *
 * Entry points (called by fastsub.py only; arguments checked, the loops run without the GIL):
 *   set_params(...)  -- as corral.geometry._smalllp.set_params
 *   subtract(A, b, ra, V, va, C, R, G, f, feas, min_radius, rel_feas, guard_rel, merge_rel)
 *       -> ((A, b, ra, V, va, C, R) or None, n_lp)
 *   decompose(A, b, ra, V, va, C, R, obstacles, start, feas, min_radius, rel_feas, guard_rel,
 *             merge_rel) -> ((A, b, ra, V, va, C, R) or None, stop, n_lp)
 *       -- subtract's step for obstacles[start:] in turn (a task's whole decomposition in one
 *          call), up to the first step that gives up (stop) or leaves no piece
 *   make_piece(A, b, min_radius, feas, rel_feas, guard_rel, merge_rel)
 *       -> (keep, V, x, status)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_22_API_VERSION
#include <numpy/arrayobject.h>

#include "../geometry/smalllp_core.h"
#include "../geometry/ck_check.h"

/* The radius of an LP on rows b[:m] lies within guard_rel x max(1, max |b|) of 0 or of
   min_radius: HiGHS must decide it. */
static int fs_near_decision(const double *b, int64_t m, double radius, double guard_rel,
                            double min_radius)
{
    double scale = 1.0;
    for (int64_t q = 0; q < m; q++)
        if (fabs(b[q]) > scale)
            scale = fabs(b[q]);
    double g = guard_rel * scale;
    return fabs(radius) <= g || fabs(radius - min_radius) <= g;
}

typedef struct {
    ck_buf A, b, ra, V, va, C, R;             /* the new flat pieces */
    ck_buf Gn, lpM, lpb, x, smin, smax, cut, negfar, Am, bm, cen; /* scratch */
} fs_ws;

static void fs_ws_free(fs_ws *w)
{
    ck_buf *all[] = {&w->A, &w->b, &w->ra, &w->V, &w->va, &w->C, &w->R, &w->Gn, &w->lpM,
                     &w->lpb, &w->x, &w->smin, &w->smax, &w->cut, &w->negfar, &w->Am,
                     &w->bm, &w->cen};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++) {
        free(all[i]->p);
        all[i]->p = NULL;
        all[i]->cap = 0;
    }
}

static _Thread_local fs_ws TLS_FS;
static _Thread_local fs_ws TLS_FS2[2]; /* decompose's two generations of flat pieces */

typedef struct {
    int64_t na, nv, npc, nra, nlp;
} fs_counts;

/* Copy count doubles from src to buf at offset (growing buf). */
static int fs_put(ck_buf *buf, int64_t offset, const double *src, int64_t count)
{
    if (!ck_reserve(buf, (size_t)(offset + count) + 1, sizeof(double)))
        return 0;
    if (count > 0)
        memcpy(CK_D(*buf) + offset, src, sizeof(double) * (size_t)count);
    return 1;
}

static int fs_subtract(const double *A, const double *b, const int64_t *ra, const double *V,
                       const int64_t *va, const double *C, const double *R, int64_t n,
                       int64_t d, int64_t NA, const double *G, const double *f, int64_t r,
                       double feas, double min_radius, double rel_feas, double guard_rel,
                       double merge_rel, fs_ws *w, ck_ws *ws, fs_counts *o)
{
    const ck_params *P = &PARAMS;
    int64_t D = d + 1; /* LP columns: z and the radius */
    memset(o, 0, sizeof(*o));
    size_t nrows = (size_t)(NA + r + 1);
    if (!ck_reserve(&w->Gn, (size_t)r + 1, 8) || !ck_reserve(&w->lpM, nrows * (size_t)D, 8)
        || !ck_reserve(&w->lpb, nrows, 8) || !ck_reserve(&w->x, (size_t)D, 8)
        || !ck_reserve(&w->smin, (size_t)r + 1, 8) || !ck_reserve(&w->smax, (size_t)r + 1, 8)
        || !ck_reserve(&w->cut, (size_t)r + 1, 8) || !ck_reserve(&w->negfar, (size_t)r + 1, 8)
        || !ck_reserve(&w->Am, nrows * (size_t)d, 8) || !ck_reserve(&w->bm, nrows, 8)
        || !ck_reserve(&w->cen, (size_t)d, 8)
        || !ck_reserve(&w->ra, (size_t)(n * (r > 1 ? r : 1) + 2), 8)
        || !ck_reserve(&w->va, (size_t)(n * (r > 1 ? r : 1) + 2), 8))
        return CK_NOMEM;
    double *Gn = CK_D(w->Gn), *lpM = CK_D(w->lpM), *lpb = CK_D(w->lpb), *x = CK_D(w->x);
    double *smin = CK_D(w->smin), *smax = CK_D(w->smax), *negfar = CK_D(w->negfar);
    double *Am = CK_D(w->Am), *bm = CK_D(w->bm), *cen = CK_D(w->cen);
    int64_t *cut = CK_I(w->cut);
    int64_t *ora = CK_I(w->ra), *ova = CK_I(w->va);
    for (int64_t j = 0; j < r; j++) {
        double s2 = 0.0;
        for (int64_t k = 0; k < d; k++)
            s2 += G[j * d + k] * G[j * d + k];
        Gn[j] = sqrt(s2);
    }
    ora[0] = 0;
    ova[0] = 0;
    o->nra = 1;
    for (int64_t i = 0; i < n; i++) {
        int64_t lo = ra[i], hi = ra[i + 1], mp = hi - lo;
        int64_t vlo = va[i], vhi = va[i + 1], k = vhi - vlo;
        /* s[v, j] = V_v . g_j - f_j: > 0 outside row j. First whether some row has every
           vertex on its outer side (min_v s[v, j] >= -feas: the piece stays whole), row by
           row, leaving a row at its first vertex inside it (most pieces of a task are far
           from most obstacles: their separating row is found after a few dot products);
           then, for a piece that is not kept whole, min and max of every row as before. The
           same values s[v, j] and the same decisions as the full table. */
        int keep_whole = 0;
        for (int64_t j = 0; j < r && !keep_whole; j++) {
            keep_whole = 1;
            for (int64_t v = vlo; v < vhi; v++) {
                if (ck_dot(V + v * d, G + j * d, d) - f[j] < -feas) { /* (a NaN: as min) */
                    keep_whole = 0;
                    break;
                }
            }
        }
        int64_t ncut = 0;
        if (!keep_whole) {
            for (int64_t j = 0; j < r; j++) {
                smin[j] = INFINITY;
                smax[j] = -INFINITY;
            }
            for (int64_t v = vlo; v < vhi; v++) {
                for (int64_t j = 0; j < r; j++) {
                    double t = ck_dot(V + v * d, G + j * d, d) - f[j];
                    if (t < smin[j])
                        smin[j] = t;
                    if (t > smax[j])
                        smax[j] = t;
                }
            }
            for (int64_t j = 0; j < r; j++)
                if (smax[j] > feas)
                    ncut += 1;
        }
        if (!keep_whole && ncut == 0)
            continue; /* inside O */
        if (!keep_whole) {
            /* rows of the piece with their norms, once */
            for (int64_t q = 0; q < mp; q++) {
                double s2 = 0.0;
                for (int64_t c = 0; c < d; c++) {
                    lpM[q * D + c] = A[(lo + q) * d + c];
                    s2 += A[(lo + q) * d + c] * A[(lo + q) * d + c];
                }
                lpM[q * D + d] = sqrt(s2);
                lpb[q] = b[lo + q];
            }
            /* overlap test: rows of the piece and of O */
            for (int64_t j = 0; j < r; j++) {
                for (int64_t c = 0; c < d; c++)
                    lpM[(mp + j) * D + c] = G[j * d + c];
                lpM[(mp + j) * D + d] = Gn[j];
                lpb[mp + j] = f[j];
            }
            o->nlp += 1;
            int rc = ck_solve_block(lpM, D, lpb, x, 0, mp + r, ws, P);
            if (rc != CK_OK)
                return rc;
            if (fs_near_decision(lpb, mp + r, x[d], guard_rel, min_radius))
                return CK_GIVEUP;
            if (!(x[d] > min_radius))
                keep_whole = 1; /* a thin overlap: the piece stays whole */
        }
        if (keep_whole) {
            if (!fs_put(&w->A, o->na * d, A + lo * d, mp * d) || !fs_put(&w->b, o->na, b + lo, mp)
                || !fs_put(&w->V, o->nv * d, V + vlo * d, k * d)
                || !fs_put(&w->C, o->npc * d, C + i * d, d) || !fs_put(&w->R, o->npc, R + i, 1))
                return CK_NOMEM;
            o->na += mp;
            o->nv += k;
            o->npc += 1;
            ora[o->nra] = o->na; /* ra, va hold n max(1, r) + 2 offsets: never grown */
            ova[o->nra] = o->nv;
            o->nra += 1;
            continue;
        }
        /* cutting rows, the one leaving most of the piece outside first (steps of feas, ties
           in row order: a stable insertion sort) */
        int64_t q = 0;
        for (int64_t j = 0; j < r; j++) {
            if (smax[j] > feas) {
                cut[q] = j;
                negfar[q] = -rint(smax[j] / feas);
                q += 1;
            }
        }
        for (int64_t a = 1; a < ncut; a++) {
            int64_t cj = cut[a];
            double nf = negfar[a];
            int64_t p = a - 1;
            while (p >= 0 && negfar[p] > nf) {
                cut[p + 1] = cut[p];
                negfar[p + 1] = negfar[p];
                p -= 1;
            }
            cut[p + 1] = cj;
            negfar[p + 1] = nf;
        }
        for (int64_t ci = 0; ci < ncut; ci++) {
            int64_t j = cut[ci];
            /* rows: the piece's, -g_j, then g of the earlier cutting rows */
            for (int64_t c = 0; c < d; c++)
                lpM[mp * D + c] = -G[j * d + c];
            lpM[mp * D + d] = Gn[j];
            lpb[mp] = -f[j];
            for (int64_t p = 0; p < ci; p++) {
                int64_t jj = cut[p];
                for (int64_t c = 0; c < d; c++)
                    lpM[(mp + 1 + p) * D + c] = G[jj * d + c];
                lpM[(mp + 1 + p) * D + d] = Gn[jj];
                lpb[mp + 1 + p] = f[jj];
            }
            int64_t m = mp + 1 + ci;
            o->nlp += 1;
            int rc = ck_solve_block(lpM, D, lpb, x, 0, m, ws, P);
            if (rc != CK_OK)
                return rc;
            if (fs_near_decision(lpb, m, x[d], guard_rel, min_radius))
                return CK_GIVEUP;
            if (!(x[d] > min_radius))
                continue;
            for (int64_t qq = 0; qq < m; qq++) {
                for (int64_t c = 0; c < d; c++)
                    Am[qq * d + c] = lpM[qq * D + c];
                bm[qq] = lpb[qq];
            }
            for (int64_t c = 0; c < d; c++)
                cen[c] = x[c];
            int64_t nb = 0, kv = 0;
            rc = ck_enumerate_bases(Am, m, d, bm, cen, ws, &nb, P);
            if (rc != CK_OK)
                return rc;
            if (ck_merge_copies(CK_D(ws->eV), nb, d, CK_I(ws->ecodes), merge_rel, ws, &kv)
                != CK_OK)
                return CK_NOMEM;
            const double *Vm = CK_D(ws->mout);
            double thr = 1.0;
            for (int64_t qq = 0; qq < m; qq++)
                if (fabs(bm[qq]) > thr)
                    thr = fabs(bm[qq]);
            thr = ck_pymax(feas, rel_feas * thr);
            if (!ck_reserve(&w->A, (size_t)((o->na + m) * d) + 1, 8)
                || !ck_reserve(&w->b, (size_t)(o->na + m) + 1, 8))
                return CK_NOMEM;
            for (int64_t qq = 0; qq < m; qq++) {
                int64_t cnt = 0;
                for (int64_t v = 0; v < kv; v++) {
                    if (fabs(ck_dot(Vm + v * d, Am + qq * d, d) - bm[qq]) <= thr)
                        cnt += 1;
                }
                if (cnt >= d) {
                    memcpy(CK_D(w->A) + o->na * d, Am + qq * d, sizeof(double) * (size_t)d);
                    CK_D(w->b)[o->na] = bm[qq];
                    o->na += 1;
                }
            }
            if (!fs_put(&w->V, o->nv * d, Vm, kv * d) || !fs_put(&w->C, o->npc * d, cen, d)
                || !fs_put(&w->R, o->npc, x + d, 1))
                return CK_NOMEM;
            o->nv += kv;
            o->npc += 1;
            ora[o->nra] = o->na;
            ova[o->nra] = o->nv;
            o->nra += 1;
        }
    }
    return CK_OK;
}

/* The 7 arrays of the flat pieces in w (o's counts), new; NULL with an exception set. */
static PyObject *fs_flat_tuple(const fs_ws *w, const fs_counts *o, npy_intp d)
{
    PyObject *arr[7] = {ck_new_f64_2d(o->na, d, CK_D(w->A)),
                        ck_new_1d(o->na, CK_D(w->b), NPY_FLOAT64),
                        ck_new_1d(o->nra, CK_I(w->ra), NPY_INT64),
                        ck_new_f64_2d(o->nv, d, CK_D(w->V)),
                        ck_new_1d(o->nra, CK_I(w->va), NPY_INT64),
                        ck_new_f64_2d(o->npc, d, CK_D(w->C)),
                        ck_new_1d(o->npc, CK_D(w->R), NPY_FLOAT64)};
    PyObject *res = NULL;
    int good = 1;
    for (int i = 0; i < 7; i++)
        good = good && arr[i] != NULL;
    if (good)
        res = PyTuple_Pack(7, arr[0], arr[1], arr[2], arr[3], arr[4], arr[5], arr[6]);
    for (int i = 0; i < 7; i++)
        Py_XDECREF(arr[i]);
    return res;
}

/* One obstacle of decompose: its rows. */
typedef struct {
    const double *G, *f;
    int64_t r;
} fs_obstacle;

/* decompose's loop: the steps of obstacles ob[s0:nob] in turn, each on the previous one's
   pieces (the first on the input's), the pieces in the two workspaces w[0], w[1] by turns.
   Stops after a step that leaves no piece, or at a step that gives up (*stop = that step;
   its input is the last finished step's output, *cur, or the caller's input when *done is
   0). *stop = nob when every step ran. */
static int fs_decompose(const double *A, const double *b, const int64_t *ra, const double *V,
                        const int64_t *va, const double *C, const double *R, int64_t n,
                        int64_t d, int64_t NA, const fs_obstacle *ob, int64_t s0, int64_t nob,
                        double feas, double min_radius, double rel_feas, double guard_rel,
                        double merge_rel, fs_ws *w, ck_ws *ws, fs_counts *o, int *cur,
                        int64_t *done, int64_t *stop, int64_t *n_lp)
{
    *done = 0;
    *n_lp = 0;
    *cur = 1;
    for (int64_t s = s0; s < nob; s++) {
        int nxt = 1 - *cur;
        fs_counts oc;
        int rc = fs_subtract(A, b, ra, V, va, C, R, n, d, NA, ob[s].G, ob[s].f, ob[s].r, feas,
                             min_radius, rel_feas, guard_rel, merge_rel, &w[nxt], ws, &oc);
        *n_lp += oc.nlp;
        if (rc == CK_NOMEM)
            return rc;
        if (rc == CK_GIVEUP) {
            *stop = s;
            return CK_OK;
        }
        *cur = nxt;
        *o = oc;
        *done += 1;
        if (oc.npc == 0) {
            *stop = nob;
            return CK_OK;
        }
        /* the next step reads this one's pieces */
        A = CK_D(w[nxt].A);
        b = CK_D(w[nxt].b);
        ra = CK_I(w[nxt].ra);
        V = CK_D(w[nxt].V);
        va = CK_I(w[nxt].va);
        C = CK_D(w[nxt].C);
        R = CK_D(w[nxt].R);
        n = oc.npc;
        NA = oc.na;
    }
    *stop = nob;
    return CK_OK;
}

/* decompose(A, b, ra, V, va, C, R, obstacles, start, feas, min_radius, rel_feas, guard_rel,
   merge_rel) -> (flat or None, stop, n_lp): fs_decompose on obstacles[start:] (a sequence of
   (G, f) pairs); flat: the pieces after the last step that ran (None when none did: the
   input's), stop: the step that gave up, len(obstacles) when none did. */
static PyObject *py_decompose(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oA, *ob, *ora, *oV, *ova, *oC, *oR, *oobs;
    Py_ssize_t start;
    double feas, min_radius, rel_feas, guard_rel, merge_rel;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnddddd", &oA, &ob, &ora, &oV, &ova, &oC, &oR, &oobs,
                          &start, &feas, &min_radius, &rel_feas, &guard_rel, &merge_rel))
        return NULL;
    if (!ck_params_ready(&PARAMS))
        return NULL;
    PyArrayObject *A, *b, *ra, *V, *va, *C, *R;
    if (!(A = ck_array(oA, "A", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0))
        || !(ra = ck_array(ora, "ra", NPY_INT64, 1, 0))
        || !(V = ck_array(oV, "V", NPY_FLOAT64, 2, 0))
        || !(va = ck_array(ova, "va", NPY_INT64, 1, 0))
        || !(C = ck_array(oC, "C", NPY_FLOAT64, 2, 0))
        || !(R = ck_array(oR, "R", NPY_FLOAT64, 1, 0)))
        return NULL;
    npy_intp NA = PyArray_DIM(A, 0), d = PyArray_DIM(A, 1), NV = PyArray_DIM(V, 0);
    npy_intp n = PyArray_DIM(ra, 0) - 1;
    if (n < 0 || PyArray_DIM(va, 0) != n + 1)
        return ck_value_error("ra and va must both hold len(pieces) + 1 offsets");
    if (PyArray_DIM(b, 0) != NA || PyArray_DIM(V, 1) != d || PyArray_DIM(C, 0) != n
        || PyArray_DIM(C, 1) != d || PyArray_DIM(R, 0) != n || d < 1)
        return ck_value_error("flat pieces (A (N, d), b (N,), V (K, d), C (n, d), R (n,)) "
                              "do not match");
    const int64_t *rad = PyArray_DATA(ra), *vad = PyArray_DATA(va);
    if (!ck_check_starts(rad, n, NA, "ra") || !ck_check_starts(vad, n, NV, "va"))
        return NULL;
    PyObject *seq = PySequence_Fast(oobs, "obstacles must be a sequence of (G, f) pairs");
    if (!seq)
        return NULL;
    Py_ssize_t nob = PySequence_Fast_GET_SIZE(seq);
    if (start < 0 || start > nob) {
        Py_DECREF(seq);
        return ck_value_error("start must lie within [0, len(obstacles)]");
    }
    fs_obstacle *obs = malloc(sizeof(fs_obstacle) * (size_t)(nob + 1));
    if (!obs) {
        Py_DECREF(seq);
        return PyErr_NoMemory();
    }
    /* the obstacles' arrays, checked (borrowed: seq holds the pairs, the pairs the arrays) */
    for (Py_ssize_t s = 0; s < nob; s++) {
        PyObject *pair = PySequence_Fast_GET_ITEM(seq, s);
        PyArrayObject *G, *f;
        if (!PyTuple_Check(pair) || PyTuple_GET_SIZE(pair) != 2) {
            PyErr_SetString(PyExc_TypeError, "each obstacle must be a (G, f) tuple");
            goto fail;
        }
        if (!(G = ck_array(PyTuple_GET_ITEM(pair, 0), "G", NPY_FLOAT64, 2, 0))
            || !(f = ck_array(PyTuple_GET_ITEM(pair, 1), "f", NPY_FLOAT64, 1, 0)))
            goto fail;
        if (PyArray_DIM(G, 1) != d || PyArray_DIM(f, 0) != PyArray_DIM(G, 0)) {
            ck_value_error("an obstacle (G (r, d), f (r,)) does not match the pieces");
            goto fail;
        }
        obs[s].G = PyArray_DATA(G);
        obs[s].f = PyArray_DATA(f);
        obs[s].r = PyArray_DIM(G, 0);
    }
    fs_ws w[2] = {TLS_FS2[0], TLS_FS2[1]};
    ck_ws ws = TLS_WS;
    fs_counts o;
    memset(&o, 0, sizeof(o));
    int rc, cur = 1;
    int64_t done = 0, stop = nob, n_lp = 0;
    Py_BEGIN_ALLOW_THREADS
    rc = fs_decompose(PyArray_DATA(A), PyArray_DATA(b), rad, PyArray_DATA(V), vad,
                      PyArray_DATA(C), PyArray_DATA(R), n, d, NA, obs, start, nob, feas,
                      min_radius, rel_feas, guard_rel, merge_rel, w, &ws, &o, &cur, &done,
                      &stop, &n_lp);
    Py_END_ALLOW_THREADS
    TLS_WS = ws;
    TLS_FS2[0] = w[0];
    TLS_FS2[1] = w[1];
    free(obs);
    Py_DECREF(seq);
    if (rc == CK_NOMEM)
        return PyErr_NoMemory();
    if (done == 0)
        return Py_BuildValue("(OLL)", Py_None, (long long)stop, (long long)n_lp);
    PyObject *flat = fs_flat_tuple(&w[cur], &o, d);
    if (!flat)
        return NULL;
    PyObject *res = Py_BuildValue("(OLL)", flat, (long long)stop, (long long)n_lp);
    Py_DECREF(flat);
    return res;
fail:
    free(obs);
    Py_DECREF(seq);
    return NULL;
}

static PyObject *py_subtract(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oA, *ob, *ora, *oV, *ova, *oC, *oR, *oG, *of;
    double feas, min_radius, rel_feas, guard_rel, merge_rel;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOddddd", &oA, &ob, &ora, &oV, &ova, &oC, &oR, &oG,
                          &of, &feas, &min_radius, &rel_feas, &guard_rel, &merge_rel))
        return NULL;
    if (!ck_params_ready(&PARAMS))
        return NULL;
    PyArrayObject *A, *b, *ra, *V, *va, *C, *R, *G, *f;
    if (!(A = ck_array(oA, "A", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0))
        || !(ra = ck_array(ora, "ra", NPY_INT64, 1, 0))
        || !(V = ck_array(oV, "V", NPY_FLOAT64, 2, 0))
        || !(va = ck_array(ova, "va", NPY_INT64, 1, 0))
        || !(C = ck_array(oC, "C", NPY_FLOAT64, 2, 0))
        || !(R = ck_array(oR, "R", NPY_FLOAT64, 1, 0))
        || !(G = ck_array(oG, "G", NPY_FLOAT64, 2, 0))
        || !(f = ck_array(of, "f", NPY_FLOAT64, 1, 0)))
        return NULL;
    npy_intp NA = PyArray_DIM(A, 0), d = PyArray_DIM(A, 1), NV = PyArray_DIM(V, 0);
    npy_intp n = PyArray_DIM(ra, 0) - 1, r = PyArray_DIM(G, 0);
    if (n < 0 || PyArray_DIM(va, 0) != n + 1)
        return ck_value_error("ra and va must both hold len(pieces) + 1 offsets");
    if (PyArray_DIM(b, 0) != NA || PyArray_DIM(V, 1) != d || PyArray_DIM(C, 0) != n
        || PyArray_DIM(C, 1) != d || PyArray_DIM(R, 0) != n || PyArray_DIM(G, 1) != d
        || PyArray_DIM(f, 0) != r || d < 1)
        return ck_value_error("flat pieces (A (N, d), b (N,), V (K, d), C (n, d), R (n,)) "
                              "and obstacle (G (r, d), f (r,)) do not match");
    const int64_t *rad = PyArray_DATA(ra), *vad = PyArray_DATA(va);
    if (!ck_check_starts(rad, n, NA, "ra") || !ck_check_starts(vad, n, NV, "va"))
        return NULL;
    fs_ws w = TLS_FS;
    ck_ws ws = TLS_WS;
    fs_counts o;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = fs_subtract(PyArray_DATA(A), PyArray_DATA(b), rad, PyArray_DATA(V), vad,
                     PyArray_DATA(C), PyArray_DATA(R), n, d, NA, PyArray_DATA(G),
                     PyArray_DATA(f), r, feas, min_radius, rel_feas, guard_rel, merge_rel, &w,
                     &ws, &o);
    Py_END_ALLOW_THREADS
    TLS_WS = ws;
    PyObject *res = NULL;
    if (rc == CK_NOMEM) {
        PyErr_NoMemory();
    } else if (rc == CK_GIVEUP) {
        res = Py_BuildValue("(OL)", Py_None, (long long)o.nlp);
    } else {
        PyObject *arr[7] = {ck_new_f64_2d(o.na, d, CK_D(w.A)),
                            ck_new_1d(o.na, CK_D(w.b), NPY_FLOAT64),
                            ck_new_1d(o.nra, CK_I(w.ra), NPY_INT64),
                            ck_new_f64_2d(o.nv, d, CK_D(w.V)),
                            ck_new_1d(o.nra, CK_I(w.va), NPY_INT64),
                            ck_new_f64_2d(o.npc, d, CK_D(w.C)),
                            ck_new_1d(o.npc, CK_D(w.R), NPY_FLOAT64)};
        int good = 1;
        for (int i = 0; i < 7; i++)
            good = good && arr[i] != NULL;
        if (good)
            res = Py_BuildValue("((OOOOOOO)L)", arr[0], arr[1], arr[2], arr[3], arr[4], arr[5],
                                arr[6], (long long)o.nlp);
        for (int i = 0; i < 7; i++)
            Py_XDECREF(arr[i]);
    }
    TLS_FS = w;
    return res;
}

/* LP, vertices and irredundant rows of {A z <= b}: status 0 = a piece, 1 = thinner than
   min_radius, 2 = given up. keep (m,), x (d + 1,), vertices in ws->mout (*kv rows). */
static int fs_make_piece(const double *A, const double *b, int64_t m, int64_t d,
                         double min_radius, double feas, double rel_feas, double guard_rel,
                         double merge_rel, double *M, double *x, npy_bool *keep, ck_ws *ws,
                         int64_t *kv, int *status)
{
    const ck_params *P = &PARAMS;
    int64_t D = d + 1;
    *kv = 0;
    for (int64_t q = 0; q < m; q++) {
        double s2 = 0.0;
        for (int64_t c = 0; c < d; c++) {
            M[q * D + c] = A[q * d + c];
            s2 += A[q * d + c] * A[q * d + c];
        }
        M[q * D + d] = sqrt(s2);
        keep[q] = 0;
    }
    *status = 2;
    int rc = ck_solve_block(M, D, b, x, 0, m, ws, P);
    if (rc != CK_OK)
        return rc;
    double scale = 1.0;
    for (int64_t q = 0; q < m; q++)
        if (fabs(b[q]) > scale)
            scale = fabs(b[q]);
    double g = guard_rel * scale;
    if (fabs(x[d]) <= g || fabs(x[d] - min_radius) <= g)
        return CK_OK;
    if (!(x[d] > min_radius)) {
        *status = 1;
        return CK_OK;
    }
    int64_t nb = 0;
    rc = ck_enumerate_bases(A, m, d, b, x, ws, &nb, P); /* x[:d]: the centre */
    if (rc == CK_NOMEM)
        return rc;
    if (rc != CK_OK)
        return CK_OK;
    if (ck_merge_copies(CK_D(ws->eV), nb, d, CK_I(ws->ecodes), merge_rel, ws, kv) != CK_OK)
        return CK_NOMEM;
    const double *Vm = CK_D(ws->mout);
    double thr = ck_pymax(feas, rel_feas * scale);
    for (int64_t q = 0; q < m; q++) {
        int64_t cnt = 0;
        for (int64_t v = 0; v < *kv; v++) {
            if (fabs(ck_dot(Vm + v * d, A + q * d, d) - b[q]) <= thr)
                cnt += 1;
        }
        keep[q] = cnt >= d;
    }
    *status = 0;
    return CK_OK;
}

static PyObject *py_make_piece(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oA, *ob;
    double min_radius, feas, rel_feas, guard_rel, merge_rel;
    if (!PyArg_ParseTuple(args, "OOddddd", &oA, &ob, &min_radius, &feas, &rel_feas, &guard_rel,
                          &merge_rel))
        return NULL;
    if (!ck_params_ready(&PARAMS))
        return NULL;
    PyArrayObject *A, *b;
    if (!(A = ck_array(oA, "A", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0)))
        return NULL;
    npy_intp m = PyArray_DIM(A, 0), d = PyArray_DIM(A, 1);
    if (PyArray_DIM(b, 0) != m || d < 1)
        return ck_value_error("A (m, d) and b (m,) do not match");
    npy_intp dk[1] = {m}, dx[1] = {d + 1};
    PyObject *keep = PyArray_ZEROS(1, dk, NPY_BOOL, 0);
    PyObject *x = PyArray_SimpleNew(1, dx, NPY_FLOAT64);
    double *M = calloc((size_t)(m * (d + 1) + 1), sizeof(double));
    if (!keep || !x || !M) {
        Py_XDECREF(keep);
        Py_XDECREF(x);
        free(M);
        return PyErr_NoMemory();
    }
    double *xd = PyArray_DATA((PyArrayObject *)x);
    for (npy_intp j = 0; j <= d; j++)
        xd[j] = NAN; /* stays NaN where the LP is not certified (status 2) */
    ck_ws ws = TLS_WS;
    int64_t kv = 0;
    int status = 2, rc;
    const double *Ad = PyArray_DATA(A), *bd = PyArray_DATA(b);
    npy_bool *kd = PyArray_DATA((PyArrayObject *)keep);
    Py_BEGIN_ALLOW_THREADS
    rc = fs_make_piece(Ad, bd, m, d, min_radius, feas, rel_feas, guard_rel, merge_rel, M, xd, kd,
                       &ws, &kv, &status);
    Py_END_ALLOW_THREADS
    free(M);
    PyObject *res = NULL;
    if (rc == CK_NOMEM) {
        PyErr_NoMemory();
    } else {
        PyObject *V = ck_new_f64_2d(status == 0 ? kv : 0, d, CK_D(ws.mout));
        if (V)
            res = Py_BuildValue("(OOOi)", keep, V, x, status);
        Py_XDECREF(V);
    }
    TLS_WS = ws;
    Py_DECREF(keep);
    Py_DECREF(x);
    return res;
}

static PyMethodDef METHODS[] = {
    {"set_params", py_set_params, METH_VARARGS, "as corral.geometry._smalllp.set_params"},
    {"subtract", py_subtract, METH_VARARGS,
     "subtract(A, b, ra, V, va, C, R, G, f, feas, min_radius, rel_feas, guard_rel, merge_rel)"
     " -> (flat or None, n_lp)"},
    {"decompose", py_decompose, METH_VARARGS,
     "decompose(A, b, ra, V, va, C, R, obstacles, start, feas, min_radius, rel_feas, guard_rel,"
     " merge_rel) -> (flat or None, stop, n_lp)"},
    {"make_piece", py_make_piece, METH_VARARGS,
     "make_piece(A, b, min_radius, feas, rel_feas, guard_rel, merge_rel)"
     " -> (keep, V, x, status)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_fastsub",
                                    "The compiled kernels of corral.cspace.fastsub.", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__fastsub(void)
{
    import_array();
    return PyModule_Create(&MODULE);
}
