"""Helpers shared by the sub-commands: atomic output folders, progress bars, JSON."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..scenario import Scenario, load_scenario

__all__ = ["atomic_outdir", "progress_bar", "write_json", "to_jsonable", "load"]


def load(path: str) -> Scenario:
    return load_scenario(path)


@contextlib.contextmanager
def atomic_outdir(out: str | Path) -> Iterator[Path]:
    """Yield a temporary folder; on success move its files into ``out`` (created if needed).

    On any exception the temporary folder is removed and ``out`` is left as it was.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out} exists and is not a folder")
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    except OSError as exc:
        raise ScenarioError(f"cannot write to {out}: {exc.strerror}") from None
    try:
        yield tmp
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def progress_bar(desc: str, enabled: bool = True) -> tuple[Callable[[int, int], None],
                                                           Callable[[], None]]:
    """A ``progress(done, total)`` callback drawing a tqdm bar on stderr, and its closer."""
    if not enabled or not sys.stderr.isatty() and os.environ.get("CORRAL_PROGRESS") != "1":
        return (lambda done, total: None), (lambda: None)
    from tqdm import tqdm

    # no monitor thread: with another thread alive a process pool cannot safely fork
    # (corral.cspace.parallel falls back to the slower forkserver start)
    tqdm.monitor_interval = 0
    bar: dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        if "b" not in bar:
            bar["b"] = tqdm(total=total, desc=desc, unit="task", file=sys.stderr, leave=False)
        bar["b"].n = done
        bar["b"].refresh()

    def close() -> None:
        if "b" in bar:
            bar["b"].close()

    return update, close


def to_jsonable(x: Any) -> Any:
    """Convert NumPy values and non-finite floats into plain JSON values (inf → null)."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(to_jsonable(data), indent=2) + "\n")
