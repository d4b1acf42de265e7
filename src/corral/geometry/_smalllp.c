/*
 * corral.geometry._smalllp -- the compiled kernels of corral.geometry.smalllp (a C extension
 * built by setup.py; the method is in smalllp_core.h and smalllp.py's docstrings).
 *
 * Entry points (called by smalllp.py only; every argument checked here, so that a wrong dtype,
 * shape or contiguity raises TypeError/ValueError instead of crashing):
 *   set_params(pivot_eps, ratio_tie, cert_feas_rel, cert_gap_rel, generic_step,
 *              null_direction_min, vertex_tight_rel, bland_after, max_iter, max_bases)
 *   solve_blocks(M, b, starts, X, ok) -> None          (X, ok written in place)
 *   enumerate_bases(A, b, x0) -> (V, codes, ok)
 *   merge_copies(V, codes, merge_rel) -> V merged
 *   lateral_regions(...), rotational_regions(...), exit_balls(...), edge_table(...),
 *   region_rows(...)
 *   (corral.planning.graph's
 *   exit regions; see the block comment above their code)
 * The loops run without the GIL.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_22_API_VERSION
#include <numpy/arrayobject.h>

#include "smalllp_core.h"
#include "ck_check.h"

static PyObject *py_solve_blocks(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oM, *ob, *os, *oX, *ook;
    if (!PyArg_ParseTuple(args, "OOOOO", &oM, &ob, &os, &oX, &ook))
        return NULL;
    if (!ck_params_ready(&PARAMS))
        return NULL;
    PyArrayObject *M, *b, *st, *X, *ok;
    if (!(M = ck_array(oM, "M", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0))
        || !(st = ck_array(os, "starts", NPY_INT64, 1, 0))
        || !(X = ck_array(oX, "X", NPY_FLOAT64, 2, 1))
        || !(ok = ck_array(ook, "ok", NPY_BOOL, 1, 1)))
        return NULL;
    npy_intp N = PyArray_DIM(M, 0), n = PyArray_DIM(M, 1);
    npy_intp k = PyArray_DIM(st, 0) - 1;
    if (PyArray_DIM(b, 0) != N)
        return ck_value_error("b must have one entry per row of M");
    if (k < 0 || PyArray_DIM(X, 0) != k || PyArray_DIM(X, 1) != n || PyArray_DIM(ok, 0) != k)
        return ck_value_error("X must be (len(starts) - 1, M.shape[1]) and ok (len(starts) - 1,)");
    const int64_t *s = (const int64_t *)PyArray_DATA(st);
    if (!ck_check_starts(s, k, N, "starts"))
        return NULL;
    const double *Md = PyArray_DATA(M), *bd = PyArray_DATA(b);
    double *Xd = PyArray_DATA(X);
    npy_bool *okd = PyArray_DATA(ok);
    ck_ws ws = TLS_WS;
    int nomem = 0;
    Py_BEGIN_ALLOW_THREADS
    for (npy_intp i = 0; i < k; i++) {
        int rc = ck_solve_block(Md, n, bd, Xd + i * n, s[i], s[i + 1], &ws, &PARAMS);
        if (rc == CK_NOMEM) {
            nomem = 1;
            break;
        }
        okd[i] = rc == CK_OK;
    }
    Py_END_ALLOW_THREADS
    TLS_WS = ws;
    if (nomem)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyObject *py_enumerate_bases(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oA, *ob, *ox;
    if (!PyArg_ParseTuple(args, "OOO", &oA, &ob, &ox))
        return NULL;
    if (!ck_params_ready(&PARAMS))
        return NULL;
    PyArrayObject *A, *b, *x0;
    if (!(A = ck_array(oA, "A", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0))
        || !(x0 = ck_array(ox, "x0", NPY_FLOAT64, 1, 0)))
        return NULL;
    npy_intp m = PyArray_DIM(A, 0), d = PyArray_DIM(A, 1);
    if (PyArray_DIM(b, 0) != m || PyArray_DIM(x0, 0) != d)
        return ck_value_error("A (m, d), b (m,) and x0 (d,) do not match");
    const double *Ad = PyArray_DATA(A), *bd = PyArray_DATA(b), *xd = PyArray_DATA(x0);
    ck_ws ws = TLS_WS;
    int64_t nout = 0;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ck_enumerate_bases(Ad, m, d, bd, xd, &ws, &nout, &PARAMS);
    Py_END_ALLOW_THREADS
    PyObject *res = NULL;
    if (rc == CK_NOMEM) {
        PyErr_NoMemory();
    } else {
        if (rc != CK_OK)
            nout = 0;
        PyObject *V = ck_new_f64_2d(nout, d, rc == CK_OK ? CK_D(ws.eV) : NULL);
        PyObject *codes = ck_new_1d(nout, rc == CK_OK ? CK_I(ws.ecodes) : NULL, NPY_INT64);
        if (V && codes)
            res = Py_BuildValue("(OOO)", V, codes, rc == CK_OK ? Py_True : Py_False);
        Py_XDECREF(V);
        Py_XDECREF(codes);
    }
    TLS_WS = ws;
    return res;
}

static PyObject *py_merge_copies(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oV, *oc;
    double merge_rel;
    if (!PyArg_ParseTuple(args, "OOd", &oV, &oc, &merge_rel))
        return NULL;
    PyArrayObject *V, *codes;
    if (!(V = ck_array(oV, "V", NPY_FLOAT64, 2, 0))
        || !(codes = ck_array(oc, "codes", NPY_INT64, 1, 0)))
        return NULL;
    npy_intp k = PyArray_DIM(V, 0), d = PyArray_DIM(V, 1);
    if (PyArray_DIM(codes, 0) != k)
        return ck_value_error("codes must have one entry per row of V");
    const double *Vd = PyArray_DATA(V);
    const int64_t *cd = PyArray_DATA(codes);
    ck_ws ws = TLS_WS;
    int64_t n = 0;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = ck_merge_copies(Vd, k, d, cd, merge_rel, &ws, &n);
    Py_END_ALLOW_THREADS
    PyObject *res = rc == CK_OK ? ck_new_f64_2d(n, d, CK_D(ws.mout)) : PyErr_NoMemory();
    TLS_WS = ws;
    return res;
}


/* ---------------------------------------------------------------------------------------
 * The exit regions of corral.planning.graph: one call per task of a full build and per
 * lateral_edges / rotational_edges call of a lazy build (candidate pairs, the pairs' region
 * rows, their Chebyshev LPs and the edge decision), and exit_balls, one region's ball
 * (eg_ball) for stacked regions, which the tests' oracle of the former NumPy path
 * (tests/graph_oracle.py) calls.
 *
 * Why hand-written: a lazy plan calls the graph once per new task on a few dozen cells; as
 * NumPy the call was ~100 array operations on arrays of a few rows (~0.5 ms whatever its
 * size), a tenth of the plan; a city map's full build spent most of its graph time on the
 * candidates, row gathers and the balls' set-up. No library fuses box sweeps, row matching
 * and thousands of 5-variable LPs.
 *
 * Exactness: every value is the one the former NumPy path (tests/graph_oracle.py) computes,
 * bit for bit: the same operations in the same order. NumPy's einsum over a contiguous axis
 * of 4 or 5 doubles sums in two accumulators (even and odd terms, each from 0.0, then added);
 * eg_dot4/eg_sq5 do the same (tests/test_graph_kernel.py compares both paths on hostile
 * inputs). Maxima propagate NaN as np.maximum does. Compiled without FMA contraction
 * (setup.py).
 * --------------------------------------------------------------------------------------- */

/* The decision constants of graph.py (named there), passed by each call. */
typedef struct {
    double feas;        /* tol.feas: lateral boxes' margin; an edge's centre within it */
    double length;      /* tol.length: offsets / length in the opposite-rows test */
    double opposite_sq; /* tolerance.opposite_rows(tol) ** 2 */
    double decide_at;   /* the radius compared with (tol.min_radius), m */
    double guard_rel;   /* hpoly.LP_DECISION_GUARD_REL */
    double band_at;     /* DECISION_BAND * decide_at */
    double centre_feas; /* CENTER_FEAS_SHARE * feas */
    double room_at;     /* EXIT_ROOM * feas: a lateral centre's least room on both sides, m */
} eg_params;

/* np.einsum("rd,rd->r") of two 4-vectors: accumulators of the even and odd terms. */
static inline double eg_dot4(const double *a, const double *b)
{
    double e = 0.0, o = 0.0;
    e += a[0] * b[0];
    o += a[1] * b[1];
    e += a[2] * b[2];
    o += a[3] * b[3];
    return 0.0 + (e + o);
}

/* The same for the squares of a 5-vector. */
static inline double eg_sq5(const double *d)
{
    double e = 0.0, o = 0.0;
    e += d[0] * d[0];
    o += d[1] * d[1];
    e += d[2] * d[2];
    o += d[3] * d[3];
    e += d[4] * d[4];
    return 0.0 + (e + o);
}

/* np.maximum(a, b) (NaN wins). */
static inline double eg_max(double a, double b) { return (a >= b || a != a) ? a : b; }
/* np.minimum(a, b) (NaN wins). */
static inline double eg_min(double a, double b) { return (a <= b || a != a) ? a : b; }

/* One exit region's ball as the oracle's _exit_balls_checked computes it before its HiGHS
   re-solves (graph._redone does those):
   the m rows (Ar, stride 4; br), inside the hyperplane N.z = off when N != NULL. X[5] gets the
   certified (centre, radius), NaN when not certified; *worst the centre's largest violation
   (graph._centre_violation). Returns 1 when the kernel's answer stands, 0 when HiGHS must
   re-solve the region (not certified, radius within the decision band, or a thick region's
   centre outside), CK_NOMEM. Mb ((m + 2) x 5) and rb (m + 2) are scratch. */
static int eg_ball(const double *Ar, const double *br, int64_t m, const double *N, double off,
                   double *Mb, double *rb, ck_ws *ws, const eg_params *E, double *X,
                   double *worst)
{
    int64_t size = m;
    if (N) {
        double nn = eg_dot4(N, N);
        for (int64_t r = 0; r < m; r++) {
            const double *a = Ar + 4 * r;
            double t = eg_dot4(a, N) / nn, p[4];
            for (int d = 0; d < 4; d++) {
                p[d] = a[d] - t * N[d];
                Mb[5 * r + d] = a[d];
            }
            Mb[5 * r + 4] = sqrt(eg_dot4(p, p));
            rb[r] = br[r];
        }
        for (int d = 0; d < 4; d++) {
            Mb[5 * m + d] = N[d];
            Mb[5 * (m + 1) + d] = -N[d];
        }
        Mb[5 * m + 4] = Mb[5 * (m + 1) + 4] = 0.0;
        rb[m] = off;
        rb[m + 1] = -off;
        size = m + 2;
    } else {
        for (int64_t r = 0; r < m; r++) {
            const double *a = Ar + 4 * r;
            for (int d = 0; d < 4; d++)
                Mb[5 * r + d] = a[d];
            Mb[5 * r + 4] = sqrt(eg_dot4(a, a));
            rb[r] = br[r];
        }
    }
    int rc = ck_solve_block(Mb, 5, rb, X, 0, size, ws, &PARAMS);
    if (rc == CK_NOMEM)
        return CK_NOMEM;
    int ok = rc == CK_OK;
    if (!ok)
        for (int d = 0; d < 5; d++)
            X[d] = NAN;
    double R = X[4];
    double big = size > 0 ? fabs(rb[0]) : NAN;
    for (int64_t r = 1; r < size; r++)
        big = eg_max(big, fabs(rb[r]));
    double guard = eg_min(E->guard_rel * eg_max(1.0, big), E->band_at);
    ok = ok && fabs(R - E->decide_at) > guard;
    double w = -INFINITY;
    if (m > 0) {
        w = eg_dot4(Ar, X) - br[0];
        for (int64_t r = 1; r < m; r++)
            w = eg_max(w, eg_dot4(Ar + 4 * r, X) - br[r]);
    }
    if (N)
        w = eg_max(w, fabs(eg_dot4(N, X) - off));
    *worst = w;
    return ok && !(R > E->decide_at && w > E->centre_feas);
}

/* The cells of one call: rows (A, b) and bounding box (the vertices' minimum and maximum). */
typedef struct {
    const double *A, *b;
    int64_t m, r0; /* r0: the first row's place in a call's flat row arrays */
    double lo[4], hi[4];
} eg_cell;

/* The cells of three lists (rows A (m, 4), b (m,), vertices (k >= 1, 4)) into c[0..n-1];
   0 with TypeError/ValueError set. The lists must stay alive while c is used. */
static int eg_cells(PyObject *As, PyObject *bs, PyObject *Vs, eg_cell *c, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        PyArrayObject *A, *b, *V;
        if (!(A = ck_array(PyList_GET_ITEM(As, i), "A", NPY_FLOAT64, 2, 0))
            || !(b = ck_array(PyList_GET_ITEM(bs, i), "b", NPY_FLOAT64, 1, 0))
            || !(V = ck_array(PyList_GET_ITEM(Vs, i), "vertices", NPY_FLOAT64, 2, 0)))
            return 0;
        npy_intp m = PyArray_DIM(A, 0), k = PyArray_DIM(V, 0);
        if (PyArray_DIM(A, 1) != 4 || PyArray_DIM(b, 0) != m || PyArray_DIM(V, 1) != 4 || k < 1) {
            ck_value_error("a cell needs rows A (m, 4), b (m,) and vertices (k >= 1, 4)");
            return 0;
        }
        c[i].A = PyArray_DATA(A);
        c[i].b = PyArray_DATA(b);
        c[i].m = m;
        const double *v = PyArray_DATA(V);
        for (int d = 0; d < 4; d++)
            c[i].lo[d] = c[i].hi[d] = v[d];
        for (npy_intp r = 1; r < k; r++)
            for (int d = 0; d < 4; d++) {
                c[i].lo[d] = eg_min(c[i].lo[d], v[4 * r + d]);
                c[i].hi[d] = eg_max(c[i].hi[d], v[4 * r + d]);
            }
    }
    return 1;
}

/* The lists' common length, or -1 with TypeError/ValueError set. */
static Py_ssize_t eg_lists(PyObject *As, PyObject *bs, PyObject *Vs)
{
    if (!PyList_Check(As) || !PyList_Check(bs) || !PyList_Check(Vs)) {
        PyErr_SetString(PyExc_TypeError, "the cells' A, b and vertices must be lists");
        return -1;
    }
    Py_ssize_t n = PyList_GET_SIZE(As);
    if (PyList_GET_SIZE(bs) != n || PyList_GET_SIZE(Vs) != n) {
        ck_value_error("A, b and vertices must be lists of the same length");
        return -1;
    }
    return n;
}

/* The doubles of eg_params from a tuple of 7 or 8 (room_at, -inf when not given: no room
   test; exit_balls does not read it); 0 with an error set. */
static int eg_parse_params(PyObject *o, eg_params *E)
{
    if (!PyTuple_Check(o)) {
        PyErr_SetString(PyExc_TypeError, "params must be a tuple of 7 or 8 floats");
        return 0;
    }
    E->room_at = -INFINITY;
    return PyArg_ParseTuple(o, "ddddddd|d", &E->feas, &E->length, &E->opposite_sq,
                            &E->decide_at, &E->guard_rel, &E->band_at, &E->centre_feas,
                            &E->room_at);
}

/* graph._exit_room of one lateral region: its m rows (Ar, stride 4; br), the first ma of
   them the u cell's (left along -N), the others the v cell's (left along +N), the centre X
   (4): the least, over the rows, of the centre's slack and, where the ray from X (along -N
   for the u cell's rows, +N for the v cell's) approaches the row (rate > 0), of how far the
   ray stays inside it (slack / rate); +inf when m = 0; NaN wins, as np.minimum. */
static double eg_room(const double *Ar, const double *br, int64_t m, int64_t ma,
                      const double *N, const double *X)
{
    double room = INFINITY;
    for (int64_t r = 0; r < m; r++) {
        const double *a = Ar + 4 * r;
        double rate = eg_dot4(a, N);
        if (r < ma)
            rate = -rate;
        double slack = br[r] - eg_dot4(a, X);
        double v = slack;
        if (rate > 0.0)
            v = eg_min(v, slack / rate);
        room = eg_min(room, v);
    }
    return room;
}

/* A growable output of one call (doubles or int64s). */
typedef struct {
    ck_buf u, v, ra, rb, rlen, A, b, N, off, ctr, rad, worst, redo;
    int64_t k, rows; /* regions, rows kept */
} eg_out;

static void eg_out_free(eg_out *o)
{
    ck_buf *all[] = {&o->u, &o->v, &o->ra, &o->rb, &o->rlen, &o->A, &o->b, &o->N, &o->off,
                     &o->ctr, &o->rad, &o->worst, &o->redo};
    for (size_t i = 0; i < sizeof(all) / sizeof(all[0]); i++)
        free(all[i]->p);
}

/* Room for one more region of m rows; 0 when out of memory. */
static int eg_out_grow(eg_out *o, int64_t m)
{
    size_t k = (size_t)o->k + 1, r = (size_t)(o->rows + m);
    return ck_reserve(&o->u, k, 8) && ck_reserve(&o->v, k, 8) && ck_reserve(&o->ra, k, 8)
           && ck_reserve(&o->rb, k, 8) && ck_reserve(&o->rlen, k, 8)
           && ck_reserve(&o->A, 4 * (r ? r : 1), 8) && ck_reserve(&o->b, r ? r : 1, 8)
           && ck_reserve(&o->N, 4 * k, 8) && ck_reserve(&o->off, k, 8)
           && ck_reserve(&o->ctr, 5 * k, 8) && ck_reserve(&o->rad, k, 8)
           && ck_reserve(&o->worst, k, 8) && ck_reserve(&o->redo, k, 1);
}

/* Decide the region just written at the end of o (its rows o->A/b from o->rows, m of them;
   lateral when N != NULL, its first ma rows the u cell's) and keep it (an edge, or one HiGHS
   must re-solve) or drop it. CK_OK or CK_NOMEM. */
static int eg_decide(eg_out *o, int64_t m, int64_t ma, const double *N, double off,
                     double theta, double *Mb, double *rb, ck_ws *ws, const eg_params *E)
{
    int64_t k = o->k;
    double X[5], w;
    int st = eg_ball(CK_D(o->A) + 4 * o->rows, CK_D(o->b) + o->rows, m, N, off, Mb, rb, ws, E,
                     X, &w);
    if (st == CK_NOMEM)
        return CK_NOMEM;
    /* graph._is_edge for an answer that stands, and graph._has_room for a lateral one */
    if (st == 1
        && !(X[4] > E->decide_at && w <= E->feas
             && (!N
                 || eg_room(CK_D(o->A) + 4 * o->rows, CK_D(o->b) + o->rows, m, ma, N, X)
                        > E->room_at)))
        return CK_OK;
    double *c = CK_D(o->ctr) + 5 * k;
    c[0] = X[0];
    c[1] = X[1];
    c[2] = theta;
    c[3] = X[2];
    c[4] = X[3];
    CK_D(o->rad)[k] = X[4];
    CK_D(o->worst)[k] = w;
    ((npy_bool *)o->redo.p)[k] = st != 1;
    CK_I(o->rlen)[k] = m;
    if (N) {
        memcpy(CK_D(o->N) + 4 * k, N, 4 * sizeof(double));
        CK_D(o->off)[k] = off;
    }
    o->rows += m;
    o->k = k + 1;
    return CK_OK;
}

/* Scratch for eg_ball of regions of up to m rows (and the hyperplane's two). */
static int eg_scratch(ck_buf *Mb, ck_buf *rb, int64_t m)
{
    return ck_reserve(Mb, (size_t)(5 * (m + 2)), 8) && ck_reserve(rb, (size_t)(m + 2), 8);
}

/* The result tuple of a call from o, every array read-only: lateral (u, v, ra, rb, rlen, A,
   b, N, off, center, radius, worst, redo, nredo), rotational the same without N and off, its
   ra and rb the pair's cells in slice order (nredo: how many regions HiGHS must re-solve, an
   int). NULL with an error set. */
static PyObject *eg_result(eg_out *o, int lateral)
{
    npy_intp k = o->k, r = o->rows;
    PyObject *a[13] = {NULL};
    a[0] = ck_new_1d(k, o->u.p, NPY_INT64);
    a[1] = ck_new_1d(k, o->v.p, NPY_INT64);
    a[2] = ck_new_1d(k, o->ra.p, NPY_INT64);
    a[3] = ck_new_1d(k, o->rb.p, NPY_INT64);
    a[4] = ck_new_1d(k, o->rlen.p, NPY_INT64);
    a[5] = ck_new_f64_2d(r, 4, CK_D(o->A));
    a[6] = ck_new_1d(r, o->b.p, NPY_FLOAT64);
    a[7] = ck_new_f64_2d(k, 4, CK_D(o->N));
    a[8] = ck_new_1d(k, o->off.p, NPY_FLOAT64);
    a[9] = ck_new_f64_2d(k, 5, CK_D(o->ctr));
    a[10] = ck_new_1d(k, o->rad.p, NPY_FLOAT64);
    a[11] = ck_new_1d(k, o->worst.p, NPY_FLOAT64);
    npy_intp dims[1] = {k};
    a[12] = PyArray_SimpleNew(1, dims, NPY_BOOL);
    PyObject *res = NULL;
    int good = 1;
    for (int i = 0; i < 13; i++)
        good = good && a[i];
    if (good) {
        if (k > 0)
            memcpy(PyArray_DATA((PyArrayObject *)a[12]), o->redo.p, (size_t)k);
        for (int i = 0; i < 13; i++)
            PyArray_CLEARFLAGS((PyArrayObject *)a[i], NPY_ARRAY_WRITEABLE);
        int64_t nredo = 0;
        for (npy_intp t = 0; t < k; t++)
            nredo += ((npy_bool *)o->redo.p)[t] != 0;
        PyObject *nr = PyLong_FromLongLong((long long)nredo);
        if (nr && lateral)
            res = PyTuple_Pack(14, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9],
                               a[10], a[11], a[12], nr);
        else if (nr)
            res = PyTuple_Pack(12, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[9], a[10],
                               a[11], a[12], nr);
        Py_XDECREF(nr);
    }
    for (int i = 0; i < 13; i++)
        Py_XDECREF(a[i]);
    return res;
}

typedef struct {
    int64_t a, b;
    const int64_t *sid;
} eg_pair;

static int eg_pair_cmp(const void *x, const void *y)
{
    const eg_pair *p = x, *q = y;
    int64_t pa = p->sid[p->a], qa = q->sid[q->a];
    if (pa != qa)
        return pa < qa ? -1 : 1;
    int64_t pb = p->sid[p->b], qb = q->sid[q->b];
    return pb < qb ? -1 : pb > qb;
}

/* A growable list of cell pairs. */
typedef struct {
    eg_pair *p;
    size_t n, cap;
} eg_pairs;

static int eg_push(eg_pairs *P, int64_t a, int64_t b, const int64_t *sid)
{
    if (P->n == P->cap) {
        size_t cap = P->cap ? 2 * P->cap : 64;
        eg_pair *q = realloc(P->p, cap * sizeof(eg_pair));
        if (!q)
            return 0;
        P->p = q;
        P->cap = cap;
    }
    P->p[P->n++] = (eg_pair){a, b, sid};
    return 1;
}

/* Box pairs of a call above which its candidates come from a sweep (eg_sorted), below which
   from comparing all pairs (a lazy call's few dozen cells: no sort, and the sweep of large
   boxes would meet most pairs anyway). The same pairs either way: work, not geometry. */
#define EG_SWEEP_MIN_PAIRS 2048

/* One cell of a sweep over x: its box's lower x and its place (in the call's cells, and
   which of two sets it belongs to). */
typedef struct {
    double lo;
    int64_t at;
    int set;
} eg_sweep;

static int eg_sweep_cmp(const void *x, const void *y)
{
    const eg_sweep *p = x, *q = y;
    if (p->lo != q->lo)
        return p->lo < q->lo ? -1 : 1;
    if (p->set != q->set) /* ties by set and place: one order on any libc */
        return p->set < q->set ? -1 : 1;
    return p->at < q->at ? -1 : p->at > q->at;
}

/* The cells c[0..n-1] of set 0 and c[n..n+nn-1] of set 1 sorted by their boxes' lower x, in
   s (n + nn entries); 0 when a box has a NaN x (then the caller compares all pairs) or out of
   memory (*nomem set). A sweep in this order meets every pair whose boxes can meet in x
   without comparing all pairs (a city map's slice has ~2000 cells: 2 million box pairs), and
   each pair once, the cell of the lower lo first. */
static int eg_sorted(const eg_cell *c, int64_t n, int64_t nn, eg_sweep **s, int *nomem)
{
    *nomem = 0;
    *s = NULL;
    for (int64_t i = 0; i < n + nn; i++)
        if (c[i].lo[0] != c[i].lo[0] || c[i].hi[0] != c[i].hi[0])
            return 0;
    eg_sweep *e = malloc(sizeof(eg_sweep) * (size_t)(n + nn ? n + nn : 1));
    if (!e) {
        *nomem = 1;
        return 0;
    }
    for (int64_t i = 0; i < n + nn; i++)
        e[i] = (eg_sweep){c[i].lo[0], i < n ? i : i - n, i >= n};
    if (n + nn > 1)
        qsort(e, (size_t)(n + nn), sizeof(eg_sweep), eg_sweep_cmp);
    *s = e;
    return 1;
}

/* Whether the lateral region of cells a, b on a's row ra (= -b's row rb) is proven thinner
   than a quarter of E->decide_at without its LP (a cheap test first, as the decomposition's):
   every point z of the region with a ball of radius r > 0 around it inside the hyperplane lies
   in a (whose box, grown to 2 max(|lo|, |hi|) + length per coordinate, bounds |z|) and meets
   rows i of a and j of b as a_i.z + r |p_i| <= b_i, a_j.z + r |p_j| <= b_j (p the rows
   projected onto the hyperplane), so r (|p_i| + |p_j|) <= b_i + b_j - (a_i + a_j).z. With
   |p_i| + |p_j| >= 1 and the kernel's certificate slack (each row met within
   cert_feas_rel x max(1, max |b|)) added, a certified radius of this region is below
   decide_at / 4: far outside the decision band, so the kernel would decide "no edge" itself
   (HiGHS, asked only for a block the kernel cannot certify, would have to be off by
   3/4 decide_at). Cells touching along a 2-D face (two pairs of opposite rows) are so: ~3/4
   of a lazy task's non-edges. A pair proven thin is dropped, which leaves every edge and
   every bit as they were; the test never decides an edge. */
static int eg_thin(const eg_cell *a, int64_t ra, const eg_cell *b, int64_t rb,
                   const eg_params *E, double *pa, double *pb)
{
    const double *N = a->A + 4 * ra;
    double cap = 0.25 * E->decide_at, zmax[4], slack = 0.0;
    int projected = 0;
    for (int64_t i = 0; i < a->m; i++) {
        if (i == ra)
            continue;
        const double *x = a->A + 4 * i;
        for (int64_t j = 0; j < b->m; j++) {
            /* |p_i| + |p_j| <= 2 (unit rows) and the other terms are >= 0: most pairs fail
               on their offsets alone */
            if (j == rb || !(a->b[i] + b->b[j] <= 2.5 * cap))
                continue;
            if (!projected) {
                double nn = eg_dot4(N, N);
                for (int pass = 0; pass < 2; pass++) {
                    const eg_cell *c = pass ? b : a;
                    double *p = pass ? pb : pa;
                    for (int64_t r = 0; r < c->m; r++) {
                        const double *w = c->A + 4 * r;
                        double t = eg_dot4(w, N) / nn, q[4];
                        for (int d = 0; d < 4; d++)
                            q[d] = w[d] - t * N[d];
                        p[r] = sqrt(eg_dot4(q, q));
                    }
                }
                for (int d = 0; d < 4; d++)
                    zmax[d] = 2.0 * eg_max(fabs(a->lo[d]), fabs(a->hi[d])) + E->length;
                double big = 1.0; /* >= max(1, max |b|) of the region's block */
                for (int64_t r = 0; r < a->m; r++)
                    big = eg_max(big, fabs(a->b[r]));
                for (int64_t r = 0; r < b->m; r++)
                    big = eg_max(big, fabs(b->b[r]));
                slack = 4.0 * PARAMS.cert_feas_rel * big;
                projected = 1;
            }
            const double *y = b->A + 4 * j;
            double s = pa[i] + pb[j];
            if (!(s >= 1.0))
                continue; /* rows (nearly) along the normal bound little here */
            double num = a->b[i] + b->b[j] + slack;
            for (int d = 0; d < 4; d++)
                num += fabs(x[d] + y[d]) * zmax[d];
            if (num <= cap * s)
                return 1;
        }
    }
    return 0;
}

/* The lateral regions of the candidate pairs (the oracle's _lateral_found without HiGHS):
   pairs of touching boxes (within feas), oriented by key, with a cell in want (when given),
   sorted by (sid[a], sid[b]); the first opposite rows (lowest ra, then rb); unless eg_thin
   proves it no edge, the region and its ball. (The box pairs by a sweep, eg_sorted: the
   oracle's R-tree gives the same pairs on big slices, all pairs on small ones.) */
static int eg_lateral(eg_cell *c, int64_t n, const int64_t *key, const int64_t *sid,
                      const npy_bool *want, double theta, const eg_params *E, eg_out *o,
                      ck_ws *ws)
{
    eg_pairs P = {NULL, 0, 0};
    ck_buf Mb = {NULL, 0}, rb = {NULL, 0}, pq = {NULL, 0}, F5 = {NULL, 0}, S = {NULL, 0};
    int rc = CK_NOMEM;
    double mg = E->feas;
    int64_t maxm = 0;
    for (int64_t i = 0; i < n; i++)
        maxm = c[i].m > maxm ? c[i].m : maxm;
    int64_t nrows = 0;
    for (int64_t i = 0; i < n; i++)
        nrows += c[i].m;
    if (!eg_scratch(&Mb, &rb, 2 * maxm) || !ck_reserve(&pq, (size_t)(2 * maxm + 1), 8)
        || !ck_reserve(&F5, (size_t)(5 * nrows + 1), 8) || !ck_reserve(&S, (size_t)(nrows + 1), 8))
        goto done;
    /* every row as (a, b / length) (the oracle's _lateral_pairs' F5, the same division) and
       its projection on a generic unit vector: |s_a + s_b| <= |d| (Cauchy-Schwarz), so
       testing it first against twice that margin (far beyond the rounding of s) keeps every
       hit of the full test and skips most row pairs */
    double proj[5], pn = sqrt(28.0), smargin = 2.0 * sqrt(E->opposite_sq);
    const double primes[5] = {2.0, 3.0, 5.0, 7.0, 11.0};
    for (int e = 0; e < 5; e++)
        proj[e] = sqrt(primes[e]) / pn;
    for (int64_t i = 0, r0 = 0; i < n; r0 += c[i].m, i++) {
        c[i].r0 = r0;
        for (int64_t r = 0; r < c[i].m; r++) {
            double *f = CK_D(F5) + 5 * (r0 + r);
            for (int e = 0; e < 4; e++)
                f[e] = c[i].A[4 * r + e];
            f[4] = c[i].b[r] / E->length;
            double v = 0.0;
            for (int e = 0; e < 5; e++)
                v += f[e] * proj[e];
            CK_D(S)[r0 + r] = v;
        }
    }
    /* the pairs of touching boxes: a sweep over the boxes sorted by lower x, which stops at
       the first box starting beyond hi + mg (x - mg rounds monotonically in x, so every
       later box fails the same clause of the test); all pairs when a box has a NaN x or the
       call is small. The same set of pairs either way, sorted below. */
    int nomem = 0;
    eg_sweep *sw = NULL;
    int swept = n * (n - 1) / 2 > EG_SWEEP_MIN_PAIRS && eg_sorted(c, n, 0, &sw, &nomem);
    if (nomem)
        goto done;
    for (int64_t p = 0; p < n; p++) {
        int64_t i = swept ? sw[p].at : p;
        for (int64_t q = p + 1; q < n; q++) {
            int64_t j = swept ? sw[q].at : q;
            if (swept && c[i].hi[0] < c[j].lo[0] - mg)
                break;
            if (want && !want[i] && !want[j])
                continue;
            int touch = 1;
            for (int d = 0; d < 4 && touch; d++)
                touch = !(c[i].hi[d] < c[j].lo[d] - mg || c[j].hi[d] < c[i].lo[d] - mg);
            /* the pair oriented by key (a pair of equal keys is none, as in graph.py) */
            if (touch && key[i] != key[j]
                && !eg_push(&P, key[i] < key[j] ? i : j, key[i] < key[j] ? j : i, sid)) {
                free(sw);
                goto done;
            }
        }
    }
    free(sw);
    if (P.n > 1)
        qsort(P.p, P.n, sizeof(eg_pair), eg_pair_cmp);
    for (size_t t = 0; t < P.n; t++) {
        const eg_cell *a = c + P.p[t].a, *b = c + P.p[t].b;
        int64_t ra = -1, rbw = -1;
        const double *Fa = CK_D(F5) + 5 * a->r0, *Fb = CK_D(F5) + 5 * b->r0;
        const double *Sa = CK_D(S) + a->r0, *Sb = CK_D(S) + b->r0;
        for (int64_t i = 0; i < a->m && ra < 0; i++)
            for (int64_t j = 0; j < b->m; j++) {
                if (fabs(Sa[i] + Sb[j]) > smargin)
                    continue;
                double d[5];
                for (int e = 0; e < 5; e++)
                    d[e] = Fa[5 * i + e] + Fb[5 * j + e];
                if (eg_sq5(d) <= E->opposite_sq) {
                    ra = i;
                    rbw = j;
                    break;
                }
            }
        if (ra < 0 || eg_thin(a, ra, b, rbw, E, CK_D(pq), CK_D(pq) + maxm))
            continue;
        int64_t m = a->m + b->m - 2;
        if (!eg_out_grow(o, m))
            goto done;
        double *A = CK_D(o->A) + 4 * o->rows, *bb = CK_D(o->b) + o->rows;
        int64_t r = 0;
        for (int64_t i = 0; i < a->m; i++)
            if (i != ra) {
                memcpy(A + 4 * r, a->A + 4 * i, 4 * sizeof(double));
                bb[r++] = a->b[i];
            }
        for (int64_t j = 0; j < b->m; j++)
            if (j != rbw) {
                memcpy(A + 4 * r, b->A + 4 * j, 4 * sizeof(double));
                bb[r++] = b->b[j];
            }
        CK_I(o->u)[o->k] = sid[P.p[t].a];
        CK_I(o->v)[o->k] = sid[P.p[t].b];
        CK_I(o->ra)[o->k] = ra;
        CK_I(o->rb)[o->k] = rbw;
        if (eg_decide(o, m, a->m - 1, a->A + 4 * ra, a->b[ra], theta, CK_D(Mb), CK_D(rb), ws,
                      E)
            == CK_NOMEM)
            goto done;
    }
    rc = CK_OK;
done:
    free(P.p);
    free(Mb.p);
    free(rb.p);
    free(pq.p);
    free(F5.p);
    free(S.p);
    return rc;
}

/* (i, j) pairs in row-major order. */
static int eg_ij_cmp(const void *x, const void *y)
{
    const int64_t *p = x, *q = y;
    if (p[0] != q[0])
        return p[0] < q[0] ? -1 : 1;
    return p[1] < q[1] ? -1 : p[1] > q[1];
}

/* Whether the boxes of a and b overlap by more than margin in every coordinate. */
static inline int eg_overlap(const eg_cell *a, const eg_cell *b, double margin)
{
    int over = 1;
    for (int d = 0; d < 4 && over; d++)
        over = a->lo[d] < b->hi[d] - margin && b->lo[d] < a->hi[d] - margin;
    return over;
}

/* The rotational region of cells ck[i], cn[j] (rows of ck[i] then those of cn[j]) decided
   and kept at the end of o when an edge (eg_decide). CK_OK or CK_NOMEM. */
static inline int eg_rot_pair(const eg_cell *ck, int64_t i, const int64_t *ik, const eg_cell *cn,
                              int64_t j, const int64_t *in, double theta, const eg_params *E,
                              eg_out *o, ck_buf *Mb, ck_buf *rb, ck_ws *ws)
{
    const eg_cell *a = ck + i, *b = cn + j;
    int64_t m = a->m + b->m;
    if (!eg_out_grow(o, m))
        return CK_NOMEM;
    double *A = CK_D(o->A) + 4 * o->rows, *bb = CK_D(o->b) + o->rows;
    memcpy(A, a->A, (size_t)(4 * a->m) * sizeof(double));
    memcpy(A + 4 * a->m, b->A, (size_t)(4 * b->m) * sizeof(double));
    memcpy(bb, a->b, (size_t)a->m * sizeof(double));
    memcpy(bb + a->m, b->b, (size_t)b->m * sizeof(double));
    CK_I(o->u)[o->k] = ik[i] < in[j] ? ik[i] : in[j];
    CK_I(o->v)[o->k] = ik[i] < in[j] ? in[j] : ik[i];
    CK_I(o->ra)[o->k] = ik[i];
    CK_I(o->rb)[o->k] = in[j];
    return eg_decide(o, m, 0, NULL, 0.0, theta, CK_D(*Mb), CK_D(*rb), ws, E);
}

/* The rotational regions (the oracle's _rotational_found without HiGHS): pairs (i, j), in
   row-major order, of cells ck[i], cn[j] whose boxes overlap by more than margin in every
   coordinate; the rows of ck[i] then those of cn[j]; the ball. u, v: the lower and the
   higher index; ra, rb: ik[i] and in[j]. ck and cn are consecutive (cn = ck + nk). */
static int eg_rotational(const eg_cell *ck, int64_t nk, const int64_t *ik, const eg_cell *cn,
                         int64_t nn, const int64_t *in, double margin, double theta,
                         const eg_params *E, eg_out *o, ck_ws *ws)
{
    ck_buf Mb = {NULL, 0}, rb = {NULL, 0}, ij = {NULL, 0};
    eg_sweep *sw = NULL;
    size_t np = 0;
    int rc = CK_NOMEM;
    int64_t mk = 0, mn = 0;
    for (int64_t i = 0; i < nk; i++)
        mk = ck[i].m > mk ? ck[i].m : mk;
    for (int64_t j = 0; j < nn; j++)
        mn = cn[j].m > mn ? cn[j].m : mn;
    if (!eg_scratch(&Mb, &rb, mk + mn))
        goto done;
    /* the pairs of overlapping boxes: all pairs in row-major order when the call is small or
       a box has a NaN x; else a sweep over both sets' boxes sorted by lower x, which stops at
       the first box whose lower x is not below hi - margin of the box it pairs (every later
       one fails the same clause of the test), its pairs then sorted row-major. The same
       pairs in the same order either way. */
    int nomem = 0;
    int swept = nk * nn > EG_SWEEP_MIN_PAIRS && eg_sorted(ck, nk, nn, &sw, &nomem);
    if (nomem)
        goto done;
    if (!swept) {
        for (int64_t i = 0; i < nk; i++)
            for (int64_t j = 0; j < nn; j++)
                if (eg_overlap(ck + i, cn + j, margin)
                    && eg_rot_pair(ck, i, ik, cn, j, in, theta, E, o, &Mb, &rb, ws) == CK_NOMEM)
                    goto done;
        rc = CK_OK;
        goto done;
    }
    for (int64_t p = 0; p < nk + nn; p++)
        for (int64_t q = p + 1; q < nk + nn; q++) {
            const eg_cell *x = sw[p].set ? cn + sw[p].at : ck + sw[p].at;
            const eg_cell *y = sw[q].set ? cn + sw[q].at : ck + sw[q].at;
            if (!(y->lo[0] < x->hi[0] - margin))
                break;
            if (sw[p].set == sw[q].set)
                continue;
            int64_t i = sw[p].set ? sw[q].at : sw[p].at, j = sw[p].set ? sw[p].at : sw[q].at;
            if (!eg_overlap(ck + i, cn + j, margin))
                continue;
            if (!ck_reserve(&ij, 2 * (np + 1), 8))
                goto done;
            CK_I(ij)[2 * np] = i;
            CK_I(ij)[2 * np + 1] = j;
            np++;
        }
    if (np > 1)
        qsort(ij.p, np, 2 * sizeof(int64_t), eg_ij_cmp);
    for (size_t t = 0; t < np; t++)
        if (eg_rot_pair(ck, CK_I(ij)[2 * t], ik, cn, CK_I(ij)[2 * t + 1], in, theta, E, o, &Mb,
                        &rb, ws) == CK_NOMEM)
            goto done;
    rc = CK_OK;
done:
    free(sw);
    free(Mb.p);
    free(rb.p);
    free(ij.p);
    return rc;
}

/* An int64 (n,) array argument (a borrowed pointer to its data), or NULL with an error. */
static const int64_t *eg_ids(PyObject *obj, const char *name, Py_ssize_t n)
{
    PyArrayObject *a = ck_array(obj, name, NPY_INT64, 1, 0);
    if (!a)
        return NULL;
    if (PyArray_DIM(a, 0) != n) {
        PyErr_Format(PyExc_ValueError, "%s must have one entry per cell", name);
        return NULL;
    }
    return PyArray_DATA(a);
}

/* lateral_regions(As, bs, Vs, key, sid, want, theta, params) -> (u, v, ra, rb, rlen, A, b,
   N, off, center, radius, worst, redo, nredo): graph.lateral_batch documents them. */
static PyObject *py_lateral_regions(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *As, *bs, *Vs, *okey, *osid, *owant, *opar;
    double theta;
    eg_params E;
    if (!PyArg_ParseTuple(args, "OOOOOOdO", &As, &bs, &Vs, &okey, &osid, &owant, &theta, &opar)
        || !ck_params_ready(&PARAMS) || !eg_parse_params(opar, &E))
        return NULL;
    Py_ssize_t n = eg_lists(As, bs, Vs);
    if (n < 0)
        return NULL;
    const int64_t *key, *sid;
    if (!(key = eg_ids(okey, "key", n)) || !(sid = eg_ids(osid, "sid", n)))
        return NULL;
    const npy_bool *want = NULL;
    if (owant != Py_None) {
        PyArrayObject *w = ck_array(owant, "want", NPY_BOOL, 1, 0);
        if (!w)
            return NULL;
        if (PyArray_DIM(w, 0) != n)
            return ck_value_error("want must have one entry per cell");
        want = PyArray_DATA(w);
    }
    eg_cell *c = malloc(sizeof(eg_cell) * (size_t)(n ? n : 1));
    if (!c)
        return PyErr_NoMemory();
    PyObject *res = NULL;
    eg_out o;
    memset(&o, 0, sizeof(o));
    if (eg_cells(As, bs, Vs, c, n)) {
        ck_ws ws = TLS_WS;
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = eg_lateral(c, n, key, sid, want, theta, &E, &o, &ws);
        Py_END_ALLOW_THREADS
        TLS_WS = ws;
        res = rc == CK_OK ? eg_result(&o, 1) : PyErr_NoMemory();
    }
    eg_out_free(&o);
    free(c);
    return res;
}

/* rotational_regions(As_k, bs_k, Vs_k, index_k, As_n, bs_n, Vs_n, index_n, margin, theta,
   params) -> (u, v, ik, jn, rlen, A, b, center, radius, worst, redo, nredo):
   graph.rotational_batch documents them. */
static PyObject *py_rotational_regions(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *Ak, *bk, *Vk, *oik, *An, *bn, *Vn, *oin, *opar;
    double margin, theta;
    eg_params E;
    if (!PyArg_ParseTuple(args, "OOOOOOOOddO", &Ak, &bk, &Vk, &oik, &An, &bn, &Vn, &oin,
                          &margin, &theta, &opar)
        || !ck_params_ready(&PARAMS) || !eg_parse_params(opar, &E))
        return NULL;
    Py_ssize_t nk = eg_lists(Ak, bk, Vk), nn;
    if (nk < 0 || (nn = eg_lists(An, bn, Vn)) < 0)
        return NULL;
    const int64_t *ik, *in;
    if (!(ik = eg_ids(oik, "index_k", nk)) || !(in = eg_ids(oin, "index_n", nn)))
        return NULL;
    eg_cell *c = malloc(sizeof(eg_cell) * (size_t)(nk + nn ? nk + nn : 1));
    if (!c)
        return PyErr_NoMemory();
    PyObject *res = NULL;
    eg_out o;
    memset(&o, 0, sizeof(o));
    if (eg_cells(Ak, bk, Vk, c, nk) && eg_cells(An, bn, Vn, c + nk, nn)) {
        ck_ws ws = TLS_WS;
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = eg_rotational(c, nk, ik, c + nk, nn, in, margin, theta, &E, &o, &ws);
        Py_END_ALLOW_THREADS
        TLS_WS = ws;
        res = rc == CK_OK ? eg_result(&o, 0) : PyErr_NoMemory();
    }
    eg_out_free(&o);
    free(c);
    return res;
}

/* exit_balls(A, b, starts, N, off, params, X, ok, worst) -> None: region i is rows
   starts[i]:starts[i+1] of A (R, 4) and b, inside N[i].z = off[i] when N is not None; X
   (k, 5), ok (k,) and worst (k,) written in place (eg_ball). */
static PyObject *py_exit_balls(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *oA, *ob, *os, *oN, *ooff, *opar, *oX, *ook, *ow;
    eg_params E;
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &oA, &ob, &os, &oN, &ooff, &opar, &oX, &ook, &ow)
        || !ck_params_ready(&PARAMS) || !eg_parse_params(opar, &E))
        return NULL;
    PyArrayObject *A, *b, *st, *X, *ok, *W, *N = NULL, *off = NULL;
    if (!(A = ck_array(oA, "A", NPY_FLOAT64, 2, 0)) || !(b = ck_array(ob, "b", NPY_FLOAT64, 1, 0))
        || !(st = ck_array(os, "starts", NPY_INT64, 1, 0))
        || !(X = ck_array(oX, "X", NPY_FLOAT64, 2, 1))
        || !(ok = ck_array(ook, "ok", NPY_BOOL, 1, 1))
        || !(W = ck_array(ow, "worst", NPY_FLOAT64, 1, 1)))
        return NULL;
    npy_intp R = PyArray_DIM(A, 0), k = PyArray_DIM(st, 0) - 1;
    if (PyArray_DIM(A, 1) != 4 || PyArray_DIM(b, 0) != R)
        return ck_value_error("A must be (R, 4) and b (R,)");
    if (k < 0 || PyArray_DIM(X, 0) != k || PyArray_DIM(X, 1) != 5 || PyArray_DIM(ok, 0) != k
        || PyArray_DIM(W, 0) != k)
        return ck_value_error("X must be (k, 5), ok and worst (k,), k = len(starts) - 1");
    if ((oN == Py_None) != (ooff == Py_None))
        return ck_value_error("N and off are given together");
    if (oN != Py_None) {
        if (!(N = ck_array(oN, "N", NPY_FLOAT64, 2, 0))
            || !(off = ck_array(ooff, "off", NPY_FLOAT64, 1, 0)))
            return NULL;
        if (PyArray_DIM(N, 0) != k || PyArray_DIM(N, 1) != 4 || PyArray_DIM(off, 0) != k)
            return ck_value_error("N must be (k, 4) and off (k,)");
    }
    const int64_t *s = PyArray_DATA(st);
    if (!ck_check_starts(s, k, R, "starts"))
        return NULL;
    int64_t maxm = 0;
    for (npy_intp i = 0; i < k; i++)
        maxm = s[i + 1] - s[i] > maxm ? s[i + 1] - s[i] : maxm;
    ck_buf Mb = {NULL, 0}, rb = {NULL, 0};
    if (!eg_scratch(&Mb, &rb, maxm))
        return PyErr_NoMemory();
    const double *Ad = PyArray_DATA(A), *bd = PyArray_DATA(b);
    const double *Nd = N ? PyArray_DATA(N) : NULL, *od = off ? PyArray_DATA(off) : NULL;
    double *Xd = PyArray_DATA(X), *Wd = PyArray_DATA(W);
    npy_bool *okd = PyArray_DATA(ok);
    ck_ws ws = TLS_WS;
    int nomem = 0;
    Py_BEGIN_ALLOW_THREADS
    for (npy_intp i = 0; i < k; i++) {
        int r = eg_ball(Ad + 4 * s[i], bd + s[i], s[i + 1] - s[i], Nd ? Nd + 4 * i : NULL,
                        od ? od[i] : 0.0, CK_D(Mb), CK_D(rb), &ws, &E, Xd + 5 * i, Wd + i);
        if (r == CK_NOMEM) {
            nomem = 1;
            break;
        }
        okd[i] = r == 1;
    }
    Py_END_ALLOW_THREADS
    TLS_WS = ws;
    free(Mb.p);
    free(rb.p);
    if (nomem)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* ---- edge_table: many calls' edges as one graph table (graph.batch_table) ----
 * Why hand-written: a lazy plan's graph is a few batches of a few dozen edges; renumbering,
 * orienting, sorting and gathering them as NumPy was ~50 array operations (~50-90 us), more
 * than its data. Only copies, negations and comparisons: the values are the batches' bits. */

typedef struct {
    int lat;
    const int64_t *u, *v, *rlen;
    const double *A, *b, *N, *off, *ctr, *rad;
    double th0, th1;
    int64_t m, r0; /* edges; the first row's place in the batch's A */
} eg_batch;

typedef struct {
    int64_t u, v, at; /* renumbered cells (u < v) and the edge's place in batch order */
} eg_key;

static int eg_key_cmp(const void *x, const void *y)
{
    const eg_key *p = x, *q = y;
    if (p->u != q->u)
        return p->u < q->u ? -1 : 1;
    if (p->v != q->v)
        return p->v < q->v ? -1 : 1;
    return p->at < q->at ? -1 : p->at > q->at; /* stable: ties in batch order */
}

/* An (n,) or (n, cols) array of the given type, or NULL with an error set. */
static PyArrayObject *eg_sized(PyObject *o, const char *name, int typenum, npy_intp n,
                               npy_intp cols)
{
    PyArrayObject *a = ck_array(o, name, typenum, cols ? 2 : 1, 0);
    if (a && (PyArray_DIM(a, 0) != n || (cols && PyArray_DIM(a, 1) != cols))) {
        PyErr_Format(PyExc_ValueError, "%s has the wrong shape", name);
        return NULL;
    }
    return a;
}

/* edge_table(batches, remap) -> (u, v, lateral, rows, A, b, normal, offset, theta, center,
   radius): graph.batch_table's arrays, read-only. batches: a list of tuples (lateral, u, v,
   rlen, A, b, normal, offset, theta_lo, theta_hi, center, radius), normal and offset None for
   rotational batches. */
static PyObject *py_edge_table(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *ob, *orm;
    if (!PyArg_ParseTuple(args, "OO", &ob, &orm))
        return NULL;
    if (!PyList_Check(ob)) {
        PyErr_SetString(PyExc_TypeError, "batches must be a list of tuples");
        return NULL;
    }
    PyArrayObject *rm = ck_array(orm, "remap", NPY_INT64, 1, 0);
    if (!rm)
        return NULL;
    npy_intp ncell = PyArray_DIM(rm, 0);
    const int64_t *remap = PyArray_DATA(rm);
    Py_ssize_t nb = PyList_GET_SIZE(ob);
    eg_batch *B = malloc(sizeof(eg_batch) * (size_t)(nb ? nb : 1));
    if (!B)
        return PyErr_NoMemory();
    PyObject *res = NULL, *out[11] = {NULL};
    eg_key *K = NULL;
    int64_t *loc = NULL, m = 0, R = 0;
    for (Py_ssize_t i = 0; i < nb; i++) {
        PyObject *t = PyList_GET_ITEM(ob, i), *ou, *ov, *orl, *oA, *obb, *oN, *oo, *oc, *orad;
        int lat;
        if (!PyTuple_Check(t)) {
            PyErr_SetString(PyExc_TypeError, "each batch must be a tuple");
            goto done;
        }
        if (!PyArg_ParseTuple(t, "pOOOOOOOddOO", &lat, &ou, &ov, &orl, &oA, &obb, &oN, &oo,
                              &B[i].th0, &B[i].th1, &oc, &orad))
            goto done;
        PyArrayObject *u = ck_array(ou, "u", NPY_INT64, 1, 0);
        if (!u)
            goto done;
        npy_intp k = PyArray_DIM(u, 0);
        PyArrayObject *v, *rl, *A, *bb, *c, *rad, *N = NULL, *off = NULL;
        if (!(v = eg_sized(ov, "v", NPY_INT64, k, 0)) || !(rl = eg_sized(orl, "rlen", NPY_INT64, k, 0))
            || !(c = eg_sized(oc, "center", NPY_FLOAT64, k, 5))
            || !(rad = eg_sized(orad, "radius", NPY_FLOAT64, k, 0)))
            goto done;
        if (lat && (!(N = eg_sized(oN, "normal", NPY_FLOAT64, k, 4))
                    || !(off = eg_sized(oo, "offset", NPY_FLOAT64, k, 0))))
            goto done;
        if (!lat && (oN != Py_None || oo != Py_None)) {
            ck_value_error("a rotational batch has no normal and offset (None)");
            goto done;
        }
        const int64_t *rlen = PyArray_DATA(rl), *ud = PyArray_DATA(u), *vd = PyArray_DATA(v);
        int64_t rows = 0;
        for (npy_intp e = 0; e < k; e++) {
            if (rlen[e] < 0 || ud[e] < 0 || ud[e] >= ncell || vd[e] < 0 || vd[e] >= ncell) {
                ck_value_error("rlen must be >= 0 and u, v cells of remap");
                goto done;
            }
            rows += rlen[e];
        }
        if (!(A = eg_sized(oA, "A", NPY_FLOAT64, rows, 4))
            || !(bb = eg_sized(obb, "b", NPY_FLOAT64, rows, 0)))
            goto done;
        B[i] = (eg_batch){lat, ud, vd, rlen, PyArray_DATA(A), PyArray_DATA(bb),
                          N ? PyArray_DATA(N) : NULL, off ? PyArray_DATA(off) : NULL,
                          PyArray_DATA(c), PyArray_DATA(rad), B[i].th0, B[i].th1, k, 0};
        m += k;
        R += rows;
    }
    npy_intp d1[1] = {m}, d1r[1] = {m + 1}, dR[1] = {R}, dA[2] = {R, 4}, dN[2] = {m, 4},
             dT[2] = {m, 2}, dC[2] = {m, 5};
    out[0] = PyArray_SimpleNew(1, d1, NPY_INT64);
    out[1] = PyArray_SimpleNew(1, d1, NPY_INT64);
    out[2] = PyArray_SimpleNew(1, d1, NPY_BOOL);
    out[3] = PyArray_SimpleNew(1, d1r, NPY_INT64);
    out[4] = PyArray_SimpleNew(2, dA, NPY_FLOAT64);
    out[5] = PyArray_SimpleNew(1, dR, NPY_FLOAT64);
    out[6] = PyArray_SimpleNew(2, dN, NPY_FLOAT64);
    out[7] = PyArray_SimpleNew(1, d1, NPY_FLOAT64);
    out[8] = PyArray_SimpleNew(2, dT, NPY_FLOAT64);
    out[9] = PyArray_SimpleNew(2, dC, NPY_FLOAT64);
    out[10] = PyArray_SimpleNew(1, d1, NPY_FLOAT64);
    for (int i = 0; i < 11; i++)
        if (!out[i])
            goto done;
    K = malloc(sizeof(eg_key) * (size_t)(m ? m : 1));
    /* edge g (in batch order) -> its batch, its place there and its first row */
    loc = malloc(sizeof(int64_t) * 3 * (size_t)(m ? m : 1));
    if (!K || !loc) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    int64_t at = 0;
    for (Py_ssize_t i = 0; i < nb; i++)
        for (int64_t e = 0; e < B[i].m; e++, at++) {
            int64_t a = remap[B[i].u[e]], b = remap[B[i].v[e]];
            K[at] = (eg_key){a < b ? a : b, a < b ? b : a, at};
        }
    qsort(K, (size_t)m, sizeof(eg_key), eg_key_cmp);
    /* where each edge (in batch order) starts: its batch and its rows */
    int64_t *ou = PyArray_DATA((PyArrayObject *)out[0]), *ov = PyArray_DATA((PyArrayObject *)out[1]);
    npy_bool *olat = PyArray_DATA((PyArrayObject *)out[2]);
    int64_t *orows = PyArray_DATA((PyArrayObject *)out[3]);
    double *oA = PyArray_DATA((PyArrayObject *)out[4]), *obv = PyArray_DATA((PyArrayObject *)out[5]);
    double *oN = PyArray_DATA((PyArrayObject *)out[6]), *ooff = PyArray_DATA((PyArrayObject *)out[7]);
    double *oth = PyArray_DATA((PyArrayObject *)out[8]), *octr = PyArray_DATA((PyArrayObject *)out[9]);
    double *orad = PyArray_DATA((PyArrayObject *)out[10]);
    {
        int64_t g = 0;
        for (Py_ssize_t i = 0; i < nb; i++) {
            int64_t r = 0;
            for (int64_t e = 0; e < B[i].m; e++, g++) {
                loc[3 * g] = i;
                loc[3 * g + 1] = e;
                loc[3 * g + 2] = r;
                r += B[i].rlen[e];
            }
        }
        int64_t row = 0;
        orows[0] = 0;
        for (int64_t t = 0; t < m; t++) {
            const eg_batch *bt = B + loc[3 * K[t].at];
            int64_t e = loc[3 * K[t].at + 1], r = loc[3 * K[t].at + 2], n = bt->rlen[e];
            int flip = remap[bt->u[e]] > remap[bt->v[e]];
            ou[t] = K[t].u;
            ov[t] = K[t].v;
            olat[t] = (npy_bool)bt->lat;
            memcpy(oA + 4 * row, bt->A + 4 * r, (size_t)(4 * n) * sizeof(double));
            memcpy(obv + row, bt->b + r, (size_t)n * sizeof(double));
            row += n;
            orows[t + 1] = row;
            for (int d = 0; d < 4; d++)
                oN[4 * t + d] = bt->lat ? (flip ? -bt->N[4 * e + d] : bt->N[4 * e + d]) : NAN;
            ooff[t] = bt->lat ? (flip ? -bt->off[e] : bt->off[e]) : 0.0;
            oth[2 * t] = bt->th0;
            oth[2 * t + 1] = bt->th1;
            memcpy(octr + 5 * t, bt->ctr + 5 * e, 5 * sizeof(double));
            orad[t] = bt->rad[e];
        }
    }
    Py_END_ALLOW_THREADS
    for (int i = 0; i < 11; i++)
        PyArray_CLEARFLAGS((PyArrayObject *)out[i], NPY_ARRAY_WRITEABLE);
    res = PyTuple_Pack(11, out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7],
                       out[8], out[9], out[10]);
done:
    for (int i = 0; i < 11; i++)
        Py_XDECREF(out[i]);
    free(K);
    free(loc);
    free(B);
    return res;
}

/* ---- region_rows: a full build's region rows gathered from the cells (graph._table) ----
 * Why hand-written: the rows of a city map's 84 173 regions are 2.4 million cell rows, four
 * runs per region (a cell's rows but one, twice); as NumPy that was the cells' rows stacked,
 * an index array of every row built from the runs and two fancy-indexed gathers, a quarter of
 * the graph build's time and ~30 MB of temporaries. Only copies: the values are the cells'
 * bits. */

/* region_rows(As, bs, first, second, skip, lateral) -> (A, b, rows, normal, offset): region t
   is the rows of cell first[t] but its row skip[t, 0], then those of cell second[t] but its
   row skip[t, 1] (-1: none left out), rows[t]:rows[t + 1] of A (R, 4) and b; normal[t] and
   offset[t] first[t]'s row skip[t, 0] when lateral[t] (which needs skip[t, 0] >= 0), else
   NaN and 0. Cells: As[c] (m, 4) and bs[c] (m,). Every array read-only. */
static PyObject *py_region_rows(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *As, *bs, *of, *os, *osk, *olat;
    if (!PyArg_ParseTuple(args, "OOOOOO", &As, &bs, &of, &os, &osk, &olat))
        return NULL;
    if (!PyList_Check(As) || !PyList_Check(bs)) {
        PyErr_SetString(PyExc_TypeError, "the cells' A and b must be lists");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(As);
    if (PyList_GET_SIZE(bs) != n)
        return ck_value_error("A and b must be lists of the same length");
    PyArrayObject *f = ck_array(of, "first", NPY_INT64, 1, 0);
    if (!f)
        return NULL;
    npy_intp m = PyArray_DIM(f, 0);
    PyArrayObject *sc, *sk, *lt;
    if (!(sc = eg_sized(os, "second", NPY_INT64, m, 0))
        || !(sk = eg_sized(osk, "skip", NPY_INT64, m, 2))
        || !(lt = eg_sized(olat, "lateral", NPY_BOOL, m, 0)))
        return NULL;
    const double **cA = malloc(sizeof(double *) * 2 * (size_t)(n ? n : 1));
    int64_t *cm = malloc(sizeof(int64_t) * (size_t)(n ? n : 1));
    PyObject *res = NULL, *out[5] = {NULL};
    if (!cA || !cm) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t c = 0; c < n; c++) {
        PyArrayObject *A, *b;
        if (!(A = ck_array(PyList_GET_ITEM(As, c), "A", NPY_FLOAT64, 2, 0))
            || !(b = ck_array(PyList_GET_ITEM(bs, c), "b", NPY_FLOAT64, 1, 0)))
            goto done;
        if (PyArray_DIM(A, 1) != 4 || PyArray_DIM(b, 0) != PyArray_DIM(A, 0)) {
            ck_value_error("a cell needs rows A (m, 4) and b (m,)");
            goto done;
        }
        cA[2 * c] = PyArray_DATA(A);
        cA[2 * c + 1] = PyArray_DATA(b);
        cm[c] = PyArray_DIM(A, 0);
    }
    const int64_t *fd = PyArray_DATA(f), *sd = PyArray_DATA(sc), *kd = PyArray_DATA(sk);
    const npy_bool *ld = PyArray_DATA(lt);
    int64_t R = 0;
    for (npy_intp t = 0; t < m; t++) {
        int64_t a = fd[t], b = sd[t], ka = kd[2 * t], kb = kd[2 * t + 1];
        if (a < 0 || a >= n || b < 0 || b >= n || ka < -1 || ka >= cm[a] || kb < -1
            || kb >= cm[b] || (ld[t] && ka < 0)) {
            ck_value_error("first, second must be cells and skip -1 or one of their rows "
                           "(a lateral region's first row given)");
            goto done;
        }
        R += cm[a] - (ka >= 0) + cm[b] - (kb >= 0);
    }
    npy_intp dR[1] = {R}, dA[2] = {R, 4}, dr[1] = {m + 1}, dN[2] = {m, 4}, dm[1] = {m};
    out[0] = PyArray_SimpleNew(2, dA, NPY_FLOAT64);
    out[1] = PyArray_SimpleNew(1, dR, NPY_FLOAT64);
    out[2] = PyArray_SimpleNew(1, dr, NPY_INT64);
    out[3] = PyArray_SimpleNew(2, dN, NPY_FLOAT64);
    out[4] = PyArray_SimpleNew(1, dm, NPY_FLOAT64);
    for (int i = 0; i < 5; i++)
        if (!out[i])
            goto done;
    double *oA = PyArray_DATA((PyArrayObject *)out[0]);
    double *ob = PyArray_DATA((PyArrayObject *)out[1]);
    int64_t *orow = PyArray_DATA((PyArrayObject *)out[2]);
    double *oN = PyArray_DATA((PyArrayObject *)out[3]);
    double *ooff = PyArray_DATA((PyArrayObject *)out[4]);
    Py_BEGIN_ALLOW_THREADS
    int64_t r = 0;
    orow[0] = 0;
    for (npy_intp t = 0; t < m; t++) {
        for (int side = 0; side < 2; side++) {
            int64_t c = side ? sd[t] : fd[t], k = kd[2 * t + side], mc = cm[c];
            const double *A = cA[2 * c], *b = cA[2 * c + 1];
            /* the rows before the left-out one, then those after it */
            int64_t before = k < 0 ? mc : k;
            memcpy(oA + 4 * r, A, (size_t)(4 * before) * sizeof(double));
            memcpy(ob + r, b, (size_t)before * sizeof(double));
            r += before;
            if (k >= 0 && mc - k - 1 > 0) {
                memcpy(oA + 4 * r, A + 4 * (k + 1), (size_t)(4 * (mc - k - 1)) * sizeof(double));
                memcpy(ob + r, b + k + 1, (size_t)(mc - k - 1) * sizeof(double));
                r += mc - k - 1;
            }
        }
        orow[t + 1] = r;
        if (ld[t]) {
            memcpy(oN + 4 * t, cA[2 * fd[t]] + 4 * kd[2 * t], 4 * sizeof(double));
            ooff[t] = cA[2 * fd[t] + 1][kd[2 * t]];
        } else {
            for (int d = 0; d < 4; d++)
                oN[4 * t + d] = NAN;
            ooff[t] = 0.0;
        }
    }
    Py_END_ALLOW_THREADS
    for (int i = 0; i < 5; i++)
        PyArray_CLEARFLAGS((PyArrayObject *)out[i], NPY_ARRAY_WRITEABLE);
    res = PyTuple_Pack(5, out[0], out[1], out[2], out[3], out[4]);
done:
    for (int i = 0; i < 5; i++)
        Py_XDECREF(out[i]);
    free(cA);
    free(cm);
    return res;
}

static PyMethodDef METHODS[] = {
    {"set_params", py_set_params, METH_VARARGS,
     "set_params(pivot_eps, ratio_tie, cert_feas_rel, cert_gap_rel, generic_step, "
     "null_direction_min, vertex_tight_rel, bland_after, max_iter, max_bases)"},
    {"solve_blocks", py_solve_blocks, METH_VARARGS,
     "solve_blocks(M, b, starts, X, ok): each block certified into X[i], ok[i]"},
    {"enumerate_bases", py_enumerate_bases, METH_VARARGS,
     "enumerate_bases(A, b, x0) -> (V, codes, ok)"},
    {"merge_copies", py_merge_copies, METH_VARARGS, "merge_copies(V, codes, merge_rel) -> V"},
    {"lateral_regions", py_lateral_regions, METH_VARARGS,
     "lateral_regions(As, bs, Vs, key, sid, want, theta, params) -> (u, v, ra, rb, rlen, A, b, "
     "N, off, center, radius, worst, redo, nredo)"},
    {"rotational_regions", py_rotational_regions, METH_VARARGS,
     "rotational_regions(As_k, bs_k, Vs_k, index_k, As_n, bs_n, Vs_n, index_n, margin, theta, "
     "params) -> (u, v, ik, jn, rlen, A, b, center, radius, worst, redo, nredo)"},
    {"edge_table", py_edge_table, METH_VARARGS,
     "edge_table(batches, remap) -> (u, v, lateral, rows, A, b, normal, offset, theta, center, "
     "radius)"},
    {"region_rows", py_region_rows, METH_VARARGS,
     "region_rows(As, bs, first, second, skip, lateral) -> (A, b, rows, normal, offset)"},
    {"exit_balls", py_exit_balls, METH_VARARGS,
     "exit_balls(A, b, starts, N, off, params, X, ok, worst): each region's ball in place"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_smalllp",
                                    "The compiled kernels of corral.geometry.smalllp.", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__smalllp(void)
{
    import_array();
    return PyModule_Create(&MODULE);
}
