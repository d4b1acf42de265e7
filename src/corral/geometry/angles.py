"""θ wrapping (rad) in one place: every reduction of an angle in corral is one of these.

NumPy only (no SciPy, no Shapely), so that :mod:`corral.policy` imports it on a robot.
Each function takes a real scalar or an array: a Python or NumPy scalar in gives a Python
``float`` out (same bits; the scalar paths of the policy stay cheap), an array gives an
``ndarray`` (NumPy's scalar for a 0-d one), computed element-wise with broadcasting.

Three conventions, kept apart on purpose because they round differently:

* ``mod`` — :func:`offset_from`, :func:`wrap_to`, :func:`offset_near`, :func:`wrap_near`:
  ``θ − ref`` taken modulo ``fl(2π)`` (``np.mod`` / Python ``%``: same result), a half-open
  range (closed by rounding: a tiny negative ``θ − ref`` gives exactly ``fl(2π)``). Fast; off by
  ``θ/2π · (2π − fl(2π))`` for huge θ (radians near 10¹⁷).
* IEEE remainder — :func:`remainder_offset`, :func:`remainder_near`: ``math.remainder`` by
  ``fl(2π)``, the closed range ``[ref − π, ref + π]`` with ties to the even multiple.
* exact — :func:`reduce_exact`: ``atan2(sin θ, cos θ)`` in ``(−π, π]``; the sine and cosine
  reduce the argument exactly, so it is right for any finite θ (the verifier's reading of θ).

:func:`unwrap` removes the 2π jumps of a sampled θ (``np.unwrap``).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TWO_PI",
    "offset_from",
    "offset_near",
    "reduce_exact",
    "remainder_near",
    "remainder_offset",
    "unwrap",
    "wrap_near",
    "wrap_to",
]

#: ``fl(2π)`` (rad), the period every function here reduces by.
TWO_PI = 2.0 * math.pi

FloatArray = NDArray[np.float64]
Angle = float | FloatArray


def _mod(x: float | ArrayLike) -> Angle:
    """``x mod 2π`` in ``[0, 2π)`` (rad); Python ``%`` for a float (bit-equal to ``np.mod``)."""
    if isinstance(x, float):
        return x % TWO_PI
    return np.mod(np.asarray(x, dtype=float), TWO_PI)


def _ref(x: float | ArrayLike) -> float | FloatArray:
    """A Python ``float`` for a real scalar (``float(np.float64)`` keeps the bits), else an
    array."""
    if isinstance(x, (float, int)):
        return float(x)
    return np.asarray(x, dtype=float)


@overload
def offset_from(theta: float, lo: float = ...) -> float: ...
@overload
def offset_from(theta: ArrayLike, lo: ArrayLike = ...) -> Angle: ...
def offset_from(theta: float | ArrayLike, lo: float | ArrayLike = 0.0) -> Angle:
    """How far θ lies past ``lo`` going counter-clockwise: ``(θ − lo) mod 2π``.

    Parameters
    ----------
    theta, lo : float or array_like
        Angles (rad), any finite values; broadcast together.

    Returns
    -------
    float or ndarray
        In ``[0, 2π)`` (rad); exactly ``fl(2π)`` when ``θ − lo`` is a tiny negative number
        (``−2⁻⁵²`` mod 2π rounds up).
    """
    if type(theta) is float and type(lo) is float:  # the policy's scalar path: no conversion
        return (theta - lo) % TWO_PI
    return _mod(_ref(theta) - _ref(lo))


@overload
def wrap_to(theta: float, lo: float = ...) -> float: ...
@overload
def wrap_to(theta: ArrayLike, lo: ArrayLike = ...) -> Angle: ...
def wrap_to(theta: float | ArrayLike, lo: float | ArrayLike = 0.0) -> Angle:
    """θ moved by whole turns into ``[lo, lo + 2π)``: ``lo + (θ − lo) mod 2π``.

    Parameters
    ----------
    theta, lo : float or array_like
        Angles (rad); broadcast together.

    Returns
    -------
    float or ndarray
        In ``[lo, lo + 2π)`` (rad; the upper end can be reached by rounding of the sum).
    """
    lo_ = _ref(lo)
    return lo_ + _mod(_ref(theta) - lo_)


@overload
def offset_near(theta: float, ref: float = ...) -> float: ...
@overload
def offset_near(theta: ArrayLike, ref: ArrayLike = ...) -> Angle: ...
def offset_near(theta: float | ArrayLike, ref: float | ArrayLike = 0.0) -> Angle:
    """The signed angle from ``ref`` to θ: ``(θ − ref + π) mod 2π − π``.

    Parameters
    ----------
    theta, ref : float or array_like
        Angles (rad); broadcast together.

    Returns
    -------
    float or ndarray
        In ``[−π, π)`` (rad), up to rounding (``π`` itself can come out).
    """
    return _mod(_ref(theta) - _ref(ref) + math.pi) - math.pi


@overload
def wrap_near(theta: float, ref: float) -> float: ...
@overload
def wrap_near(theta: ArrayLike, ref: ArrayLike) -> Angle: ...
def wrap_near(theta: float | ArrayLike, ref: float | ArrayLike) -> Angle:
    """θ moved by whole turns next to ``ref``: ``ref + (θ − ref + π) mod 2π − π``.

    Parameters
    ----------
    theta, ref : float or array_like
        Angles (rad); broadcast together.

    Returns
    -------
    float or ndarray
        In ``[ref − π, ref + π)`` (rad), up to the rounding of the sum.
    """
    if type(theta) is float and type(ref) is float:  # the policy's scalar path
        return ref + ((theta - ref + math.pi) % TWO_PI) - math.pi
    ref_ = _ref(ref)
    return ref_ + _mod(_ref(theta) - ref_ + math.pi) - math.pi


_REMAINDER = np.frompyfunc(math.remainder, 2, 1)


@overload
def remainder_offset(theta: float, ref: float = ...) -> float: ...
@overload
def remainder_offset(theta: ArrayLike, ref: ArrayLike = ...) -> Angle: ...
def remainder_offset(theta: float | ArrayLike, ref: float | ArrayLike = 0.0) -> Angle:
    """The signed angle from ``ref`` to θ by the IEEE remainder: ``remainder(θ − ref, 2π)``.

    Parameters
    ----------
    theta, ref : float or array_like
        Angles (rad); broadcast together.

    Returns
    -------
    float or ndarray
        In ``[−π, π]`` (rad); a tie goes to the even number of turns.
    """
    d = _ref(theta) - _ref(ref)
    if isinstance(d, float):
        return math.remainder(d, TWO_PI)
    return np.asarray(_REMAINDER(d, TWO_PI), dtype=float)


@overload
def remainder_near(theta: float, ref: float) -> float: ...
@overload
def remainder_near(theta: ArrayLike, ref: ArrayLike) -> Angle: ...
def remainder_near(theta: float | ArrayLike, ref: float | ArrayLike) -> Angle:
    """θ moved by whole turns next to ``ref`` by the IEEE remainder:
    ``ref + remainder(θ − ref, 2π)``.

    Parameters
    ----------
    theta, ref : float or array_like
        Angles (rad); broadcast together.

    Returns
    -------
    float or ndarray
        In ``[ref − π, ref + π]`` (rad), up to the rounding of the sum.
    """
    return _ref(ref) + remainder_offset(theta, ref)


def reduce_exact(theta: ArrayLike) -> FloatArray:
    """Angles reduced to ``(−π, π]`` exactly: ``atan2(sin θ, cos θ)``.

    NumPy's sine and cosine reduce the argument exactly, unlike ``θ mod fl(2π)``, which is off
    by ``θ/2π · (2π − fl(2π))`` — radians for θ ≈ 10¹⁷.

    Parameters
    ----------
    theta : array_like
        Angles (rad), any finite values.

    Returns
    -------
    ndarray
        In ``(−π, π]`` (rad), the shape of ``theta``.
    """
    th = np.asarray(theta, dtype=float)
    return np.arctan2(np.sin(th), np.cos(th))


def unwrap(theta: ArrayLike) -> FloatArray:
    """A sampled θ with its jumps of more than π replaced by their 2π complement (``np.unwrap``
    along the last axis).

    Parameters
    ----------
    theta : array_like
        Angles (rad) in sample order.

    Returns
    -------
    ndarray
        The same angles plus whole turns, continuous where the samples are closer than π.
    """
    return np.unwrap(np.asarray(theta, dtype=float))
