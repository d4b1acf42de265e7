"""Figures of the scene, the C-space and the route (the paper's Figs. 2a, 3a, 3b).

Every function takes the data it draws and an optional ``ax``; it returns the artists it made.
Nothing here shows windows or changes global state; the CLI saves figures to files.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as MplPolygon
from scipy.spatial import ConvexHull

from ..cspace.build import CSpace
from ..cspace.rows import cobstacle_rows, workspace_rows
from ..geometry.polygon import polygon_from_halfplanes
from ..geometry.rect import rectangle_corners
from ..pipeline import Planned
from ..scenario import Scenario, State

__all__ = [
    "new_axes",
    "axes_or_new",
    "figure_of",
    "plot_rectangle",
    "plot_workspace",
    "plot_cobstacles",
    "plot_slice_overlay",
    "plot_route",
]


def new_axes(figsize: tuple[float, float] = (8.0, 4.8)) -> Axes:
    """A fresh Axes on a Figure not registered with pyplot (safe in any backend)."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig.add_subplot()


def figure_of(ax: Axes) -> Figure:
    """The Figure holding ``ax`` (one from :func:`new_axes`), typed as such: ``ax.figure`` is
    typed ``Figure | SubFigure``, and a SubFigure cannot be saved."""
    fig = ax.figure
    if not isinstance(fig, Figure):
        raise TypeError(f"the axes are on a {type(fig).__name__}, not on a Figure")
    return fig


def axes_or_new(ax: Axes | None) -> Axes:
    """``ax``, or a fresh Axes from :func:`new_axes` when it is None (the plotters' default)."""
    return ax if ax is not None else new_axes()


def plot_rectangle(state: State | Sequence[float] | np.ndarray, ax: Axes | None = None,
                   **kw) -> list:
    """The true rectangle of ``state`` ``(x, y, θ, w, h)`` (θ rad)."""
    ax = axes_or_new(ax)
    s = state.as_array() if isinstance(state, State) else np.asarray(state, float)
    kw.setdefault("fill", False)
    kw.setdefault("lw", 1.5)
    p = MplPolygon(rectangle_corners(s), closed=True, **kw)
    ax.add_patch(p)
    return [p]


def plot_workspace(scenario: Scenario, districts: Sequence[np.ndarray] | None = None,
                   ax: Axes | None = None, *, numbers: bool = True, start_goal: bool = True,
                   convex_pieces: bool = False, **kw) -> list:
    """Boundary, obstacles, districts (numbered) and start/goal rectangles (Fig. 2a).

    Parameters
    ----------
    districts : sequence of (k, 2) arrays, optional
        Defaults to the scenario's explicit districts (none drawn for "auto").
    convex_pieces : bool
        Outline the convex pieces the obstacles were split into.
    """
    ax = axes_or_new(ax)
    ws = scenario.workspace
    arts: list = []
    B = np.asarray(ws.boundary)
    arts += ax.fill(B[:, 0], B[:, 1], facecolor="white", edgecolor="black", lw=1.5, zorder=0)
    for poly in ws.obstacle_polygons:
        for part in getattr(poly, "geoms", [poly]):
            X = np.asarray(part.exterior.coords)
            arts += ax.fill(X[:, 0], X[:, 1], facecolor="0.45", edgecolor="0.2", lw=0.8,
                            zorder=2)
            for hole in part.interiors:
                H = np.asarray(hole.coords)
                arts += ax.fill(H[:, 0], H[:, 1], facecolor="white", edgecolor="0.2", lw=0.8,
                                zorder=2)
    if convex_pieces:
        for P in ws.convex_obstacles:
            X = np.vstack([P, P[:1]])
            arts += ax.plot(X[:, 0], X[:, 1], color="tab:orange", lw=0.6, zorder=3)
    ds = districts if districts is not None else (ws.districts or ())
    for i, D in enumerate(ds):
        X = np.vstack([D, D[:1]])
        arts += ax.plot(X[:, 0], X[:, 1], ls="--", color="tab:blue", lw=0.8, zorder=1)
        if numbers:
            c = np.asarray(D).mean(axis=0)
            arts.append(ax.text(c[0], c[1], str(i + 1), color="tab:blue", ha="center",
                                va="center", fontsize=9, zorder=4))
    if start_goal:
        arts += plot_rectangle(scenario.start, ax, color="tab:green", label="start")
        arts += plot_rectangle(scenario.goal, ax, color="tab:red", label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(kw.pop("title", f"{scenario.name}: workspace and districts"))
    return arts


def _co_polygons(cspace: CSpace, k: int, w: float, h: float) -> list[np.ndarray]:
    sl = cspace.slices[k]
    s = np.array([w, h])
    out = []
    for B in cspace.obstacles:
        A, b = cobstacle_rows(B, sl, cspace.clearance, tol=cspace.tol)
        P = polygon_from_halfplanes(A[:, :2], b - A[:, 2:] @ s, tol=cspace.tol)
        if P is not None:
            out.append(P)
    return out


def _free_centre_region(cspace: CSpace, scenario: Scenario, k: int, w: float,
                        h: float) -> np.ndarray | None:
    G, e = scenario.workspace.hull_rows
    A, b = workspace_rows(G, e, cspace.slices[k], cspace.clearance, tol=cspace.tol)
    return polygon_from_halfplanes(A[:, :2], b - A[:, 2:] @ np.array([w, h]), tol=cspace.tol)


def plot_cobstacles(cspace: CSpace, scenario: Scenario, k: int, w: float, h: float,
                    ax: Axes | None = None, *, color: str = "tab:red", alpha: float = 0.35,
                    obstacles: bool = True, **kw) -> list:
    """The C-obstacles of slice ``k`` at fixed shape ``(w, h)`` in the centre plane (Fig. 3a).

    The dashed outline is where the centre may be for the box to stay inside the boundary's
    hull by the clearance.
    """
    ax = axes_or_new(ax)
    arts: list = []
    if obstacles:
        for B in cspace.obstacles:
            arts += ax.fill(B[:, 0], B[:, 1], facecolor="0.3", edgecolor="none", zorder=3)
    for P in _co_polygons(cspace, k, w, h):
        arts += ax.fill(P[:, 0], P[:, 1], facecolor=color, alpha=alpha, edgecolor=color,
                        lw=0.6, zorder=2)
    R = _free_centre_region(cspace, scenario, k, w, h)
    if R is not None:
        X = np.vstack([R, R[:1]])
        arts += ax.plot(X[:, 0], X[:, 1], ls="--", color="black", lw=0.8)
    B = np.asarray(scenario.workspace.boundary)
    X = np.vstack([B, B[:1]])
    arts += ax.plot(X[:, 0], X[:, 1], color="black", lw=1.2)
    sl = cspace.slices[k]
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(kw.pop("title", f"C-obstacles, slice {k} "
                 f"[{np.degrees(sl.lo):.0f}°, {np.degrees(sl.hi):.0f}°], w={w:g} m, h={h:g} m"))
    return arts


def plot_slice_overlay(cspace: CSpace, scenario: Scenario, k: int, w: float, h: float,
                       ax: Axes | None = None, **kw) -> list:
    """C-obstacles of slices ``k`` and ``k+1`` overlaid at fixed ``(w, h)`` (Fig. 3b)."""
    ax = axes_or_new(ax)
    k2 = (k + 1) % len(cspace.slices)
    arts = plot_cobstacles(cspace, scenario, k, w, h, ax, color="tab:red", title="")
    arts += plot_cobstacles(cspace, scenario, k2, w, h, ax, color="tab:blue", obstacles=False,
                            title="")
    s1, s2 = cspace.slices[k], cspace.slices[k2]
    ax.set_title(kw.pop("title", f"C-obstacles of slices {k} (red, "
                 f"{np.degrees(s1.lo):.0f}°-{np.degrees(s1.hi):.0f}°) and {k2} (blue, "
                 f"{np.degrees(s2.lo):.0f}°-{np.degrees(s2.hi):.0f}°), w={w:g}, h={h:g} m"))
    return arts


def plot_route(planned: Planned, ax: Axes | None = None, **kw) -> list:
    """The route's cells projected onto the centre plane, over the workspace, with the
    rectangle drawn at every exit centre."""
    ax = axes_or_new(ax)
    sc = planned.scenario
    arts = plot_workspace(sc, planned.cspace.districts, ax, title="")
    if planned.plan is None:
        ax.set_title(f"{sc.name}: no path")
        return arts
    route = planned.plan.route
    cmap = colormaps["viridis"]
    for i, c in enumerate(route):
        V = planned.cspace.cells[c].vertices[:, :2]
        try:
            hull = ConvexHull(V)
            P = V[hull.vertices]
        except Exception:  # noqa: BLE001 - a degenerate projection is drawn as points
            P = V
        col = cmap(i / max(1, len(route) - 1))
        arts += ax.fill(P[:, 0], P[:, 1], facecolor=col, alpha=0.25, edgecolor=col, lw=0.8,
                        zorder=1)
    for e in planned.plan.route_edges:
        arts += plot_rectangle(e.region.center, ax, color="tab:purple", lw=0.8, alpha=0.8)
        arts += ax.plot([e.region.center[0]], [e.region.center[1]], "o", ms=2.5,
                        color="tab:purple")
    rot = sum(e.kind == "rotational" for e in planned.plan.route_edges)
    ax.set_title(kw.pop("title", f"{sc.name}: route through {len(route)} cells "
                 f"({rot} slice changes), cost {planned.plan.cost:g}"))
    return arts
