"""Build time, LP count and cell counts of the C-space, graph and plan, printed as a table.

    python benchmarks/build.py [--repeat 3] [--scenes paper,cluttered] [--baseline REV]
                               [--workers 1] [--graph-workers N|auto] [--rounds 1]

Scenes: examples/paper.toml and a harder generated one (a 30 x 20 m room with 24 obstacles,
automatic districts); ``city``, issue 15's city map (benchmarks/data/berlin_81x65.toml: Moving
AI's Berlin_1_256, 65 x 81 cells, see benchmarks/data/README.md); any other name is
examples/NAME.toml (e.g. room_32_32_4).
``--workers`` goes to ``build_cspace``, ``--graph-workers`` (default: the same) to
``build_graph`` (a version without that argument builds the graph serially).
Each (code version, scene) runs in its own Python process, so the peak
memory (maximum resident set size) is that scene's. Times are medians over --repeat builds in
that process, wall-clock and CPU; the memoised C-obstacle rows are cleared before each build,
so every repeat is a cold build.

``--cli N`` measures instead what issue 15's city row measures: ``corral build SCENE --workers N
--out FILE`` as a command, per version (``--repeat`` runs each, the versions alternating), its
wall time (process start to exit: imports, map, C-space, graph, file) and its memory: the peak
over the run of the summed resident sets (RSS; and PSS, which counts pages that forked
processes share once) of the command and its worker processes, and the command's own peak RSS
(RSS sampled from /proc every 10 ms, PSS and the worker processes every 0.1 s; Linux).

``--baseline REV`` also runs the code of git revision REV (e.g. ``3105f10``, the last commit
before the fast build: scipy ``linprog`` for every LP, no batching, no vertex tests in the
graph), extracted with ``git archive`` under ``out/bench_baseline/REV``, side by side, and
prints the ratios. ``--rounds R`` runs R processes per (version, scene), the versions
alternating, and reports the median over them (a shared machine's load changes within a run).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("paper", "cluttered")
#: Scenes stored as scenario files outside examples/ (name -> path under the repository).
SCENE_FILES = {"city": "benchmarks/data/berlin_81x65.toml"}


def cluttered(seed: int = 7) -> dict:
    """30 x 20 m, 24 rectangles and triangles placed away from start and goal."""
    rng = np.random.default_rng(seed)
    obs = []
    while len(obs) < 24:
        x, y = rng.uniform([3, 1], [26, 17])
        a, b = rng.uniform(0.4, 2.0, 2)
        if rng.random() < 0.5:
            obs.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            obs.append([[x, y], [x + a, y + 0.2 * b], [x + 0.4 * a, y + b]])
    return {
        "name": "cluttered",
        "workspace": {"boundary": [[0, 0], [30, 0], [30, 20], [0, 20]], "obstacles": obs,
                      "districts": "auto", "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [0.6, 2.5],
                        "height": [0.6, 2.5], "w_plus_h": [1.2, 4.0]},
        "start": {"x": 1.2, "y": 1.2, "theta_deg": 0, "width": 0.8, "height": 0.8},
        "goal": {"x": 28.8, "y": 18.8, "theta_deg": 0, "width": 0.8, "height": 0.8},
    }


def scene_path(scene: str) -> Path:
    """The scenario file of a scene name (not ``cluttered``, which is generated)."""
    return ROOT / SCENE_FILES[scene] if scene in SCENE_FILES else \
        ROOT / "examples" / f"{scene}.toml"


def _tree(pid: int) -> set[int]:
    """Process ``pid`` and its descendants (Linux /proc). A hand-written walk of /proc: no
    process library is a dependency."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, todo = set(), [pid]
    while todo:
        p = todo.pop()
        tree.add(p)
        todo.extend(c for c, pp in parent.items() if pp == p and c not in tree)
    return tree


def _tree_rss(pids: set[int], pss: bool) -> tuple[int, int]:
    """Bytes resident (RSS, from the cheap statm) in the processes ``pids`` now (0 for those
    gone) and, with ``pss``, proportional (PSS, from smaps_rollup: a page shared by k
    processes counts 1/k, so forked workers' shared pages count once; reading it walks the
    process's page tables under its memory lock, which slows a busy process down, so it is
    asked for less often), else 0."""
    page = os.sysconf("SC_PAGE_SIZE")
    rss = prop = 0
    for p in pids:
        try:
            rss += int(Path(f"/proc/{p}/statm").read_text().split()[1]) * page
            if pss:
                for line in Path(f"/proc/{p}/smaps_rollup").read_text().splitlines():
                    if line.startswith("Pss:"):
                        prop += int(line.split()[1]) * 1024
        except (OSError, IndexError, ValueError):
            pass
    return rss, prop


def run_cli(scene: str, workers: int, src: Path | None) -> dict:
    """``corral build SCENE --workers N`` in a fresh process with ``src`` first on the path:
    wall seconds, the peaks of the process tree's summed RSS and PSS and of the command's own
    RSS (MiB), and the command's report line."""
    import tempfile

    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cspace.npz"
        cmd = [sys.executable, "-m", "corral", "-q", "build", str(scene_path(scene)),
               "--workers", str(workers), "--out", str(out)]
        ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu0 = ch0.ru_utime + ch0.ru_stime
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        peak = peak_pss = parent = 0
        pids, found_at, pss_at = {proc.pid}, 0.0, 0.0
        while proc.poll() is None:
            now = time.perf_counter()
            if now - found_at > 0.1:  # the /proc walk costs more than the samples
                pids, found_at = _tree(proc.pid), now
            with_pss = now - pss_at > 0.1
            pss_at = now if with_pss else pss_at
            rss, pss = _tree_rss(pids, with_pss)
            peak, peak_pss = max(peak, rss), max(peak_pss, pss)
            try:  # the command's own resident set (pages)
                own = int(Path(f"/proc/{proc.pid}/statm").read_text().split()[1])
                parent = max(parent, own * os.sysconf("SC_PAGE_SIZE"))
            except (OSError, IndexError, ValueError):
                pass
            time.sleep(0.01)
        wall = time.perf_counter() - t0
        stdout, stderr = proc.communicate()
        ch = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = ch.ru_utime + ch.ru_stime - cpu0
        if proc.returncode != 0:
            raise RuntimeError(f"{scene}: corral build failed:\n{stderr[-2000:]}")
    return {"wall_s": wall, "cpu_s": cpu, "tree_peak_mib": peak / 2**20,
            "tree_pss_mib": peak_pss / 2**20,
            "parent_mib": parent / 2**20,
            "report": stdout.strip().splitlines()[-1] if stdout.strip() else ""}


def cli_main(scenes: list[str], workers: int, repeat: int, base_src: Path | None,
             baseline: str | None) -> int:
    """The ``--cli`` table: per scene and version, medians over ``repeat`` runs."""
    versions = [("now", ROOT / "src")] + ([(baseline, base_src)] if base_src else [])
    print(f"corral build SCENE --workers {workers}: median of {repeat} runs per version "
          f"(versions alternating); tree_peak_MiB = peak of the summed RSS of the command and "
          f"its workers (sampled every 10 ms), tree_PSS_MiB the same with shared pages "
          f"counted once (PSS, sampled every 0.1 s); parent_MiB = the command's own peak RSS\n")
    print("scene | version | wall_s | cpu_s | tree_peak_MiB | tree_PSS_MiB | parent_MiB | report")
    print("--- | --- | --- | --- | --- | --- | --- | ---")
    for scene in scenes:
        runs: dict[str, list[dict]] = {v: [] for v, _ in versions}
        for _ in range(repeat):
            for v, src in versions:
                runs[v].append(run_cli(scene, workers, src))
        for v, _ in versions:
            r = runs[v]
            print(f"{scene} | {v} | {statistics.median(x['wall_s'] for x in r):.2f} | "
                  f"{statistics.median(x['cpu_s'] for x in r):.2f} | "
                  f"{statistics.median(x['tree_peak_mib'] for x in r):.0f} | "
                  f"{statistics.median(x['tree_pss_mib'] for x in r):.0f} | "
                  f"{statistics.median(x['parent_mib'] for x in r):.0f} | "
                  f"{r[-1]['report'][:160]}")
    return 0


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (a pool's processes, reaped
    when the pool shuts down at the end of each map), user + system."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _lp_counter():
    """A function returning the LPs solved so far in this process, for any code version."""
    from corral.geometry import hpoly

    if hasattr(hpoly, "lp_counts"):
        def count() -> int:
            c = hpoly.lp_counts()
            # a kernel block left to HiGHS counts once (as HiGHS' block)
            return int(c.get("smalllp", 0) - c.get("smalllp_to_highs", 0) + c.get("highs", 0)
                       + c.get("highs_batch_blocks", 0) + c.get("linprog", 0))
        return count
    calls = [0]
    orig = hpoly.linprog

    def counted(*a, **k):
        calls[0] += 1
        return orig(*a, **k)

    hpoly.linprog = counted
    return lambda: calls[0]


def _clear_caches() -> None:
    from corral.cspace import rows

    clear = getattr(rows, "clear_row_cache", None)
    if clear is not None:
        clear()
        return
    cache = getattr(rows, "_CO_CACHE", None)
    if cache is not None:
        cache.clear()


def measure(scene: str, repeat: int, workers: int,
            graph_workers: int | str | None = None) -> dict:
    """Build, graph and plan ``scene`` ``repeat`` times in this process; medians."""
    from corral import load_scenario, scenario_from_dict
    from corral.cspace import build_cspace
    from corral.planning import build_graph, plan_route

    sc = (scenario_from_dict(cluttered()) if scene == "cluttered"
          else load_scenario(scene_path(scene)))
    count = _lp_counter()
    kw = {"workers": workers}
    t_first = time.perf_counter()
    try:
        build_cspace(sc, **kw)  # warm-up: imports, Qhull and HiGHS set-up, compiled kernels
    except TypeError:  # a version without the workers argument: serial anyway
        kw = {}
        build_cspace(sc)
    first_s = time.perf_counter() - t_first
    gkw = {"workers": workers if graph_workers is None else graph_workers}
    try:
        build_graph(build_cspace(sc, **kw), **gkw)  # warm-up of the graph build
    except TypeError:  # a version without build_graph(workers=...): serial
        gkw = {}
    wall: dict[str, list[float]] = {"cspace": [], "graph": [], "plan": []}
    cpu: dict[str, list[float]] = {"cspace": [], "graph": [], "plan": []}
    lps = []
    status = "ok"
    for _ in range(repeat):
        _clear_caches()
        n0 = count()
        w0, c0 = time.perf_counter(), _cpu()
        cs = build_cspace(sc, **kw)
        w1, c1 = time.perf_counter(), _cpu()
        g = build_graph(cs, **gkw)
        w2, c2 = time.perf_counter(), _cpu()
        try:
            plan_route(g, sc.start, sc.goal, sc.costs)
        except Exception:  # noqa: BLE001 - reported in the table
            status = "no_path"
        w3, c3 = time.perf_counter(), _cpu()
        lps.append(count() - n0)
        for key, a, b in (("cspace", w0, w1), ("graph", w1, w2), ("plan", w2, w3)):
            wall[key].append(b - a)
        for key, a, b in (("cspace", c0, c1), ("graph", c1, c2), ("plan", c2, c3)):
            cpu[key].append(b - a)
    tot_w = [sum(x) for x in zip(*wall.values(), strict=True)]
    tot_c = [sum(x) for x in zip(*cpu.values(), strict=True)]
    per: dict[tuple[int, int], list] = {}
    for c in cs.cells:
        per.setdefault((c.slice, c.district), []).append(c)
    return {
        "scene": scene, "slices": len(cs.slices), "districts": len(cs.districts),
        "obstacles": len(cs.obstacles), "cells": len(cs.cells), "edges": len(g.edges),
        "max_cells_per_task": max(len(v) for v in per.values()),
        "lps": int(statistics.median(lps)), "first_cspace_s": first_s,
        **{f"{k}_s": statistics.median(v) for k, v in wall.items()},
        "total_s": statistics.median(tot_w), "total_cpu_s": statistics.median(tot_c),
        "cspace_cpu_s": statistics.median(cpu["cspace"]),
        "graph_cpu_s": statistics.median(cpu["graph"]),
        "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "status": status, "repeat": repeat, "graph_workers": gkw.get("workers", 1),
    }


def _baseline_src(rev: str) -> Path:
    """The ``src`` tree of git revision ``rev``, extracted once under out/bench_baseline.

    A revision with C extension modules (a ``setup.py``) gets them built into its tree, as
    ``pip install`` would (``setup.py build_ext`` into a scratch directory, the ``.so`` files
    copied beside their sources); older revisions (numba or HiGHS/Qhull only) need nothing.
    """
    dest = ROOT / "out" / "bench_baseline" / rev
    if not (dest / "src" / "corral").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    setup = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:setup.py"],
                           capture_output=True)
    built = dest / ".extensions_built"
    if setup.returncode == 0 and not built.exists():
        (dest / "setup.py").write_bytes(setup.stdout)
        lib = dest / "build_lib"
        subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(lib),
                        "--build-temp", str(dest / "build_tmp")], cwd=dest, check=True,
                       capture_output=True)
        for so in lib.rglob("*.so"):
            target = dest / "src" / so.relative_to(lib)
            target.write_bytes(so.read_bytes())
        built.touch()
    return dest / "src"


def run_worker(scene: str, repeat: int, workers: int, src: Path | None,
               graph_workers: int | str | None = None) -> dict:
    """:func:`measure` in a fresh Python process (with ``src`` first on the path)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, __file__, "--worker", scene, "--repeat", str(repeat),
           "--workers", str(workers)]
    if graph_workers is not None:
        cmd += ["--graph-workers", str(graph_workers)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(f"{scene}: worker failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


COLS = ("scene", "version", "slices", "districts", "obst", "cells", "max_cells_task", "edges",
        "LPs", "first_cspace_s", "cspace_s", "graph_s", "graph_cpu_s", "graph_w", "plan_s",
        "total_s", "total_cpu_s", "peak_MiB", "status")


def _row(r: dict, version: str) -> tuple:
    return (r["scene"], version, r["slices"], r["districts"], r["obstacles"], r["cells"],
            r["max_cells_per_task"], r["edges"], r["lps"], r.get("first_cspace_s", "-"),
            r["cspace_s"],
            r["graph_s"], r["graph_cpu_s"], r.get("graph_workers", 1),
            r["plan_s"], r["total_s"], r["total_cpu_s"], r["peak_mib"], r["status"])


def _workers_arg(x: str) -> int | str:
    return x if x == "auto" else int(x)


def _median_of(results: list[dict]) -> dict:
    """Per key, the median over worker processes of the (float) medians; others: the first."""
    out = dict(results[0])
    for k, v in out.items():
        if isinstance(v, float):
            out[k] = statistics.median(r[k] for r in results)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=1,
                    help="worker processes per (version, scene), versions alternating; "
                         "times are the median over them")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--workers", type=int, default=1,
                    help="build_cspace(workers=...); 1 = serial (the default)")
    ap.add_argument("--graph-workers", type=_workers_arg, default=None,
                    help="build_graph(workers=...); default: --workers")
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also run git revision REV's code and print the ratios")
    ap.add_argument("--cli", type=int, metavar="N", default=None,
                    help="measure `corral build SCENE --workers N` as a command instead "
                         "(wall time, memory of the process and its workers)")
    ap.add_argument("--worker", metavar="SCENE", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(args.worker, args.repeat, args.workers, args.graph_workers)))
        return 0
    scenes = [s for s in args.scenes.split(",") if s]
    rows, ratios = [], []
    base_src = _baseline_src(args.baseline) if args.baseline else None
    if args.cli is not None:
        return cli_main(scenes, args.cli, args.repeat, base_src, args.baseline)
    for scene in scenes:
        runs: dict[str, list[dict]] = {"now": [], "base": []}
        for _ in range(args.rounds):  # versions alternate, so a load change hits both
            runs["now"].append(run_worker(scene, args.repeat, args.workers, ROOT / "src",
                                          args.graph_workers))
            if base_src is not None:
                runs["base"].append(run_worker(scene, args.repeat, args.workers, base_src,
                                               args.graph_workers))
        new = _median_of(runs["now"])
        rows.append(_row(new, "now"))
        if base_src is not None:
            old = _median_of(runs["base"])
            rows.append(_row(old, args.baseline))
            ratios.append((scene, old["cspace_s"] / new["cspace_s"],
                           old["graph_s"] / new["graph_s"], old["total_s"] / new["total_s"],
                           old["total_cpu_s"] / new["total_cpu_s"],
                           old["cspace_cpu_s"] / new["cspace_cpu_s"],
                           old["graph_cpu_s"] / new["graph_cpu_s"]))
    print(" | ".join(COLS))
    print(" | ".join("---" for _ in COLS))
    for r in rows:
        print(" | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in r))
    if ratios:
        print(f"\nspeed-up of now over {args.baseline} (old / new):\n")
        hdr = ("scene", "cspace", "graph", "total", "total_cpu", "cspace_cpu", "graph_cpu")
        print(" | ".join(hdr))
        print(" | ".join("---" for _ in hdr))
        for r in ratios:
            print(" | ".join(f"{v:.1f}x" if isinstance(v, float) else str(v) for v in r))
    print(f"\nmedian of {args.repeat} builds per scene after one warm-up (median over "
          f"{args.rounds} processes per version, alternating), wall-clock seconds "
          f"except total_cpu_s; build_cspace(workers={args.workers}); graph_w = the "
          f"build_graph workers (1 for a version without the argument); with a pool (workers "
          f"> 1) the LPs of its processes are not counted, their CPU seconds are (reaped "
          f"children); peak_MiB = the scene's process maximum RSS (without a pool's "
          f"processes: --cli measures those); LPs = linear programmes solved per build "
          f"(C-space + graph, as hpoly.lp_counts reports them); "
          f"first_cspace_s = the process's first build_cspace (imports done; the C kernels "
          f"are built at install time; a version with numba kernels loads them from numba's "
          f"cache here, or compiles them when the cache is empty)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
