"""Side by side with OMPL: time to a first valid plan, corral vs OMPL RRTConnect.

    pip install 'corral[ompl]'        # OMPL 2.0.1 (nanobind bindings), an optional extra
    python benchmarks/vs_ompl.py [--seeds 20] [--time-limit 30] [--scenes doorway paper cluttered]
    python benchmarks/vs_ompl.py --baseline REV [--rounds 3] [--runs 11]   # lazy plans only

One process, one run. For every scene:

* corral: ``plan_scenario`` (C-space build + cell graph + Dijkstra), timed once (``--repeat``
  for a median). Its plan is then re-checked, outside the timing: the route's exit-region
  states with the exact checker below, and the simulated trajectory (``build_feedback`` +
  ``simulate``) with ``check_trajectory`` (dense, exact, certified between samples).
* corral lazy: ``plan_scenario(lazy=True)``, which builds only the (slice, district) tasks a
  first route needs (``corral.planning.lazy``), timed once after every OMPL seed (so both
  medians see the machine in the same states) and re-checked the same way. Every corral run
  starts with an empty memo of C-obstacle rows. ``10x`` tests the lazy time: it is corral's
  time to a first valid plan; the full build is what a feedback plan over every cell costs.
  ``lazy_prep_s``: the same lazy plan once more right after each cold one, on the same
  scenario object without emptying the memos (a further query on a known map: the
  query-independent inputs are memoised), checked to give the same build and plan.
* OMPL: RRTConnect on the compound space SE(2) x R^2 (x, y, θ; w, h), one fresh ``SimpleSetup``
  per seed, ``ompl.util.RNG.setSeed(seed)`` before it (seeds 1..N: OMPL ignores 0),
  ``solve(time_limit)``; a timeout or an approximate solution is a failure. Its validity
  checker is corral's exact test: the true rectangle's distance to the blocked region
  (``shapely.distance``, as ``corral.geometry.rect.clearance``) at least the scenario's
  clearance (minus ``tol.feas``, the threshold ``check_trajectory`` uses), and the shape rows
  ``H (w, h) <= K`` of ``scenario.abstraction``. Motions are validated by OMPL's default
  discrete motion validator at its state-validity-checking resolution. Every solved path (as
  returned, not simplified) is re-checked densely and exactly with ``check_trajectory``,
  interpolated as OMPL interpolates (linear in x, y, w, h; shortest way in θ).

``--baseline REV`` measures only corral's lazy first plan, of this code and of git revision
REV's (its ``src`` extracted as ``benchmarks/build.py --baseline`` does), side by side: each
round runs one fresh process per version (alternating, so a change of the machine's load hits
both), each timing ``--runs`` lazy plans after one warm-up; the table gives the median over
the rounds of each process's median, the ratio, whether both versions built the same tasks in
the same order, the same number of cells and edges, and whether their plans have the same
waypoints (start, exit-region centres, goal: bit for bit) and cost; ``prepared_s`` the same
for ``--runs`` further plans per process without emptying the memos.

Times are wall-clock seconds. The OMPL median counts a failure as the time limit (a lower
bound), so it is never flattered by dropping hard seeds. Peak memory is the process's maximum
resident set size (``resource.getrusage``), for corral and OMPL together.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import resource
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from corral import load_scenario, scenario_from_dict
from corral.control import build_feedback, control_config
from corral.cspace.rows import clear_row_cache
from corral.geometry.rect import clearance
from corral.pipeline import Planned, plan_scenario
from corral.planning import plan_route
from corral.scenario import Scenario
from corral.sim import simulate
from corral.verify import check_trajectory

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("doorway", "paper", "cluttered")
#: check_trajectory violation kinds that mean the path comes closer than the clearance
GEOMETRIC = ("clearance", "collision", "uncertified")


def load_scene(name: str) -> Scenario:
    """``doorway`` and ``paper`` from examples/; ``cluttered`` is benchmarks/build.py's."""
    if name == "cluttered":
        spec = importlib.util.spec_from_file_location("_corral_bench_build",
                                                      ROOT / "benchmarks" / "build.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return scenario_from_dict(mod.cluttered())
    return load_scenario(ROOT / "examples" / f"{name}.toml")


class ExactChecker:
    """corral's exact state test as an OMPL validity checker; counts its calls.

    The corners are computed with ``math`` instead of ``corral.geometry.rect.rectangles``
    because NumPy's per-call overhead on one state would dominate OMPL's time (about 35 µs of
    ~60 µs per call); the polygon and the distance are the same as ``clearance``'s, and
    :meth:`self_test` asserts that both agree.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.blocked = scenario.workspace.blocked
        self.threshold = scenario.workspace.clearance - scenario.tol.feas
        H, K = scenario.abstraction.shape_rows()
        self.rows = [(float(a), float(b), float(k) + scenario.tol.feas)
                     for (a, b), k in zip(H, K, strict=True)]
        self.calls = 0
        self.seconds = 0.0   # spent inside __call__, i.e. in OMPL's validity checks

    def gap(self, x: float, y: float, th: float, w: float, h: float) -> float:
        c, s = math.cos(th), math.sin(th)
        ax, ay, bx, by = 0.5 * w * c, 0.5 * w * s, -0.5 * h * s, 0.5 * h * c
        R = shapely.polygons([(x + ax + bx, y + ay + by), (x - ax + bx, y - ay + by),
                              (x - ax - bx, y - ay - by), (x + ax - bx, y + ay - by)])
        return float(shapely.distance(R, self.blocked))

    def valid(self, x: float, y: float, th: float, w: float, h: float) -> bool:
        self.calls += 1
        for a, b, k in self.rows:
            if a * w + b * h > k:
                return False
        return self.gap(x, y, th, w, h) >= self.threshold

    def __call__(self, state) -> bool:
        t0 = time.perf_counter()
        se2, wh = state[0], state[1]
        ok = self.valid(se2.getX(), se2.getY(), se2.getYaw(), wh[0], wh[1])
        self.seconds += time.perf_counter() - t0
        return ok

    def self_test(self, n: int = 200, seed: int = 0) -> None:
        minx, miny, maxx, maxy = self.scenario.workspace.boundary_polygon.bounds
        ab = self.scenario.abstraction
        rng = np.random.default_rng(seed)
        Z = rng.uniform([minx, miny, -math.pi, ab.width[0], ab.height[0]],
                        [maxx, maxy, math.pi, ab.width[1], ab.height[1]], (n, 5))
        ref = clearance(Z, self.blocked)
        mine = np.array([self.gap(*z) for z in Z])
        assert np.allclose(ref, mine, rtol=0, atol=1e-12), "checker differs from clearance()"


def cpu_seconds() -> float:
    """User + system CPU time of this process and its finished children (a build's process
    pool), s."""
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


@dataclass
class CorralResult:
    seconds: float
    cpu: float
    query: float   # Dijkstra alone on the built graph (a second query), s
    ok: bool
    cost: float
    cells: int
    route: int
    exit_states_invalid: int
    sim_violations: int
    reached_goal: bool
    certified_min_clearance: float
    check_seconds: float
    tasks: str     # lazy: (slice, district) tasks built / all
    route_tasks: int = 0   # lazy: tasks the route's cells lie in
    parts: tuple[float, float, float] = (math.nan,) * 3  # lazy: inputs, decompose, edges s


def time_plan(sc: Scenario, lazy: bool, *, prepared: bool = False
              ) -> tuple[float, float, Planned]:
    """One timed ``plan_scenario``: wall s, CPU s, the result. The memo of C-obstacle rows is
    emptied first (``clear_row_cache()``, which also clears the per-scenario memos of
    query-independent inputs), so no run profits from an earlier one; ``prepared``: not
    emptied, a further query on the same scenario object (what a robot asking again on a
    known map pays)."""
    if not prepared:
        clear_row_cache()
    c0, t0 = cpu_seconds(), time.perf_counter()
    planned = plan_scenario(sc, lazy=lazy)
    return time.perf_counter() - t0, cpu_seconds() - c0, planned


def _same_plan(a: Planned, b: Planned) -> bool:
    """The same lazy build (tasks in order, cells, edges) and plan (waypoints bit for bit,
    cost): a prepared query must answer as a cold one."""
    if a.plan is None or b.plan is None or a.lazy is None or b.lazy is None:
        return a.plan is None and b.plan is None
    return (a.lazy.order == b.lazy.order and len(a.cspace.cells) == len(b.cspace.cells)
            and len(a.graph.edges) == len(b.graph.edges) and a.plan.cost == b.plan.cost
            and np.array_equal(a.plan.waypoints(), b.plan.waypoints()))


def run_corral(sc: Scenario, checker: ExactChecker, repeat: int, *, lazy: bool = False,
               timed: Sequence[tuple[float, float, Planned]] = ()) -> CorralResult:
    """Medians over ``timed`` (runs made elsewhere, e.g. between OMPL seeds) and ``repeat``
    more :func:`time_plan` runs; the last run's plan is re-checked."""
    runs = list(timed) + [time_plan(sc, lazy) for _ in range(repeat)]
    times, cpus = [r[0] for r in runs], [r[1] for r in runs]
    planned = runs[-1][2]
    t1 = time.perf_counter()
    if planned.plan is None:
        return CorralResult(statistics.median(times), statistics.median(cpus), math.nan, False,
                            math.nan, len(planned.cspace.cells), 0, 0, 0, False, math.nan, 0.0,
                            "")
    queries = []
    for _ in range(5):
        tq = time.perf_counter()
        plan_route(planned.graph, sc.start, sc.goal, sc.costs)
        queries.append(time.perf_counter() - tq)
    plan = planned.plan
    states = [sc.start.as_array(), *[e.region.center for e in plan.route_edges],
              sc.goal.as_array()]
    bad_exit = sum(not checker.valid(*map(float, z)) for z in states)
    fp = build_feedback(plan, control_config(sc))
    run = simulate(fp, sc.start.as_array(), cell=plan.start_cell)
    rep = check_trajectory(sc, run.t, run.states)
    st = planned.lazy
    tasks = f"{st.tasks_built}/{st.tasks_total}" if st is not None else ""
    cells = planned.cspace.cells
    route_tasks = len({(cells[i].slice, cells[i].district) for i in plan.route})
    parts = (math.nan,) * 3
    if st is not None:  # medians of the lazy runs' parts (NaN: a corral without them)
        parts = tuple(statistics.median(getattr(r[2].lazy, a, math.nan) for r in runs)
                      for a in ("inputs_seconds", "decompose_seconds", "edges_seconds"))
    return CorralResult(statistics.median(times), statistics.median(cpus),
                        statistics.median(queries), True, plan.cost, len(planned.cspace.cells),
                        len(plan.route), bad_exit, len(rep.violations), run.reached_goal,
                        rep.certified_min_clearance, time.perf_counter() - t1, tasks,
                        route_tasks, parts)


@dataclass
class OmplSeed:
    seed: int
    seconds: float
    solved: bool
    checks: int
    check_seconds: float   # of ``seconds``, inside the Python validity checker
    waypoints: int
    violates: bool     # closer than the clearance somewhere (dense exact re-check)
    touches: bool      # overlaps an obstacle or leaves the boundary somewhere


class Ompl:
    """RRTConnect on SE(2) x R^2 for one scenario."""

    def __init__(self, sc: Scenario, checker: ExactChecker, *, range_: float | None,
                 resolution: float | None):
        from ompl import base as ob

        self.sc, self.checker = sc, checker
        minx, miny, maxx, maxy = sc.workspace.boundary_polygon.bounds
        ab = sc.abstraction
        se2 = ob.SE2StateSpace()
        b = ob.RealVectorBounds(2)
        b.setLow(0, minx)
        b.setHigh(0, maxx)
        b.setLow(1, miny)
        b.setHigh(1, maxy)
        se2.setBounds(b)
        r2 = ob.RealVectorStateSpace(2)
        b2 = ob.RealVectorBounds(2)
        b2.setLow(0, ab.width[0])
        b2.setHigh(0, ab.width[1])
        b2.setLow(1, ab.height[0])
        b2.setHigh(1, ab.height[1])
        r2.setBounds(b2)
        self.space = ob.CompoundStateSpace()
        self.space.addSubspace(se2, 1.0)
        self.space.addSubspace(r2, 1.0)
        self.range_, self.resolution = range_, resolution
        self.settings: dict[str, float] = {}

    def _state(self, st):
        s = self.space.allocState()
        s[0].setX(st.x)
        s[0].setY(st.y)
        s[0].setYaw(st.theta)
        s[1][0] = st.w
        s[1][1] = st.h
        return s

    def solve(self, seed: int, time_limit: float) -> OmplSeed:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        # setSeed reseeds the generator that seeds every RNG created afterwards, so a fresh
        # setup per seed is reproducible (checked: same seed, same validity-check count);
        # OMPL logs an error when RNGs already exist (after the first run), silenced here.
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(seed)
        ou.setLogLevel(ou.LOG_WARN)
        ss = og.SimpleSetup(self.space)
        ss.setStateValidityChecker(self.checker)
        si = ss.getSpaceInformation()
        if self.resolution is not None:
            si.setStateValidityCheckingResolution(self.resolution)
        planner = og.RRTConnect(si)
        if self.range_ is not None:
            planner.setRange(self.range_)
        ss.setPlanner(planner)
        ss.setStartAndGoalStates(self._state(self.sc.start), self._state(self.sc.goal))
        calls0, sec0 = self.checker.calls, self.checker.seconds
        t0 = time.perf_counter()
        status = ss.solve(time_limit)
        seconds = time.perf_counter() - t0
        checks = self.checker.calls - calls0
        csec = self.checker.seconds - sec0
        self.settings = {"range": planner.getRange(),
                         "resolution": si.getStateValidityCheckingResolution(),
                         "max_extent": si.getMaximumExtent()}
        solved = (status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION
                  and ss.haveExactSolutionPath())
        if not solved:
            return OmplSeed(seed, seconds, False, checks, csec, 0, False, False)
        path = ss.getSolutionPath()
        S = np.array([[s[0].getX(), s[0].getY(), s[0].getYaw(), s[1][0], s[1][1]]
                      for s in (path.getState(i) for i in range(path.getStateCount()))])
        # positions along the path as "times": one unit per waypoint, no time sub-steps; the
        # dense sub-steps come from the displacement bound (resolution clearance / 4)
        rep = check_trajectory(self.sc, np.arange(len(S), dtype=float), S, max_dt=math.inf,
                               max_gap=None)
        kinds = {v.kind for v in rep.violations}
        return OmplSeed(seed, seconds, True, checks, csec, len(S), bool(kinds & set(GEOMETRIC)),
                        "collision" in kinds)


def lazy_worker(names: Sequence[str], runs: int) -> dict:
    """``runs`` timed lazy plans per scene (after one warm-up), each with an empty row memo:
    the median and minimum wall time (s) and what was built (to compare versions)."""
    import corral

    out: dict = {"src": corral.__file__}
    for name in names:
        sc = load_scene(name)
        plan_scenario(sc, lazy=True)
        times, prep = [], []
        for _ in range(runs):
            t, _, p = time_plan(sc, lazy=True)
            times.append(t)
        for _ in range(runs):
            t, _, q = time_plan(sc, lazy=True, prepared=True)
            prep.append(t)
            assert _same_plan(q, p), name
        assert p.plan is not None and p.lazy is not None
        out[name] = {"median_s": statistics.median(times), "min_s": min(times),
                     "prepared_s": statistics.median(prep),
                     "build": [[list(t) for t in p.lazy.order], len(p.cspace.cells),
                               len(p.graph.edges)],
                     "plan": [p.plan.waypoints().tolist(), p.plan.cost]}
    return out


def side_by_side(names: Sequence[str], rev: str, rounds: int, runs: int) -> int:
    """The lazy plan of this code and of revision ``rev``, alternating processes (module
    docstring); prints the table."""
    import json
    import os
    import subprocess

    spec = importlib.util.spec_from_file_location("_corral_bench_build",
                                                  ROOT / "benchmarks" / "build.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    versions = {"now": ROOT / "src", rev: build._baseline_src(rev)}
    got: dict[str, list[dict]] = {v: [] for v in versions}
    for _ in range(rounds):
        for v, src in versions.items():
            env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get(
                "PYTHONPATH", ""))
            cmd = [sys.executable, __file__, "--lazy-worker", "--runs", str(runs),
                   "--scenes", *names]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            if res.returncode != 0:
                raise RuntimeError(f"{v}: worker failed:\n{res.stderr[-2000:]}")
            got[v].append(json.loads(res.stdout.strip().splitlines()[-1]))
    print(f"| scene | lazy_s now | lazy_s {rev} | {rev} / now | prepared_s now | "
          f"prepared_s {rev} | {rev} / now | same tasks (in order), cells, edges | "
          "same route (waypoints) and cost |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in names:
        now = statistics.median(r[name]["median_s"] for r in got["now"])
        old = statistics.median(r[name]["median_s"] for r in got[rev])
        # a revision from before the prepared figure has none: NaN
        pn, po = (statistics.median(r[name].get("prepared_s", math.nan) for r in got[v])
                  for v in ("now", rev))
        same = [got["now"][0][name].get(k) == got[rev][0][name].get(k) for k in ("build", "plan")]
        print(f"| {name} | {now:.4f} | {old:.4f} | {old / now:.2f} | {pn:.4f} | {po:.4f} | "
              f"{po / pn:.2f} | " + " | ".join("yes" if x else "no" for x in same) + " |")
    print(f"\nlazy_s: plan_scenario(lazy=True) with an empty row memo, median of {runs} runs "
          f"per process after one warm-up; prepared_s: {runs} more on the same scenario object "
          f"without emptying the memos (each plan checked equal to the cold one); median over "
          f"{rounds} processes per version (alternating); sources: {got['now'][0]['src']} and "
          f"{got[rev][0]['src']}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20,
                    help="OMPL seeds 1..N (default 20; OMPL ignores seed 0)")
    ap.add_argument("--time-limit", type=float, default=30.0, help="OMPL s per seed (30)")
    ap.add_argument("--scenes", nargs="+", choices=SCENES, default=list(SCENES))
    ap.add_argument("--repeat", type=int, default=1,
                    help="corral runs per scene (median; runs after the first may hit corral's "
                         "in-process memo of C-obstacle rows)")
    ap.add_argument("--range", dest="range_", type=float, default=None,
                    help="RRTConnect range (default: OMPL's, 0.2 x the space's extent)")
    ap.add_argument("--resolution", type=float, default=None,
                    help="OMPL state validity checking resolution, a fraction of the space's "
                         "extent (default: OMPL's, 0.01)")
    ap.add_argument("--per-seed", action="store_true", help="also print every OMPL seed")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="instead: corral's lazy plan of this code and of git revision REV, "
                         "side by side (no OMPL)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="with --baseline: processes per version, alternating (3)")
    ap.add_argument("--runs", type=int, default=11,
                    help="with --baseline: lazy plans per process (11)")
    ap.add_argument("--lazy-worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.lazy_worker:
        import json

        print(json.dumps(lazy_worker(args.scenes, args.runs)))
        return 0
    if args.baseline:
        return side_by_side(args.scenes, args.baseline, args.rounds, args.runs)
    try:
        import ompl  # noqa: F401
        from ompl import util as ou
    except ImportError as exc:
        print(f"vs_ompl: skipped, OMPL is not installed ({exc}); install it with "
              "`pip install 'corral[ompl]'` (ompl==2.0.1)", file=sys.stderr)
        return 0
    ou.setLogLevel(ou.LOG_WARN)

    rows, settings, per_seed = [], {}, []
    for name in args.scenes:
        sc = load_scene(name)
        checker = ExactChecker(sc)
        checker.self_test()
        c = run_corral(sc, checker, args.repeat)
        om = Ompl(sc, checker, range_=args.range_, resolution=args.resolution)
        # the lazy plan takes milliseconds: it is timed once after every OMPL seed, so that
        # both medians see the machine in the same states
        seeds, lazy_runs = [], []
        prep_runs = []
        for s in range(1, args.seeds + 1):
            seeds.append(om.solve(s, args.time_limit))
            lazy_runs.append(time_plan(sc, lazy=True))
            # a second query on the same scenario object, its memos kept: "prepared"
            prep_runs.append(time_plan(sc, lazy=True, prepared=True))
        lz = run_corral(sc, checker, 0, lazy=True, timed=lazy_runs)
        prep_s = statistics.median(r[0] for r in prep_runs)
        same_prep = all(_same_plan(r[2], lazy_runs[-1][2]) for r in prep_runs)
        settings[name] = om.settings
        per_seed += [(name, r) for r in seeds]
        solved = [r for r in seeds if r.solved]
        censored = [r.seconds if r.solved else max(r.seconds, args.time_limit) for r in seeds]
        med = statistics.median(censored)
        call_us = (1e6 * sum(r.check_seconds for r in seeds)
                   / max(1, sum(r.checks for r in seeds)))
        # OMPL's time outside the Python checker: what a free (native, instant) checker would
        # leave; failures again count as the limit
        core = statistics.median(r.seconds - r.check_seconds if r.solved
                                 else max(r.seconds, args.time_limit) for r in seeds)
        rows.append({
            "scene": name,
            "corral_s": c.seconds if c.ok else math.nan,
            "corral_cpu_s": c.cpu,
            "query_s": c.query,
            "cells": c.cells,
            "route": c.route,
            "cost": c.cost,
            "exit_bad": c.exit_states_invalid,
            "sim_viol": c.sim_violations if c.ok else "-",
            "goal": "yes" if c.reached_goal else "no",
            "lazy_s": lz.seconds if lz.ok else math.nan,
            "lazy_prep_s": prep_s if same_prep else math.nan,
            "lazy_tasks": lz.tasks,
            "lazy_route_tasks": lz.route_tasks,
            "lazy_inputs_s": lz.parts[0],
            "lazy_decomp_s": lz.parts[1],
            "lazy_edges_s": lz.parts[2],
            "lazy_cells": lz.cells,
            "lazy_route": lz.route,
            "lazy_cost": lz.cost,
            "lazy_exit_bad": lz.exit_states_invalid,
            "lazy_sim_viol": lz.sim_violations if lz.ok else "-",
            "lazy_goal": "yes" if lz.reached_goal else "no",
            "ompl_med_s": med,
            "ompl_min_s": min(censored),
            "ompl_max_s": max(censored),
            "success": f"{len(solved)}/{len(seeds)}",
            "collide": f"{sum(r.violates for r in solved)}/{len(solved)}",
            "touch": f"{sum(r.touches for r in solved)}/{len(solved)}",
            "checks": int(statistics.median(r.checks for r in seeds)),
            "us_check": call_us,
            "ompl_nochk_s": core,
            "speedup": med / c.seconds if c.ok else math.nan,
            "speedup_lazy": med / lz.seconds if lz.ok else math.nan,
            "speedup_prep": med / prep_s if lz.ok and same_prep else math.nan,
        })
        rows[-1]["10x"] = "yes" if rows[-1]["speedup_lazy"] >= 10 else "no"
        print(f"[{name}] corral {c.seconds:.3f} s (lazy {lz.seconds:.4f} s), "
              f"OMPL median {med:.3f} s "
              f"({len(solved)}/{len(seeds)} solved); re-checks took {c.check_seconds:.1f} s",
              file=sys.stderr)

    hdr = list(rows[0])
    print("| " + " | ".join(hdr) + " |")
    print("|" + "---|" * len(hdr))
    for r in rows:
        print("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v)
                                for v in r.values()) + " |")
    if args.per_seed:
        print("\n| scene | seed | seconds | solved | checks | waypoints | collide | touch |")
        print("|---|---|---|---|---|---|---|---|")
        for name, r in per_seed:
            print(f"| {name} | {r.seed} | {r.seconds:.4g} | {r.solved} | {r.checks} | "
                  f"{r.waypoints} | {r.violates} | {r.touches} |")
    print()
    for name, s in settings.items():
        print(f"OMPL {name}: RRTConnect range {s['range']:.3f}, validity-checking resolution "
              f"{s['resolution']:g} x extent {s['max_extent']:.3f} = "
              f"{s['resolution'] * s['max_extent']:.4f} (compound metric: SE(2) = xy + 0.5|θ|, "
              f"weight 1, plus R^2 (w, h), weight 1)")
    print(f"OMPL: {args.seeds} seeds (RNG.setSeed(seed)), time limit {args.time_limit:g} s per "
          "seed (failures count as the limit in the median), first solution, no simplification")
    print(f"corral: corral_s = wall time of plan_scenario (C-space build + graph + Dijkstra; "
          f"default workers='auto'), median of {args.repeat} run(s) (lazy: one run after "
          f"each OMPL seed, median of {args.seeds}); corral_cpu_s its CPU time "
          "including worker processes; query_s = Dijkstra alone on the built graph (not used in "
          "the speedup); speedup = ompl_med_s / corral_s; lazy_* = plan_scenario(lazy=True), "
          "the tasks a first route needs (lazy_tasks built of all; lazy_route_tasks of them hold "
          "the route's cells; lazy_inputs_s, lazy_decomp_s, lazy_edges_s: the medians of its "
          "time making the districts, decomposing the tasks and finding their edges), re-checked "
          "the same way; "
          "speedup_lazy = ompl_med_s / lazy_s, and 10x tests it; both start with an empty row "
          "memo; lazy_prep_s = the same lazy plan again right after each cold one, on the same "
          "scenario object with its memos kept (a further query on a known map; NaN if any "
          "such plan differed from the cold one), speedup_prep = ompl_med_s / lazy_prep_s")
    print("columns: collide = solved OMPL paths closer than the clearance somewhere under the "
          "dense exact re-check, touch = of those, overlapping an obstacle or leaving the "
          "boundary; checks = median validity checks per seed; us_check = µs per check inside "
          "the Python checker; ompl_nochk_s = median OMPL time minus its time in the checker")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rss_c = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak RSS {rss:.0f} MiB (this process), {rss_c:.0f} MiB (largest worker process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
