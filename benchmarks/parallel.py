"""Parallel C-space builds and reuse: speed-up vs workers, pool start-up, reuse time.

    python benchmarks/parallel.py [--repeat 2] [--workers 1,2] [--dask] [--scale 1.0]

Scenes: a generated warehouse (100 x 60 m, rack rows in two blocks with cross aisles,
automatic districts) and examples/paper.toml. For each worker count the C-space is built
--repeat times (serial = 1, a local process pool otherwise; ``--dask`` adds a LocalCluster
of 2 worker processes) and the cells are checked identical to the serial build. Also printed:
the start-up cost of an idle process pool (fork, forkserver cold and warm, spawn) and the
reuse path (``corral build`` file loaded and planned with another goal: Dijkstra only).
Medians; wall-clock on a shared machine is noisy. Writes out/parallel_speedup.png.

Columns: build_s (wall, median; the C-space), cpu_s (CPU of the C-space build, this process
plus its pool workers: the parallel overhead shows as cpu_s above the serial one), speed-up
(serial build_s / build_s)
and idle-CPU bound (the speed-up the measured serial task times allow on idle CPUs with the
executor's chunking and a forked pool's start-up: what the hardware would give if nothing
else ran). The pure-CPU toy line before the table shows the speed-up the machine allows at
that moment: when other processes use the CPUs it is well below the worker count, and so is
every measured speed-up. graph_s is ``build_graph`` on the same executor (its per-slice
tasks; median), graph speed-up its serial / parallel ratio, and build+graph speed-up the
ratio of the sums.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from corral import load_scenario, scenario_from_dict
from corral.cspace import build_cspace
from corral.cspace.parallel import (
    DaskExecutor,
    SerialExecutor,
    _chunks,
    available_cpus,
    make_executor,
)
from corral.pipeline import plan_scenario
from corral.planning import build_graph
from corral.planning.store import save_graph

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out"


def warehouse(scale: float = 1.0) -> dict:
    """100 x 60 m (times ``scale``): two blocks of rack rows (1.2 m deep, 3.3 m aisles), a
    main cross aisle, a dock strip along the south wall and a few pillars."""
    L, W = 100.0 * scale, 60.0 * scale
    obs = []
    depth, aisle = 1.2, 3.3
    blocks = [(8.0 * scale, 46.0 * scale), (54.0 * scale, 92.0 * scale)]
    y = 10.0 * scale
    while y + depth < W - 4.0:
        for x0, x1 in blocks:
            obs.append([[x0, y], [x1, y], [x1, y + depth], [x0, y + depth]])
        y += depth + aisle
    for px in np.linspace(15.0, L - 15.0, 6):
        obs.append([[px, 4.0], [px + 0.6, 4.0], [px + 0.6, 4.6], [px, 4.6]])
    return {
        "name": "warehouse",
        "workspace": {"boundary": [[0, 0], [L, 0], [L, W], [0, W]], "obstacles": obs,
                      "districts": "auto", "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [0.6, 2.5],
                        "height": [0.6, 2.5], "w_plus_h": [1.2, 4.0]},
        "start": {"x": 3.0, "y": 3.0, "theta_deg": 0, "width": 1.0, "height": 1.0},
        "goal": {"x": L - 3.0, "y": W - 2.0, "theta_deg": 0, "width": 1.0, "height": 1.0},
    }


def same_cells(a, b) -> str:
    """"yes", or how the cells differ (a worker running other code gives other cells)."""
    if len(a.cells) != len(b.cells):
        return f"NO ({len(b.cells)} cells)"
    bad = sum(not (x.slice == y.slice and x.district == y.district
                   and np.array_equal(x.A, y.A) and np.array_equal(x.b, y.b)
                   and np.array_equal(x.vertices, y.vertices))
              for x, y in zip(a.cells, b.cells, strict=True))
    return "yes" if bad == 0 else f"NO ({bad} cells differ)"


class TimedSerial(SerialExecutor):
    """Serial, recording the seconds of every task."""

    def __init__(self):
        self.times: list[float] = []

    def map(self, fn, shared, items, progress=None):
        out = []
        for it in items:
            t = time.perf_counter()
            out.append(fn(shared, it))
            self.times.append(time.perf_counter() - t)
        return out


def predicted_makespan(times: list[float], workers: int, chunks_per_worker: int = 8) -> float:
    """Seconds a pool of ``workers`` idle CPUs needs for these task times, chunked as
    ProcessExecutor does and handed out in order to the first free worker."""
    free = [0.0] * workers
    for ch in _chunks(len(times), workers * chunks_per_worker):
        k = free.index(min(free))
        free[k] += sum(times[i] for i in ch)
    return max(free)


def cpu_seconds() -> float:
    """CPU seconds of this process and of its reaped children (pool workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _busy(_shared, _item) -> bool:
    """0.2 s of pure CPU."""
    t, x = time.process_time(), 0
    while time.process_time() - t < 0.2:
        x += 1
    return x > 0


def cpu_ceiling(workers: int) -> float:
    """Speed-up of a pool of ``workers`` on pure-CPU toy tasks: the most any build can get
    on this machine right now (below ``workers`` when other processes use the CPUs)."""
    items = list(range(4 * workers))
    t = time.perf_counter()
    SerialExecutor().map(_busy, None, items)
    ts = time.perf_counter() - t
    t = time.perf_counter()
    make_executor(workers).map(_busy, None, items)
    return ts / (time.perf_counter() - t)


def _noop(x):
    return x


def pool_startup(method: str, repeat: int) -> list[float]:
    ctx = mp.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(["corral.cspace.build"])
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        with ProcessPoolExecutor(2, mp_context=ctx) as ex:
            list(ex.map(_noop, range(2)))
        out.append(time.perf_counter() - t)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--dask", action="store_true", help="also a Dask LocalCluster of 2")
    ap.add_argument("--scale", type=float, default=1.0, help="warehouse size factor")
    args = ap.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    print(f"CPUs available: {available_cpus()}; load average {os.getloadavg()[0]:.1f} "
          f"(other processes share these CPUs: wall-clock speed-up is bounded by that)\n")

    # -- pool start-up ----------------------------------------------------------------------
    print("pool of 2, idle start-up + shutdown (s): method | first | median of the rest")
    for m in ("fork", "forkserver", "spawn"):
        if m in mp.get_all_start_methods():
            ts = pool_startup(m, 4)
            print(f"{m} | {ts[0]:.3f} | {statistics.median(ts[1:]):.3f}")
    print()

    ceilings = {w: cpu_ceiling(w) for w in counts if w > 1}
    print("pure-CPU toy tasks, speed-up of a pool (the ceiling right now): "
          + ", ".join(f"{w} workers {c:.2f}x" for w, c in ceilings.items()) + "\n")

    # -- speed-up ---------------------------------------------------------------------------
    scenes = [("warehouse", scenario_from_dict(warehouse(args.scale))),
              ("paper", load_scenario(ROOT / "examples" / "paper.toml"))]
    rows, curves = [], {}
    info = {}
    for name, sc in scenes:  # serial task times, for the idle-CPU bound
        timed = TimedSerial()
        ref = build_cspace(sc, executor=timed)
        info[name] = (ref, timed.times)
    fork_start = statistics.median(pool_startup("fork", 3))
    phases = [(str(w), lambda w=w: (make_executor(w), None)) for w in counts]
    if args.dask:  # last: a Dask client's threads would make later local pools forkserver
        def dask_phase():
            from distributed import Client, LocalCluster

            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
            return DaskExecutor(client=client), (client, cluster)

        phases.append(("dask-2", dask_phase))
    base, gbase = {}, {}
    for label, make in phases:
        ex, owned = make()
        for name, sc in scenes:
            ref, times = info[name]
            ts, cpu, gs = [], [], []
            for _ in range(args.repeat):
                t, c = time.perf_counter(), cpu_seconds()
                cs = build_cspace(sc, executor=ex)
                ts.append(time.perf_counter() - t)
                cpu.append(cpu_seconds() - c)
                t = time.perf_counter()
                build_graph(cs, executor=ex)  # its per-slice tasks on the same executor
                gs.append(time.perf_counter() - t)
            med, gmed = statistics.median(ts), statistics.median(gs)
            base.setdefault(name, med)
            gbase.setdefault(name, gmed)
            w = int(label) if label.isdigit() else 2
            pred = sum(times) / (predicted_makespan(times, w) + (fork_start if w > 1 else 0.0))
            rows.append((name, label, len(cs.slices) * len(cs.districts), len(cs.cells), med,
                         statistics.median(cpu), base[name] / med, pred,
                         same_cells(ref, cs), gmed, gbase[name] / gmed,
                         (base[name] + gbase[name]) / (med + gmed)))
            if label.isdigit():
                curves.setdefault(name, []).append((int(label), base[name] / med, pred))
            print(" | ".join(str(x) if not isinstance(x, float) else f"{x:.2f}"
                             for x in rows[-1]), flush=True)
        if owned is not None:
            for o in owned:
                o.close()
    rows.sort(key=lambda r: [s for s, _ in scenes].index(r[0]))
    hdr = ("scene", "workers", "tasks", "cells", "build_s", "cpu_s", "speed-up",
           "idle-CPU bound", "identical", "graph_s", "graph speed-up", "build+graph speed-up")
    print("\n" + " | ".join(hdr))
    print(" | ".join("---" for _ in hdr))
    for r in rows:
        print(" | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in r))

    # -- reuse ------------------------------------------------------------------------------
    sc = load_scenario(ROOT / "examples" / "paper.toml")
    OUT.mkdir(exist_ok=True)
    f = save_graph(OUT / "paper_cspace.npz", build_graph(build_cspace(sc, workers=1)))
    other = load_scenario(ROOT / "examples" / "paper_rotation_cost2.toml")
    ts = []
    for _ in range(7):
        t = time.perf_counter()
        p = plan_scenario(other, cspace_file=f)
        ts.append(time.perf_counter() - t)
    t = time.perf_counter()
    full = plan_scenario(other, workers=1)
    tfull = time.perf_counter() - t
    assert p.plan.route == full.plan.route
    print(f"\nreuse (paper, rotation cost 2, from {f.name}: load + Dijkstra): median "
          f"{1000 * statistics.median(ts):.1f} ms of 7; full build + graph + plan "
          f"{tfull:.2f} s; same route: yes")

    # -- plot -------------------------------------------------------------------------------
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for n, (name, pts) in enumerate(curves.items()):
        ws = [p[0] for p in pts]
        ax.plot(ws, [p[1] for p in pts], "o-", color=f"C{n}", label=f"{name}, measured")
        ax.plot(ws, [p[2] for p in pts], "s--", color=f"C{n}", alpha=0.6,
                label=f"{name}, idle-CPU bound")
    if ceilings:
        ax.plot([1, *ceilings], [1.0, *ceilings.values()], "x-.", color="grey",
                label="pure-CPU toy (machine now)")
    ax.plot(counts, counts, "k:", label="ideal")
    ax.set_xlabel("workers (local processes)")
    ax.set_ylabel("speed-up vs serial")
    ax.set_xticks(counts)
    ax.legend(fontsize=7)
    ax.set_title(f"C-space build, {available_cpus()} CPUs, load {os.getloadavg()[0]:.1f}")
    fig.tight_layout()
    fig.savefig(OUT / "parallel_speedup.png", dpi=120)
    print(f"wrote {OUT / 'parallel_speedup.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
