"""Hybrid simulation of the abstraction ``ẋ_A = u_A`` under a :class:`FeedbackPlan`.

The discrete state is the active cell; the continuous state is z (scaled local coordinates,
see :mod:`corral.control.feedback`). Inside a cell the field is smooth, so the flow is
integrated with classical RK4 steps of at most ``max_step`` (and, during a blending window, at
most 1/:data:`BLEND_STEPS` of the window); a step that ends beyond the exit
hyperplane is cut back to the crossing by Brent's method on ``a·z(τ) − β`` (each evaluation is
one RK4 step of length τ from the step's start), the crossing point is put exactly on the
hyperplane and checked to lie in the exit region, and the successor becomes active (its field
points into it there, so there is no chattering). A step that would leave through any other
facet is halved; if that does not help, the controller is broken and :class:`ControlError` is
raised. Tunnelling across a thin cell cannot happen: only the active cell's exit hyperplane
ends a step, and the next cell is integrated from the crossing point.

θ is integrated in the active cell's local range; the reported θ is continuous
(``θ_loc + 2π n`` with n updated at every transition).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.blend import Blend, blend_window, entry_row
from ..control.feedback import CellField, FeedbackPlan
from ..errors import ControlError, ScenarioError
from ..geometry.angles import TWO_PI, remainder_near
from ..limits import DEFAULT_LIMITS, Limits
from ..table import THETA
from ..table import field as field_law

__all__ = ["Transition", "Run", "simulate"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
_HALVINGS = 30  # step halvings before a non-exit facet crossing is declared a controller bug
#: Steps per blending window at least (dimensionless): the blended field changes on the
#: window's time scale T_b (a bump in time), and RK4 is accurate only for steps well below it.
#: A step longer than the window weighs its first stage, the entry velocity, by 1/6 over the
#: whole step: in a cell a few µm thick (T_b of µs) that carried the state straight through
#: the cell and across its exit hyperplane outside the exit region (ControlError), although
#: the continuous trajectory stays within D/2 of the entry point during the window
#: (corral.control.blend). Windows longer than BLEND_STEPS * max_step are not affected.
BLEND_STEPS = 8


@dataclass(frozen=True)
class Transition:
    """One cell transition.

    Attributes
    ----------
    t : float
        Time, s.
    from_cell, to_cell : int
    state : tuple of float
        Physical state ``(x, y, θ, w, h)`` at the crossing.
    jump : float
        ``|u(t⁺) − u(t⁻)|`` of the applied velocity, scaled metric (m/s).
    jump_unblended : float
        The jump the successor's own field would have given (= ``jump`` without blending).
    """

    t: float
    from_cell: int
    to_cell: int
    state: tuple[float, ...]
    jump: float
    jump_unblended: float


@dataclass(frozen=True, eq=False)
class Run:
    """A simulated run, sampled every ``sample_dt`` and twice at every transition (the
    crossing state with the old cell, then with the new one).

    Attributes
    ----------
    t : (n,) ndarray, s
    states : (n, 5) ndarray
        ``(x, y, θ, w, h)``, θ continuous (rad).
    cells : (n,) int ndarray
        Active cell at each sample.
    velocities : (n, 5) ndarray
        Applied ``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (m/s, rad/s) at each sample.
    transitions : tuple of Transition
    reached_goal : bool
    stop_reason : {"goal", "max_time", "max_transitions"}
    blend : bool
    steps : int
        RK4 steps taken.
    final_distance : float
        Scaled distance to the goal at the end (m; inf when not in a goal cell).
    wall_seconds : float
    """

    t: FloatArray
    states: FloatArray
    cells: NDArray[np.intp]
    velocities: FloatArray
    transitions: tuple[Transition, ...]
    reached_goal: bool
    stop_reason: str
    blend: bool
    steps: int
    final_distance: float
    wall_seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def cells_visited(self) -> tuple[int, ...]:
        """Active cells in order, consecutive repeats removed."""
        c = self.cells
        if len(c) == 0:
            return ()
        keep = np.r_[True, c[1:] != c[:-1]]
        return tuple(int(x) for x in c[keep])

    @property
    def max_velocity_jump(self) -> float:
        """Largest ``|u(t⁺) − u(t⁻)|`` over the transitions (scaled m/s; 0 without any)."""
        return max((tr.jump for tr in self.transitions), default=0.0)

    @property
    def max_unblended_jump(self) -> float:
        return max((tr.jump_unblended for tr in self.transitions), default=0.0)


class _Fields:
    """Single-point evaluation of a cell's applied field (scaled m/s): the field law
    :func:`corral.table.field` (a batch of one, in plain floats) on the parameters of the
    plan's table (``fp.policy``)."""

    def __init__(self, fp: FeedbackPlan):
        tab = fp.policy
        self.gain, self.speed, self.limit = tab.gain, tab.speed, tab.limit
        self._params = tab.field_lists

    def u(self, f: CellField, z: FloatArray) -> FloatArray:
        kind, _, e, a, rho, eps = self._params[f.cell]
        return np.array(field_law(kind, e, a, rho, eps, z.tolist(), gain=self.gain,
                                  speed=self.speed, limit=self.limit), dtype=np.float64)


def _rk4(F, t: float, z: FloatArray, h: float) -> FloatArray:
    k1 = F(t, z)
    k2 = F(t + h / 2, z + h / 2 * k1)
    k3 = F(t + h / 2, z + h / 2 * k2)
    k4 = F(t + h, z + h * k3)
    return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _gap(tau: float, F, t: float, z: FloatArray, a: FloatArray, beta: float) -> float:
    """Signed distance past the exit hyperplane after an RK4 step of length tau (m)."""
    return float(a @ _rk4(F, t, z, tau)) - beta


def _check_work(max_time: float, cfg, limits: Limits) -> None:
    """Refuse, before any work, a run whose time limit and step sizes ask for unbounded work
    (``[control] max_step = 1e-9`` or ``--max-time 1e12``)."""
    if not (max_time >= 0 and math.isfinite(max_time)):
        raise ScenarioError(f"the time limit must be a finite number of seconds >= 0, got "
                            f"{max_time!r}", key="--max-time")
    samples = max_time / cfg.sample_dt
    steps = max_time / min(cfg.max_step, cfg.sample_dt)
    if samples > limits.max_run_samples:
        raise ScenarioError(
            f"a run of up to {max_time:.4g} s sampled every {cfg.sample_dt:g} s would write "
            f"{samples:.3g} samples (limit {limits.max_run_samples:,}): raise sample_dt or "
            "lower --max-time", key="control.sample_dt")
    if steps > limits.max_sim_steps:
        raise ScenarioError(
            f"a run of up to {max_time:.4g} s with steps of {min(cfg.max_step, cfg.sample_dt):g}"
            f" s needs {steps:.3g} integration steps (limit {limits.max_sim_steps:,}): raise "
            "max_step or lower --max-time", key="control.max_step")


class _Integrator:
    """The state of one hybrid run (the active cell and its field, z, t, the samples) and the
    three things a step can do: advance inside the cell, cross the exit hyperplane into the
    successor, or reach the goal. :func:`simulate` drives it; each method is one of those."""

    def __init__(self, fp: FeedbackPlan, s0: FloatArray, c: int, f: CellField, blend: bool,
                 max_time: float):
        self.fp, self.cfg, self.tol = fp, fp.config, fp.tol
        self.L = self.cfg.theta_scale
        self.blend = blend
        self.max_time = max_time
        self.ev = _Fields(fp)
        self.xtol = self.tol.feas / self.cfg.speed_bound  # s: the time to move by tol.feas
        self.c, self.f = c, f
        self.z = fp.to_z(c, s0)[0]
        self.t = 0.0
        self.turns = round((s0[THETA] - self.z[THETA] / self.L) / TWO_PI)
        self.F = self._field_fn(f, None)
        self.window: Blend | None = None  # the blending window of the active cell, if any
        self.ts: list[float] = []
        self.zs: list[FloatArray] = []
        self.cl: list[int] = []
        self.us: list[FloatArray] = []
        self.trans: list[Transition] = []
        self.k_sample = 1
        self.next_sample = self.cfg.sample_dt
        self.steps = 0
        self.reason = "max_time"
        self.reached = False

    # ---------------------------------------------------------------- helpers
    def _field_fn(self, f: CellField, bl: Blend | None):
        """``F(t, z)``: the applied field of cell ``f`` (scaled m/s), blended by ``bl``."""
        ev = self.ev
        if bl is None:
            return lambda tt, zz: ev.u(f, zz)
        return lambda tt, zz: bl.apply(tt, ev.u(f, zz))

    def record(self, t: float, zz: FloatArray, cc: int, u: FloatArray) -> None:
        """Append a sample: the physical state (θ continuous) and velocity at time t."""
        p = zz.copy()
        p[THETA] = zz[THETA] / self.L + TWO_PI * self.turns
        v = u.copy()
        v[THETA] /= self.L
        self.ts.append(t)
        self.zs.append(p)
        self.cl.append(cc)
        self.us.append(v)

    def record_now(self) -> None:
        self.record(self.t, self.z, self.c, self.F(self.t, self.z))

    def at_goal(self) -> bool:
        f = self.f
        return f.kind == "goal" and float(np.linalg.norm(self.z - f.e)) <= self.cfg.goal_tolerance

    def _inside(self, z: FloatArray) -> bool:
        """z satisfies every non-exit row of the active cell (within ``tol.feas``)."""
        f = self.f
        return bool(np.all(f.A[f.nonexit] @ z <= f.b[f.nonexit] + self.tol.feas))

    # ---------------------------------------------------------------- one step
    def step(self) -> None:
        """One RK4 step of at most ``max_step``, up to the next sample time, halved while it
        would leave through a non-exit facet; then advance, or cross into the successor."""
        cfg = self.cfg
        while self.next_sample <= self.t:
            self.k_sample += 1
            self.next_sample = self.k_sample * cfg.sample_dt
        h = min(cfg.max_step, self.next_sample - self.t, self.max_time - self.t)
        bw = self.window
        if bw is not None and self.t < bw.t0 + bw.duration:
            # resolve the window (BLEND_STEPS); never below the time to move by tol.feas
            h = min(h, max(bw.duration / BLEND_STEPS, self.xtol))
        h_try = h
        f = self.f
        for _ in range(_HALVINGS + 1):
            z1 = _rk4(self.F, self.t, self.z, h_try)
            self.steps += 1
            if f.kind == "exit" and float(f.a @ z1) > f.beta:
                self.cross(h_try)
                return
            if self._inside(z1):
                break
            h_try /= 2
        else:
            raise ControlError(f"cell {self.c}: the trajectory leaves through a non-exit facet "
                               f"at t = {self.t:.6g} s (controller bug)")
        self.advance(z1, h_try, h)

    def advance(self, z1: FloatArray, h_try: float, h: float) -> None:
        """Take the step inside the cell; sample on the grid; stop at the goal."""
        on_grid = h_try == h and h == self.next_sample - self.t
        self.t = self.next_sample if on_grid else self.t + h_try
        self.z = z1
        if self.t >= self.next_sample:  # on the grid (or within rounding of it)
            self.record_now()
            self.k_sample += 1
            self.next_sample = self.k_sample * self.cfg.sample_dt
        if self.at_goal():
            if self.ts[-1] != self.t:
                self.record_now()
            self.reached, self.reason = True, "goal"

    def _crossing(self, h_try: float) -> tuple[float, FloatArray]:
        """Time and point (on the exit hyperplane, checked in the cell and the exit region)
        where the step of length ``h_try`` from (t, z) crosses the exit hyperplane."""
        f, t, z, c = self.f, self.t, self.z, self.c
        if float(f.a @ z) - f.beta < 0:
            # Imported here, not at module level: scipy.optimize costs ~0.2 s to import and
            # every command that merely imports corral.jobs (plan, build) would pay it.
            from scipy.optimize import brentq

            tau = brentq(_gap, 0.0, h_try, args=(self.F, t, z, f.a, f.beta), xtol=self.xtol)
            self.steps += 1
            z_c = _rk4(self.F, t, z, tau)
        else:
            tau, z_c = 0.0, z.copy()
        z_c = z_c - (float(f.a @ z_c) - f.beta) * f.a
        t_c = t + tau
        if np.any(f.A[f.nonexit] @ z_c > f.b[f.nonexit] + self.tol.feas):
            raise ControlError(f"cell {c}: crossing at t = {t_c:.6g} s is outside the cell")
        if np.any(f.EA @ z_c > f.Eb + self.tol.feas):
            raise ControlError(f"cell {c}: exit at t = {t_c:.6g} s is outside the exit region "
                               "(controller bug)")
        return t_c, z_c

    def cross(self, h_try: float) -> None:
        """Cut the step back to the exit crossing and make the successor active (its θ range,
        its field, blended with ``blend``); record both sides and the transition."""
        cfg, f, c, L = self.cfg, self.f, self.c, self.L
        t_c, z_c = self._crossing(h_try)
        u_minus = self.F(t_c, z_c)
        self.record(t_c, z_c, c, u_minus)
        c_new = f.successor
        f_new = self.fp.fields[c_new]
        assert f_new is not None
        th_phys = z_c[THETA] / L + TWO_PI * self.turns
        z_new = z_c.copy()
        z_new[THETA] = L * remainder_near(th_phys, f_new.mid)
        self.turns = round((th_phys - z_new[THETA] / L) / TWO_PI)
        if np.any(f_new.A @ z_new > f_new.b + self.tol.feas):
            raise ControlError(f"cell {c} -> {c_new}: crossing at t = {t_c:.6g} s is not in the "
                               "successor")
        u_own = self.ev.u(f_new, z_new)
        bl = None
        if self.blend:
            bl = blend_window(f_new, z_new, u_minus, t_c, entry_row(f_new, f.a),
                              blend_time=cfg.blend_time, speed_bound=cfg.speed_bound)
        self.F = self._field_fn(f_new, bl)
        self.window = bl
        u_plus = self.F(t_c, z_new)
        self.trans.append(Transition(
            t=t_c, from_cell=c, to_cell=c_new, state=tuple(float(x) for x in self.zs[-1]),
            jump=float(np.linalg.norm(u_plus - u_minus)),
            jump_unblended=float(np.linalg.norm(u_own - u_minus))))
        self.c, self.f, self.z, self.t = c_new, f_new, z_new, t_c
        self.record(self.t, self.z, self.c, u_plus)
        log.debug("t = %.4f s: cell %d -> %d", t_c, c, c_new)
        if self.at_goal():
            self.reached, self.reason = True, "goal"

    # ---------------------------------------------------------------- the run
    def run(self, max_transitions: int | None) -> None:
        """Step until the goal, ``max_time`` or ``max_transitions``."""
        self.record_now()
        if self.at_goal():
            self.reached, self.reason = True, "goal"
        while not self.reached and self.t < self.max_time:
            n = len(self.trans)
            self.step()
            if (len(self.trans) > n and max_transitions is not None
                    and len(self.trans) >= max_transitions):
                self.reason = "max_transitions"
                break
        if self.ts[-1] != self.t:  # stopped between samples (max_time): keep the final state
            self.record_now()

    def result(self, t_wall: float) -> Run:
        f = self.f
        final = float(np.linalg.norm(self.z - f.e)) if f.kind == "goal" else math.inf
        return Run(t=np.asarray(self.ts), states=np.asarray(self.zs),
                   cells=np.asarray(self.cl, np.intp), velocities=np.asarray(self.us),
                   transitions=tuple(self.trans), reached_goal=self.reached,
                   stop_reason=self.reason, blend=self.blend, steps=self.steps,
                   final_distance=final, wall_seconds=time.perf_counter() - t_wall)


def _start(fp: FeedbackPlan, state: ArrayLike, cell: int | None) -> tuple[FloatArray, int,
                                                                          CellField]:
    """The start state, its cell and field; ControlError when it is in none or not in
    ``cell``."""
    s0 = np.asarray(state, float)
    c = fp.cell_of(s0) if cell is None else int(cell)
    f = fp.fields[c] if c >= 0 else None
    if f is None:
        raise ControlError(f"start {s0.tolist()} is in no cell of the goal's component")
    z = fp.to_z(c, s0)[0]
    if np.any(f.A @ z > f.b + fp.tol.feas):
        raise ControlError(f"start {s0.tolist()} is not in cell {c}")
    return s0, c, f


def simulate(
    fp: FeedbackPlan,
    state: ArrayLike,
    *,
    cell: int | None = None,
    blend: bool | None = None,
    max_time: float | None = None,
    max_transitions: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Run:
    """Simulate ``ẋ_A = u_A`` from ``state`` until the goal (within ``goal_tolerance``).

    Parameters
    ----------
    fp : FeedbackPlan
    state : (5,) array_like
        Physical start ``(x, y, θ, w, h)``.
    cell : int, optional
        Start cell (default: ``fp.cell_of(state)``; it must contain the state).
    blend : bool, optional
        Override ``fp.config.blend``.
    max_time : float, optional
        s; default: ``fp.route_time_bound(cell)``, a proved bound (plus one sample period).
    max_transitions : int, optional
        Stop right after this many transitions.
    limits : Limits
        The run is refused before it starts when its time limit needs more than
        ``limits.max_sim_steps`` steps or ``limits.max_run_samples`` samples.

    Returns
    -------
    Run

    Raises
    ------
    ControlError
        When the state is outside the goal's component, or (a bug) the trajectory leaves a cell
        other than through its exit region.
    """
    t_wall = time.perf_counter()
    cfg = fp.config
    s0, c, f = _start(fp, state, cell)
    if max_time is None:
        max_time = fp.route_time_bound(c) + cfg.sample_dt
    _check_work(max_time, cfg, limits)
    sim = _Integrator(fp, s0, c, f, cfg.blend if blend is None else blend, max_time)
    sim.run(max_transitions)
    return sim.result(t_wall)
