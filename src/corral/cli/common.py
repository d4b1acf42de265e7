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
from ..fileio import open_to_umask
from ..scenario import Scenario, load_scenario

__all__ = ["atomic_outdir", "progress_bar", "write_json", "to_jsonable", "load", "options_of"]


def load(path: str) -> Scenario:
    return load_scenario(path)


def _refuse(out: Path, why: str) -> ScenarioError:
    return ScenarioError(f"--out {out}: {why}")


def _replaceable(out: Path) -> bool:
    """Whether ``out`` may be replaced: absent, an empty folder, or a corral output folder
    (a ``manifest.json`` of corral's format) holding only the files its manifest lists.

    Raises
    ------
    ScenarioError
        When ``out`` is a file, a symbolic link, or a folder holding anything corral did not
        write (nothing is deleted then).
    """
    if out.is_symlink():
        raise _refuse(out, "is a symbolic link; give the folder itself")
    if not out.exists():
        return True
    if not out.is_dir():
        raise _refuse(out, "exists and is not a folder")
    try:
        names = {p.name for p in out.iterdir()}
    except OSError as exc:
        raise _refuse(out, f"cannot be read: {exc.strerror}") from None
    if not names:
        return True
    # Imported on use, not at module level: corral.verify loads the robots, the simulator's
    # file readers and SciPy, which every command importing this module would pay at start.
    from ..verify import MANIFEST, MANIFEST_FORMAT

    try:
        man = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        man = None
    if not isinstance(man, dict) or man.get("format") != MANIFEST_FORMAT:
        raise _refuse(out, "is a non-empty folder that corral did not write (no corral "
                           "manifest.json); choose a new or empty folder, nothing was written")
    files = man.get("files")
    listed = files if isinstance(files, dict) else {}
    foreign = sorted(names - set(listed) - {MANIFEST})
    if foreign:
        raise _refuse(out, f"holds files corral did not write ({', '.join(foreign[:5])}"
                           f"{' ...' if len(foreign) > 5 else ''}); move them away or choose "
                           "another folder, nothing was written")
    return True


@contextlib.contextmanager
def atomic_outdir(out: str | Path, *, command: str | None = None,
                  scenario: Scenario | None = None,
                  options: dict[str, Any] | None = None) -> Iterator[Path]:
    """Yield a fresh hidden folder next to ``out``; on success seal it with ``manifest.json``
    (:func:`corral.verify.write_manifest`) and put it in the place of ``out`` as a whole.

    An existing ``out`` (an empty folder, or a corral output folder holding only the files of
    its manifest) is replaced, not merged: no file of an earlier run survives. A non-empty
    folder that corral did not write, or that holds other files, is refused before anything
    is written (:class:`ScenarioError`, exit 2). On any exception (SIGTERM included, as
    ``corral.cli`` raises it) the temporary folder is removed and ``out`` is left as it was;
    a folder left behind by SIGKILL is hidden (``.NAME.tmp-*``) and has no complete manifest
    until its last file is written.

    Parameters
    ----------
    out : path
    command, scenario, options
        Recorded in the manifest (the sub-command, its scenario, its options).
    """
    out = Path(os.path.abspath(out))
    _replaceable(out)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=parent))
        open_to_umask(tmp, directory=True)  # it becomes the user's folder as it is
    except OSError as exc:
        raise ScenarioError(f"cannot write to {out}: {exc.strerror}") from None
    aside: Path | None = None
    try:
        yield tmp
        from ..verify import write_manifest  # on use: see _replaceable

        write_manifest(tmp, command=command, options=options, scenario=scenario)
        _replaceable(out)  # again: it may have changed while the command ran
        if out.exists():
            aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.replace(out, aside / "out")
        try:
            os.replace(tmp, out)
        except BaseException:
            if aside is not None and not out.exists():
                os.replace(aside / "out", out)
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if aside is not None:
            if not out.exists() and (aside / "out").exists():
                os.replace(aside / "out", out)  # interrupted between the two renames
            shutil.rmtree(aside, ignore_errors=True)


def options_of(args: Any) -> dict[str, Any]:
    """The options of a parsed command line (``argparse.Namespace``), for the manifest."""
    return {k: v for k, v in vars(args).items() if k not in ("func", "command")}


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
