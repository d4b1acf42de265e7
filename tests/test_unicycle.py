"""Differential-drive robots (issue 12, item 2): the look-ahead law, the follow-speed bound the
plan is tightened to, the closed loop on unicycles, and the ``[group]`` keys."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from corral.control import control_config
from corral.control.config import (
    CORRECTION_SHARE,
    feedforward_factor,
    follow_speed,
    max_half_diagonal,
    speed_tightening,
)
from corral.errors import ControlError, ScenarioError
from corral.robots.unicycle import (
    command_radius,
    control_points,
    integrate_unicycle,
    unicycle_commands,
)
from corral.runtime import run_closed_loop, run_outputs
from corral.scenario import scenario_from_dict
from corral.table import containing

from .test_runtime import EXAMPLES, assert_safe, controller, planned

#: Fast unicycles for the closed-loop tests (look-ahead r, U = 0.6 m/s): short runs.
FAST = {"kinematics": "unicycle", "max_speed": 1.0, "max_turn_rate": 4.0, "lookahead": 0.15}


def test_lookahead_point_is_a_holonomic_integrator():
    rng = np.random.default_rng(0)
    P = rng.uniform(-3, 3, (50, 3))
    u = rng.uniform(-1, 1, (50, 2))
    eps = 0.1
    vw = unicycle_commands(P, u, eps)
    # q̇ = M(φ)(v, ω) = u exactly
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    qdot = np.column_stack([c * vw[:, 0] - eps * s * vw[:, 1], s * vw[:, 0] + eps * c * vw[:, 1]])
    np.testing.assert_allclose(qdot, u, atol=1e-12)
    # |v| <= |u|, |ω| <= |u|/ε: the disc of radius min(v_max, ε ω_max) respects both limits
    nu = np.linalg.norm(u, axis=1)
    assert np.all(np.abs(vw[:, 0]) <= nu + 1e-15)
    assert np.all(np.abs(vw[:, 1]) <= nu / eps + 1e-12)
    assert command_radius(0.5, 2.0, 0.1) == pytest.approx(0.2)
    assert command_radius(0.5, 20.0, 0.1) == pytest.approx(0.5)
    assert command_radius(0.5, math.inf, 0.0) == 0.5


def test_integrate_unicycle_is_the_exact_arc():
    P = np.array([[1.0, 2.0, 0.3], [0.0, 0.0, -2.0], [0.5, 0.5, 1.0]])
    C = np.array([[0.4, 1.5], [0.3, 0.0], [-0.2, -3.0]])
    dt = 0.7
    fine = P.copy()
    m = 20000
    for _ in range(m):  # midpoint steps converge to the arc
        mid = fine[:, 2] + 0.5 * C[:, 1] * dt / m
        fine[:, 0] += C[:, 0] * np.cos(mid) * dt / m
        fine[:, 1] += C[:, 0] * np.sin(mid) * dt / m
        fine[:, 2] += C[:, 1] * dt / m
    np.testing.assert_allclose(integrate_unicycle(P, C, dt), fine, atol=1e-9)


def test_control_points_are_lookahead_ahead():
    P = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, math.pi / 2]])
    np.testing.assert_allclose(control_points(P, 0.2), [[1.2, 1.0], [0.0, 0.2]], atol=1e-15)
    np.testing.assert_array_equal(control_points(P, 0.0), P[:, :2])


def test_max_half_diagonal_is_the_largest_over_the_shape_rows():
    rng = np.random.default_rng(1)
    for _ in range(50):
        w0, h0 = rng.uniform(0.5, 2, 2)
        w1, h1 = w0 + rng.uniform(0.1, 3), h0 + rng.uniform(0.1, 3)
        s1 = rng.uniform(w0 + h0 + 0.05, w1 + h1 + 1.0)
        rho = max_half_diagonal((w0, w1), (h0, h1), (0.0, s1))
        W = rng.uniform(w0, w1, 4000)
        H = rng.uniform(h0, h1, 4000)
        ok = W + H <= s1
        assert np.all(0.5 * np.hypot(W[ok], H[ok]) <= rho + 1e-12)
        # and it is attained (the vertex is a shape)
        assert rho >= 0.5 * math.hypot(min(w1, s1 - h0), h0) - 1e-12


@pytest.mark.parametrize("limit", ["norm", "axis"])
def test_feedforward_factor_bounds_every_point_of_every_rectangle(limit):
    """‖ċ + θ̇ J R ℓ + R Ȧ ζ‖ <= κ s for random velocities at the speed limit and random
    points ℓ = A ζ of a rectangle of half-diagonal <= ρ_max."""
    rng = np.random.default_rng(2)
    rho, L, s = 2.0, 0.7, 0.5
    kappa = feedforward_factor(rho, L, limit)
    worst = 0.0
    for _ in range(20000):
        z = rng.normal(size=5)
        z *= s / (np.linalg.norm(z) if limit == "norm" else np.max(np.abs(z)))
        cdot, thdot, sdot = z[0:2], z[2] / L, z[3:5]
        A = rng.uniform(0, 1, 2)
        A *= rho / np.linalg.norm(A) * rng.uniform(0.5, 1.0)
        zeta = rng.uniform(-1, 1, 2)
        ell = A * zeta
        th = rng.uniform(0, 2 * math.pi)
        R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        v = cdot + thdot * (R @ np.array([-ell[1], ell[0]])) + R @ (0.5 * sdot * zeta)
        worst = max(worst, float(np.linalg.norm(v)) / s)
    assert worst <= kappa
    assert worst > 0.5 * kappa  # the bound is not vacuous


def test_follow_speed_keeps_the_correction_share():
    U, rho, L = 0.3, 1.5, 1.0
    s = follow_speed(U, rho, L, "norm")
    assert feedforward_factor(rho, L, "norm") * s == pytest.approx((1 - CORRECTION_SHARE) * U)


def _scenario(**group):
    d = tomllib.loads((EXAMPLES / "paper.toml").read_text())
    d["group"].update(group)
    return scenario_from_dict(d, source="paper.toml")


def test_control_config_tightens_the_speed_for_unicycles(caplog):
    free = control_config(_scenario())
    uni = _scenario(kinematics="unicycle", max_speed=0.5, max_turn_rate=2.0,
                    lookahead=0.0731)  # a message of its own: each is logged once
    with caplog.at_level("WARNING"):
        cfg = control_config(uni)
    assert cfg.speed < free.speed
    assert "tightened" in caplog.text
    U = uni.group.command_radius
    ab = uni.abstraction
    rho = max_half_diagonal(ab.width, ab.height, ab.w_plus_h)
    assert cfg.speed == pytest.approx(follow_speed(U, rho, cfg.theta_scale, cfg.limit))
    # fast robots: nothing to tighten
    fast = _scenario(max_speed=1000.0)
    assert speed_tightening(fast, free) is None
    assert control_config(fast).speed == free.speed


@pytest.mark.parametrize("group, key", [
    ({"kinematics": "tank"}, "group.kinematics"),
    ({"max_speed": 0.0}, "group.max_speed"),
    ({"max_speed": -1.0}, "group.max_speed"),
    ({"kinematics": "unicycle", "max_turn_rate": 0}, "group.max_turn_rate"),
    ({"max_turn_rate": 1.0}, "group.max_turn_rate"),      # holonomic robots do not turn
    ({"lookahead": 0.1}, "group.lookahead"),
    ({"kinematics": "unicycle", "lookahead": -0.1}, "group.lookahead"),
    ({"max_speed": "fast"}, "group.max_speed"),
    ({"kinematics": "unicycle", "lookahead": 1.6}, "group.lookahead"),  # no room at the start
])
def test_bad_group_keys_name_the_key(group, key):
    with pytest.raises(ScenarioError) as e:
        _scenario(**group)
    assert e.value.key == key


def test_limits_too_low_to_follow_any_plan():
    slow = _scenario(kinematics="unicycle", max_speed=1e-6, max_turn_rate=2.0)
    with pytest.raises(ScenarioError) as e:
        control_config(slow)
    assert e.value.key == "group.max_speed"
    turn = _scenario(kinematics="unicycle", max_speed=0.5, max_turn_rate=1e-6)
    with pytest.raises(ScenarioError) as e:
        control_config(turn)
    assert e.value.key == "group.max_turn_rate"


@pytest.mark.parametrize("toml, code", [
    ('[group]\nkinematics = "tank"\n', 2),
    ("[group]\nmax_speed = 0\n", 2),
    ('[group]\nkinematics = "unicycle"\nmax_speed = 1e-9\n', 2),
])
def test_cli_exit_2_naming_the_key(tmp_path, toml, code):
    text = (EXAMPLES / "paper.toml").read_text()
    head, _, tail = text.partition("[group]")
    rest = tail.split("\n[", 1)
    body = head + toml + ("\n[" + rest[1] if len(rest) > 1 else "")
    f = tmp_path / "s.toml"
    f.write_text(body)
    r = subprocess.run([sys.executable, "-m", "corral", "run", str(f), "--out",
                        str(tmp_path / "out"), "--no-figures", "--kinematics", "unicycle"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == code, r.stderr
    assert "group." in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["paper.toml", "doorway.toml"])
def test_unicycle_closed_loop_reaches_the_goal_safely(name):
    ctrl = controller(name, group=FAST)
    run = run_closed_loop(ctrl, dt=0.05, max_time=600.0, settle=1.0)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)
    cmd = run.commands
    assert np.abs(cmd[..., 0]).max() <= FAST["max_speed"] * (1 + 1e-12)
    assert np.abs(cmd[..., 1]).max() <= FAST["max_turn_rate"] * (1 + 1e-12)
    assert np.abs(cmd[..., 1]).max() > 0.01  # they did steer
    _, pol = planned(name, tuple(sorted(FAST.items())))
    assert np.linalg.norm(run.states[-1][:2] - pol.goal[:2]) < 0.1
    # as abstraction.csv has it: every sample in its cell, a transition's doubled sample in both
    r, grun = run_outputs(run, ctrl, blend=True)
    inside = containing(ctrl.policy, r.states)
    assert inside[np.arange(len(r.t)), r.cells].all()
    assert len(r.transitions) > 0 and grun.headings is not None


def test_unicycle_noise_dropped_ticks_slow_robot():
    noise = 0.01
    ctrl = controller("doorway.toml", group=FAST, pose_error=noise)
    slow = np.ones(ctrl.config.n)
    slow[1] = 0.5
    run = run_closed_loop(ctrl, dt=0.05, max_time=600.0, pose_noise=noise, speed_factor=slow,
                          drop_ticks=[40, 41, 200], seed=5)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)


def test_unicycle_command_delay_with_a_known_delay():
    ctrl = controller("doorway.toml", group=FAST, command_delay=2)
    run = run_closed_loop(ctrl, dt=0.05, max_time=600.0, command_delay=2)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)


def test_unicycle_bad_poses():
    ctrl = controller("doorway.toml", group=FAST)
    P = ctrl.initial_poses()
    P[0, 2] = math.nan  # a NaN heading is as bad as a NaN position
    with pytest.raises(ControlError):
        ctrl.step(P, 0.05)
    with pytest.raises(ControlError):
        ctrl.step(P[:, :2], 0.05)


def test_initial_poses_put_the_lookahead_point_on_its_target():
    ctrl = controller("paper.toml", group=FAST)
    P = ctrl.initial_poses()
    q = control_points(P, ctrl.config.lookahead)
    s = ctrl.abstraction
    c, sn = math.cos(s[2]), math.sin(s[2])
    d = q - s[:2]
    local = np.column_stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]])
    np.testing.assert_allclose(local, ctrl._half(s) * ctrl.config.targets, atol=1e-12)
    assert np.all(np.abs(P[:, 2] - s[2]) == 0)


def _doorway_with(tmp_path, group: dict) -> str:
    """examples/doorway.toml with keys added to its [group] table (and its map paths kept)."""
    text = (EXAMPLES / "doorway.toml").read_text()
    assert "[group]\n" in text
    extra = "".join(f"{k} = {json.dumps(v)}\n" for k, v in group.items())
    f = tmp_path / "doorway_fast.toml"
    f.write_text(text.replace("[group]\n", "[group]\n" + extra, 1))
    return str(f)


@pytest.mark.parametrize("kin", ["unicycle", "holonomic"])
def test_corral_run_closed_loop_then_check(tmp_path, kin):
    group = dict(FAST) if kin == "unicycle" else {}
    scen = _doorway_with(tmp_path, group)
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "corral", "run", scen, "--out", str(out),
                        "--no-figures", "--kinematics", kin, "--pose-noise", "0.005",
                        "--seed", "4"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "closed loop" in r.stderr
    header = (out / "robots.csv").read_text().splitlines()[0]
    assert header == ("t,robot,x,y,heading" if kin == "unicycle" else "t,robot,x,y")
    c = subprocess.run([sys.executable, "-m", "corral", "check", scen, str(out)],
                       capture_output=True, text=True, timeout=600)
    assert c.returncode == 0, c.stderr
    assert "inside at every sample" in c.stdout + c.stderr


def test_check_refuses_a_bad_heading(tmp_path):
    from corral.errors import RunFileError
    from corral.robots import read_robots_csv

    f = tmp_path / "robots.csv"
    f.write_text("t,robot,x,y,heading\n0,0,1,1,0.5\n0,1,2,2,nan\n")
    with pytest.raises(RunFileError, match="heading"):
        read_robots_csv(f)
    f.write_text("t,robot,x,y,heading\n0,0,1,1,0.5\n0,1,2,2,1.5\n")
    np.testing.assert_array_equal(read_robots_csv(f), [[0, 0, 1, 1], [0, 1, 2, 2]])


@pytest.mark.parametrize("ctl", ["voronoi", "navigation"])
def test_unicycle_coverage_and_navigation_laws(ctl):
    ctrl = controller("doorway.toml", group={**FAST, "controller": ctl})
    run = run_closed_loop(ctrl, dt=0.05, max_time=600.0, settle=1.0)
    assert run.reached_goal
    assert_safe(run, ctrl.config.tol.feas)


def test_corral_plan_says_when_it_tightened_the_speed(tmp_path):
    r = subprocess.run([sys.executable, "-m", "corral", "plan", str(EXAMPLES / "doorway.toml"),
                        "--out", str(tmp_path / "p"), "--coverage-samples", "0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "tightened" not in r.stderr  # holonomic robots without max_speed: nothing to say
    scen = _doorway_with(tmp_path, FAST)
    r = subprocess.run([sys.executable, "-m", "corral", "plan", scen, "--out",
                        str(tmp_path / "q"), "--coverage-samples", "0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "tightened to" in r.stderr and "unicycle" in r.stderr


@pytest.mark.parametrize("extra", [["--pose-noise", "0.01"], ["--command-delay", "2"],
                                   ["--kinematics", "unicycle", "--no-robots"],
                                   ["--kinematics", "tank"], ["--pose-noise", "-1"],
                                   ["--kinematics", "unicycle"]])  # the file says holonomic
def test_cli_closed_loop_options_are_checked(tmp_path, extra):
    r = subprocess.run([sys.executable, "-m", "corral", "run", str(EXAMPLES / "doorway.toml"),
                        "--out", str(tmp_path / "o"), "--no-figures", *extra],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_pose_noise_the_start_cannot_hold_is_bad_input(tmp_path):
    """A pose-error bound larger than the start rectangle allows is the user's option, not a
    bug: exit 2 naming the option (it was exit 6, internal error), nothing written."""
    r = subprocess.run([sys.executable, "-m", "corral", "run", str(EXAMPLES / "doorway.toml"),
                        "--out", str(tmp_path / "o"), "--no-figures", "--kinematics",
                        "holonomic", "--pose-noise", "1e9"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    assert "--pose-noise" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o").exists()
