"""IR-SIM, a third-party simulator, closing the loop with corral's runtime (issue 12 item 4).

The bridge (examples/irsim_bridge.py) builds the IR-SIM world from a scenario and checks a
closed-loop record with exact geometry; examples/irsim_paper.py runs the issue's cases. IR-SIM
is the optional ``irsim`` extra (also in the ``test`` extra): skipped locally when it is
missing, a failure under ``CI=true``.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corral import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

# find_spec, not importorskip: importing irsim switches matplotlib's backend (the bridge's
# import_irsim puts it back)
if importlib.util.find_spec("irsim") is None:
    if os.environ.get("CI") == "true":
        # CI installs the test extra, which has ir-sim: a missing IR-SIM is a failure there
        raise ImportError("CI=true but ir-sim is not installed (pip install -e '.[test]')")
    pytest.skip("ir-sim is not installed (pip install -e '.[irsim]')", allow_module_level=True)

sys.path.insert(0, str(EXAMPLES))
import irsim_bridge as ib  # noqa: E402

R = 0.15


@pytest.fixture(scope="module")
def paper():
    return load_scenario(EXAMPLES / "paper.toml")


@pytest.fixture(scope="module")
def doorway():
    return load_scenario(EXAMPLES / "doorway.toml")


def make_world(scenario, poses, kinematics, **kw):
    kw = {"radius": R, "max_speed": 0.5, "max_turn_rate": 1.5, **kw}
    return ib.IrsimWorld(scenario, np.asarray(poses, dtype=float), kinematics=kinematics, **kw)


# --------------------------------------------------------------------------------------------
# the world


def test_corral_never_imports_irsim():
    """IR-SIM is example code's business: no corral module names it, none loads it."""
    src = ROOT / "src" / "corral"
    named = [str(f.relative_to(src)) for f in src.rglob("*.py") if "irsim" in f.read_text()]
    assert named == []
    code = ("import sys, corral, corral.runtime, corral.jobs, corral.cli, corral.verify; "
            "print('irsim' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


def test_importing_irsim_leaves_matplotlibs_backend_alone():
    code = ("import sys, matplotlib; matplotlib.use('svg'); sys.path.insert(0, sys.argv[1]); "
            "import irsim_bridge as ib; ib.import_irsim(); print(matplotlib.get_backend())")
    res = subprocess.run([sys.executable, "-c", code, str(EXAMPLES)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "svg"  # and none of IR-SIM's backend messages on stdout


def test_world_config_has_the_scenarios_geometry(paper):
    P = np.array([[2.0, 2.0, 0.0], [3.0, 2.0, 0.5]])
    cfg = ib.world_config(paper, P, kinematics="unicycle", radius=R, max_speed=0.4,
                          max_turn_rate=1.2, dt=0.05)
    assert cfg["world"]["step_time"] == 0.05
    assert cfg["world"]["width"] == 16 and cfg["world"]["height"] == 9
    polys = [o for o in cfg["obstacle"] if o["shape"]["name"] == "polygon"]
    lines = [o for o in cfg["obstacle"] if o["shape"]["name"] == "linestring"]
    assert len(polys) == len(paper.workspace.obstacles) and len(lines) == 1
    for o, given in zip(polys, paper.workspace.obstacles, strict=True):
        assert np.allclose(o["shape"]["vertices"], given)
    (rob,) = cfg["robot"]
    assert rob["number"] == 2 and rob["kinematics"] == {"name": "diff"}
    assert rob["shape"] == {"name": "circle", "radius": R}
    assert rob["vel_max"] == [0.4, 1.2] and rob["vel_min"] == [-0.4, -1.2]
    assert np.allclose(rob["state"], P)
    omni = ib.world_config(paper, P, kinematics="holonomic", radius=R, max_speed=0.4,
                           max_turn_rate=1.2, dt=0.05)["robot"][0]
    assert omni["kinematics"] == {"name": "omni"} and omni["vel_max"] == [0.4, 0.4]
    with pytest.raises(ValueError, match="kinematics"):
        ib.world_config(paper, P, kinematics="ackermann", radius=R, max_speed=0.4,
                        max_turn_rate=1.2, dt=0.05)


def test_holonomic_commands_are_world_frame(paper):
    """IR-SIM's omni model takes body-frame velocities; the bridge rotates world commands."""
    w = make_world(paper, [[2.0, 2.0, 0.7], [4.0, 2.0, -2.0]], "holonomic")
    try:
        for _ in range(20):
            w.step(np.array([[0.3, 0.1], [-0.2, 0.25]]))
        P = w.poses()
    finally:
        w.close()
    assert np.allclose(P[:, :2], [[2.3, 2.1], [3.8, 2.25]], atol=1e-9)
    assert np.allclose(P[:, 2], [0.7, -2.0])


def test_unicycle_integrates_v_omega(paper):
    w = make_world(paper, [[2.0, 2.0, 0.0]], "unicycle")
    try:
        for _ in range(20):
            w.step(np.array([[0.2, 0.5]]))
        x, y, th = w.poses()[0]
    finally:
        w.close()
    assert th == pytest.approx(0.5, abs=1e-9)  # 1 s at 0.5 rad/s
    # Euler steps of IR-SIM: x += v cos θ dt with θ before the step
    ths = 0.5 * 0.05 * np.arange(20)
    assert x == pytest.approx(2.0 + 0.2 * 0.05 * np.cos(ths).sum(), abs=1e-12)
    assert y == pytest.approx(2.0 + 0.2 * 0.05 * np.sin(ths).sum(), abs=1e-12)


def test_irsim_clips_to_the_speed_limits(paper):
    w = make_world(paper, [[2.0, 2.0, 0.0]], "unicycle", max_speed=0.3, max_turn_rate=0.4)
    try:
        w.step(np.array([[5.0, 9.0]]))
        x, _, th = w.poses()[0]
    finally:
        w.close()
    assert x == pytest.approx(2.0 + 0.3 * 0.05) and th == pytest.approx(0.4 * 0.05)


def test_irsim_reports_robot_robot_collisions(paper):
    w = make_world(paper, [[2.0, 2.0, 0.0], [2.5, 2.0, np.pi]], "unicycle")
    hits = []
    try:
        for k in range(20):
            w.step(np.array([[0.4, 0.0], [0.4, 0.0]]))
            hits.extend((k, *c) for c in w.collisions())
    finally:
        w.close()
    assert hits, "two discs driven head on must collide"
    names = {(a, b) for _, a, b in hits}
    assert names == {("robot_0", "robot_1"), ("robot_1", "robot_0")}
    # centre distance 0.5 - 2 * 0.4 * 0.05 k: they touch (0.3) after 5 steps
    assert min(k for k, *_ in hits) in (4, 5)


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_irsim_reports_boundary_and_obstacle_collisions(doorway, kinematics):
    # robot 0 heads for the wall at x = 5.85, robot 1 for the boundary at y = 0
    th = [0.0, -np.pi / 2] if kinematics == "unicycle" else [0.0, 0.0]
    w = make_world(doorway, [[5.5, 1.0, th[0]], [2.0, 0.35, th[1]]], kinematics)
    U = np.array([[0.4, 0.0], [0.4, 0.0]]) if kinematics == "unicycle" else \
        np.array([[0.4, 0.0], [0.0, -0.4]])
    seen = set()
    try:
        for _ in range(30):
            w.step(U)
            seen.update(w.collisions())
        P = w.poses()
    finally:
        w.close()
    assert ("robot_0", "obstacle_2") in seen  # the lower wall piece
    assert ("robot_1", "obstacle_4") in seen  # the boundary line string
    # collision_mode "stop": a robot in contact halts, short of going through
    assert P[0, 0] < 5.85 and P[1, 1] > 0.0


# --------------------------------------------------------------------------------------------
# the exact check (fails on broken records)


def record(poses, rects, *, goal_time=1.0, collisions=()):
    P = np.asarray(poses, dtype=float)
    K = len(P)
    return ib.Record(t=np.arange(K) * 0.05, poses=P, rects=np.asarray(rects, dtype=float),
                     commands=np.zeros((K, P.shape[1], 2)), collisions=list(collisions),
                     goal_time=goal_time, step_seconds=np.zeros(max(K - 1, 0)),
                     irsim_seconds=0.0)


def test_check_record_accepts_a_good_record(paper):
    rect = [2.5, 2.5, 0.4, 3.3, 3.8]
    P = [[[2.0, 2.5, 0.0], [3.0, 2.5, 0.0]]] * 3
    c = ib.check_record(paper, record(P, [rect] * 3), R, tol=paper.tol)
    assert c.ok and c.failures() == []
    assert c.min_spacing == pytest.approx(1.0)
    assert c.max_escape < 0


def test_check_record_catches_each_broken_guarantee(paper, doorway):
    tol = paper.tol
    rect = np.array([2.5, 2.5, np.pi / 6, 2.0, 1.2])
    # a centre exactly on the inner box of a rotated rectangle is inside; 1 mm more is not
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    edge = rect[:2] + (1.0 - R) * np.array([c, s])
    out = rect[:2] + (1.0 - R + 1e-3) * np.array([c, s])
    ok = ib.check_record(paper, record([[[*edge, 0.0]]], [rect]), R, tol=tol)
    assert ok.inside and ok.max_escape == pytest.approx(0.0, abs=1e-12)
    bad = ib.check_record(paper, record([[[*out, 0.0]]], [rect]), R, tol=tol)
    assert not bad.inside and not bad.ok and bad.max_escape == pytest.approx(1e-3)
    assert any("left the rectangle" in f for f in bad.failures())
    # two discs 1 mm closer than 2r at one tick
    P = [[[2.0, 2.5, 0], [2.5, 2.5, 0]], [[2.2, 2.5, 0], [2.2 + 2 * R - 1e-3, 2.5, 0]]]
    c2 = ib.check_record(paper, record(P, [[2.5, 2.5, 0, 3.3, 3.8]] * 2), R, tol=tol)
    assert c2.inside and not c2.apart and not c2.ok
    assert c2.min_spacing == pytest.approx(2 * R - 1e-3)
    # a disc reaching 1 mm into the doorway's wall (x >= 5.85), rectangle ignored
    c3 = ib.check_record(doorway, record([[[5.85 - R + 1e-3, 1.0, 0]]], [[5, 1, 0, 4, 4]]),
                         R, tol=doorway.tol)
    assert not c3.clear and c3.min_clearance == pytest.approx(-1e-3)
    # ... and one outside the boundary
    c3b = ib.check_record(doorway, record([[[2.0, -0.1, 0]]], [[2, 0, 0, 4, 4]]), R,
                          tol=doorway.tol)
    assert c3b.min_clearance == pytest.approx(-0.1 - R)
    # IR-SIM's word and the goal count too
    c4 = ib.check_record(paper, record([[[2.0, 2.5, 0]]], [[2.5, 2.5, 0, 3.3, 3.8]],
                                       collisions=[(3, "robot_0", "robot_1")]), R, tol=tol)
    assert c4.inside and not c4.ok and c4.irsim_collisions == 1
    c5 = ib.check_record(paper, record([[[2.0, 2.5, 0]]], [[2.5, 2.5, 0, 3.3, 3.8]],
                                       goal_time=None), R, tol=tol)
    assert not c5.ok and c5.failures() == ["goal not reached"]


# --------------------------------------------------------------------------------------------
# the example: corral's runtime closing the loop with IR-SIM at 20 Hz

import irsim_paper  # noqa: E402


def assert_every_tick_safe(out: irsim_paper.Outcome) -> None:
    c, rec = out.check, out.record
    assert c.irsim_collisions == 0, rec.collisions[:5]
    assert c.inside, f"a disc leaves the rectangle by {c.max_escape:.3g} m"
    assert c.apart, f"discs overlap: {c.min_spacing:.4f} m"
    assert c.clear
    # the record is the run's: one pose row per tick, the rectangle moved, the robots with it
    assert rec.poses.shape == (c.ticks, out.scenario.group.robots, 3)
    assert np.linalg.norm(rec.rects[-1, :2] - rec.rects[0, :2]) > 0.1
    assert np.all(np.abs(rec.t[1:] - rec.t[:-1] - 0.05) < 1e-12)


def test_example_script_doorway_holonomic():
    """The script itself, as a user runs it: table, exit status 0."""
    res = subprocess.run([sys.executable, str(EXAMPLES / "irsim_paper.py"),
                          "--case", "doorway-holonomic"], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    (row,) = [ln for ln in res.stdout.splitlines() if ln.startswith("doorway-holonomic")]
    cells = row.split()
    assert cells[1] == "holonomic" and cells[2] == "4" and cells[-1] == "ok"
    assert cells[6] == "0"  # IR-SIM collisions
    assert float(cells[7]) >= 1.0  # min distance / 2r
    assert float(cells[8]) <= 0.0  # max escape
    assert "FAIL" not in res.stdout


def test_example_exits_1_when_a_guarantee_fails(capsys):
    # 2 s are not enough to reach the goal: the script says so and fails
    code = irsim_paper.main(["--case", "doorway-holonomic", "--max-time", "2"])
    out = capsys.readouterr().out
    assert code == 1
    assert "FAIL doorway-holonomic: goal not reached" in out
    assert irsim_paper.main(["--scenario", str(EXAMPLES / "no_such.toml")]) == 2


def test_example_doorway_unicycle_reaches_the_goal():
    sc = load_scenario(EXAMPLES / "doorway_unicycle.toml")
    out = irsim_paper.run_case("doorway-unicycle", sc)
    assert out.kinematics == "unicycle" and out.check.goal_reached
    assert_every_tick_safe(out)
    assert out.check.ok
    # differential drive: the headings turned (they start along the rectangle's x axis)
    assert np.ptp(out.record.poses[:, :, 2]) > 0.1


def test_example_doorway_holonomic_with_noise_delay_and_a_slow_robot():
    """IR-SIM holds robot 0 to a tenth of the speed corral assumes; the positions are measured
    within 2 cm and the commands arrive a tick late: the abstraction waits, nothing breaks."""
    sc = load_scenario(EXAMPLES / "doorway.toml")
    base = irsim_paper.run_case("doorway-holonomic", sc)
    out = irsim_paper.run_case("doorway-holonomic", sc, pose_noise=0.02, command_delay=1,
                               slow=0.1, seed=3)
    assert out.check.ok, out.check.failures()
    assert_every_tick_safe(out)
    assert base.check.ok and out.check.goal_time > base.check.goal_time


def test_example_paper_unicycle_first_30_s():
    """The paper example with 9 differential-drive robots: the first 30 s (600 ticks) in the
    default suite, every tick checked; the whole run to the goal is the slow test below."""
    sc = load_scenario(EXAMPLES / "paper_unicycle.toml")
    out = irsim_paper.run_case("paper-unicycle", sc, max_time=30.0)
    assert sc.group.robots == 9 and out.kinematics == "unicycle"
    assert out.check.ticks == 601
    assert_every_tick_safe(out)


@pytest.mark.slow
def test_example_paper_unicycle_reaches_the_goal():
    out = irsim_paper.run_case("paper-unicycle",
                               load_scenario(EXAMPLES / "paper_unicycle.toml"))
    assert out.check.ok, out.check.failures()
    assert_every_tick_safe(out)
