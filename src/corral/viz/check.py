"""Figures of a check: where and when a run violated its requirements (``corral check
--figure FILE``).

:func:`plot_violations` draws the workspace, the run's centre path and the true rectangle at
every violation's state, labelled with the time and what was hit; a run without violations
shows its minimum-clearance moment instead. :func:`plot_clearance_time` draws the exact
clearance against time with the required clearance and the violations' times.
:func:`write_check_figure` puts both in one file.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as MplPolygon
from numpy.typing import ArrayLike, NDArray

from ..errors import RunFileError
from ..fileio import atomic_file
from ..geometry.angles import unwrap
from ..geometry.rect import clearance, rectangle_corners
from ..scenario import Scenario
from ..verify import (
    DEFAULT_MAX_DT,
    CheckReport,
    Violation,
    adopt_file,
    dense_trajectory,
    nearest_blocker,
    read_run,
)
from .scene import new_axes, plot_workspace

__all__ = ["plot_violations", "plot_clearance_time", "write_check_figure", "min_clearance_moment",
           "exact_clearance", "Moment", "FIGURE_FORMATS"]

FloatArray = NDArray[np.float64]
#: File name endings ``write_check_figure`` accepts (matplotlib's vector and raster formats).
FIGURE_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps")
# where a single label sits from its rectangle's centre, points
_LABEL_OFFSET = (18, 22)
_LABEL_WIDTH = 40  # characters per label line


@dataclass(frozen=True)
class Moment:
    """The dense sample where a run came closest to what it must avoid.

    Attributes
    ----------
    t : float
        Time, s.
    state : (5,) ndarray
        ``(x, y, θ, w, h)`` (θ unwrapped).
    clearance : float
        Exact distance of the true rectangle to the blocked region, m.
    where : str
        The closest obstacle (1-based) or ``"boundary"``.
    """

    t: float
    state: FloatArray
    clearance: float
    where: str


def exact_clearance(states: ArrayLike, scenario: Scenario) -> FloatArray:
    """Exact distance (m) of each true rectangle ``(x, y, θ, w, h)`` (n, 5) to the obstacles and
    the outside of the boundary, as ``corral check`` measures it: a rectangle whose centre is
    outside the boundary is at 0, at any distance from it."""
    S = np.atleast_2d(np.asarray(states, float))
    ws = scenario.workspace
    f = clearance(S, ws.blocked)
    f[~shapely.contains_xy(ws.boundary_polygon, S[:, 0], S[:, 1])] = 0.0
    return np.where(np.isnan(f), 0.0, f)


def _resolution(scenario: Scenario) -> float:
    """The dense step in the displacement bound that :func:`corral.verify.check_trajectory`
    uses by default (m): a quarter of the required clearance, else 1e-3 of the scene."""
    m = scenario.workspace.clearance
    return 0.25 * m if m > 0 else 1e-3 * scenario.workspace.length_scale


def min_clearance_moment(scenario: Scenario, t: ArrayLike, states: ArrayLike, *,
                         max_dt: float = DEFAULT_MAX_DT) -> Moment:
    """The minimum-clearance moment over the same dense samples as ``corral check``
    (:func:`corral.verify.dense_trajectory` with its default resolution), so that its
    ``clearance`` is the check's ``min_clearance``."""
    td, Sd, _ = dense_trajectory(np.asarray(t, float), np.asarray(states, float),
                                 max_dt=max_dt, resolution=_resolution(scenario))
    f = exact_clearance(Sd, scenario)
    i = int(np.argmin(f))
    where, _ = nearest_blocker(scenario, Sd[i])
    return Moment(float(td[i]), Sd[i].copy(), float(f[i]), where)


def _state_at(t: FloatArray, states: FloatArray, when: float) -> FloatArray:
    """The linearly interpolated state at time ``when`` (θ unwrapped), as the check does."""
    S = np.array(states, float)
    S[:, 2] = unwrap(S[:, 2])
    return np.array([np.interp(when, t, S[:, j]) for j in range(5)])


_DISTANCE_KINDS = ("clearance", "collision", "uncertified", "robot_escape")


def _groups(violations: tuple[Violation, ...]) -> list[tuple[float, Violation, str]]:
    """Timed violations grouped by time (the robot escapes of one sample share a rectangle):
    per group its time, a violation of it with a state if any, and its label: the time, then
    one line per kind naming what was hit and the worst distance (m)."""
    by_t: dict[float, list[Violation]] = {}
    for v in violations:
        if v.t is not None:
            by_t.setdefault(float(v.t), []).append(v)
    out = []
    for when, vs in by_t.items():
        lines = [f"t={when:.2f} s"]
        for kind in dict.fromkeys(v.kind for v in vs):
            of = [v for v in vs if v.kind == kind]
            wheres = list(dict.fromkeys(v.where for v in of if v.where))
            if len(wheres) > 4:
                wheres = wheres[:4] + [f"{len(wheres) - 4} more"]
            vals = [v.value for v in of if v.value is not None]
            worst = ""
            if vals and kind in _DISTANCE_KINDS:
                w = max(vals) if kind == "robot_escape" else min(vals)
                worst = f" ({'out by' if kind == 'robot_escape' else 'at'} {w:.3g} m)"
            lines += textwrap.wrap(f"{kind}: {', '.join(wheres) or '-'}{worst}", _LABEL_WIDTH,
                                   subsequent_indent="  ")
        first = next((v for v in vs if v.state is not None), vs[0])
        out.append((when, first, "\n".join(lines)))
    return out


def plot_violations(scenario: Scenario, t: ArrayLike, states: ArrayLike, report: CheckReport,
                    ax: Axes | None = None, *, max_dt: float = DEFAULT_MAX_DT, districts=None,
                    **kw) -> list:
    """Where and when a run violated its requirements, on the workspace.

    Parameters
    ----------
    scenario : Scenario
    t : (n,) array_like
        Sample times, s.
    states : (n, 5) array_like
        ``(x, y, θ, w, h)`` (m, rad), as in ``abstraction.csv``.
    report : CheckReport
        From :func:`corral.verify.verify_run` or :func:`~corral.verify.check_trajectory`.
    ax : Axes, optional
    max_dt : float
        Dense sub-step for the minimum-clearance moment of a run without violations, s
        (as ``corral check --max-dt``), when ``report.extra`` does not say where it is
        (``min_clearance_at``).
    districts : sequence of (k, 2) arrays, optional
        Drawn dashed (default: the scenario's explicit districts).
    title : str, optional

    Returns
    -------
    list
        The artists: the workspace's, the centre path, and per time with violations one
        rectangle (gid ``"violation"``: the violation's state, or the trajectory's state at
        that time, dashed) and one label naming each violation and what was hit;
        for a run without violations the minimum-clearance rectangle (gid
        ``"min_clearance"``) and its label.
    """
    ax = ax if ax is not None else new_axes()
    T = np.asarray(t, float)
    S = np.asarray(states, float)
    arts = plot_workspace(scenario, districts, ax, title="")
    arts += ax.plot(S[:, 0], S[:, 1], color="tab:orange", lw=1.2, zorder=5, label="centre path")
    timed = [v for v in report.violations if v.t is not None]
    groups = []
    for when, v, text in _groups(report.violations):
        s = np.asarray(v.state, float) if v.state is not None else _state_at(T, S, when)
        groups.append((when, v, text, s))
    # one label: beside its rectangle; more: a column right of the map, top to bottom in the
    # order of the rectangles' heights (fewer crossing arrows)
    groups.sort(key=lambda g: -g[3][1])
    for j, (_, v, text, s) in enumerate(groups):
        p = MplPolygon(rectangle_corners(s), closed=True, fill=False, ec="tab:red", lw=2.0,
                       ls="--" if v.state is None else "-", zorder=7, gid="violation")
        ax.add_patch(p)
        arts.append(p)
        place: dict[str, Any]
        if len(groups) == 1:
            place = {"xytext": _LABEL_OFFSET, "textcoords": "offset points"}
        else:
            place = {"xytext": (1.03, 1.0 - j / len(groups)), "textcoords": "axes fraction",
                     "va": "top", "annotation_clip": False}
        arts.append(ax.annotate(text, xy=(s[0], s[1]), fontsize=8, color="tab:red", zorder=8,
                                arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 0.8},
                                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                                      "alpha": 0.85}, **place))
    untimed = len(report.violations) - len(timed)
    if report.ok:
        at = report.extra.get("min_clearance_at")  # where the check found it, if it says
        if at is not None:
            st = np.asarray(at["state"], float)
            m = Moment(float(at["t"]), st, report.min_clearance, nearest_blocker(scenario, st)[0])
        else:
            m = min_clearance_moment(scenario, T, S, max_dt=max_dt)
        p = MplPolygon(rectangle_corners(m.state), closed=True, fill=False, ec="tab:purple",
                       lw=2.0, zorder=7, gid="min_clearance")
        ax.add_patch(p)
        arts.append(p)
        arts.append(ax.annotate(f"min clearance {m.clearance:.4g} m at t={m.t:.2f} s "
                                f"({m.where})", xy=(m.state[0], m.state[1]),
                                xytext=_LABEL_OFFSET, textcoords="offset points",
                                fontsize=8, color="tab:purple", zorder=8,
                                arrowprops={"arrowstyle": "->", "color": "tab:purple",
                                            "lw": 0.8},
                                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                                      "alpha": 0.85}))
        default = (f"{scenario.name}: check ok, min clearance {m.clearance:.4g} m "
                   f"(required {scenario.workspace.clearance:g} m)")
    else:
        default = (f"{scenario.name}: {len(report.violations)} violation(s)"
                   + (f" ({untimed} without a time: see the check's text)" if untimed else ""))
    ax.set_title(kw.pop("title", default))
    return arts


def plot_clearance_time(scenario: Scenario, t: ArrayLike, states: ArrayLike,
                        report: CheckReport, ax: Axes | None = None, **kw) -> list:
    """The exact clearance of every sample against time, the required clearance (dashed) and
    the violations' times (red crosses at their values)."""
    ax = ax if ax is not None else new_axes((8.0, 2.4))
    T = np.asarray(t, float)
    f = exact_clearance(states, scenario)
    m = scenario.workspace.clearance
    arts = ax.plot(T, f, color="tab:blue", lw=1.0, label="clearance")
    arts.append(ax.axhline(m, color="tab:red", ls="--", lw=1.0, label=f"required {m:g} m"))
    for v in report.violations:
        if v.t is None:
            continue
        y = v.value if v.value is not None and v.kind in (
            "clearance", "collision", "uncertified") else float(np.interp(v.t, T, f))
        arts += ax.plot([v.t], [y], "x", color="tab:red", ms=8, mew=2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("clearance (m)")
    ax.set_ylim(bottom=min(0.0, float(np.min(f))))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(kw.pop("title", ""))
    return arts


def write_check_figure(scenario: Scenario, run_dir: str | Path, report: CheckReport,
                       path: str | Path, *, max_dt: float = DEFAULT_MAX_DT, dpi: int = 120) -> Path:
    """Write both figures of a checked run folder into one file, atomically.

    The format follows the file name's ending (:data:`FIGURE_FORMATS`). A file written into
    ``run_dir`` itself is added to the folder's manifest
    (:func:`corral.verify.add_to_manifest`), so that a later ``corral check`` accepts it.

    Raises
    ------
    RunFileError
        An unknown ending, a missing folder for the file, or a garbled run folder.
    """
    path = Path(path)
    ext = path.suffix.lower().lstrip(".")
    if ext not in FIGURE_FORMATS:
        raise RunFileError(f"unknown figure format {path.suffix!r} (use "
                           f"{', '.join(FIGURE_FORMATS)})", source=str(path), key="--figure")
    parent = path.parent
    if not parent.is_dir():
        raise RunFileError("folder not found", source=str(parent), key="--figure")
    rf = read_run(run_dir)
    fig = Figure(figsize=(11.0, 7.2), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=[3, 1], height_ratios=[3, 1])
    top = fig.add_subplot(gs[0, 0])
    fig.add_subplot(gs[0, 1]).axis("off")  # room for the labels right of the map
    bottom = fig.add_subplot(gs[1, :])
    plot_violations(scenario, rf.t, rf.states, report, top, max_dt=max_dt)
    plot_clearance_time(scenario, rf.t, rf.states, report, bottom)
    with atomic_file(path) as fh:
        fig.savefig(fh, dpi=dpi, format=ext)
    return adopt_file(run_dir, path)  # known to the folder's manifest
