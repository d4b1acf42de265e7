"""Blending at cell transitions: a continuous u_A along executed trajectories (METHOD.md 6).

Why not blend in space
----------------------
A memoryless field that is continuous along *every* crossing of the shared facet H of P and
its successor Q cannot exist with these guarantees: on the crossing set it would have to equal
Q's field, whose normal component ``a·V_Q`` is positive on all of H (H is a non-exit facet of Q),
so by continuity it would point out of P on the whole facet, including the parts of P's facet
that border other cells. So the blend is a *hybrid* one: it remembers the velocity with which
the trajectory entered the current cell and fades it out with a bump in time.

The blended field
-----------------
After entering cell Q at time t_c at the point z_c with velocity u⁻ (the velocity just before
the transition), for ``τ = t − t_c``::

    u(t, z) = (1 − λ(τ)) u_Q(z) + λ(τ) u⁻,   λ(τ) = ½ (1 + cos(π τ / T_b)) for τ < T_b, else 0,

    T_b = min(blend_time, D / (2 v̄)),   D = min_{j ≠ entry facet} (b_j − a_j·z_c) > 0,
    v̄ = max(|u⁻|, speed bound of the limit).

λ is a C¹ bump with λ(0) = 1, so u(t_c⁺) = u⁻: u_A is continuous at the transition, and
continuous in time inside the window (u_Q is continuous) and at its end (λ(T_b) = 0).

Every guarantee is kept
-----------------------
- No other facet of Q (its exit facet included) is reached during the window: |u| <= v̄ (both
  terms are within the speed bound: the limit sets are convex), so the state moves at most
  ``T_b v̄ <= D/2 < D``, the distance from z_c to every facet of Q but the entry facet.
- The entry facet is not crossed back: on it, with outward normal −a, ``−a·u_Q < 0`` (Q's field
  is strictly inward on every non-exit facet) and ``−a·u⁻ <= 0`` (the transition crossed H
  towards Q), so ``−a·u < 0`` for τ > 0.
- So Q is invariant during the window, and no transition happens in it (no chattering); at
  τ = T_b the field is Q's own, and from any state of Q its proof (exit through E_Q within
  ``exit_time_bound``) applies unchanged. The blending adds at most ``T_b <= blend_time`` per
  cell to the time bounds and cannot create an equilibrium that persists (the field is
  time-varying only for ``T_b``).
- The speed limit holds throughout (a convex combination of two admissible velocities).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .feedback import CellField

__all__ = ["Blend", "blend_window", "bump", "entry_row"]

FloatArray = NDArray[np.float64]


def bump(tau: float, duration: float) -> float:
    """λ(τ): 1 at τ = 0, 0 for τ >= duration, C¹ (dimensionless)."""
    if duration <= 0 or tau >= duration:
        return 0.0
    return 0.5 * (1.0 + math.cos(math.pi * max(tau, 0.0) / duration))


@dataclass(frozen=True)
class Blend:
    """One blending window: the velocity ``u0`` (scaled, m/s) held at ``t0`` (s) and faded
    out over ``duration`` (s)."""

    t0: float
    duration: float
    u0: tuple[float, ...]  # the 5 components of u(t_c⁻)

    def weight(self, t: float) -> float:
        return bump(t - self.t0, self.duration)

    def apply(self, t: float, u: FloatArray) -> FloatArray:
        """The blended velocity at time ``t`` given the cell's own velocity ``u``."""
        lam = self.weight(t)
        if lam == 0.0:
            return u
        return (1.0 - lam) * u + lam * np.asarray(self.u0)


def entry_row(field: CellField, a_prev: FloatArray) -> int:
    """The entry facet of ``field``'s cell when coming through a hyperplane with unit normal
    ``a_prev`` (pointing out of the previous cell): the row most anti-parallel to it (the
    shared facet has normal exactly ``−a_prev``)."""
    return int(np.argmin(field.A @ np.asarray(a_prev, float)))


def blend_window(field: CellField, z_c: FloatArray, u_minus: FloatArray, t_c: float,
                 entry: int, *, blend_time: float, speed_bound: float) -> Blend | None:
    """The window for entering the cell of ``field`` at ``z_c`` (scaled local, m) at ``t_c``
    (s) through row ``entry`` (see :func:`entry_row`) with velocity ``u_minus`` (scaled, m/s).

    ``None`` when no window is possible (``D <= 0``: ``z_c`` on a second facet).
    """
    slack = field.b - field.A @ z_c
    others = np.ones(len(slack), bool)
    others[entry] = False
    D = float(np.min(slack[others]))
    if not D > 0:
        return None
    vbar = max(float(np.linalg.norm(u_minus)), speed_bound)
    T = min(blend_time, D / (2.0 * vbar))
    return Blend(t0=t_c, duration=T, u0=tuple(float(x) for x in u_minus))
