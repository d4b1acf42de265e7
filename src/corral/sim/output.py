"""Files of a simulated run: ``abstraction.csv`` (columns :data:`CSV_HEADER`)."""

from __future__ import annotations

from pathlib import Path

from .hybrid import Run

__all__ = ["write_abstraction_csv", "CSV_HEADER", "CSV_COLUMNS"]

#: The columns of ``abstraction.csv``: defined here, where it is written, and read by
#: :mod:`corral.verify` (which re-exports it as ``corral.verify.CSV_HEADER``).
CSV_HEADER = ("t", "x", "y", "theta", "w", "h", "cell")
#: Former name of :data:`CSV_HEADER` (the same object).
CSV_COLUMNS = CSV_HEADER


def write_abstraction_csv(path: str | Path, run: Run) -> None:
    """Write the samples of ``run``: ``t,x,y,theta,w,h,cell`` (s, m, m, rad, m, m, index),
    full float precision (``%.17g``) so a check reads back exactly what was simulated."""
    lines = [",".join(CSV_HEADER)]
    for t, s, c in zip(run.t, run.states, run.cells, strict=True):
        lines.append(",".join(f"{v:.17g}" for v in (t, *s)) + f",{int(c)}")
    Path(path).write_text("\n".join(lines) + "\n")
