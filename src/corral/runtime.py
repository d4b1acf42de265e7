"""A closed-loop runtime for a robot group: measured poses in, commands out (docs/runtime.md).

::

    ctrl = GroupController.from_scenario(scenario, policy)
    poses = ctrl.initial_poses()                 # (N, 3): x, y, heading, inside the start
    while not ctrl.done:
        commands = ctrl.step(measured_poses, dt)  # (N, 2): (v, ω) unicycle, (vx, vy) holonomic
        ...                                       # apply them for (at most) dt seconds
    ctrl.abstraction                              # (5,) the current rectangle (x, y, θ, w, h)

The controller advances the abstraction itself along the policy's field (``Policy.cell_of`` /
``Policy.cell_velocity``, the one field law of :mod:`corral.policy`), but only as far as every
robot's *measured* disc, grown by the largest distance the robot can travel before the next
tick (``max_speed · dt``) and the pose error bound, stays inside the next rectangle: the
abstraction slows or holds while robots lag, so tracking error, a long tick or a slow robot
never takes a disc out of the rectangle (the invariant and its proof: docs/runtime.md). The
robots are steered towards the positions the group's law (formation, voronoi, navigation of
:mod:`corral.robots.controllers`) gives them in the rectangle one step ahead; a spacing filter
scales down every command that could bring two discs closer than ``2 r``.

This module imports NumPy and NumPy-only modules of the layers below it only, as
:mod:`corral.policy` does: importing it, and a loop of :meth:`GroupController.step` under the
``formation`` and ``navigation`` laws, load none of SciPy, shapely and matplotlib.
:meth:`GroupController.from_scenario` (the group's shape requirement, shapely) and
:func:`run_outputs` (SciPy) import what they need when called; the ``voronoi`` law imports
SciPy (Qhull, through :func:`corral.robots.voronoi_centroids`) on its first step. It sits
above :mod:`corral.robots` and below :mod:`corral.verify`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .control.config import follow_speed_limit
from .errors import ControlError
from .geometry.angles import offset_near
from .policy import KIND_NONE, Policy
from .robots.controllers import (
    default_spread,
    formation_targets,
    grid_shape,
    navigation_field,
    navigation_kappa,
    voronoi_centroids,
)
from .robots.frame import disc_escape, min_centre_distances, to_local
from .robots.unicycle import (
    CORRECTION_SHARE,
    command_radius,
    control_points,
    feedforward_factor,
    integrate_unicycle,
    max_half_diagonal,
    unicycle_commands,
)
from .table import containing
from .tolerance import Tolerance

if TYPE_CHECKING:  # construction and run_outputs import these when called (shapely, SciPy)
    from .robots.simulate import GroupRun
    from .scenario import Group, Scenario
    from .sim import Run

__all__ = ["GroupController", "RuntimeConfig", "ClosedLoopRun", "run_closed_loop",
           "BAND_TICKS", "MAX_SUBSTEP_GAIN", "NAV_SAFETY", "HOLD_HALVINGS"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: The band between the robots' targets and the walls, in ticks of the frame's top speed at a
#: robot: the targets sit ``r + ε + pose_error + BAND_TICKS · min(U, κ s) · dt`` inside (U the
#: command radius, κ s the feed-forward bound of :func:`corral.robots.unicycle.follow_speed`),
#: so that a robot on its target leaves room for a tick of its own motion and one of the walls'
#: (a smaller band is as safe, the abstraction only waits more often).
BAND_TICKS = 2.0
#: Largest ``gain · h`` of one Euler step of the abstraction's field (the field is
#: ``u = gain · V``; a step of ``h`` moves a fraction ``gain · h`` towards the exit point).
MAX_SUBSTEP_GAIN = 0.1
#: Fraction of the distance to the wall a navigation step may use (fraction-to-the-boundary).
NAV_SAFETY = 0.5
#: How many times a refused abstraction step is halved before the abstraction holds.
HOLD_HALVINGS = 6
#: Bisections of a step that changes cell, for a state in both cells (2⁻⁶⁰ of the step).
CROSSING_BISECTIONS = 60
#: Navigation needs a point strictly inside the box: robots found outside it are projected to
#: ``(1 − NAV_INSET)`` of it first.
NAV_INSET = 1e-3
#: Default robot gain k as a multiple of the policy's gain (robots faster than the frame).
GAIN_FACTOR = 5.0
#: A robot the spacing filter slows below this fraction of its wanted speed is "blocked" and
#: swerves by RIGHT_HAND (rad, clockwise: the right-hand rule).
BLOCKED = 0.5
RIGHT_HAND = -math.pi / 2.0
#: Share of the swerve pointing away from the neighbours (the rest is tangential).
SWERVE_AWAY = 0.5
#: Up to this many robots the spacing filter tests all pairs; above, a grid.
DENSE_PAIRS = 64
#: Relative slack (rounding of a policy file's speed) before a policy faster than the robots
#: can follow is reported.
FOLLOW_SLACK = 1e-9


@dataclass(frozen=True)
class RuntimeConfig:
    """The fixed parameters of a :class:`GroupController`.

    Attributes
    ----------
    n : int
        Number of robots N.
    radius : float
        Disc radius r, m.
    controller : {"formation", "voronoi", "navigation"}
    unicycle : bool
        Commands ``(v, ω)`` (m/s, rad/s) of differential-drive robots; else ``(vx, vy)`` (m/s).
    lookahead : float
        ε, m (0 for holonomic robots): the controlled point ``q = p + ε (cos φ, sin φ)``.
    max_speed : float
        ``v_max``, m/s: no robot's disc centre moves faster (the containment margin uses it).
    max_turn_rate : float
        ``ω_max``, rad/s (``inf`` for holonomic robots).
    command_radius : float
        ``U = min(v_max, ε ω_max)`` (``v_max`` holonomic), m/s: the bound of every controlled-
        point velocity commanded.
    frame_speed : float
        ``min(U, κ s)``, m/s: how fast a robot on its target is carried (sets the band).
    wall_speed : float
        ``κ s``, m/s: the largest speed the abstraction's motion gives a point of the
        rectangle under the policy's speed limit ``s``.
    gain : float
        Robot gain k, 1/s.
    pose_error : float
        Bound on the error of a measured position, m (0: exact poses).
    dt : float
        Nominal control period, s (sets the target band; a ``step`` with a longer ``dt`` is
        safe too, only more cautious).
    command_delay : int
        Ticks by which commands may reach the robots late: the containment margin of a robot
        is its largest commanded speed over the last ``command_delay + 1`` ticks.
    command_hold : int
        Ticks for which a robot may keep applying a command (≥ 1; 2 covers one dropped tick
        without a watchdog): the margins and filters use ``command_hold · dt``.
    targets : (N, 2) ndarray or None
        Normalised grid targets (formation, navigation).
    kappa : (N,) ndarray or None
        Navigation exponents.
    tol : Tolerance
    """

    n: int
    radius: float
    controller: str
    unicycle: bool
    lookahead: float
    max_speed: float
    max_turn_rate: float
    command_radius: float
    frame_speed: float
    wall_speed: float
    gain: float
    pose_error: float
    dt: float
    command_delay: int
    command_hold: int
    targets: FloatArray | None
    kappa: FloatArray | None
    tol: Tolerance

    @property
    def band(self) -> float:
        """``pose_error + BAND_TICKS · frame_speed · dt``, m: the targets' extra distance from
        the walls."""
        return self.pose_error + BAND_TICKS * self.frame_speed * self.dt

    @property
    def control_radius(self) -> float:
        """``r + ε + band``, m: the wall distance of the controlled points' targets."""
        return self.radius + self.lookahead + self.band


def _as_float(x: Any, what: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ControlError(f"{what} must be a number, got {x!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ControlError(f"{what} must be a positive finite number, got {x!r}")
    return v


class GroupController:
    """Closed-loop controller of one robot group inside a moving rectangle.

    Build it with :meth:`from_scenario`. State: the current abstraction (:attr:`abstraction`),
    its controlling cell, and the time the abstraction has advanced (:attr:`time`). Not
    thread-safe; one controller per group.
    """

    def __init__(self, policy: Policy, config: RuntimeConfig, start: ArrayLike):
        if not isinstance(policy, Policy):
            raise ControlError(f"policy must be a corral.policy.Policy, got {type(policy)!r}")
        self.policy = policy
        self.config = config
        s = np.asarray(start, dtype=float).reshape(5)
        self._state = s.copy()
        self._cell = policy.cell_of(s)
        if self._cell < 0:
            raise ControlError(f"the start {s.tolist()} is in no cell of the goal's component")
        self._time = 0.0
        self._done = self._at_goal(s)
        self._path: tuple[list[FloatArray], tuple[list[int], list[float]]] = ([], ([], []))
        self._speeds: list[FloatArray] = []  # commanded centre speeds, last ticks
        self.ticks = 0
        self.held = 0  # ticks at which the abstraction did not advance at all
        self.scaled = 0  # ticks at which the spacing filter scaled a command down

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_scenario(cls, scenario: Scenario, policy: Policy, *, dt: float = 0.05,
                      pose_error: float = 0.0, command_delay: int = 0,
                      command_hold: int = 1, gain: float | None = None,
                      group: Group | None = None) -> GroupController:
        """The controller of ``scenario.group`` (or ``group``) under ``policy``.

        Parameters
        ----------
        scenario : Scenario
            Start state, group, tolerance, shape bounds.
        policy : Policy
            The abstraction's feedback policy (:func:`corral.load_policy` or
            ``FeedbackPlan.to_policy()``).
        dt : float
            Nominal control period, s.
        pose_error : float
            Bound on the error of the measured positions, m (≥ 0).
        command_delay : int
            Ticks by which commands may reach the robots late (≥ 0).
        command_hold : int
            Ticks for which a robot may keep applying one command (≥ 1): 1 when a watchdog
            stops robots whose command is older than ``dt``; 2 to survive one dropped tick
            without one (the rectangle then waits more).
        gain : float, optional
            Robot gain k, 1/s (default ``GAIN_FACTOR ×`` the policy's gain).
        group : Group, optional
            Replaces ``scenario.group`` (e.g. another controller or kinematics).
        """
        if not isinstance(policy, Policy):
            raise ControlError(f"policy must be a corral.policy.Policy, got {type(policy)!r}")
        g = scenario.group if group is None else group
        dt = _as_float(dt, "dt")
        if not (math.isfinite(pose_error) and pose_error >= 0):
            raise ControlError(f"pose_error must be >= 0, got {pose_error!r}")
        if not (isinstance(command_delay, int) and command_delay >= 0):
            raise ControlError(f"command_delay must be an integer >= 0, got {command_delay!r}")
        if not (isinstance(command_hold, int) and command_hold >= 1):
            raise ControlError(f"command_hold must be an integer >= 1, got {command_hold!r}")
        ab = scenario.abstraction
        rho = max_half_diagonal(ab.width, ab.height, ab.w_plus_h)
        eps = g.lookahead_distance
        ff = feedforward_factor(rho, policy.theta_scale, policy.limit) * policy.speed
        vmax = g.speed_limit
        if vmax is None:  # holonomic robots as fast as the plan needs (docs/runtime.md)
            vmax = ff / (1.0 - CORRECTION_SHARE)
        U = command_radius(vmax, g.turn_rate_limit, eps)
        k = GAIN_FACTOR * policy.gain if gain is None else _as_float(gain, "gain")
        from .robots.constraints import group_requirement  # shapely: at construction only

        req = group_requirement(g, abstraction=ab)
        grid = req.grid if req.grid is not None else grid_shape(g.robots)
        targets = kappa = None
        if g.controller in ("formation", "navigation"):
            targets = formation_targets(g.robots, grid, default_spread(g.controller, grid))
            if g.controller == "navigation":
                kappa = navigation_kappa(targets)
        cfg = RuntimeConfig(n=g.robots, radius=g.radius, controller=g.controller,
                            unicycle=g.unicycle, lookahead=eps, max_speed=vmax,
                            max_turn_rate=g.turn_rate_limit, command_radius=U,
                            frame_speed=min(U, ff), wall_speed=ff, gain=k,
                            pose_error=float(pose_error),
                            dt=dt, command_delay=command_delay, command_hold=command_hold,
                            targets=targets,
                            kappa=kappa, tol=scenario.tol)
        s0 = np.asarray(scenario.start.as_array(), dtype=float)
        A0 = s0[3:5] / 2.0 - cfg.control_radius
        if np.any(A0 <= 0):
            raise ControlError(
                f"the start rectangle ({s0[3]:g} × {s0[4]:g} m) has no room for the robots' "
                f"targets: they need {2 * cfg.control_radius:g} m (2 (r + ε + band))")
        follow = follow_speed_limit(dataclasses.replace(scenario, group=g), policy.limit,
                                    policy.theta_scale)
        if follow is not None and policy.speed > follow * (1.0 + FOLLOW_SLACK):
            log.warning("the policy's speed %.4g m/s is above the %.4g m/s these robots can "
                        "follow (docs/robots.md): the rectangle will often wait for them",
                        policy.speed, follow)
        return cls(policy, cfg, s0)

    # ------------------------------------------------------------------ state
    @property
    def abstraction(self) -> FloatArray:
        """The current rectangle ``(x, y, θ, w, h)`` (m, m, rad, m, m), world frame; θ
        continuous."""
        out = self._state.copy()
        out.flags.writeable = False
        return out

    @property
    def cell(self) -> int:
        """The policy cell controlling :attr:`abstraction`."""
        return self._cell

    @property
    def time(self) -> float:
        """How far (s) the abstraction has advanced along its field (≤ the wall-clock time:
        it holds while robots lag)."""
        return self._time

    @property
    def done(self) -> bool:
        """The abstraction has reached the goal (scaled distance below the policy's
        ``goal_tolerance``)."""
        return self._done

    def _at_goal(self, s: FloatArray) -> bool:
        p = self.policy
        d = s - p.goal
        d[2] = p.theta_scale * offset_near(float(s[2]), float(p.goal[2]))
        return bool(math.sqrt(float(d @ d)) < p.goal_tolerance)

    # ------------------------------------------------------------------ the robots' places
    def _half(self, s: FloatArray) -> FloatArray:
        """Half-extents of the box of the controlled points' targets in rectangle ``s``."""
        return np.maximum(s[3:5] / 2.0 - self.config.control_radius, 0.0)

    def initial_poses(self) -> FloatArray:
        """``(N, 3)`` poses ``(x, y, φ)`` (m, m, rad) in the start rectangle: the controlled
        points on their targets (formation, navigation) or on the formation grid (voronoi),
        headings along the rectangle's x axis."""
        c = self.config
        s = self._state
        z = c.targets if c.targets is not None else formation_targets(c.n, grid_shape(c.n))
        q = _world(s, self._half(s) * z)
        phi = np.full(c.n, s[2])
        p = q - c.lookahead * np.column_stack([np.cos(phi), np.sin(phi)])
        return np.column_stack([p, phi])

    # ------------------------------------------------------------------ one tick
    def step(self, poses: ArrayLike, dt: float) -> FloatArray:
        """Commands for the next ``dt`` seconds from measured poses.

        Parameters
        ----------
        poses : (N, 3) array_like
            Measured ``(x, y, φ)`` of every robot (world frame, m, m, rad; φ ignored for
            holonomic robots), within ``pose_error`` of the truth.
        dt : float
            Seconds until the next call; the commands are to be applied for at most that
            long (a robot that applies them for less, or not at all, stays safe).

        Returns
        -------
        (N, 2) ndarray
            ``(v, ω)`` (m/s, rad/s) for unicycles, ``(vx, vy)`` (m/s, world frame) for
            holonomic robots; ``|v| <= max_speed``, ``|ω| <= max_turn_rate``.

        Raises
        ------
        ControlError
            Poses not of shape (N, 3), not real, or with NaN/inf; ``dt`` not positive finite.
        """
        P = self._check_poses(poses)
        h = _as_float(dt, "dt")
        c = self.config
        s0 = self._state
        hs = h * c.command_hold  # the longest a robot may apply these commands
        s_full = self._ahead(h)
        u = self._tracking(P, s0, s_full, h)
        # where the robots may be when these commands start: the pose error plus the
        # commands still in flight (command_delay ticks of them)
        err = np.full(c.n, c.pose_error)
        if c.command_delay and self._speeds:
            err = err + h * np.sum(self._speeds[:c.command_delay], axis=0)
        cmd, vel, turn = self._commands(P, u, hs, err)
        speed = np.sqrt(np.einsum("ij,ij->i", vel, vel)) + turn
        recent = [speed, *self._speeds][:c.command_delay + 1]
        reach = np.minimum(np.max(recent, axis=0), c.max_speed)
        margin = c.pose_error + reach * hs
        s_next, cell, t_adv = self._advance(P[:, 0:2], margin, h)
        # a robot whose grown disc is not inside s_next (the abstraction held): its command
        # may not carry its disc past a wall of s_next (robots outside are steered back)
        # under a command delay d the command starts from within err of the measured position
        # and against walls that may have moved d ticks (at most wall_speed · dt each)
        extra = err - c.pose_error + c.command_delay * c.wall_speed * h
        mu = _wall_scale(P[:, 0:2], vel, turn, s_next, hs,
                         radius=c.radius + c.pose_error, extra=extra)
        if np.any(mu < 1.0):
            cmd = _scaled(cmd, mu, c.unicycle)
            speed = speed * mu
        self._speeds = [speed, *self._speeds][:c.command_delay + 1]
        if t_adv == 0.0 and not self._done:
            self.held += 1
        self._state, self._cell = s_next, cell
        self._time += t_adv
        if not self._done and self._at_goal(s_next):
            self._done = True
        self.ticks += 1
        return cmd

    def _check_poses(self, poses: ArrayLike) -> FloatArray:
        try:
            P = np.asarray(poses, dtype=float)
        except (TypeError, ValueError):
            raise ControlError("poses must be real numbers of shape "
                               f"({self.config.n}, 3)") from None
        if P.shape != (self.config.n, 3):
            raise ControlError(f"poses must have shape ({self.config.n}, 3), got {P.shape}")
        if not np.isfinite(P).all():
            bad = int(np.flatnonzero(~np.isfinite(P).all(axis=1))[0])
            raise ControlError(f"pose of robot {bad} is not finite: {P[bad].tolist()}")
        return P

    def _inside(self, S: FloatArray, pts: FloatArray, margin: FloatArray) -> NDArray[np.bool_]:
        """For rectangles ``S`` (k, 5): every disc ``(pts, r + margin)`` inside (exact;
        ``margin`` (N,), m)."""
        r = self.config.radius + margin
        d = pts[None, :, :] - S[:, None, 0:2]
        c, s = np.cos(S[:, 2])[:, None], np.sin(S[:, 2])[:, None]
        lx = c * d[..., 0] + s * d[..., 1]
        ly = -s * d[..., 0] + c * d[..., 1]
        ok = (np.abs(lx) + r <= S[:, None, 3] / 2.0) & (np.abs(ly) + r <= S[:, None, 4] / 2.0)
        return np.all(ok, axis=1)

    def _field_path(self, s: FloatArray, cell: int, T: float
                    ) -> tuple[list[FloatArray], list[int], list[float]]:
        """Euler steps of the abstraction's field from ``s`` over ``T`` seconds (each of at
        most ``MAX_SUBSTEP_GAIN / gain``), stopping at the goal or where a step would leave the
        goal's component: the states, their cells and the times reached."""
        p = self.policy
        hmax = MAX_SUBSTEP_GAIN / p.gain
        m = max(1, math.ceil(T / hmax))
        h = T / m
        states, cells, times = [], [], []
        t = 0.0
        for _ in range(m):
            if self._at_goal(s):
                break
            u = p.cell_velocity(cell, s)[0]
            nxt = s + h * u
            c2 = p.cell_of(nxt)
            if c2 < 0 or p.field_kind[c2] == KIND_NONE:
                log.debug("an abstraction step of %.3g s leaves the goal's component", h)
                break
            if c2 != cell:  # a transition: end the path on a state of both cells
                frac = self._crossing(s, u * h, cell, c2)
                states.append(s + frac * h * u)
                cells.append(c2)
                times.append(t + frac * h)
                break
            s, cell, t = nxt, c2, t + h
            states.append(s)
            cells.append(cell)
            times.append(t)
        return states, cells, times

    def _crossing(self, s: FloatArray, step: FloatArray, old: int, new: int) -> float:
        """The fraction α ∈ (0, 1] of ``step`` at which ``s + α step`` lies in both cells
        (closed, the policy's tolerances): the transition sample, in the old cell's slice and
        the new one's, as ``abstraction.csv`` needs it (bisection; 1 when none is found)."""
        lo, hi = 0.0, 1.0
        for _ in range(CROSSING_BISECTIONS):
            mid = 0.5 * (lo + hi)
            both = containing(self.policy, (s + mid * step)[None])[0, [old, new]]
            if both[0] and both[1]:
                return mid
            if both[0]:
                lo = mid
            else:
                hi = mid
        end = containing(self.policy, (s + step)[None])[0, [old, new]]
        if not end[0]:
            log.debug("no state of both cells %d and %d on the step", old, new)
        return 1.0

    def _ahead(self, dt: float) -> FloatArray:
        """The abstraction ``dt`` seconds ahead along its field (no robot considered): where
        the robots' places are taken from."""
        if self._done:
            return self._state
        states, cells, times = self._field_path(self._state, self._cell, dt)
        self._path = (states, (cells, times))
        return states[-1] if states else self._state

    def _advance(self, pts: FloatArray, margin: FloatArray, dt: float
                 ) -> tuple[FloatArray, int, float]:
        """``(s_next, cell, t)``: the state the abstraction may move to (every disc grown by
        its ``margin`` inside), its cell and the time advanced."""
        s0, c0 = self._state, self._cell
        if self._done:
            return s0, c0, 0.0
        states, (cells, times) = self._path
        if not states:
            return s0, c0, 0.0
        S = np.array(states)
        ok = self._inside(S, pts, margin)
        k = int(np.argmin(ok)) if not ok.all() else len(ok)  # the first refused state
        if k > 0:
            return S[k - 1], cells[k - 1], times[k - 1]
        # even the first step is refused: try shorter ones from s0
        frac = 1.0
        u = self.policy.cell_velocity(c0, s0)[0]
        for _ in range(HOLD_HALVINGS):
            frac *= 0.5
            s = s0 + frac * times[0] * u
            c = self.policy.cell_of(s)
            if c == c0 and self._inside(s[None], pts, margin)[0]:
                return s, c, frac * times[0]
        return s0, c0, 0.0

    def _targets_next(self, zeta: FloatArray, A: FloatArray, h: float) -> FloatArray:
        """The controlled points' normalised places one tick ahead (the group's law)."""
        c = self.config
        decay = math.exp(-c.gain * h)
        if c.controller == "formation":
            assert c.targets is not None
            return c.targets + (zeta - c.targets) * decay
        if c.controller == "voronoi":
            zc = np.clip(zeta, -1.0, 1.0)
            cen, _ = voronoi_centroids(zc * A, A, tol=c.tol)
            tau = cen / A
            return tau + (zeta - tau) * decay
        assert c.targets is not None and c.kappa is not None
        zc = np.clip(zeta, -(1.0 - NAV_INSET), 1.0 - NAV_INSET)
        step = (1.0 - decay) * navigation_field(zc, c.targets, c.kappa)
        return zc + step * _boundary_fraction(zc, step, NAV_SAFETY)[:, None]

    def _tracking(self, P: FloatArray, s: FloatArray, s_full: FloatArray,
                  h: float) -> FloatArray:
        """Controlled-point velocities (N, 2), m/s, world frame: from their normalised places
        in the current rectangle ``s`` towards those the group's law gives them in the
        rectangle one tick ahead ``s_full``, within the command radius."""
        c = self.config
        q = control_points(P, c.lookahead)
        A = self._half(s)
        A_safe = np.where(A > 0, A, 1.0)
        zeta = _local(s, q) / A_safe
        zeta[:, A <= 0] = 0.0
        z_next = self._targets_next(zeta, np.where(A > 0, A, c.tol.min_radius), h)
        goal = _world(s_full, self._half(s_full) * z_next)
        u = (goal - q) / h
        n = np.sqrt(np.einsum("ij,ij->i", u, u))
        lam = np.where(n > c.command_radius, c.command_radius / np.where(n > 0, n, 1.0), 1.0)
        return u * lam[:, None]

    def _commands(self, P: FloatArray, u: FloatArray, h: float, err: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Robot commands from controlled-point velocities, through the spacing filter; the
        velocity (N, 2, m/s) they give the disc centres and the bound (N,) of a unicycle's
        heading drift (``|v| |ω| h``, m/s; 0 for holonomic robots).

        A robot the filter slows below ``BLOCKED`` of its wanted speed swerves (:func:`_swerve`:
        to the right of, and away from, its close neighbours — the right-hand rule: two robots
        meeting head-on both pass on the right), and the filter runs again on the result:
        whatever the wanted velocities, the filter's bound holds."""
        cmd, vel, turn, mu = self._filtered(P, u, h, err)
        blocked = mu < BLOCKED
        if np.any(blocked):
            c = self.config
            reach = 2.0 * (c.radius + c.pose_error + c.command_radius * h)
            u2 = u.copy()
            u2[blocked] = _swerve(P[:, 0:2], u, blocked, reach)
            cmd, vel, turn, mu = self._filtered(P, u2, h, err)
        if np.any(mu < 1.0):
            self.scaled += 1
        return cmd, vel, turn

    def _filtered(self, P: FloatArray, u: FloatArray, h: float, err: FloatArray
                  ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One pass of :meth:`_commands`: commands, centre velocities, drift bounds and the
        ratio (N,) of filtered to wanted centre speed."""
        c = self.config
        if c.unicycle:
            cmd = unicycle_commands(P, u, c.lookahead)
            heading = np.column_stack([np.cos(P[:, 2]), np.sin(P[:, 2])])
            vel = cmd[:, 0:1] * heading  # the disc centre's velocity
            turn = np.abs(cmd[:, 0]) * np.abs(cmd[:, 1]) * h  # heading drift over the tick
        else:
            cmd = u.copy()
            vel = u
            turn = np.zeros(c.n)
        out = _spacing_filter(P[:, 0:2], vel, turn, h, radius=c.radius, error=err,
                              top=c.command_radius, slide=not c.unicycle)
        sp0 = np.sqrt(np.einsum("ij,ij->i", vel, vel))
        sp1 = np.sqrt(np.einsum("ij,ij->i", out, out))
        if not c.unicycle:
            # sliding may turn the velocity: "blocked" is the part kept along the wanted one
            along = np.einsum("ij,ij->i", out, vel)
            ratio = np.where(sp0 > 0, along / np.where(sp0 > 0, sp0 * sp0, 1.0), 1.0)
            return out, out, turn, ratio
        # the filter only shortened the centre velocity v h: scale v alike
        mu = np.where(sp0 > 0, np.minimum(sp1 / np.where(sp0 > 0, sp0, 1.0), 1.0), 1.0)
        return _scaled(cmd, mu, True), vel * mu[:, None], turn * mu, mu


# ---------------------------------------------------------------------- plain functions
def _swerve(p: FloatArray, u: FloatArray, blocked: NDArray[np.bool_],
            reach: float) -> FloatArray:
    """Wanted velocities (k, 2) of the ``blocked`` robots: their wanted speed along
    ``R(RIGHT_HAND) n̄ + SWERVE_AWAY n̄``, with ``n̄`` the unit sum of the directions from their
    neighbours closer than ``reach`` (m) to them."""
    gi, _, _, nrm = _near_pairs(p, reach)
    n = len(p)
    away = np.column_stack([np.bincount(gi, weights=nrm[:, k], minlength=n) for k in (0, 1)])
    a: FloatArray = away[blocked].astype(float)
    na = np.sqrt(np.einsum("ij,ij->i", a, a))
    a = a / np.where(na > 0, na, 1.0)[:, None]
    cs, sn = math.cos(RIGHT_HAND), math.sin(RIGHT_HAND)
    d = np.column_stack([cs * a[:, 0] - sn * a[:, 1], sn * a[:, 0] + cs * a[:, 1]])
    d = d + SWERVE_AWAY * a
    nd = np.sqrt(np.einsum("ij,ij->i", d, d))
    speed = np.sqrt(np.einsum("ij,ij->i", u[blocked], u[blocked]))
    return d * (speed / np.where(nd > 0, nd, 1.0))[:, None]


def _scaled(cmd: FloatArray, mu: FloatArray, unicycle: bool) -> FloatArray:
    """Commands with each robot's speed scaled by ``mu`` (unicycles: ``v`` only, so the
    centre's path is the same arc, shorter)."""
    out = cmd.copy()
    if unicycle:
        out[:, 0] *= mu
    else:
        out *= mu[:, None]
    return out


def _wall_scale(p: FloatArray, vel: FloatArray, turn: FloatArray, s: FloatArray, h: float, *,
                radius: float, extra: FloatArray) -> FloatArray:
    """Per robot the factor μ ∈ [0, 1] of its speed after which its disc (centre ``p``, radius
    ``radius``) moves no farther towards any wall of rectangle ``s`` than its room there
    (``max(0, room − extra)``, ``extra`` (N,) m: a robot already outside may not go farther
    out). The motion towards a wall over ``h`` is at most ``h (vel · n + turn)`` (``n`` the
    wall's outward normal), positively homogeneous in the speed."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    L = _local(s, p)
    wl = np.column_stack([c * vel[:, 0] + sn * vel[:, 1], -sn * vel[:, 0] + c * vel[:, 1]])
    half = s[3:5] / 2.0 - radius
    mu = np.ones(len(p))
    for k in range(2):
        for sign in (1.0, -1.0):
            room = np.maximum(half[k] - sign * L[:, k] - extra, 0.0)
            go = h * (sign * wl[:, k] + turn)
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(go > room, room / np.where(go > 0, go, 1.0), 1.0)
            mu = np.minimum(mu, f)
    return np.clip(mu, 0.0, 1.0)


def _world(s: FloatArray, local: FloatArray) -> FloatArray:
    """``c + R(θ) ℓ`` for one state ``s`` and (N, 2) local points."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    return np.column_stack([s[0] + c * local[:, 0] - sn * local[:, 1],
                            s[1] + sn * local[:, 0] + c * local[:, 1]])


def _local(s: FloatArray, pts: FloatArray) -> FloatArray:
    """``R(θ)ᵀ (p − c)`` for one state ``s`` and (N, 2) world points."""
    c, sn = math.cos(s[2]), math.sin(s[2])
    d = pts - s[0:2]
    return np.column_stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]])


def _boundary_fraction(z: FloatArray, step: FloatArray, safety: float) -> FloatArray:
    """Per robot, ``min(1, safety · τ_max)`` with ``τ_max`` the step fraction that reaches a
    wall of ``[-1, 1]²``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(step > 0, (1.0 - z) / step, np.where(step < 0, (-1.0 - z) / step, np.inf))
    return np.minimum(1.0, safety * np.maximum(np.min(room, axis=1), 0.0))


def _near_pairs(p: FloatArray, reach: float
                ) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    """Ordered pairs ``(i, j)``, ``i != j``, of points closer than ``reach`` (m): ``i``, ``j``,
    their distance and the unit vector from ``j`` to ``i``.

    Up to ``DENSE_PAIRS`` points all pairs are tested; above, a uniform grid of side ``reach``
    (points sorted by cell; the 9 cells around each point found by ``searchsorted``), so time
    and memory are ``O(N + pairs)``."""
    n = len(p)
    if n <= DENSE_PAIRS:
        D = p[:, None, :] - p[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", D, D)
        np.fill_diagonal(d2, np.inf)
        ii, jj = np.nonzero(d2 < reach * reach)
    else:
        k = np.floor((p - p.min(axis=0)) / reach).astype(np.int64)
        ny = int(k[:, 1].max()) + 3
        key = (k[:, 0] + 1) * ny + (k[:, 1] + 1)  # a margin of one cell on every side
        order = np.argsort(key, kind="stable")
        sk = key[order]
        I_, J_ = [], []
        for off in (-ny - 1, -ny, -ny + 1, -1, 0, 1, ny - 1, ny, ny + 1):
            lo = np.searchsorted(sk, key + off, "left")
            hi = np.searchsorted(sk, key + off, "right")
            cnt = hi - lo
            tot = int(cnt.sum())
            if tot == 0:
                continue
            start = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt)
            I_.append(np.repeat(np.arange(n), cnt))
            J_.append(order[start + np.arange(tot)])
        ii, jj = np.concatenate(I_), np.concatenate(J_)
        D2 = p[ii] - p[jj]
        keep = (np.einsum("ij,ij->i", D2, D2) < reach * reach) & (ii != jj)
        ii, jj = ii[keep], jj[keep]
    V = p[ii] - p[jj]
    d = np.sqrt(np.einsum("ij,ij->i", V, V))
    return ii, jj, d, V / np.where(d > 0, d, 1.0)[:, None]


def _spacing_filter(p: FloatArray, vel: FloatArray, turn: FloatArray, h: float, *,
                    radius: float, error: FloatArray, top: float, slide: bool) -> FloatArray:
    """Robot velocities (N, 2) that keep every pair's discs apart, from wanted ones.

    For a pair at measured distance ``d̂`` (unit ``n`` from j to i) each robot may approach the
    other by at most ``b = max(0, (d̂ − 2r − e_i − e_j) / 2)`` over the tick (``e`` (N,) the
    bound on how far a robot is from its measured position when the command starts, m: the
    pose error, plus the commands in flight under a command delay).
    Robot i's approach is at most ``h (−vel_i · n + turn_i)`` (``turn`` bounds the drift of a
    unicycle's heading times its speed, m/s). With ``slide`` (holonomic robots) the part of
    ``vel_i`` beyond the budget along each ``n`` is removed first (the robot slides past its
    neighbour; speeds capped at ``top``, m/s); then every robot's velocity is scaled by
    ``μ_i = min(1, b / approach)`` over its neighbours. The approach is positively homogeneous
    in the speed, so the bound holds for any slower execution too. Only pairs closer than
    ``2r + 2 max e + 2 h v`` (``v`` the largest ``|vel| + turn``, after sliding) can violate
    it.

    Returns
    -------
    (N, 2) ndarray
        The filtered velocities (m/s); for unicycles only their length matters (the caller
        scales ``v`` by ``|filtered| / |vel|``).
    """
    n = len(p)
    V = vel.copy()
    if n < 2:
        return V
    emax = float(np.max(error))

    def speed_of(W: FloatArray) -> float:
        return float(np.max(np.sqrt(np.einsum("ij,ij->i", W, W)) + turn))

    def pairs_for(W: FloatArray):
        fast = speed_of(W)
        found = _near_pairs(p, 2.0 * radius + 2.0 * emax + 2.0 * h * fast)
        gi, gj, d = found[0], found[1], found[2]
        return fast, found, np.maximum(0.0, 0.5 * (d - 2.0 * radius - error[gi] - error[gj]))

    def approach(W: FloatArray, gi: NDArray[np.intp], nrm: FloatArray) -> FloatArray:
        return h * (-(W[gi] * nrm).sum(axis=1) + turn[gi])

    fast, (gi, _, _, nrm), budget = pairs_for(V)
    if slide and len(gi):
        over = np.maximum(approach(V, gi, nrm) - budget, 0.0) / h
        for k in range(2):
            V[:, k] += np.bincount(gi, weights=over * nrm[:, k], minlength=n)
        sp = np.sqrt(np.einsum("ij,ij->i", V, V))
        V *= np.where(sp > top, top / np.where(sp > 0, sp, 1.0), 1.0)[:, None]
        if speed_of(V) > fast:  # sliding sped a robot up: pairs farther out may matter now
            fast, (gi, _, _, nrm), budget = pairs_for(V)
    if len(gi) == 0:
        return V
    a = approach(V, gi, nrm)
    mu = np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(a > budget, budget / np.where(a > 0, a, 1.0), 1.0)
    np.minimum.at(mu, gi, f)
    return V * np.clip(mu, 0.0, 1.0)[:, None]


# ---------------------------------------------------------------------- a simulated loop
@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """The ticks of :func:`run_closed_loop`.

    Attributes
    ----------
    t : (n_t,) ndarray
        Tick times, s.
    states : (n_t, 5) ndarray
        The controller's abstraction at each tick (the true rectangle).
    poses : (n_t, N, 3) ndarray
        True robot poses ``(x, y, φ)`` at each tick.
    commands : (n_t - 1, N, 2) ndarray
        The commands returned at each tick but the last.
    cells : (n_t,) ndarray of int
    reached_goal : bool
    radius : float
    unicycle : bool
    held : int
        Ticks at which the abstraction held.
    """

    t: FloatArray
    states: FloatArray
    poses: FloatArray
    commands: FloatArray
    cells: NDArray[np.int64]
    reached_goal: bool
    radius: float
    unicycle: bool
    held: int

    def escape(self) -> FloatArray:
        """``(n_t, N)`` penetration (m) of each true disc outside the true rectangle (0 when
        inside), exact."""
        return disc_escape(self.states, to_local(self.states, self.poses[..., 0:2]), self.radius)

    def min_distance(self) -> FloatArray:
        """``(n_t,)`` smallest centre distance between two robots per tick, m."""
        return min_centre_distances(self.poses[..., 0:2])


def run_closed_loop(ctrl: GroupController, *, dt: float = 0.05, max_time: float = 600.0,
                    pose_noise: float = 0.0, command_delay: int = 0,
                    speed_factor: ArrayLike | None = None, drop_ticks: ArrayLike = (),
                    settle: float = 0.0, seed: int = 0,
                    initial: ArrayLike | None = None,
                    stale_on_drop: bool = False) -> ClosedLoopRun:
    """Simulate the robots of ``ctrl`` closing the loop every ``dt`` seconds.

    Parameters
    ----------
    ctrl : GroupController
    dt : float
        Control period, s.
    max_time : float
        Stop after this long, s.
    pose_noise : float
        Measured positions are the true ones plus a uniform error in the disc of this radius
        (m); headings get ``pose_noise / max(r, ε)`` rad. Give the controller
        ``pose_error >= pose_noise``.
    command_delay : int
        Commands reach the robots this many ticks late (zero commands until then).
    speed_factor : (N,) array_like, optional
        Each robot executes this fraction (in [0, 1]) of its commands (a slow robot: 0.5).
    drop_ticks : sequence of int
        Ticks at which the controller is not called (it does not know in advance): the robots
        stop during the dropped tick (a watchdog zeroes the stale command), or, with
        ``stale_on_drop``, keep applying the last command (give the controller
        ``command_hold=2``).
    settle : float
        Seconds to keep running after the goal is reached (robots settle on their targets).
    seed : int
        Seed of the noise.
    initial : (N, 3) array_like, optional
        True poses at the start (default :meth:`GroupController.initial_poses`).
    """
    c = ctrl.config
    rng = np.random.default_rng(seed)
    lam = np.ones(c.n) if speed_factor is None else np.broadcast_to(
        np.asarray(speed_factor, dtype=float), (c.n,))
    drops = {int(k) for k in np.asarray(drop_ticks, dtype=int).ravel().tolist()}
    poses = (ctrl.initial_poses() if initial is None
             else np.array(initial, dtype=float).reshape(c.n, 3))
    T, S, X, cells = [0.0], [ctrl.abstraction], [poses.copy()], [ctrl.cell]
    C: list[FloatArray] = []
    pending = [np.zeros((c.n, 2)) for _ in range(command_delay)]
    t, k, t_done = 0.0, 0, None
    zero = np.zeros((c.n, 2))
    while t < max_time:
        if k in drops:
            cmd = C[-1] if stale_on_drop and C else zero
        else:
            meas = poses.copy()
            if pose_noise > 0:
                ang = rng.uniform(0.0, 2.0 * math.pi, c.n)
                rad = pose_noise * np.sqrt(rng.uniform(0.0, 1.0, c.n))
                meas[:, 0] += rad * np.cos(ang)
                meas[:, 1] += rad * np.sin(ang)
                meas[:, 2] += rng.uniform(-1.0, 1.0, c.n) * pose_noise / max(c.radius,
                                                                             c.lookahead)
            cmd = ctrl.step(meas, dt)
        pending.append(cmd)
        applied = pending.pop(0) * lam[:, None]
        poses = _move(poses, applied, dt, c.unicycle)
        t += dt
        k += 1
        T.append(t)
        S.append(ctrl.abstraction)
        X.append(poses.copy())
        C.append(cmd)
        cells.append(ctrl.cell)
        if ctrl.done and t_done is None:
            t_done = t
        if t_done is not None and t - t_done >= settle:
            break
    return ClosedLoopRun(t=np.array(T), states=np.array(S), poses=np.array(X),
                         commands=np.array(C) if C else np.zeros((0, c.n, 2)),
                         cells=np.array(cells, dtype=np.int64), reached_goal=ctrl.done,
                         radius=c.radius, unicycle=c.unicycle, held=ctrl.held)


def _move(poses: FloatArray, cmd: FloatArray, dt: float, unicycle: bool) -> FloatArray:
    """The robot model: exact unicycle arcs, or holonomic integrators."""
    if unicycle:
        return integrate_unicycle(poses, cmd, dt)
    out = poses.copy()
    out[:, 0:2] += dt * cmd
    return out


def run_outputs(run: ClosedLoopRun, ctrl: GroupController, *, blend: bool
                ) -> tuple[Run, GroupRun]:
    """The closed loop as the files of ``corral run`` see a run: the abstraction as a
    :class:`~corral.sim.Run` (one sample per tick; a cell change gets the doubled sample,
    same time and state, old then new cell, as ``abstraction.csv`` has it) and the robots as a
    :class:`~corral.robots.GroupRun` at the ticks (``headings`` for unicycles)."""
    from .geometry.hpoly import readonly
    from .robots.simulate import GroupRun
    from .sim import Run
    from .sim.hybrid import Transition

    c = ctrl.config
    T, S, C = run.t, run.states, run.cells
    change = np.flatnonzero(C[1:] != C[:-1]) + 1  # tick k changes cell from C[k-1]
    idx = np.sort(np.concatenate([np.arange(len(T)), change]))
    cells = C[idx].copy()
    first = np.r_[True, idx[1:] != idx[:-1]]  # the first of a doubled pair keeps the old cell
    dup = np.flatnonzero(~first) - 1
    cells[dup] = C[idx[dup] - 1]
    states = S[idx]
    vel = np.zeros_like(S)
    dt = np.diff(T)
    vel[:-1] = np.diff(S, axis=0) / np.where(dt > 0, dt, 1.0)[:, None]
    p = ctrl.policy
    g = S[-1] - p.goal
    g[2] = p.theta_scale * offset_near(float(S[-1, 2]), float(p.goal[2]))
    reached = run.reached_goal
    abst = Run(t=readonly(T[idx]), states=readonly(states),
               cells=readonly(cells, np.intp), velocities=readonly(vel[idx]),
               transitions=tuple(
                   Transition(t=float(T[k]), from_cell=int(C[k - 1]), to_cell=int(C[k]),
                              state=tuple(float(x) for x in S[k]), jump=0.0, jump_unblended=0.0)
                   for k in change),
               reached_goal=reached, stop_reason="goal" if reached else "max_time",
               blend=blend, steps=ctrl.ticks, final_distance=float(np.sqrt(g @ g)),
               extra={"closed_loop": True, "held_ticks": run.held})
    local = np.stack([_local(s, P[:, 0:2]) for s, P in zip(S, run.poses, strict=True)])
    grun = GroupRun(t=readonly(T), states=readonly(S), positions=readonly(run.poses[..., 0:2]),
                    local=readonly(local), velocities=None, radius=c.radius,
                    controller=c.controller, gain=c.gain, abstraction_rate=0.0,
                    targets=None if c.targets is None else readonly(c.targets), grid=None,
                    substeps=ctrl.ticks, tol=c.tol,
                    headings=readonly(run.poses[..., 2]) if c.unicycle else None)
    return abst, grun


def with_group(scenario: Scenario, **changes: Any) -> Scenario:
    """``scenario`` with ``[group]`` fields replaced (e.g. ``kinematics="unicycle"``)."""
    return dataclasses.replace(scenario, group=dataclasses.replace(scenario.group, **changes))
