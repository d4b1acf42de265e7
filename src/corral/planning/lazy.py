"""A lazy, goal-directed build: only the (slice, district) tasks a first route needs.

The full build decomposes every (slice k, district m) prism and joins all the cells; its cost
is the whole map's, whatever the start and goal. The first plan of one query needs less: a
chain of cells from the start to the goal. :func:`lazy_graph` builds tasks one at a time, in
the order of a cheap estimate of how far a route through them would be, and stops as soon as
a start cell and a goal cell are joined.

What stays exact. A task's cells are the full build's (the same function makes them, in the
same piece order) and an edge between two built cells is the full graph's edge (adjacency and
exit region depend on the two cells only). So the returned graph is the full graph restricted
to the built tasks, the route is a route of the full graph, and the feedback plan over the
built cells keeps every guarantee of METHOD.md sections 5-6 for the states it covers. What is
not kept: optimality (a cheaper route may cross tasks never built) and a cost-to-go for cells
outside the built tasks (the C-space is marked ``complete=False`` and cannot be stored).

Search. Tasks form a graph: (k, m)-(k, m') for districts that share a border, (k, m)-(k±1, m)
(θ wraps). The start and goal tasks are built first. Then, each step, the unbuilt neighbour of a
built task holding a cell of the start's (goal's) component is built whose such cell comes
closest to the goal (start): distance from the cell's vertex mean, plus ``reach × Δ`` (m, how far
a corner of the largest box moves over one slice) per slice still to turn from the
neighbour's slice to the goal's (start's). Ties go to the
smaller ``d(start tasks, task) + d(task, goal tasks)`` on the task graph (weights: centroid
distance between districts, ``reach × Δ`` between slices), then to (slice, district). As soon
as either component has no unbuilt neighbouring task left it is closed in the full graph too,
and holds no cell of the other: no route exists (the caller then builds all, for the
certificate and the explanation).
"""

from __future__ import annotations

import heapq
import logging
import math
import time
import weakref
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.strtree import STRtree

from ..cspace.build import (
    BuildInputs,
    Cell,
    CSpace,
    build_inputs,
    cells_of_pieces,
    cspace_from_tasks,
    task_pieces,
)
from ..cspace.decompose import Pieces
from ..cspace.slices import Slice
from ..geometry.angles import TWO_PI, offset_from
from ..scenario import Scenario, State
from ..tolerance import Tolerance
from .graph import CellGraph, EdgeBatch, batch_table, lateral_batch, rotational_batch
from .plan import plan_route

if TYPE_CHECKING:  # SciPy is imported where task_graph runs: a lazy search does not need it
    from scipy.sparse import coo_matrix

__all__ = ["LazyStats", "cell_correspondence", "lazy_graph", "task_graph"]

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
Task = tuple[int, int]  # (slice k, district index di)


@dataclass
class _Partial:
    """The cells built so far, as the graph functions read a C-space (``cells``, ``tol``,
    ``slices``); cells are numbered in build order, ``pieces[t]`` holds task t's pieces (its
    cells are views of their flat arrays)."""

    slices: tuple[Slice, ...]
    tol: Tolerance
    cells: list[Cell] = field(default_factory=list)
    pieces: dict[Task, Pieces] = field(default_factory=dict)


@dataclass(frozen=True)
class LazyStats:
    """What a lazy build did: tasks built of all, in order, and the wall time (s).

    ``inputs_seconds``, ``decompose_seconds`` and ``edges_seconds`` (s) are the parts of
    ``seconds`` spent making the scene's slices and districts (``build_inputs``), decomposing
    the built tasks, and finding their cells' edges; the rest is the search's bookkeeping and
    assembling the graph."""

    tasks_total: int
    order: tuple[Task, ...]
    seconds: float
    joined: bool
    inputs_seconds: float = 0.0
    decompose_seconds: float = 0.0
    edges_seconds: float = 0.0

    @property
    def tasks_built(self) -> int:
        return len(self.order)


def _district_adjacency(inputs: BuildInputs) -> list[list[int]]:
    """For each district, the districts whose polygons touch it (within ``tol.feas``): a
    superset of the pairs that can hold laterally adjacent cells (those share a segment)."""
    polys = np.array(inputs.district_polygons, dtype=object)
    # one bulk query for all districts instead of a Python loop of one query per district
    i, j = STRtree(polys).query(polys, predicate="dwithin", distance=inputs.tol.feas)
    out: list[list[int]] = [[] for _ in polys]
    for a, b in zip(i.tolist(), j.tolist(), strict=True):
        if a != b:
            out[a].append(b)
    return [sorted(x) for x in out]


def _task_weights(inputs: BuildInputs, adj: list[list[int]]
                  ) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray, FloatArray]:
    """``(src, dst, w_lat, w_rot)``: the task graph's lateral arcs ``src[t] -> dst[t]``
    between districts (the same in every slice) and their weights (m, centroid distance),
    and per slice k the weight (m, ``reach × Δ_k``) of its arcs to k ± 1."""
    nd = len(inputs.districts)
    cen = shapely.centroid(np.array(inputs.district_polygons, dtype=object))
    C = np.column_stack([shapely.get_x(cen), shapely.get_y(cen)])
    src = np.repeat(np.arange(nd), [len(a) for a in adj])
    dst = np.array([dj for a in adj for dj in a], np.intp)
    w_lat = np.maximum(np.hypot(*(C[src] - C[dst]).T), inputs.tol.feas)
    width = np.array([sl.hi - sl.lo for sl in inputs.slices])
    w_rot = np.maximum(inputs.reach * width, inputs.tol.feas)
    return src, dst, w_lat, w_rot


def task_graph(inputs: BuildInputs, adj: list[list[int]] | None = None) -> coo_matrix:
    """The weighted task graph (nodes ``k * n_districts + di``) over the district adjacency
    ``adj`` (:func:`_district_adjacency` when not given).

    Weights (m): centroid distance between touching districts of one slice; ``reach × Δ``
    between the same district in neighbouring slices.
    """
    from scipy.sparse import coo_matrix

    nd, q = len(inputs.districts), len(inputs.slices)
    adj = adj if adj is not None else _district_adjacency(inputs)
    # the same entries as a loop over (k, di, neighbour), as arrays: a Python loop over every
    # task was most of a small lazy search's bookkeeping
    src, dst, w_lat, w_rot = _task_weights(inputs, adj)
    base = np.arange(q, dtype=np.intp)[:, None] * nd
    rows = [(base + src).ravel()]
    cols = [(base + dst).ravel()]
    w = [np.tile(w_lat, q)]
    k = np.arange(q, dtype=np.intp)
    # the neighbouring slices k ± 1 (θ wraps): two with q >= 3, one with q = 2, none with 1
    for step in (1, -1)[:max(0, min(2, q - 1))]:
        k2 = (k + step) % q
        rows.append((k[:, None] * nd + np.arange(nd)).ravel())
        cols.append((k2[:, None] * nd + np.arange(nd)).ravel())
        w.append(np.repeat(w_rot, nd))
    M = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(q * nd, q * nd))
    return M


class _TaskDistance:
    """Distances (m) on :func:`task_graph` from a set of source tasks, settled on demand: a
    Dijkstra on plain lists that runs only until the asked task is settled (a search asks
    for a few tasks near its ends; hand-written since SciPy's call costs more than that).

    The same values as ``scipy.sparse.csgraph.dijkstra(task_graph(...), indices=sources,
    min_only=True)``, bit for bit: the same arcs and weights (:func:`_task_weights`), and a
    Dijkstra's distances do not depend on its order (each is the least, over paths, of the
    path's rounded sum: rounding is monotone and the weights are positive);
    tests/test_lazy_search.py compares them on every task of three scenes."""

    def __init__(self, q: int, nd: int, lateral: list[list[tuple[int, float]]],
                 w_rot: list[float], sources: list[int]) -> None:
        self.q, self.nd, self.lateral, self.w_rot = q, nd, lateral, w_rot
        n = q * nd
        self.done: list[float | None] = [None] * n  # settled distances
        self.tent = [math.inf] * n
        for s in sources:
            self.tent[s] = 0.0
        self.heap = [(0.0, s) for s in sorted(set(sources))]

    def __call__(self, x: int) -> float:
        done, tent, heap = self.done, self.tent, self.heap
        nd, lateral, w_rot = self.nd, self.lateral, self.w_rot
        n = self.q * nd
        pop, push = heapq.heappop, heapq.heappush
        while done[x] is None and heap:
            d, u = pop(heap)
            if done[u] is not None:
                continue
            done[u] = d
            k, di = divmod(u, nd)
            base = u - di  # k * nd
            for dj, w in lateral[di]:
                y = base + dj
                t = d + w
                if t < tent[y] and done[y] is None:
                    tent[y] = t
                    push(heap, (t, y))
            t = d + w_rot[k]
            # the same district in slices k + 1 and k - 1 (θ wraps): ((k ± 1) % q) * nd + di
            y = (base + nd) % n + di
            if t < tent[y] and done[y] is None:
                tent[y] = t
                push(heap, (t, y))
            y = (base - nd) % n + di
            if t < tent[y] and done[y] is None:
                tent[y] = t
                push(heap, (t, y))
        dx = done[x]
        return math.inf if dx is None else dx


class _Static:
    """What a search needs of the scenario's inputs whatever the query: the districts as a
    shapely array, the slices' bounds, the district adjacency, and (made on first use) the
    task graph's arcs as plain lists. Kept per :class:`BuildInputs` object while it lives
    (:func:`_static`), so that a further query on the same inputs (a prepared scenario,
    whose inputs are memoised) does not make them again; a new inputs object starts empty."""

    def __init__(self, inputs: BuildInputs) -> None:
        # (no reference to inputs: the memo's values must not keep their keys alive)
        self.polys = np.array(inputs.district_polygons, dtype=object)
        self.lo = np.array([sl.lo for sl in inputs.slices])
        self.hi = np.array([sl.hi for sl in inputs.slices])
        self.index = [sl.index for sl in inputs.slices]
        self.adj = _district_adjacency(inputs)
        self._arcs: tuple[list[list[tuple[int, float]]], list[float]] | None = None

    def arcs(self, inputs: BuildInputs) -> tuple[list[list[tuple[int, float]]], list[float]]:
        """Per district its lateral arcs ``(dj, w)`` and per slice the rotational weight (m),
        those of :func:`task_graph` (:func:`_task_weights`) of ``inputs`` (these ones')."""
        if self._arcs is None:
            src, dst, w_lat, w_rot = _task_weights(inputs, self.adj)
            lateral: list[list[tuple[int, float]]] = [[] for _ in inputs.districts]
            for a, b, w in zip(src.tolist(), dst.tolist(), w_lat.tolist(), strict=True):
                lateral[a].append((b, w))
            self._arcs = (lateral, w_rot.tolist())
        return self._arcs


_STATIC: weakref.WeakKeyDictionary[BuildInputs, _Static] = weakref.WeakKeyDictionary()


def _static(inputs: BuildInputs) -> _Static:
    """The :class:`_Static` of ``inputs`` (made on first use, kept while they live)."""
    st = _STATIC.get(inputs)
    if st is None:
        st = _STATIC[inputs] = _Static(inputs)
    return st


def _state_tasks(inputs: BuildInputs, state: State) -> list[Task]:
    """Tasks whose cells may hold ``state``: the slices containing θ, the districts within
    ``10 tol.feas`` of (x, y) (generous: a task too many only costs time)."""
    return _end_tasks(inputs, [state])[0]


def _in_slices(inputs: BuildInputs, Z: FloatArray) -> NDArray[np.bool_]:
    """(n, q): state ``Z[j]``'s θ lies in slice k (``Slice.contains_angle``'s formula,
    elementwise: the same answers)."""
    st, tol = _static(inputs), inputs.tol
    t = offset_from(Z[:, 2:3], st.lo[None, :])
    return (t <= (st.hi - st.lo) + tol.angle) | (t >= TWO_PI - tol.angle)


def _end_tasks(inputs: BuildInputs, states: list[State]) -> list[list[Task]]:
    """:func:`_state_tasks` of several states at once: one slice test and one distance query
    for all (elementwise the same operations: ``Slice.contains_angle``'s formula and
    GEOS' point-polygon distance)."""
    return _end_tasks_in(inputs, states)[0]


def _end_tasks_in(inputs: BuildInputs, states: list[State]
                  ) -> tuple[list[list[Task]], list[list[bool]]]:
    """:func:`_end_tasks` and, per state, which slices hold its θ (:func:`_in_slices`)."""
    tol = inputs.tol
    st = _static(inputs)
    Z = np.array([s.as_array() for s in states])
    in_slice = _in_slices(inputs, Z)
    pts = np.asarray(shapely.points(Z[:, :2]), dtype=object)
    near = (shapely.distance(st.polys[None, :], pts[:, None]) <= 10 * tol.feas).tolist()
    index = st.index
    holds = in_slice.tolist()
    out = []
    for j in range(len(states)):
        ks = [index[k] for k, h in enumerate(holds[j]) if h]
        ds = [di for di, h in enumerate(near[j]) if h]
        out.append([(k, di) for k in ks for di in ds])
    return out, holds


def _holding(pieces: Pieces, first: int, zs: list[FloatArray], tol: Tolerance
             ) -> list[list[int]]:
    """Per state of ``zs``, the cells of one task (its ``pieces``, numbered from ``first``)
    that hold it, for states whose θ lies in their slice (the caller's test,
    :func:`_in_slices`) and whose (x, y, w, h) is the entry of ``zs``: in the cell within
    ``tol.feas`` (as ``Cell.contains``), for all cells at once.

    The product runs on the task's flat rows, which are its cells' rows concatenated in
    piece order: the same matrix as a concatenation of the cells' own rows, so the same
    bits (a BLAS product's bits may depend on a row's place in the matrix); one product
    per state (a matrix product of several might sum otherwise)."""
    A, b, ra = pieces.flat[:3]
    n = len(ra) - 1
    if n <= 0:
        return [[] for _ in zs]
    r1 = int(ra[-1])
    A1, bf, starts = A[:r1], b[:r1] + tol.feas, ra[:-1]
    out = []
    for z4 in zs:
        ok = np.logical_and.reduceat(A1 @ z4 <= bf, starts)
        out.append([i + first for i in np.flatnonzero(ok).tolist()])
    return out


class _UnionFind:
    """Connected components of the built cells, grown edge by edge (a hand-written union-find:
    SciPy's connected_components would redo the whole graph after every task).

    Each component carries ``side`` bits (1: holds a start cell, 2: a goal cell) and its
    members, so that a merge reports the cells that just joined the start's or the goal's
    component (the search then updates only the tasks holding them)."""

    def __init__(self) -> None:
        self.parent: list[int] = []
        self.members: list[list[int]] = []  # valid at roots
        self.side: list[int] = []  # valid at roots
        self.joined: tuple[list[int], list[int]] = ([], [])  # cells that gained bit 1 / 2

    def add(self, n: int) -> None:
        first = len(self.parent)
        self.parent.extend(range(first, first + n))
        self.members.extend([i] for i in range(first, first + n))
        self.side.extend([0] * n)

    def find(self, a: int) -> int:
        p = self.parent
        while p[a] != a:
            p[a] = p[p[a]]
            a = p[a]
        return a

    def mark(self, a: int, bit: int) -> None:
        """Cell ``a``'s component holds a start (bit 1) or goal (bit 2) cell."""
        r = self.find(a)
        if not self.side[r] & bit:
            self.side[r] |= bit
            self.joined[bit - 1].extend(self.members[r])

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return
        keep, gone = min(ra, rb), max(ra, rb)
        sk, sg = self.side[keep], self.side[gone]
        for bit in (1, 2):
            if sk & bit and not sg & bit:
                self.joined[bit - 1].extend(self.members[gone])
            elif sg & bit and not sk & bit:
                self.joined[bit - 1].extend(self.members[keep])
        self.parent[gone] = keep
        self.side[keep] = sk | sg
        a_list, b_list = self.members[keep], self.members[gone]
        if len(a_list) < len(b_list):  # the smaller list moves: O(n log n) over all merges
            a_list, b_list = b_list, a_list
        a_list.extend(b_list)
        self.members[keep], self.members[gone] = a_list, []

    def union_all(self, us: list[int], vs: list[int]) -> None:
        """:meth:`union` of every pair ``(us[t], vs[t])``, in order: the same steps written
        inline (the roots by :meth:`find`'s path halving; most pairs are already joined)."""
        p, side, members = self.parent, self.side, self.members
        j1, j2 = self.joined
        for a, b in zip(us, vs, strict=True):
            while p[a] != a:
                p[a] = p[p[a]]
                a = p[a]
            while p[b] != b:
                p[b] = p[p[b]]
                b = p[b]
            if a == b:
                continue
            if b < a:  # a keeps, b goes (the lower root keeps, as in union)
                a, b = b, a
            sk, sg = side[a], side[b]
            if sk != sg:
                if sk & 1 and not sg & 1:
                    j1.extend(members[b])
                elif sg & 1 and not sk & 1:
                    j1.extend(members[a])
                if sk & 2 and not sg & 2:
                    j2.extend(members[b])
                elif sg & 2 and not sk & 2:
                    j2.extend(members[a])
                side[a] = sk | sg
            p[b] = a
            la, lb = members[a], members[b]
            if len(la) < len(lb):  # the smaller list moves
                la, lb = lb, la
            la.extend(lb)
            members[a], members[b] = la, []

    def take_joined(self) -> tuple[list[int], list[int]]:
        """The cells that joined the start's / goal's component since the last call."""
        out, self.joined = self.joined, ([], [])
        return out


#: Relative slack (dimensionless) of :class:`_MeanBounds`' filter: a generous multiple of
#: the unit roundoff 2⁻⁵² bounding, per vertex summed, how far two summation orders of a
#: vertex mean (and the subtraction and hypot after it) can differ.
MEAN_FILTER_SLACK = 64 * 2.0**-52

#: At most this many cells asked: :class:`_MeanBounds` takes each one's own mean (the
#: filter's fixed cost, ~6 NumPy calls, exceeds a few means).
MEAN_FILTER_MIN = 6


class _MeanBounds:
    """The distance (m) from a target to the nearest vertex mean of some cells of one task,
    as the search defines it: ``np.hypot(*(cell.vertices[:, :2].mean(axis=0) - target))``
    per cell, the least of them; with one NumPy mean per cell only for the cells that can
    be the least.

    All of the task's means are first made at once from its flat vertices (one reduction:
    sums in another order than ``mean``'s pairwise sums, so they may differ in the last
    bits). Of the asked cells, those whose such distance lies within ``margin`` of the least
    are the candidates; ``margin`` = ``MEAN_FILTER_SLACK`` × (vertices per cell) × (the
    task's largest |x|, |y| + |target| + distance + 1 m) exceeds twice any difference
    between the two orders' distances, so the exact least is a candidate's. The exact
    distances of the candidates (usually one) are then made as the search always made them:
    the same value, bit for bit (tests/test_lazy_search.py)."""

    def __init__(self, part: _Partial, pieces: Pieces, ids: list[int]) -> None:
        self.part, self.pieces = part, pieces
        self.first = ids[0] if ids else 0
        self.exact: dict[int, tuple[float, float]] = {}
        self._S: tuple[FloatArray, float, int] | None = None

    def _approx(self) -> tuple[FloatArray, float, int]:
        """The reduction's means (n, 2), the largest |x|, |y| and vertices per cell."""
        if self._S is None:
            V, va = self.pieces.flat[3], self.pieces.flat[4]
            XY = V[:int(va[-1]), :2]
            counts = np.diff(va)
            self._S = (np.add.reduceat(XY, va[:-1], axis=0) / counts[:, None],
                       float(np.abs(XY).max()), int(counts.max()))
        return self._S

    def mean(self, i: int) -> tuple[float, float]:
        """Cell i's (x, y) vertex mean as ``mean`` gives it (m), as Python floats."""
        m = self.exact.get(i)
        if m is None:
            mx, my = self.part.cells[i].vertices[:, :2].mean(axis=0).tolist()
            m = self.exact[i] = (mx, my)
        return m

    def _exact(self, i: int, tx: float, ty: float) -> float:
        """``float(np.hypot(*(mean(i) - target[:2])))`` (m): the same differences in Python
        floats (IEEE subtraction either way) and NumPy's hypot, without the 2-vectors."""
        mx, my = self.mean(i)
        return float(np.hypot(mx - tx, my - ty))

    def least_distance(self, ids: list[int], target: FloatArray) -> float:
        """min over ``ids`` of ``float(np.hypot(*(mean(i) - target[:2])))`` (m)."""
        tx, ty = float(target[0]), float(target[1])
        if len(ids) <= MEAN_FILTER_MIN:  # a few cells: each one's own mean is cheaper
            return min(self._exact(i, tx, ty) for i in ids)
        S, span, nv = self._approx()
        loc = np.asarray(ids, np.intp) - self.first
        da = np.hypot(S[loc, 0] - tx, S[loc, 1] - ty)
        lo = float(da.min())
        margin = MEAN_FILTER_SLACK * nv * (span + abs(tx) + abs(ty) + lo + 1.0)
        cand = np.flatnonzero(da <= lo + margin).tolist()
        return min(self._exact(ids[j], tx, ty) for j in cand)


class _TieBreak:
    """The queue's tie-break of a task, ``d(start tasks, t) + d(t, goal tasks)`` on the task
    graph (m), its distances made on first use (:class:`_TaskDistance`). Apart from the
    search, so that the queue's keys referring to it make no reference cycle (a cycle
    would keep each search's cells alive until the cyclic garbage collector runs)."""

    def __init__(self, inputs: BuildInputs, static: _Static, start_tasks: list[Task],
                 goal_tasks: list[Task]) -> None:
        self.inputs, self.static = inputs, static
        self.q, self.nd = len(inputs.slices), len(inputs.districts)
        self.start_tasks, self.goal_tasks = start_tasks, goal_tasks
        self._f: tuple[_TaskDistance, _TaskDistance] | None = None
        self._memo: dict[Task, float] = {}  # the values given (a heap compares a key often)

    def __call__(self, t: Task) -> float:
        v = self._memo.get(t)
        if v is None:
            v = self._memo[t] = self._value(t)
        return v

    def _value(self, t: Task) -> float:
        if self._f is None:
            lateral, wr = self.static.arcs(self.inputs)
            nd = self.nd
            self._f = (_TaskDistance(self.q, nd, lateral, wr,
                                     [k * nd + d for k, d in self.start_tasks]),
                       _TaskDistance(self.q, nd, lateral, wr,
                                     [k * nd + d for k, d in self.goal_tasks]))
        x = t[0] * self.nd + t[1]
        d_s, d_g = self._f
        return d_s(x) + d_g(x)


class _TieKey:
    """The queue's tie-break ``f`` of a task (:class:`_TieBreak`), computed only when two
    entries of equal rank and ``h`` are compared: the heap orders as with the float itself,
    but a search without such a tie never makes the task graph's distances."""

    __slots__ = ("f", "task")

    def __init__(self, f: _TieBreak, task: Task) -> None:
        self.f, self.task = f, task

    def value(self) -> float:
        return self.f(self.task)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _TieKey) and self.value() == other.value()

    def __lt__(self, other: _TieKey) -> bool:
        return self.value() < other.value()

    __hash__ = None  # type: ignore[assignment]


class _Search:
    """The state of one lazy search: the cells and edges built so far, their components, and
    the queue of tasks to build next (the module docstring's "Search").

    ``step`` builds one task and updates everything; ``joined`` and ``closed`` say when to
    stop; ``ring`` builds the unbuilt neighbours of given tasks (no queue update)."""

    def __init__(self, scenario: Scenario, inputs: BuildInputs, start_tasks: list[Task],
                 goal_tasks: list[Task], holds: list[list[bool]] | None = None) -> None:
        self.inputs, self.tol = inputs, inputs.tol
        self.q, self.nd = len(inputs.slices), len(inputs.districts)
        self.start_tasks, self.goal_tasks = start_tasks, goal_tasks
        self.static = _static(inputs)
        self.adj = self.static.adj
        self.part = _Partial(inputs.slices, inputs.tol)
        self.uf = _UnionFind()
        self.built: dict[Task, list[int]] = {}  # in build order
        # every built task's edges (u, v, region) (cells in build order), in build order
        self.found: list[EdgeBatch] = []  # every built task's edges, in build order
        self.z_start, self.z_goal = scenario.start.as_array(), scenario.goal.as_array()
        self.z4_start, self.z4_goal = self.z_start[[0, 1, 3, 4]], self.z_goal[[0, 1, 3, 4]]
        # per slice: it holds the start's (goal's) θ (given: :func:`_end_tasks_in`'s)
        self.holds = holds if holds is not None else _in_slices(
            inputs, np.stack([self.z_start, self.z_goal])).tolist()
        self.start_cells: list[int] = []
        self.goal_cells: list[int] = []
        # per cell: its task; per task: its _MeanBounds (update reads them for both sides)
        self.cell_task: list[Task] = []
        self.means: dict[Task, _MeanBounds] = {}
        # (rank, h, f, k, di): the start and goal tasks first (rank 0), then by h, how close
        # the nearest cell of the start's (goal's) component in a built neighbour comes to
        # the goal (start), then by f, then (k, di)
        self.heap: list[tuple[int, float, float | _TieKey, int, int]] = []
        self.queued: dict[Task, float] = {}
        for t in dict.fromkeys(start_tasks + goal_tasks):
            heapq.heappush(self.heap, (0, 0.0, 0.0, *t))
            self.queued[t] = -np.inf
        sl0 = inputs.slices[0]
        self.turn = inputs.reach * (sl0.hi - sl0.lo)  # m per slice step
        # the goal's (start's) task slices, each once (update's turns, per slice on first use)
        self.ks_goal = sorted({k for k, _ in goal_tasks})
        self.ks_start = sorted({k for k, _ in start_tasks})
        self.steps: dict[int, tuple[int, int]] = {}  # slice -> (to the goal's, the start's)
        # per built task: the least distance (m) from a cell of the start's component to the
        # goal (hs) and from a cell of the goal's component to the start (hg); only decrease
        self.hs: dict[Task, float] = {}
        self.hg: dict[Task, float] = {}
        # unbuilt tasks next to a task holding a cell of the start's / goal's component: a
        # side with none left (and its own tasks built) is closed
        self.frontier: tuple[set[Task], set[Task]] = (set(), set())
        self.tie = _TieBreak(inputs, self.static, start_tasks, goal_tasks)
        self.decompose_seconds = self.edges_seconds = 0.0  # s, summed over the built tasks

    def f_of(self, t: Task) -> float:
        """d(start tasks, t) + d(t, goal tasks) on the task graph (made on first use: a search
        that ends with the start and goal tasks never needs it)."""
        return self.tie(t)

    def neighbours(self, t: Task) -> list[Task]:
        tk, td = t
        q = self.q
        return [(tk, dj) for dj in self.adj[td]] + [((tk + 1) % q, td), ((tk - 1) % q, td)]

    def build(self, t: Task) -> list[int]:
        """Build task t: its cells, which of them hold the start or the goal, and their edges
        to every built cell (joined in the union-find)."""
        k, di = t
        t0 = time.perf_counter()
        new = _build_task(self.part, self.inputs, k, di)
        self.decompose_seconds += time.perf_counter() - t0
        pieces = self.part.pieces[t]
        # each cell's (x, y) vertex mean, made once (update reads it for both sides)
        self.means[t] = _MeanBounds(self.part, pieces, new)
        self.cell_task += [t] * len(new)
        self.uf.add(len(new))
        self.built[t] = new
        self.frontier[0].discard(t)
        self.frontier[1].discard(t)
        sides = [(z, cells, bit) for z, cells, bit, holds in (
            (self.z4_start, self.start_cells, 1, self.holds[0]),
            (self.z4_goal, self.goal_cells, 2, self.holds[1])) if holds[k]]
        if sides:
            held = _holding(pieces, new[0] if new else 0, [z for z, _, _ in sides], self.tol)
            for (_, cells, bit), ids in zip(sides, held, strict=True):
                for i in ids:
                    cells.append(i)
                    self.uf.mark(i, bit)
        t0 = time.perf_counter()
        found = _new_edges(self.part, self.built, self.cell_task, self.adj, self.q, k, di,
                           new)
        self.edges_seconds += time.perf_counter() - t0
        self.found += found
        for f in found:
            self.uf.union_all(f.u.tolist(), f.v.tolist())
        return new

    def joined(self) -> bool:
        """A start cell's component holds a goal cell."""
        uf = self.uf
        return any(uf.side[uf.find(c)] & 2 for c in self.start_cells)

    def end_missing(self) -> bool:
        """All the start's (goal's) tasks are built and none of their cells holds it."""
        return any(not cells and all(t in self.built for t in tasks)
                   for cells, tasks in ((self.start_cells, self.start_tasks),
                                        (self.goal_cells, self.goal_tasks)))

    def update(self) -> None:
        """The tasks holding cells that just joined a side: their distances, the frontier,
        and their unbuilt neighbours' places in the queue."""
        js, jg = self.uf.take_joined()
        changed: set[Task] = set()
        for cells, dist, target, side in ((js, self.hs, self.z_goal, 0),
                                          (jg, self.hg, self.z_start, 1)):
            by_task: dict[Task, list[int]] = {}
            for i in cells:
                by_task.setdefault(self.cell_task[i], []).append(i)
            for t, ids in by_task.items():
                if t not in dist:
                    self.frontier[side].update(nb for nb in self.neighbours(t)
                                               if nb not in self.built)
                # the least over the cells, as a loop of one distance per cell keeps it
                d = self.means[t].least_distance(ids, target)
                if d < dist.get(t, np.inf):
                    dist[t] = d
                    changed.add(t)
        turn, steps, q = self.turn, self.steps, self.q
        built, queued, heap, tie = self.built, self.queued, self.heap, self.tie
        inf = math.inf
        for t in sorted(changed):
            hs, hg = self.hs.get(t, inf), self.hg.get(t, inf)
            for nb in self.neighbours(t):
                # the turn still to make counts from the candidate's slice (a neighbour one
                # slice off waits behind those of t's slice that come as close)
                k = nb[0]
                st = steps.get(k)
                if st is None:
                    st = steps[k] = (_slice_steps(k, self.ks_goal, q),
                                     _slice_steps(k, self.ks_start, q))
                h = min(hs + turn * st[0], hg + turn * st[1])
                if nb not in built and h < queued.get(nb, inf):
                    queued[nb] = h
                    heapq.heappush(heap, (1, h, _TieKey(tie, nb), *nb))

    def closed(self) -> bool:
        """One side's component has no unbuilt neighbouring task left (nor unbuilt own
        tasks): it is closed in the full graph too."""
        open_s = bool(self.frontier[0]) or any(t not in self.built for t in self.start_tasks)
        open_g = bool(self.frontier[1]) or any(t not in self.built for t in self.goal_tasks)
        return not (open_s and open_g)

    def run(self) -> bool:
        """Build tasks until a start cell and a goal cell are joined (True) or the search
        closes (False)."""
        while self.heap:
            _, _, _, k, di = heapq.heappop(self.heap)
            if (k, di) in self.built:
                continue
            self.build((k, di))
            if self.joined():
                return True
            if self.end_missing():
                return False
            self.update()
            if self.closed():
                return False
        return False

    def ring(self, tasks: list[Task]) -> int:
        """Build the unbuilt neighbours of ``tasks`` (in (slice, district) order); how many."""
        todo = sorted({nb for t in tasks for nb in self.neighbours(t) if nb not in self.built})
        for t in todo:
            self.build(t)
        return len(todo)


def lazy_graph(scenario: Scenario, *, tol: Tolerance | None = None,
               inputs: BuildInputs | None = None, ring: int = 0,
               ) -> tuple[CellGraph | None, LazyStats]:
    """Build only the tasks a first route from the scenario's start to its goal needs.

    Parameters
    ----------
    scenario : Scenario
    tol : Tolerance, optional
        Defaults to ``scenario.tol``.
    inputs : BuildInputs, optional
        :func:`corral.cspace.build.build_inputs` of the scenario, when already made.
    ring : int
        After the first route is found: ``ring`` times, build the unbuilt tasks next to the
        tasks the cheapest route over the built cells crosses (Dijkstra with
        ``scenario.costs``), so that the route can improve where it is too costly; 0 (the
        default) stops at the first route. The route over the larger graph costs at most the
        first one (it is still there).

    Returns
    -------
    graph : CellGraph or None
        The full cell graph restricted to the built tasks (cells numbered in (slice,
        district, piece) order, as a full build numbers them; ``graph.cspace.complete`` is
        False), in which a start cell and a goal cell are joined, or the whole graph when the
        search had to build every task (``complete`` True, joined or not); ``None`` when the
        search closed without joining them before that (no route exists), when the start or
        the goal lies in no cell, or with fewer than 3 slices (the neighbouring slices of a
        task are then not two distinct ones; build everything).
    stats : LazyStats
    """
    t0 = time.perf_counter()
    inputs = inputs if inputs is not None else build_inputs(scenario, tol=tol)
    t_inputs = time.perf_counter() - t0
    q, nd = len(inputs.slices), len(inputs.districts)
    (start_tasks, goal_tasks), holds = _end_tasks_in(inputs, [scenario.start, scenario.goal])
    if q < 3 or not start_tasks or not goal_tasks:
        return None, LazyStats(q * nd, (), time.perf_counter() - t0, False, t_inputs)
    search = _Search(scenario, inputs, start_tasks, goal_tasks, holds)
    joined = search.run()
    complete = len(search.built) == q * nd
    graph = None
    if joined or complete:
        graph = _assemble(scenario, inputs, search, complete, time.perf_counter() - t0)
    for _ in range(ring if joined else 0):
        assert graph is not None  # joined
        route = plan_route(graph, scenario.start, scenario.goal, scenario.costs).route
        cells = graph.cspace.cells
        if not search.ring(sorted({(cells[i].slice, cells[i].district - 1) for i in route})):
            break
        complete = len(search.built) == q * nd
        graph = _assemble(scenario, inputs, search, complete, time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    stats = LazyStats(q * nd, tuple(search.built), seconds, joined, t_inputs,
                      search.decompose_seconds, search.edges_seconds)
    log.info("lazy build: %d of %d tasks, %d cells, %s in %.3f s", len(search.built), q * nd,
             len(search.part.cells), "joined" if joined else "not joined", seconds)
    return graph, stats


def cell_correspondence(partial: CSpace, full: CSpace) -> dict[int, int]:
    """For each cell of a lazy C-space, the index of the same cell in a full build of the
    same scenario: the one of the same slice and district with the same rank inside them
    (both number a task's cells in piece order). For re-checking a lazy result."""
    def keyed(cs: CSpace) -> dict[tuple[int, int, int], int]:
        seen: dict[tuple[int, int], int] = {}
        out = {}
        for c in cs.cells:
            t = (c.slice, c.district)
            out[(*t, seen.get(t, 0))] = c.index
            seen[t] = seen.get(t, 0) + 1
        return out

    fk = keyed(full)
    return {i: fk[key] for key, i in keyed(partial).items()}


def _slice_steps(k: int, targets: list[int], q: int) -> int:
    """Fewest slice steps from slice k to any of ``targets`` (θ wraps)."""
    return min(min((k - t) % q, (t - k) % q) for t in targets)


def _build_task(part: _Partial, inputs: BuildInputs, k: int, di: int) -> list[int]:
    """Decompose task (k, di); its cells are appended to ``part`` (ids returned)."""
    pieces = task_pieces(inputs, k, di)
    start = len(part.cells)
    part.cells += cells_of_pieces(pieces, start, k, di + 1)
    part.pieces[(k, di)] = pieces  # _assemble makes the final cells from their flat arrays
    return list(range(start, len(part.cells)))


def _new_edges(part: _Partial, built: dict[Task, list[int]], cell_task: list[Task],
               adj: list[list[int]], q: int, k: int, di: int, new: list[int]
               ) -> list[EdgeBatch]:
    """Edges between the new cells of task (k, di) and every built cell (and among
    themselves), as the full graph has them (cells numbered in build order): one
    :class:`~corral.planning.graph.EdgeBatch` per compiled call (lateral, then rotational
    up and down)."""
    if not new:
        return []
    out = []
    ids = list(new)
    for dj in adj[di]:
        ids += built.get((k, dj), [])
    ids.sort()
    # pairs oriented as the full build orients them (by (district, piece), the full build's
    # numbering; a task's cells are numbered in piece order here too): the same regions.
    # district * n + id orders as (district, id) does (ids < n)
    n = len(part.cells)
    rank = [cell_task[i][1] * n + i for i in ids]
    out.append(lateral_batch(part, k, ids, only_with=set(new), rank=rank))
    up, down = (k + 1) % q, (k - 1) % q
    if built.get((up, di)):
        out.append(rotational_batch(part, k, new, built[(up, di)]))
    if built.get((down, di)):
        out.append(rotational_batch(part, down, built[(down, di)], new))
    return out


def _assemble(scenario: Scenario, inputs: BuildInputs, search: _Search, complete: bool,
              seconds: float) -> CellGraph:
    """Renumber the built cells in (slice, district, piece) order and make the graph."""
    part, built = search.part, search.built
    tasks = sorted(built)
    remap = np.empty(len(part.cells), np.intp)
    remap[[i for t in tasks for i in built[t]]] = np.arange(len(part.cells))
    cs = cspace_from_tasks(
        # a task's cells are its pieces in order (_build_task): the search's cells are kept
        # (or renumbered) instead of being made again from its Pieces
        scenario, inputs, [(t, part.pieces[t]) for t in tasks],
        seconds=seconds, complete=complete, made=[[part.cells[i] for i in built[t]]
                                                  for t in tasks],
        stats={"executor": "lazy", "tasks_built": len(built),
               "tasks_total": len(inputs.slices) * len(inputs.districts)})
    return CellGraph(cspace=cs, edges=batch_table(search.found, remap), build_seconds=0.0)
