"""Differential-drive (unicycle) robots and the speed the abstraction may have so robots follow.

A unicycle at axle centre ``p`` with heading φ moves by ``ṗ = v (cos φ, sin φ)``, ``φ̇ = ω``
with ``|v| <= v_max`` and ``|ω| <= ω_max``. Its *controlled point*
``q = p + ε (cos φ, sin φ)`` (ε > 0, the look-ahead distance) is a holonomic integrator:
``q̇ = M(φ) (v, ω)`` with ``M(φ) = [[cos φ, −ε sin φ], [sin φ, ε cos φ]]``, invertible, so a
wanted ``q̇ = u`` is met exactly by

    v = cos φ u_x + sin φ u_y,      ω = (−sin φ u_x + cos φ u_y) / ε.

Since ``|v| <= |u|`` and ``|ω| <= |u| / ε``, every ``u`` in the disc of radius
``min(v_max, ε ω_max)`` (:func:`command_radius`) respects both limits. The disc centre ``p`` is
at distance ε from ``q``, so a disc of radius ``r + ε`` around ``q`` holds the robot's disc:
the robot-level laws place ``q`` with radius ``r + ε`` (docs/robots.md, "Differential-drive
robots"). Holonomic robots are the case ε = 0, ``q = p``, ``u = ṗ``.

:func:`follow_speed` is the bound on the abstraction's speed that robots with a command radius
``U`` can follow: a robot at ``ℓ = A ζ`` (``|ζ_i| <= 1``) is moved by the frame at
``ċ + θ̇ J R ℓ + R Ȧ ζ``, of norm at most ``‖ċ‖ + |θ̇| ρ_max + ½ ‖(ẇ, ḣ)‖``, with ρ_max the
largest half-diagonal the shape rows allow (:func:`max_half_diagonal`); under the plan's speed
limit ``s`` (norm or axis, scaled metric ``(x, y, ℓ_θ θ, w, h)``) this is at most ``κ s``
(:func:`feedforward_factor`), and the robots keep the share :data:`CORRECTION_SHARE` of ``U``
for their own correction (the gain term): ``κ s <= (1 − CORRECTION_SHARE) U``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.config import (
    CORRECTION_SHARE,
    feedforward_factor,
    follow_speed,
    max_half_diagonal,
)

__all__ = ["CORRECTION_SHARE", "command_radius", "control_points", "unicycle_commands",
           "integrate_unicycle", "max_half_diagonal", "feedforward_factor", "follow_speed"]

FloatArray = NDArray[np.float64]

#: |ω dt| below this (rad) integrates as a straight step (sin x / x = 1 to double precision);
#: numerical, not a tolerance.
STRAIGHT_TURN = 1e-9


def command_radius(max_speed: float, max_turn_rate: float, lookahead: float) -> float:
    """``min(v_max, ε ω_max)`` (m/s): the disc of controlled-point velocities a unicycle meets
    within ``|v| <= max_speed`` (m/s) and ``|ω| <= max_turn_rate`` (rad/s); ``max_speed`` for
    ε = 0 (holonomic)."""
    if lookahead == 0.0:
        return float(max_speed)
    return float(min(max_speed, lookahead * max_turn_rate))


def control_points(poses: ArrayLike, lookahead: float) -> FloatArray:
    """``q = p + ε (cos φ, sin φ)`` (N, 2), world frame, m, of poses ``(x, y, φ)`` (N, 3)."""
    P = np.asarray(poses, dtype=float)
    if lookahead == 0.0:
        return P[:, 0:2].copy()
    return P[:, 0:2] + lookahead * np.column_stack([np.cos(P[:, 2]), np.sin(P[:, 2])])


def unicycle_commands(poses: ArrayLike, u: ArrayLike, lookahead: float) -> FloatArray:
    """``(v, ω)`` (N, 2; m/s, rad/s) that move the controlled points at ``u`` (N, 2, m/s):
    ``v = h · u``, ``ω = h⊥ · u / ε`` with ``h = (cos φ, sin φ)``, ``h⊥ = (−sin φ, cos φ)``."""
    P = np.asarray(poses, dtype=float)
    U = np.asarray(u, dtype=float)
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    v = c * U[:, 0] + s * U[:, 1]
    w = (-s * U[:, 0] + c * U[:, 1]) / lookahead
    return np.column_stack([v, w])


def integrate_unicycle(poses: ArrayLike, commands: ArrayLike, dt: float) -> FloatArray:
    """Poses after holding ``(v, ω)`` for ``dt`` seconds (the exact arc), (N, 3); φ is not
    wrapped (continuous)."""
    P = np.asarray(poses, dtype=float)
    C = np.asarray(commands, dtype=float)
    v, w = C[:, 0], C[:, 1]
    phi = P[:, 2]
    dphi = w * dt
    small = np.abs(dphi) < STRAIGHT_TURN
    # chord length / v·dt = sinc(dphi/2); direction at phi + dphi/2
    half = 0.5 * dphi
    k = np.where(small, 1.0, np.sin(half) / np.where(small, 1.0, half))
    d = v * dt * k
    mid = phi + half
    out = P.copy()
    out[:, 0] += d * np.cos(mid)
    out[:, 1] += d * np.sin(mid)
    out[:, 2] = phi + dphi
    return out
