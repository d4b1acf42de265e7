"""Re-certify a policy or C-space file against its scenario with exact geometry.

A file's hash, checksum and counts say only that it is the file someone wrote; anyone can
recompute them. This module trusts none of them: it re-derives the C-obstacles from the
scenario and proves, cell by cell and exit region by exit region, what the controller's
safety argument needs (METHOD.md sections 2-6; docs/certify.md):

(a) no cell P (a 4-D polytope in z = (x, y, w, h), of θ-slice k) meets the interior of the
    C-obstacle ``CO_k(B)`` of any convex obstacle piece B (clearance included): one LP per
    (cell, piece) pair that survives a proved distance prune, maximising the slack t by which
    a point of P lies inside every row of ``CO_k(B)``;
(b) the workspace rows and the shape rows hold on all of P (one LP per row);
(c) the file's slices are the scenario's, and the over-approximation κ used for the rows is
    the one valid for the scenario's shapes (derived here, not read from anywhere);
(d) every exit region lies in its cell and in its successor's cell (rows matched exactly, else
    one LP per row), on the cell's exit facet, in the θ range; its centre and ball lie inside
    it; for a policy also the field's ε and ρ satisfy the invariance conditions of
    METHOD.md 6;
(e) for a policy: cost-to-go strictly decreases along successors (so no cycles) and the goal
    cells hold the goal;
(f) K states per cell (seeded), sampled on the boundary and inside, are checked with the exact
    true-rectangle clearance (:func:`corral.geometry.rect.clearance`, shapely; no C-space code),
    which would catch a wrong C-obstacle row.

The C-obstacle and workspace rows are derived here by a separating-axis argument of this
module's own (:func:`cobstacle_rows`), not by :mod:`corral.cspace.rows` (the tests check that
the two agree). Every LP answer is proved, not trusted: "safe" needs the LP's dual solution to
give an upper bound on the LP's maximum (weak duality, evaluated in NumPy with the variables'
box) below the tolerance; "unsafe" needs the LP's point to pass the constraints in NumPy, and
it is reported as the witness state. An LP the solver cannot settle either way is reported as
an ``uncertified`` violation: the certificate never rests on the solver's own status.

Layer: verify. It imports geometry, scenario, planning and policy; nothing below imports it,
not even inside a function (tests/test_layers.py). Loading with certification therefore lives
here: :func:`load_policy` (``scenario=``; ``corral.load_policy`` calls it, and imports this
module only when a scenario is given, so that reading a policy needs NumPy only) and
:func:`load_graph` (``certify=True``), which read with :func:`corral.policy.load_policy` and
:func:`corral.planning.store.load_graph`, then certify.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import repeat
from pathlib import Path
from typing import Any, NamedTuple

import highspy
import numpy as np
import shapely
from numpy.typing import NDArray

from .errors import CertificationError, PolicyError, ScenarioError
from .geometry.angles import TWO_PI, offset_from, offset_near, remainder_near
from .geometry.rect import clearance as true_clearance
from .geometry.rect import rectangles
from .limits import DEFAULT_LIMITS, Limits
from .planning import store
from .planning.graph import CellGraph, Edge, EdgeTable
from .policy import KIND_EXIT, KIND_GOAL, KIND_NONE, Policy, read_policy
from .policy import load_policy as read_checked_policy
from .scenario import Scenario
from .tolerance import FACET_MATCH, Tolerance

__all__ = ["Violation", "CertifyReport", "certify_file", "certify_policy", "certify_graph",
           "raise_if_unsafe", "cobstacle_rows", "workspace_rows", "slice_geometry",
           "file_kind", "load_policy", "load_graph", "DEFAULT_SAMPLES"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]

#: A row of an LP counts as active at the solution when its slack is at most
#: ``ACTIVE_REL * (1 + |u|)`` (dimensionless, relative to the row's bound u): HiGHS's own
#: feasibility tolerance is 1e-7. Numerical, not a scene tolerance.
ACTIVE_REL = 1e-7
#: Relative slack (dimensionless) when comparing a file's stored tolerances with the
#: scenario's: the same float written and read back, not a geometric tolerance.
SAME_FLOAT_REL = 1e-12
#: States sampled per cell for the true-rectangle check (f), ``corral certify --samples``.
DEFAULT_SAMPLES = 8
_THETAS = 9  # angles tried per witness state (the true rectangle's worst angle in the slice)
_CHUNK = 64  # LP blocks per HiGHS solve
_GROUP = 64  # HiGHS solves per group of :meth:`_Solver._plain` (bounds its temporaries)

KINDS = ("cobstacle", "workspace", "shape", "slice", "tolerance", "exit", "field",
         "successor", "goal", "sample", "uncertified")


# ------------------------------------------------------------------------------ the report
@dataclass(frozen=True)
class Violation:
    """One thing a file claims that does not hold.

    Attributes
    ----------
    kind : str
        ``"cobstacle"`` (the cell meets a C-obstacle's interior), ``"workspace"``,
        ``"shape"`` (a workspace or shape row fails somewhere in the cell), ``"slice"``,
        ``"tolerance"`` (the file's slices or tolerances are not the scenario's), ``"exit"``
        (an exit region not in its cell or successor, off the exit facet, out of θ range, or
        its ball outside it), ``"field"`` (ε or ρ break the invariance conditions),
        ``"successor"`` (cost-to-go does not decrease), ``"goal"`` (a goal cell without the
        goal), ``"sample"`` (a sampled state's true rectangle is too close), ``"uncertified"``
        (an LP the solver could not settle: not proved safe).
    cell : int or None
        The cell (``None`` for the whole file).
    slice : int or None
    message : str
    witness : tuple of float or None
        A state ``(x, y, θ, w, h)`` of the cell (m, rad) where it fails, when there is one.
    value : float or None
        The offending number (a depth or a distance, m).
    edge : int or None
        The C-space file's edge, for exit regions.
    """

    kind: str
    cell: int | None
    slice: int | None
    message: str
    witness: tuple[float, ...] | None = None
    value: float | None = None
    edge: int | None = None

    def __str__(self) -> str:
        where = "file" if self.cell is None else f"cell {self.cell}"
        if self.slice is not None:
            where += f" (slice {self.slice})"
        if self.edge is not None:
            where += f", edge {self.edge}"
        w = ("; witness (x, y, θ, w, h) = (" + ", ".join(f"{v:.6g}" for v in self.witness)
             + ")") if self.witness is not None else ""
        return f"{where}: {self.kind}: {self.message}{w}"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "cell": self.cell, "slice": self.slice,
                "message": self.message, "edge": self.edge, "value": self.value,
                "witness": list(self.witness) if self.witness is not None else None}


@dataclass(frozen=True)
class CertifyReport:
    """The result of a certification.

    Attributes
    ----------
    source : str
        The file (or "" for an object in memory).
    file_kind : {"policy", "cspace"}
    cells, exits, slices, obstacles : int
        What was checked: cells, exit regions (a policy's exits; a C-space's edges), slices,
        convex obstacle pieces of the scenario.
    empty_cells : int
        Cells whose rows are infeasible (no state: nothing to prove).
    lps : int
        LP blocks solved; ``pairs``: (cell, obstacle piece) pairs that needed an LP.
    samples : int
        States checked with the true rectangle.
    seconds : float
    checksum_ok : bool or None
        A policy file's checksum (not used for the verdict); ``None`` for a C-space.
    violations : tuple of Violation
    """

    source: str
    file_kind: str
    cells: int
    exits: int
    slices: int
    obstacles: int
    empty_cells: int
    lps: int
    pairs: int
    samples: int
    seconds: float
    checksum_ok: bool | None
    violations: tuple[Violation, ...]
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def unsafe_cells(self) -> tuple[int, ...]:
        """The cells with a violation, ascending."""
        return tuple(sorted({v.cell for v in self.violations if v.cell is not None}))

    def first(self) -> Violation | None:
        """The violation to name: a whole-file one first, then the least cell whose own
        states are unsafe (C-obstacle, workspace, shape, sample), then the least cell with
        any other violation (its exit, field, successor, goal; an unsettled LP)."""
        if not self.violations:
            return None
        own = ("cobstacle", "workspace", "shape", "sample")
        return min(self.violations, key=lambda v: (v.cell is not None, v.kind not in own,
                                                   v.cell or 0, KINDS.index(v.kind)))

    def summary(self) -> str:
        """One line: what was proved, or the first unsafe cell and how many."""
        name = self.source or f"the {self.file_kind}"
        if self.ok:
            return (f"{name}: certified: {self.cells} cells"
                    + (f" ({self.empty_cells} empty)" if self.empty_cells else "")
                    + f", {self.exits} exit regions, {self.slices} slices against "
                    f"{self.obstacles} obstacle pieces: every cell and exit region is safe "
                    f"({self.lps} LPs, {self.samples} sampled states, {self.seconds:.2f} s)")
        v = self.first()
        n = len(self.unsafe_cells)
        m = len(self.violations)
        cells = f"{n} unsafe cell{'s' if n != 1 else ''} of {self.cells}, " if n else ""
        return (f"{name}: not certified: {v}; {cells}{m} violation{'s' if m != 1 else ''}")

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "file_kind": self.file_kind, "ok": self.ok,
                "cells": self.cells, "exits": self.exits, "slices": self.slices,
                "obstacles": self.obstacles, "empty_cells": self.empty_cells, "lps": self.lps,
                "pairs": self.pairs, "samples": self.samples, "seconds": self.seconds,
                "checksum_ok": self.checksum_ok, "unsafe_cells": list(self.unsafe_cells),
                "violations": [v.to_dict() for v in self.violations]}


def raise_if_unsafe(report: CertifyReport) -> CertifyReport:
    """``report`` when it is ok; else a :class:`~corral.errors.CertificationError` (exit 4)
    whose message names the first unsafe cell and how many there are."""
    if not report.ok:
        raise CertificationError(report.summary(), report)
    return report


# ------------------------------------------------------------------------------ geometry
@dataclass(frozen=True, eq=False)
class SliceGeometry:
    """One θ-slice ``[lo, hi]`` (rad) and its over-approximating box, derived here.

    ``[W, H] = M @ [w, h]`` are the half-extents along the axes ``r1, r2`` at the middle angle,
    ``M = [[κ/2, σ/2], [σ/2, κ/2]]``, ``σ = sin(min(δ, π/2))``, ``δ = (hi − lo)/2``.
    """

    lo: float
    hi: float
    kappa: float
    M: FloatArray
    axes: FloatArray

    def box_coefficients(self, U: FloatArray) -> FloatArray:
        """(m, 2): ``h_box(u) = q(u)·(w, h)`` for the rows u of U (m, 2)."""
        P = np.abs(U @ self.axes.T)
        return P @ self.M


def slice_geometry(scenario: Scenario) -> tuple[SliceGeometry, ...]:
    """The scenario's slices and boxes, derived from the abstraction alone.

    Why κ is valid: a rectangle (w, h) at angle mid + φ, |φ| <= δ, projects on r1 to half-width
    ``f(φ) = (w/2)|cos φ| + (h/2)|sin φ|``. With κ = 1 and σ = sin(min(δ, π/2)) the box bounds
    it for every shape. κ = cos δ is used only when δ < π/4 and every shape allowed by the rows
    (their polygon's vertices suffice: the conditions are linear) has h >= w tan δ and
    w >= h tan δ: then f'(φ) = (h/2) cos φ − (w/2) sin φ >= 0 on [0, δ], so f peaks at δ.
    """
    ab = scenario.abstraction
    tol = scenario.tol
    q = ab.num_slices
    d = ab.slice_width
    off = ab.slice_offset
    off = offset_near(off)  # in [-π, π)
    delta = d / 2.0
    kappa = 1.0
    if delta < math.pi / 4:
        t = math.tan(delta)
        V = np.asarray(ab.shape_vertices, float)
        if np.all(V[:, 1] - t * V[:, 0] >= -tol.feas) and np.all(V[:, 0] - t * V[:, 1]
                                                                 >= -tol.feas):
            kappa = math.cos(delta)
    sig = math.sin(min(delta, math.pi / 2))
    M = np.array([[kappa / 2, sig / 2], [sig / 2, kappa / 2]])
    out = []
    for k in range(q):
        lo = off + k * d
        mid = lo + delta
        axes = np.array([[math.cos(mid), math.sin(mid)], [-math.sin(mid), math.cos(mid)]])
        out.append(SliceGeometry(lo, lo + d, kappa, M, axes))
    return tuple(out)


def _unit(A: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    n = np.linalg.norm(A, axis=1)
    keep = n > 0
    return A[keep] / n[keep, None], b[keep] / n[keep]


def cobstacle_rows(piece: FloatArray, sl: SliceGeometry, margin: float
                   ) -> tuple[FloatArray, FloatArray]:
    """Rows ``G z <= f`` (unit normals) over z = (x, y, w, h) of the C-obstacle of the convex
    polygon ``piece`` for slice ``sl``, with clearance ``margin`` (m).

    Separating axes: two convex polygons are disjoint iff some edge normal of one separates
    them. The box's edge normals are ±r1, ±r2; the piece's are its outward edge normals n_i.
    Along u the box centred at c covers ``[u·c − h_box(u), u·c + h_box(u)]`` with
    ``h_box(u) = W|u·r1| + H|u·r2|`` and the piece grown by the margin reaches
    ``h_B(u) + margin``, so the box meets the grown piece (on every axis) iff
    ``u·c − h_box(u) <= h_B(u) + margin`` for all those u (with −u on the other side). The
    grown piece contains every point within ``margin`` of B, so a state outside the interior
    of these rows has its box, and its true rectangle, at least ``margin`` from B. The normals'
    orientation is taken from the piece's centroid, so the vertex order does not matter.
    """
    V = np.asarray(piece, float)
    E = np.roll(V, -1, axis=0) - V
    N = np.column_stack([E[:, 1], -E[:, 0]])
    ln = np.linalg.norm(N, axis=1)
    N, mids = N[ln > 0] / ln[ln > 0, None], (V + 0.5 * E)[ln > 0]
    flip = np.einsum("ij,ij->i", N, mids - V.mean(axis=0)) < 0
    N[flip] = -N[flip]
    U = np.vstack([sl.axes, -sl.axes, N])
    hB = np.max(U @ V.T, axis=1)
    G = np.column_stack([U, -sl.box_coefficients(U)])
    return _unit(G, hB + margin)


def workspace_rows(G: FloatArray, e: FloatArray, sl: SliceGeometry, margin: float
                   ) -> tuple[FloatArray, FloatArray]:
    """Rows keeping the box at least ``margin`` inside the convex ``{p : G p <= e}``:
    the box's farthest point along g is ``g·c + h_box(g)``."""
    G = np.asarray(G, float)
    return _unit(np.column_stack([G, sl.box_coefficients(G)]), np.asarray(e, float) - margin)


@dataclass(frozen=True, eq=False)
class _Scene:
    """Everything derived from the scenario once: slices, obstacle pieces, rows, boxes."""

    scenario: Scenario
    tol: Tolerance
    margin: float
    slices: tuple[SliceGeometry, ...]
    pieces: tuple[FloatArray, ...]
    piece_center: FloatArray  # (o, 2)
    piece_radius: FloatArray  # (o,)
    shape_A: FloatArray
    shape_b: FloatArray
    lo: FloatArray  # (4,) the variables' box for every LP (the domain, enlarged)
    up: FloatArray
    co: dict = field(default_factory=dict)
    ws: dict = field(default_factory=dict)

    @classmethod
    def of(cls, scenario: Scenario) -> _Scene:
        ws = scenario.workspace
        pieces = tuple(np.asarray(p, float) for p in ws.convex_obstacles)
        if pieces:
            cen = np.array([0.5 * (p.min(axis=0) + p.max(axis=0)) for p in pieces])
            rad = np.array([float(np.max(np.linalg.norm(p - c, axis=1)))
                            for p, c in zip(pieces, cen, strict=True)])
        else:
            cen, rad = np.zeros((0, 2)), np.zeros(0)
        H, K = scenario.abstraction.shape_rows()
        sA, sb = _unit(np.column_stack([np.zeros((len(H), 2)), H]), np.asarray(K, float))
        B = np.asarray(ws.boundary, float)
        SV = np.asarray(scenario.abstraction.shape_vertices, float)
        dlo = np.concatenate([B.min(axis=0), SV.min(axis=0)])
        dup = np.concatenate([B.max(axis=0), SV.max(axis=0)])
        span = float(np.max(dup - dlo)) + 1.0
        return cls(scenario, scenario.tol, float(ws.clearance), slice_geometry(scenario),
                   pieces, cen, rad, sA, sb, dlo - span, dup + span)

    def co_rows(self, k: int, j: int) -> tuple[FloatArray, FloatArray]:
        key = (k, j)
        if key not in self.co:
            self.co[key] = cobstacle_rows(self.pieces[j], self.slices[k], self.margin)
        return self.co[key]

    def ws_rows(self, k: int) -> tuple[FloatArray, FloatArray]:
        if k not in self.ws:
            G, e = self.scenario.workspace.hull_rows
            self.ws[k] = workspace_rows(G, e, self.slices[k], self.margin)
        return self.ws[k]

    @property
    def T(self) -> float:
        """A bound on |slack| for every LP point in the box (m)."""
        return 4.0 * (float(np.max(np.abs(np.concatenate([self.lo, self.up]))))
                      + float(np.max(np.abs(self.up - self.lo))) + 1.0)


# ------------------------------------------------------------------------------ LPs
class _LP(NamedTuple):
    """maximise ``c·x`` subject to ``M x <= u``, ``E x = e``, ``lo <= x <= up``.

    A named tuple, not a frozen dataclass: a city map makes ~300,000 of these (and of
    :class:`_Sol`), and a frozen dataclass's ``__init__`` (one ``object.__setattr__`` per
    field) cost ~1 s of the certification there; a tuple is as immutable."""

    M: FloatArray
    u: FloatArray
    c: FloatArray
    lo: FloatArray
    up: FloatArray
    E: FloatArray | None = None
    e: FloatArray | None = None


class _Sol(NamedTuple):
    """``bound``: a proved upper bound on the maximum (weak duality; +inf when none);
    ``x``/``value``: the solver's point and its objective (None when there is none);
    ``feasible``: the point passes the constraints in NumPy within ``feas``. (A named tuple
    for the reason given at :class:`_LP`.)"""

    bound: float
    value: float | None
    x: FloatArray | None
    feasible: bool
    infeasible: bool = False


def _sols(bound: list[float], value: list[float], X: FloatArray, feasible: list[bool]
          ) -> list[_Sol]:
    """``[_Sol(bound[t], value[t], X[t], feasible[t]) for t ...]`` (X's rows as views), made
    by ``tuple.__new__`` in C: a named tuple's own ``__new__`` is a Python function, ~0.4 s
    for a city map's 301,182 solutions."""
    return list(map(tuple.__new__, repeat(_Sol), zip(bound, value, X, feasible,
                                                      repeat(False))))


class _Solver:
    """Block-diagonal batches of small LPs in one HiGHS instance of its own."""

    def __init__(self, feas: float):
        self.feas = feas
        self.count = 0
        # the plain binding: exported in highspy.__all__ but missing from its __init__.pyi
        h = highspy._Highs()  # type: ignore[attr-defined]
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)
        h.setOptionValue("presolve", "off")
        h.setOptionValue("solver", "simplex")
        self.h = h

    def solve(self, lps: Sequence[_LP]) -> list[_Sol]:
        """The LPs' solutions, in order: HiGHS solves them in block-diagonal batches of
        ``_CHUNK`` (a batch that does not end optimal is solved LP by LP)."""
        if lps and all(lp.E is None for lp in lps):
            d = len(lps[0].c)
            if all(len(lp.c) == d and len(lp.M) for lp in lps):
                out: list[_Sol] = []
                for i in range(0, len(lps), _CHUNK * _GROUP):
                    out.extend(self._plain(lps[i:i + _CHUNK * _GROUP], d))
                return out
        out = []
        for i in range(0, len(lps), _CHUNK):
            part = lps[i:i + _CHUNK]
            res = self._batch(part)
            if res is None:
                res = []
                for lp in part:
                    r = self._batch([lp])
                    res.extend(r if r is not None else [self._alone_failed(lp)])
            out.extend(res)
        return out

    def _plain(self, lps: Sequence[_LP], d: int) -> list[_Sol]:
        """:meth:`solve` for LPs of dimension d without equality rows, each with a row: the
        same HiGHS calls as :meth:`_batch` makes chunk by chunk, with the same arrays (here
        slices of arrays made once for all the chunks), and the same bounds, points and
        feasibility, evaluated once for all the chunks (the sums within each LP's rows, by
        reduceat and per-row reductions, are those of a chunk: the same numbers). Written
        so because assembling and evaluating 4,708 chunks one by one cost ~2 s of NumPy
        calls on a city map."""
        inf = highspy.kHighsInf
        n = len(lps)
        nrows = np.array([len(lp.M) for lp in lps])
        M = np.concatenate([lp.M for lp in lps])
        rup = np.concatenate([lp.u for lp in lps])
        C = np.concatenate([lp.c for lp in lps]).reshape(n, d)
        LO = np.concatenate([lp.lo for lp in lps]).reshape(n, d)
        UP = np.concatenate([lp.up for lp in lps]).reshape(n, d)
        rstart = np.concatenate([[0], np.cumsum(nrows)])
        owner = np.repeat(np.arange(n), nrows)
        cols = np.arange(d)[None, :]
        X = np.zeros((n, d))
        y = np.zeros(len(M))
        alone: dict[int, _Sol] = {}
        h = self.h
        fmt = int(highspy.MatrixFormat.kRowwise)
        for c0 in range(0, n, _CHUNK):
            c1 = min(c0 + _CHUNK, n)
            k = c1 - c0
            r0, r1 = int(rstart[c0]), int(rstart[c1])
            nr = r1 - r0
            index = ((owner[r0:r1] - c0)[:, None] * d + cols).astype(np.int32).ravel()
            start = np.arange(0, nr * d + 1, d, dtype=np.int32)
            h.passModel(k * d, nr, nr * d, fmt, 1, 0.0, -C[c0:c1].ravel(), LO[c0:c1].ravel(),
                        UP[c0:c1].ravel(), np.full(nr, -inf), rup[r0:r1], start, index,
                        M[r0:r1].ravel(), np.zeros(k * d, np.int32))
            h.run()
            self.count += k
            if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
                for t in range(c0, c1):  # as solve() does after a failed batch
                    got = self._batch([lps[t]])
                    alone[t] = got[0] if got is not None else self._alone_failed(lps[t])
                continue
            sol = h.getSolution()
            X[c0:c1] = np.array(sol.col_value, float).reshape(k, d)
            y[r0:r1] = -np.array(sol.row_dual, float)
        # as _batch (no equality rows: its np.where(iseq, y, max(y, 0)) is max(y, 0))
        y = np.maximum(y, 0.0)
        first = rstart[:-1]
        R = C - np.add.reduceat(y[:, None] * M, first, axis=0)
        bound = (np.add.reduceat(y * rup, first)
                 + np.sum(np.maximum(R * LO, R * UP), axis=1))
        act = np.einsum("ij,ij->i", M, X[owner])
        feasible = (np.maximum.reduceat(act - rup, first) <= self.feas) & np.all(
            (X >= LO - self.feas) & (X <= UP + self.feas), axis=1)
        value = np.einsum("ij,ij->i", C, X)
        bl = np.where(np.isfinite(bound), bound, math.inf).tolist()
        out = _sols(bl, value.tolist(), X, feasible.tolist())
        for t, one in alone.items():
            out[t] = one
        return out

    def tighten(self, lp: _LP, sol: _Sol) -> _Sol:
        """A better dual bound for a solution whose bound is loose: the multipliers of the
        rows active at the solver's point, re-fitted by non-negative least squares
        (``Mᵀy = c``), then the same weak-duality bound. Any ``y >= 0`` gives a valid
        bound, so this can only help."""
        if sol.x is None:
            return sol
        from scipy.optimize import nnls

        x = sol.x
        slack = lp.u - lp.M @ x
        act = np.flatnonzero(slack <= ACTIVE_REL * (1.0 + np.abs(lp.u)))
        parts = [lp.M[act]]
        offs = [lp.u[act]]
        if lp.E is not None and lp.e is not None and len(lp.E):
            parts += [lp.E, -lp.E]
            offs += [lp.e, -lp.e]
        Mt = np.vstack(parts) if parts else np.zeros((0, len(lp.c)))
        if not len(Mt):
            return sol
        try:
            y, _ = nnls(Mt.T, lp.c)
        except (ValueError, RuntimeError):  # pragma: no cover - nnls gives up
            return sol
        r = lp.c - Mt.T @ y
        bound = float(np.concatenate(offs) @ y + np.sum(np.maximum(r * lp.lo, r * lp.up)))
        if math.isfinite(bound) and bound < sol.bound:
            return _Sol(bound, sol.value, sol.x, sol.feasible)
        return sol

    def _alone_failed(self, lp: _LP) -> _Sol:
        st = self.h.getModelStatus()
        return _Sol(math.inf, None, None, False,
                    infeasible=st == highspy.HighsModelStatus.kInfeasible)

    def _batch(self, part: Sequence[_LP]) -> list[_Sol] | None:
        """One solve of the block-diagonal LP of ``part`` (all of one dimension d); None
        when it does not end optimal. The bounds and feasibility are evaluated for all
        blocks at once (rows stacked, sums per block by ``reduceat``)."""
        inf = highspy.kHighsInf
        d = len(part[0].c)
        k = len(part)
        # (np.concatenate, not np.vstack: the same arrays for these 2-D rows and 1-D vectors
        # of length d, without vstack's per-argument atleast_2d, ~2 s on a city map)
        if any(lp.E is not None for lp in part):
            Ms, lo_r, up_r, eq = [], [], [], []
            for lp in part:
                if lp.E is None or lp.e is None or not len(lp.E):
                    Ms.append(lp.M)
                    lo_r.append(np.full(len(lp.M), -inf))
                    up_r.append(lp.u)
                    eq.append(np.zeros(len(lp.M), bool))
                    continue
                ne = len(lp.E)
                Ms.append(np.concatenate([lp.M, lp.E]))
                lo_r.append(np.concatenate([np.full(len(lp.M), -inf), lp.e]))
                up_r.append(np.concatenate([lp.u, lp.e]))
                eq.append(np.concatenate([np.zeros(len(lp.M), bool), np.ones(ne, bool)]))
            rlo, rup, iseq = np.concatenate(lo_r), np.concatenate(up_r), np.concatenate(eq)
        else:  # no equality rows
            Ms = [lp.M for lp in part]
            rup = np.concatenate([lp.u for lp in part])
            rlo = np.full(len(rup), -inf)
            iseq = np.zeros(len(rup), bool)
        M = np.concatenate(Ms)
        nrows = np.array([len(x) for x in Ms])
        owner = np.repeat(np.arange(k), nrows)
        nr = len(M)
        index = (owner[:, None] * d + np.arange(d)[None, :]).astype(np.int32).ravel()
        start = np.arange(0, nr * d + 1, d, dtype=np.int32)
        C = np.concatenate([lp.c for lp in part]).reshape(k, d)
        LO = np.concatenate([lp.lo for lp in part]).reshape(k, d)
        UP = np.concatenate([lp.up for lp in part]).reshape(k, d)
        h = self.h
        h.passModel(k * d, nr, nr * d, int(highspy.MatrixFormat.kRowwise), 1, 0.0,
                    -C.ravel(), LO.ravel(), UP.ravel(), rlo, rup, start,
                    index, np.ascontiguousarray(M).ravel(), np.zeros(k * d, np.int32))
        h.run()
        self.count += k
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            return None
        sol = h.getSolution()
        X = np.array(sol.col_value, float).reshape(k, d)
        y = -np.array(sol.row_dual, float)
        y = np.where(iseq, y, np.maximum(y, 0.0))
        first = np.concatenate([[0], np.cumsum(nrows)[:-1]])
        R = C - np.add.reduceat(y[:, None] * M, first, axis=0)
        bound = (np.add.reduceat(y * rup, first)
                 + np.sum(np.maximum(R * LO, R * UP), axis=1))
        act = np.einsum("ij,ij->i", M, X[owner])
        viol = np.where(iseq, np.abs(act - rup), act - rup)
        feasible = (np.maximum.reduceat(viol, first) <= self.feas) & np.all(
            (X >= LO - self.feas) & (X <= UP + self.feas), axis=1)
        value = np.einsum("ij,ij->i", C, X)
        # the same numbers as float(bound[t]) (+inf unless finite), float(value[t]) and
        # bool(feasible[t]) per block, converted at once
        bl = np.where(np.isfinite(bound), bound, math.inf).tolist()
        vl = value.tolist()
        fl = feasible.tolist()
        return _sols(bl, vl, X, fl)


# ------------------------------------------------------------------------------ cells
@dataclass
class _Work:
    """What a certification accumulates."""

    scene: _Scene
    solver: _Solver
    violations: list[Violation] = field(default_factory=list)
    pairs: int = 0
    pruned: int = 0
    samples: int = 0
    empty: int = 0

    def add(self, *args: Any, **kw: Any) -> None:
        self.violations.append(Violation(*args, **kw))


def _witness(scene: _Scene, z: FloatArray, k: int) -> tuple[tuple[float, ...], float]:
    """The state of the slice at z = (x, y, w, h) whose true rectangle is closest to the
    blocked region (over ``_THETAS`` angles), and that distance (m)."""
    sl = scene.slices[k]
    th = np.linspace(sl.lo, sl.hi, _THETAS)
    S = np.column_stack([np.full(_THETAS, z[0]), np.full(_THETAS, z[1]), th,
                         np.full(_THETAS, max(z[2], 0.0)), np.full(_THETAS, max(z[3], 0.0))])
    d = true_clearance(S, scene.scenario.workspace.blocked)
    i = int(np.argmin(d))
    return tuple(float(v) for v in S[i]), float(d[i])


def _cells(work: _Work, cell_slice: NDArray, As: Sequence[FloatArray],
           bs: Sequence[FloatArray], samples: int, rng: np.random.Generator) -> None:
    """Checks (a), (b) and (f) for every cell ``P_i = {As[i] z <= bs[i]}`` of slice
    ``cell_slice[i]`` (slices already checked to be the scenario's)."""
    sc, tol, solver = work.scene, work.scene.tol, work.solver
    n = len(As)
    lo, up = sc.lo, sc.up
    cap = float(np.max(up - lo))
    # Chebyshev balls of P ∩ box: an interior point for sampling, and emptiness
    # (the objective and the variables' box are one array each, shared by the LPs, which
    # only read them)
    c_r, lo_r, up_r = np.array([0, 0, 0, 0, 1.0]), np.append(lo, -cap), np.append(up, cap)
    cheb = solver.solve([_LP(np.column_stack([A, np.linalg.norm(A, axis=1)]), b, c_r, lo_r,
                             up_r) for A, b in zip(As, bs, strict=True)])
    live = np.zeros(n, bool)
    centers = np.zeros((n, 4))
    radii = np.zeros(n)
    for i, s in enumerate(cheb):
        if s.x is None or s.value is None or not s.feasible:
            work.add("uncertified", i, int(cell_slice[i]), "the LP for an interior point of "
                     "the cell did not settle")
            continue
        if s.value < 0:  # P ∩ box is empty: P is empty, or lies outside the workspace
            far = solver.solve([_LP(np.column_stack([As[i], np.linalg.norm(As[i], axis=1)]),
                                    bs[i], np.array([0, 0, 0, 0, 1.0]),
                                    np.append(lo - 1e6 * cap, -cap),
                                    np.append(up + 1e6 * cap, cap))])[0]
            if far.x is not None and far.value is not None and far.feasible and far.value < 0:
                work.empty += 1
            else:
                work.add("workspace", i, int(cell_slice[i]), "the cell lies outside the "
                         "workspace (and the shapes' range)")
            continue
        live[i] = True
        centers[i], radii[i] = s.x[:4], s.value
    ids = np.flatnonzero(live)
    # (b) workspace and shape rows, and the cell's box (8 LPs: ± each coordinate)
    lps: list[_LP] = []
    tags: list[tuple[int, str, float]] = []
    axis: list[tuple[int, str, float, FloatArray]] = []
    # the rows of a slice, and which are ±e_j (a function of the row alone), once per slice
    rows_of: dict[int, list[tuple[str, float, FloatArray, bool]]] = {}
    units = []
    for j in range(4):
        for sgn in (1.0, -1.0):
            c = np.zeros(4)
            c[j] = sgn
            units.append(c)
    axis_of = {id(c): (int(np.flatnonzero(c)[0]), int(c[np.flatnonzero(c)[0]] > 0))
               for c in units}
    for i in ids.tolist():
        A, b, k = As[i], bs[i], int(cell_slice[i])
        if k not in rows_of:
            Aw, bw = sc.ws_rows(k)
            rows_of[k] = [(what, float(e), g, bool(np.count_nonzero(g) == 1
                                                   and abs(np.sum(g)) == 1.0))
                          for what, (R, f) in (("workspace", (Aw, bw)),
                                               ("shape", (sc.shape_A, sc.shape_b)))
                          for g, e in zip(R, f, strict=True)]
        for what, e, g, on_axis in rows_of[k]:
            if on_axis:
                axis.append((int(i), what, e, g))  # answered by the box's LPs
                continue
            lps.append(_LP(A, b, g, lo, up))
            tags.append((int(i), what, e))
        for c in units:
            lps.append(_LP(A, b, c, lo, up))
            tags.append((int(i), "box", 0.0))
    sols = solver.solve(lps)
    bound = np.array([s.bound for s in sols], float)
    # the box: an LP max ±z_j lowers up_j to its bound, or raises lo_j to minus it, as
    # Python's min(up_j, bound) and max(lo_j, -bound) (np.where in the same comparison, so
    # equal to them bit for bit, zeros' signs and NaN included)
    isbox = np.array([t[1] == "box" for t in tags], bool)
    bi = np.flatnonzero(isbox)
    b_cell = np.array([tags[t][0] for t in bi.tolist()], np.intp)
    b_axis = np.array([axis_of[id(lps[t].c)] for t in bi.tolist()], np.intp).reshape(-1, 2)
    boxes = np.empty((n, 2, 4))
    boxes[:, 0], boxes[:, 1] = lo, up
    bb = bound[bi]
    for pos, side in ((1, 1), (0, 0)):
        sel = b_axis[:, 1] == pos
        cc, jj, vv = b_cell[sel], b_axis[sel, 0], bb[sel] if pos else -bb[sel]
        cur = boxes[cc, side, jj]
        boxes[cc, side, jj] = np.where(vv < cur, vv, cur) if pos else np.where(vv > cur, vv,
                                                                                 cur)
    box = {int(i): boxes[i] for i in ids}
    bad_rows: set[int] = set()
    e_row = np.array([t[2] for t in tags], float)
    # _row_verdict returns at once unless bound > e + feas (its first test, the same numbers)
    for t in np.flatnonzero(~isbox & ~(bound <= e_row + tol.feas)).tolist():
        i, what, e = tags[t]
        _row_verdict(work, i, int(cell_slice[i]), what, e, sols[t], lps[t], bad_rows)
    # ±e_j rows: max g·z over P is the box's proved bound; the rows whose bound exceeds
    # e + feas (the same numbers, compared at once), in order, get an LP of their own
    jsg = {id(g): (int(np.flatnonzero(g)[0]), bool(g[np.flatnonzero(g)[0]] > 0))
           for rs in rows_of.values() for _, _, g, on in rs if on}
    a_cell = np.array([t[0] for t in axis], np.intp)
    a_js = np.array([jsg[id(t[3])] for t in axis], np.intp).reshape(-1, 2)
    a_e = np.array([t[2] for t in axis], float)
    got = np.where(a_js[:, 1] > 0, boxes[a_cell, 1, a_js[:, 0]], -boxes[a_cell, 0, a_js[:, 0]])
    for t in np.flatnonzero(got > a_e + tol.feas).tolist():
        i, what, e, g = axis[t]
        if i in bad_rows:
            continue
        j = int(a_js[t, 0])
        c = np.zeros(4)
        c[j] = g[j]
        lp = _LP(As[i], bs[i], c, lo, up)
        _row_verdict(work, i, int(cell_slice[i]), what, e, solver.solve([lp])[0], lp,
                     bad_rows)
    _cobstacles(work, cell_slice, As, bs, ids, box)
    _samples(work, cell_slice, As, bs, ids, centers, samples, rng)


def _row_verdict(work: _Work, i: int, k: int, what: str, e: float, s: _Sol, lp: _LP,
                 bad_rows: set[int]) -> None:
    """(b) for one row ``g·z <= e`` on cell i from the LP ``max g·z``."""
    sc, tol = work.scene, work.scene.tol
    if s.bound <= e + tol.feas or i in bad_rows:
        return
    s = work.solver.tighten(lp, s)
    if s.bound <= e + tol.feas:
        return
    bad_rows.add(i)
    if s.x is not None and s.value is not None and s.feasible and s.value > e + tol.feas:
        wit, _ = _witness(sc, s.x, k)
        work.add(what, i, k, f"a {what} row fails by {s.value - e:.3g} m in the cell",
                 witness=wit, value=s.value - e)
    else:
        work.add("uncertified", i, k, f"a {what} row could not be proved on the cell")


def _cobstacles(work: _Work, cell_slice: NDArray, As: Sequence[FloatArray],
                bs: Sequence[FloatArray], ids: NDArray, box: dict) -> None:
    """(a): prune the (cell, piece) pairs by a proved distance bound, then one LP per pair
    left: ``max t`` with ``z`` in the cell and ``t`` of slack inside every C-obstacle row.

    The prune: a state of C-obstacle ``CO_k(B)`` has ``|r_i·(c − o)| <= ρ + m + W`` (or H)
    along both box axes (o, ρ: a centre and radius of B), so
    ``|c − o| <= √2 (ρ + m) + hypot(W, H)``; W, H grow with (w, h), so the cell's largest
    (w, h) (its proved box) bounds them."""
    sc, tol, solver = work.scene, work.scene.tol, work.solver
    T = sc.T
    lps: list[_LP] = []
    tags2: list[tuple[int, int]] = []
    c_t = np.array([0, 0, 0, 0, 1.0])
    o = len(sc.pieces)
    cells = [int(i) for i in ids.tolist()]
    if o and cells:
        # the prune for blocks of cells at once: the same elementwise numbers as cell by
        # cell (the cell's reach by the same M @ wh, then gaps, hypot and the bound in the
        # same order), in (cell, piece) order; hand-written as arrays because a loop over a
        # city map's 18,596 cells cost ~2 s of NumPy calls
        reach = np.array([float(np.hypot(*(sc.slices[int(cell_slice[i])].M
                                           @ np.maximum(box[i][1, 2:], 0.0))))
                          for i in cells])
        BX = np.stack([box[i] for i in cells])  # (n, 2, 4)
        ks = np.asarray(cell_slice, np.int64)[np.asarray(cells, np.intp)]
        rho = math.sqrt(2.0) * (sc.piece_radius + sc.margin)
        # the C-obstacle rows of every (slice, piece), stacked: start and count of (k, j)
        used = sorted(set(ks.tolist()))
        parts = {(k, j): sc.co_rows(k, j) for k in used for j in range(o)}
        cnt = np.zeros((len(sc.slices), o), np.int64)
        for (k, j), (_, f) in parts.items():
            cnt[k, j] = len(f)
        start = (np.cumsum(cnt.ravel()) - cnt.ravel()).reshape(cnt.shape)
        keys = [(k, j) for k in range(len(sc.slices)) for j in range(o) if (k, j) in parts]
        SG = np.concatenate([parts[key][0] for key in keys])
        Sf = np.concatenate([parts[key][1] for key in keys])
        G1 = {key: np.column_stack([G, np.ones(len(G))]) for key, (G, _) in parts.items()}
        A0: dict[int, FloatArray] = {}
        for s0 in range(0, len(cells), _PRUNE_BLOCK):
            sl_ = slice(s0, s0 + _PRUNE_BLOCK)
            bx = BX[sl_]
            gap = np.maximum(np.maximum(bx[:, None, 0, :2] - sc.piece_center[None],
                                        sc.piece_center[None] - bx[:, None, 1, :2]), 0.0)
            dist = np.hypot(gap[..., 0], gap[..., 1])
            pc, pj = np.nonzero(dist <= rho[None, :] + reach[sl_, None] + tol.feas)
            if not len(pc):
                continue
            # a row of the C-obstacle with the cell's whole box on its outer side separates
            # them (the box's least value of g·z is a sum of per-coordinate minima)
            pk = ks[sl_][pc]
            cn = cnt[pk, pj]
            first = np.cumsum(cn) - cn
            idx = np.repeat(start[pk, pj] - first, cn) + np.arange(int(cn.sum()))
            Gn = SG[idx]
            own = np.repeat(np.arange(len(pc)), cn)
            b0, b1 = bx[pc[own], 0], bx[pc[own], 1]
            low = np.sum(np.minimum(Gn * b0, Gn * b1), axis=1)
            sep = np.bincount(own[low >= Sf[idx]], minlength=len(pc)) > 0
            work.pruned += int(np.count_nonzero(sep))
            keep = np.flatnonzero(~sep)
            lohi: dict[int, tuple[FloatArray, FloatArray]] = {}
            for t in keep.tolist():
                i = cells[s0 + int(pc[t])]
                j, k = int(pj[t]), int(pk[t])
                if i not in lohi:
                    # the variables' box: the cell's proved box (it holds the whole cell),
                    # which keeps the duality bound's box term small (one array each, shared
                    # by the cell's LPs, which only read them)
                    lohi[i] = (np.append(box[i][0], -T), np.append(box[i][1], T))
                    A = As[i]
                    A0[i] = np.column_stack([A, np.zeros(len(A))])
                f = parts[(k, j)][1]
                lps.append(_LP(np.concatenate([A0[i], G1[(k, j)]]), np.concatenate([bs[i], f]),
                               c_t, *lohi[i]))
                tags2.append((i, j))
            A0.clear()
    work.pairs += len(lps)
    sols = solver.solve(lps)
    hit: set[int] = set()
    for (i, j), s, lp in zip(tags2, sols, lps, strict=True):
        if s.bound <= tol.feas:
            continue
        s = solver.tighten(lp, s)
        if s.bound <= tol.feas:
            continue
        k = int(cell_slice[i])
        if i in hit:
            continue
        hit.add(i)
        if s.x is not None and s.feasible:
            G, f = sc.co_rows(k, j)
            z = s.x[:4]
            depth = float(np.min(f - G @ z))
            if depth > tol.feas:
                wit, d = _witness(sc, z, k)
                real = ((f"its true rectangle at the witness is {d:.4g} m from the blocked "
                         f"region (clearance {sc.margin:g} m)" if d > 0 else
                         "its true rectangle at the witness overlaps the blocked region")
                        if d < sc.margin - tol.feas
                        else "the true rectangle at the witness clears it, but the slice's "
                        "over-approximating box does not: the cell is not proved safe")
                work.add("cobstacle", i, k, f"meets the C-obstacle of convex obstacle piece "
                         f"{j} (workspace.convex_obstacles[{j}]) "
                         f"({depth:.3g} m deep); {real}", witness=wit, value=depth)
                continue
        work.add("uncertified", i, k, f"the C-obstacle of obstacle piece {j} could not be "
                 "proved disjoint from the cell")


def _samples(work: _Work, cell_slice: NDArray, As: Sequence[FloatArray],
             bs: Sequence[FloatArray], ids: NDArray, centers: FloatArray, samples: int,
             rng: np.random.Generator) -> None:
    """(f): ``samples`` states per cell on hit-and-run chords from its centre (chord ends, on
    the boundary, and uniform points), θ uniform in the slice (its ends included), each
    checked with the exact true-rectangle clearance."""
    sc, tol = work.scene, work.scene.tol
    lo, up = sc.lo, sc.up
    if samples <= 0 or not len(ids):
        return
    cells = [int(i) for i in ids.tolist()]
    n, K = len(cells), samples
    # the draws, in the order the generator has always been asked (per cell: directions,
    # fractions, angles), then the arithmetic on blocks of cells: elementwise and row-wise
    # the same numbers as cell by cell; the two products with the cell's rows stay per cell
    # (BLAS, as before). Hand-written as arrays because the per-cell loop cost ~1 s of
    # NumPy calls on a city map.
    D = np.empty((n, K, 4))
    U = np.empty((n, K))
    TH = np.empty((n, K))
    for t, i in enumerate(cells):
        sl = sc.slices[int(cell_slice[i])]
        D[t] = rng.normal(size=(K, 4))
        U[t] = rng.uniform(size=K)
        TH[t] = rng.uniform(sl.lo, sl.hi, K)
    D /= np.maximum(np.linalg.norm(D, axis=2, keepdims=True), 1e-300)
    eye = np.vstack([np.eye(4), -np.eye(4)])
    ulo = np.concatenate([up, -lo])
    frac = np.where(np.arange(K) % 2 == 0, 1.0 - 1e-9, U)
    S3 = np.empty((n, K, 5))
    for s0 in range(0, n, _SAMPLE_BLOCK):
        blk = cells[s0:s0 + _SAMPLE_BLOCK]
        r = max(len(bs[i]) for i in blk) + 8
        AD = np.zeros((len(blk), K, r))
        slack = np.zeros((len(blk), r))
        for t, i in enumerate(blk):
            Ab = np.concatenate([As[i], eye])
            nr = len(Ab)
            AD[t, :, :nr] = D[s0 + t] @ Ab.T  # (K, r)
            slack[t, :nr] = np.maximum(np.concatenate([bs[i], ulo]) - Ab @ centers[i], 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(AD > 0, slack[:, None, :] / AD, np.inf)  # padding: AD = 0
        smax = np.min(ratio, axis=2)
        smax = np.where(np.isfinite(smax), smax, 0.0)
        c = centers[np.asarray(blk, np.intp)]
        Z = c[:, None, :] + (smax * frac[s0:s0 + len(blk)])[:, :, None] * D[s0:s0 + len(blk)]
        S3[s0:s0 + len(blk), :, :2] = Z[:, :, :2]
        S3[s0:s0 + len(blk), :, 3:] = np.maximum(Z[:, :, 2:], 0.0)
    TH[:, 0] = [sc.slices[int(cell_slice[i])].lo for i in cells]
    if K > 1:
        TH[:, 1] = [sc.slices[int(cell_slice[i])].hi for i in cells]
    S3[:, :, 2] = TH
    S = S3.reshape(n * K, 5)
    own = np.repeat(np.asarray(cells, np.int64), K)
    d = _sample_clearance(sc, S)
    work.samples += len(S)
    seen: set[int] = set()
    for t in np.flatnonzero(d < sc.margin - tol.feas).tolist():
        i = int(own[t])
        if i in seen:
            continue
        seen.add(i)
        work.add("sample", i, int(cell_slice[i]), f"a sampled state's true rectangle is "
                 f"{d[t]:.4g} m from the blocked region (clearance {sc.margin:g} m)",
                 witness=tuple(float(v) for v in S[t]), value=float(d[t]))


#: Relative rounding margin (dimensionless, times the blocked region's coordinate scale)
#: of :func:`_sample_clearance`'s pre-acceptance: GEOS's prepared "within distance" and its
#: distance evaluate the same point-segment distances, each with a rounding error of a few
#: ulps of the coordinates (~1e-15 relative); 1e-10 leaves a factor of ~10^5. Numerical, not
#: a scene tolerance (it only sends more samples to the exact distance).
_SAMPLE_REL = 1e-10
#: The least side (relative to the same coordinate scale, dimensionless) of a rectangle that
#: :func:`_sample_clearance` may pre-accept: GEOS's prepared test answers "not within" for
#: some rectangles collapsed to a point (w = h = 0) that are within (tested in
#: tests/test_certify_fast.py), so collapsed and near-collapsed ones get the exact distance.
_SAMPLE_MIN_SIDE = 1e-6


def _sample_clearance(sc: _Scene, S: FloatArray) -> FloatArray:
    """(n,): the exact true-rectangle clearance of the states S (m) wherever it can decide
    check (f), and +inf for the states proved to clear the blocked region by more than
    ``margin - feas`` (a "no" of check (f), never a "yes").

    :func:`corral.geometry.rect.clearance` runs GEOS's distance against the whole blocked
    region for each state, which walks all its segments (~2.5 s for a city map's 148,768
    samples). GEOS's prepared-geometry "within distance" answers through a spatial index
    (~4 times faster), so it decides first: a state whose rectangle is not within
    ``thr = margin - feas + slack`` of the region has a clearance above
    ``margin - feas`` (``slack`` covers the two evaluations' rounding, :data:`_SAMPLE_REL`),
    so it is accepted; every other state gets the exact distance of the same rectangle
    polygon as :func:`~corral.geometry.rect.clearance` makes (the same GEOS call, so the
    same number, reported as before). Non-finite states and rectangles with a side below
    :data:`_SAMPLE_MIN_SIDE` always get the exact distance."""
    blocked = sc.scenario.workspace.blocked
    R = rectangles(S)
    x0, y0, x1, y1 = shapely.bounds(blocked)
    scale = 1.0 + max(abs(x0), abs(y0), abs(x1), abs(y1))  # m
    thr = sc.margin - sc.tol.feas + _SAMPLE_REL * scale
    need = ~np.all(np.isfinite(S), axis=1) | ~(np.minimum(S[:, 3], S[:, 4])
                                                > _SAMPLE_MIN_SIDE * scale)
    if thr > 0 and math.isfinite(thr) and shapely.is_prepared(blocked):
        need |= shapely.dwithin(blocked, R, thr)
    else:
        need[:] = True
    d = np.full(len(S), math.inf)
    d[need] = shapely.distance(R[need], blocked)
    return d


def _slices(work: _Work, lohi: FloatArray) -> bool:
    """(c): the file's slices are the scenario's (within ``tol.angle``)."""
    sc = work.scene
    mine = np.array([[s.lo, s.hi] for s in sc.slices]).reshape(-1, 2)
    lohi = np.asarray(lohi, float).reshape(-1, 2)
    if lohi.shape != mine.shape:
        work.add("slice", None, None, f"the file has {len(lohi)} slices, the scenario "
                 f"{len(mine)}")
        return False
    diff = np.abs(offset_near(lohi, mine))
    bad = np.flatnonzero(np.any(~(diff <= sc.tol.angle), axis=1)
                         | ~(np.abs((lohi[:, 1] - lohi[:, 0]) - (mine[:, 1] - mine[:, 0]))
                             <= sc.tol.angle))
    for k in bad:
        work.add("slice", None, int(k), f"slice {k} is [{lohi[k, 0]:.9g}, {lohi[k, 1]:.9g}] "
                 f"rad in the file, [{mine[k, 0]:.9g}, {mine[k, 1]:.9g}] in the scenario")
    return not len(bad)


# ------------------------------------------------------------------------------ exits
def _contained(work: _Work, region: tuple[FloatArray, FloatArray, FloatArray | None,
                                          FloatArray | None],
               rows: tuple[FloatArray, FloatArray], lo: FloatArray, up: FloatArray
               ) -> list[tuple[int, _Sol | None]]:
    """Rows of ``rows`` not proved to hold on the region ``{RA z <= Rb, RE z = Re}``: first
    an exact match (the region has the same row, or a tighter parallel one), else an LP per
    row. Returns (row, LP solution or None) for each row not proved."""
    RA, Rb, RE, Re = region
    A, b = rows
    tol = work.scene.tol
    # an exact match: |a - a'| <= match and b' <= b + feas; the gap |a - a'|·|z| is bounded
    # by the variables' box, so the row holds within feas + match·|z|max
    zmax = float(np.max(np.abs(np.concatenate([lo, up]))))
    cand = [(RA, Rb)]
    if RE is not None and Re is not None and len(RE):
        cand += [(RE, Re), (-RE, -Re)]
    CA = np.vstack([c[0] for c in cand])
    Cb = np.concatenate([c[1] for c in cand])
    out: list[tuple[int, _Sol | None]] = []
    if len(CA):
        dev = np.max(np.abs(CA[None, :, :] - A[:, None, :]), axis=2)  # (rows, region rows)
        ok = (dev <= tol.match) & (Cb[None, :] + dev * A.shape[1] * zmax
                                   <= b[:, None] + tol.feas)
        todo = np.flatnonzero(~np.any(ok, axis=1)).tolist()
    else:
        todo = list(range(len(b)))
    if not todo:
        return out
    E = RE if RE is not None and len(RE) else None
    sols = work.solver.solve([_LP(RA, Rb, A[j], lo, up, E, Re if E is not None else None)
                              for j in todo])
    for j, s in zip(todo, sols, strict=True):
        if s.infeasible:  # the region is empty: nothing leaves through it (checked apart)
            continue
        if s.bound > b[j] + tol.feas:
            s = work.solver.tighten(_LP(RA, Rb, A[j], lo, up, E, Re if E is not None
                                        else None), s)
        if s.bound > b[j] + tol.feas:
            out.append((j, s))
    return out


def _lift(A4: FloatArray) -> FloatArray:
    A4 = np.atleast_2d(A4)
    return np.column_stack([A4[:, :2], np.zeros(len(A4)), A4[:, 2:]])


def _rows5(A4: FloatArray, b4: FloatArray, L: float, lo: float, hi: float
           ) -> tuple[FloatArray, FloatArray]:
    """The 5-D cell ``P × [lo, hi]`` in scaled local coordinates (θ scaled by L)."""
    A5 = np.vstack([_lift(A4), [[0, 0, -1, 0, 0], [0, 0, 1, 0, 0]]]).astype(float)
    return A5, np.concatenate([b4, [-L * lo, L * hi]])


def _policy_exits(work: _Work, pol: Policy) -> int:
    """(d) and (e) for a policy: exit facet, exit region in the cell and in the successor,
    the region's centre and ρ/2 ball, the ε condition, decreasing cost, the goal cells."""
    sc, tol = work.scene, work.scene.tol
    L = float(pol.theta_scale)
    lo4, up4 = sc.lo, sc.up
    n_exit = 0
    goal = np.asarray(pol.goal, float)
    for i in range(pol.num_cells):
        kind = int(pol.field_kind[i])
        if kind == KIND_NONE:
            continue
        k = int(pol.cell_slice[i])
        slo, shi = float(pol.slice_lo[k]), float(pol.slice_hi[k])
        mid = 0.5 * (slo + shi)
        A4, b4 = pol.cell_rows(i)
        A5, b5 = _rows5(A4, b4, L, slo, shi)
        e = np.asarray(pol.exit_center[i], float)
        lo5 = np.array([lo4[0], lo4[1], L * (mid - TWO_PI), lo4[2], lo4[3]])
        up5 = np.array([up4[0], up4[1], L * (mid + TWO_PI), up4[2], up4[3]])
        if kind == KIND_GOAL:
            th = remainder_near(goal[2], mid)
            g = np.array([goal[0], goal[1], L * th, goal[3], goal[4]])
            if not (np.all(A5 @ g <= b5 + tol.feas) and np.all(np.abs(e - g) <= tol.feas
                                                               * max(1.0, L))):
                work.add("goal", i, k, "a goal cell that does not hold the goal (or its field "
                         "aims elsewhere)", witness=tuple(goal.tolist()))
            continue
        n_exit += 1
        s = int(pol.successor[i])
        if not pol.cost_to_go[s] < pol.cost_to_go[i]:
            work.add("successor", i, k, f"cost-to-go does not decrease to successor {s} "
                     f"({pol.cost_to_go[i]:g} -> {pol.cost_to_go[s]:g})")
        a = np.asarray(pol.exit_normal[i], float)
        beta = float(pol.exit_offset[i])
        r = int(pol.exit_row[i])
        if not (0 <= r < len(b5) and np.max(np.abs(A5[r] - a)) <= FACET_MATCH * tol.match
                and abs(b5[r] - beta) <= FACET_MATCH * tol.feas * max(1.0, abs(beta))
                and abs(float(np.linalg.norm(a)) - 1.0) <= FACET_MATCH * tol.match):
            work.add("exit", i, k, "the exit hyperplane is not a facet of the cell")
            continue
        EA, Eb = pol.exit_region_rows(i)
        EA, Eb = np.asarray(EA, float), np.asarray(Eb, float)
        ae = a[None, :]
        # the centre: in the region, on the hyperplane, in the cell; its ρ/2 ball in the region
        proj = np.linalg.norm(EA - np.outer(EA @ a, a), axis=1)
        rho, eps = float(pol.rho[i]), float(pol.eps[i])
        if not (np.all(EA @ e <= Eb + tol.feas) and abs(float(a @ e) - beta) <= tol.feas
                and np.all(A5 @ e <= b5 + tol.feas)):
            work.add("exit", i, k, "the field's exit centre is not in its exit region",
                     witness=_phys(e, L))
            continue
        if np.any(Eb - EA @ e < 0.5 * rho * proj - tol.feas):
            work.add("field", i, k, f"the ball of radius ρ/2 = {rho / 2:.3g} m about the exit "
                     "centre leaves the exit region (the state could cross the exit facet "
                     "outside it)", witness=_phys(e, L), value=rho)
        others = np.ones(len(b5), bool)
        others[r] = False
        lhs = eps * np.abs(A5[others] @ a)
        rhs = b5[others] - A5[others] @ e
        if np.any(lhs > rhs + tol.feas):
            work.add("field", i, k, f"ε = {eps:.3g} m is too large: on another facet the "
                     "field could point out of the cell (METHOD.md 6)", value=eps)
        region = (EA, Eb, ae, np.array([beta]))
        bad = _contained(work, region, (A5, b5), lo5, up5)
        if bad:
            j, sol = bad[0]
            work.add("exit", i, k, f"the exit region leaves the cell (row {j})",
                     witness=_phys(sol.x, L) if sol is not None and sol.x is not None
                     and sol.feasible else None)
            continue
        # the successor, in this cell's coordinates: its θ range shifted by whole turns
        ks = int(pol.cell_slice[s])
        lo_s, hi_s = float(pol.slice_lo[ks]), float(pol.slice_hi[ks])
        rng_theta = _theta_range(work, EA, Eb, a, beta, lo5, up5)
        if rng_theta is None:
            work.add("uncertified", i, k, "the exit region's θ range could not be bounded")
            continue
        t_lo, t_hi = rng_theta[0] / L, rng_theta[1] / L
        shift = TWO_PI * round((0.5 * (lo_s + hi_s) - 0.5 * (t_lo + t_hi)) / TWO_PI)
        if not (lo_s - tol.angle <= t_lo + shift and t_hi + shift <= hi_s + tol.angle):
            work.add("exit", i, k, f"the exit region's θ range [{t_lo:.6g}, {t_hi:.6g}] rad "
                     f"is not in successor {s}'s slice [{lo_s:.6g}, {hi_s:.6g}]")
            continue
        As4, bs4 = pol.cell_rows(s)
        S5, s5 = _rows5(As4, bs4, L, lo_s - shift, hi_s - shift)
        s5 = s5 + np.array([0.0] * len(bs4) + [L * tol.angle, L * tol.angle])
        bad = _contained(work, region, (S5, s5), lo5, up5)
        if bad:
            j, sol = bad[0]
            work.add("exit", i, k, f"the exit region leaves successor {s} (its row {j})",
                     witness=_phys(sol.x, L) if sol is not None and sol.x is not None
                     and sol.feasible else None)
    return n_exit


def _theta_range(work: _Work, EA: FloatArray, Eb: FloatArray, a: FloatArray, beta: float,
                 lo5: FloatArray, up5: FloatArray) -> tuple[float, float] | None:
    """An interval (scaled, m) holding the θ coordinate of every point of the region
    ``{EA z <= Eb, a·z = β}``: exact when the hyperplane is θ = const, else from the region's
    rows on θ alone (an outer bound, which is what a containment needs), else by two LPs."""
    tol = work.scene.tol
    if np.max(np.abs(a - np.array([0, 0, np.sign(a[2]), 0, 0]))) <= tol.match and a[2] != 0:
        t = beta / a[2]
        return t, t
    pure = np.max(np.abs(EA[:, [0, 1, 3, 4]]), axis=1) == 0
    up = EA[:, 2] > 0
    dn = EA[:, 2] < 0
    if np.any(pure & up) and np.any(pure & dn):
        hi = float(np.min(Eb[pure & up] / EA[pure & up, 2]))
        lo = float(np.max(Eb[pure & dn] / EA[pure & dn, 2]))
        return lo, hi
    ts = work.solver.solve([_LP(EA, Eb, np.array([0, 0, c, 0, 0.0]), lo5, up5, a[None, :],
                                np.array([beta])) for c in (1.0, -1.0)])
    if any(t.x is None for t in ts) or not all(math.isfinite(t.bound) for t in ts):
        return None
    return -ts[1].bound, ts[0].bound


def _phys(z: FloatArray, L: float) -> tuple[float, ...]:
    """A scaled local point as a physical state."""
    z = np.asarray(z, float)
    return (float(z[0]), float(z[1]), float(z[2] / L), float(z[3]), float(z[4]))


def _graph_edges(work: _Work, graph: CellGraph) -> None:
    """(d) for a C-space file: each edge's region lies in both cells, a lateral edge's
    hyperplane is a facet of both, the θ range is the slice (lateral) or the shared border
    (rotational), and the region's centre and ball (used by the field built on load) lie in
    it.

    Each edge is decided by :func:`_graph_edge`. For an :class:`EdgeTable` the edges that
    :func:`_edges_pre_accepted` shows pass every one of its tests (with no LP) are skipped:
    they add no violation there and solve no LP, so the report, the LP count and the order
    of the LPs are the same; every other edge goes through :func:`_graph_edge` itself."""
    edges = graph.edges
    if isinstance(edges, EdgeTable):
        todo = np.flatnonzero(~_edges_pre_accepted(work, graph, edges)).tolist()
        for t in todo:
            _graph_edge(work, graph, edges[t])
        log.debug("certify: %d of %d edges pre-accepted", len(edges) - len(todo), len(edges))
        return
    for ed in edges:
        _graph_edge(work, graph, ed)


#: Cells per block of :func:`_samples`' chord arithmetic (its temporaries are cells x samples
#: x rows).
_SAMPLE_BLOCK = 1024
#: Cells per block of :func:`_cobstacles`'s prune (its temporaries are cells x pieces).
_PRUNE_BLOCK = 256
#: Edges per block of :func:`_edges_pre_accepted`'s exact-match test, and the most rows a
#: cell or region may have there (the blocks are padded to their largest; an edge with more
#: rows goes to :func:`_graph_edge`): bounds its temporaries to a few MB.
_EDGE_BLOCK = 256
_PAD_ROWS = 48
#: Relative margin (dimensionless) by which a vectorised dot product must clear a test to
#: pre-accept it: two evaluations of a 4-term dot product in any order differ by at most
#: ~1e-15 of the sum of the terms' magnitudes (γ₄ ≈ 4.4e-16 each), so 1e-13 is a 100-fold
#: safety factor. Numerical, not a scene tolerance.
_PRE_REL = 1e-13


def _edges_pre_accepted(work: _Work, graph: CellGraph, E: EdgeTable) -> NDArray[np.bool_]:
    """(m,) bool: the edges :func:`_graph_edge` is shown, from the table's arrays, to accept
    without an LP (so with no violation and no LP solved). False says only "not shown":
    such an edge goes to :func:`_graph_edge`.

    Hand-written because it must mirror :func:`_graph_edge`'s tests one for one, on all
    edges at once (a Python loop over a city map's 84 173 edges took ~14 s). The tests that
    are elementwise (θ ranges, the facet match, the exact-match containment of
    :func:`_contained`, ``radius > 0``) use the same arithmetic in the same order, so they
    give the same answer bit for bit (NaN included: a comparison with NaN is False
    here as there). The tests through a dot product or a norm (the normal's length, the
    centre on the hyperplane and in the region, its ball in the region) and the rotational
    border (an array offset_from) are computed otherwise (einsum, array arithmetic) and so
    pre-accept only with a margin (:data:`_PRE_REL`, ``1e-3 * tol.match``, ``1e-3 *
    tol.angle``) far above the rounding by which the two evaluations can differ.

    A file's NaN or infinite numbers give NaN here, which pre-accepts nothing but what
    :func:`_graph_edge` accepts too (its rejections are ``x > lim`` tests, mirrored as
    ``~(x > lim)``); their floating-point warnings are silenced, not raised."""
    with np.errstate(all="ignore"):
        return _pre_accepted(work, graph, E)


def _pre_accepted(work: _Work, graph: CellGraph, E: EdgeTable) -> NDArray[np.bool_]:
    """:func:`_edges_pre_accepted` (its warnings not yet silenced)."""
    sc, tol = work.scene, work.scene.tol
    m = len(E)
    acc = np.zeros(m, bool)
    cells = graph.cspace.cells
    n, q = len(cells), len(sc.slices)
    if m == 0 or n == 0 or q == 0:
        return acc
    As = [np.asarray(c.A, float) for c in cells]
    bs = [np.asarray(c.b, float) for c in cells]
    if any(A.ndim != 2 or A.shape[1] != 4 or b.shape != (len(A),)
           for A, b in zip(As, bs, strict=True)):
        return acc
    cnt = np.array([len(b) for b in bs], np.int64)
    coff = np.concatenate([[0], np.cumsum(cnt)])
    CA = np.concatenate(As) if coff[-1] else np.zeros((0, 4))
    Cb = np.concatenate(bs) if coff[-1] else np.zeros(0)
    cslice = np.array([c.slice for c in cells], np.int64)
    u, v = np.asarray(E.u, np.int64), np.asarray(E.v, np.int64)
    rows = np.asarray(E.rows, np.int64)
    RA, Rb = np.asarray(E.A, float), np.asarray(E.b, float)
    lat = np.asarray(E.lateral, bool)
    nrm, off = np.asarray(E.normal, float), np.asarray(E.offset, float)
    th, cen, rad = np.asarray(E.theta, float), np.asarray(E.center, float), \
        np.asarray(E.radius, float)
    if not (u.shape == v.shape == lat.shape == off.shape == rad.shape == (m,)
            and rows.shape == (m + 1,) and nrm.shape == (m, 4) and th.shape == (m, 2)
            and cen.shape == (m, 5) and RA.ndim == 2 and RA.shape[1] == 4
            and Rb.shape == (len(RA),) and rows[0] == 0 and rows[-1] == len(RA)
            and np.all(np.diff(rows) >= 0)):
        return acc
    inr = (u >= 0) & (u < n) & (v >= 0) & (v < n)
    uu, vv = np.where(inr, u, 0), np.where(inr, v, 0)
    ku, kv = cslice[uu], cslice[vv]
    ok = inr & (ku >= 0) & (ku < q) & (kv >= 0) & (kv < q)
    ku, kv = np.where(ok, ku, 0), np.where(ok, kv, 0)
    slo = np.array([s.lo for s in sc.slices])
    shi = np.array([s.hi for s in sc.slices])
    # lateral: one slice, its θ range (as _graph_edge: rejected when a difference > angle)
    ok_lat = (kv == ku) & ~(np.abs(th[:, 0] - slo[ku]) > tol.angle) \
        & ~(np.abs(th[:, 1] - shi[ku]) > tol.angle)
    # rotational: neighbouring slices, one angle, at a border of both
    marg = 1e-3 * tol.angle
    border = np.ones(m, bool)
    for kk in (ku, kv):
        t = np.asarray(offset_from(th[:, 0], slo[kk]), float)
        w = shi[kk] - slo[kk]
        border &= (np.minimum(t, TWO_PI - t) <= tol.angle - marg) \
            | (np.abs(t - w) <= tol.angle - marg)
    dk = (kv - ku) % q  # slice indices (as Python ints: the sign of q)
    ok_rot = ((dk == 1) | (dk == q - 1)) & (th[:, 0] == th[:, 1]) & border
    ok &= np.where(lat, ok_lat, ok_rot)
    # lateral: the hyperplane is a row of u and (negated) of v: the same elementwise tests
    lim = (FACET_MATCH * tol.feas) * np.where(np.abs(off) > 1.0, np.abs(off), 1.0)
    for c, sg in ((uu, 1.0), (vv, -1.0)):
        k = cnt[c] * lat
        t_of = np.repeat(np.arange(m), k)
        row = coff[c][t_of] + (np.arange(len(t_of)) - np.repeat(np.cumsum(k) - k, k))
        dev = np.max(np.abs(CA[row] - sg * nrm[t_of]), axis=1)
        hit = ((dev <= FACET_MATCH * tol.match)
               & (np.abs(Cb[row] - sg * off[t_of]) <= lim[t_of]))
        ok &= ~lat | (np.bincount(t_of[hit], minlength=m) > 0)
    nn = np.sqrt(np.einsum("ij,ij->i", nrm, nrm))
    ok &= ~lat | (np.abs(nn - 1.0) <= FACET_MATCH * tol.match - 1e-3 * tol.match)
    # the centre: on the hyperplane (lateral), in the region, its ball in the region
    c4 = cen[:, [0, 1, 3, 4]]
    an = np.abs(nrm)
    s_on = np.einsum("ij,ij->i", an, np.abs(c4))
    on = np.abs(np.einsum("ij,ij->i", nrm, c4) - off) + _PRE_REL * (1.0 + s_on + np.abs(off)) \
        <= tol.feas
    ok &= ~lat | on
    ok &= rad > 0
    nr = np.diff(rows)
    t_of = np.repeat(np.arange(m), nr)
    Ac = np.einsum("ij,ij->i", RA, c4[t_of])
    aA = np.abs(RA)
    s_c = np.einsum("ij,ij->i", aA, np.abs(c4[t_of]))
    n_l = np.where(lat, np.sum(an, axis=1), 0.0)[t_of]
    nt = np.where(lat[:, None], nrm, 0.0)[t_of]
    proj = np.sqrt(np.sum((RA - np.einsum("ij,ij->i", RA, nt)[:, None] * nt) ** 2, axis=1))
    r_t = rad[t_of]
    scale = 1.0 + np.abs(Rb) + s_c + r_t * (1.0 + np.sum(aA, axis=1)) * (1.0 + n_l) ** 2
    mrg = _PRE_REL * scale
    good = (Ac + mrg <= Rb + tol.feas) & ((Rb - Ac) - mrg >= r_t * proj - tol.feas)
    ok &= np.bincount(t_of[~good], minlength=m) == 0
    # the exact match of _contained: every row of both cells matched by a region row (or
    # the hyperplane, either sign), by the same arithmetic as there
    zmax = float(np.max(np.abs(np.concatenate([sc.lo, sc.up]))))
    small = (nr + 2 <= _PAD_ROWS) & (cnt[uu] <= _PAD_ROWS) & (cnt[vv] <= _PAD_ROWS)
    ok &= small
    # blocks of edges of like sizes (less padding); the tests per component, 4 of them, as
    # np.max(axis=...) over a short last axis is slow: max is exact and NaN-propagating
    # either way, so dev is the same number
    order = np.flatnonzero(ok)
    order = order[np.lexsort((cnt[uu[order]] + cnt[vv[order]], nr[order]))]
    for s0 in range(0, len(order), _EDGE_BLOCK):
        ts = order[s0:s0 + _EDGE_BLOCK]
        # candidate rows, NaN-padded (a NaN row matches nothing)
        nrt = nr[ts]
        W = int(nrt.max()) + 2
        j = np.arange(W)
        ridx = rows[ts][:, None] + j[None, :]
        inreg = j[None, :] < nrt[:, None]
        KA = np.full((len(ts), W, 4), np.nan)
        Kb = np.full((len(ts), W), np.nan)
        KA[inreg] = RA[ridx[inreg]]
        Kb[inreg] = Rb[ridx[inreg]]
        sel = np.flatnonzero(lat[ts])
        for sg, col in ((1.0, nrt), (-1.0, nrt + 1)):
            KA[sel, col[sel]] = sg * nrm[ts[sel]]
            Kb[sel, col[sel]] = sg * off[ts[sel]]
        KAc = [np.ascontiguousarray(KA[:, None, :, d]) for d in range(4)]
        fits = np.ones(len(ts), bool)
        for c in (uu[ts], vv[ts]):
            ct = cnt[c]
            H = max(int(ct.max()), 1)
            i = np.arange(H)
            incell = i[None, :] < ct[:, None]
            cidx = np.where(incell, coff[c][:, None] + i[None, :], 0)
            XA = CA[cidx] if len(CA) else np.zeros((len(ts), H, 4))
            Xb = Cb[cidx] if len(Cb) else np.zeros((len(ts), H))
            dev = np.abs(KAc[0] - XA[:, :, None, 0])
            for d in range(1, 4):
                np.maximum(dev, np.abs(KAc[d] - XA[:, :, None, d]), out=dev)
            hit = (dev <= tol.match) & (Kb[:, None, :] + dev * 4 * zmax
                                        <= Xb[:, :, None] + tol.feas)
            fits &= np.all(hit.any(axis=2) | ~incell, axis=1)
        ok[ts] = fits
    return ok


def _graph_edge(work: _Work, graph: CellGraph, ed: Edge) -> None:
    """(d) for one edge (see :func:`_graph_edges`): at most one violation."""
    sc, tol = work.scene, work.scene.tol
    cells = graph.cspace.cells
    q = len(sc.slices)
    lo, up = sc.lo, sc.up
    u, v = cells[ed.u], cells[ed.v]
    reg = ed.region
    ku, kv = u.slice, v.slice
    A, b = np.asarray(reg.A, float), np.asarray(reg.b, float)
    c4 = np.asarray(reg.center, float)[[0, 1, 3, 4]]
    if ed.kind == "lateral":
        sl = sc.slices[ku]
        nrm = np.asarray(reg.normal, float)
        off = float(reg.offset)
        if kv != ku or abs(reg.theta[0] - sl.lo) > tol.angle or \
                abs(reg.theta[1] - sl.hi) > tol.angle:
            work.add("exit", ed.u, ku, f"lateral edge to cell {ed.v} (slice {kv}) with θ "
                     f"range {reg.theta} is not within one slice", edge=ed.index)
            return
        facet = True
        for C, sg in ((u, 1.0), (v, -1.0)):
            dev = np.max(np.abs(C.A - sg * nrm), axis=1)
            hit = (dev <= FACET_MATCH * tol.match) & (np.abs(C.b - sg * off)
                                             <= FACET_MATCH * tol.feas * max(1.0, abs(off)))
            facet &= bool(np.any(hit))
        if not facet or abs(float(np.linalg.norm(nrm)) - 1.0) > FACET_MATCH * tol.match:
            work.add("exit", ed.u, ku, f"the hyperplane of the edge to cell {ed.v} is not "
                     "a facet of both cells", edge=ed.index)
            return
        region: tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None] = (
            A, b, nrm[None, :], np.array([off]))
        proj = np.linalg.norm(A - np.outer(A @ nrm, nrm), axis=1)
        on = abs(float(nrm @ c4) - off) <= tol.feas
    else:
        tb = float(reg.theta[0])
        inside = [offset_from(tb, sc.slices[kk].lo) for kk in (ku, kv)]
        width = [sc.slices[kk].hi - sc.slices[kk].lo for kk in (ku, kv)]
        border = all(min(t, TWO_PI - t) <= tol.angle or abs(t - w) <= tol.angle
                     for t, w in zip(inside, width, strict=True))
        if (kv - ku) % q not in (1, q - 1) or reg.theta[0] != reg.theta[1] or not border:
            work.add("exit", ed.u, ku, f"rotational edge to cell {ed.v} (slice {kv}) is "
                     "not at a border the two slices share", edge=ed.index)
            return
        region = (A, b, None, None)
        proj = np.linalg.norm(A, axis=1)
        on = True
    if not (on and np.all(A @ c4 <= b + tol.feas)
            and np.all(b - A @ c4 >= float(reg.radius) * proj - tol.feas)
            and float(reg.radius) > 0):
        work.add("exit", ed.u, ku, f"the region of the edge to cell {ed.v}: its centre "
                 f"and radius {float(reg.radius):.3g} m are not inside it", edge=ed.index)
        return
    for C in (u, v):
        bad = _contained(work, region, (np.asarray(C.A, float), np.asarray(C.b, float)),
                         lo, up)
        if bad:
            j, sol = bad[0]
            wit = None
            if sol is not None and sol.x is not None and sol.feasible:
                wit, _ = _witness(sc, sol.x, C.slice)
            work.add("exit", ed.u, ku, f"the region of the edge to cell {ed.v} leaves "
                     f"cell {C.index} (its row {j})", witness=wit, edge=ed.index)
            return


# ------------------------------------------------------------------------------ entry points
def _report(work: _Work, *, source: str, kind: str, cells: int, exits: int, t0: float,
            checksum_ok: bool | None) -> CertifyReport:
    v = tuple(work.violations)
    rep = CertifyReport(source=source, file_kind=kind, cells=cells, exits=exits,
                        slices=len(work.scene.slices), obstacles=len(work.scene.pieces),
                        empty_cells=work.empty, lps=work.solver.count, pairs=work.pairs,
                        samples=work.samples, seconds=time.perf_counter() - t0,
                        checksum_ok=checksum_ok, violations=v)
    log.info("%s", rep.summary())
    for x in v:
        log.info("violation: %s", x)
    return rep


def certify_policy(scenario: Scenario, policy: Policy, *, samples: int = DEFAULT_SAMPLES,
                   seed: int = 0, source: str = "", checksum_ok: bool | None = None
                   ) -> CertifyReport:
    """Certify a :class:`~corral.policy.Policy` against ``scenario`` (checks (a)-(f)).

    Parameters
    ----------
    scenario : Scenario
        Its workspace, clearance and abstraction define "safe".
    policy : Policy
    samples : int
        States per cell for the true-rectangle check (f); 0 skips it.
    seed : int
        Seed of the sampling (``numpy.random.default_rng``).
    source : str
        The file, for messages.
    checksum_ok : bool, optional
        Recorded in the report; not used for the verdict.

    Returns
    -------
    CertifyReport
    """
    t0 = time.perf_counter()
    sc = _Scene.of(scenario)
    work = _Work(sc, _Solver(scenario.tol.feas))
    if policy.tol_feas > scenario.tol.feas * (1 + SAME_FLOAT_REL) or \
            policy.tol_angle > scenario.tol.angle * (1 + SAME_FLOAT_REL):
        work.add("tolerance", None, None, f"the file's tolerances (feas {policy.tol_feas:g}, "
                 f"angle {policy.tol_angle:g}) are looser than the scenario's "
                 f"({scenario.tol.feas:g}, {scenario.tol.angle:g}): its cells would hold "
                 "states the rows do not")
    lohi = np.column_stack([policy.slice_lo, policy.slice_hi])
    exits = int(np.sum(policy.field_kind == KIND_EXIT))
    if _slices(work, lohi):
        n = policy.num_cells
        As = [np.asarray(policy.cell_rows(i)[0], float) for i in range(n)]
        bs = [np.asarray(policy.cell_rows(i)[1], float) for i in range(n)]
        _cells(work, policy.cell_slice, As, bs, samples, np.random.default_rng(seed))
        exits = _policy_exits(work, policy)
    return _report(work, source=source, kind="policy", cells=policy.num_cells, exits=exits,
                   t0=t0, checksum_ok=checksum_ok)


def certify_graph(scenario: Scenario, graph: CellGraph, *, samples: int = DEFAULT_SAMPLES,
                  seed: int = 0, source: str = "", slice_lohi: FloatArray | None = None
                  ) -> CertifyReport:
    """Certify a stored C-space's cells and edges (checks (a)-(d), (f)) against
    ``scenario``.

    Parameters
    ----------
    scenario, samples, seed, source
        As for :func:`certify_policy`.
    graph : CellGraph
    slice_lohi : (q, 2) array, optional
        The slices the file claims (default: the graph's own).
    """
    t0 = time.perf_counter()
    sc = _Scene.of(scenario)
    work = _Work(sc, _Solver(scenario.tol.feas))
    cs = graph.cspace
    if slice_lohi is None:
        slice_lohi = np.array([[s.lo, s.hi] for s in cs.slices]).reshape(-1, 2)
    if _slices(work, slice_lohi):
        cells = cs.cells
        _cells(work, np.array([c.slice for c in cells], np.int64),
               [np.asarray(c.A, float) for c in cells], [np.asarray(c.b, float) for c in cells],
               samples, np.random.default_rng(seed))
        _graph_edges(work, graph)
    return _report(work, source=source, kind="cspace", cells=len(cs.cells),
                   exits=len(graph.edges), t0=t0, checksum_ok=None)


def file_kind(path: str | Path) -> str:
    """``"policy"`` (``.json``, or an ``.npz`` with a ``header`` member) or ``"cspace"``
    (an ``.npz`` with a ``meta`` member).

    Raises
    ------
    ScenarioError
        Neither (exit 2).
    """
    import zipfile

    path = Path(path)
    if path.suffix.lower() == ".json":
        return "policy"
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file" if not path.exists()
                            else f"{path}: not a file")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ScenarioError(f"{path}: neither a policy (.json, .npz) nor a C-space (.npz) "
                            f"file ({exc})") from None
    if "header.npy" in names:
        return "policy"
    if "meta.npy" in names:
        return "cspace"
    raise ScenarioError(f"{path}: neither a policy nor a C-space file (no 'header' or 'meta' "
                        "member)")


def certify_file(scenario: Scenario, path: str | Path, *, samples: int = DEFAULT_SAMPLES,
                 seed: int = 0, limits: Limits = DEFAULT_LIMITS) -> CertifyReport:
    """Certify a policy file (``corral export``) or a C-space file (``corral build``).

    The file is read in bounded memory and must be self-consistent; its checksum or digest,
    hashes and counts are not trusted (a policy's checksum is reported, not required).

    Raises
    ------
    ScenarioError, PolicyError
        An unreadable file (exit 2).
    """
    path = Path(path)
    if file_kind(path) == "policy":
        pol, ok = read_policy(path, limits=limits)
        return certify_policy(scenario, pol, samples=samples, seed=seed, source=str(path),
                              checksum_ok=ok)
    graph, _, lohi = store.read_graph(path, scenario, limits=limits)
    return certify_graph(scenario, graph, samples=samples, seed=seed, source=str(path),
                         slice_lohi=lohi)


# -------------------------------------------------------------------- loading, certified
def load_policy(path: str | os.PathLike[str], *, format: str | None = None,
                expect_scenario_hash: str | None = None, scenario: Scenario | None = None,
                limits: Limits = DEFAULT_LIMITS) -> Policy:
    """Read a policy file (:func:`corral.policy.load_policy`) and, given ``scenario``,
    re-certify it; ``corral.load_policy`` is this function.

    Parameters
    ----------
    path : path-like
        ``*.json`` or ``*.npz`` (or choose with ``format``).
    expect_scenario_hash : str, optional
        Reject the file unless its ``scenario_hash`` is this one.
    scenario : Scenario, optional
        Re-certify the policy against this scenario's geometry (:func:`certify_policy`,
        docs/certify.md): every cell and exit region is checked with exact geometry,
        independently of the file's checksum, so a forged file (changed arrays, a recomputed
        checksum) is refused. The file must be made for the scenario's workspace and
        abstraction (its ``cspace_hash``). ~0.5 s on the paper example's 422 cells. Without
        it the file is only read.
    limits : Limits
        Bounds on the file (size, compression ratio, nesting), checked before decompressing
        or parsing.

    Raises
    ------
    PolicyError
        Missing, garbled or truncated file, wrong format or schema version, failed checksum,
        inconsistent arrays, a different scenario hash, or (with ``scenario``) another
        workspace or abstraction (exit 2).
    CertificationError
        With ``scenario``: a cell or exit region is not proved safe (exit 4); the message
        names the first such cell.
    """
    pol = read_checked_policy(path, format=format, expect_scenario_hash=expect_scenario_hash,
                              limits=limits)
    if scenario is not None:
        if pol.cspace_hash != scenario.cspace_hash:
            raise PolicyError(f"{path}: made for another workspace or abstraction (cspace_hash "
                              f"{pol.cspace_hash[:12]}..., the scenario's is "
                              f"{scenario.cspace_hash[:12]}...)")
        raise_if_unsafe(certify_policy(scenario, pol, source=str(path)))
    return pol


def load_graph(path: str | Path, scenario: Scenario, *, certify: bool = False,
               limits: Limits = DEFAULT_LIMITS) -> CellGraph:
    """Load a graph saved by :func:`corral.planning.store.save_graph`, checked against
    ``scenario`` (:func:`corral.planning.store.load_graph`) and, with ``certify``,
    re-certified.

    Parameters
    ----------
    path : str or Path
    scenario : Scenario
        Its workspace and abstraction must be those the file was built from (same
        ``cspace_hash``); start, goal and costs may differ.
    certify : bool
        Also re-certify every cell and exit region against the scenario's geometry
        (:func:`certify_graph`, docs/certify.md: ~0.5 s on the paper example's 422 cells).
        The digest only catches damage; certification also refuses a forged file (one whose
        arrays were changed and whose digest was recomputed). Give it for any file that did
        not come from a ``save_graph`` you trust. ``corral plan/run/export --cspace`` certify
        by default.
    limits : Limits
        Bounds on the archive (size, compression ratio), checked before decompressing.

    Returns
    -------
    CellGraph

    Raises
    ------
    ScenarioError
        Unreadable or damaged file, other format version, other hash or tolerances.
    CertificationError
        With ``certify``: a cell or exit region is not proved safe (exit 4); the message
        names the first such cell.
    """
    graph = store.load_graph(path, scenario, limits=limits)
    if certify:
        raise_if_unsafe(certify_graph(scenario, graph, source=str(path)))
    return graph
