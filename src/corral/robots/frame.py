"""The abstraction's moving, stretching frame and the composition of robot motion with it.

A robot ``j`` has local coordinates ``ℓ_j`` in the abstraction's body frame (origin at the
rectangle's centre ``c``, axes rotated by ``θ``) and world position (METHOD.md section 7)

    p_j = c + R(θ) ℓ_j,
    ṗ_j = ċ + θ̇ J R(θ) ℓ_j + R(θ) ℓ̇_j,        J = [[0, -1], [1, 0]].

The middle term is the frame's rotation (the paper's eq. 2 omits it). Robots are also described
by *normalised* coordinates ``ζ = ℓ / A`` with ``A = (w/2 − r, h/2 − r)`` the half-extents of the
inner box: a disc of radius ``r`` lies in the true rectangle iff ``|ζ_x| ≤ 1`` and ``|ζ_y| ≤ 1``.

Arrays of states are ``(n, 5)`` = ``(x, y, θ, w, h)``: m, m, rad, m, m.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import CorralError
from ..geometry.angles import reduce_exact, unwrap
from ..tolerance import Tolerance

__all__ = [
    "AbstractionTrajectory",
    "RobotError",
    "rotation",
    "world_positions",
    "to_local",
    "world_velocity",
    "inner_half_extents",
]

FloatArray = NDArray[np.float64]


class RobotError(CorralError, ValueError):
    """Bad input to the robot layer (trajectory arrays, group, controller parameters)."""


def rotation(theta: ArrayLike) -> FloatArray:
    """Rotation matrices ``R(θ)``, shape ``(..., 2, 2)`` for θ of shape ``(...)`` (rad)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def world_positions(states: ArrayLike, local: ArrayLike) -> FloatArray:
    """``p = c + R(θ) ℓ``.

    Parameters
    ----------
    states : (n, 5) array_like
        Abstraction states, world frame.
    local : (n, N, 2) array_like
        Local coordinates ℓ, body frame, m.

    Returns
    -------
    (n, N, 2) ndarray, world frame, m.
    """
    S = np.asarray(states, dtype=float)
    L = np.asarray(local, dtype=float)
    R = rotation(S[:, 2])  # (n, 2, 2)
    return S[:, None, 0:2] + np.einsum("nij,nkj->nki", R, L)


def to_local(states: ArrayLike, positions: ArrayLike) -> FloatArray:
    """``ℓ = R(θ)ᵀ (p − c)``; shapes as in :func:`world_positions`."""
    S = np.asarray(states, dtype=float)
    P = np.asarray(positions, dtype=float)
    R = rotation(S[:, 2])
    return np.einsum("nji,nkj->nki", R, P - S[:, None, 0:2])


def world_velocity(states: ArrayLike, rates: ArrayLike, local: ArrayLike, local_dot: ArrayLike,
                   *, frame_motion: bool = True) -> FloatArray:
    """The world-frame robot velocity ``ṗ = ċ + θ̇ J R(θ) ℓ + R(θ) ℓ̇`` (METHOD.md section 7).

    Parameters
    ----------
    states : (n, 5) array_like
        Abstraction states.
    rates : (n, 5) array_like
        Their time derivatives ``(ẋ, ẏ, θ̇, ẇ, ḣ)``: m/s, m/s, rad/s, m/s, m/s.
    local, local_dot : (n, N, 2) array_like
        ``ℓ`` (m) and ``ℓ̇`` (m/s), body frame.
    frame_motion : bool
        Include the frame-rotation term ``θ̇ J R ℓ``. ``False`` reproduces the paper's eq. (2),
        with which robots drift relative to a turning rectangle (kept for the tests that show
        this).

    Returns
    -------
    (n, N, 2) ndarray, world frame, m/s.
    """
    S = np.asarray(states, dtype=float)
    V = np.asarray(rates, dtype=float)
    L = np.asarray(local, dtype=float)
    Ld = np.asarray(local_dot, dtype=float)
    R = rotation(S[:, 2])
    out = V[:, None, 0:2] + np.einsum("nij,nkj->nki", R, Ld)
    if frame_motion:
        RL = np.einsum("nij,nkj->nki", R, L)
        JRL = np.stack([-RL[..., 1], RL[..., 0]], axis=-1)
        out = out + V[:, None, 2:3] * JRL
    return out


def inner_half_extents(states: ArrayLike, radius: float) -> FloatArray:
    """Half-extents ``A = (w/2 − r, h/2 − r)`` of the box robot centres must stay in, m.

    Parameters
    ----------
    states : (n, 5) array_like
    radius : float
        Robot radius r, m.

    Returns
    -------
    (n, 2) ndarray (may be ≤ 0 when the rectangle is too small for a robot).
    """
    S = np.asarray(states, dtype=float)
    return S[..., 3:5] / 2.0 - radius


def disc_escape(states: ArrayLike, local: ArrayLike, radius: float) -> FloatArray:
    """``(n_t, N)`` penetration (m) of each disc outside the true rectangle, 0 when inside:
    ``max(|ℓ_x| + r − w/2, |ℓ_y| + r − h/2, 0)`` for local positions ``local`` (n_t, N, 2)
    (:func:`to_local`) of discs of radius ``radius`` (m) in rectangles ``states`` (n_t, 5)."""
    A = inner_half_extents(states, radius)[:, None, :]
    return np.maximum(np.max(np.abs(np.asarray(local, dtype=float)) - A, axis=-1), 0.0)


def min_centre_distances(positions: ArrayLike) -> FloatArray:
    """``(n_t,)`` smallest centre-to-centre distance (m) among the N robots of each sample of
    ``positions`` (n_t, N, 2); ``inf`` for fewer than two robots. A k-d tree per sample:
    ``O(N log N)`` each (SciPy, imported here so that importing this module stays NumPy
    only)."""
    from scipy.spatial import cKDTree

    P = np.asarray(positions, dtype=float)
    out = np.full(P.shape[0], np.inf)
    if P.shape[1] < 2:
        return out
    for i, X in enumerate(P):
        d, _ = cKDTree(X).query(X, k=2)
        out[i] = d[:, 1].min()
    return out


@dataclass(frozen=True, eq=False)
class AbstractionTrajectory:
    """A sampled abstraction trajectory, θ unwrapped, with its rates.

    Between samples the state is interpolated linearly (so the rates are piecewise constant);
    this is how the robot simulation moves the frame between samples.

    Attributes
    ----------
    t : (n,) ndarray
        Strictly increasing sample times, s (repeated input samples removed).
    states : (n, 5) ndarray
        ``(x, y, θ, w, h)`` with θ unwrapped (rad).
    sample_rates : (n, 5) ndarray
        Rates at the samples: given, or second-order finite differences (``numpy.gradient``).
    """

    t: FloatArray
    states: FloatArray
    sample_rates: FloatArray

    @classmethod
    def from_arrays(cls, t: ArrayLike, states: ArrayLike, rates: ArrayLike | None = None, *,
                    tol: Tolerance) -> AbstractionTrajectory:
        """Validate and wrap trajectory arrays.

        Parameters
        ----------
        t : (n,) array_like
            Times, s, non-decreasing, at least 2 distinct. A repeated time must repeat the
            state (within ``tol.feas``, θ within ``tol.angle``); the repeat is dropped.
        states : (n, 5) array_like
            ``(x, y, θ, w, h)``; θ in rad (unwrapped here).
        rates : (n, 5) array_like, optional
            ``(ẋ, ẏ, θ̇, ẇ, ḣ)`` at the samples (e.g. the controller's ``u_A``); by default
            finite differences of ``states``.
        tol : Tolerance

        Raises
        ------
        RobotError
            Wrong shapes, non-finite values, times decreasing, a repeated time with a different
            state, non-positive w or h.
        """
        T = np.asarray(t, dtype=float)
        S = np.array(states, dtype=float)
        if T.ndim != 1 or T.size < 2:
            raise RobotError(f"t must be 1-D with at least 2 samples, got shape {T.shape}")
        if S.shape != (T.size, 5):
            raise RobotError(f"states must have shape ({T.size}, 5), got {S.shape}")
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(S))):
            raise RobotError("t and states must be finite")
        dT = np.diff(T)
        if np.any(dT < 0):
            raise RobotError("t must be non-decreasing")
        dup = np.flatnonzero(dT == 0)
        if dup.size:
            # repeated samples (e.g. a cell transition logged twice) must repeat the state
            d = S[dup + 1] - S[dup]
            d[:, 2] = reduce_exact(d[:, 2])
            bad = (np.max(np.abs(d[:, [0, 1, 3, 4]]), axis=1) > tol.feas) | (
                np.abs(d[:, 2]) > tol.angle)
            if np.any(bad):
                i = int(dup[np.argmax(bad)])
                raise RobotError(f"two samples at t={T[i]:g} with different states: the "
                                 "abstraction jumps")
            keep = np.ones(T.size, dtype=bool)
            keep[dup + 1] = False
            T, S = T[keep], S[keep]
            if rates is not None:
                rates = np.asarray(rates, dtype=float)[keep]
        if T.size < 2:
            raise RobotError("need at least 2 distinct sample times")
        if np.any(S[:, 3:5] <= 0):
            raise RobotError("width and height must be positive")
        S[:, 2] = unwrap(S[:, 2])
        if rates is None:
            V = np.gradient(S, T, axis=0)
        else:
            V = np.asarray(rates, dtype=float)
            if V.shape != S.shape or not np.all(np.isfinite(V)):
                raise RobotError(f"rates must be finite with shape {S.shape}, got {V.shape}")
        from ..geometry.hpoly import readonly  # SciPy: here, not when the module is imported

        return cls(readonly(T), readonly(S), readonly(V))

    @property
    def n(self) -> int:
        return int(self.t.size)

    @cached_property
    def interval_rates(self) -> FloatArray:
        """``(n − 1, 5)`` constant rates of the linear interpolation on each interval."""
        from ..geometry.hpoly import readonly

        return readonly(np.diff(self.states, axis=0) / np.diff(self.t)[:, None])

    def at(self, tq: ArrayLike) -> FloatArray:
        """States at times ``tq`` (linear interpolation, clamped to the ends), ``(m, 5)``."""
        q = np.atleast_1d(np.asarray(tq, dtype=float))
        return np.stack([np.interp(q, self.t, self.states[:, i]) for i in range(5)], axis=-1)

    def max_relative_rate(self, radius: float) -> float:
        """Largest rate (1/s) at which the frame moves robots relative to their box.

        ``max(|θ̇|, |ȧ|/a, |ḃ|/b)`` over the samples (``sample_rates``) and the intervals
        (``interval_rates``, with the smaller half-extents of the two ends), where ``(a, b)``
        are the inner half-extents. Translation does not move robots relative to the box.
        ``inf`` when the inner box is empty somewhere.
        """
        A = inner_half_extents(self.states, radius)
        if np.any(A <= 0):
            return float("inf")
        Ai = np.minimum(A[:-1], A[1:])

        def rate(V: FloatArray, Ah: FloatArray) -> float:
            V = np.asarray(V)
            return float(np.max(np.maximum(np.abs(V[:, 2]),
                                           np.max(np.abs(V[:, 3:5]) / 2.0 / Ah, axis=1))))

        return max(rate(self.sample_rates, A), rate(self.interval_rates, Ai))
