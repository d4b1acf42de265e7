"""The whole job in one call: :func:`plan` (``corral plan``) and :func:`run` (``corral run``).

``corral.plan(scenario)`` builds the C-space and the graph and plans; ``corral.run(scenario)``
also builds the feedback plan, simulates the abstraction (and its robots), and checks the
trajectory with exact geometry. Both take a :class:`~corral.scenario.Scenario`, the path of a
scenario TOML file, or a mapping (the TOML as a dict, :func:`~corral.scenario.scenario_from_dict`),
and return typed, frozen results holding the same ``plan.json`` and ``summary.json`` contents
the CLI writes (docs/outputs.md). Nothing is written and nothing is printed here: the CLI
(``corral.cli.cmd_plan``, ``cmd_run``) parses its arguments, calls these, writes the files into
its atomic output folder (with the manifest ``corral check`` needs) and prints.

Layer: above :mod:`corral.pipeline`, :mod:`corral.control`, :mod:`corral.sim`,
:mod:`corral.robots` and :mod:`corral.verify`, below :mod:`corral.cli`; no lower layer imports
it and it imports no matplotlib.

Example
-------
>>> import corral
>>> p = corral.plan("examples/paper.toml")                      # doctest: +SKIP
>>> p.ok, p.plan_json["cost"]                                   # doctest: +SKIP
>>> r = corral.run(p, seed=1)     # reuses the planning           # doctest: +SKIP
>>> r.summary["reached_goal"], r.report.ok, r.robots.robots_inside  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .control import FeedbackPlan, build_feedback, control_config
from .cspace.coverage import coverage
from .cspace.parallel import Executor
from .errors import NoPathError, ScenarioError
from .limits import DEFAULT_LIMITS
from .pipeline import Planned, plan_scenario, plan_summary
from .scenario import CONTROLLERS, Scenario, load_scenario, scenario_from_dict

if TYPE_CHECKING:  # pragma: no cover
    from .planning.explain import Explanation
    from .robots import GroupLayout, GroupRun
    from .sim import Run
    from .verify import CheckReport

__all__ = ["PlanResult", "RunResult", "ScenarioLike", "as_scenario", "plan", "run",
           "plan_json", "build_summary", "simulate_robots", "MAX_SEED"]

log = logging.getLogger(__name__)

#: What :func:`plan` and :func:`run` accept as a scenario.
ScenarioLike = Scenario | str | os.PathLike | Mapping[str, Any]

#: Largest seed (a ``numpy.random.Generator`` seed below 2**63, as ``--seed``).
MAX_SEED = 2**63 - 1


def as_scenario(scenario: ScenarioLike) -> Scenario:
    """A :class:`Scenario` from a Scenario (returned as is), a path (``str`` or ``PathLike``:
    :func:`~corral.scenario.load_scenario`) or a mapping
    (:func:`~corral.scenario.scenario_from_dict`).

    Raises
    ------
    ScenarioError
        Anything else, or an invalid scenario (the message names the file and the key).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | os.PathLike):
        return load_scenario(Path(scenario))
    if isinstance(scenario, Mapping):
        return scenario_from_dict(scenario)
    raise ScenarioError(f"scenario: expected a Scenario, a path or a mapping, got "
                        f"{type(scenario).__name__}")


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) \
            or not lo <= int(value) <= hi:
        raise ScenarioError(f"{name} must be an integer between {lo:,} and {hi:,}, got "
                            f"{str(value)[:40]}")
    return int(value)


def _check_positive(name: str, value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating) \
            or not (math.isfinite(value) and value > 0):
        raise ScenarioError(f"{name} must be a finite number > 0, got {str(value)[:40]}")
    return float(value)


@dataclass(frozen=True, eq=False)
class PlanResult:
    """What :func:`plan` produced.

    Attributes
    ----------
    planned : Planned
        The scenario, C-space, graph and plan (``planned.plan`` is ``None`` when there is no
        path; ``planned.error`` then holds the :class:`~corral.errors.NoPathError`).
    plan_json : dict
        The content of ``plan.json`` as ``corral plan`` writes it:
        :func:`corral.pipeline.plan_summary`, then ``coverage`` and ``coverage_detail`` (when
        ``coverage_samples > 0``), ``seed``, and ``explanation`` when there is no path
        (docs/outputs.md, docs/explain.md). Treat it as read-only (copy it to change it).
    explanation : Explanation or None
        Why there is no path (:func:`corral.planning.explain.explain_no_path`); ``None`` when
        there is a path or the explanation was not asked for.
    seed : int
        Seed of the coverage sampling.
    """

    planned: Planned
    plan_json: dict[str, Any]
    explanation: Explanation | None
    seed: int

    @property
    def ok(self) -> bool:
        """Whether a route was found."""
        return self.planned.plan is not None

    @property
    def scenario(self) -> Scenario:
        return self.planned.scenario

    @property
    def error(self) -> NoPathError | None:
        """The :class:`~corral.errors.NoPathError` when there is no path, else ``None``."""
        return self.planned.error


@dataclass(frozen=True, eq=False)
class RunResult:
    """What :func:`run` produced.

    Attributes
    ----------
    planned : Planned
    feedback : FeedbackPlan
        The fields over the goal's component (METHOD.md 6).
    run : Run
        The simulated abstraction (``abstraction.csv``).
    robots : GroupRun or None
        The robots inside it (``robots.csv``); ``None`` with ``robots=False``.
    report : CheckReport
        The run's own exact check (:func:`corral.verify.check_trajectory`, dense sub-step
        :data:`corral.verify.DEFAULT_MAX_DT`).
    plan_json, summary : dict
        ``plan.json`` and ``summary.json`` exactly as ``corral run`` writes them (read-only).
    seed : int
        Seed of the robots' initial positions.
    max_time : float
        The simulation's time limit, s (the proved bound plus one ``sample_dt`` by default).
    """

    planned: Planned
    feedback: FeedbackPlan
    run: Run
    robots: GroupRun | None
    report: CheckReport
    plan_json: dict[str, Any]
    summary: dict[str, Any]
    seed: int
    max_time: float

    @property
    def scenario(self) -> Scenario:
        return self.planned.scenario

    @property
    def reached_goal(self) -> bool:
        return self.run.reached_goal

    @property
    def ok(self) -> bool:
        """The goal reached, the exact check clean, and the robots (if simulated) inside the
        rectangle and apart (no two discs overlapping): what ``corral run`` answers with exit
        code 0."""
        return (self.run.reached_goal and self.report.ok
                and (self.robots is None
                     or (self.robots.robots_inside and self.robots.robots_apart)))


def plan(scenario: ScenarioLike, *, workers: int | str = "auto", executor: Executor | None = None,
         lazy: bool = False, cspace_file: str | Path | None = None, certify: bool = True,
         coverage_samples: int = 0, seed: int = 0,
         progress: Callable[[int, int], None] | None = None, explain: bool = True,
         raise_on_no_path: bool = False, controller: str | None = None) -> PlanResult:
    """Build (or load) the C-space and the graph, and plan: ``corral plan`` without files.

    Parameters
    ----------
    scenario : Scenario, path or mapping
        See :func:`as_scenario`.
    workers, executor, lazy, cspace_file, certify, progress
        As :func:`corral.pipeline.plan_scenario` (``--workers``/``--dask``, ``--lazy``,
        ``--cspace``, ``--no-certify``).
    coverage_samples : int
        Truly-free states sampled to measure coverage (0, the default: skip; ``corral plan``
        uses 2000); at most ``corral.limits.DEFAULT_LIMITS.max_coverage_samples``.
    seed : int
        Seed of the coverage sampling (``numpy.random.default_rng``), recorded in ``plan_json``.
    explain : bool
        Explain a "no path" answer (``plan_json["explanation"]``, :attr:`PlanResult.explanation`;
        docs/explain.md). It costs a few finer-slice checks; False skips it.
    raise_on_no_path : bool
        Raise the :class:`~corral.errors.NoPathError` (exit code 3 in the CLI) instead of
        returning a result with ``ok`` False (the default: a "no path" answer is a result, with
        its certificate and explanation).
    controller : str, optional
        The robots' controller whose rows the planner adds to the scenario's (default
        ``[group] controller``; :func:`corral.pipeline.planning_scenario`).

    Returns
    -------
    PlanResult

    Raises
    ------
    ScenarioError
        An invalid scenario or argument, or a C-space file built for another workspace.
    CertificationError
        ``cspace_file`` fails its re-certification.
    NoPathError
        Only with ``raise_on_no_path``.
    """
    scen = as_scenario(scenario)
    samples = _check_int("coverage_samples", coverage_samples, 0,
                         DEFAULT_LIMITS.max_coverage_samples)
    seed = _check_int("seed", seed, 0, MAX_SEED)
    if controller is not None and controller not in CONTROLLERS:
        raise ScenarioError(f"controller must be one of {', '.join(CONTROLLERS)}, got "
                            f"{str(controller)[:40]!r}")
    planned = plan_scenario(scen, progress=progress, cspace_file=cspace_file, workers=workers,
                            executor=executor, lazy=lazy, certify=certify,
                            controller=controller)
    summary = plan_summary(planned)
    if samples > 0:
        cov = coverage(planned.cspace, planned.scenario, samples=samples,
                       rng=np.random.default_rng(seed),
                       seed=seed)
        summary["coverage"] = cov.fraction
        summary["coverage_detail"] = cov.to_dict()
    summary["seed"] = seed
    explanation = None
    if planned.plan is None and planned.error is not None and explain:
        from .planning.explain import explain_no_path

        lay = planned.layout
        explanation = explain_no_path(
            planned.scenario, planned.graph, planned.error.certificate,
            user_scenario=scen if lay is not None and lay.tightened else None,
            group_rows=lay.describe() if lay is not None else "")
        summary["explanation"] = explanation.to_dict()
    if raise_on_no_path and planned.error is not None:
        raise planned.error
    return PlanResult(planned, summary, explanation, seed)


def run(scenario: ScenarioLike | PlanResult | Planned, *, controller: str | None = None,
        seed: int = 0, robots: bool = True, blend: bool | None = None, speed: float | None = None,
        max_time: float | None = None, workers: int | str = "auto",
        executor: Executor | None = None, lazy: bool = False,
        cspace_file: str | Path | None = None, certify: bool = True,
        progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Plan, control, simulate and check: ``corral run`` without files.

    Parameters
    ----------
    scenario : Scenario, path, mapping, PlanResult or Planned
        A scenario (see :func:`as_scenario`), or the result of :func:`plan` (or
        :func:`corral.pipeline.plan_scenario`) to reuse its planning; then ``workers``,
        ``executor``, ``lazy``, ``cspace_file``, ``certify`` and ``progress`` are not used.
    controller : str, optional
        Robot controller, one of :data:`corral.scenario.CONTROLLERS` (default: ``[group]
        controller``).
    seed : int
        Seed of the robots' initial positions (``numpy.random.default_rng``).
    robots : bool
        Simulate the robots inside the abstraction (default); False: the abstraction only.
    blend : bool, optional
        Continuous u_A at cell transitions (default: ``[control] blend``).
    speed : float, optional
        Speed limit, m/s (default: ``[control] speed``).
    max_time : float, optional
        Stop the simulation after this many seconds (default: the proved time bound of the
        route plus one ``sample_dt``).
    workers, executor, lazy, cspace_file, certify, progress
        How the scenario is planned, as :func:`plan`.

    Returns
    -------
    RunResult
        A run that violates the clearance, leaves robots outside the rectangle or stops before
        the goal is still a result: see :attr:`RunResult.ok` and ``report.violations``
        (``corral run`` writes the files, then exits 4 or 1).

    Raises
    ------
    ScenarioError
        An invalid scenario, ``[control]`` table or argument (before anything is planned).
    NoPathError
        No route joins the start to the goal (``corral.plan`` explains why).
    """
    given = scenario.planned if isinstance(scenario, PlanResult) else scenario
    scen = given.scenario if isinstance(given, Planned) else as_scenario(given)
    seed = _check_int("seed", seed, 0, MAX_SEED)
    if controller is not None and controller not in CONTROLLERS:
        raise ScenarioError(f"controller must be one of {', '.join(CONTROLLERS)}, got "
                            f"{str(controller)[:40]!r}")
    speed = _check_positive("speed", speed)
    max_time = _check_positive("max_time", max_time)
    cfg = control_config(scen, blend=blend, speed=speed)
    if isinstance(given, Planned):
        planned = given
    else:
        planned = plan_scenario(scen, progress=progress, cspace_file=cspace_file,
                                workers=workers, executor=executor, lazy=lazy, certify=certify,
                                controller=controller)
    scen = planned.scenario  # with the group's rows (corral.pipeline.planning_scenario)
    if planned.plan is None:
        assert planned.error is not None
        raise planned.error
    # Imported here, not at module level: the simulator and the exact checker pull in
    # scipy.optimize and scipy.spatial (~0.3 s), which `corral plan` and `corral build` never use.
    from .sim import simulate
    from .verify import DEFAULT_MAX_DT, check_trajectory

    fp = build_feedback(planned.plan, cfg)
    # the simulation's own default, recorded in summary.json
    limit = (max_time if max_time is not None
             else fp.route_time_bound(planned.plan.start_cell) + cfg.sample_dt)
    r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell, max_time=limit)
    report = check_trajectory(scen, r.t, r.states, max_dt=DEFAULT_MAX_DT)
    grun = (simulate_robots(scen, r, controller=controller, seed=seed, layout=planned.layout)
            if robots else None)
    pj = {**plan_json(planned, fp), "seed": seed}
    summary = build_summary(planned, fp, r, report, max_time=limit)
    summary["seed"] = seed
    if grun is not None:
        from .robots import robots_summary

        summary.update(robots_summary(grun))  # with the controller's name
    return RunResult(planned, fp, r, grun, report, pj, summary, seed, limit)


def plan_json(planned: Planned, fp: FeedbackPlan) -> dict[str, Any]:
    """``plan.json`` of ``corral run`` (without ``seed``): the planner's summary plus the
    controller's parameters and the route cells' fields."""
    out = plan_summary(planned)
    out["control"] = fp.config.to_dict()
    out["fields"] = []
    for c in planned.plan.route if planned.plan is not None else ():
        f = fp.fields[c]
        assert f is not None  # every route cell is in the goal's component, so has a field
        out["fields"].append({"cell": c, "kind": f.kind, "edge_kind": f.edge_kind,
                              "eps": f.eps, "rho": f.rho, "r_exit": f.r_exit,
                              "exit_time_bound": fp.exit_time_bound(c)})
    return out


def build_summary(planned: Planned, fp: FeedbackPlan, run: Run, report: CheckReport, *,
                  max_time: float | None = None) -> dict[str, Any]:
    """``summary.json`` of the abstraction in one dict (:func:`run` adds ``seed`` and the
    robots' numbers, :func:`corral.robots.robots_summary`); add new entries here.

    Every entry is either re-derived by ``corral check`` from the run's files or listed by
    it as not re-checkable (:data:`corral.verify.SUMMARY_UNCHECKED`, docs/outputs.md).
    ``max_time`` is the simulation's time limit (s), ``check_max_dt`` the dense sub-step of
    the run's own exact check (s; ``corral check`` with the same ``--max-dt`` must find the
    same clearances).
    """
    return {
        "name": planned.scenario.name,
        "reached_goal": run.reached_goal,
        "stop_reason": run.stop_reason,
        "duration": run.duration,
        "min_clearance": report.min_clearance,
        "certified_min_clearance": report.certified_min_clearance,
        "required_clearance": planned.scenario.workspace.clearance,
        "violations": [v.to_dict() for v in report.violations],
        "cells_visited": list(run.cells_visited),
        "planned_route": list(planned.plan.route) if planned.plan is not None else [],
        "max_velocity_jump": run.max_velocity_jump,
        "max_velocity_jump_unblended": run.max_unblended_jump,
        "blend": run.blend,
        "transitions": [{"t": tr.t, "from": tr.from_cell, "to": tr.to_cell, "jump": tr.jump}
                        for tr in run.transitions],
        "final_distance": run.final_distance,
        "samples": len(run.t),
        "dense_samples": report.dense_samples,
        "steps": run.steps,
        "sim_seconds": run.wall_seconds,
        "plan_seconds": planned.seconds,
        "time_bound": fp.route_time_bound(planned.plan.start_cell)
        if planned.plan is not None else None,
        "max_time": max_time,
        "check_max_dt": report.extra.get("max_dt", _default_max_dt()),
    }


def _default_max_dt() -> float:
    """:data:`corral.verify.DEFAULT_MAX_DT`, imported on use (see :func:`run`)."""
    from .verify import DEFAULT_MAX_DT

    return DEFAULT_MAX_DT


def simulate_robots(scenario: Scenario, r: Run, *, controller: str | None = None,
                    seed: int = 0, layout: GroupLayout | None = None) -> GroupRun:
    """The robots of ``scenario.group`` inside the simulated abstraction ``r`` (METHOD.md 7).

    Parameters
    ----------
    scenario : Scenario
    r : Run
    controller : str, optional
        Replaces ``[group] controller``.
    seed : int
        Seed of the initial positions (``numpy.random.default_rng``).

    ``scenario`` is the scenario as planned (``Planned.scenario``: with the group's rows,
    :func:`corral.pipeline.planning_scenario`); the grid and the smallest shape the spacing holds
    at come from ``layout`` (the planner's, ``Planned.layout``) when it is for the same
    controller, else from :func:`corral.robots.group_layout`. A warning is logged when its rows
    do not already hold (a plan made for another controller): spacing is then not guaranteed.
    """
    from .robots import RobotError, group_layout, simulate_group

    group = scenario.group
    if controller is not None:
        group = dataclasses.replace(group, controller=controller)
    rng = np.random.default_rng(seed)
    if layout is None or layout.controller != group.controller:
        try:
            layout = group_layout(scenario.abstraction, group, tol=scenario.tol)
        except RobotError as exc:  # no [group] table, and the default group fits no shape
            log.warning("group: %s: spacing is not guaranteed", exc)
            return simulate_group(r.t, r.states, group, rng=rng, rates=r.velocities,
                                  tol=scenario.tol)
    if layout.tightened and layout.abstraction != scenario.abstraction:
        log.warning("group: the plan's rows do not hold %s's rows %s: spacing is not "
                    "guaranteed", group.controller, layout.added_text())
    return simulate_group(r.t, r.states, group, rng=rng, grid=layout.grid,
                          half_min=layout.half_min, rates=r.velocities, tol=scenario.tol)
