"""The figure of a no-path explanation (``no_path.png``, docs/explain.md).

Districts coloured by which component reaches them, the start component's footprint (centres
its cells allow), the frontier doorways, and the blocking passage with its width.
"""

from __future__ import annotations

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.patches import Patch, PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry import LineString

from ..pipeline import Planned
from ..planning.explain import Explanation
from .scene import axes_or_new, plot_workspace

__all__ = ["plot_explanation"]

START_COLOR = "tab:green"
GOAL_COLOR = "tab:red"
BLOCK_COLOR = "tab:purple"


def _geometry_patch(geom, **kw) -> PathPatch | None:
    """One patch for a shapely (multi)polygon, holes included."""
    verts, codes = [], []
    for poly in shapely.get_parts(geom):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        for ring in [poly.exterior, *poly.interiors]:
            X = np.asarray(ring.coords)
            verts.append(X)
            codes.append([MplPath.MOVETO] + [MplPath.LINETO] * (len(X) - 2) + [MplPath.CLOSEPOLY])
    if not verts:
        return None
    return PathPatch(MplPath(np.vstack(verts), np.concatenate(codes)), **kw)


def plot_explanation(explanation: Explanation, planned: Planned, ax: Axes | None = None,
                     **kw) -> list:
    """Draw why there is no path.

    Parameters
    ----------
    explanation : Explanation
        From :func:`corral.planning.explain.explain_no_path`.
    planned : Planned
        The planning result it explains (for the scene and its districts).
    ax : Axes, optional
    title : str, optional
        Replaces the default title (the verdict).

    Returns
    -------
    list of artists
    """
    ax = axes_or_new(ax)
    ex = explanation
    sc = planned.scenario
    districts = planned.cspace.districts
    arts: list = []
    start_d, goal_d = set(ex.start_districts), set(ex.goal_districts)
    for i, D in enumerate(districts):
        n = i + 1
        color = START_COLOR if n in start_d else GOAL_COLOR if n in goal_d else "0.85"
        alpha = 0.12 if n in start_d or n in goal_d else 0.35
        arts += ax.fill(D[:, 0], D[:, 1], facecolor=color, alpha=alpha, edgecolor="none",
                        zorder=0.5)
    arts += plot_workspace(sc, districts, ax, title="")
    for geom, color, hatch in [(ex.footprint, START_COLOR, "//"),
                               (ex.goal_footprint, GOAL_COLOR, "\\\\")]:
        patch = _geometry_patch(geom, facecolor=color, alpha=0.3, edgecolor=color, lw=0.8,
                                hatch=hatch, zorder=1.5)
        if patch is not None:
            ax.add_patch(patch)
            arts.append(patch)
    ws = sc.workspace
    obstacles = shapely.union_all(list(ws.obstacle_polygons)) if ws.obstacles else None
    for d in ex.frontier:
        S = d.segment
        arts += ax.plot(S[:, 0], S[:, 1], color="tab:orange", lw=1.0, ls=":", zorder=4)
        line = LineString(S)
        open_part = line.difference(obstacles) if obstacles is not None else line
        for seg in shapely.get_parts(open_part):
            X = np.asarray(seg.coords)
            if len(X) >= 2:
                arts += ax.plot(X[:, 0], X[:, 1], color="tab:orange", lw=3.0, alpha=0.8,
                                zorder=4, solid_capstyle="butt")
        mid = S.mean(axis=0) if open_part.is_empty else np.asarray(
            open_part.interpolate(0.5, normalized=True).coords[0])
        arts.append(ax.annotate(f"doorway {d.name}", (float(mid[0]), float(mid[1])),
                                xytext=(4, 4), textcoords="offset points", fontsize=8,
                                color="tab:orange", zorder=6))
    p = ex.passage
    if p is not None:
        S = p.segment
        arts += ax.plot(S[:, 0], S[:, 1], color=BLOCK_COLOR, lw=2.5, marker="|", ms=10,
                        zorder=5)
        need = (f"needs side ≤ {p.needed_side:.3f} m, min {p.min_side:.3f} m" if p.too_narrow
                else f"fits side ≤ {p.needed_side:.3f} m")
        arts.append(ax.annotate(f"{p.width:.3f} m\n({need})", S.mean(axis=0), xytext=(8, -18),
                                textcoords="offset points", fontsize=8, color=BLOCK_COLOR,
                                zorder=6, bbox={"boxstyle": "round", "fc": "white",
                                                "ec": BLOCK_COLOR, "alpha": 0.85}))
    verdict = {"group": "the robot group's rows close it",
               "geometry": "the geometry closes it",
               "slices": "a finer slice_deg opens it",
               "unknown": "cause not shown"}[ex.verdict]
    if ex.verdict == "slices" and ex.refinement is not None and ex.refinement.opened:
        verdict = f"slice_deg ≤ {ex.refinement.opened[0]:g}° opens it"
    handles = [Patch(facecolor=START_COLOR, alpha=0.3, hatch="//", label="start's footprint"),
               Patch(facecolor=GOAL_COLOR, alpha=0.3, hatch="\\\\", label="goal's footprint"),
               Patch(facecolor=START_COLOR, alpha=0.12, label="reached by start"),
               Patch(facecolor=GOAL_COLOR, alpha=0.12, label="reached by goal"),
               Patch(facecolor="0.85", alpha=0.35, label="reached by neither")]
    arts.append(ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85))
    ax.set_title(kw.pop("title", f"{sc.name}: no path ({verdict})"))
    return arts
