"""corral.runtime.GroupController: the closed loop from measured poses (issue 12, item 3).

Every closed-loop test checks, at every tick and with exact geometry, that every true disc is
inside the true rectangle (the controller's abstraction) and that no two discs overlap."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from corral.control import build_feedback, control_config
from corral.errors import ControlError, CorralError
from corral.pipeline import plan_scenario
from corral.policy import Policy
from corral.robots.unicycle import control_points
from corral.runtime import ClosedLoopRun, GroupController, run_closed_loop, with_group
from corral.scenario import Scenario, load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@cache
def _graph(name: str):
    scen = load_scenario(EXAMPLES / name)
    pl = plan_scenario(scen)
    assert pl.plan is not None
    return scen, pl.plan


@cache
def planned(name: str, group: tuple = ()) -> tuple[Scenario, Policy]:
    """The scenario (with ``[group]`` changes) and its policy, at the speed its robots can
    follow (``control_config`` tightens it)."""
    scen, plan = _graph(name)
    scen = with_group(scen, **dict(group))
    return scen, build_feedback(plan, control_config(scen)).to_policy()


def controller(name: str, **kw) -> GroupController:
    group = tuple(sorted(kw.pop("group", {}).items()))
    scen, pol = planned(name, group)
    return GroupController.from_scenario(scen, pol, **kw)


def assert_safe(run: ClosedLoopRun, tol: float) -> None:
    """Every disc inside its rectangle and no overlap, at every tick."""
    esc = run.escape()
    assert esc.shape == run.poses.shape[:2]
    assert float(esc.max()) <= tol, f"a disc leaves the rectangle by {esc.max():.3g} m"
    dmin = run.min_distance()
    assert float(dmin.min()) >= 2 * run.radius - tol, f"discs overlap: {dmin.min():.4f} m"


@pytest.mark.parametrize("name", ["paper.toml", "doorway.toml"])
@pytest.mark.parametrize("ctl", ["formation", "voronoi", "navigation"])
def test_holonomic_closed_loop_reaches_the_goal_safely(name, ctl):
    ctrl = controller(name, group={"controller": ctl})
    run = run_closed_loop(ctrl, dt=0.05, max_time=300.0, settle=1.0)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)
    # the rectangle really moved to the goal, and the robots came along inside it
    scen, pol = planned(name)
    assert np.linalg.norm(run.states[-1][[0, 1]] - pol.goal[[0, 1]]) < 0.1
    assert np.linalg.norm(run.states[0][[0, 1]] - pol.goal[[0, 1]]) > 1.0


def test_initial_poses_are_inside_the_start_rectangle():
    ctrl = controller("paper.toml")
    P = ctrl.initial_poses()
    scen, _ = planned("paper.toml")
    assert P.shape == (scen.group.robots, 3)
    run = ClosedLoopRun(t=np.zeros(1), states=ctrl.abstraction[None], poses=P[None],
                        commands=np.zeros((0, len(P), 2)), cells=np.zeros(1, np.int64),
                        reached_goal=False, radius=scen.group.radius, unicycle=False, held=0)
    assert_safe(run, 0.0)
    np.testing.assert_array_equal(ctrl.abstraction, scen.start.as_array())


def test_pose_noise_dropped_ticks_and_a_slow_robot():
    scen, _ = planned("paper.toml")
    noise = 0.02
    ctrl = controller("paper.toml", pose_error=noise)
    slow = np.ones(scen.group.robots)
    slow[4] = 0.5
    run = run_closed_loop(ctrl, dt=0.05, max_time=400.0, pose_noise=noise, speed_factor=slow,
                          drop_ticks=[50, 300, 301, 700], seed=3)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)


def test_a_stopped_robot_holds_the_abstraction():
    """A robot that never moves: the abstraction must wait (and the disc stays inside)."""
    scen, _ = planned("doorway.toml")
    ctrl = controller("doorway.toml")
    stuck = np.ones(scen.group.robots)
    stuck[0] = 0.0
    run = run_closed_loop(ctrl, dt=0.05, max_time=20.0, speed_factor=stuck)
    assert not run.reached_goal
    assert run.held > 0
    assert_safe(run, ctrl.config.tol.feas)
    # the robot that never moved is still where it started, inside the final rectangle
    np.testing.assert_array_equal(run.poses[-1, 0], run.poses[0, 0])


def test_a_long_tick_is_not_an_escape():
    """dt ten times the nominal one: the abstraction only moves as far as every disc, grown by
    the robots' reach over that long tick, stays inside."""
    ctrl = controller("paper.toml")
    P = ctrl.initial_poses()
    for _ in range(20):
        cmd = ctrl.step(P, 0.5)
        P = P.copy()
        P[:, 0:2] += 0.5 * cmd
        run = ClosedLoopRun(t=np.zeros(1), states=ctrl.abstraction[None], poses=P[None],
                            commands=cmd[None], cells=np.zeros(1, np.int64),
                            reached_goal=False, radius=ctrl.config.radius, unicycle=False,
                            held=0)
        assert_safe(run, ctrl.config.tol.feas)
    assert ctrl.time > 0


@pytest.mark.parametrize("bad", [
    np.zeros((8, 3)),                     # wrong N
    np.zeros((9, 2)),                     # no heading column
    np.zeros(27),                         # flat
    [["a", "b", "c"]] * 9,                # not numbers
])
def test_bad_pose_shapes_are_control_errors(bad):
    ctrl = controller("paper.toml")
    with pytest.raises(ControlError):
        ctrl.step(bad, 0.05)
    assert ctrl.ticks == 0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_poses_are_control_errors(value):
    ctrl = controller("paper.toml")
    P = ctrl.initial_poses()
    P[3, 1] = value
    with pytest.raises(ControlError, match="robot 3"):
        ctrl.step(P, 0.05)
    assert isinstance(ControlError("x"), CorralError)
    s0 = ctrl.abstraction.copy()
    with pytest.raises(ControlError):
        ctrl.step(ctrl.initial_poses(), value)
    np.testing.assert_array_equal(ctrl.abstraction, s0)


@pytest.mark.parametrize("dt", [0.0, -0.05, "x"])
def test_bad_dt_is_a_control_error(dt):
    ctrl = controller("paper.toml")
    with pytest.raises(ControlError):
        ctrl.step(ctrl.initial_poses(), dt)


def test_commands_respect_the_speed_limit():
    ctrl = controller("paper.toml", group={"max_speed": 0.2})
    _, pol = planned("paper.toml", (("max_speed", 0.2),))
    _, pol_free = planned("paper.toml")
    assert pol.speed < pol_free.speed  # the plan was slowed for these robots
    run = run_closed_loop(ctrl, dt=0.05, max_time=30.0)
    speed = np.linalg.norm(run.commands, axis=-1)
    assert speed.max() <= 0.2 * (1 + 1e-12)
    assert speed.max() > 0.02  # the robots did move
    assert_safe(run, ctrl.config.tol.feas)


def test_abstraction_is_read_only_and_a_copy():
    ctrl = controller("paper.toml")
    a = ctrl.abstraction
    with pytest.raises(ValueError):
        a[0] = 1.0
    ctrl.step(ctrl.initial_poses(), 0.05)
    assert not np.array_equal(a, ctrl.abstraction)


def test_from_scenario_checks_its_arguments():
    scen, pol = planned("paper.toml")
    with pytest.raises(ControlError):
        GroupController.from_scenario(scen, pol, pose_error=-1.0)
    with pytest.raises(ControlError):
        GroupController.from_scenario(scen, pol, dt=0.0)
    with pytest.raises(ControlError):
        GroupController.from_scenario(scen, "policy.json")  # type: ignore[arg-type]
    big = dataclasses.replace(scen.group, radius=1.5)
    with pytest.raises(ControlError, match="no room"):
        GroupController.from_scenario(scen, pol, group=big)


@pytest.mark.parametrize("kin", ["holonomic", "unicycle"])
def test_swapped_robots_pass_each_other_without_overlap(kin):
    """Two neighbours start on each other's targets: they must pass each other; the spacing
    filter keeps their discs apart (without it they run into each other)."""
    ctrl = controller("paper.toml", group={"kinematics": kin})
    P = ctrl.initial_poses()
    P[[0, 1]] = P[[1, 0]]
    run = run_closed_loop(ctrl, dt=0.05, max_time=40.0, initial=P)
    assert_safe(run, ctrl.config.tol.feas)
    assert ctrl.scaled > 0

    def off_target(k: int) -> np.ndarray:  # the controlled points' distances from targets
        s = run.states[k]
        q = control_points(run.poses[k], ctrl.config.lookahead)
        targets = ctrl._half(s) * ctrl.config.targets
        c, sn = np.cos(s[2]), np.sin(s[2])
        d = q - s[0:2]
        local = np.column_stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]])
        return np.linalg.norm(local - targets, axis=1)[:2]

    assert np.all(off_target(0) > 1.0)
    assert np.all(off_target(-1) < 0.5 * off_target(0))  # they got past each other


def test_near_pairs_grid_equals_all_pairs(monkeypatch):
    import corral.runtime as rt

    rng = np.random.default_rng(0)
    for n in (2, 70, 400):
        p = rng.uniform(0, 4, (n, 2))
        monkeypatch.setattr(rt, "DENSE_PAIRS", 10**9)
        a = rt._near_pairs(p, 0.3)
        monkeypatch.setattr(rt, "DENSE_PAIRS", 0)
        b = rt._near_pairs(p, 0.3)
        key = lambda r: sorted(zip(r[0].tolist(), r[1].tolist(), strict=True))  # noqa: E731
        assert key(a) == key(b)
        D = np.linalg.norm(p[:, None] - p[None], axis=-1)
        assert len(a[0]) == int(((D < 0.3) & ~np.eye(n, dtype=bool)).sum())


def test_a_robot_outside_is_steered_back_while_the_abstraction_waits():
    """Robot 0 starts with its disc 5 cm outside the start rectangle: the abstraction holds,
    the robot's escape never grows and reaches 0, then the abstraction moves on."""
    ctrl = controller("paper.toml")
    P = ctrl.initial_poses()
    s = ctrl.abstraction
    c, sn = math.cos(s[2]), math.sin(s[2])
    # put robot 0 on the rectangle's +x wall, 5 cm beyond it
    ell = np.array([s[3] / 2.0 - ctrl.config.radius + 0.05, 0.0])
    P[0, 0:2] = s[0:2] + np.array([c * ell[0] - sn * ell[1], sn * ell[0] + c * ell[1]])
    run = run_closed_loop(ctrl, dt=0.05, max_time=10.0, initial=P)
    esc = run.escape()[:, 0]
    assert esc[0] == pytest.approx(0.05)
    assert np.all(np.diff(esc) <= 0.0)  # never farther out
    back = int(np.argmax(esc == 0.0))
    assert back > 0 and np.all(esc[back:] == 0.0)
    # the rectangle did not move until the robot was back in
    np.testing.assert_array_equal(run.states[back - 1], run.states[0])
    assert np.linalg.norm(run.states[-1][:2] - run.states[0][:2]) > 0.05
    others = run.escape()[:, 1:]
    assert float(others.max()) <= ctrl.config.tol.feas


@pytest.mark.parametrize("kin", ["holonomic", "unicycle"])
def test_dropped_ticks_without_a_watchdog_need_command_hold(kin):
    """Robots that keep applying a stale command through a dropped tick: safe with
    ``command_hold=2`` (the margins cover two ticks)."""
    group = {"kinematics": kin, "max_speed": 1.0}
    if kin == "unicycle":
        group.update(max_turn_rate=4.0, lookahead=0.15)
    ctrl = controller("doorway.toml", group=group, command_hold=2)
    drops = list(range(10, 400, 7))
    run = run_closed_loop(ctrl, dt=0.05, max_time=600.0, drop_ticks=drops, stale_on_drop=True)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)
    with pytest.raises(ControlError):
        controller("doorway.toml", command_hold=0)


@pytest.mark.parametrize("hold", [1, 2])
def test_command_hold_covers_a_stale_command(hold):
    """A fast robot 0.5 m inside its target near the +x wall, with a high gain: applied for
    two ticks, its command overshoots the target and the wall unless the controller was told
    ``command_hold=2`` (then the wall filter limits it to its room over two ticks)."""
    ctrl = controller("doorway.toml", group={"max_speed": 10.0}, gain=20.0, command_hold=hold)
    P = ctrl.initial_poses()
    s = ctrl.abstraction
    i = int(np.argmax(ctrl.config.targets[:, 0]))
    c, sn = math.cos(s[2]), math.sin(s[2])
    back = np.array([c, sn]) * 0.5
    P[i, 0:2] -= back
    dt = 0.05
    cmd = ctrl.step(P, dt)
    moved = P.copy()
    moved[:, 0:2] += 2 * dt * cmd  # the command applied through a dropped tick
    run = ClosedLoopRun(t=np.zeros(1), states=ctrl.abstraction[None], poses=moved[None],
                        commands=cmd[None], cells=np.zeros(1, np.int64), reached_goal=False,
                        radius=ctrl.config.radius, unicycle=False, held=0)
    esc = float(run.escape()[0, i])
    if hold == 1:
        assert esc > 0.0  # why command_hold exists: one tick's margin is not two
    else:
        assert esc <= ctrl.config.tol.feas


@pytest.mark.parametrize("name, ctl, delay", [("paper_voronoi.toml", "voronoi", 1),
                                              ("doorway.toml", "voronoi", 3),
                                              ("doorway.toml", "formation", 2)])
def test_command_delay_known_to_the_controller(name, ctl, delay):
    """Commands reach the robots ``delay`` ticks late: the wall filter counts the commands in
    flight and the walls' motion meanwhile, the spacing filter the commands in flight."""
    ctrl = controller(name, group={"controller": ctl}, command_delay=delay)
    run = run_closed_loop(ctrl, dt=0.05, max_time=300.0, command_delay=delay)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)


#: Not NumPy-only: what neither ``import corral.runtime`` nor a tick may load.
HEAVY = ("scipy", "shapely", "numba", "matplotlib")


def _python(code: str, *args: str) -> str:
    res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def test_importing_the_runtime_is_numpy_only():
    """As ``corral.policy``: a fresh interpreter importing ``corral.runtime`` loads none of
    SciPy, shapely, numba, matplotlib (nor HiGHS)."""
    out = _python("import sys, corral.runtime\n"
                  "print(sorted(m for m in sys.modules if m.split('.')[0] in "
                  f"{HEAVY + ('highspy',)!r}))")
    assert out == "[]"


#: In a subprocess: build the controller of examples/paper.toml with ``[group]`` changes (this
#: plans, so SciPy and shapely are loaded), then take them out of ``sys.modules`` and refuse
#: their import (a tick importing them, even lazily inside a function, raises), and run 20
#: closed-loop ticks; print the modules the ticks loaded, or the refused import.
_TICKS = """
import importlib.abc, json, sys
import numpy as np
from corral.control import build_feedback, control_config
from corral.pipeline import plan_scenario
from corral.robots.unicycle import integrate_unicycle
from corral.runtime import GroupController, with_group
from corral.scenario import load_scenario

heavy, path, changes = json.loads(sys.argv[1]), sys.argv[2], json.loads(sys.argv[3])
scen = with_group(load_scenario(path), **changes)
plan = plan_scenario(scen).plan
ctrl = GroupController.from_scenario(scen, build_feedback(plan, control_config(scen)).to_policy())
for m in [m for m in sys.modules if m.split(".")[0] in heavy]:
    del sys.modules[m]


class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in heavy:
            raise ImportError(f"a tick imported {name}")
        return None


sys.meta_path.insert(0, Refuse())
before = set(sys.modules)
dt = 0.05
try:
    poses = ctrl.initial_poses()
    for _ in range(20):
        cmd = ctrl.step(poses, dt)
        if ctrl.config.unicycle:
            poses = integrate_unicycle(poses, cmd, dt)
        else:
            poses = poses.copy()
            poses[:, 0:2] += dt * cmd
        ctrl.abstraction, ctrl.done
except ImportError as exc:
    print(json.dumps({"refused": str(exc)}))
else:
    print(json.dumps({"new": sorted(set(sys.modules) - before), "ticks": ctrl.ticks}))
"""


def _ticks(changes: dict) -> dict:
    import json

    return json.loads(_python(_TICKS, json.dumps(HEAVY), str(EXAMPLES / "paper.toml"),
                              json.dumps(changes)))


@pytest.mark.parametrize("kin", ["holonomic", "unicycle"])
@pytest.mark.parametrize("ctl", ["formation", "navigation"])
def test_a_closed_loop_of_steps_imports_nothing_heavy(ctl, kin):
    """After construction, ``step`` (with ``abstraction``, ``done``) under the formation and
    navigation laws imports nothing: no module outside NumPy, the standard library and corral
    is loaded by 20 ticks, and SciPy, shapely, numba, matplotlib are never asked for."""
    out = _ticks({"controller": ctl, "kinematics": kin})
    assert "refused" not in out, out
    assert out["ticks"] == 20
    bad = [m for m in out["new"] if m.split(".")[0] not in ("numpy", "corral")
           and m.split(".")[0] not in sys.stdlib_module_names]
    assert not bad, bad


def test_the_voronoi_law_imports_qhull_on_its_first_step():
    """The documented exception: the voronoi law needs Qhull (SciPy), imported when it runs;
    the refusal of the test above really catches an import inside a tick."""
    out = _ticks({"controller": "voronoi"})
    assert out.get("refused", "").startswith("a tick imported scipy"), out
