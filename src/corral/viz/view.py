"""``view.html``: one self-contained page to look at a plan and a run in a browser.

The page (``view_template.html`` beside this module) is plain HTML, CSS and JavaScript with
its data embedded: no network, no CDN, nothing loaded from elsewhere, so it opens by
double-click from any folder. What it shows is described in docs/view.md.

Data
----
:func:`view_payload` gathers everything the page draws into one JSON document. Large numeric
tables travel as little-endian typed arrays in base64 (``{"dtype": "f8", "shape": [...],
"b64": "..."}``, decoded by the page into ``Float64Array`` / ``Int32Array`` without
parsing text): per cell its slice, district, cost-to-go, successor, its 4-D rows
``A z <= b`` over ``z = (x, y, w, h)`` (m) and the (x, y) box of its vertices; per run
sample ``t``, ``(x, y, θ, w, h)``, the cell, the exact clearance of the true rectangle
(:func:`corral.geometry.rect.clearance`, m) and the robots' positions.

The page cuts the cells of the chosen slice at the chosen ``(w, h)`` itself: each cut is a
2-D polygon in (x, y), the cell's box clipped by its rows ``a_x x + a_y y <= b − a_w w −
a_h h``, so any ``(w, h)`` is exact (no precomputed grid of shapes). Only the selected
slice's cells are cut and drawn, into an off-screen layer that is redrawn only when the slice,
the shape, the colouring or the zoom change; a uniform (x, y) grid over the cut polygons
answers hover in a few row tests (docs/view.md has the timings of a 20 000-cell C-space).
"""

from __future__ import annotations

import base64
import json
import logging
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import RunFileError
from ..fileio import atomic_file
from ..pipeline import Planned
from ..scenario import Scenario
from ..verify import (
    DEFAULT_MAX_DT,
    CheckReport,
    RunFiles,
    adopt_file,
    check_manifest,
    read_run,
    verify_run,
)
from .check import exact_clearance

__all__ = ["encode_array", "plan_payload", "run_payload", "view_payload", "check_plan_matches",
           "read_plan_json", "render_view", "write_view", "write_view_in_folder", "TEMPLATE",
           "DATA_MARK", "MAX_ROBOT_POSITIONS"]

log = logging.getLogger(__name__)

#: The page template (package data) and the mark in it that the JSON document replaces.
TEMPLATE = "view_template.html"
DATA_MARK = "/*__CORRAL_DATA__*/"
_DTYPES = {"f8": "<f8", "f4": "<f4", "i4": "<i4"}
#: Most robot positions (samples × robots) embedded in a page: 32 MB of float64, ~43 MB of
#: base64; a longer run or a larger group is shown without its robots (a warning says so).
MAX_ROBOT_POSITIONS = 2_000_000


def encode_array(a: ArrayLike, dtype: str) -> dict[str, Any]:
    """A NumPy array as ``{"dtype", "shape", "b64"}``: little-endian bytes in base64.

    Parameters
    ----------
    a : array_like
    dtype : {"f8", "f4", "i4"}
        The page decodes ``f8`` as ``Float64Array``, ``f4`` as ``Float32Array``, ``i4`` as
        ``Int32Array``. Non-finite floats (an infinite cost-to-go) are kept as they are.
    """
    arr = np.ascontiguousarray(np.asarray(a), dtype=_DTYPES[dtype])
    return {"dtype": dtype, "shape": list(arr.shape),
            "b64": base64.b64encode(arr.tobytes()).decode("ascii")}


def _ring(P: ArrayLike) -> list[list[float]]:
    return [[float(x), float(y)] for x, y in np.asarray(P, float)[:, :2]]


def _polygon_rings(poly) -> list[dict[str, Any]]:
    """A shapely (multi)polygon as ``[{"shell": ring, "holes": [ring, ...]}]``."""
    out = []
    for part in getattr(poly, "geoms", [poly]):
        if part.is_empty:
            continue
        out.append({"shell": _ring(np.asarray(part.exterior.coords)[:-1]),
                    "holes": [_ring(np.asarray(h.coords)[:-1]) for h in part.interiors]})
    return out


def plan_payload(planned: Planned) -> dict[str, Any]:
    """The plan part of the page's document: workspace, districts, slices, cells, route.

    The cells are those of ``planned.cspace`` (all of them; a lazy build's only); cost-to-go
    and successor come from ``planned.plan`` (``inf`` and ``-1`` everywhere when there is no
    path).
    """
    sc, cs = planned.scenario, planned.cspace
    ws, ab = sc.workspace, sc.abstraction
    n = len(cs.cells)
    lens = np.array([len(c.b) for c in cs.cells], np.int64)
    row_start = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    A = np.vstack([c.A for c in cs.cells]) if n else np.zeros((0, 4))
    b = np.concatenate([c.b for c in cs.cells]) if n else np.zeros(0)
    box = np.array([[c.bbox[0, 0], c.bbox[0, 1], c.bbox[1, 0], c.bbox[1, 1]]
                    for c in cs.cells]).reshape(n, 4)
    plan = planned.plan
    cost = np.asarray(plan.cost_to_go, float) if plan is not None else np.full(n, np.inf)
    succ = np.asarray(plan.successor, np.int64) if plan is not None else np.full(n, -1)
    H, K = ab.shape_rows()
    V = ab.shape_vertices
    route: list[dict[str, Any]] = []
    if plan is not None:
        edges = plan.route_edges
        for i, c in enumerate(plan.route):
            cell = cs.cells[c]
            e = edges[i] if i < len(edges) else None
            route.append({"cell": int(c), "slice": int(cell.slice),
                          "district": int(cell.district),
                          "exit_center": None if e is None else
                          [float(v) for v in e.region.center],
                          "edge": None if e is None else e.kind})
    minx, miny, maxx, maxy = ws.boundary_polygon.bounds
    return {
        "name": sc.name,
        "source": sc.source,
        "status": "ok" if plan is not None else "no_path",
        "message": None if planned.error is None else str(planned.error),
        "complete": bool(cs.complete),
        "bounds": [float(minx), float(miny), float(maxx), float(maxy)],
        "feas": float(sc.tol.feas),
        "boundary": _ring(ws.boundary),
        "obstacles": [r for P in ws.obstacle_polygons for r in _polygon_rings(P)],
        "districts": [_ring(D) for D in cs.districts],
        "required_clearance": float(ws.clearance),
        "slices": [{"lo": float(s.lo), "hi": float(s.hi)} for s in cs.slices],
        "shape_rows": {"H": H.tolist(), "K": K.tolist()},
        "shape_box": [float(V[:, 0].min()), float(V[:, 0].max()),
                      float(V[:, 1].min()), float(V[:, 1].max())] if len(V) else
                     [ab.width[0], ab.width[1], ab.height[0], ab.height[1]],
        "start": [float(v) for v in sc.start.as_array()],
        "goal": [float(v) for v in sc.goal.as_array()],
        "start_cell": None if plan is None else int(plan.start_cell),
        "start_slice": int(cs.cells[plan.start_cell].slice) if plan is not None
        else (cs.slices_of(sc.start.theta) or [0])[0],
        "goal_cells": [] if plan is None else [int(c) for c in plan.goal_cells],
        "cost": None if plan is None else float(plan.cost),
        "route": route,
        "cells": {
            "count": n,
            "slice": encode_array([c.slice for c in cs.cells], "i4"),
            "district": encode_array([c.district for c in cs.cells], "i4"),
            "row_start": encode_array(row_start, "i4"),
            "A": encode_array(A, "f8"),
            "b": encode_array(b, "f8"),
            "box": encode_array(box, "f8"),
            "cost_to_go": encode_array(cost, "f8"),
            "successor": encode_array(succ, "i4"),
        },
    }


def _robot_frames(rf: RunFiles, source: str) -> tuple[np.ndarray | None, int]:
    """``robots.csv`` rows as ``(n, N, 2)`` positions, one frame per abstraction sample (the
    CSV has one row per distinct sample time and robot; a time repeated at a cell transition
    shares its frame), or ``None`` (with a warning) when the rows are not of that form."""
    R = rf.robots
    if R is None or len(R) == 0:
        return None, 0
    ids = np.unique(R[:, 1])
    N = len(ids)
    times = np.unique(rf.t)
    if len(R) != len(times) * N or not np.array_equal(ids, np.arange(N)):
        log.warning("%s: not one row per sample time and robot; robots not shown", source)
        return None, 0
    R = R[np.lexsort((R[:, 1], R[:, 0]))]  # time-major, robot order within a time
    if not np.array_equal(R[::N, 0], times):
        log.warning("%s: robot times differ from abstraction.csv; robots not shown", source)
        return None, 0
    if len(rf.t) * N > MAX_ROBOT_POSITIONS:
        log.warning("%s: %d samples x %d robots is more than the page's %d robot positions "
                    "(MAX_ROBOT_POSITIONS); robots not shown", source, len(rf.t), N,
                    MAX_ROBOT_POSITIONS)
        return None, 0
    frames = R[:, 2:4].reshape(len(times), N, 2)
    return frames[np.searchsorted(times, rf.t)], N


def run_payload(scenario: Scenario, rf: RunFiles, report: CheckReport, *,
                source: str = "robots.csv") -> dict[str, Any]:
    """The run part of the page's document: samples, exact clearance, robots, violations.

    Parameters
    ----------
    scenario : Scenario
    rf : RunFiles
        From :func:`corral.verify.read_run`.
    report : CheckReport
        From :func:`corral.verify.verify_run` on the same folder: its violations are marked.
    source : str
        Names ``robots.csv`` in warnings.
    """
    f = exact_clearance(rf.states, scenario)
    frames, N = _robot_frames(rf, source)
    out: dict[str, Any] = {
        "samples": len(rf.t),
        "t": encode_array(rf.t, "f8"),
        "states": encode_array(rf.states, "f8"),
        "cell": encode_array(rf.cells, "i4"),
        "clearance": encode_array(f, "f8"),
        "robots": None if frames is None else encode_array(frames, "f8"),
        "robot_count": N,
        "radius": float(scenario.group.radius),
        "reached_goal": rf.summary.get("reached_goal"),
        "duration": float(rf.t[-1] - rf.t[0]),
        "check": {"ok": report.ok, "samples": report.samples,
                  "dense_samples": report.dense_samples,
                  "min_clearance": report.min_clearance,
                  "certified_min_clearance": report.certified_min_clearance},
        "violations": [_jsonable(v.to_dict()) for v in report.violations],
    }
    return out


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    """Non-finite floats as ``None`` (JSON has no inf or NaN)."""
    def fix(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v
    return {k: fix(v) for k, v in d.items()}


def check_plan_matches(planned: Planned, plan_json: dict[str, Any], source: str) -> None:
    """Refuse a rebuilt plan that is not the one a folder's ``plan.json`` describes.

    The page draws the cells of ``planned`` with the route of ``plan.json``; they must be the
    same C-space (``cspace_hash``, ``cells``) and the same route (``path``'s cells).

    Raises
    ------
    RunFileError
        Naming ``source`` (the ``plan.json`` path) and the key that differs.
    """
    want_hash = plan_json.get("cspace_hash")
    if want_hash is not None and want_hash != planned.cspace.cspace_hash:
        raise RunFileError("was written for another workspace or abstraction than the scenario "
                           "(cspace_hash differs)", source=source, key="cspace_hash")
    cells = plan_json.get("cells")
    if cells is not None and cells != len(planned.cspace.cells):
        raise RunFileError(f"has {cells} cells but the rebuilt plan has "
                           f"{len(planned.cspace.cells)} (written with --lazy? pass the same "
                           "options as to plan/run)", source=source, key="cells")
    path = plan_json.get("path", [])
    if not isinstance(path, list):
        raise RunFileError("expected a list", source=source, key="path")
    want = [p.get("cell") if isinstance(p, dict) else None for p in path]
    got = list(planned.plan.route) if planned.plan is not None else []
    if want != got:
        raise RunFileError(f"route {want} differs from the plan rebuilt from the scenario "
                           f"({got}): same scenario and options (--lazy, --cspace)?",
                           source=source, key="path")


def read_plan_json(run_dir: str | Path) -> dict[str, Any]:
    """``run_dir/plan.json`` as a dict.

    Raises
    ------
    RunFileError
        Missing, not JSON, or not an object.
    """
    path = Path(run_dir) / "plan.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise RunFileError("file not found", source=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunFileError(f"not valid JSON: {exc}", source=str(path)) from None
    if not isinstance(data, dict):
        raise RunFileError("expected a JSON object", source=str(path))
    return data


def view_payload(planned: Planned, run_dir: str | Path | None = None, *,
                 max_dt: float = DEFAULT_MAX_DT) -> dict[str, Any]:
    """The page's whole document for ``planned`` and, when ``run_dir`` holds
    ``abstraction.csv``, its run (re-verified with :func:`corral.verify.verify_run`).

    Parameters
    ----------
    planned : Planned
        The plan whose cells are drawn; checked against ``run_dir/plan.json`` when given.
    run_dir : path, optional
        A folder written by ``corral plan --out`` or ``corral run --out``.
    max_dt : float
        Longest interpolation sub-step of the verification, s.

    Raises
    ------
    RunFileError
        A missing or garbled file, a folder whose ``manifest.json`` is missing or does not
        match its files (:func:`corral.verify.check_manifest`), or a ``plan.json`` that is
        not ``planned``'s plan.
    """
    doc: dict[str, Any] = {"format": "corral-view", "version": 1, "plan": plan_payload(planned),
                           "run": None}
    if run_dir is None:
        return doc
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFileError("folder not found", source=str(d))
    is_run = (d / "abstraction.csv").exists()
    if not is_run:  # a run folder's manifest is checked by verify_run, with its command
        check_manifest(d)
    pj = d / "plan.json"
    plan_json = read_plan_json(d)
    check_plan_matches(planned, plan_json, str(pj))
    doc["folder"] = str(d)
    if is_run:
        report = verify_run(planned.scenario, d, max_dt=max_dt)
        rf = read_run(d)
        doc["run"] = run_payload(planned.scenario, rf, report, source=str(d / "robots.csv"))
    return doc


def render_view(doc: dict[str, Any]) -> str:
    """The page: the template with ``doc`` embedded as JSON (every ``<`` written ``\\u003c``,
    so no string in the data can close the script element or open a comment)."""
    template = resources.files("corral.viz").joinpath(TEMPLATE).read_text(encoding="utf-8")
    data = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    data = data.replace("<", "\\u003c")
    if template.count(DATA_MARK) != 1:  # pragma: no cover - a broken package
        raise RuntimeError(f"{TEMPLATE}: expected one {DATA_MARK}")
    return template.replace(DATA_MARK, data)


def write_view_in_folder(doc: dict[str, Any], folder: str | Path, path: str | Path) -> Path:
    """:func:`write_view`, and when the page lands in ``folder`` (a corral output folder),
    record it in the folder's manifest (:func:`corral.verify.add_to_manifest`), so that
    ``corral check`` still accepts the folder. If that fails, the page is removed again."""
    return adopt_file(folder, write_view(doc, path))


def write_view(doc: dict[str, Any], path: str | Path) -> Path:
    """Write the page atomically (a temporary file in the same folder, then renamed)."""
    path = Path(path)
    html = render_view(doc)
    with atomic_file(path) as fh:
        fh.write(html.encode("utf-8"))
    return path
