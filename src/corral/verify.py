"""Independent verification of a run with exact geometry (METHOD.md section 8).

Nothing here uses the C-space, the cells or the controller: a trajectory is checked against the
scenario's polygons with the *true* rectangle of every state.

Dense checking
--------------
Samples are interpolated linearly in ``(x, y, θ, w, h)`` (θ unwrapped) with sub-steps of at most
``max_dt`` (s) and of at most ``resolution`` (m) in the displacement bound

    δ(s, s') = |Δc| + R |Δθ| + |Δw|/2 + |Δh|/2,   R = the largest half-diagonal of both ends,

which bounds how far any point of the true rectangle moves between two states of the segment
(``∂p/∂θ`` has length at most the half-diagonal, ``∂p/∂w`` at most 1/2). The distance to the
blocked region is 1-Lipschitz in δ, so between dense samples i and i+1 it is at least
``(f_i + f_{i+1} − δ_i) / 2``: the reported ``certified_min_clearance`` is a proved lower bound
over the whole piecewise-linear trajectory, not only at samples.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .control.config import control_config
from .errors import RunFileError
from .geometry.rect import clearance, rectangles
from .robots import read_robots_csv, verify_robots
from .scenario import Scenario

__all__ = ["Violation", "CheckReport", "RunFiles", "dense_trajectory", "check_trajectory",
           "check_robots", "nearest_blocker", "read_run", "verify_run", "CSV_HEADER",
           "MAX_SAMPLE_GAP"]

FloatArray = NDArray[np.float64]
CSV_HEADER = ("t", "x", "y", "theta", "w", "h", "cell")
#: The longest gap between samples that ``abstraction.csv`` promises, s.
MAX_SAMPLE_GAP = 0.05


@dataclass(frozen=True)
class Violation:
    """One violated requirement.

    Attributes
    ----------
    kind : str
        ``"clearance"`` (closer than the required clearance), ``"collision"`` (touching),
        ``"uncertified"`` (contact not excluded between dense samples), ``"shape"``,
        ``"sampling"``, ``"start"``, ``"goal"``, ``"cells"``, ``"summary"``.
    t : float or None
        Time, s.
    state : tuple of float or None
        ``(x, y, θ, w, h)``.
    where : str
        What is hit: ``"obstacle 3"`` (1-based, as in the scenario), ``"boundary"``, or "".
    value : float or None
        The offending number (a distance in m, a gap in s ...).
    message : str
    """

    kind: str
    t: float | None
    state: tuple[float, ...] | None
    where: str
    value: float | None
    message: str

    def __str__(self) -> str:
        parts = [self.kind]
        if self.t is not None:
            parts.append(f"t={self.t:.4f}s")
        if self.state is not None:
            parts.append("state=(" + ", ".join(f"{v:.4f}" for v in self.state) + ")")
        if self.where:
            parts.append(self.where)
        return " ".join(parts) + f": {self.message}"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t": self.t, "state": list(self.state) if self.state else None,
                "where": self.where, "value": self.value, "message": self.message}


@dataclass(frozen=True, eq=False)
class CheckReport:
    """The result of a check.

    Attributes
    ----------
    violations : tuple of Violation
    samples, dense_samples : int
    min_clearance : float
        Exact smallest distance (m) over the dense samples.
    certified_min_clearance : float
        Proved lower bound (m) over the whole interpolated trajectory.
    """

    violations: tuple[Violation, ...]
    samples: int
    dense_samples: int
    min_clearance: float
    certified_min_clearance: float
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations


def nearest_blocker(scenario: Scenario, state: FloatArray) -> tuple[str, float]:
    """Which obstacle (1-based) or the boundary is closest to the true rectangle, and how far
    (m; 0 when touching or overlapping)."""
    R = rectangles(np.asarray(state, float)[None, :])[0]
    ws = scenario.workspace
    best = ("boundary", 0.0 if not R.within(ws.boundary_polygon)
            else float(ws.boundary_polygon.exterior.distance(R)))
    for i, P in enumerate(ws.obstacle_polygons):
        d = float(P.distance(R))
        if d < best[1]:
            best = (f"obstacle {i + 1}", d)
    return best


def dense_trajectory(t: FloatArray, states: FloatArray, *, max_dt: float,
                     resolution: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Linear interpolation of ``states`` (n, 5) at times ``t`` (n,), see the module notes.

    Returns
    -------
    td : (N,) ndarray, s
    Sd : (N, 5) ndarray
        Dense states, θ unwrapped.
    delta : (N - 1,) ndarray
        Displacement bound δ (m) of every dense sub-step.
    """
    S = np.array(states, float)
    S[:, 2] = np.unwrap(S[:, 2])
    if len(S) == 1:
        return np.asarray(t, float), S, np.zeros(0)
    dS = np.diff(S, axis=0)
    hd = 0.5 * np.hypot(S[:, 3], S[:, 4])
    R = np.maximum(hd[:-1], hd[1:])
    seg = (np.hypot(dS[:, 0], dS[:, 1]) + R * np.abs(dS[:, 2]) + 0.5 * np.abs(dS[:, 3])
           + 0.5 * np.abs(dS[:, 4]))
    dt = np.diff(t)
    n = np.maximum(1, np.maximum(np.ceil(dt / max_dt), np.ceil(seg / resolution))).astype(int)
    idx = np.repeat(np.arange(len(dt)), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    td = np.concatenate([t[idx] + frac * dt[idx], [t[-1]]])
    Sd = np.vstack([S[idx] + frac[:, None] * dS[idx], S[-1:]])
    delta = np.repeat(seg / n, n)
    return td, Sd, delta


def check_trajectory(scenario: Scenario, t: ArrayLike, states: ArrayLike, *,
                     max_dt: float = 0.01, resolution: float | None = None,
                     max_gap: float | None = MAX_SAMPLE_GAP, max_report: int = 20
                     ) -> CheckReport:
    """Check a sampled trajectory with exact geometry.

    Parameters
    ----------
    scenario : Scenario
    t : (n,) array_like
        Non-decreasing times, s.
    states : (n, 5) array_like
        ``(x, y, θ, w, h)``.
    max_dt : float
        Longest dense sub-step, s.
    resolution : float, optional
        Longest dense sub-step in the displacement bound, m (default: a quarter of the
        required clearance, or ``1e-3`` of the scene size when the clearance is 0).
    max_gap : float or None
        Longest allowed gap between given samples, s (None: not checked).
    max_report : int
        At most this many violations of each kind are reported.
    """
    t = np.asarray(t, float)
    S = np.asarray(states, float)
    ws = scenario.workspace
    tol = scenario.tol
    m = ws.clearance
    if resolution is None:
        resolution = 0.25 * m if m > 0 else 1e-3 * ws.length_scale
    out: list[Violation] = []
    if max_gap is not None and len(t) > 1:
        gaps = np.diff(t)
        # slack: the rounding of the sample times themselves (a few units in the last place)
        slack = 4.0 * float(np.spacing(np.max(np.abs(t))))
        for i in np.flatnonzero(gaps > max_gap + slack)[:max_report]:
            out.append(Violation("sampling", float(t[i]), tuple(S[i]), "", float(gaps[i]),
                                 f"gap of {gaps[i]:.4g} s to the next sample (> {max_gap} s)"))
    td, Sd, delta = dense_trajectory(t, S, max_dt=max_dt, resolution=resolution)
    f = clearance(Sd, ws.blocked)
    bad = np.flatnonzero(f < m - tol.feas)
    # one violation per contiguous stretch of bad dense samples: its worst sample
    runs = np.split(bad, np.flatnonzero(np.diff(bad) > 1) + 1) if len(bad) else []
    for run in runs[:max_report]:
        i = int(run[np.argmin(f[run])])
        where, _ = nearest_blocker(scenario, Sd[i])
        kind = "collision" if f[i] <= 0 else "clearance"
        out.append(Violation(kind, float(td[i]), tuple(float(x) for x in Sd[i]), where,
                             float(f[i]), f"true rectangle is {f[i]:.6g} m from {where} "
                             f"(required clearance {m:g} m; violated from t={td[run[0]]:.4f} s "
                             f"to t={td[run[-1]]:.4f} s)"))
    if len(runs) > max_report:
        out.append(Violation("clearance", None, None, "", float(len(runs) - max_report),
                             f"{len(runs) - max_report} more stretches violate the clearance"))
    cert = (f[:-1] + f[1:] - delta) / 2 if len(f) > 1 else f
    if len(bad) == 0 and np.any(cert <= 0):
        i = int(np.argmin(cert))
        where, _ = nearest_blocker(scenario, Sd[i])
        out.append(Violation("uncertified", float(td[i]), tuple(float(x) for x in Sd[i]), where,
                             float(cert[i]), "contact between dense samples not excluded"))
    H, K = scenario.abstraction.shape_rows()
    shape_bad = np.flatnonzero(np.any(Sd[:, 3:5] @ H.T > K + tol.feas, axis=1))
    for i in shape_bad[:max_report]:
        out.append(Violation("shape", float(td[i]), tuple(float(x) for x in Sd[i]), "", None,
                             f"shape (w={Sd[i, 3]:.6g}, h={Sd[i, 4]:.6g}) violates the shape "
                             "constraints"))
    return CheckReport(violations=tuple(out), samples=len(t), dense_samples=len(td),
                       min_clearance=float(f.min()), certified_min_clearance=float(cert.min()))


@dataclass(frozen=True, eq=False)
class RunFiles:
    """The parsed files of a run folder."""

    t: FloatArray
    states: FloatArray
    cells: NDArray[np.intp]
    summary: dict[str, Any]
    plan: dict[str, Any]
    robots: FloatArray | None = None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFileError("file not found", source=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunFileError(f"not valid JSON: {exc}", source=str(path)) from None
    if not isinstance(data, dict):
        raise RunFileError("expected a JSON object", source=str(path))
    return data


def read_run(run_dir: str | Path) -> RunFiles:
    """Read ``abstraction.csv``, ``summary.json`` and ``plan.json`` of a run folder.

    Raises
    ------
    RunFileError
        Missing file, wrong header, non-numeric or non-finite value, decreasing time.
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFileError("run folder not found", source=str(d))
    path = d / "abstraction.csv"
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise RunFileError("file not found", source=str(path)) from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RunFileError(f"cannot read: {exc}", source=str(path)) from None
    if not rows or tuple(c.strip() for c in rows[0]) != CSV_HEADER:
        raise RunFileError(f"expected the header {','.join(CSV_HEADER)}", source=str(path),
                           key="line 1")
    body = rows[1:]
    if not body:
        raise RunFileError("no samples", source=str(path))
    vals = np.empty((len(body), 6))
    cells = np.empty(len(body), np.intp)
    for i, r in enumerate(body):
        if len(r) != len(CSV_HEADER):
            raise RunFileError(f"expected {len(CSV_HEADER)} fields, got {len(r)}",
                               source=str(path), key=f"line {i + 2}")
        try:
            vals[i] = [float(x) for x in r[:6]]
            cells[i] = int(r[6])
        except ValueError:
            raise RunFileError(f"not a number in {r!r}", source=str(path),
                               key=f"line {i + 2}") from None
    if not np.all(np.isfinite(vals)):
        i = int(np.flatnonzero(~np.all(np.isfinite(vals), axis=1))[0])
        raise RunFileError("non-finite value", source=str(path), key=f"line {i + 2}")
    dec = np.flatnonzero(np.diff(vals[:, 0]) < 0)
    if len(dec):
        raise RunFileError("time decreases", source=str(path), key=f"line {int(dec[0]) + 3}")
    robots = None
    rpath = d / "robots.csv"
    if rpath.exists():
        try:
            robots = read_robots_csv(rpath)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise RunFileError(f"cannot read: {exc}", source=str(rpath)) from None
    return RunFiles(t=vals[:, 0], states=vals[:, 1:6], cells=cells,
                    summary=_read_json(d / "summary.json"), plan=_read_json(d / "plan.json"),
                    robots=robots)


def _min_distance_per_time(rows: FloatArray) -> float:
    """Smallest centre-to-centre distance between two robots at one time over all times, m
    (``inf`` with fewer than two robots). A k-d tree per time: ``O(N log N)`` each."""
    best = math.inf
    R = rows[np.argsort(rows[:, 0], kind="stable")]
    _, start = np.unique(R[:, 0], return_index=True)  # first row of each time, in R
    bounds = np.r_[start, len(R)]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        P = R[lo:hi, 2:4]
        if len(P) >= 2:
            d, _ = cKDTree(P).query(P, k=2)
            best = min(best, float(d[:, 1].min()))
    return best


def check_robots(scenario: Scenario, t: ArrayLike, states: ArrayLike, rows: ArrayLike,
                 summary: dict[str, Any] | None = None) -> tuple[list[Violation], dict[str, Any]]:
    """Re-check the robots of a run (``robots.csv`` rows ``t, robot, x, y``) from the files.

    Every disc (radius ``scenario.group.radius``, m) must lie in the true rectangle at every
    sample (:func:`corral.robots.verify_robots`, GEOS on the rectangle polygon), and the
    summary's ``robots_inside``, ``min_robot_distance`` and ``max_robot_escape`` must be what
    the rows give. Overlapping discs (centre distance < 2 r) are reported in
    ``measured["warnings"]``: the method guarantees containment, not spacing.

    Returns
    -------
    violations : list of Violation
    measured : dict
        ``robots_inside``, ``min_robot_distance`` (m, ``None`` for one robot),
        ``max_robot_escape`` (m), ``robots`` (count) as re-measured from the rows, and
        ``warnings`` (list of str).
    """
    tol = scenario.tol
    radius = scenario.group.radius
    R = np.asarray(rows, dtype=float).reshape(-1, 4)
    T = np.asarray(t, dtype=float)
    S = np.asarray(states, dtype=float)
    out: list[Violation] = []
    escapes = []
    for rv in verify_robots(T, S, R, radius, tol=tol):
        if rv.kind == "escape":
            escapes.append(rv.amount)
            out.append(Violation("robot_escape", rv.t, None, f"robot {rv.robot}", rv.amount,
                                 rv.message))
        else:
            out.append(Violation("robots_rows", rv.t, None, "", rv.amount, rv.message))
    dmin = _min_distance_per_time(R) if len(R) else math.inf
    measured: dict[str, Any] = {
        "robots_inside": not escapes, "robots": int(len(np.unique(R[:, 1]))),
        "min_robot_distance": dmin if math.isfinite(dmin) else None,
        "max_robot_escape": max(escapes, default=0.0), "warnings": []}
    if dmin < 2 * radius - tol.feas:
        # Containment is the method's guarantee (METHOD.md 7); spacing is not: Lloyd coverage
        # and the transients from random initial positions can bring discs together, and a
        # shrinking rectangle compresses the group. Reported, not a violation.
        measured["warnings"].append(
            f"two robots' discs overlap: centre distance {dmin:.6g} m < 2 r = {2 * radius:g} m "
            "(the controllers guarantee containment, not spacing; docs/robots.md)")
    for key in ("robots_inside", "min_robot_distance", "max_robot_escape") if summary else ():
        if key not in summary:
            continue
        claimed, got = summary[key], measured[key]
        if key == "robots_inside":
            bad = bool(claimed) != got
        elif claimed is None or got is None:
            bad = (claimed is None) != (got is None)
        elif key == "max_robot_escape" and got == 0.0:
            # the rows are checked against tol.feas: a claimed escape below it is consistent
            bad = float(claimed) > tol.feas
        else:
            bad = abs(float(claimed) - float(got)) > tol.feas
        if bad:
            out.append(Violation("summary", None, None, "", None,
                                 f"summary {key} = {claimed} but robots.csv gives {got}"))
    return out, measured


def verify_run(scenario: Scenario, run_dir: str | Path, **kwargs: Any) -> CheckReport:
    """Re-verify a run folder written by ``corral run`` against ``scenario``.

    Checks :func:`check_trajectory` (exact clearance, densely; shapes; sampling), that the run
    starts at the scenario's start, that the cells in the CSV follow the plan's path and the
    summary's ``cells_visited``, and that a claimed ``reached_goal`` holds (final state within
    ``control.goal_tolerance`` of the goal, scaled metric).

    Raises
    ------
    RunFileError
        When a file is missing or garbled (nothing is then checked).
    """
    rf = read_run(run_dir)
    rep = check_trajectory(scenario, rf.t, rf.states, **kwargs)
    out = list(rep.violations)
    tol = scenario.tol
    cfg = control_config(scenario)
    s0 = scenario.start.as_array()
    d0 = rf.states[0] - s0
    d0[2] = math.remainder(d0[2], 2 * math.pi)
    if np.max(np.abs(d0)) > tol.feas:
        out.append(Violation("start", float(rf.t[0]), tuple(rf.states[0]), "", None,
                             "the run does not start at the scenario's start"))
    keep = np.r_[True, rf.cells[1:] != rf.cells[:-1]]
    seq = [int(c) for c in rf.cells[keep]]
    path = [int(p["cell"]) for p in rf.plan.get("path", []) if isinstance(p, dict)
            and "cell" in p]
    if path and seq != path:
        out.append(Violation("cells", None, None, "", None,
                             f"cells {seq} do not follow the planned path {path}"))
    claimed = rf.summary.get("cells_visited")
    if claimed is not None and list(claimed) != seq:
        out.append(Violation("summary", None, None, "", None,
                             f"summary cells_visited {claimed} differ from the CSV's {seq}"))
    if rf.summary.get("reached_goal"):
        g = scenario.goal.as_array()
        dg = rf.states[-1] - g
        dg[2] = cfg.theta_scale * math.remainder(dg[2], 2 * math.pi)
        err = float(np.linalg.norm(dg))
        if err > cfg.goal_tolerance + tol.feas:
            out.append(Violation("goal", float(rf.t[-1]), tuple(rf.states[-1]), "", err,
                                 f"reached_goal is claimed but the final state is {err:.4g} m "
                                 f"from the goal (tolerance {cfg.goal_tolerance:g} m)"))
    extra: dict[str, Any] = {"cells": seq}
    if rf.robots is not None:
        robot_viol, extra["robots"] = check_robots(scenario, rf.t, rf.states, rf.robots,
                                                   rf.summary)
        out.extend(robot_viol)
    elif "robots_inside" in rf.summary:
        out.append(Violation("summary", None, None, "", None,
                             "summary.json reports robots but robots.csv is missing"))
    return CheckReport(violations=tuple(out), samples=rep.samples,
                       dense_samples=rep.dense_samples, min_clearance=rep.min_clearance,
                       certified_min_clearance=rep.certified_min_clearance, extra=extra)
