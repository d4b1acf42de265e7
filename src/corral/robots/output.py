"""``robots.csv``, the robots' summary fields and an independent containment verifier.

``robots.csv`` has the header ``t,robot,x,y``: one row per sample time (those of the abstraction
trajectory) and robot (0-based), world frame, m; numbers written with 17 significant digits so
that they read back exactly. Differential-drive robots (``[group] kinematics = "unicycle"``)
add a column: ``t,robot,x,y,heading`` (heading φ in rad, world frame, counter-clockwise from
the x axis; ``x, y`` the axle centre, the disc's centre).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from ..errors import RunFileError
from ..geometry.angles import unwrap
from ..geometry.rect import rectangles
from ..limits import DEFAULT_LIMITS, Limits
from ..sim.output import check_run_file, read_csv_table
from ..tolerance import Tolerance
from .simulate import GroupRun

__all__ = [
    "CSV_HEADER",
    "CSV_HEADER_HEADING",
    "read_robots_headings",
    "RobotViolation",
    "robots_rows",
    "write_robots_csv",
    "read_robots_csv",
    "robots_summary",
    "verify_robots",
]

FloatArray = NDArray[np.float64]
CSV_HEADER = "t,robot,x,y"
CSV_HEADER_HEADING = "t,robot,x,y,heading"
_CHUNK = 200_000


def robots_rows(run: GroupRun) -> FloatArray:
    """``(n_t · N, 4)`` rows ``t, robot, x, y``, time-major; ``(n_t · N, 5)`` with ``heading``
    for differential-drive robots (``run.headings``)."""
    nt, n = run.positions.shape[:2]
    tt = np.repeat(np.asarray(run.t), n)
    jj = np.tile(np.arange(n, dtype=float), nt)
    P = np.asarray(run.positions).reshape(-1, 2)
    if run.headings is None:
        return np.column_stack([tt, jj, P])
    return np.column_stack([tt, jj, P, np.asarray(run.headings).reshape(-1)])


def write_robots_csv(path: str | Path, run: GroupRun) -> Path:
    """Write ``robots.csv`` (header ``t,robot,x,y``, or ``t,robot,x,y,heading`` for
    differential-drive robots) and return its path."""
    path = Path(path)
    rows = robots_rows(run)
    heading = rows.shape[1] == 5
    np.savetxt(path, rows, fmt=["%.17g", "%d", "%.17g", "%.17g"] + (["%.17g"] if heading else []),
               delimiter=",", header=CSV_HEADER_HEADING if heading else CSV_HEADER,
               comments="")
    return path


def read_robots_csv(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> FloatArray:
    """Read ``robots.csv`` back as ``(m, 4)`` rows ``t, robot, x, y`` (a ``heading`` column,
    of differential-drive robots, must hold finite numbers and is then dropped: containment and
    spacing are judged on the discs' centres; :func:`read_robots_headings` returns it).

    The file is refused above ``limits.max_input_bytes`` before it is read, and read by
    NumPy's chunked parser into one array (bounded memory: at most ``limits.max_samples``
    rows).

    Raises
    ------
    RunFileError
        (a ``ValueError``) When the file is missing, not a regular file, too big, has another
        header than ``t,robot,x,y`` or ``t,robot,x,y,heading``, a row of another length, a
        field that is not a number, a heading that is not finite, or more than
        ``limits.max_samples`` rows; the message names the line.
    """
    rows = read_robots_headings(path, limits=limits)
    return rows[:, :4] if rows.shape[1] == 5 else rows


def read_robots_headings(path: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> FloatArray:
    """``robots.csv`` as it is: ``(m, 4)`` rows, or ``(m, 5)`` with the ``heading`` column
    (rad) of differential-drive robots. Errors as :func:`read_robots_csv`."""
    path = Path(path)
    header = CSV_HEADER
    check_run_file(path, limits)
    try:
        with path.open(encoding="utf-8", errors="replace", newline="") as fh:
            if fh.readline(4096).strip().replace(" ", "") == CSV_HEADER_HEADING:
                header = CSV_HEADER_HEADING
    except OSError:
        pass  # read_csv_table reports it
    rows = read_csv_table(path, tuple(header.split(",")), limits=limits)
    if header == CSV_HEADER_HEADING and len(rows) and not np.isfinite(rows[:, 4]).all():
        i = int(np.flatnonzero(~np.isfinite(rows[:, 4]))[0])
        raise RunFileError(f"heading {rows[i, 4]!r} is not a finite number", source=str(path),
                           key=f"line {i + 2}")
    return rows


def robots_summary(run: GroupRun) -> dict[str, Any]:
    """Summary fields for the run's JSON output: ``robots_inside``, ``min_robot_distance``
    (centre-to-centre, m; ``None`` for one robot), ``max_robot_escape`` (m), plus the
    controller, N, radius, gain (1/s) and ``time_scale_margin`` (``None`` when infinite)."""
    return run.summary()


@dataclass(frozen=True)
class RobotViolation:
    """One problem found by :func:`verify_robots`.

    Attributes
    ----------
    kind : {"escape", "rows"}
        A disc outside the rectangle, or malformed rows.
    robot : int or None
    t : float or None
        Time of the worst sample, s.
    amount : float
        Worst penetration, m (escape); number of bad rows (rows).
    message : str
    """

    kind: str
    robot: int | None
    t: float | None
    amount: float
    message: str

    def __str__(self) -> str:
        return self.message


def _as_rows(rows: ArrayLike | Iterable[Mapping[str, Any]]) -> FloatArray:
    if isinstance(rows, np.ndarray):
        return np.asarray(rows, dtype=float).reshape(-1, 4)
    # ArrayLike admits scalars, which list() refuses (a TypeError, as before the annotation)
    items: list[Any] = list(rows)  # type: ignore[arg-type]
    if items and isinstance(items[0], Mapping):
        return np.array([[float(r["t"]), float(r["robot"]), float(r["x"]), float(r["y"])]
                         for r in items], dtype=np.float64).reshape(-1, 4)
    return np.asarray(items, dtype=np.float64).reshape(-1, 4)


def verify_robots(states_t: ArrayLike, states: ArrayLike,
                  robots_csv_rows: ArrayLike | Iterable[Mapping[str, Any]], radius: float,
                  *, tol: Tolerance) -> list[RobotViolation]:
    """Re-check from the outputs alone that every robot disc lies in the true rectangle.

    Independent of the simulation's local-frame arithmetic: the rectangle at each row's time
    is built as a polygon (linear interpolation of ``states``, θ unwrapped; exact at the sample
    times) and GEOS decides whether the centre is inside and how far it is from the
    rectangle's boundary. A disc is inside iff its centre is inside and at distance ≥ r from
    the boundary.

    Parameters
    ----------
    states_t : (n,) array_like
        Abstraction sample times, s.
    states : (n, 5) array_like
        Abstraction states.
    robots_csv_rows : (m, 4) array_like, or iterable of mappings with keys t, robot, x, y
        E.g. :func:`read_robots_csv` or ``csv.DictReader`` rows.
    radius : float
        Robot radius, m.
    tol : Tolerance
        Penetrations up to ``tol.feas`` are accepted.

    Returns
    -------
    list of RobotViolation
        At most one ``escape`` per robot (its worst sample, with the count of bad samples),
        plus ``rows`` problems (non-finite values, times outside the trajectory, a time with
        a different set of robots than the first); empty when all is well.
    """
    T = np.asarray(states_t, dtype=float)
    S = np.array(states, dtype=float)
    S[:, 2] = unwrap(S[:, 2])
    R = _as_rows(robots_csv_rows)
    out: list[RobotViolation] = []
    bad = ~np.all(np.isfinite(R), axis=1)
    if np.any(bad):
        out.append(RobotViolation("rows", None, None, float(bad.sum()),
                                  f"{int(bad.sum())} rows with non-finite values"))
    R = R[~bad]
    if R.size == 0:
        return [*out, RobotViolation("rows", None, None, 0.0, "no robot rows")]
    outside_t = (R[:, 0] < T[0]) | (R[:, 0] > T[-1])
    if np.any(outside_t):
        out.append(RobotViolation("rows", None, None, float(outside_t.sum()),
                                  f"{int(outside_t.sum())} rows at times outside the trajectory "
                                  f"[{T[0]:g}, {T[-1]:g}]"))
        R = R[~outside_t]
    ut, inv = np.unique(R[:, 0], return_inverse=True)
    ids = R[:, 1].astype(np.int64)
    counts = np.bincount(inv)
    first = np.sort(ids[inv == 0])
    same = counts == first.size
    if np.all(same):
        order = np.lexsort((ids, inv))
        same = np.all(ids[order].reshape(ut.size, -1) == first[None, :], axis=1)
    if not np.all(same):
        out.append(RobotViolation("rows", None, None, float((~same).sum()),
                                  f"{int((~same).sum())} times have a different set of robots "
                                  "than the first time"))
    St = np.column_stack([np.interp(ut, T, S[:, i]) for i in range(5)])
    rects = rectangles(St)
    rings = shapely.get_exterior_ring(rects)
    esc = np.empty(R.shape[0])
    for lo in range(0, R.shape[0], _CHUNK):  # bounded memory for millions of rows
        sl = slice(lo, lo + _CHUNK)
        x, y, k = R[sl, 2], R[sl, 3], inv[sl]
        pts = shapely.points(R[sl, 2:4])
        inside = shapely.contains_xy(rects[k], x, y) | shapely.intersects(rings[k], pts)
        dist = shapely.distance(rings[k], pts)
        esc[sl] = np.maximum(np.where(inside, radius - dist, radius + dist), 0.0)
    viol = esc > tol.feas
    if np.any(viol):
        robots = np.unique(ids[viol])
        for j in robots:  # one report per offending robot, not per row
            sel = np.flatnonzero(viol & (ids == j))
            w = sel[np.argmax(esc[sel])]
            out.append(RobotViolation(
                "escape", int(j), float(R[w, 0]), float(esc[w]),
                f"robot {int(j)} leaves the rectangle by {esc[w]:.3g} m at t={R[w, 0]:g} "
                f"({sel.size} samples outside)"))
    return out
