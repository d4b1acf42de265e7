"""IR-SIM ↔ corral: a corral scenario as an IR-SIM world, and the closed loop between them.

Example code, not part of the library: ``corral`` never imports ``irsim`` (``pip install -e
'.[irsim]'`` installs it). Three pieces:

- :class:`IrsimWorld` builds a headless IR-SIM environment from a :class:`corral.Scenario`:
  the obstacles as static polygons, the boundary as a static closed line string (a disc that
  touches it collides), and N disc robots with ``diff`` (differential drive, commands
  ``(v, ω)``) or ``omni`` (holonomic, commands ``(vx, vy)``) kinematics, the scenario's speed
  limits as IR-SIM's velocity limits and a step time of ``dt`` (0.05 s = 20 Hz). It steps the
  robots with one command per robot and reads back their poses and IR-SIM's collision flags.
- :func:`closed_loop` runs corral's runtime (:class:`corral.runtime.GroupController`) against
  it: every tick the measured IR-SIM poses go in, the commands come out and IR-SIM integrates
  them. It records the poses, the controller's rectangle and IR-SIM's collisions.
- :func:`check_record` checks the record with exact geometry, independently of IR-SIM's
  (polygonised) collision test: every disc inside the rectangle at every tick, no two discs
  closer than ``2r``, no disc within ``r`` of an obstacle or the boundary.

IR-SIM's frames: its ``omni`` model takes body-frame ``(forward, lateral)`` velocities, so a
world-frame command is rotated by ``−θ`` of the robot; ``diff`` takes ``(v, ω)`` as corral's
unicycle runtime gives them. Poses are ``(x, y, θ)``, world frame, m and rad.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import shapely
import yaml
from numpy.typing import NDArray

log = logging.getLogger("corral.examples.irsim")

FloatArray = NDArray[np.float64]

#: corral's kinematics names and IR-SIM's.
IRSIM_KINEMATICS = {"holonomic": "omni", "unicycle": "diff"}

#: 20 Hz, the control rate of the issue.
DEFAULT_DT = 0.05


def import_irsim() -> ModuleType:
    """Import ``irsim`` quietly, leaving matplotlib's backend as it was.

    Importing IR-SIM switches matplotlib to an interactive backend when it can (TkAgg, then
    Qt5Agg) and prints each failure on stdout (on a machine without a display: both, then it
    takes Agg). The text is logged at debug level instead, and the backend is put back: the
    one in use before, or Agg when matplotlib was not loaded yet (headless IR-SIM draws
    nothing, and an interactive backend switched on behind a caller's back would open windows
    for their figures).

    Raises
    ------
    ModuleNotFoundError
        IR-SIM is not installed (``pip install ir-sim`` or ``pip install -e '.[irsim]'``).
    """
    if "irsim" in sys.modules:
        return sys.modules["irsim"]
    mpl = sys.modules.get("matplotlib")
    before = mpl.get_backend() if mpl is not None else "agg"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        import irsim
    if buf.getvalue().strip():
        log.debug("irsim import: %s", buf.getvalue().strip())
    mpl = sys.modules["matplotlib"]  # loaded by irsim
    if mpl.get_backend().lower() != before.lower():
        mpl.use(before)
    return irsim


def irsim_version() -> str:
    """IR-SIM's version string."""
    return str(import_irsim().__version__)


# --------------------------------------------------------------------------------------------
# the world


def world_config(scenario: Any, poses: FloatArray, *, kinematics: str, radius: float,
                 max_speed: float, max_turn_rate: float, dt: float,
                 collision_mode: str = "stop",
                 speed_factor: Sequence[float] | None = None) -> dict[str, Any]:
    """The IR-SIM world of a corral scenario, as the mapping of an IR-SIM YAML file.

    Parameters
    ----------
    scenario : corral.Scenario
    poses : (N, 3) array
        Initial robot poses ``(x, y, θ)``, world frame, m and rad.
    kinematics : {"holonomic", "unicycle"}
    radius : float
        Robot disc radius, m.
    max_speed : float
        m/s: IR-SIM clips ``|v|`` (unicycle) or each of ``vx``, ``vy`` (holonomic) to it.
    max_turn_rate : float
        rad/s: IR-SIM clips ``|ω|`` of a unicycle to it (unused for holonomic robots).
    dt : float
        IR-SIM's step time, s.
    collision_mode : str
        IR-SIM's ``world.collision_mode``; ``"stop"`` (its default) halts a robot in contact.
    speed_factor : (N,) sequence of float, optional
        Per robot, a fraction in (0, 1] of the limits IR-SIM enforces (a slow robot: 0.5);
        the controller is not told.

    Returns
    -------
    dict
        ``{"world": ..., "robot": [...], "obstacle": [...]}``.
    """
    ws = scenario.workspace
    b = np.asarray(ws.boundary, dtype=float)
    lo, hi = b.min(axis=0), b.max(axis=0)
    world = {"width": float(hi[0] - lo[0]), "height": float(hi[1] - lo[1]),
             "offset": [float(lo[0]), float(lo[1])], "step_time": float(dt),
             "collision_mode": collision_mode}
    P = np.asarray(poses, dtype=float).reshape(-1, 3)
    if kinematics == "unicycle":
        vmax, vmin = [max_speed, max_turn_rate], [-max_speed, -max_turn_rate]
    elif kinematics == "holonomic":
        vmax, vmin = [max_speed, max_speed], [-max_speed, -max_speed]
    else:
        raise ValueError(f"kinematics must be 'holonomic' or 'unicycle', got {kinematics!r}")
    lam = np.ones(len(P)) if speed_factor is None else np.asarray(speed_factor, dtype=float)
    if lam.shape != (len(P),) or not np.all((lam > 0) & (lam <= 1)):
        raise ValueError(f"speed_factor must hold {len(P)} fractions in (0, 1]")
    robot = {"kinematics": {"name": IRSIM_KINEMATICS[kinematics]},
             "shape": {"name": "circle", "radius": float(radius)}, "goal": None}
    if np.all(lam == 1.0):
        robots = [{"number": int(len(P)), "distribution": {"name": "manual"}, **robot,
                   "state": P.tolist(), "vel_max": [float(v) for v in vmax],
                   "vel_min": [float(v) for v in vmin]}]
    else:  # one entry per robot, each with its own limits
        robots = [{"number": 1, **robot, "state": p.tolist(),
                   "vel_max": [float(f * v) for v in vmax],
                   "vel_min": [float(f * v) for v in vmin]} for p, f in zip(P, lam, strict=True)]
    static = {"name": "static"}
    obstacles: list[dict[str, Any]] = []
    for poly in ws.obstacle_polygons:
        for part in shapely.get_parts(poly):
            obstacles.append({"shape": {"name": "polygon",
                                        "vertices": np.asarray(part.exterior.coords)[:-1]
                                        .tolist()},
                              "kinematics": static, "state": [0.0, 0.0, 0.0]})
    ring = np.vstack([b, b[:1]])
    obstacles.append({"shape": {"name": "linestring", "vertices": ring.tolist()},
                      "kinematics": static, "state": [0.0, 0.0, 0.0]})
    return {"world": world, "robot": robots, "obstacle": obstacles}


class IrsimWorld:
    """A headless IR-SIM environment holding a corral scenario's workspace and robots.

    Parameters
    ----------
    scenario : corral.Scenario
    poses : (N, 3) array
        Initial poses, world frame (m, rad).
    kinematics : {"holonomic", "unicycle"}
    radius, max_speed, max_turn_rate, dt, collision_mode, speed_factor
        As :func:`world_config`.
    workdir : path, optional
        Folder for the generated YAML file (a temporary folder by default); the file is kept
        there as ``<scenario name>_irsim.yaml`` so the world can be opened in IR-SIM itself.
    """

    def __init__(self, scenario: Any, poses: FloatArray, *, kinematics: str, radius: float,
                 max_speed: float, max_turn_rate: float, dt: float = DEFAULT_DT,
                 collision_mode: str = "stop", speed_factor: Sequence[float] | None = None,
                 workdir: str | Path | None = None, log_level: str = "ERROR") -> None:
        irsim = import_irsim()
        self.kinematics = kinematics
        self.dt = float(dt)
        self.config = world_config(scenario, poses, kinematics=kinematics, radius=radius,
                                   max_speed=max_speed, max_turn_rate=max_turn_rate, dt=dt,
                                   collision_mode=collision_mode, speed_factor=speed_factor)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="corral_irsim_")
            workdir = self._tmp.name
        folder = Path(workdir)
        folder.mkdir(parents=True, exist_ok=True)
        self.yaml_path = folder / f"{scenario.name or 'scenario'}_irsim.yaml"
        self.yaml_path.write_text(yaml.safe_dump(self.config, sort_keys=False))
        # headless: no figure, no window, no keyboard; nothing of matplotlib is drawn
        self.env = irsim.make(str(self.yaml_path), headless=True, log_level=log_level)
        self.robots = list(self.env.robot_list)
        self.ids = [r.id for r in self.robots]
        self.names = [r.name for r in self.robots]
        self.n = len(self.robots)

    def poses(self) -> FloatArray:
        """(N, 3) measured poses ``(x, y, θ)``, world frame, m and rad (θ in [−π, π))."""
        return np.array([r.state[:3, 0] for r in self.robots], dtype=float)

    def step(self, commands: FloatArray) -> None:
        """Apply one command per robot for one step time and integrate.

        Parameters
        ----------
        commands : (N, 2) array
            ``(v, ω)`` (unicycle: m/s, rad/s) or ``(vx, vy)`` (holonomic, world frame, m/s).
        """
        U = np.asarray(commands, dtype=float).reshape(self.n, 2)
        if self.kinematics == "holonomic":
            # IR-SIM's omni model takes body-frame (forward, lateral) velocities
            th = self.poses()[:, 2]
            c, s = np.cos(th), np.sin(th)
            U = np.column_stack([c * U[:, 0] + s * U[:, 1], -s * U[:, 0] + c * U[:, 1]])
        self.env.step([u.reshape(2, 1) for u in U], action_id=self.ids)

    def collisions(self) -> list[tuple[str, str]]:
        """IR-SIM's collisions after the last step: ``(robot name, other object's name)``."""
        return [(r.name, o.name) for r in self.robots if r.collision for o in r.collision_obj]

    def close(self) -> None:
        """End the IR-SIM environment (no figure to close in headless mode)."""
        self.env.end(0)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


# --------------------------------------------------------------------------------------------
# the record and its exact check


@dataclass
class Record:
    """What a closed-loop run produced, one row per tick.

    Attributes
    ----------
    t : (K,) array
        Tick times, s (``t[k] = k dt``).
    poses : (K, N, 3) array
        Poses measured in IR-SIM at ``t[k]`` (before the command of tick k).
    rects : (K, 5) array
        The controller's rectangle ``(x, y, θ, w, h)`` when those poses were measured (the
        one the discs must be in).
    commands : (K, N, 2) array
        The runtime's commands at each tick (the last row: zeros, no command sent).
    collisions : list of (tick, robot, other)
        Every collision IR-SIM reported after a step.
    goal_time : float or None
        First tick time at which ``ctrl.done`` held; ``None`` when the goal was not reached.
    step_seconds : (K-1,) array
        Wall time of each ``ctrl.step`` call, s.
    irsim_seconds : float
        Wall time spent in IR-SIM's steps, s.
    """

    t: FloatArray
    poses: FloatArray
    rects: FloatArray
    commands: FloatArray
    collisions: list[tuple[int, str, str]]
    goal_time: float | None
    step_seconds: FloatArray
    irsim_seconds: float
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Check:
    """The exact check of a :class:`Record`.

    Attributes
    ----------
    goal_reached : bool
    goal_time : float or None, s
    irsim_collisions : int
        Collisions IR-SIM reported (robot-robot and robot-obstacle/boundary, counted per
        robot and step).
    max_escape : float, m
        Worst ``max(|ℓx| − (w/2 − r), |ℓy| − (h/2 − r))`` over robots and ticks, ℓ the centre
        in the rectangle's frame: > 0 means a disc sticks out of the rectangle by that much.
    min_spacing : float, m
        Smallest centre distance of two robots over all ticks (``inf`` for one robot).
    min_clearance : float, m
        Smallest distance from a centre to an obstacle or the boundary, minus r.
    ticks : int
    radius : float, m
    tol : float, m
        Slack of the inside and spacing tests (the scenario's ``tol.feas``).
    """

    goal_reached: bool
    goal_time: float | None
    irsim_collisions: int
    max_escape: float
    min_spacing: float
    min_clearance: float
    ticks: int
    radius: float
    tol: float

    @property
    def inside(self) -> bool:
        return self.max_escape <= self.tol

    @property
    def apart(self) -> bool:
        return self.min_spacing >= 2.0 * self.radius - self.tol

    @property
    def clear(self) -> bool:
        return self.min_clearance >= -self.tol

    @property
    def ok(self) -> bool:
        """Every guarantee: goal reached, no IR-SIM collision, every disc inside the rectangle,
        no two discs overlapping, no disc touching an obstacle or the boundary."""
        return (self.goal_reached and self.irsim_collisions == 0 and self.inside
                and self.apart and self.clear)

    def failures(self) -> list[str]:
        """One line per broken guarantee (empty when :attr:`ok`)."""
        out = []
        if not self.goal_reached:
            out.append("goal not reached")
        if self.irsim_collisions:
            out.append(f"IR-SIM reported {self.irsim_collisions} collisions")
        if not self.inside:
            out.append(f"a disc left the rectangle by {self.max_escape:.4g} m")
        if not self.apart:
            out.append(f"two discs overlap: centre distance {self.min_spacing:.4g} m "
                       f"< 2r = {2 * self.radius:.4g} m")
        if not self.clear:
            out.append(f"a disc touches an obstacle or the boundary ({self.min_clearance:.4g} m)")
        return out


def escapes(rects: FloatArray, poses: FloatArray, radius: float) -> FloatArray:
    """(K, N) how far each disc sticks out of its tick's rectangle, m (≤ 0: inside).

    A disc of radius r is inside the rectangle ``(x, y, θ, w, h)`` iff its centre, in the
    rectangle's frame, lies in ``|ℓx| ≤ w/2 − r`` and ``|ℓy| ≤ h/2 − r``: exact.
    """
    R = np.asarray(rects, dtype=float)
    P = np.asarray(poses, dtype=float)[..., :2]
    d = P - R[:, None, 0:2]
    c, s = np.cos(R[:, 2])[:, None], np.sin(R[:, 2])[:, None]
    lx = c * d[..., 0] + s * d[..., 1]
    ly = -s * d[..., 0] + c * d[..., 1]
    return np.maximum(np.abs(lx) - (R[:, None, 3] / 2 - radius),
                      np.abs(ly) - (R[:, None, 4] / 2 - radius))


def min_spacing(poses: FloatArray) -> float:
    """Smallest centre distance of two robots over all ticks, m (``inf`` for one robot)."""
    P = np.asarray(poses, dtype=float)[..., :2]
    n = P.shape[1]
    if n < 2:
        return math.inf
    i, j = np.triu_indices(n, 1)
    return float(np.min(np.linalg.norm(P[:, i] - P[:, j], axis=-1)))


def min_clearance(scenario: Any, poses: FloatArray, radius: float) -> float:
    """Smallest distance from a robot centre to an obstacle or the boundary, minus r, m.

    GEOS distances to the scenario's own polygons (not IR-SIM's copies); a centre outside the
    boundary or inside an obstacle counts as ``−r − depth``.
    """
    ws = scenario.workspace
    P = np.asarray(poses, dtype=float)[..., :2].reshape(-1, 2)
    pts = shapely.points(P)
    bnd = ws.boundary_polygon
    d = shapely.distance(pts, bnd.exterior)
    d = np.where(shapely.contains(bnd, pts) | shapely.touches(bnd, pts), d, -d)
    for poly in ws.obstacle_polygons:
        inside = shapely.intersects(poly, pts)
        do = shapely.distance(pts, poly.exterior)
        d = np.minimum(d, np.where(inside, -do, do))
    return float(np.min(d) - radius) if d.size else math.inf


def check_record(scenario: Any, rec: Record, radius: float, *, tol: Any) -> Check:
    """Check a closed-loop record with exact geometry.

    Parameters
    ----------
    scenario : corral.Scenario
    rec : Record
    radius : float
        Robot radius, m.
    tol : corral.Tolerance
        The scenario's tolerances (``tol.feas`` is the slack of the tests).
    """
    return Check(goal_reached=rec.goal_time is not None, goal_time=rec.goal_time,
                 irsim_collisions=len(rec.collisions),
                 max_escape=float(np.max(escapes(rec.rects, rec.poses, radius))),
                 min_spacing=min_spacing(rec.poses),
                 min_clearance=min_clearance(scenario, rec.poses, radius),
                 ticks=len(rec.t), radius=float(radius), tol=float(tol.feas))


# --------------------------------------------------------------------------------------------
# the closed loop


def closed_loop(ctrl: Any, world: IrsimWorld, *, max_time: float,
                settle_ticks: int = 0, pose_noise: float = 0.0, command_delay: int = 0,
                seed: int = 0,
                on_tick: Callable[[int, FloatArray, FloatArray], None] | None = None) -> Record:
    """Close the loop: IR-SIM's poses into ``ctrl.step``, its commands into IR-SIM.

    Parameters
    ----------
    ctrl : corral.runtime.GroupController
        Its ``step(poses, dt)`` returns (N, 2) commands; ``abstraction`` is its rectangle and
        ``done`` tells that the goal is reached.
    world : IrsimWorld
        Built at ``ctrl.initial_poses()``.
    max_time : float
        Give up after this simulated time, s.
    settle_ticks : int
        Ticks to keep running after ``ctrl.done`` (the robots must stay inside then too).
    pose_noise : float
        The controller measures each position with a uniform error in the disc of this
        radius (m) and each heading within ``pose_noise / r`` rad (build the controller with
        ``pose_error >= pose_noise``). The record keeps the true poses.
    command_delay : int
        Commands reach IR-SIM this many ticks late (zero commands before the first).
    seed : int
        Seed of the pose noise.
    on_tick : callable, optional
        ``on_tick(k, poses, commands)`` after each command, e.g. to inject delay or drop ticks.

    Returns
    -------
    Record
    """
    dt = world.dt
    ts: list[float] = []
    poses: list[FloatArray] = []
    rects: list[FloatArray] = []
    cmds: list[FloatArray] = []
    coll: list[tuple[int, str, str]] = []
    step_s: list[float] = []
    sim_s = 0.0
    goal_time: float | None = None
    k = 0
    after = 0
    max_ticks = int(math.ceil(max_time / dt))
    rng = np.random.default_rng(seed)
    r = float(ctrl.config.radius) if hasattr(ctrl, "config") else 1.0
    pending = [np.zeros((world.n, 2)) for _ in range(command_delay)]
    while True:
        P = world.poses()
        ts.append(k * dt)
        poses.append(P)
        rects.append(np.array(ctrl.abstraction, dtype=float))
        if goal_time is None and ctrl.done:
            goal_time = k * dt
        if (goal_time is not None and after >= settle_ticks) or k >= max_ticks:
            cmds.append(np.zeros((world.n, 2)))
            break
        if goal_time is not None:
            after += 1
        meas = P.copy()
        if pose_noise > 0:
            ang = rng.uniform(0.0, 2.0 * math.pi, world.n)
            rad = pose_noise * np.sqrt(rng.uniform(0.0, 1.0, world.n))
            meas[:, 0] += rad * np.cos(ang)
            meas[:, 1] += rad * np.sin(ang)
            meas[:, 2] += rng.uniform(-1.0, 1.0, world.n) * pose_noise / r
        t0 = time.perf_counter()
        U = np.asarray(ctrl.step(meas, dt), dtype=float)
        step_s.append(time.perf_counter() - t0)
        cmds.append(U)
        if on_tick is not None:
            on_tick(k, P, U)
        pending.append(U)
        t0 = time.perf_counter()
        world.step(pending.pop(0))
        sim_s += time.perf_counter() - t0
        coll.extend((k + 1, a, b) for a, b in world.collisions())
        k += 1
    return Record(t=np.array(ts), poses=np.array(poses), rects=np.array(rects),
                  commands=np.array(cmds), collisions=coll, goal_time=goal_time,
                  step_seconds=np.array(step_s), irsim_seconds=sim_s)


def format_table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> str:
    """A plain-text table, columns padded to their widest cell."""
    cells = [[str(h) for h in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
