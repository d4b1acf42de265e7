"""Controller query speed (issue 6.5): one state and batches, in-memory plan vs loaded policy.

Usage::

    python benchmarks/query.py [SCENARIO] [--states N] [--repeats R] [--out DIR]

Plans the scenario (default examples/paper.toml), builds the feedback plan, exports it to
``DIR/policy.json`` and ``DIR/policy.npz`` (default ``out/bench_query``), reloads both and times
``cell_of`` and ``velocity`` for one state (µs, median over states and repeats),
``locate`` and ``velocity_batch`` (states/s, median of repeats), and the 99th percentile of single
``velocity`` calls on N states sampled uniformly inside the cells
of the goal's component (so every query hits the controller). Targets: ≤ 50 µs per single
query, ≥ 10⁵ states/s in batch. A last row times the C-space's own point location
(``CSpace.locate``, the same routine with all costs 0). Prints a table; timings are noisy on a
shared machine: compare two versions side by side in one run (``PYTHONPATH=OLD/src``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from corral import load_policy, load_scenario
from corral.control import build_feedback, control_config
from corral.pipeline import plan_scenario
from corral.policy import export_policy


def sample_states(fp, n: int, rng: np.random.Generator) -> np.ndarray:
    """n states inside random cells of the goal's component (rejection in each cell's box)."""
    cs = fp.plan.graph.cspace
    ids = [i for i, f in enumerate(fp.fields) if f is not None]
    out = []
    while sum(len(o) for o in out) < n:
        c = cs.cells[int(rng.choice(ids))]
        lo, hi = c.bbox
        Z4 = rng.uniform(lo, hi, (64, 4))
        Z4 = Z4[c.contains(Z4, tol=cs.tol)]
        sl = cs.slices[c.slice]
        th = rng.uniform(sl.lo, sl.hi, len(Z4))
        out.append(np.column_stack([Z4[:, :2], th, Z4[:, 2:]]))
    return np.vstack(out)[:n]


def time_single(fn, S: np.ndarray, repeats: int) -> float:
    """Median µs per call of ``fn(state)`` over ``repeats`` passes over S."""
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for s in S:
            fn(s)
        per.append((time.perf_counter() - t0) / len(S) * 1e6)
    return statistics.median(per)


def p99_single(fn, S: np.ndarray) -> float:
    """99th percentile µs of single calls (each timed on its own)."""
    per = np.empty(len(S))
    clock = time.perf_counter
    for i, s in enumerate(S):
        t0 = clock()
        fn(s)
        per[i] = clock() - t0
    return float(np.percentile(per, 99) * 1e6)


def time_batch(fn, S: np.ndarray, repeats: int) -> float:
    """Median states/s of ``fn(S)``."""
    fn(S[:10])
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(S)
        per.append(len(S) / (time.perf_counter() - t0))
    return statistics.median(per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="examples/paper.toml")
    ap.add_argument("--states", type=int, default=100_000)
    ap.add_argument("--single", type=int, default=2000, help="states for the single queries")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="out/bench_query")
    args = ap.parse_args()

    scen = load_scenario(args.scenario)
    t0 = time.perf_counter()
    planned = plan_scenario(scen)
    fp = build_feedback(planned.plan, control_config(scen))
    t_plan = time.perf_counter() - t0
    out = Path(args.out)
    t0 = time.perf_counter()
    paths = [export_policy(fp, out / f"policy.{ext}", name=scen.name) for ext in ("json", "npz")]
    t_export = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    S = sample_states(fp, args.states, rng)
    S1 = S[:args.single]

    rows = [("in-memory FeedbackPlan", fp, "")]
    for p in paths:
        t0 = time.perf_counter()
        pol = load_policy(p)
        dt = time.perf_counter() - t0
        rows.append((f"load_policy({p.suffix})", pol,
                     f"{p.stat().st_size / 1024:.0f} KiB, load {dt * 1e3:.0f} ms"))
    ref = fp.velocity_batch(S)
    print(f"scenario {scen.name}: {len(fp.fields)} cells, plan+fields {t_plan:.1f} s, "
          f"export both {t_export * 1e3:.0f} ms; {len(S)} batch states, {len(S1)} single")
    print(f"{'controller':<26} {'cell_of µs':>11} {'velocity µs':>12} {'p99 µs':>7} "
          f"{'locate states/s':>16} {'batch states/s':>15}  file")
    for label, ctl, extra in rows:
        assert np.array_equal(ctl.velocity_batch(S), ref), label  # same answers, bit for bit
        c1 = time_single(ctl.cell_of, S1, args.repeats)
        v1 = time_single(ctl.velocity, S1, args.repeats)
        p99 = p99_single(ctl.velocity, S1)
        lb = time_batch(ctl.locate, S, args.repeats)
        vb = time_batch(ctl.velocity_batch, S, args.repeats)
        print(f"{label:<26} {c1:>11.1f} {v1:>12.1f} {p99:>7.1f} {lb:>16,.0f} {vb:>15,.0f}  "
              f"{extra}")
    cs = fp.plan.graph.cspace
    lc = time_batch(cs.locate, S, args.repeats)
    print(f"{'CSpace.locate':<26} {'':>11} {'':>12} {'':>7} {lc:>16,.0f}")


if __name__ == "__main__":
    main()
