"""Build the polytopic C-space of a scenario: cells per (slice, district) (METHOD.md 2-4)."""

from __future__ import annotations

import logging
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.strtree import STRtree

from ..errors import EmptyCSpaceError
from ..geometry.hpoly import readonly
from ..geometry.polygon import to_shapely_many
from ..scenario import Abstraction, Scenario
from ..table import (
    CellTable,
    SliceCells,
    cell_table,
    clear_slice_tables,
    containing,
    containing_cells,
    containing_rows,
    locate,
    outer_boxes,
    remember,
    slice_membership,
)
from ..tolerance import Tolerance
from .decompose import Piece, Pieces, decompose, make_piece
from .districts import auto_districts, relevant_obstacles_many
from .parallel import Executor, make_executor
from .rows import SliceRows, district_rows, on_clear
from .slices import Slice, make_slices

if TYPE_CHECKING:  # the C kernels are imported on first use, not with corral
    from .fastsub import Flat

__all__ = ["Cell", "CSpace", "BuildInputs", "build_cspace", "build_inputs", "box_reach",
           "cells_of_pieces", "cspace_from_tasks", "scenario_districts", "task_pieces"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Progress = Callable[[int, int], None]


@dataclass(frozen=True, eq=False)
class Cell:
    """A convex 4-D cell P (in z = (x, y, w, h)) of one slice; the 5-D cell is P × Θ^k.

    Attributes
    ----------
    index : int
        Position in ``CSpace.cells``.
    slice : int
        Slice index k.
    district : int
        District number (1-based, as in the scenario's list).
    A, b : ndarray
        Irredundant unit-normal rows ``A z <= b``.
    vertices : (k, 4) ndarray
    center : (4,) ndarray
        Chebyshev centre.
    radius : float
        Chebyshev radius, m.
    """

    index: int
    slice: int
    district: int
    A: FloatArray
    b: FloatArray
    vertices: FloatArray
    center: FloatArray
    radius: float

    @classmethod
    def from_piece(cls, piece: Piece, *, index: int, slice: int, district: int) -> Cell:
        """The cell of a decomposition piece (arrays read-only: kept when they are frozen
        already, as :func:`~corral.cspace.decompose.decompose`'s are, else copied)."""
        # the frozen dataclass' __init__ sets each field through object.__setattr__ (8 calls,
        # ~1 us a cell, 10^4 cells a map): the same fields written to the instance dict at once
        cell = object.__new__(cls)
        cell.__dict__.update(index=index, slice=slice, district=district, A=_frozen(piece.A),
                             b=_frozen(piece.b), vertices=_frozen(piece.V),
                             center=_frozen(piece.center), radius=float(piece.radius))
        return cell

    @cached_property
    def bbox(self) -> FloatArray:
        """(2, 4): lower and upper corners of the bounding box."""
        return readonly(np.vstack([self.vertices.min(axis=0), self.vertices.max(axis=0)]))

    def contains(self, Z: ArrayLike, *, tol: Tolerance) -> NDArray[np.bool_]:
        """Membership of 4-D points (n, 4)."""
        Z = np.atleast_2d(np.asarray(Z, float))
        return np.all(Z @ self.A.T <= self.b + tol.feas, axis=1)


_F8 = np.dtype(np.float64)


def _frozen(x: FloatArray) -> FloatArray:
    """``x`` itself when it is a read-only C-contiguous float64 array that is not a view of
    a writable array, else a read-only copy (:func:`readonly`). A build makes ~10^4 cells
    of 4 arrays each, already frozen by :func:`~corral.cspace.decompose.decompose`: copying
    them again was a tenth of a map's build. (One ``flags`` object per test and the dtype
    by identity, native float64's singleton: a lazy plan tests ~300 arrays.)"""
    if type(x) is np.ndarray and x.dtype is _F8:
        f = x.flags
        if f.c_contiguous and not f.writeable:
            base = x.base
            if base is None or not (isinstance(base, np.ndarray) and base.flags.writeable):
                return x
    elif (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous
            and not x.flags.writeable
            and not (isinstance(x.base, np.ndarray) and x.base.flags.writeable)):
        return x  # a subclass, or float64 of another descriptor object
    return readonly(x)


def box_reach(abstraction: Abstraction, slices: Sequence[Slice]) -> float:
    """Largest half-diagonal (m) of any over-approximating box allowed by the shape rows."""
    V = abstraction.shape_vertices
    WH = V @ slices[0].M.T
    return float(np.max(np.hypot(WH[:, 0], WH[:, 1])))


@dataclass(frozen=True, eq=False)
class CSpace:
    """The exact polytopic C-space of a scenario: slices, districts and convex cells.

    It depends only on the workspace and the abstraction (not on start, goal or costs).

    Attributes
    ----------
    slices : tuple of Slice
    districts : tuple of (k, 2) ndarray
        Convex districts (district number i + 1 is ``districts[i]``).
    obstacles : tuple of (k, 2) ndarray
        The convex obstacle pieces the C-obstacles were built from.
    cells : tuple of Cell
        Ordered by (slice, district, piece order).
    clearance : float
    tol : Tolerance
    build_seconds : float
    cspace_hash : str
    complete : bool
        False for a lazy build (:func:`corral.planning.lazy.lazy_graph`): only the
        (slice, district) tasks a first route needed were built.
    """

    slices: tuple[Slice, ...]
    districts: tuple[FloatArray, ...]
    obstacles: tuple[FloatArray, ...]
    cells: tuple[Cell, ...]
    clearance: float
    abstraction: Abstraction
    tol: Tolerance
    build_seconds: float = 0.0
    cspace_hash: str = ""
    stats: dict = field(default_factory=dict)
    complete: bool = True

    @cached_property
    def cells_per_slice(self) -> tuple[int, ...]:
        counts = np.bincount([c.slice for c in self.cells], minlength=len(self.slices))
        return tuple(int(x) for x in counts)

    @cached_property
    def table(self) -> CellTable:
        """The cells as a :class:`corral.table.CellTable` (rows packed with offsets, outer
        boxes, slices; every cost-to-go 0, so the point location's tie-break is the least
        index) at this C-space's ``tol.feas`` and ``tol.angle``."""
        flats = _FLATS.get(self)
        if flats is not None and self.cells:
            return _table_of_flats(self, flats)
        return cell_table(self.cells, [s.lo for s in self.slices], [s.hi for s in self.slices],
                          tol_feas=self.tol.feas, tol_angle=self.tol.angle)

    def slices_of(self, theta: float) -> list[int]:
        """Indices of the (closed) slices containing θ (rad): one, or two on a border."""
        return [s.index for s in self.slices if bool(s.contains_angle(theta, tol=self.tol))]

    def cells_containing(self, Z4: ArrayLike, k: int) -> NDArray[np.bool_]:
        """(n, m_k) membership of 4-D points in the cells of slice k (columns in cell order):
        :func:`corral.table.slice_membership`, the point location's containment test."""
        return slice_membership(self.table, Z4, k)[0]

    def locate(self, states: ArrayLike) -> NDArray[np.intp]:
        """For each state (n, 5) ``(x, y, θ, w, h)``, the lowest-index cell containing it, or -1
        (:func:`corral.table.locate` on :attr:`table`: all costs are 0, so among the cells
        holding a state, in one slice or in two on a slice border, the least index wins)."""
        return locate(self.table, np.atleast_2d(np.asarray(states, float)))

    def cells_of_state(self, state: ArrayLike) -> list[int]:
        """Every cell containing the state ``(x, y, θ, w, h)`` (all slices that hold θ),
        ascending: :func:`corral.table.containing`."""
        s = np.asarray(state, float)
        return np.flatnonzero(containing(self.table, s[None, :])[0]).tolist()


#: The flat arrays whose views a C-space's cells are (:func:`cspace_from_tasks`): per task in
#: cell order, ``(slice k, flat)``. Kept beside the C-space, not in it, so that a pickled
#: C-space (sent to the graph's workers) carries its cells only.
_FLATS: weakref.WeakKeyDictionary[CSpace, tuple[tuple[int, Flat], ...]] = (
    weakref.WeakKeyDictionary())


def _table_of_flats(cs: CSpace, flats: Sequence[tuple[int, Flat]]) -> CellTable:
    """``cell_table(cs.cells, ...)`` (:attr:`CSpace.table`) from the flat arrays the cells are
    views of: the same arrays, bit for bit (a task's cells' rows, vertices and centres,
    concatenated in cell order as :func:`corral.table.pack` concatenates them, are slices of
    its flat arrays; the offsets are the same sums; the boxes are the same
    :func:`corral.table.outer_boxes` of the same arrays), one concatenation per array of a
    few tasks instead of one part per cell (~80 us of a lazy plan's 77 cells)."""
    As, bs, Vs, Cs = [], [], [], []
    rows, verts, ks = [0], [0], []  # Python ints: a few NumPy calls fewer per task
    for k, (A, b, ra, V, va, C, R) in flats:
        n = len(R)
        if not n:
            continue
        rl, vl = ra.tolist(), va.tolist()
        r0, r1, v0, v1 = rl[0], rl[n], vl[0], vl[n]
        As.append(A[r0:r1])
        bs.append(b[r0:r1])
        Vs.append(V[v0:v1])
        Cs.append(C[:n])
        dr, dv = rows[-1] - r0, verts[-1] - v0
        rows += [r + dr for r in rl[1:n + 1]]
        verts += [v + dv for v in vl[1:n + 1]]
        ks += [k] * n
    start = np.array(rows, np.int64)
    vstart = np.array(verts, np.int64)
    A4, b1, V4 = np.concatenate(As), np.concatenate(bs), np.concatenate(Vs)
    C4 = np.concatenate(Cs).reshape(-1, 4)
    n = len(C4)
    feas = cs.tol.feas
    return CellTable(slice_lo=np.asarray([s.lo for s in cs.slices], float),
                     slice_hi=np.asarray([s.hi for s in cs.slices], float),
                     cell_slice=np.array(ks, np.int64), cell_row_start=start, cell_A=A4, cell_b=b1,
                     cell_box=outer_boxes(A4, b1, start, V4, vstart, C4, feas),
                     cost_to_go=np.zeros(n), tol_feas=float(feas),
                     tol_angle=float(cs.tol.angle))


def cells_holding(cs: CSpace, states: ArrayLike) -> NDArray[np.bool_]:
    """(n, num_cells): every cell of ``cs`` holding each state, the answer of
    :func:`corral.table.containing_cells` (and of ``containing(cs.table, states)``) bit for
    bit, without the table. When the cells are views of their tasks' flat arrays
    (:func:`cspace_from_tasks`), a slice's rows are those arrays' rows concatenated (the
    same values in the same order as the cells' own rows, so the same test): a few
    concatenations per slice instead of one part per cell (~0.1 ms of a lazy plan)."""
    flats = _FLATS.get(cs)
    lo, hi = [s.lo for s in cs.slices], [s.hi for s in cs.slices]
    tol = cs.tol
    if flats is None:
        return containing_cells(cs.cells, lo, hi, states, tol_feas=tol.feas,
                                tol_angle=tol.angle)

    def rows_of(need: list[int]) -> list[SliceCells]:
        parts: dict[int, list[tuple[int, Flat]]] = {k: [] for k in need}
        first = 0  # the task's first cell
        for k, flat in flats:
            if k in parts:
                parts[k].append((first, flat))
            first += len(flat[6])
        out: list[SliceCells] = []
        for k in need:
            got = [(c0, f) for c0, f in parts[k] if len(f[6])]
            if not got:
                out.append(None)
                continue
            As, bs, starts = [], [], []
            rows = 0
            for _c0, (A, b, ra, _V, _va, _C, R) in got:
                n = len(R)
                r0, r1 = int(ra[0]), int(ra[n])
                As.append(A[r0:r1])
                bs.append(b[r0:r1])
                starts.append(ra[:n] + (rows - r0))
                rows += r1 - r0
            counts = [len(f[6]) for _, f in got]
            first = got[0][0]
            if all(got[i + 1][0] == got[i][0] + counts[i] for i in range(len(got) - 1)):
                ids = np.arange(first, first + sum(counts), dtype=np.intp)  # (one run)
            else:
                ids = np.concatenate([np.arange(c0, c0 + m, dtype=np.intp)
                                      for (c0, _), m in zip(got, counts, strict=True)])
            one = len(got) == 1
            out.append((As[0] if one else np.concatenate(As), bs[0] if one else np.concatenate(bs),
                        (starts[0] if one else np.concatenate(starts)).astype(np.intp),
                        ids))
        return out

    return containing_rows(len(cs.cells), rows_of, lo, hi, states, tol_feas=tol.feas,
                           tol_angle=tol.angle)


def scenario_districts(scenario: Scenario, slices: Sequence[Slice] | None = None, *,
                       tol: Tolerance | None = None,
                       tree: STRtree | None = None) -> tuple[FloatArray, ...]:
    """The scenario's districts: as given, or automatic (``districts = "auto"``; ``tree``:
    the STRtree of the workspace's convex obstacles, when the caller has it)."""
    tol = tol or scenario.tol
    ws = scenario.workspace
    if ws.districts is not None:
        return tuple(ws.districts)
    slices = slices if slices is not None else make_slices(scenario.abstraction, tol=tol)
    reach = box_reach(scenario.abstraction, slices) + ws.clearance
    return tuple(readonly(d) for d in auto_districts(
        ws.boundary_polygon, ws.convex_obstacles, reach, ws.max_obstacles_per_district, tol=tol,
        tree=tree))


_UNSEEN = object()


def _slice_task(
    sl: Slice,
    district_id: int,
    district: FloatArray,
    obstacle_ids: NDArray[np.intp],
    obstacles: Sequence[FloatArray],
    hull: tuple[FloatArray, FloatArray],
    abstraction: Abstraction,
    clearance: float,
    tol: Tolerance,
    store: SliceRows | None = None,
) -> Pieces:
    """Cells of one (slice, district): the base prism minus the relevant C-obstacles, as
    :class:`~corral.cspace.decompose.Pieces` (flat read-only arrays, which the cells keep).

    ``store`` memoises the slice's rows across tasks (a new one when not given).
    """
    if store is None:
        store = SliceRows(obstacles, clearance, tol=tol)
    Ad, bd = district_rows(district)
    As, bs = store.box(sl, abstraction, hull[0], hull[1])  # shape and workspace rows
    A = np.concatenate([Ad, As])
    b = np.concatenate([bd, bs])
    # the same rows, bit for bit, give the same piece: a slice and its mirror image (θ and
    # -θ: |cos| and |sin| are exactly even) share the box rows, so their tasks of a district
    # share the base (17 % of paper's tasks)
    key = A.tobytes() + b.tobytes()
    base = store.bases.get(key, _UNSEEN)
    if base is _UNSEEN:
        base = store.bases[key] = make_piece(A, b, tol=tol)
    if base is None:
        return Pieces.empty()
    return decompose(base, store.cobstacles(sl, obstacle_ids), tol=tol)


def _relevant_union(relevant: Sequence[NDArray[np.intp]]) -> NDArray[np.intp]:
    """The obstacles relevant to some district, ascending (``np.unique`` of their
    concatenation, from a set: ``np.unique`` imports ``numpy.ma`` on its first call, ~16 ms
    of a fresh process's first lazy plan)."""
    return np.array(sorted({i for r in relevant for i in r.tolist()}), np.intp)


#: A lazy build's slice computes the rows of every relevant obstacle on its first task when
#: there are at most this many (:attr:`BuildInputs._task_rows`).
TASK_PREFETCH_MAX = 48


@dataclass(frozen=True, eq=False)
class BuildInputs:
    """What every (slice, district) task of a build needs: the scenario's slices, districts,
    convex obstacle pieces and, per district, the obstacles within the rectangle's reach.

    ``reach`` (m) is the largest half-diagonal of an over-approximating box plus the clearance.
    """

    slices: tuple[Slice, ...]
    districts: tuple[FloatArray, ...]
    obstacles: tuple[FloatArray, ...]
    relevant: tuple[NDArray[np.intp], ...]
    hull: tuple[FloatArray, FloatArray]
    abstraction: Abstraction
    clearance: float
    reach: float
    tol: Tolerance

    @cached_property
    def district_polygons(self) -> tuple[Polygon, ...]:
        """The districts as shapely polygons."""
        return tuple(Polygon(d) for d in self.districts)

    @cached_property
    def _slice_rows(self) -> SliceRows:
        """The rows of a full build: a slice's first task computes those of every obstacle
        relevant to some district, in one batch."""
        ids = _relevant_union(self.relevant)
        return SliceRows(self.obstacles, self.clearance, tol=self.tol, prefetch=ids)

    @cached_property
    def _task_rows(self) -> SliceRows:
        """The rows of single tasks (:func:`task_pieces`, a lazy build). With at most
        :data:`TASK_PREFETCH_MAX` obstacles relevant to some district, a slice's first task
        computes all of theirs in one batch, as a full build does: a batch costs about the
        same up to there (NumPy's per-call cost, per vertex count), and a lazy search builds
        several tasks of a slice (cluttered: 3 tasks, ~0.25 ms of rows instead of ~0.48;
        paper: 7, ~0.08 instead of ~0.7). Beyond it (a map) each task computes only its own
        missing ones. The rows of an obstacle do not depend on the batch
        (:func:`~corral.cspace.rows.cobstacle_rows_many`)."""
        ids = _relevant_union(self.relevant)
        prefetch = ids if len(ids) <= TASK_PREFETCH_MAX else None
        return SliceRows(self.obstacles, self.clearance, tol=self.tol, prefetch=prefetch)

    @property
    def shared(self) -> tuple:
        """The argument every :func:`_cell_task` call shares (sent once to each worker)."""
        return self._shared(self._slice_rows)

    def _shared(self, store: SliceRows) -> tuple:
        return (self.slices, self.districts, self.relevant, self.obstacles, self.hull,
                self.abstraction, self.clearance, self.tol, store)

    @property
    def tasks(self) -> list[tuple[int, int]]:
        """Every task ``(slice k, district index di)``, in build order."""
        return [(sl.index, di) for sl in self.slices for di in range(len(self.districts))]


#: :func:`build_inputs`' memo: the inputs of the last few C-spaces, keyed on
#: ``(cspace_hash, tol)``, least recently used first (cleared by
#: :func:`~corral.cspace.rows.clear_row_cache`).
_INPUTS: dict[tuple[str, Tolerance], BuildInputs] = {}
_INPUTS_MAX = 8
on_clear(_INPUTS.clear)
on_clear(clear_slice_tables)  # the table's memo of slices-only tables (cells_holding)


def build_inputs(scenario: Scenario, *, tol: Tolerance | None = None) -> BuildInputs:
    """Slices, districts and relevant obstacles of ``scenario`` (cheap: no LP).

    Memoised in this process for the last :data:`_INPUTS_MAX` C-spaces: they depend only on
    the workspace, the abstraction and ``tol``, which the key ``(scenario.cspace_hash, tol)``
    covers (the hash of the geometry, districts, clearance, abstraction and a given
    tolerance; a scenario's copy with another start, goal or costs, such as the one
    :func:`corral.pipeline.planning_scenario` makes, has the same). A second query of the
    same C-space then reuses them, with the rows and base pieces its lazy tasks memoised
    (:attr:`BuildInputs._task_rows`). :func:`~corral.cspace.rows.clear_row_cache` forgets
    them. A full build (:func:`build_cspace`) makes its own, so that its rows of every
    obstacle and slice are not kept.
    """
    tol = tol or scenario.tol
    key = (scenario.cspace_hash, tol)
    hit = _INPUTS.get(key)
    if hit is None:
        hit = _make_inputs(scenario, tol)
    remember(_INPUTS, key, hit, _INPUTS_MAX)  # now the most recently used
    return hit


def _make_inputs(scenario: Scenario, tol: Tolerance) -> BuildInputs:
    """:func:`build_inputs` without the memo."""
    ws = scenario.workspace
    ab = scenario.abstraction
    slices = make_slices(ab, tol=tol)
    reach = box_reach(ab, slices) + ws.clearance
    obstacles = ws.convex_obstacles
    # one tree for the districts and relevance
    tree = STRtree(to_shapely_many(obstacles))
    districts = scenario_districts(scenario, slices, tol=tol, tree=tree)
    polygons = to_shapely_many(districts)
    relevant = tuple(relevant_obstacles_many(polygons, tree, reach))
    inputs = BuildInputs(slices=tuple(slices), districts=tuple(districts),
                         obstacles=tuple(obstacles), relevant=relevant, hull=ws.hull_rows,
                         abstraction=ab, clearance=ws.clearance, reach=reach, tol=tol)
    # the cached property, filled with the polygons made here (a frozen dataclass: through
    # the instance dict, where functools.cached_property keeps its value)
    inputs.__dict__["district_polygons"] = tuple(polygons)
    return inputs


def task_pieces(inputs: BuildInputs, k: int, di: int) -> Pieces:
    """The cells (as pieces, in piece order) of slice k in district index di."""
    return _cell_task(inputs._shared(inputs._task_rows), (k, di))


def _cell_task(shared: tuple, item: tuple[int, int]) -> Pieces:
    """One (slice k, district index di) task for :mod:`corral.cspace.parallel` executors
    (its :class:`~corral.cspace.decompose.Pieces` go back from a worker as 7 arrays, not 4
    per cell)."""
    slices, districts, relevant, obstacles, hull, ab, clearance, tol, store = shared
    k, di = item
    return _slice_task(slices[k], di + 1, districts[di], relevant[di], obstacles, hull, ab,
                       clearance, tol, store)


def _cells_of_flat(flat: Flat, start: int, k: int, district: int) -> list[Cell]:
    """The cells of a task's flat arrays, numbered from ``start``: read-only views of them.

    The arrays are frozen here too (a worker's come back unpickled, writable); nothing else
    holds them. Each cell's fields go to its dict at once, as in :meth:`Cell.from_piece`.
    """
    A, b, ra, V, va, C, R = flat
    for a in (A, b, V, C):
        a.setflags(write=False)
    rl, vl = ra.tolist(), va.tolist()
    new = object.__new__
    cells = []
    for i, r in enumerate(R.tolist()):
        cell = new(Cell)
        cell.__dict__.update(index=start + i, slice=k, district=district,
                             A=A[rl[i]:rl[i + 1]], b=b[rl[i]:rl[i + 1]],
                             vertices=V[vl[i]:vl[i + 1]], center=C[i], radius=r)
        cells.append(cell)
    return cells


def cells_of_pieces(pieces: Pieces | Sequence[Piece], start: int, k: int,
                    district: int) -> list[Cell]:
    """The cells of one task's pieces, numbered from ``start``, in slice ``k`` and district
    number ``district`` (1-based).

    A :class:`~corral.cspace.decompose.Pieces` (what :func:`task_pieces` returns): read-only
    views of its flat arrays, made without a :class:`~corral.cspace.decompose.Piece` per cell
    (iterating the pieces makes one, and :meth:`Cell.from_piece` tests four arrays of each:
    ~3 us a cell instead of ~1). Any other sequence of pieces: :meth:`Cell.from_piece` each.
    Either way the same cells, bit for bit.
    """
    if isinstance(pieces, Pieces):
        return _cells_of_flat(pieces.flat, start, k, district)
    return [Cell.from_piece(p, index=start + j, slice=k, district=district)
            for j, p in enumerate(pieces)]


def _renumbered(cells: Sequence[Cell], start: int) -> list[Cell]:
    """``cells`` numbered from ``start`` on: themselves when they are already, else new cells
    with the same fields (the same arrays) but the index."""
    if all(c.index == start + i for i, c in enumerate(cells)):
        return list(cells)
    new = object.__new__
    out = []
    for i, c in enumerate(cells):
        cell = new(Cell)
        cell.__dict__.update(index=start + i, slice=c.slice, district=c.district, A=c.A, b=c.b,
                             vertices=c.vertices, center=c.center, radius=c.radius)
        out.append(cell)
    return out


def cspace_from_tasks(scenario: Scenario, inputs: BuildInputs,
                      results: Sequence[tuple[tuple[int, int], Sequence[Piece]]], *,
                      seconds: float, complete: bool = True, stats: dict | None = None,
                      made: Sequence[Sequence[Cell]] | None = None) -> CSpace:
    """The :class:`CSpace` of the tasks' pieces, cells numbered in the order given.

    A task's :class:`~corral.cspace.decompose.Pieces` (what :func:`_cell_task` returns): the
    cells keep views of its flat arrays; any other sequence of pieces: copied read-only
    where they are not already (:meth:`Cell.from_piece`). ``made``: per task, its cells as
    :func:`cells_of_pieces` made them already under another numbering (a lazy search's,
    in build order): they are kept where their index is the new one, else the same fields
    are renumbered (the same cells, without making their views again).

    ``complete=False`` marks a C-space holding only some tasks (a lazy build): its cells are
    exact, but places outside the built tasks have no cells although they may be free.
    """
    cells: list[Cell] = []
    flats: list[tuple[int, Flat]] | None = []
    for t, ((k, di), pieces) in enumerate(results):
        if flats is not None:
            if isinstance(pieces, Pieces):
                flats.append((k, pieces.flat))
            else:
                flats = None  # some cells are not views of flat arrays
        if made is not None:
            cells += _renumbered(made[t], len(cells))
        else:
            cells += cells_of_pieces(pieces, len(cells), k, di + 1)
    base = {"reach": inputs.reach, "relevant_per_district": [len(r) for r in inputs.relevant]}
    cs = CSpace(slices=inputs.slices, districts=inputs.districts, obstacles=inputs.obstacles,
                cells=tuple(cells), clearance=inputs.clearance, abstraction=inputs.abstraction,
                tol=inputs.tol, build_seconds=seconds, cspace_hash=scenario.cspace_hash,
                stats=base | (stats or {}), complete=complete)
    if flats:
        _FLATS[cs] = tuple(flats)
    return cs


def build_cspace(
    scenario: Scenario,
    *,
    tol: Tolerance | None = None,
    progress: Progress | None = None,
    workers: int | str = "auto",
    executor: Executor | None = None,
) -> CSpace:
    """Build the C-space of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    tol : Tolerance, optional
        Defaults to ``scenario.tol``.
    progress : callable(done, total), optional
        Called after each (slice, district) task (or chunk of tasks, in parallel).
    workers : int or "auto"
        1: serial; n > 1: n processes in all, this one and a local pool of n - 1
        (:class:`~corral.cspace.parallel.ProcessExecutor`); ``"auto"`` (default): serial,
        switching to a pool when the first tasks show the build is long (see
        :class:`~corral.cspace.parallel.AutoExecutor`). Ignored when ``executor`` is given.
    executor : Executor, optional
        Any executor of :mod:`corral.cspace.parallel` (e.g. a ``DaskExecutor``).

    Returns
    -------
    CSpace
        The same cells in the same order whatever the executor.
    """
    t0 = time.perf_counter()
    inputs = _make_inputs(scenario, tol or scenario.tol)
    executor = executor if executor is not None else make_executor(workers)
    log.info("building C-space: %d slices x %d districts, %d convex obstacle pieces (%s)",
             len(inputs.slices), len(inputs.districts), len(inputs.obstacles),
             executor.description)
    items = inputs.tasks
    results = executor.map(_cell_task, inputs.shared, items, progress)
    if not any(results):
        raise EmptyCSpaceError("the C-space has no cells: no rectangle allowed by the shape rows "
                            "fits anywhere in the workspace")
    dt = time.perf_counter() - t0
    cs = cspace_from_tasks(scenario, inputs, list(zip(items, results, strict=True)), seconds=dt,
                           stats={"executor": executor.description})
    log.info("C-space: %d cells in %.2f s", len(cs.cells), dt)
    return cs
