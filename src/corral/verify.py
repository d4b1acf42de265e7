"""Independent verification of a run with exact geometry (METHOD.md section 8).

Nothing here uses the C-space, the cells or the controller: a trajectory is checked against the
scenario's polygons with the *true* rectangle of every state, and every claim of a run folder's
``summary.json`` and ``plan.json`` that its files can re-derive is re-derived
(:func:`check_claims`; the list is in docs/outputs.md).

Angles
------
θ is read as a real angle: every θ is first reduced to ``(−π, π]`` with ``atan2(sin θ, cos θ)``
(the sine and cosine of a double are computed with exact argument reduction, so θ = 10¹⁷ is
the angle it really is) and the reduced sequence is unwrapped. A change of more than π between
two samples of the file is reported (``sampling``): the motion between them is ambiguous.

Dense checking
--------------
Samples are interpolated linearly in ``(x, y, θ, w, h)`` with sub-steps of at most ``max_dt``
(s) and of at most ``resolution`` (m) in the displacement bound

    δ(s, s') = |Δc| + R |Δθ| + |Δw|/2 + |Δh|/2,   R = the largest half-diagonal of both ends,

which bounds how far any point of the true rectangle moves between two states of the segment
(``∂p/∂θ`` has length at most the half-diagonal, ``∂p/∂w`` at most 1/2). The distance to the
blocked region is 1-Lipschitz in δ, so between dense samples i and i+1 it is at least
``(f_i + f_{i+1} − δ_i) / 2``: the reported ``certified_min_clearance`` is a proved lower bound
over the whole piecewise-linear trajectory, not only at samples.

The distance ``f`` of a rectangle is its exact distance to the obstacles and to the outside of
the boundary at any distance: a rectangle that does not touch the boundary ring lies wholly
inside or wholly outside it, and one whose centre is outside gets ``f = 0`` (the padded frame of
:func:`corral.geometry.rect.blocked_region` alone would miss a rectangle beyond the frame).

The given samples are checked first (clearance, shape rows); a segment with a violating end is
cut into at most :data:`BAD_SEGMENT_STEPS` sub-steps (the violation is certain already, and a
forged end far away or 10⁷ m wide would need astronomically many; the certified bound stays a
proved bound, with the longer sub-steps' δ). The dense samples are made and measured in chunks
of :data:`DENSE_CHUNK` (bounded memory); more than ``Limits.max_samples`` of them are refused.
Shape rows are checked at the samples only: the shape set is convex, so a segment between two
allowed shapes stays allowed.

Run folders
-----------
Every folder corral writes carries ``manifest.json`` (:func:`write_manifest`): the command, the
scenario, every file with its size and SHA-256, and ``complete: true`` written last.
:func:`verify_run` refuses (:class:`~corral.errors.RunFileError`, exit 2) a folder whose
manifest is missing, incomplete or does not match the files (:func:`check_manifest`).
"""

from __future__ import annotations

import datetime
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from .control.config import ControlConfig, control_config
from .errors import RunFileError, ScenarioError
from .fileio import atomic_file
from .geometry.angles import offset_near, reduce_exact, remainder_offset, unwrap
from .geometry.rect import rectangles
from .limits import DEFAULT_LIMITS, Limits
from .robots import read_robots_csv, verify_robots
from .scenario import Scenario
from .sim.output import CSV_HEADER, check_run_file, read_csv_table

__all__ = ["Violation", "CheckReport", "RunFiles", "dense_trajectory", "check_trajectory",
           "check_robots", "check_claims", "nearest_blocker", "read_run", "verify_run",
           "reduce_angles", "write_manifest", "add_to_manifest", "adopt_file", "check_manifest",
           "file_digest", "CSV_HEADER", "DEFAULT_MAX_DT", "DENSE_CHUNK", "BAD_SEGMENT_STEPS",
           "MANIFEST", "MANIFEST_FORMAT", "MANIFEST_VERSION",
           "SUMMARY_UNCHECKED", "PLAN_UNCHECKED"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
#: Longest dense sub-step of ``corral run``'s own check and of ``corral check``, s.
DEFAULT_MAX_DT = 0.01
#: Dense samples made and measured at once (bounded memory: a few tens of MB).
DENSE_CHUNK = 1 << 16
#: Most sub-steps of a segment with a violating end (the violation is certain; these only
#: show where it starts and ends).
BAD_SEGMENT_STEPS = 256
#: The manifest's file name, its ``format`` and ``version``.
MANIFEST = "manifest.json"
MANIFEST_FORMAT = "corral-outputs"
MANIFEST_VERSION = 1
_HASH_BLOCK = 1 << 20
_DATA_SUFFIXES = (".csv", ".json")
#: Relative slack (dimensionless) of the checks that recompute a number the run wrote (a
#: speed bound times Δt, a path cost, a sum of time bounds): the rounding of a sum of many
#: floating-point terms. Numerical; geometric slack is ``tol.feas`` on top.
REL_RECOMPUTE = 1e-9

#: summary.json claims no file can re-derive: key → what of it is not re-derived. Reported by
#: ``corral check`` (when present), not trusted.
SUMMARY_UNCHECKED = {
    "steps": "RK4 steps", "sim_seconds": "wall time", "gain": "the robot controller's gain",
    "time_scale_margin": "the robot controller's margin",
    "transitions": "the jumps: velocities are not written (t, from, to are re-derived)",
    "max_velocity_jump_unblended": "with blending; without, it is the largest jump",
    "controller": "which one ran; only that it is one of corral's"}
#: plan.json claims no file can re-derive without rebuilding the C-space.
PLAN_UNCHECKED = {
    "obstacle_pieces": "", "build_seconds": "", "cspace_file": "", "complete": "", "lazy": "",
    "goal_cells": "which cells hold the goal; only that the path's last cell is one",
    "path": "exit_center; cells, slices, districts and each sample's θ are re-derived",
    "fields": "eps, rho, r_exit, exit_time_bound; cells, kinds, edge kinds and the sum "
              "(time_bound) are re-derived",
    "cost": "with metric costs", "districts": "with automatic districts; only the range",
    "reachable_cells": "only the range", "coverage": "", "coverage_detail": ""}
_SUMMARY_KNOWN = {
    "name", "reached_goal", "stop_reason", "duration", "min_clearance",
    "certified_min_clearance", "required_clearance", "violations", "cells_visited",
    "planned_route", "max_velocity_jump", "max_velocity_jump_unblended", "blend", "transitions",
    "final_distance", "samples", "dense_samples", "steps", "sim_seconds", "plan_seconds",
    "time_bound", "seed", "controller", "robots", "radius", "robots_inside",
    "min_robot_distance", "max_robot_escape", "gain", "time_scale_margin", "check_max_dt",
    "max_time"}
_PLAN_KNOWN = {
    "name", "status", "cells", "cells_per_slice", "edges", "lateral_edges", "rotational_edges",
    "slices", "districts", "obstacle_pieces", "build_seconds", "cspace_hash", "cspace_file",
    "plan_seconds", "complete", "lazy", "cost", "start_cell", "goal_cells", "path", "rotations",
    "districts_visited", "reachable_cells", "control", "fields", "seed", "coverage",
    "coverage_detail", "group"}
#: [control] keys that ``corral run`` may override on its command line (--speed, --blend).
_CONTROL_OVERRIDABLE = ("speed", "blend")


@dataclass(frozen=True)
class Violation:
    """One violated requirement.

    Attributes
    ----------
    kind : str
        ``"clearance"`` (closer than the required clearance), ``"collision"`` (touching),
        ``"uncertified"`` (contact not excluded between dense samples), ``"shape"``,
        ``"sampling"``, ``"speed"``, ``"start"``, ``"goal"``, ``"cells"``, ``"summary"``
        (a claim of summary.json), ``"plan"`` (a claim of plan.json), ``"robot_escape"``,
        ``"robots_rows"``.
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
    extra : dict
        :func:`check_trajectory`: ``max_dt``, ``resolution`` (m), ``max_gap`` (s),
        ``min_clearance_at`` (``t``, s, and ``state`` of the dense sample at
        ``min_clearance``; θ reduced and unwrapped),
        ``coarse_segments`` (an end violates: at most :data:`BAD_SEGMENT_STEPS` sub-steps).
        :func:`verify_run` adds
        ``cells``, ``robots`` (see :func:`check_robots`), ``checked`` / ``unchecked`` /
        ``unknown`` (the claims re-derived, those no file can re-derive, and keys corral does
        not write), ``warnings`` and ``manifest``.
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


def reduce_angles(theta: ArrayLike) -> FloatArray:
    """Angles (rad) reduced to ``(−π, π]`` exactly: ``atan2(sin θ, cos θ)`` (NumPy's sine and
    cosine reduce the argument exactly, unlike ``θ mod fl(2π)``, which is off by
    ``θ/2π · (2π − fl(2π))`` — radians for θ ≈ 10¹⁷); :func:`corral.geometry.angles.reduce_exact`.
    """
    return reduce_exact(theta)


def _angle_diff(a: float, b: float) -> float:
    """``a − b`` as an angle in ``[−π, π]`` (rad), exact for any finite a, b."""
    ra, rb = reduce_angles(np.array([a, b]))
    return float(remainder_offset(float(ra), float(rb)))


def _as_states(states: ArrayLike) -> FloatArray:
    """The states with θ reduced and unwrapped (a copy)."""
    S = np.array(states, dtype=float).reshape(-1, 5)
    if len(S):
        S[:, 2] = unwrap(reduce_exact(S[:, 2]))
    return S


def nearest_blocker(scenario: Scenario, state: FloatArray) -> tuple[str, float]:
    """Which obstacle (1-based) or the boundary is closest to the true rectangle, and how far
    (m; 0 when touching or overlapping, and for the boundary when the rectangle is not inside
    it, at any distance)."""
    R = rectangles(np.asarray(state, float)[None, :])[0]
    ws = scenario.workspace
    best = ("boundary", 0.0 if not R.within(ws.boundary_polygon)
            else float(ws.boundary_polygon.exterior.distance(R)))
    for i, P in enumerate(ws.obstacle_polygons):
        d = float(P.distance(R))
        if d < best[1]:
            best = (f"obstacle {i + 1}", d)
    return best


def _clearance(S: FloatArray, scenario: Scenario) -> FloatArray:
    """Exact distance (m) of each true rectangle (states ``S``, (n, 5)) to the obstacles and
    the outside of the boundary, at any distance from it; in chunks."""
    ws = scenario.workspace
    blocked = ws.blocked
    boundary = ws.boundary_polygon
    shapely.prepare(boundary)
    out = np.empty(len(S))
    for lo in range(0, len(S), DENSE_CHUNK):
        part = S[lo:lo + DENSE_CHUNK]
        f = np.asarray(shapely.distance(rectangles(part), blocked), dtype=float)
        # f > 0: the rectangle misses the boundary ring, so it is wholly inside the boundary
        # or wholly outside; its centre tells which (outside: it is in the blocked region)
        f[~shapely.contains_xy(boundary, part[:, 0], part[:, 1])] = 0.0
        out[lo:lo + DENSE_CHUNK] = np.where(np.isnan(f), 0.0, f)
    return out


def _shape_bad(scenario: Scenario, S: FloatArray) -> NDArray[np.bool_]:
    H, K = scenario.abstraction.shape_rows()
    tol = scenario.tol
    out = np.empty(len(S), dtype=bool)
    for lo in range(0, len(S), DENSE_CHUNK):
        part = S[lo:lo + DENSE_CHUNK, 3:5]
        out[lo:lo + DENSE_CHUNK] = np.any(part @ H.T > K + tol.feas, axis=1)
    return out


@dataclass(frozen=True, eq=False)
class _Dense:
    """Where the dense samples come from: segment ``s`` of the (padded) samples is cut into
    ``n[s]`` sub-steps; dense sample ``j`` is sub-step ``j − start[s]`` of segment ``s``; the
    last dense sample is the last sample (a padded segment of one sub-step)."""

    t: FloatArray
    S: FloatArray
    dt: FloatArray
    dS: FloatArray
    seg: FloatArray
    n: NDArray[np.int64]
    start: NDArray[np.int64]
    total: int

    def points(self, j0: int, j1: int) -> tuple[FloatArray, FloatArray, NDArray[np.intp],
                                                 NDArray[np.int64]]:
        """Dense samples ``j0 <= j < j1``: times, states, segment and sub-step of each."""
        j = np.arange(j0, j1, dtype=np.int64)
        s = np.searchsorted(self.start, j, side="right") - 1
        k = j - self.start[s]
        frac = k / self.n[s]
        td = self.t[s] + frac * self.dt[s]
        Sd = self.S[s] + frac[:, None] * self.dS[s]
        return td, Sd, s, k


def _dense_plan(t: FloatArray, S: FloatArray, *, max_dt: float, resolution: float,
                skip: NDArray[np.bool_] | None, limits: Limits) -> _Dense:
    nseg = len(t) - 1
    dS = np.diff(S, axis=0)
    hd = 0.5 * np.hypot(S[:, 3], S[:, 4])
    R = np.maximum(hd[:-1], hd[1:])
    with np.errstate(over="ignore", invalid="ignore"):
        seg = (np.hypot(dS[:, 0], dS[:, 1]) + R * np.abs(dS[:, 2]) + 0.5 * np.abs(dS[:, 3])
               + 0.5 * np.abs(dS[:, 4]))
        dt = np.diff(t)
        nf = np.maximum(1.0, np.maximum(np.ceil(dt / max_dt), np.ceil(seg / resolution)))
    if skip is not None:
        nf[skip] = np.minimum(nf[skip], BAD_SEGMENT_STEPS)
    nf[~np.isfinite(nf)] = np.inf
    total = float(nf.sum()) + 1.0
    if total > limits.max_samples:
        worst = int(np.argmax(nf)) if nseg else 0
        raise RunFileError(
            f"checking needs {total:.3g} dense samples, more than Limits.max_samples = "
            f"{limits.max_samples} (the largest segment, from t={t[worst]:.6g} s, needs "
            f"{nf[worst]:.3g}: it moves {seg[worst]:.6g} m in {dt[worst]:.6g} s)",
            key="abstraction.csv")
    n = np.r_[nf.astype(np.int64), 1]
    start = np.r_[0, np.cumsum(n)[:-1]].astype(np.int64)
    return _Dense(t=t, S=S, dt=np.r_[dt, 0.0], dS=np.vstack([dS, np.zeros((1, 5))]),
                  seg=np.r_[seg, 0.0], n=n, start=start, total=int(start[-1]) + 1)


def dense_trajectory(t: ArrayLike, states: ArrayLike, *, max_dt: float, resolution: float,
                     limits: Limits = DEFAULT_LIMITS
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Linear interpolation of ``states`` (n, 5) at times ``t`` (n,), see the module notes.

    Returns
    -------
    td : (N,) ndarray, s
    Sd : (N, 5) ndarray
        Dense states, θ reduced and unwrapped.
    delta : (N - 1,) ndarray
        Displacement bound δ (m) of every dense sub-step.

    Raises
    ------
    RunFileError
        When N would exceed ``limits.max_samples``.
    """
    T = np.asarray(t, float)
    S = _as_states(states)
    _check_steps(max_dt, resolution)
    if len(S) == 1:
        return T.copy(), S, np.zeros(0)
    plan = _dense_plan(T, S, max_dt=max_dt, resolution=resolution, skip=None, limits=limits)
    td, Sd, s, _ = plan.points(0, plan.total)
    delta = (plan.seg[s] / plan.n[s])[:-1]
    return td, Sd, delta


def _check_steps(max_dt: float, resolution: float | None) -> None:
    for name, v in (("max_dt", max_dt), ("resolution", resolution)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating) or not v > 0:
            raise ScenarioError(f"must be a number > 0, got {v!r}", key=name)


@dataclass
class _Stretch:
    """A contiguous stretch of dense samples closer than the clearance."""

    lo: int
    hi: int
    t_lo: float
    t_hi: float
    worst: float
    t_worst: float
    s_worst: tuple[float, ...]


def check_trajectory(scenario: Scenario, t: ArrayLike, states: ArrayLike, *,
                     max_dt: float = DEFAULT_MAX_DT, resolution: float | None = None,
                     max_gap: float | str | None = "sample_dt", max_report: int = 20,
                     limits: Limits = DEFAULT_LIMITS) -> CheckReport:
    """Check a sampled trajectory with exact geometry.

    Parameters
    ----------
    scenario : Scenario
    t : (n,) array_like
        Non-decreasing finite times, s.
    states : (n, 5) array_like
        Finite ``(x, y, θ, w, h)``.
    max_dt : float
        Longest dense sub-step, s (> 0; ``inf``: no time bound).
    resolution : float, optional
        Longest dense sub-step in the displacement bound, m (default: a quarter of the
        required clearance, or ``1e-3`` of the scene size when the clearance is 0).
    max_gap : float, "sample_dt" or None
        Longest allowed gap between given samples, s: ``"sample_dt"`` (default) the scenario's
        ``[control] sample_dt``; None: not checked.
    max_report : int
        At most this many violations of each kind are reported.
    limits : Limits
        ``max_samples`` bounds the dense samples.

    Raises
    ------
    ScenarioError
        ``max_dt`` or ``resolution`` not > 0 (NaN included).
    ValueError
        Times and states of different lengths, non-finite or decreasing.
    RunFileError
        The check would need more than ``limits.max_samples`` dense samples.
    """
    _check_steps(max_dt, resolution)
    T = np.asarray(t, float).reshape(-1)
    S0 = np.asarray(states, float)
    if S0.ndim != 2 or S0.shape[1] != 5 or len(S0) != len(T) or len(T) == 0:
        raise ValueError(f"expected n times and (n, 5) states, got {T.shape} and {S0.shape}")
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(S0))):
        raise ValueError("times and states must be finite")
    if np.any(np.diff(T) < 0):
        raise ValueError("times must not decrease")
    ws = scenario.workspace
    tol = scenario.tol
    m = ws.clearance
    if resolution is None:
        resolution = 0.25 * m if m > 0 else 1e-3 * ws.length_scale
    if isinstance(max_gap, str):
        if max_gap != "sample_dt":
            raise ValueError(f"max_gap must be a number, 'sample_dt' or None, got {max_gap!r}")
        max_gap = control_config(scenario).sample_dt
    out: list[Violation] = []
    if max_gap is not None and len(T) > 1:
        gaps = np.diff(T)
        # slack: the rounding of the sample times themselves (a few units in the last place)
        slack = 4.0 * float(np.spacing(np.max(np.abs(T))))
        for i in np.flatnonzero(gaps > max_gap + slack)[:max_report]:
            out.append(Violation("sampling", float(T[i]), tuple(S0[i]), "", float(gaps[i]),
                                 f"gap of {gaps[i]:.4g} s to the next sample (> {max_gap:g} s, "
                                 "the scenario's [control] sample_dt)"))
    with np.errstate(over="ignore", invalid="ignore"):
        jump = np.abs(np.diff(S0[:, 2]))
    for i in np.flatnonzero(~(jump <= math.pi))[:max_report]:
        out.append(Violation("sampling", float(T[i]), tuple(S0[i]), "", float(jump[i]),
                             f"θ changes by {jump[i]:.6g} rad to the next sample (more than π: "
                             "the rotation between them is ambiguous; checked as the shorter "
                             "one)"))
    S = _as_states(S0)
    f_s = _clearance(S, scenario)
    shape_bad = _shape_bad(scenario, S)
    bad_s = (f_s < m - tol.feas) | shape_bad
    skip = bad_s[:-1] | bad_s[1:]
    plan = _dense_plan(T, S, max_dt=max_dt, resolution=resolution, skip=skip, limits=limits)
    stretches: list[_Stretch] = []
    n_stretches = 0
    cur: _Stretch | None = None
    fmin, f_at = math.inf, (float(T[0]), tuple(float(x) for x in S[0]))
    cmin, c_at = math.inf, (float(T[0]), tuple(float(x) for x in S[0]))
    prev: tuple[float, float, float, tuple[float, ...]] | None = None  # f, δ, t, state
    for j0 in range(0, plan.total, DENSE_CHUNK):
        j1 = min(plan.total, j0 + DENSE_CHUNK)
        td, Sd, s, k = plan.points(j0, j1)
        f = np.empty(len(td))
        at = k == 0
        f[at] = f_s[s[at]]
        if np.any(~at):
            f[~at] = _clearance(Sd[~at], scenario)
        delta = plan.seg[s] / plan.n[s]
        i = int(np.argmin(f))
        if f[i] < fmin:
            fmin, f_at = float(f[i]), (float(td[i]), tuple(float(x) for x in Sd[i]))
        # certified bound between consecutive dense samples (across the chunk border too)
        if prev is not None:
            c = (prev[0] + f[0] - prev[1]) / 2
            if c < cmin:
                cmin, c_at = c, (prev[2], prev[3])
        if len(f) > 1:
            cert = (f[:-1] + f[1:] - delta[:-1]) / 2
            i = int(np.argmin(cert))
            if cert[i] < cmin:
                cmin, c_at = float(cert[i]), (float(td[i]), tuple(float(x) for x in Sd[i]))
        prev = (float(f[-1]), float(delta[-1]), float(td[-1]), tuple(float(x) for x in Sd[-1]))
        bad = np.flatnonzero(f < m - tol.feas)
        for run in np.split(bad, np.flatnonzero(np.diff(bad) > 1) + 1) if len(bad) else []:
            w = int(run[np.argmin(f[run])])
            lo, hi = int(run[0]) + j0, int(run[-1]) + j0
            if cur is not None and lo == cur.hi + 1:
                cur.hi, cur.t_hi = hi, float(td[run[-1]])
                if f[w] < cur.worst:
                    cur.worst, cur.t_worst = float(f[w]), float(td[w])
                    cur.s_worst = tuple(float(x) for x in Sd[w])
                continue
            if cur is not None:
                n_stretches += 1
                if len(stretches) < max_report:
                    stretches.append(cur)
            cur = _Stretch(lo, hi, float(td[run[0]]), float(td[run[-1]]), float(f[w]),
                           float(td[w]), tuple(float(x) for x in Sd[w]))
    if cur is not None:
        n_stretches += 1
        if len(stretches) < max_report:
            stretches.append(cur)
    if plan.total == 1:
        cmin = fmin
    for st in stretches:
        where, _ = nearest_blocker(scenario, np.array(st.s_worst))
        kind = "collision" if st.worst <= 0 else "clearance"
        out.append(Violation(kind, st.t_worst, st.s_worst, where, st.worst,
                             f"true rectangle is {st.worst:.6g} m from {where} "
                             f"(required clearance {m:g} m; violated from t={st.t_lo:.4f} s "
                             f"to t={st.t_hi:.4f} s)"))
    if n_stretches > len(stretches):
        more = n_stretches - len(stretches)
        out.append(Violation("clearance", None, None, "", float(more),
                             f"{more} more stretches violate the clearance"))
    if n_stretches == 0 and cmin <= 0:
        where, _ = nearest_blocker(scenario, np.array(c_at[1]))
        out.append(Violation("uncertified", c_at[0], c_at[1], where, cmin,
                             "contact between dense samples not excluded"))
    for i in np.flatnonzero(shape_bad)[:max_report]:
        out.append(Violation("shape", float(T[i]), tuple(float(x) for x in S0[i]), "", None,
                             f"shape (w={S0[i, 3]:.6g}, h={S0[i, 4]:.6g}) violates the shape "
                             "constraints"))
    extra = {"max_dt": max_dt, "resolution": resolution, "max_gap": max_gap,
             "coarse_segments": int(skip.sum()),
             "min_clearance_at": {"t": f_at[0], "state": list(f_at[1])}}
    return CheckReport(violations=tuple(out), samples=len(T), dense_samples=plan.total,
                       min_clearance=fmin, certified_min_clearance=float(cmin), extra=extra)


# --------------------------------------------------------------------------------------------
# manifests


def file_digest(path: str | Path) -> tuple[int, str]:
    """Size (bytes) and SHA-256 (hex) of a file, read in blocks (bounded memory)."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as fh:
        while block := fh.read(_HASH_BLOCK):
            h.update(block)
            n += len(block)
    return n, h.hexdigest()


def _corral_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("corral")
    except PackageNotFoundError:  # pragma: no cover - a source tree without install
        return "unknown"


def _scenario_record(scenario: Scenario | None) -> dict[str, Any] | None:
    if scenario is None:
        return None
    rec: dict[str, Any] = {"name": scenario.name, "source": scenario.source,
                           "sha256": None, "cspace_hash": scenario.cspace_hash}
    if scenario.source:
        try:
            rec["sha256"] = file_digest(scenario.source)[1]
        except OSError:
            pass
    return rec


def write_manifest(folder: str | Path, *, command: str | None = None,
                   options: dict[str, Any] | None = None,
                   scenario: Scenario | None = None) -> Path:
    """Write ``folder/manifest.json`` listing every file of ``folder`` (name, bytes, SHA-256);
    call it after every other file is written. ``complete: true`` is its last key, and the
    file itself appears at once (written aside, synced, renamed).

    Parameters
    ----------
    folder : path
    command : str, optional
        The corral sub-command that wrote the folder (``"run"``, ``"plan"`` ...).
    options : dict, optional
        Its options (JSON values; others are written as their ``str``).
    scenario : Scenario, optional
        Recorded as name, source path, SHA-256 of the source file and ``cspace_hash``.

    Raises
    ------
    OSError
        When the folder holds a sub-folder (corral writes none) or cannot be written.
    """
    d = Path(folder)
    files: dict[str, dict[str, Any]] = {}
    for p in sorted(d.iterdir()):
        if p.name == MANIFEST:
            continue
        if not p.is_file() or p.is_symlink():
            raise IsADirectoryError(f"{p}: corral output folders hold plain files only")
        size, digest = file_digest(p)
        with open(p, "rb") as fh:
            os.fsync(fh.fileno())
        files[p.name] = {"bytes": size, "sha256": digest}
    data = {"format": MANIFEST_FORMAT, "version": MANIFEST_VERSION,
            "corral_version": _corral_version(), "command": command,
            "options": _plain_options(options),
            "scenario": _scenario_record(scenario),
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "files": files, "complete": True}
    return _write_manifest_file(d, data)


def add_to_manifest(folder: str | Path, name: str) -> Path:
    """Record the file ``folder/name``, written after the folder was sealed (e.g. ``corral
    view``'s page), in the folder's complete manifest, so that ``corral check`` and a later
    ``corral run --out folder`` know it as corral's.

    Raises
    ------
    RunFileError
        When the folder has no complete corral manifest (nothing is then changed).
    """
    d = Path(folder)
    man = _read_json(d / MANIFEST)
    if man.get("format") != MANIFEST_FORMAT or man.get("complete") is not True \
            or not isinstance(man.get("files"), dict):
        raise RunFileError("no complete corral manifest to add to", source=str(d / MANIFEST))
    size, digest = file_digest(d / name)
    files = dict(man["files"])
    files[name] = {"bytes": size, "sha256": digest}
    man = {k: v for k, v in man.items() if k != "complete"}
    man["files"] = files
    man["complete"] = True
    return _write_manifest_file(d, man)


def _write_manifest_file(d: Path, data: dict[str, Any]) -> Path:
    with atomic_file(d / MANIFEST) as fh:
        fh.write((json.dumps(data, indent=2) + "\n").encode())
    return d / MANIFEST


def adopt_file(folder: str | Path, path: str | Path) -> Path:
    """A file just written by corral (``view.html``, a check figure): when it lies in
    ``folder``, a sealed corral folder, record it in the manifest (:func:`add_to_manifest`);
    if that fails, remove the file again, so the folder stays as its manifest says."""
    path = Path(path)
    if path.resolve().parent == Path(folder).resolve():
        try:
            add_to_manifest(folder, path.name)
        except BaseException:
            path.unlink(missing_ok=True)
            raise
    return path


def _plain_options(options: dict[str, Any] | None) -> dict[str, Any] | None:
    if options is None:
        return None
    out: dict[str, Any] = {}
    for k, v in options.items():
        if v is None or isinstance(v, bool | int | str) or (
                isinstance(v, float) and math.isfinite(v)):
            out[str(k)] = v
        elif not callable(v):
            out[str(k)] = str(v)
    return out


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _depth(x: Any, limit: int) -> int:
    """Nesting depth of lists and dicts (iterative; stops past ``limit``)."""
    best = 0
    stack = [(x, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict | list):
            best = max(best, d)
            if best > limit:
                return best
            stack.extend((c, d + 1) for c in (v.values() if isinstance(v, dict) else v))
    return best


def _read_json(path: Path, limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    check_run_file(path, limits)
    try:
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise RunFileError(f"not valid JSON: {exc}", source=str(path)) from None
    if not isinstance(data, dict):
        raise RunFileError("expected a JSON object", source=str(path))
    if _depth(data, limits.max_nesting) > limits.max_nesting:
        raise RunFileError(f"nested deeper than Limits.max_nesting = {limits.max_nesting}",
                           source=str(path))
    return data


def check_manifest(folder: str | Path, *, command: str | None = None,
                   limits: Limits = DEFAULT_LIMITS) -> dict[str, Any]:
    """Check that ``folder`` is a complete corral output folder and return its manifest.

    Parameters
    ----------
    folder : path
    command : str, optional
        The sub-command the folder must come from (``"run"`` for ``corral check``).
    limits : Limits

    Raises
    ------
    RunFileError
        ``manifest.json`` missing, garbled, of another format or version, not
        ``complete: true``, from another command; a listed file absent, of another size or
        SHA-256; a file present but not listed.
    """
    d = Path(folder)
    path = d / MANIFEST
    if not path.exists():
        raise RunFileError("no manifest.json: not a complete corral output folder (written by "
                           "an interrupted or older corral, or assembled by hand)",
                           source=str(d))
    man = _read_json(path, limits)
    if man.get("format") != MANIFEST_FORMAT or man.get("version") != MANIFEST_VERSION:
        raise RunFileError(f"not a corral manifest of version {MANIFEST_VERSION} (format "
                           f"{man.get('format')!r}, version {man.get('version')!r})",
                           source=str(path), key="format")
    if man.get("complete") is not True:
        raise RunFileError("the folder is incomplete (complete is not true): its command was "
                           "interrupted", source=str(path), key="complete")
    if command is not None and man.get("command") != command:
        raise RunFileError(f"written by `corral {man.get('command')}`, not `corral {command}`",
                           source=str(path), key="command")
    files = man.get("files")
    if not isinstance(files, dict):
        raise RunFileError("expected a table of files", source=str(path), key="files")
    present = {p.name for p in d.iterdir() if p.name != MANIFEST}
    unlisted = sorted(present - set(files))
    if unlisted:
        raise RunFileError(f"files not listed in the manifest (stale or added after the run): "
                           f"{', '.join(unlisted)}", source=str(path), key="files")
    for name, rec in sorted(files.items()):
        p = d / name
        if "/" in name or name in ("", ".", ".."):
            raise RunFileError(f"not a file name: {name!r}", source=str(path), key="files")
        if not isinstance(rec, dict) or not isinstance(rec.get("sha256"), str) \
                or not isinstance(rec.get("bytes"), int):
            raise RunFileError("expected {bytes, sha256}", source=str(path),
                               key=f"files.{name}")
        if name not in present:
            raise RunFileError(f"{name} is listed but absent", source=str(path),
                               key=f"files.{name}")
        if p.is_symlink() or not p.is_file():
            raise RunFileError(f"{name} is not a regular file", source=str(path),
                               key=f"files.{name}")
        size = p.stat().st_size
        if name.endswith(_DATA_SUFFIXES) and size > limits.max_input_bytes:
            raise RunFileError(f"{size} bytes, more than Limits.max_input_bytes = "
                               f"{limits.max_input_bytes}", source=str(p))
        if size != rec["bytes"]:
            raise RunFileError(f"{name} has {size} bytes, the manifest says {rec['bytes']}: "
                               "changed after it was written", source=str(path),
                               key=f"files.{name}")
        if file_digest(p)[1] != rec["sha256"]:
            raise RunFileError(f"{name} does not match its SHA-256 in the manifest: changed "
                               "after it was written", source=str(path), key=f"files.{name}")
    return man


# --------------------------------------------------------------------------------------------
# reading a run folder


@dataclass(frozen=True, eq=False)
class RunFiles:
    """The parsed files of a run folder."""

    t: FloatArray
    states: FloatArray
    cells: NDArray[np.intp]
    summary: dict[str, Any]
    plan: dict[str, Any]
    robots: FloatArray | None = None
    manifest: dict[str, Any] | None = None


def _read_abstraction(path: Path, limits: Limits) -> tuple[FloatArray, NDArray[np.intp]]:
    vals = read_csv_table(path, CSV_HEADER, limits=limits)
    if vals.size == 0:
        raise RunFileError("no samples", source=str(path))
    finite = np.all(np.isfinite(vals), axis=1)
    if not np.all(finite):
        raise RunFileError("non-finite value", source=str(path),
                           key=f"line {int(np.flatnonzero(~finite)[0]) + 2}")
    c = vals[:, 6]
    notint = (c != np.floor(c)) | (np.abs(c) > 2.0**53)
    if np.any(notint):
        raise RunFileError("the cell is not an integer", source=str(path),
                           key=f"line {int(np.flatnonzero(notint)[0]) + 2}")
    dec = np.flatnonzero(np.diff(vals[:, 0]) < 0)
    if len(dec):
        raise RunFileError("time decreases", source=str(path), key=f"line {int(dec[0]) + 3}")
    return vals[:, :6], c.astype(np.intp)


def read_run(run_dir: str | Path, *, limits: Limits = DEFAULT_LIMITS) -> RunFiles:
    """Read ``abstraction.csv``, ``summary.json``, ``plan.json`` and (when present)
    ``robots.csv`` of a run folder, each refused above ``limits.max_input_bytes`` before it is
    read and read with bounded memory (no more than ``limits.max_samples`` rows).

    The manifest is not checked here (:func:`check_manifest`; :func:`verify_run` does both).

    Raises
    ------
    RunFileError
        Missing file, too big, wrong header, non-numeric or non-finite value, decreasing time,
        a cell that is not an integer.
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFileError("run folder not found", source=str(d))
    vals, cells = _read_abstraction(d / "abstraction.csv", limits)
    robots = None
    rpath = d / "robots.csv"
    if rpath.exists():
        try:
            robots = read_robots_csv(rpath, limits=limits)
        except RunFileError:
            raise
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise RunFileError(f"cannot read: {exc}", source=str(rpath)) from None
    return RunFiles(t=vals[:, 0], states=vals[:, 1:6], cells=cells,
                    summary=_read_json(d / "summary.json", limits),
                    plan=_read_json(d / "plan.json", limits), robots=robots)


# --------------------------------------------------------------------------------------------
# robots


def _min_distance_per_time(rows: FloatArray, below: float = -math.inf
                           ) -> tuple[float, float | None, tuple[int, int] | None, int]:
    """The closest pair of robots over all times: ``(distance m, time s, (robot, robot),
    number of times with a pair closer than below)``; distance ``inf`` with fewer than two
    robots. A k-d tree per time (``O(N log N)`` each, memory ``O(N)``): never all pairs."""
    best, when, pair, bad = math.inf, None, None, 0
    R = rows[np.argsort(rows[:, 0], kind="stable")]
    _, start = np.unique(R[:, 0], return_index=True)  # first row of each time, in R
    bounds = np.r_[start, len(R)]
    # Imported here, not at module level: scipy.spatial costs ~0.3 s and most importers of this
    # module (the CLI's output folders, corral plan) never check robot spacing.
    from scipy.spatial import cKDTree

    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        P = R[lo:hi, 2:4]
        if len(P) >= 2:
            d, nb = cKDTree(P).query(P, k=2)
            k = int(np.argmin(d[:, 1]))
            dk = float(d[k, 1])
            bad += dk < below
            if dk < best:
                best, when = dk, float(R[lo, 0])
                pair = (int(R[lo + k, 1]), int(R[lo + int(nb[k, 1]), 1]))
    return best, when, (None if pair is None else (min(pair), max(pair))), bad


def _span(ids: FloatArray) -> str:
    return f"({ids[0]:g} to {ids[-1]:g})" if len(ids) else "(none)"


def check_robots(scenario: Scenario, t: ArrayLike, states: ArrayLike, rows: ArrayLike,
                 summary: dict[str, Any] | None = None) -> tuple[list[Violation], dict[str, Any]]:
    """Re-check the robots of a run (``robots.csv`` rows ``t, robot, x, y``, or
    ``t, robot, x, y, heading`` for unicycles: the heading is not used) from the files.

    Every disc (radius ``scenario.group.radius``, m) must lie in the true rectangle at every
    sample (:func:`corral.robots.verify_robots`, GEOS on the rectangle polygon); the rows must
    hold every robot ``0 … N−1`` exactly once at every sample time of the trajectory, with
    ``N`` the scenario's ``[group] robots``; and the summary's ``robots``, ``radius``,
    ``controller``, ``robots_inside``, ``min_robot_distance`` and ``max_robot_escape`` must be
    what the rows and the scenario give. Two discs that overlap at some sample (centre
    distance ``< 2r − tol.feas``) are a ``robot_overlap`` violation: the controllers keep them
    apart by construction (docs/robots.md, "Spacing").

    Returns
    -------
    violations : list of Violation
    measured : dict
        ``robots_inside``, ``min_robot_distance`` (m, ``None`` for one robot),
        ``max_robot_escape`` (m), ``robots`` (count) as re-measured from the rows, and
        ``warnings`` (list of str).
    """
    from .scenario import CONTROLLERS

    tol = scenario.tol
    radius = scenario.group.radius
    R = np.asarray(rows, dtype=float)
    # unicycle runs add a heading column (t, robot, x, y, heading): discs do not depend on it
    R = R[:, :4] if R.ndim == 2 and R.shape[1] == 5 else R.reshape(-1, 4)
    T = np.asarray(t, dtype=float)
    S = _as_states(states)  # θ reduced: the verifier unwraps it again, harmlessly
    out: list[Violation] = []
    escapes = []
    for rv in verify_robots(T, S, R, radius, tol=tol):
        if rv.kind == "escape":
            escapes.append(rv.amount)
            out.append(Violation("robot_escape", rv.t, None, f"robot {rv.robot}", rv.amount,
                                 rv.message))
        else:
            out.append(Violation("robots_rows", rv.t, None, "", rv.amount, rv.message))
    ids = np.unique(R[:, 1]) if len(R) else np.zeros(0)
    n_robots = len(ids)
    want = scenario.group.robots
    if n_robots != want or not np.array_equal(ids, np.arange(n_robots, dtype=float)):
        out.append(Violation("robots_rows", None, None, "", float(n_robots),
                             f"robots.csv has {n_robots} robot ids "
                             f"{_span(ids)}; the scenario's [group] robots = {want} needs the "
                             f"ids 0 to {want - 1}"))
    elif len(R):
        # one row per robot and sample time: the times are the trajectory's, each N times
        want_t = np.repeat(np.unique(T), n_robots)
        got_t = np.sort(R[:, 0])
        if len(got_t) != len(want_t) or not np.array_equal(got_t, want_t):
            out.append(Violation("robots_rows", None, None, "", float(len(R)),
                                 f"robots.csv has {len(R)} rows; one row per robot at each of "
                                 f"the {len(np.unique(T))} sample times needs {len(want_t)} "
                                 "(a sample time is missing, repeated or foreign)"))
    dmin, t_min, pair, n_bad = (_min_distance_per_time(R, 2 * radius - tol.feas) if len(R)
                                else (math.inf, None, None, 0))
    measured: dict[str, Any] = {
        "robots_inside": not escapes,
        "robots": n_robots,
        "min_robot_distance": dmin if math.isfinite(dmin) else None,
        "max_robot_escape": max(escapes, default=0.0), "warnings": []}
    if n_bad and pair is not None:
        out.append(Violation(
            "robot_overlap", t_min, None, f"robots {pair[0]} and {pair[1]}", dmin,
            f"two robots' discs overlap: robots {pair[0]} and {pair[1]} at t={t_min:.6g} s, "
            f"centre distance {dmin:.6g} m < 2 r = {2 * radius:g} m ({n_bad} sample time"
            f"{'s' if n_bad > 1 else ''} with an overlap)"))
    if summary:
        checks = {"robots": (n_robots, 0.0), "radius": (radius, 0.0)}
        for key, (got, _) in checks.items():
            if key in summary and not _same_number(summary[key], got, 0.0):
                out.append(Violation("summary", None, None, "", None,
                                     f"summary {key} = {summary[key]!r} but the files give "
                                     f"{got!r}"))
        if "controller" in summary and summary["controller"] not in CONTROLLERS:
            out.append(Violation("summary", None, None, "", None,
                                 f"summary controller = {summary['controller']!r} is not one "
                                 f"of {', '.join(CONTROLLERS)}"))
    claims: dict[str, Any] = summary or {}
    for key in ("robots_inside", "min_robot_distance", "max_robot_escape"):
        if key not in claims:
            continue
        claimed, got = claims[key], measured[key]
        if key == "robots_inside":
            bad = not isinstance(claimed, bool) or claimed != got
        elif claimed is None or got is None:
            bad = (claimed is None) != (got is None)
        elif not _is_number(claimed):
            bad = True
        elif key == "max_robot_escape" and got == 0.0:
            # the rows are checked against tol.feas: a claimed escape below it is consistent
            bad = not 0.0 <= float(claimed) <= tol.feas
        else:
            bad = abs(float(claimed) - float(got)) > tol.feas
        if bad:
            out.append(Violation("summary", None, None, "", None,
                                 f"summary {key} = {claimed} but robots.csv gives {got}"))
    return out, measured


# --------------------------------------------------------------------------------------------
# claims of summary.json and plan.json


def _is_number(x: Any) -> TypeGuard[float]:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _same_number(claimed: Any, got: float | None, tol: float) -> bool:
    if got is None or (isinstance(got, float) and not math.isfinite(got)):
        return claimed is None
    return _is_number(claimed) and abs(float(claimed) - float(got)) <= tol


class _Claims:
    """Collects the violated claims of one file and the keys re-checked."""

    def __init__(self, kind: str, file: str, data: dict[str, Any]):
        self.kind, self.file, self.data = kind, file, data
        self.out: list[Violation] = []
        self.checked: set[str] = set()

    def has(self, key: str) -> bool:
        if key in self.data:
            self.checked.add(key)
            return True
        return False

    def bad(self, key: str, message: str, value: float | None = None) -> None:
        self.out.append(Violation(self.kind, None, None, "", value,
                                  f"{self.file} {key}: {message}"))

    def equal(self, key: str, got: Any, what: str) -> None:
        if self.has(key) and self.data[key] != got:
            self.bad(key, f"claims {self.data[key]!r} but {what} gives {got!r}")

    def number(self, key: str, got: float | None, what: str, tol: float) -> None:
        if self.has(key) and not _same_number(self.data[key], got, tol):
            self.bad(key, f"claims {self.data[key]!r} but {what} gives {got!r}")


def _int_list(x: Any) -> list[int] | None:
    if isinstance(x, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in x):
        return list(x)
    return None


def _plan_path(plan: dict[str, Any], source: str) -> list[dict[str, Any]]:
    """plan.json's path entries, each with int ``cell``, ``slice`` and ``district``."""
    path = plan.get("path", [])
    if path is None:
        path = []
    if not isinstance(path, list):
        raise RunFileError("expected a list", source=source, key="path")
    for i, p in enumerate(path):
        if not isinstance(p, dict):
            raise RunFileError("expected an object", source=source, key=f"path[{i}]")
        for k in ("cell", "slice", "district"):
            v = p.get(k)
            if not isinstance(v, int) or isinstance(v, bool):
                raise RunFileError(f"expected an integer, got {v!r}", source=source,
                                   key=f"path[{i}].{k}")
    return path


def check_claims(scenario: Scenario, rf: RunFiles, report: CheckReport, *,
                 same_dense: bool, source: str = "plan.json") -> tuple[list[Violation],
                                                                     dict[str, Any]]:
    """Re-derive every claim of ``summary.json`` and ``plan.json`` the files can give.

    Parameters
    ----------
    scenario : Scenario
    rf : RunFiles
    report : CheckReport
        :func:`check_trajectory` of ``rf`` (its clearances, dense count and violations).
    same_dense : bool
        The report's dense parameters are those of the run's own check (the summary's
        ``check_max_dt``, the default resolution): then ``min_clearance``,
        ``certified_min_clearance``, ``dense_samples`` and the kinds of ``violations`` must
        be equal; otherwise they must be consistent (a claimed distance no lower than the
        proved bound, a claimed bound no higher than a measured distance).
    source : str
        How plan.json is named in messages.

    Returns
    -------
    violations : list of Violation
        ``summary``, ``plan``, ``goal``, ``cells``, ``speed`` violations.
    info : dict
        ``cells`` (the CSV's cell sequence), ``checked`` (sorted ``file:key`` list),
        ``unchecked`` (the claims no file can re-derive), ``unknown`` (keys corral does not
        write), ``reached_goal`` (re-derived).
    """
    tol = scenario.tol
    cfg = control_config(scenario)
    ab = scenario.abstraction
    T, S0, cells = rf.t, rf.states, rf.cells
    S = _as_states(S0)
    sm = _Claims("summary", "summary.json", rf.summary)
    pl = _Claims("plan", "plan.json", rf.plan)
    out: list[Violation] = []
    tslack = 4.0 * float(np.spacing(max(1.0, float(np.max(np.abs(T))))))

    # ---- the CSV's cells against plan.json's path
    path = _plan_path(rf.plan, source)
    pcells = [int(p["cell"]) for p in path]
    keep = np.r_[True, cells[1:] != cells[:-1]]
    seq = [int(c) for c in cells[keep]]
    moves = len(seq) > 1 or bool(np.any(S0 != S0[0]))
    if not path:
        if moves:
            out.append(Violation("cells", None, None, "", None,
                                 f"plan.json has no path but the run moves through cells {seq}"))
    elif seq != pcells[:len(seq)]:
        out.append(Violation("cells", None, None, "", None,
                             f"cells {seq} do not follow the planned path {pcells}"))
    # every sample's θ in its cell's slice
    slice_of = {int(p["cell"]): int(p["slice"]) for p in path}
    if path:
        pl.checked.add("path")
        known = np.array([c in slice_of for c in cells])
        k = np.array([slice_of.get(int(c), 0) for c in cells], dtype=float)
        dth = ab.slice_width
        mid = ab.slice_offset + (k + 0.5) * dth
        th = reduce_angles(S0[:, 2])
        off = np.abs(offset_near(th, mid))
        slack = tol.angle + tol.feas / cfg.theta_scale
        outside = np.flatnonzero(known & (off > dth / 2 + slack))
        if len(outside):
            i = int(outside[0])
            out.append(Violation("cells", float(T[i]), tuple(S0[i]), "", float(off[i]),
                                 f"{len(outside)} samples have θ outside the slice of their "
                                 f"cell (first: cell {int(cells[i])}, slice "
                                 f"{slice_of[int(cells[i])]})"))

    # ---- reached_goal, re-derived both ways
    goal_cells = _int_list(rf.plan.get("goal_cells"))
    if goal_cells is None:
        goal_cells = pcells[-1:] if path else []
    g = scenario.goal.as_array()
    dg = S0[-1] - g
    dg[2] = cfg.theta_scale * _angle_diff(float(S0[-1, 2]), float(g[2]))
    err = float(np.linalg.norm(dg))
    in_goal_cell = int(cells[-1]) in goal_cells and (not path or int(cells[-1]) == pcells[-1])
    reached = in_goal_cell and err <= cfg.goal_tolerance + tol.feas
    claimed_reached = rf.summary.get("reached_goal")
    if sm.has("reached_goal"):
        if claimed_reached is True and not reached:
            out.append(Violation("goal", float(T[-1]), tuple(S0[-1]), "", err,
                                 f"reached_goal is claimed but the final state is {err:.4g} m "
                                 f"from the goal (tolerance {cfg.goal_tolerance:g} m)"
                                 + ("" if in_goal_cell else
                                    f" and its cell {int(cells[-1])} is not the goal cell")))
        elif claimed_reached is False and in_goal_cell \
                and err < cfg.goal_tolerance - tol.feas:
            sm.bad("reached_goal", f"false, but the final state is {err:.4g} m from the goal in "
                   f"the goal cell (tolerance {cfg.goal_tolerance:g} m)")
        elif not isinstance(claimed_reached, bool):
            sm.bad("reached_goal", f"{claimed_reached!r} is not true or false")
    if sm.has("stop_reason"):
        reason = rf.summary["stop_reason"]
        if reason not in ("goal", "max_time", "max_transitions"):
            sm.bad("stop_reason", f"{reason!r} is not goal, max_time or max_transitions")
        elif (reason == "goal") != (claimed_reached is True):
            sm.bad("stop_reason", f"{reason!r} with reached_goal = {claimed_reached!r}")
        if reason == "max_time" and sm.has("max_time"):
            mt = rf.summary["max_time"]
            if not _is_number(mt) or not abs(T[-1] - mt) <= tslack:
                sm.bad("max_time", f"{mt!r}, but the run stopped at t = {T[-1]:.6g} s")
    sm.number("final_distance", err if in_goal_cell else None,
              "the last sample's scaled distance to the goal", 16 * tol.feas)

    # ---- numbers of summary.json
    sm.equal("name", scenario.name, "the scenario")
    pl.equal("name", scenario.name, "the scenario")
    sm.number("duration", float(T[-1] - T[0]), "abstraction.csv (last t − first t)", tslack)
    sm.equal("samples", len(T), "abstraction.csv")
    sm.number("required_clearance", scenario.workspace.clearance, "the scenario", 0.0)
    sm.equal("cells_visited", seq, "abstraction.csv")
    if path:
        sm.equal("planned_route", pcells, "plan.json's path")
    cl, cc = report.min_clearance, report.certified_min_clearance
    if same_dense:
        sm.number("min_clearance", cl, "the dense exact re-check", tol.feas)
        sm.number("certified_min_clearance", cc, "the dense exact re-check", tol.feas)
        sm.equal("dense_samples", report.dense_samples, "the dense re-check")
        if sm.has("violations"):
            v = rf.summary["violations"]
            kinds = sorted(x.get("kind", "?") for x in v if isinstance(x, dict)) \
                if isinstance(v, list) else None
            ours = sorted(x.kind for x in report.violations)
            if kinds != ours:
                sm.bad("violations", f"kinds {kinds} but the re-check finds {ours}")
    else:
        if sm.has("min_clearance"):
            x = rf.summary["min_clearance"]
            if not _is_number(x) or x < cc - tol.feas:
                sm.bad("min_clearance", f"claims {x!r}, below the proved lower bound {cc:.9g} m")
        if sm.has("certified_min_clearance"):
            x = rf.summary["certified_min_clearance"]
            if not _is_number(x) or x > cl + tol.feas:
                sm.bad("certified_min_clearance", f"claims {x!r}, above the measured distance "
                       f"{cl:.9g} m")
        if sm.has("violations"):
            v = rf.summary["violations"]
            if not isinstance(v, list) or (v and report.ok):
                sm.bad("violations", f"{v!r} but the re-check finds none")
    mc = rf.summary.get("min_clearance")
    mcc = rf.summary.get("certified_min_clearance")
    if _is_number(mc) and _is_number(mcc) and mcc > mc + tol.feas:
        sm.bad("certified_min_clearance", f"{mcc!r} exceeds min_clearance {mc!r}")

    # ---- transitions: the CSV's cell changes
    ch = np.flatnonzero(cells[1:] != cells[:-1])
    derived = [(float(T[i + 1]), int(cells[i]), int(cells[i + 1])) for i in ch]
    for i in ch.tolist():
        # the same state, up to the rounding of θ = z_θ / ℓ_θ + 2π n re-expressed in the new
        # cell's range
        same = (np.all(np.abs(S0[i, [0, 1, 3, 4]] - S0[i + 1, [0, 1, 3, 4]]) <= tol.feas)
                and abs(_angle_diff(float(S0[i, 2]), float(S0[i + 1, 2]))) <= tol.angle)
        if T[i] != T[i + 1] or not same:
            out.append(Violation("cells", float(T[i]), tuple(S0[i]), "", None,
                                 f"cell {int(cells[i])} -> {int(cells[i + 1])} without the "
                                 "doubled sample (same time and state) of a transition"))
            break
    jumps: list[float] = []
    if sm.has("transitions"):
        tr = rf.summary["transitions"]
        ok = isinstance(tr, list) and all(
            isinstance(x, dict) and _is_number(x.get("t")) and _is_number(x.get("jump"))
            for x in tr)
        if not ok:
            sm.bad("transitions", "expected a list of {t, from, to, jump}")
        else:
            claimed = [(float(x["t"]), x.get("from"), x.get("to")) for x in tr]
            jumps = [float(x["jump"]) for x in tr]
            same = len(claimed) == len(derived) and all(
                a[1] == b[1] and a[2] == b[2] and abs(a[0] - b[0]) <= tslack
                for a, b in zip(claimed, derived, strict=True))
            if not same:
                sm.bad("transitions", f"{[(c[1], c[2]) for c in claimed]} at times "
                       f"{[round(c[0], 6) for c in claimed]}, but abstraction.csv changes "
                       f"cells {[(d[1], d[2]) for d in derived]} at "
                       f"{[round(d[0], 6) for d in derived]}")
            if min(jumps, default=0.0) < 0:
                sm.bad("transitions", "a negative jump")
    if sm.has("max_velocity_jump") and "transitions" in rf.summary:
        sm.number("max_velocity_jump", max(jumps, default=0.0), "the transitions' jumps", 0.0)
    blend = rf.summary.get("blend")
    if sm.has("blend") and not isinstance(blend, bool):
        sm.bad("blend", f"{blend!r} is not true or false")
    if blend is False and sm.has("max_velocity_jump_unblended"):
        sm.number("max_velocity_jump_unblended", max(jumps, default=0.0),
                  "the transitions' jumps (no blending)", 0.0)

    # ---- plan.json
    control = rf.plan.get("control")
    pcfg: ControlConfig | None = None
    if pl.has("control"):
        if not isinstance(control, dict):
            pl.bad("control", "expected a table")
        else:
            for ck, v in cfg.to_dict().items():
                if ck in _CONTROL_OVERRIDABLE:
                    continue
                if control.get(ck) != v:
                    pl.bad(f"control.{ck}", f"claims {control.get(ck)!r} but the scenario's "
                           f"[control] gives {v!r}")
            try:
                pcfg = ControlConfig(**{k: control[k] for k in cfg.to_dict() if k in control})
            except (ScenarioError, TypeError) as exc:
                pl.bad("control", f"not a valid [control] table: {exc}")
            if pcfg is not None and "blend" in rf.summary and pcfg.blend != blend:
                sm.bad("blend", f"{blend!r} but plan.json's control.blend is {pcfg.blend!r}")
    if pcfg is not None and len(T) > 1:
        # every RK4 step is a convex combination of field values of norm <= speed_bound (the
        # blend too), so a sample moves at most speed_bound · Δt in the scaled metric
        dz = np.diff(S, axis=0)
        dz[:, 2] *= pcfg.theta_scale
        dist = np.linalg.norm(dz, axis=1)
        allowed = pcfg.speed_bound * np.diff(T) * (1 + REL_RECOMPUTE) + 4 * tol.feas
        fast = np.flatnonzero(dist > allowed)
        if len(fast):
            i = int(fast[np.argmax(dist[fast] - allowed[fast])])
            out.append(Violation("speed", float(T[i]), tuple(S0[i]), "", float(dist[i]),
                                 f"{len(fast)} sample steps move faster than plan.json's speed "
                                 f"limit (worst: {dist[i]:.6g} m in {T[i + 1] - T[i]:.4g} s, "
                                 f"at most {pcfg.speed_bound:g} m/s scaled)"))
    pl.equal("cspace_hash", scenario.cspace_hash, "the scenario's workspace and abstraction")
    pl.equal("slices", ab.num_slices, "the scenario's slice_deg")
    if pl.has("status"):
        if rf.plan["status"] not in ("ok", "no_path") or (rf.plan["status"] == "ok") != bool(path):
            pl.bad("status", f"{rf.plan['status']!r} with a path of {len(path)} cells")
    ncells = rf.plan.get("cells")
    if pl.has("cells_per_slice"):
        cps = _int_list(rf.plan["cells_per_slice"])
        if cps is None or len(cps) != ab.num_slices or (_is_number(ncells) and sum(cps) != ncells):
            pl.bad("cells_per_slice", f"{rf.plan['cells_per_slice']!r} does not give "
                   f"{ab.num_slices} slices of {ncells!r} cells in all")
    if pl.has("cells") and (not isinstance(ncells, int)
                            or any(not 0 <= c < ncells for c in pcells)):
        pl.bad("cells", f"{ncells!r}, but the path uses cells up to {max(pcells, default=0)}")
    if pl.has("edges"):
        le, re_ = rf.plan.get("lateral_edges"), rf.plan.get("rotational_edges")
        pl.checked.update({"lateral_edges", "rotational_edges"})
        if not (_is_number(le) and _is_number(re_) and rf.plan["edges"] == le + re_):
            pl.bad("edges", f"{rf.plan['edges']!r} is not lateral_edges + rotational_edges "
                   f"({le!r} + {re_!r})")
    if path:
        slices = [int(p["slice"]) for p in path]
        rot = sum(a != b for a, b in zip(slices, slices[1:], strict=False))
        pl.equal("rotations", rot, "the path's slice changes")
        if any(not 0 <= s < ab.num_slices for s in slices):
            pl.bad("path", f"slices {slices} outside 0..{ab.num_slices - 1}")
        pl.equal("start_cell", pcells[0], "the path's first cell")
        if pl.has("goal_cells") and pcells[-1] not in (_int_list(rf.plan["goal_cells"]) or []):
            pl.bad("goal_cells", f"{rf.plan['goal_cells']!r} does not hold the path's last "
                   f"cell {pcells[-1]}")
        dists = list(dict.fromkeys(int(p["district"]) for p in path))
        pl.equal("districts_visited", dists, "the path's districts")
        nd = rf.plan.get("districts")
        if pl.has("districts"):
            explicit = scenario.workspace.districts
            if explicit is not None and nd != len(explicit):
                pl.bad("districts", f"{nd!r} but the scenario gives {len(explicit)}")
            elif not isinstance(nd, int) or any(not 1 <= d <= nd for d in dists):
                pl.bad("districts", f"{nd!r}, but the path visits districts {dists}")
        if pl.has("reachable_cells") and not (isinstance(rf.plan["reachable_cells"], int)
                                             and len(set(pcells)) <= rf.plan["reachable_cells"]
                                             <= (ncells if isinstance(ncells, int) else 0)):
            pl.bad("reachable_cells", f"{rf.plan['reachable_cells']!r} is not between the "
                   f"path's {len(set(pcells))} cells and all {ncells!r}")
        if scenario.costs.kind == "unit" and pl.has("cost"):
            c = scenario.costs
            pl.number("cost", c.lateral * (len(path) - 1 - rot) + c.rotation * rot,
                      "the path with the scenario's unit costs", REL_RECOMPUTE * (1 + len(path)))
        if pl.has("fields"):
            _check_fields(pl, rf.plan["fields"], pcells, slices)
            if pcfg is not None and sm.has("time_bound"):
                fl = rf.plan["fields"]
                total = 0.0
                for x in fl if isinstance(fl, list) else ():
                    etb = x.get("exit_time_bound") if isinstance(x, dict) else None
                    total += (etb if _is_number(etb) else math.nan) + (
                        pcfg.blend_time if pcfg.blend else 0.0)
                sm.number("time_bound", total, "plan.json's fields (exit time bounds and "
                          "blending windows)", REL_RECOMPUTE * max(1.0, abs(total)))
                tb = rf.summary.get("time_bound")
                if reached and _is_number(tb) and T[-1] - T[0] > tb + tslack:
                    sm.bad("duration", f"{T[-1] - T[0]:.6g} s exceeds the proved time_bound "
                           f"{tb:.6g} s")
    if "seed" in rf.summary and "seed" in rf.plan:
        sm.checked.add("seed")
        pl.checked.add("seed")
        if rf.summary["seed"] != rf.plan["seed"]:
            sm.bad("seed", f"{rf.summary['seed']!r} but plan.json's is {rf.plan['seed']!r}")
    if "plan_seconds" in rf.summary and "plan_seconds" in rf.plan:
        sm.checked.add("plan_seconds")
        if rf.summary["plan_seconds"] != rf.plan["plan_seconds"]:
            sm.bad("plan_seconds", f"{rf.summary['plan_seconds']!r} but plan.json's is "
                   f"{rf.plan['plan_seconds']!r}")
    if sm.has("check_max_dt") and not (_is_number(rf.summary["check_max_dt"])
                                       and rf.summary["check_max_dt"] > 0):
        sm.bad("check_max_dt", f"{rf.summary['check_max_dt']!r} is not a number > 0")
    out += sm.out + pl.out
    unknown = sorted([f"summary.json:{k}" for k in rf.summary if k not in _SUMMARY_KNOWN]
                     + [f"plan.json:{k}" for k in rf.plan if k not in _PLAN_KNOWN])
    info = {"cells": seq, "reached_goal": reached,
            "checked": sorted([f"summary.json:{k}" for k in sm.checked]
                              + [f"plan.json:{k}" for k in pl.checked]),
            "unchecked": [f"summary.json:{k}" for k in SUMMARY_UNCHECKED if k in rf.summary]
            + [f"plan.json:{k}" for k in PLAN_UNCHECKED if k in rf.plan],
            "unknown": unknown}
    return out, info


def _check_fields(pl: _Claims, fields: Any, pcells: list[int], slices: list[int]) -> None:
    """plan.json's ``fields``: one per path cell, ``exit`` then ``goal``, edge kinds from the
    slices, positive finite time bounds."""
    if not isinstance(fields, list) or not all(isinstance(f, dict) for f in fields):
        pl.bad("fields", "expected a list of objects")
        return
    cells = [f.get("cell") for f in fields]
    if cells != pcells:
        pl.bad("fields", f"cells {cells} but the path is {pcells}")
        return
    for i, f in enumerate(fields):
        last = i == len(fields) - 1
        kind = "goal" if last else "exit"
        edge = "" if last else ("lateral" if slices[i] == slices[i + 1] else "rotational")
        if f.get("kind") != kind or f.get("edge_kind") != edge:
            pl.bad(f"fields[{i}]", f"kind {f.get('kind')!r}, edge_kind {f.get('edge_kind')!r}; "
                   f"the path gives {kind!r}, {edge!r}")
        etb = f.get("exit_time_bound")
        if not (_is_number(etb) and etb > 0):
            pl.bad(f"fields[{i}].exit_time_bound", f"{etb!r} is not a finite number > 0")


def _same_dense(summary: dict[str, Any], max_dt: float, kwargs: dict[str, Any]) -> bool:
    return (summary.get("check_max_dt") == max_dt and kwargs.get("resolution") is None
            and kwargs.get("max_gap", "sample_dt") == "sample_dt")


def _group_claim(scenario: Scenario, plan: dict[str, Any]
                 ) -> tuple[Scenario, Violation | None]:
    """The scenario as the run planned it, and plan.json's ``group`` checked against it.

    ``corral plan/run`` plan with the scenario's rows intersected with the group's for the
    controller plan.json's ``group`` names (:func:`corral.robots.group_layout`; the scenario's
    ``[group] controller`` when absent or not a controller; a scenario without ``[group]`` is
    planned alone): that scenario's ``cspace_hash``
    and rows are what the files must match. A ``group`` entry that is not what the scenario
    gives is a ``plan`` violation.
    """
    from .robots.constraints import describes_group, group_layout
    from .robots.frame import RobotError
    from .scenario import CONTROLLERS

    claim = plan.get("group")
    if not describes_group(scenario.raw):  # no [group]: planned alone, no group claim
        return scenario, (None if "group" not in plan else Violation(
            "plan", None, None, "", None, "plan.json group: the scenario has no [group] table"))
    ctrl = claim.get("controller") if isinstance(claim, dict) else None
    try:
        layout = group_layout(scenario.abstraction, scenario.group,
                              ctrl if ctrl in CONTROLLERS else None, tol=scenario.tol)
    except RobotError as exc:
        return scenario, Violation("plan", None, None, "", None,
                                   f"plan.json group: the scenario's group fits no shape: {exc}")
    planned = (scenario.with_(abstraction=layout.abstraction) if layout.tightened
               else scenario)
    bad = None
    if "group" in plan and claim != layout.to_dict():
        bad = Violation("plan", None, None, "", None,
                        f"plan.json group: claims {claim!r} but the scenario's group gives "
                        f"{layout.to_dict()!r}")
    return planned, bad


def verify_run(scenario: Scenario, run_dir: str | Path, *, max_dt: float = DEFAULT_MAX_DT,
               limits: Limits = DEFAULT_LIMITS, **kwargs: Any) -> CheckReport:
    """Re-verify a run folder written by ``corral run`` against ``scenario``.

    First the folder: its manifest must be complete and match every file
    (:func:`check_manifest`). Then :func:`check_trajectory` (exact clearance at any distance
    from the boundary, densely; shapes; sampling against ``[control] sample_dt``), that the
    run starts at the scenario's start, :func:`check_claims` (every claim of summary.json and
    plan.json the files can re-derive) and, with ``robots.csv``, :func:`check_robots`.

    Parameters
    ----------
    scenario : Scenario
    run_dir : path
    max_dt : float
        Longest dense sub-step, s.
    limits : Limits
        File sizes, rows and dense samples.
    **kwargs
        Passed to :func:`check_trajectory` (``resolution``, ``max_gap``, ``max_report``).

    Raises
    ------
    RunFileError
        When the folder or a file is missing, garbled, too big, or does not match the
        manifest (nothing is then checked).
    ScenarioError
        ``max_dt`` not > 0.
    """
    _check_steps(max_dt, kwargs.get("resolution"))
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFileError("run folder not found", source=str(d))
    manifest = check_manifest(d, command="run", limits=limits)
    rf = read_run(d, limits=limits)
    group_claim = _group_claim(scenario, rf.plan)
    scenario = group_claim[0]
    rep = check_trajectory(scenario, rf.t, rf.states, max_dt=max_dt, limits=limits, **kwargs)
    out = list(rep.violations)
    tol = scenario.tol
    s0 = scenario.start.as_array()
    d0 = rf.states[0] - s0
    d0[2] = _angle_diff(float(rf.states[0, 2]), float(s0[2]))
    if np.max(np.abs(d0)) > tol.feas:
        out.append(Violation("start", float(rf.t[0]), tuple(rf.states[0]), "", None,
                             "the run does not start at the scenario's start"))
    claims, info = check_claims(scenario, rf, rep,
                                same_dense=_same_dense(rf.summary, max_dt, kwargs),
                                source=str(d / "plan.json"))
    out += claims
    if group_claim[1] is not None:
        out.append(group_claim[1])
    if "group" in rf.plan:
        info["checked"] = sorted(set(info["checked"]) | {"plan.json:group"})
    extra: dict[str, Any] = {**rep.extra, **info, "warnings": []}
    extra["manifest"] = {k: manifest.get(k) for k in ("command", "corral_version", "created",
                                                      "scenario")}
    rec = manifest.get("scenario")
    if isinstance(rec, dict) and scenario.source and rec.get("sha256"):
        try:
            now = file_digest(scenario.source)[1]
        except OSError:
            now = None
        if now is not None and now != rec["sha256"]:
            extra["warnings"].append(f"the scenario file {scenario.source} is not the one the "
                                     f"run was made with ({rec.get('source')}; SHA-256 "
                                     "differs): the check uses the given one")
    robot_keys = ("robots_inside", "robots", "min_robot_distance", "max_robot_escape")
    if rf.robots is not None:
        robot_viol, extra["robots"] = check_robots(scenario, rf.t, rf.states, rf.robots,
                                                   rf.summary)
        out.extend(robot_viol)
        extra["checked"] = sorted(set(extra["checked"]) | {
            f"summary.json:{k}" for k in (*robot_keys, "radius", "controller")
            if k in rf.summary})
    elif any(k in rf.summary for k in robot_keys):
        out.append(Violation("summary", None, None, "", None,
                             "summary.json reports robots but robots.csv is missing"))
    return CheckReport(violations=tuple(out), samples=rep.samples,
                       dense_samples=rep.dense_samples, min_clearance=rep.min_clearance,
                       certified_min_clearance=rep.certified_min_clearance, extra=extra)

