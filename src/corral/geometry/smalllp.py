"""A compiled kernel for many small dense linear programmes (the Chebyshev-ball LPs).

Every LP of the C-space build has the form ``maximise x[-1] subject to M x <= b`` with
n = 5 variables (z in R^4 and the radius) and 10-60 rows. HiGHS solves one in ~0.1-0.3 ms,
most of it set-up; this kernel, written in C (``smalllp_core.h`` beside this file, built by
``pip install`` as the extension module ``corral.geometry._smalllp``; the tolerances below are
passed to it once, at import), solves one in a few microseconds. No library solves thousands of
5-variable LPs and enumerates their vertices at that cost, hence hand-written C.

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
* ``lateral_regions``, ``rotational_regions``, ``exit_balls``, ``edge_table`` and
  ``region_rows`` -- the exit regions of :mod:`corral.planning.graph` (each task of a full
  build and each of a lazy build's ``lateral_edges``/``rotational_edges`` in one call:
  candidate pairs by a sweep over the cells' boxes, their regions' rows, Chebyshev balls and
  the edge test; stacked regions' balls, for the tests' oracle; a lazy graph's edge table; a
  full graph's region rows gathered from the cells), compiled because that path was
  ~100 NumPy calls on arrays of a few rows per call, and most of a city map's graph time.
  Their arithmetic is the former NumPy path's (tests/graph_oracle.py), operation for
  operation (NumPy's einsum order over 4 and 5 terms included), so the two give the same
  bits; graph.py documents the arguments and tests/test_graph_kernel.py compares the two.

If the extension module does not load (corral installed without building it, or a failed
build), importing this module raises an :class:`ImportError` that names the fix (reinstall with
``pip install -e .``, which needs a C compiler): corral does not fall back silently to a path
hundreds of times slower. After editing the C sources, ``pip install -e .`` rebuilds them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def kernel_import_error(module: str, exc: ImportError) -> ImportError:
    """The error of a compiled kernel that is not built or does not load: it names the fix
    (corral does not fall back to a slower path silently)."""
    return ImportError(
        f"corral's compiled kernel {module} is not built or does not load ({exc}); reinstall "
        "corral with `pip install -e .` (or `pip install .`) from its source tree, which needs "
        "a C compiler (gcc or clang) and the Python headers")


try:  # the compiled kernels (C, built by pip install: setup.py)
    from ._smalllp import (  # noqa: F401 - the graph's kernels, called as smalllp.<name>
        edge_table,
        exit_balls,
        lateral_regions,
        region_rows,
        rotational_regions,
    )
    from ._smalllp import enumerate_bases as _c_enumerate_bases
    from ._smalllp import merge_copies as _c_merge_copies
    from ._smalllp import set_params as _c_set_params
    from ._smalllp import solve_blocks as _c_solve_blocks
except ImportError as exc:  # pragma: no cover - a broken install
    raise kernel_import_error("corral.geometry._smalllp", exc) from exc

__all__ = ["solve_max_last", "enumerate_vertices", "merged_vertices",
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
        _c_solve_blocks(M, b, st, X, ok)
    X[~ok] = np.nan
    return X, ok


#: Slack (× ``max(1, max |b|)``) within which a row counts as tight at a vertex when the
#: vertex enumeration (:func:`enumerate_vertices`) looks for the rows that enter a basis.
#: Numerical, for doubles (the merge grid of the vertices is ``VERTEX_MERGE_REL`` = 1e-10).
VERTEX_TIGHT_REL = 1e-11
#: Most bases the vertex enumeration visits before giving up (the caller then asks Qhull).
MAX_BASES = 20000


_c_set_params(PIVOT_EPS, RATIO_TIE, CERT_FEAS_REL, CERT_GAP_REL, GENERIC_STEP,
              NULL_DIRECTION_MIN, VERTEX_TIGHT_REL, BLAND_AFTER, MAX_ITER, MAX_BASES)


def enumerate_bases(A: FloatArray, b: FloatArray, x0: FloatArray
                    ) -> tuple[FloatArray, NDArray[np.int64], bool]:
    """All feasible bases of the bounded polytope ``{A x <= b}`` (``x0`` strictly inside).

    Method: from ``x0`` to a vertex, moving in the null space of the rows met so far (first
    along the fixed generic direction ``(1, 1 + GENERIC_STEP, ...)``, then unit vectors); then
    a depth-first search over basis pivots (one row leaves, every row tight within
    ``VERTEX_TIGHT_REL × max(1, max |b|)`` at the end of the edge may enter), the bases seen
    kept as codes (sorted row indices in base m) in a hash set. Compiled
    (``ck_enumerate_bases`` in ``smalllp_core.h``).

    Parameters
    ----------
    A : (m, d) float64 C-contiguous ndarray
    b : (m,) float64 ndarray
    x0 : (d,) float64 ndarray

    Returns
    -------
    V, codes, ok
        ``V`` (k, d) the vertex of each basis, ``codes`` (k,) int64 the bases, ``ok`` False
        when the search gave up (an unbounded set, a singular basis, more than
        :data:`MAX_BASES` bases; then ``V`` and ``codes`` are empty).
    """
    V, codes, ok = _c_enumerate_bases(A, b, x0)
    return V, codes, bool(ok)


def merge_copies(V: FloatArray, codes: NDArray[np.int64], merge_rel: float) -> FloatArray:
    """The vertices ``V`` (one per basis) merged on the grid ``merge_rel × max(1, max |V|)``
    and sorted by their grid key (lexicographic); of each group the copy of the lowest basis
    code is kept. Compiled (``ck_merge_copies`` in ``smalllp_core.h``)."""
    return _c_merge_copies(V, codes, float(merge_rel))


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
