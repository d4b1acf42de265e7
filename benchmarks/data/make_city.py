"""Derive the benchmark city map (65 x 81 cells) from a Moving AI street map.

    python benchmarks/data/make_city.py MIRROR [--commit SHA] [--out FILE]

``MIRROR`` is a git clone (or bare mirror) of https://github.com/Kei18/mapf-IR (MIT licence,
Copyright 2021 Keisuke Okumura); the map is read with ``git show COMMIT:map/Berlin_1_256.map``,
so no work tree is needed. The derivation (defaults):

1. the centred window of ``3 * 65 = 195`` rows and ``3 * 81 = 243`` columns of the 256 x 256
   map (file rows 30-224, columns 6-248; row 0 is the top);
2. coarsened by 3: each 3 x 3 block becomes one cell, blocked when *any* of its nine cells is
   blocked (the conservative rule of ``corral.maps.coarsen_grid``: the coarse free space lies
   inside the fine one), so 65 rows x 81 columns;
3. written in the same octile text format, ``@`` blocked, ``.`` free.

Why coarsened and not a full-resolution crop: a 65 x 81 crop at full resolution holds a few
blocks of one district (~100 rectangles, ~1000 C-space cells with the scenario's settings);
the coarsened window keeps the whole city's street pattern (~300 rectangles), which is what
issue 15's city row measures (21,168 cells; this map gives 18,596). Provenance: README.md here.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
from pathlib import Path

SOURCE = "map/Berlin_1_256.map"
COMMIT = "2a6ef061e32ad3a62c0d810788aec8f02fdb8967"
HEIGHT, WIDTH = 65, 81  # issue 15's city map: 65 rows x 81 columns
FACTOR = 3
FREE = frozenset(".G")  # Moving AI: passable terrain (as corral.maps.movingai.FREE_TERRAIN)


def read_map(text: str) -> list[str]:
    """The rows of an octile map file (after the ``map`` line), checked against the header."""
    lines = text.splitlines()
    head = {}
    i = 0
    while lines[i].strip() != "map":
        key, _, val = lines[i].partition(" ")
        head[key] = val.strip()
        i += 1
    rows = lines[i + 1:i + 1 + int(head["height"])]
    if len(rows) != int(head["height"]) or any(len(r) != int(head["width"]) for r in rows):
        raise SystemExit("source map: rows do not match its header")
    return rows


def derive(rows: list[str], height: int, width: int, factor: int) -> tuple[list[str], int, int]:
    """The centred ``factor * height`` x ``factor * width`` window of ``rows``, coarsened by
    ``factor`` (blocked when any fine cell is); also the window's top row and left column."""
    fh, fw = factor * height, factor * width
    if fh > len(rows) or fw > len(rows[0]):
        raise SystemExit("window larger than the source map")
    top, left = (len(rows) - fh) // 2, (len(rows[0]) - fw) // 2
    out = []
    for r in range(height):
        block = rows[top + factor * r: top + factor * (r + 1)]
        out.append("".join(
            "." if all(ch in FREE for line in block
                       for ch in line[left + factor * c: left + factor * (c + 1)]) else "@"
            for c in range(width)))
    return out, top, left


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mirror", help="git directory of a Kei18/mapf-IR clone or mirror")
    ap.add_argument("--commit", default=COMMIT)
    ap.add_argument("--source", default=SOURCE)
    ap.add_argument("--height", type=int, default=HEIGHT)
    ap.add_argument("--width", type=int, default=WIDTH)
    ap.add_argument("--factor", type=int, default=FACTOR)
    ap.add_argument("--out", default=str(Path(__file__).with_name("berlin_81x65.map")))
    args = ap.parse_args(argv)
    text = subprocess.run(["git", "-C", args.mirror, "show", f"{args.commit}:{args.source}"],
                          check=True, capture_output=True, text=True).stdout
    window, top, left = derive(read_map(text), args.height, args.width, args.factor)
    out = "type octile\nheight {}\nwidth {}\nmap\n{}\n".format(
        args.height, args.width, "\n".join(window))
    Path(args.out).write_text(out)
    blocked = sum(r.count("@") for r in window)
    fh, fw = args.factor * args.height, args.factor * args.width
    sys.stdout.write(
        f"{args.source} at {args.commit[:12]} (sha256 "
        f"{hashlib.sha256(text.encode()).hexdigest()[:16]}): rows {top}-{top + fh - 1}, "
        f"columns {left}-{left + fw - 1}, coarsened by {args.factor} -> {args.out} "
        f"({args.height} x {args.width}, {blocked} blocked cells)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
