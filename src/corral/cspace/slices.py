"""θ-slices and the over-approximating box (METHOD.md section 2).

Every rectangle with θ in slice k lies in the box centred at c with axes r1, r2 (at the slice's
mid-angle) and half-extents ``[W, H] = M_k @ [w, h]`` with

    M_k = [[κ/2, σ/2], [σ/2, κ/2]],   σ = sin(min(δ, π/2)),  δ = Δθ/2,

κ = cos δ when the shape constraints force h/w ≥ tan δ and w/h ≥ tan δ, else κ = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry.angles import TWO_PI, offset_from, wrap_to
from ..geometry.hpoly import readonly
from ..scenario import Abstraction
from ..tolerance import Tolerance

__all__ = ["Slice", "make_slices", "tight_kappa_ok", "wrap_angle"]

FloatArray = NDArray[np.float64]


def wrap_angle(theta: float | FloatArray, offset: float = 0.0) -> float | FloatArray:
    """Map θ (rad) into ``[offset, offset + 2π)`` (:func:`corral.geometry.angles.wrap_to`)."""
    return wrap_to(theta, offset)


def tight_kappa_ok(abstraction: Abstraction, delta: float, *, tol: Tolerance) -> bool:
    """True when κ = cos δ is valid: every allowed shape has h/w ≥ tan δ and w/h ≥ tan δ.

    Both ratios are linear in s, so it suffices to check the vertices of the shape polygon.
    """
    if delta >= math.pi / 4:
        return False
    t = math.tan(delta)
    V = abstraction.shape_vertices
    return bool(np.all(V[:, 1] - t * V[:, 0] >= -tol.feas)
                and np.all(V[:, 0] - t * V[:, 1] >= -tol.feas))


@dataclass(frozen=True, eq=False)
class Slice:
    """One θ-slice ``[lo, hi]`` (rad) and its over-approximating box.

    Attributes
    ----------
    index : int
    lo, hi : float
        Slice bounds, rad, ``hi - lo = Δθ``; ``lo`` in ``[offset, offset + 2π)``.
    kappa : float
        κ (cos δ or 1).
    M : (2, 2) ndarray
        ``[W, H] = M @ [w, h]``: half-extents of the box along r1, r2, m.
    axes : (2, 2) ndarray
        Rows r1 and r2 (world frame).
    """

    index: int
    lo: float
    hi: float
    kappa: float
    M: FloatArray
    axes: FloatArray

    @property
    def mid(self) -> float:
        return 0.5 * (self.lo + self.hi)

    @property
    def half(self) -> float:
        return 0.5 * (self.hi - self.lo)

    def contains_angle(self, theta: float | FloatArray, *, tol: Tolerance):
        """Whether θ (rad, any value) lies in the closed slice: a ``bool`` for a Python
        ``float`` θ, else a boolean array (NumPy's scalar for a 0-d one)."""
        if type(theta) is float:
            # offset_from's scalar path (Python %, bit-equal to np.mod) and the same two
            # comparisons, without NumPy's ~5 us on a 0-d array (a lazy plan asks each slice
            # for its start and goal)
            t0 = offset_from(theta, float(self.lo))
            return t0 <= (self.hi - self.lo) + tol.angle or t0 >= TWO_PI - tol.angle
        t = offset_from(np.asarray(theta, float), self.lo)  # in [0, 2π)
        return (t <= (self.hi - self.lo) + tol.angle) | (t >= TWO_PI - tol.angle)

    def box_support(self, U: FloatArray) -> FloatArray:
        """Coefficients ``q`` with ``h_box(u) = q . (w, h)`` for every row u of ``U``, (m, 2)."""
        P = np.abs(np.asarray(U, float) @ self.axes.T)  # |u.r1|, |u.r2|
        return P @ self.M


def make_slices(abstraction: Abstraction, *, tol: Tolerance) -> tuple[Slice, ...]:
    """The q slices of an abstraction, with κ chosen by the rule of METHOD.md section 2."""
    q = abstraction.num_slices
    d = abstraction.slice_width
    off = float(wrap_angle(abstraction.slice_offset, -math.pi))  # in [-π, π)
    delta = d / 2.0
    kappa = math.cos(delta) if tight_kappa_ok(abstraction, delta, tol=tol) else 1.0
    sig = math.sin(min(delta, math.pi / 2))
    M = readonly([[kappa / 2, sig / 2], [sig / 2, kappa / 2]])
    los = [off + k * d for k in range(q)]
    axes = []
    for lo in los:
        mid = lo + delta
        c, s = math.cos(mid), math.sin(mid)
        axes.append([[c, s], [-s, c]])
    # every slice's axes in one read-only (q, 2, 2) array, each slice holding a view (one
    # array instead of q); each Slice's fields written to its dict at once, as the frozen
    # dataclass' __init__ would set them one by one (~1 us a slice)
    AX = readonly(np.array(axes, float).reshape(q, 2, 2))
    out = []
    new = object.__new__
    for k, lo in enumerate(los):
        sl = new(Slice)
        sl.__dict__.update(index=k, lo=lo, hi=lo + d, kappa=kappa, M=M, axes=AX[k])
        out.append(sl)
    return tuple(out)
