"""Build time of the C-space and the graph against obstacles, districts and slices.

    python benchmarks/build_scaling.py [--repeat 1] [--quick]

Three sweeps, each changing one thing:

- obstacles: a 30 x 20 m room with n random rectangles and triangles (fixed seed, the first n
  of one list), automatic districts, 30° slices;
- districts: the same room with 12 obstacles cut into k vertical strips (explicit districts);
- slices: examples/paper.toml with slice widths 60° ... 10° (q = 6 ... 36 slices).

For each point: cells, edges, LPs, serial C-space and graph CPU seconds (``time.process_time``,
less sensitive to other load on the machine than wall-clock time), the median of --repeat
cold builds. The growth exponent ``p`` of ``time ~ x^p`` is the least-squares slope of
log(time) on log(x). The paper (Ayanian & Kumar 2010) bounds the C-space construction by
O(2^(n_A n_B) q) for n_A robot edges, n_B obstacle edges and q slices.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from corral import scenario_from_dict
from corral.cspace import build_cspace, rows
from corral.geometry.hpoly import lp_counts
from corral.planning import build_graph

ROOT = Path(__file__).resolve().parents[1]


def room(n_obstacles: int, strips: int | None = None, seed: int = 11) -> dict:
    """30 x 20 m, the first ``n_obstacles`` of a fixed random list; ``strips`` vertical
    districts (None: automatic)."""
    rng = np.random.default_rng(seed)
    obs = []
    while len(obs) < 48:
        x, y = rng.uniform([3, 1.5], [25.5, 16.5])
        a, b = rng.uniform(0.4, 2.0, 2)
        if rng.random() < 0.5:
            obs.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            obs.append([[x, y], [x + a, y + 0.2 * b], [x + 0.4 * a, y + b]])
    if strips is None:
        districts: str | list = "auto"
    else:
        xs = np.linspace(0, 30, strips + 1)
        districts = [[[float(xs[i]), 0], [float(xs[i + 1]), 0], [float(xs[i + 1]), 20],
                      [float(xs[i]), 20]] for i in range(strips)]
    return {
        "name": f"room{n_obstacles}",
        "workspace": {"boundary": [[0, 0], [30, 0], [30, 20], [0, 20]],
                      "obstacles": obs[:n_obstacles], "districts": districts,
                      "clearance": 0.05},
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [0.6, 2.5],
                        "height": [0.6, 2.5], "w_plus_h": [1.2, 4.0]},
        "start": {"x": 1.2, "y": 1.2, "theta_deg": 0, "width": 0.8, "height": 0.8},
        "goal": {"x": 28.8, "y": 18.8, "theta_deg": 0, "width": 0.8, "height": 0.8},
    }


def paper_with_slices(slice_deg: float):
    import tomllib

    d = tomllib.loads((ROOT / "examples" / "paper.toml").read_text())
    d["abstraction"]["slice_deg"] = slice_deg
    d["abstraction"]["slice_offset_deg"] = -slice_deg / 2
    return scenario_from_dict(d)


def measure(sc, repeat: int) -> dict:
    tc, tg, lp = [], [], []
    for _ in range(repeat):
        rows.clear_row_cache()
        lp_counts(reset=True)
        c0 = time.process_time()
        cs = build_cspace(sc, workers=1)
        c1 = time.process_time()
        g = build_graph(cs)
        c2 = time.process_time()
        n = lp_counts()
        lp.append(n.get("highs", 0) + n.get("highs_batch_blocks", 0) + n.get("linprog", 0))
        tc.append(c1 - c0)
        tg.append(c2 - c1)
    return {"cells": len(cs.cells), "edges": len(g.edges), "lps": int(statistics.median(lp)),
            "slices": len(cs.slices), "districts": len(cs.districts),
            "obstacles": len(cs.obstacles), "cspace": statistics.median(tc),
            "graph": statistics.median(tg)}


def exponent(x, y) -> float:
    """Slope of log y on log x (least squares)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0)
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def sweep(name: str, xs, make, repeat: int) -> list[tuple]:
    out = []
    for x in xs:
        r = measure(make(x), repeat)
        out.append((x, r))
        print(f"  {name}={x}: {r['cells']} cells, {r['cspace'] + r['graph']:.2f} s",
              file=sys.stderr)
    return out


def table(name: str, res: list[tuple]) -> None:
    hdr = (name, "slices", "districts", "obst", "cells", "edges", "LPs", "cspace_cpu_s",
           "graph_cpu_s", "total_cpu_s")
    print(f"\n### {name}" + (" (examples/paper.toml, 10-60° slices)" if name == "slices"
                               else " (30 x 20 m room)") + "\n")
    print(" | ".join(hdr))
    print(" | ".join("---" for _ in hdr))
    for x, r in res:
        print(" | ".join(str(v) if not isinstance(v, float) else f"{v:.3f}" for v in (
            x, r["slices"], r["districts"], r["obstacles"], r["cells"], r["edges"], r["lps"],
            r["cspace"], r["graph"], r["cspace"] + r["graph"])))
    xs = [x for x, _ in res]
    fit = {k: exponent(xs, [r[k] for _, r in res]) for k in ("cells", "edges", "lps")}
    t = [r["cspace"] + r["graph"] for _, r in res]
    print(f"\ngrowth exponents (y ~ {name}^p): time p = {exponent(xs, t):.2f}, cspace "
          f"p = {exponent(xs, [r['cspace'] for _, r in res]):.2f}, graph "
          f"p = {exponent(xs, [r['graph'] for _, r in res]):.2f}, cells p = {fit['cells']:.2f}, "
          f"edges p = {fit['edges']:.2f}, LPs p = {fit['lps']:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="fewer points per sweep")
    args = ap.parse_args(argv)
    obst = [3, 6, 12, 24] if args.quick else [3, 6, 12, 24, 48]
    strips = [1, 2, 4, 8] if args.quick else [1, 2, 4, 8, 16]
    slices = [60, 30, 20] if args.quick else [60, 40, 30, 20, 15, 10]
    res_o = sweep("obstacles", obst, lambda n: scenario_from_dict(room(n)), args.repeat)
    res_d = sweep("districts", strips, lambda k: scenario_from_dict(room(12, strips=k)),
                  args.repeat)
    res_q = sweep("slice_deg", slices, paper_with_slices, args.repeat)
    table("obstacles", res_o)
    table("districts", res_d)
    table("slices", [(r["slices"], r) for _, r in res_q])
    print("\nThe paper bounds the construction by O(2^(n_A n_B) q): exponential in the "
          "obstacles' edges n_B, linear in q. Here the districts keep each (slice, district) "
          "task to the obstacles within reach, so the measured growth is polynomial: the "
          "exponents above (time against obstacles, districts and q).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
