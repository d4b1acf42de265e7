"""Robot groups driven along a given abstraction trajectory (METHOD.md section 7).

:func:`simulate_group` takes the abstraction's sampled trajectory ``(t, states)`` (from
``corral run`` or synthetic) and integrates the robots' motion inside the moving rectangle. It
never looks at obstacles: the robots' safety comes from staying inside the true rectangle,
whose safety is the abstraction's business.

Each robot's world velocity is the composition
``ṗ = ċ + θ̇ J R ℓ + R ℓ̇`` with ``ℓ̇ = Ȧ ζ + A ζ̇_ctrl`` (``ℓ = A ζ``): the frame's translation,
rotation and stretch are fed forward, and the control law ``ζ̇_ctrl`` acts in the normalised
inner box ``[-1, 1]²``. Because the frame motion is fed forward exactly, the robots' positions
are advanced in ζ, which makes containment exact in discrete time:

- ``formation`` and ``voronoi``: ``ζ̇ = −k (ζ − τ)`` with the target ``τ`` (grid point, or
  normalised clipped-cell centroid, frozen over a sub-step) in the box: the exact step
  ``ζ ← τ + (ζ − τ) e^{−k h}`` is a convex combination of two points of the box;
- ``navigation``: an Euler step along the navigation field, shortened to at most ``nav_safety``
  of the distance to the wall along the step (fraction-to-the-boundary rule).

Switching off ``frame_motion`` (eq. 2 of the paper) or ``shape_feedforward`` adds the exact
uncompensated frame motion (``ℓ ← R(−Δθ) ℓ``, respectively ``ℓ`` held while ``A`` changes),
so that the tests can show what each term does.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry.hpoly import readonly
from ..scenario import Group
from ..tolerance import Tolerance
from .controllers import (
    CONTROLLERS,
    SPACING_MARGIN,
    default_spread,
    formation_targets,
    grid_cells,
    grid_shape,
    jittered_grid,
    navigation_field,
    navigation_kappa,
    safe_step,
    spacing_ratio,
    spacing_scale,
    voronoi_centroids,
)
from .frame import (
    AbstractionTrajectory,
    RobotError,
    disc_escape,
    inner_half_extents,
    min_centre_distances,
    rotation,
    world_positions,
    world_velocity,
)

__all__ = ["GroupRun", "GroupOptions", "simulate_group", "initial_positions"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Init = Literal["random", "jittered", "targets"]


@dataclass(frozen=True, eq=False)
class GroupRun:
    """The robots' motion along an abstraction trajectory.

    Attributes
    ----------
    t : (n_t,) ndarray
        Sample times, s (those of the abstraction trajectory).
    states : (n_t, 5) ndarray
        Abstraction states at ``t`` (θ unwrapped), world frame.
    positions : (n_t, N, 2) ndarray
        Robot centres, world frame, m.
    local : (n_t, N, 2) ndarray
        Robot centres ``ℓ`` in the abstraction's body frame, m.
    velocities : (n_t, N, 2) ndarray or None
        Commanded (= actual) world velocities ``ṗ`` at the samples, m/s (``None`` when not
        recorded).
    radius : float
        Robot radius, m.
    controller : str
    gain : float
        Robot gain k, 1/s.
    abstraction_rate : float
        Largest relative rate of the frame (``AbstractionTrajectory.max_relative_rate``), 1/s.
    targets : (N, 2) ndarray or None
        Normalised grid targets ξ (formation, navigation).
    grid : (int, int) or None
    substeps : int
        Number of control updates used in total.
    frame_motion, shape_feedforward : bool
        Which feed-forward terms were used.
    headings : (n_t, N) ndarray or None
        Headings φ of differential-drive robots, rad, world frame (``None``: holonomic
        robots, which have none); ``robots.csv`` then has a ``heading`` column.
    tol : Tolerance
    """

    t: FloatArray
    states: FloatArray
    positions: FloatArray
    local: FloatArray
    velocities: FloatArray | None
    radius: float
    controller: str
    gain: float
    abstraction_rate: float
    targets: FloatArray | None
    grid: tuple[int, int] | None
    substeps: int
    frame_motion: bool = True
    shape_feedforward: bool = True
    tol: Tolerance = field(kw_only=True, repr=False)
    headings: FloatArray | None = field(default=None, kw_only=True, repr=False)

    @property
    def n_robots(self) -> int:
        return int(self.positions.shape[1])

    @property
    def time_scale_margin(self) -> float:
        """``gain / abstraction_rate``: how much faster the robots are than the frame moves
        them relative to their box (``inf`` for a frame that never rotates or reshapes)."""
        return self.gain / self.abstraction_rate if self.abstraction_rate > 0 else math.inf

    @cached_property
    def escape(self) -> FloatArray:
        """``(n_t, N)`` penetration (m) of each disc outside the true rectangle, 0 when inside:
        ``max(|ℓ_x| + r − w/2, |ℓ_y| + r − h/2, 0)``."""
        return readonly(disc_escape(self.states, self.local, self.radius))

    @cached_property
    def max_robot_escape(self) -> float:
        """Worst penetration (m) of any disc outside the true rectangle over all samples."""
        return float(np.max(self.escape))

    @cached_property
    def robots_inside(self) -> bool:
        """Every disc inside the true rectangle at every sample (within ``tol.feas``)."""
        return self.max_robot_escape <= self.tol.feas

    @cached_property
    def min_distance_per_sample(self) -> FloatArray:
        """``(n_t,)`` smallest centre-to-centre robot distance per sample, m (``inf`` for one
        robot). A k-d tree per sample: ``O(N log N)`` each."""
        return readonly(min_centre_distances(self.positions))

    @cached_property
    def min_robot_distance(self) -> float:
        """Smallest centre-to-centre distance between two robots over all samples, m (discs
        overlap when it is below ``2 r``)."""
        return float(np.min(self.min_distance_per_sample))

    @cached_property
    def robots_apart(self) -> bool:
        """No two discs overlap at any sample: every centre distance ``>= 2r − tol.feas``
        (the rule of ``corral check``'s ``robot_overlap``)."""
        return self.min_robot_distance >= 2.0 * self.radius - self.tol.feas

    def summary(self) -> dict[str, float | bool | int | str]:
        """The metrics as plain JSON-able values."""
        return {
            "controller": self.controller,
            "robots": self.n_robots,
            "radius": self.radius,
            "robots_inside": bool(self.robots_inside),
            "min_robot_distance": _finite_or_none(self.min_robot_distance),
            "max_robot_escape": self.max_robot_escape,
            "gain": self.gain,
            "time_scale_margin": _finite_or_none(self.time_scale_margin),
        }


def _finite_or_none(v: float):
    return float(v) if math.isfinite(v) else None


def initial_positions(n: int, half: ArrayLike, init: Init | ArrayLike, *,
                      rng: np.random.Generator | None, grid: tuple[int, int],
                      targets: FloatArray | None, d_min: float,
                      spread: float | tuple[float, float] = 1.0,
                      scale: ArrayLike | None = None) -> FloatArray:
    """Normalised initial positions ζ₀ (``(n, 2)``) in the start rectangle's inner box.

    Parameters
    ----------
    n : int
    half : (2,) array_like
        Inner half-extents ``A`` at the start, m.
    init : {"random", "jittered", "targets"} or (n, 2) array_like
        ``random``: uniform in the inner box (no spacing guarantee); ``jittered``: each robot
        uniform in a box around its grid point (grid of spread ``spread``), of half-side
        ``(pitch − d_min)/2`` per axis, so that robots are at least ``d_min`` apart (needs the
        grid rows to hold at the start shape); ``targets``: the grid targets; an array: local
        positions ℓ in m (checked to be inside).
    rng : numpy.random.Generator
        Required for ``random`` and ``jittered``.
    grid : (int, int)
    targets : (n, 2) ndarray or None
    d_min : float
        Spacing for ``jittered``, m.
    spread : float or (float, float)
        Grid spread λ for ``jittered``.
    scale : (2,) array_like, optional
        Spacing scale ``σ`` (:func:`~corral.robots.controllers.spacing_scale`): ``jittered``
        is then :func:`~corral.robots.controllers.jittered_grid`, spaced at every shape with
        ``A ≥ A_min`` (``half`` and ``d_min`` are not used).
    """
    A = np.asarray(half, dtype=float)
    if isinstance(init, str):
        if init == "targets":
            if targets is None:
                raise RobotError("init='targets' needs a controller with targets")
            return np.array(targets, dtype=float)
        if rng is None:
            raise RobotError(f"init={init!r} needs rng (a numpy.random.Generator)")
        if init == "random":
            return rng.uniform(-1.0, 1.0, size=(n, 2))
        if init == "jittered" and scale is not None:
            return jittered_grid(n, grid, spread, scale, rng)
        if init == "jittered":
            lam = np.broadcast_to(np.asarray(spread, dtype=float), (2,))
            lattice = formation_targets(n, grid, spread)
            k = np.asarray(grid, dtype=float)
            pitch = np.where(k > 1, 2.0 * A * lam / np.where(k > 1, k - 1, 1.0), 2.0 * A)
            jit = np.clip((pitch - d_min) / 2.0, 0.0, None) / A  # normalised half-side
            z = lattice + rng.uniform(-1.0, 1.0, size=(n, 2)) * jit
            return np.clip(z, -1.0, 1.0)
        raise RobotError(f"unknown init {init!r}; use random, jittered, targets or an array")
    L = np.asarray(init, dtype=float)
    if L.shape != (n, 2):
        raise RobotError(f"initial positions must have shape ({n}, 2), got {L.shape}")
    Z = L / A
    if np.any(np.abs(Z) > 1.0):
        raise RobotError("initial positions must lie inside the start rectangle's inner box")
    return Z


def simulate_group(
    t: ArrayLike,
    states: ArrayLike,
    group: Group,
    controller: str | None = None,
    *,
    rng: np.random.Generator | None,
    gain: float | None = None,
    time_scale: float = 10.0,
    d_min: float | None = None,
    grid: tuple[int, int] | None = None,
    spread: float | tuple[float, float] | None = None,
    init: Init | ArrayLike = "jittered",
    rates: ArrayLike | None = None,
    frame_motion: bool = True,
    shape_feedforward: bool = True,
    max_step: float = 0.5,
    kappa_factor: float = 1.5,
    nav_safety: float = 0.5,
    record_velocities: bool = True,
    progress: Callable[[int, int], None] | None = None,
    half_min: ArrayLike | None = None,
    spacing: bool = True,
    tol: Tolerance,
) -> GroupRun:
    """Move a robot group inside a sampled abstraction trajectory.

    Parameters
    ----------
    t : (n_t,) array_like
        Sample times, s, non-decreasing; a repeated sample (same time and state, as
        ``abstraction.csv`` has at cell transitions) is dropped, so the run's ``t`` holds the
        distinct times.
    states : (n_t, 5) array_like
        Abstraction states ``(x, y, θ, w, h)``, world frame (θ rad, unwrapped here).
    group : Group
        ``robots`` N, ``radius`` r (m), ``controller``.
    controller : {"formation", "voronoi", "navigation"}, optional
        Overrides ``group.controller``.
    rng : numpy.random.Generator or None
        Source of the random initial positions (``None`` only with deterministic ``init``).
    gain : float, optional
        Robot gain k (1/s). Default: ``time_scale ×`` the abstraction's largest relative rate
        (or ``time_scale / duration`` for a frame that never rotates or reshapes).
    time_scale : float
        Desired separation ``k / rate`` when ``gain`` is not given.
    d_min : float, optional
        Spacing for ``init="jittered"`` (m); default ``2 r``.
    grid : (int, int), optional
        ``(n_c, n_r)``; default :func:`~corral.robots.controllers.grid_shape` (near-square;
        :func:`~corral.robots.constraints.choose_grid` picks one that fits an abstraction).
    spread : float or (float, float), optional
        Grid spread λ; default :func:`~corral.robots.controllers.default_spread`.
    init : {"jittered", "random", "targets"} or (N, 2) array_like
        See :func:`initial_positions`. Default ``jittered``: random (from ``rng``) but at least
        ``d_min`` apart when the grid fits the start shape; ``random`` may start with
        overlapping discs.
    rates : (n_t, 5) array_like, optional
        Abstraction rates at the samples (e.g. ``u_A``); default finite differences. Between
        samples the frame follows the linear interpolation of ``states``.
    frame_motion : bool
        Feed the frame's rotation forward (``θ̇ J R ℓ``); ``False`` is the paper's eq. (2).
    shape_feedforward : bool
        Feed the shape change forward (``Ȧ ζ``, the grid's ``ṡ`` feed-forward).
    max_step : float
        Largest ``k h`` per control update; each sample interval is split into
        ``ceil(k Δt / max_step)`` updates.
    kappa_factor : float
        Safety factor of the navigation exponents (:func:`navigation_kappa`).
    nav_safety : float
        Fraction of the distance to the wall a navigation step may use, in (0, 1).
    record_velocities : bool
        Keep ``GroupRun.velocities`` (another ``n_t × N × 2`` array; off saves memory for
        large groups on long routes).
    progress : callable, optional
        ``progress(done, total)`` after every sample interval (e.g. a tqdm bar's update).
    half_min : (2,) array_like, optional
        ``A_min`` (m), the smallest inner half-extents the spacing must hold at (e.g.
        :attr:`~corral.robots.constraints.GroupLayout.half_min`); default: the smallest over
        ``states``. ``voronoi`` and ``navigation`` steps go through
        :func:`~corral.robots.controllers.safe_step` in ``η = σ ζ``, ``σ = A_min / d_min``,
        and ``init="jittered"`` starts spaced in η, so no two discs come closer than ``d_min``
        while the shapes have ``A ≥ A_min`` (docs/robots.md, "Spacing").
    spacing : bool
        Use the safety filter (default). False runs the bare voronoi and navigation laws (for
        the tests that study them, e.g. the navigation function's descent from a random
        start).
    tol : Tolerance
        For the metrics and the Voronoi clamping.

    Returns
    -------
    GroupRun
    """
    traj = AbstractionTrajectory.from_arrays(t, states, rates, tol=tol)
    opts = GroupOptions(gain=gain, time_scale=time_scale, d_min=d_min, grid=grid,
                        spread=spread, init=init, frame_motion=frame_motion,
                        shape_feedforward=shape_feedforward, max_step=max_step,
                        kappa_factor=kappa_factor, nav_safety=nav_safety,
                        record_velocities=record_velocities, half_min=half_min,
                        spacing=spacing)
    law = _group_law(traj, group, controller, opts, tol=tol)
    zeta = _initial(law, traj, opts, rng)
    Z, Zdot, total = _integrate(traj, law, zeta, opts, progress)
    run = _group_run(traj, law, Z, Zdot, total, opts)
    log.info("simulated %d %s robots over %d samples (%d updates), gain %.3g 1/s, margin %.3g",
             law.n, law.controller, traj.n, total, law.gain, run.time_scale_margin)
    return run


@dataclass(frozen=True)
class GroupOptions:
    """The tuning of :func:`simulate_group` (its keyword arguments of the same names)."""

    gain: float | None = None
    time_scale: float = 10.0
    d_min: float | None = None
    grid: tuple[int, int] | None = None
    spread: float | tuple[float, float] | None = None
    init: Init | ArrayLike = "jittered"
    frame_motion: bool = True
    shape_feedforward: bool = True
    max_step: float = 0.5
    kappa_factor: float = 1.5
    nav_safety: float = 0.5
    record_velocities: bool = True
    half_min: ArrayLike | None = None
    spacing: bool = True


@dataclass(frozen=True, eq=False)
class _Law:
    """The robot law of one run, fixed before integrating: controller, group size and radius,
    gain k (1/s), the frame's largest relative rate (1/s), grid, spread, targets, navigation
    exponents, spacing d_min (m) and scale σ, inner half-extents per sample (m)."""

    controller: str
    n: int
    radius: float
    gain: float
    rate: float
    grid: tuple[int, int]
    spread: float | tuple[float, float]
    targets: FloatArray | None
    kappa: FloatArray | None
    d_min: float
    half_min: FloatArray
    sigma: FloatArray
    half: FloatArray
    tol: Tolerance

    def field_and_target(self, z: FloatArray, A: FloatArray
                         ) -> tuple[FloatArray, FloatArray | None]:
        """ζ̇_ctrl per unit gain, and the target τ of the exponential laws."""
        if self.controller == "formation":
            assert self.targets is not None  # set for formation and navigation
            tau = self.targets
        elif self.controller == "voronoi":
            c, _ = voronoi_centroids(z * A, A, tol=self.tol)
            tau = c / A
        else:
            assert self.targets is not None and self.kappa is not None  # navigation: both set
            return navigation_field(z, self.targets, self.kappa), None
        return tau - z, tau


def _group_law(traj: AbstractionTrajectory, group: Group, controller: str | None,
               opts: GroupOptions, *, tol: Tolerance) -> _Law:
    """Check the arguments and fix the law (:class:`_Law`)."""
    ctrl = controller if controller is not None else group.controller
    if ctrl not in CONTROLLERS:
        raise RobotError(f"unknown controller {ctrl!r}; use one of {', '.join(CONTROLLERS)}")
    n, r = int(group.robots), float(group.radius)
    if n < 1 or not r > 0:
        raise RobotError(f"need robots >= 1 and radius > 0, got {n}, {r}")
    if not 0 < opts.nav_safety < 1:
        raise RobotError(f"nav_safety must be in (0, 1), got {opts.nav_safety!r}")
    if not opts.max_step > 0:
        raise RobotError(f"max_step must be positive, got {opts.max_step!r}")
    S = np.asarray(traj.states)
    A_all = inner_half_extents(S, r)
    if np.any(A_all <= 0):
        i = int(np.argmax(np.any(A_all <= 0, axis=1)))
        raise RobotError(f"the rectangle at t={traj.t[i]:g} is too small for a robot of radius "
                         f"{r:g} (w={S[i, 3]:g}, h={S[i, 4]:g})")
    rate = traj.max_relative_rate(r)
    k = _robot_gain(traj, rate, opts)
    grid = grid_shape(n) if opts.grid is None else opts.grid
    grid = (int(grid[0]), int(grid[1]))
    grid_cells(n, grid)  # validates
    lam = default_spread(ctrl, grid) if opts.spread is None else opts.spread
    targets = formation_targets(n, grid, lam) if ctrl in ("formation", "navigation") else None
    kappa = (navigation_kappa(targets, opts.kappa_factor)
             if ctrl == "navigation" and targets is not None else None)
    dmin = 2.0 * r if opts.d_min is None else float(opts.d_min)
    Amin = (np.min(A_all, axis=0) if opts.half_min is None
            else np.asarray(opts.half_min, dtype=float))
    return _Law(controller=ctrl, n=n, radius=r, gain=k, rate=rate, grid=grid, spread=lam,
                targets=targets, kappa=kappa, d_min=dmin, half_min=Amin,
                sigma=spacing_scale(Amin, dmin / 2.0), half=A_all, tol=tol)


def _robot_gain(traj: AbstractionTrajectory, rate: float, opts: GroupOptions) -> float:
    """k (1/s): ``opts.gain``, else ``time_scale ×`` the frame's rate (or 1 / duration)."""
    gain = opts.gain
    if gain is None:
        if not opts.time_scale > 0:
            raise RobotError(f"time_scale must be positive, got {opts.time_scale!r}")
        gain = opts.time_scale * max(rate, 1.0 / float(traj.t[-1] - traj.t[0]))
    k = float(gain)
    if not k > 0:
        raise RobotError(f"gain must be positive, got {gain!r}")
    if rate > 0 and k / rate < 1.0:
        log.warning("robot gain %.3g 1/s is slower than the abstraction (rate %.3g 1/s)", k, rate)
    return k


def _initial(law: _Law, traj: AbstractionTrajectory, opts: GroupOptions,
             rng: np.random.Generator | None) -> FloatArray:
    """ζ₀ (N, 2), checked for spacing (a warning) and, for navigation, strictly inside."""
    zeta = initial_positions(law.n, law.half[0], opts.init, rng=rng, grid=law.grid,
                             targets=law.targets, d_min=law.d_min, spread=law.spread,
                             scale=law.sigma)
    if spacing_ratio(zeta, law.sigma) < 1.0 - SPACING_MARGIN:
        log.warning("the robots do not start %.3g m apart at the smallest shape (A_min = %s): "
                    "spacing is not guaranteed", law.d_min, np.round(law.half_min, 6).tolist())
    if law.controller == "navigation" and np.any(np.abs(zeta) >= 1.0):
        raise RobotError("navigation needs initial positions strictly inside the inner box")
    return zeta


def _integrate(traj: AbstractionTrajectory, law: _Law, zeta: FloatArray, opts: GroupOptions,
               progress: Callable[[int, int], None] | None
               ) -> tuple[FloatArray, FloatArray | None, int]:
    """ζ at every sample (n_t, N, 2), ζ̇_ctrl at every sample (or ``None``) and the number of
    control updates: each sample interval split into ``ceil(k Δt / max_step)`` updates."""
    k = law.gain
    nt = traj.n
    Z = np.empty((nt, law.n, 2))
    Zdot = np.empty((nt, law.n, 2)) if opts.record_velocities else None
    T = np.asarray(traj.t)
    total = 0
    for i in range(nt - 1):
        dt = T[i + 1] - T[i]
        m = max(1, math.ceil(k * dt / opts.max_step))
        h = dt / m
        decay = math.exp(-k * h)
        Z[i] = zeta
        for j in range(m):
            tau0 = T[i] + j * h
            s0, s1 = traj.at([tau0, tau0 + h])
            F, zeta = _update(law, opts, zeta, s0, s1, h, decay)
            if j == 0 and Zdot is not None:
                Zdot[i] = k * F
            total += 1
        if progress is not None:
            progress(i + 1, nt - 1)
    Z[-1] = zeta
    if Zdot is not None:
        F, _ = law.field_and_target(zeta, law.half[-1])
        Zdot[-1] = k * F
    return Z, Zdot, total


def _update(law: _Law, opts: GroupOptions, zeta: FloatArray, s0: FloatArray, s1: FloatArray,
            h: float, decay: float) -> tuple[FloatArray, FloatArray]:
    """One control update of length ``h`` (s) from frame state ``s0`` to ``s1``: the field
    ζ̇_ctrl per unit gain at its start, and the new ζ."""
    r = law.radius
    A0 = s0[3:5] / 2.0 - r
    A1 = s1[3:5] / 2.0 - r
    F, tau = law.field_and_target(zeta, A0)
    if tau is not None:
        new = tau + (zeta - tau) * decay
    else:
        step = law.gain * h * F
        new = zeta + step * _boundary_fraction(zeta, step, opts.nav_safety)[:, None]
    # formation keeps spacing by its boxes; the others through the buffered cells
    zeta = (new if law.controller == "formation" or not opts.spacing
            else safe_step(zeta, new, law.sigma))
    if not opts.frame_motion or not opts.shape_feedforward:
        L = zeta * A0
        if not opts.frame_motion:
            L = L @ rotation(-(s1[2] - s0[2])).T
        zeta = L / (A0 if opts.shape_feedforward else A1)
    return F, zeta


def _group_run(traj: AbstractionTrajectory, law: _Law, Z: FloatArray, Zdot: FloatArray | None,
               total: int, opts: GroupOptions) -> GroupRun:
    """The :class:`GroupRun` of the integrated ζ: local and world positions and velocities."""
    S = np.asarray(traj.states)
    A_all = law.half
    local = Z * A_all[:, None, :]
    vel = None
    if Zdot is not None:
        V = np.asarray(traj.sample_rates)
        local_dot = Zdot * A_all[:, None, :]
        if opts.shape_feedforward:
            local_dot = local_dot + Z * (V[:, None, 3:5] / 2.0)
        vel = readonly(world_velocity(S, V, local, local_dot, frame_motion=opts.frame_motion))
    return GroupRun(
        t=traj.t, states=traj.states, positions=readonly(world_positions(S, local)),
        local=readonly(local), velocities=vel, radius=law.radius, controller=law.controller,
        gain=law.gain, abstraction_rate=law.rate,
        targets=None if law.targets is None else readonly(law.targets), grid=law.grid,
        substeps=total, frame_motion=opts.frame_motion,
        shape_feedforward=opts.shape_feedforward, tol=law.tol)


def _boundary_fraction(z: FloatArray, step: FloatArray, safety: float) -> FloatArray:
    """Per robot, ``min(1, safety · τ_max)`` with ``τ_max`` the step fraction that reaches a
    wall of ``[-1, 1]²`` (fraction-to-the-boundary rule; keeps every step strictly inside)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(step > 0, (1.0 - z) / step, np.where(step < 0, (-1.0 - z) / step, np.inf))
    # a robot already outside (only when a feed-forward term is switched off) does not move
    # further out
    return np.minimum(1.0, safety * np.maximum(np.min(room, axis=1), 0.0))
