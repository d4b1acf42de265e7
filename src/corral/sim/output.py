"""Files of a simulated run: ``abstraction.csv`` (columns :data:`CSV_HEADER`)."""

from __future__ import annotations

import re
import stat
import warnings
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import RunFileError
from ..limits import DEFAULT_LIMITS, Limits
from .hybrid import Run

__all__ = ["write_abstraction_csv", "read_csv_table", "check_run_file", "CSV_HEADER", "CSV_COLUMNS"]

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


def check_run_file(path: Path, limits: Limits = DEFAULT_LIMITS) -> int:
    """The size of a run's file (bytes): a :class:`RunFileError` when it is missing, not a
    regular file (a FIFO would block the read) or larger than ``limits.max_input_bytes``."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise RunFileError("file not found", source=str(path)) from None
    except OSError as exc:
        raise RunFileError(f"cannot read: {exc.strerror}", source=str(path)) from None
    if not stat.S_ISREG(st.st_mode):
        raise RunFileError("not a regular file", source=str(path))
    if st.st_size > limits.max_input_bytes:
        raise RunFileError(f"{st.st_size} bytes, more than Limits.max_input_bytes = "
                           f"{limits.max_input_bytes}", source=str(path))
    return st.st_size


def read_csv_table(path: str | Path, header: tuple[str, ...], *,
                   limits: Limits = DEFAULT_LIMITS) -> NDArray[np.float64]:
    """Read a run's numeric CSV file (``abstraction.csv``, ``robots.csv``) as an
    ``(m, len(header))`` array, in bounded memory.

    The file must be a regular file of at most ``limits.max_input_bytes`` (checked before
    reading), start with exactly ``header`` and hold at most ``limits.max_samples`` rows of
    numbers; NumPy's chunked parser reads it into one array.

    Raises
    ------
    RunFileError
        Naming the file and, where there is one, the line.
    """
    path = Path(path)
    check_run_file(path, limits)
    try:
        with path.open(encoding="utf-8", errors="replace", newline="") as fh:
            head = fh.readline(4096)
        if tuple(c.strip() for c in head.strip().split(",")) != header:
            raise RunFileError(f"expected the header {','.join(header)}, got {head[:80]!r}",
                               source=str(path), key="line 1")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data"
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, comments=None,
                               max_rows=limits.max_samples + 1, dtype=float, encoding="utf-8")
    except ValueError as exc:
        if isinstance(exc, RunFileError):
            raise
        msg = str(exc)
        row = re.search(r"at row (\d+)", msg)
        raise RunFileError(f"not a table of numbers: {msg.split('; use `usecols`')[0]}",
                           source=str(path),
                           key=f"line {int(row.group(1)) + 2}" if row else None) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunFileError(f"cannot read: {exc}", source=str(path)) from None
    if table.size and table.shape[1] != len(header):
        raise RunFileError(f"expected {len(header)} fields, got {table.shape[1]}",
                           source=str(path), key="line 2")
    if len(table) > limits.max_samples:
        raise RunFileError(f"more than Limits.max_samples = {limits.max_samples} rows",
                           source=str(path))
    return table.reshape(-1, len(header))
