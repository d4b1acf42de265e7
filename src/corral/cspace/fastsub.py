"""The subtraction step of :mod:`corral.cspace.decompose`, compiled (C: ``_fastsub.c`` beside
this file, built by ``pip install`` as ``corral.cspace._fastsub``, on the LP and vertex kernels
of ``corral/geometry/smalllp_core.h``).

:func:`decompose_steps` runs every step of a decomposition (one obstacle after the other) in
one compiled call, stopping at a step that gives up; :func:`subtract_flat` is one step.
:func:`subtract_flat` does what :func:`corral.cspace.decompose.subtract_all` does for a list
of pieces held as flat arrays, in one compiled call: the vertex-sign tests, the order of the
cutting rows, the overlap and candidate LPs (:mod:`corral.geometry.smalllp`'s certified
kernel), the vertices of the new pieces (the basis search) and their irredundant rows. It
gives up (``ok = False``) wherever the Python path would ask HiGHS (an LP the kernel cannot
certify, a radius near 0 or ``min_radius``) or Qhull (a basis search that gives up); the
caller then runs the Python path for that step, so every decision is the same.

Flat pieces: rows ``A[ra[i]:ra[i+1]]``, ``b[...]``; vertices ``V[va[i]:va[i+1]]``;
``C[i]`` the Chebyshev centre, ``R[i]`` the radius.

Like :mod:`corral.geometry.smalllp`, importing this module raises an :class:`ImportError` naming
the fix (``pip install -e .``) when the extension module is not built.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..geometry.smalllp import (
    BLAND_AFTER,
    CERT_FEAS_REL,
    CERT_GAP_REL,
    GENERIC_STEP,
    MAX_BASES,
    MAX_ITER,
    NULL_DIRECTION_MIN,
    PIVOT_EPS,
    RATIO_TIE,
    VERTEX_TIGHT_REL,
    kernel_import_error,
)

try:  # the compiled kernels (C, built by pip install: setup.py)
    from ._fastsub import decompose as _c_decompose
    from ._fastsub import make_piece as _c_make_piece
    from ._fastsub import set_params as _c_set_params
    from ._fastsub import subtract as _c_subtract
except ImportError as exc:  # pragma: no cover - a broken install
    raise kernel_import_error("corral.cspace._fastsub", exc) from exc

__all__ = ["Flat", "decompose_steps", "subtract_flat", "make_piece_flat"]

#: Flat pieces: (A, b, ra, V, va, C, R), see the module docstring.
Flat = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64],
             NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]


_c_set_params(PIVOT_EPS, RATIO_TIE, CERT_FEAS_REL, CERT_GAP_REL, GENERIC_STEP,
              NULL_DIRECTION_MIN, VERTEX_TIGHT_REL, BLAND_AFTER, MAX_ITER, MAX_BASES)


def _f64(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(x, dtype=np.float64)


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
    out, n_lp = _c_subtract(_f64(A), _f64(b), np.ascontiguousarray(ra, np.int64), _f64(V),
                            np.ascontiguousarray(va, np.int64), _f64(C), _f64(R), _f64(G),
                            _f64(f), float(feas), float(min_radius), float(rel_feas),
                            float(guard_rel), float(merge_rel))
    return out, int(n_lp)


def decompose_steps(flat: Flat,
                    obstacles: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
                    start: int, *, feas: float, min_radius: float, rel_feas: float,
                    guard_rel: float, merge_rel: float) -> tuple[Flat | None, int, int]:
    """The subtraction steps of ``obstacles[start:]`` in turn, in one compiled call (each as
    :func:`subtract_flat`, on the previous step's pieces), up to the first step that gives up
    or leaves no piece.

    Why one call: a task's steps as separate calls cost a NumPy round trip each (7 arrays
    built, then checked and read again by the next step) for ~0.1 ms of kernel work.

    Parameters
    ----------
    obstacles : sequence of (G, f)
        Each obstacle's rows ``G z <= f`` (float64, C-contiguous: converted here when not).

    Returns
    -------
    flat, stop, n_lp
        ``flat``: the pieces after the last step that ran (``None`` when none did: ``flat``
        is still the input); ``stop``: the step that gave up (the caller runs
        :func:`corral.cspace.decompose.subtract_all` for it and continues at ``stop + 1``),
        ``len(obstacles)`` when none did; ``n_lp``: the LPs solved.
    """
    A, b, ra, V, va, C, R = flat
    obs = [(_f64(G), _f64(f)) for G, f in obstacles]
    out, stop, n_lp = _c_decompose(_f64(A), _f64(b), np.ascontiguousarray(ra, np.int64),
                                   _f64(V), np.ascontiguousarray(va, np.int64), _f64(C),
                                   _f64(R), obs, int(start), float(feas), float(min_radius),
                                   float(rel_feas), float(guard_rel), float(merge_rel))
    return out, int(stop), int(n_lp)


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
    keep, V, x, status = _c_make_piece(_f64(A), _f64(b), float(min_radius), float(feas),
                                       float(rel_feas), float(guard_rel), float(merge_rel))
    return keep, V, x, int(status)
