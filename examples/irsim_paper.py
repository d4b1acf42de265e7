"""corral's closed-loop runtime driving robots simulated by IR-SIM, at 20 Hz (issue 12 item 4).

Usage::

    python examples/irsim_paper.py                       # the three cases below
    python examples/irsim_paper.py --scenario examples/doorway.toml --kinematics unicycle
    python examples/irsim_paper.py --case paper-unicycle --yaml-dir out/irsim

Cases (no ``--scenario``/``--case``: all three):

- ``paper-unicycle``: examples/paper_unicycle.toml, the paper example with 9 differential-drive
  robots;
- ``doorway-holonomic``: examples/doorway.toml, 4 holonomic robots;
- ``doorway-unicycle``: examples/doorway_unicycle.toml, the same with differential drive.

For each: plan, build the feedback plan and its policy, start
``corral.runtime.GroupController.from_scenario(scenario, policy)``, put its
``initial_poses()`` into a headless IR-SIM world (examples/irsim_bridge.py: the scenario's
obstacles and boundary, disc robots with ``diff`` or ``omni`` kinematics and the group's speed
limits), then every 0.05 s hand IR-SIM's measured poses to ``ctrl.step`` and its commands to
IR-SIM. The record is checked with exact geometry: goal reached, no collision reported by
IR-SIM, every disc inside the controller's rectangle at every tick, no two discs closer than
2r, no disc within r of an obstacle or the boundary. Prints a table; exit status 1 when any
guarantee fails in any case (2: bad arguments or scenario).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import irsim_bridge as ib  # noqa: E402

import corral  # noqa: E402
from corral.control import build_feedback, control_config  # noqa: E402
from corral.errors import CorralError  # noqa: E402

#: The issue's cases: name → (scenario file, kinematics it declares).
CASES: dict[str, tuple[str, str]] = {
    "paper-unicycle": ("paper_unicycle.toml", "unicycle"),
    "doorway-holonomic": ("doorway.toml", "holonomic"),
    "doorway-unicycle": ("doorway_unicycle.toml", "unicycle"),
}

#: Seconds of simulated time allowed beyond the feedback plan's proved route time bound.
EXTRA_TIME = 60.0


@dataclass
class Outcome:
    """One case: what ran and how it checked."""

    name: str
    scenario: Any
    kinematics: str
    record: ib.Record
    check: ib.Check
    time_bound: float
    irsim_speed: float
    irsim_turn_rate: float


def with_kinematics(scenario: Any, kinematics: str | None) -> Any:
    """The scenario, its ``[group] kinematics`` replaced when ``kinematics`` is given."""
    if kinematics is None or kinematics == scenario.group.kinematics:
        return scenario
    return scenario.with_(group=dataclasses.replace(scenario.group, kinematics=kinematics))


def run_case(name: str, scenario: Any, *, dt: float = ib.DEFAULT_DT,
             max_time: float | None = None, settle: float = 1.0,
             pose_noise: float = 0.0, command_delay: int = 0, slow: float = 1.0,
             seed: int = 0, yaml_dir: str | Path | None = None) -> Outcome:
    """Plan ``scenario``, close the loop with IR-SIM and check the record.

    Parameters
    ----------
    name : str
        Label of the case in the table.
    scenario : corral.Scenario
    dt : float
        Control period and IR-SIM step time, s.
    max_time : float, optional
        Simulated time limit, s (default: the route's proved time bound plus
        :data:`EXTRA_TIME`).
    settle : float
        Seconds to keep the loop running after the goal is reached.
    pose_noise : float
        Error of the measured positions, m (uniform in a disc; the controller is told the
        bound as its ``pose_error``).
    command_delay : int
        Ticks by which the commands reach IR-SIM late (the controller is told).
    slow : float
        Robot 0 is this fraction (0, 1] as fast as the others in IR-SIM (the controller is
        not told).
    seed : int
        Seed of the pose noise.
    yaml_dir : path, optional
        Keep the generated IR-SIM world file here.
    """
    from corral.runtime import GroupController

    result = corral.plan(scenario, workers=1, explain=False, raise_on_no_path=True)
    planned = result.planned
    fp = build_feedback(planned.plan, control_config(scenario))
    ctrl = GroupController.from_scenario(scenario, fp.to_policy(), dt=dt,
                                         pose_error=pose_noise, command_delay=command_delay)
    bound = fp.route_time_bound(planned.plan.start_cell)
    limit = max_time if max_time is not None else bound + EXTRA_TIME
    g = scenario.group
    # IR-SIM enforces the limits the controller assumes: the group's, or for a holonomic group
    # without max_speed the speed the controller derives from the plan (docs/irsim.md)
    speed = float(ctrl.config.max_speed)
    turn = float(ctrl.config.max_turn_rate) if g.unicycle else 0.0
    world = ib.IrsimWorld(scenario, ctrl.initial_poses(), kinematics=g.kinematics,
                          radius=g.radius, max_speed=speed, max_turn_rate=turn, dt=dt,
                          speed_factor=[slow] + [1.0] * (g.robots - 1), workdir=yaml_dir)
    try:
        rec = ib.closed_loop(ctrl, world, max_time=limit,
                             settle_ticks=int(round(settle / dt)), pose_noise=pose_noise,
                             command_delay=command_delay, seed=seed)
    finally:
        world.close()
    chk = ib.check_record(scenario, rec, g.radius, tol=scenario.tol)
    return Outcome(name, scenario, g.kinematics, rec, chk, bound, speed, turn)


def table(outcomes: list[Outcome]) -> str:
    rows = []
    for o in outcomes:
        c, r = o.check, o.record
        step_ms = 1e3 * r.step_seconds
        rows.append([
            o.name, o.kinematics, o.scenario.group.robots,
            "-" if c.goal_time is None else f"{c.goal_time:.2f}",
            f"{o.time_bound:.1f}", c.ticks, c.irsim_collisions,
            f"{c.min_spacing / (2 * c.radius):.3f}", f"{c.max_escape:+.4f}",
            f"{c.min_clearance:.3f}",
            f"{np.mean(step_ms):.3f}/{np.max(step_ms):.2f}" if step_ms.size else "-",
            f"{1e3 * r.irsim_seconds / max(len(step_ms), 1):.3f}",
            "ok" if c.ok else "FAIL",
        ])
    head = ["case", "kinematics", "N", "goal s", "bound s", "ticks", "IR-SIM coll.",
            "min dist/2r", "max escape m", "min clear m", "step() ms mean/max",
            "IR-SIM ms", "result"]
    return ib.format_table(rows, head)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", choices=sorted(CASES), action="append",
                    help="one of the issue's cases (repeatable; default: all three)")
    ap.add_argument("--scenario", type=Path, help="any scenario file instead of the cases")
    ap.add_argument("--kinematics", choices=("holonomic", "unicycle"),
                    help="override [group] kinematics of --scenario")
    ap.add_argument("--dt", type=float, default=ib.DEFAULT_DT,
                    help="control period = IR-SIM step time, s (default 0.05: 20 Hz)")
    ap.add_argument("--max-time", type=float, help="simulated time limit, s")
    ap.add_argument("--settle", type=float, default=1.0,
                    help="seconds to keep running after the goal (default 1)")
    ap.add_argument("--pose-noise", type=float, default=0.0,
                    help="error of the measured positions, m (default 0)")
    ap.add_argument("--command-delay", type=int, default=0,
                    help="ticks by which commands reach IR-SIM late (default 0)")
    ap.add_argument("--slow", type=float, default=1.0,
                    help="robot 0 this fraction as fast in IR-SIM, unknown to corral (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the pose noise")
    ap.add_argument("--yaml-dir", type=Path, help="keep the generated IR-SIM world files here")
    args = ap.parse_args(argv)
    if not (args.dt > 0 and math.isfinite(args.dt)):
        ap.error("--dt must be a positive number")
    if not (args.pose_noise >= 0 and math.isfinite(args.pose_noise)):
        ap.error("--pose-noise must be a number >= 0")
    if args.command_delay < 0:
        ap.error("--command-delay must be >= 0")
    if not 0 < args.slow <= 1:
        ap.error("--slow must be in (0, 1]")
    if args.kinematics and not args.scenario:
        ap.error("--kinematics needs --scenario (the cases fix their kinematics)")
    try:
        if args.scenario is not None:
            sc = with_kinematics(corral.load_scenario(args.scenario), args.kinematics)
            jobs = [(f"{sc.name}-{sc.group.kinematics}", sc)]
        else:
            jobs = [(n, corral.load_scenario(HERE / CASES[n][0]))
                    for n in (args.case or list(CASES))]
        outcomes = [run_case(n, sc, dt=args.dt, max_time=args.max_time, settle=args.settle,
                             pose_noise=args.pose_noise, command_delay=args.command_delay,
                             slow=args.slow, seed=args.seed, yaml_dir=args.yaml_dir)
                    for n, sc in jobs]
    except CorralError as e:
        sys.stderr.write(f"irsim_paper: {e}\n")
        return 2
    sys.stdout.write(f"IR-SIM {ib.irsim_version()}, dt = {args.dt:g} s\n")
    sys.stdout.write(table(outcomes) + "\n")
    bad = [(o.name, f) for o in outcomes for f in o.check.failures()]
    for n, f in bad:
        sys.stdout.write(f"FAIL {n}: {f}\n")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
