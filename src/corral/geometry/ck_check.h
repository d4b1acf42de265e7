/*
 * ck_check.h -- argument checks and result arrays shared by corral's C extension modules
 * (_smalllp.c, ../cspace/_fastsub.c). Include after <numpy/arrayobject.h>.
 *
 * The kernels index raw buffers, so every array crossing the boundary is checked here: an
 * ndarray of the right kind and item size (float64 / int64 / bool), native byte order, aligned,
 * C-contiguous, the right number of dimensions, writeable when written. Wrong input raises
 * TypeError or ValueError, never reads out of bounds.
 */
#ifndef CORRAL_CK_CHECK_H
#define CORRAL_CK_CHECK_H

static PyObject *ck_value_error(const char *msg)
{
    PyErr_SetString(PyExc_ValueError, msg);
    return NULL;
}

static int ck_params_ready(const ck_params *p)
{
    if (!p->set) {
        PyErr_SetString(PyExc_RuntimeError, "set_params has not been called");
        return 0;
    }
    return 1;
}

/* Each module's state (one copy per module: every .c includes this header once). The
   parameters are the Python modules' named constants, set once at import (set_params). */
static ck_params PARAMS;
/* Each thread's buffers, reused from call to call (no malloc in the loops after the first
   calls; a call takes them and gives them back, so a thread never shares them). */
static _Thread_local ck_ws TLS_WS;

/* set_params(pivot_eps, ratio_tie, cert_feas_rel, cert_gap_rel, generic_step,
   null_direction_min, vertex_tight_rel, bland_after, max_iter, max_bases) */
static PyObject *py_set_params(PyObject *self, PyObject *args)
{
    (void)self;
    ck_params p;
    long long ba, mi, mb;
    if (!PyArg_ParseTuple(args, "dddddddLLL", &p.pivot_eps, &p.ratio_tie, &p.cert_feas_rel,
                          &p.cert_gap_rel, &p.generic_step, &p.null_direction_min,
                          &p.vertex_tight_rel, &ba, &mi, &mb))
        return NULL;
    p.bland_after = ba;
    p.max_iter = mi;
    p.max_bases = mb;
    p.set = 1;
    PARAMS = p;
    Py_RETURN_NONE;
}

/* obj as an ndarray of type typenum (NPY_FLOAT64, NPY_INT64 or NPY_BOOL) with ndim dims,
   C-contiguous and aligned (and writeable when write); a borrowed reference, or NULL with
   TypeError/ValueError set. */
static PyArrayObject *ck_array(PyObject *obj, const char *name, int typenum, int ndim,
                               int write)
{
    if (!PyArray_Check(obj)) {
        PyErr_Format(PyExc_TypeError, "%s must be a numpy.ndarray, not %.100s", name,
                     Py_TYPE(obj)->tp_name);
        return NULL;
    }
    PyArrayObject *a = (PyArrayObject *)obj;
    char kind = PyArray_DESCR(a)->kind;
    char want = typenum == NPY_FLOAT64 ? 'f' : typenum == NPY_INT64 ? 'i' : 'b';
    npy_intp size = typenum == NPY_BOOL ? 1 : 8;
    if (kind != want || PyArray_ITEMSIZE(a) != size || !PyArray_ISNOTSWAPPED(a)) {
        PyErr_Format(PyExc_TypeError, "%s must have dtype %s", name,
                     typenum == NPY_FLOAT64 ? "float64" : typenum == NPY_INT64 ? "int64"
                                                                                : "bool");
        return NULL;
    }
    if (PyArray_NDIM(a) != ndim) {
        PyErr_Format(PyExc_ValueError, "%s must have %d dimension(s), not %d", name, ndim,
                     PyArray_NDIM(a));
        return NULL;
    }
    if (!PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISALIGNED(a)) {
        PyErr_Format(PyExc_ValueError, "%s must be C-contiguous and aligned", name);
        return NULL;
    }
    if (write && !PyArray_ISWRITEABLE(a)) {
        PyErr_Format(PyExc_ValueError, "%s must be writeable", name);
        return NULL;
    }
    return a;
}

/* starts[0..k] non-decreasing within [0, N]. */
static int ck_check_starts(const int64_t *s, npy_intp k, npy_intp N, const char *name)
{
    for (npy_intp i = 0; i <= k; i++) {
        if (s[i] < 0 || s[i] > N || (i > 0 && s[i] < s[i - 1])) {
            PyErr_Format(PyExc_ValueError,
                         "%s must be non-decreasing offsets within [0, %zd]", name, N);
            return 0;
        }
    }
    return 1;
}

/* A new (rows, cols) float64 array, copied from src (rows * cols values) when src != NULL. */
static PyObject *ck_new_f64_2d(npy_intp rows, npy_intp cols, const double *src)
{
    npy_intp dims[2] = {rows, cols};
    PyObject *a = PyArray_SimpleNew(2, dims, NPY_FLOAT64);
    if (a && src && rows * cols > 0)
        memcpy(PyArray_DATA((PyArrayObject *)a), src, sizeof(double) * (size_t)(rows * cols));
    return a;
}

/* A new 1-D array of n items of type typenum (NPY_FLOAT64 or NPY_INT64), copied from src
   (when not NULL). */
static PyObject *ck_new_1d(npy_intp n, const void *src, int typenum)
{
    npy_intp dims[1] = {n};
    PyObject *a = PyArray_SimpleNew(1, dims, typenum);
    if (a && src && n > 0)
        memcpy(PyArray_DATA((PyArrayObject *)a), src,
               (size_t)n * (size_t)PyArray_ITEMSIZE((PyArrayObject *)a));
    return a;
}

#endif /* CORRAL_CK_CHECK_H */
