"""Figures of robot groups inside the moving rectangle (the paper's Figs. 4 and 5).

:func:`plot_snapshots` draws the workspace, the rectangle's centre path and the rectangle with
its robots at several times; :func:`animate_run` renders the whole run to a GIF (Pillow) or,
when ffmpeg is installed and an ``.mp4`` path is asked for, an MP4. Nothing here opens windows
or touches pyplot's global state: figures are :class:`matplotlib.figure.Figure` objects with an
Agg canvas.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from matplotlib import colormaps
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as MplPolygon
from numpy.typing import ArrayLike

from ..geometry.rect import rectangle_corners
from ..robots.simulate import GroupRun

__all__ = ["plot_snapshots", "animate_run", "snapshot_indices"]

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]


def _new_axes(figsize: tuple[float, float]) -> Axes:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig.add_subplot()


def _rings(geom: Any) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """(exterior, holes) coordinate arrays of a polygon given as an array or shapely geometry."""
    if geom is None:
        return []
    if isinstance(geom, shapely.Geometry):
        return [(np.asarray(p.exterior.coords), [np.asarray(h.coords) for h in p.interiors])
                for p in shapely.get_parts(geom) if isinstance(p, shapely.Polygon)]
    return [(np.asarray(geom, dtype=float), [])]


def _draw_scene(ax: Axes, obstacles_polys: Sequence[Any], boundary_poly: Any) -> list:
    arts: list = []
    for X, holes in _rings(boundary_poly):
        arts += ax.fill(X[:, 0], X[:, 1], facecolor="white", edgecolor="black", lw=1.5, zorder=0)
        for H in holes:
            arts += ax.fill(H[:, 0], H[:, 1], facecolor="0.45", edgecolor="0.2", zorder=1)
    for obs in obstacles_polys:
        for X, holes in _rings(obs):
            arts += ax.fill(X[:, 0], X[:, 1], facecolor="0.45", edgecolor="0.2", lw=0.8,
                            zorder=1)
            for H in holes:
                arts += ax.fill(H[:, 0], H[:, 1], facecolor="white", edgecolor="0.2", lw=0.8,
                                zorder=1)
    return arts


def snapshot_indices(t: ArrayLike, times: ArrayLike | None = None, count: int = 6) -> np.ndarray:
    """Sample indices nearest to ``times`` (s); by default ``count`` evenly spaced times from
    the first to the last sample."""
    T = np.asarray(t, dtype=float)
    q = np.linspace(T[0], T[-1], count) if times is None else np.atleast_1d(
        np.asarray(times, dtype=float))
    idx = np.clip(np.searchsorted(T, q), 1, T.size - 1)
    idx = np.where(np.abs(T[idx - 1] - q) <= np.abs(T[idx] - q), idx - 1, idx)
    return np.unique(idx)


def _robots(ax: Axes, P: np.ndarray, radius: float, color: Any, zorder: float = 4,
            **kw) -> EllipseCollection:
    d = 2.0 * radius
    coll = EllipseCollection(np.full(len(P), d), np.full(len(P), d), np.zeros(len(P)),
                             units="xy", offsets=P, offset_transform=ax.transData,
                             facecolors=color, edgecolors="black", linewidths=0.3,
                             zorder=zorder, **kw)
    ax.add_collection(coll)
    return coll


def plot_snapshots(t: ArrayLike, states: ArrayLike, run: GroupRun,
                   obstacles_polys: Sequence[Any] = (), boundary_poly: Any = None,
                   times: ArrayLike | None = None, ax: Axes | None = None, *,
                   count: int = 6, cmap: str = "viridis", path: bool = True,
                   figsize: tuple[float, float] = (8.0, 6.0), **kw) -> list:
    """The rectangle and its robots at several times along the route (Figs. 4 and 5 style).

    Parameters
    ----------
    t : (n_t,) array_like
        Sample times, s (kept for the call signature; the snapshots use ``run.t``).
    states : (n_t, 5) array_like
        Abstraction states (world frame); their centres draw the path.
    run : GroupRun
        Robots simulated along ``(t, states)``; the rectangles and robots are drawn from its
        samples (``run.t``, ``run.states``, ``run.positions``).
    obstacles_polys : sequence of (k, 2) arrays or shapely polygons
        Obstacles, drawn grey.
    boundary_poly : (k, 2) array or shapely polygon, optional
        Workspace boundary.
    times : array_like, optional
        Snapshot times, s (nearest samples); default ``count`` evenly spaced.
    ax : Axes, optional
        Default: a new Figure (Agg canvas; reach it as ``ax.figure``).
    cmap : str
        Colour map over time.
    path : bool
        Draw the centre's path.
    **kw
        ``title`` overrides the title.

    Returns
    -------
    list of matplotlib artists
    """
    ax = ax if ax is not None else _new_axes(figsize)
    path_xy = np.asarray(states, dtype=float)[:, 0:2]
    del t  # the snapshots use the run's own samples (repeated input samples are dropped)
    T, S = np.asarray(run.t), np.asarray(run.states)
    arts = _draw_scene(ax, obstacles_polys, boundary_poly)
    if path:
        arts += ax.plot(path_xy[:, 0], path_xy[:, 1], color="0.3", lw=0.8, ls=":", zorder=2)
    idx = snapshot_indices(T, times, count)
    cm = colormaps[cmap]
    C = rectangle_corners(S[idx])
    for k, i in enumerate(idx):
        col = cm(k / max(1, len(idx) - 1))
        patch = MplPolygon(C[k], closed=True, fill=False, edgecolor=col, lw=1.5, zorder=3)
        ax.add_patch(patch)
        arts.append(patch)
        arts.append(_robots(ax, np.asarray(run.positions[i]), run.radius, col))
        arts.append(ax.text(S[i, 0], S[i, 1], f"{T[i]:.1f} s", fontsize=7, ha="center",
                            va="center", zorder=5, color="black"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(kw.pop("title", f"{run.n_robots} robots, {run.controller}: inside "
                 f"{'yes' if run.robots_inside else 'NO'}, min distance "
                 f"{run.min_robot_distance:.3g} m"))
    return arts


def animate_run(t: ArrayLike, states: ArrayLike, run: GroupRun,
                obstacles_polys: Sequence[Any] = (), boundary_poly: Any = None,
                path: str | Path = "robots.gif", fps: int = 20, *, max_frames: int = 300,
                dpi: int = 100, figsize: tuple[float, float] = (7.0, 5.5),
                progress: bool | Progress = True) -> Path:
    """Render the run to an animation file.

    Parameters
    ----------
    t, states, run, obstacles_polys, boundary_poly
        As in :func:`plot_snapshots`.
    path : str or Path
        Output file. ``.mp4`` uses ffmpeg when ``shutil.which("ffmpeg")`` finds it; without
        ffmpeg (or for any other suffix) a GIF is written with Pillow, with the suffix
        changed to ``.gif``.
    fps : int
        Frames per second.
    max_frames : int
        Samples are thinned evenly to at most this many frames.
    progress : bool or callable
        ``True``: a tqdm bar on stderr; a callable ``progress(done, total)`` is called after
        every frame; ``False``: silent.

    Returns
    -------
    Path
        The file written.
    """
    path_xy = np.asarray(states, dtype=float)[:, 0:2]
    del t  # frames use the run's own samples
    T, S = np.asarray(run.t), np.asarray(run.states)
    out = Path(path)
    if out.suffix.lower() == ".mp4" and shutil.which("ffmpeg"):
        writer: Any = FFMpegWriter(fps=fps)
    else:
        if out.suffix.lower() == ".mp4":
            log.warning("ffmpeg not found; writing a GIF instead of %s", out)
        out = out.with_suffix(".gif")
        writer = PillowWriter(fps=fps)
    frames = np.unique(np.linspace(0, T.size - 1, min(max_frames, T.size)).round().astype(int))

    ax = _new_axes(figsize)
    fig = ax.figure
    _draw_scene(ax, obstacles_polys, boundary_poly)
    ax.plot(path_xy[:, 0], path_xy[:, 1], color="0.3", lw=0.8, ls=":", zorder=2)
    C = rectangle_corners(S)
    rect = MplPolygon(C[0], closed=True, fill=False, edgecolor="tab:blue", lw=1.5, zorder=3)
    ax.add_patch(rect)
    robots = _robots(ax, np.asarray(run.positions[0]), run.radius, "tab:orange")
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top", fontsize=9)
    # fixed limits: the scene plus the whole swept area
    allpts = np.vstack([C.reshape(-1, 2), *[X for X, _ in _rings(boundary_poly)]])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    pad = 0.03 * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{run.n_robots} robots, {run.controller}")

    bar = None
    if progress is True:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(frames), desc="render", unit="frame")
    with writer.saving(fig, str(out), dpi):
        for k, i in enumerate(frames):
            rect.set_xy(C[i])
            robots.set_offsets(np.asarray(run.positions[i]))
            label.set_text(f"t = {T[i]:.2f} s")
            writer.grab_frame()
            if bar is not None:
                bar.update(1)
            elif callable(progress):
                progress(k + 1, len(frames))
    if bar is not None:
        bar.close()
    log.info("wrote %s (%d frames)", out, len(frames))
    return out
