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

static PyMethodDef METHODS[] = {
    {"set_params", py_set_params, METH_VARARGS,
     "set_params(pivot_eps, ratio_tie, cert_feas_rel, cert_gap_rel, generic_step, "
     "null_direction_min, vertex_tight_rel, bland_after, max_iter, max_bases)"},
    {"solve_blocks", py_solve_blocks, METH_VARARGS,
     "solve_blocks(M, b, starts, X, ok): each block certified into X[i], ok[i]"},
    {"enumerate_bases", py_enumerate_bases, METH_VARARGS,
     "enumerate_bases(A, b, x0) -> (V, codes, ok)"},
    {"merge_copies", py_merge_copies, METH_VARARGS, "merge_copies(V, codes, merge_rel) -> V"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_smalllp",
                                    "The compiled kernels of corral.geometry.smalllp.", -1,
                                    METHODS};

PyMODINIT_FUNC PyInit__smalllp(void)
{
    import_array();
    return PyModule_Create(&MODULE);
}
