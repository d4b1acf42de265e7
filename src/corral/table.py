"""The runtime core (issue 13): one struct-of-arrays table of cells, one point location, one
field law.

Everything that stores, locates or steers cells reads the same arrays:

- :class:`CellTable` — what the C-space produces: the slices ``[slice_lo, slice_hi]`` (rad),
  every cell's 4-D rows ``cell_A[r] · (x, y, w, h) <= cell_b[r]`` (m) for ``r`` in
  ``cell_row_start[i]:cell_row_start[i+1]`` (:func:`pack`), its slice, an outer box, its
  cost-to-go and the membership tolerances. :attr:`corral.cspace.CSpace.table` is one with
  every cost 0.
- :class:`PlanTable` — the table extended by the plan and the feedback fields: successors,
  exit facets and regions, field parameters (METHOD.md 6). :class:`corral.policy.Policy` *is*
  a PlanTable plus its file header, and a policy file is this table on disk (docs/policy.md).

On these tables:

- :func:`locate` — THE point location. A state ``(x, y, θ, w, h)`` is in cell i when θ lies in
  the cell's closed slice within ``tol_angle`` (:func:`slices_holding`) and
  ``A·(x, y, w, h) <= b + tol_feas`` on every row of the cell (:func:`outside`, the one
  containment test, evaluated as ``((a₀x + a₁y) + a₂w) + a₃h`` in that order so that every
  path gives the same bits). Only cells of finite cost-to-go are located. **Tie-break**: among
  the cells holding a state, the least cost-to-go wins, then the least index (a C-space, all
  costs 0: the least index). A state with NaN or inf entries is in no cell; the answer is -1
  when no cell holds the state. :func:`containing` is the all-cells variant (a mask), and
  :func:`slice_membership` the per-slice one, both on the same test.
- :func:`field` — THE field law ``u = λ k V(z)``, ``V = (e − z) + ε σ(|t|/ρ) a`` (exit cells) or
  ``V = e − z`` (goal cells), at scaled local points z (m, see below), for rows of cells and
  points at once; a single state is a batch of one (plain floats in, plain floats out, with the
  same operations in the same order: the same bits, without NumPy's per-call cost).
  :func:`cell_field` and :func:`cell_velocity` read the parameters from a :class:`PlanTable`.

Entry points for a runtime (e.g. a robot group's controller reading a loaded
:class:`~corral.policy.Policy`)::

    table.locate(tab, states)             # (n,) winning cells, -1 outside
    table.locate_one(tab, [x, y, th, w, h])  # one state, plain floats: the same answer
    table.containing(tab, states)         # (n, num_cells) every cell holding each state
    table.cell_velocity(tab, cells, states)  # (ẋ, ẏ, θ̇, ẇ, ḣ) of given cells' fields
    table.cell_field(tab, cells, Z, gain=, speed=, limit=)  # scaled local, m/s

The tolerances are the table's (a policy's ``tol_feas``/``tol_angle``, a C-space's ``tol``):
its outer boxes are built for its ``tol_feas``, so a table at other tolerances is a new one
(:func:`cell_table`), not a copy with another ``tol_feas``.

Coordinates: a state is ``(x, y, θ, w, h)`` (m, rad, m, m); the fields live in each cell's
*scaled local* coordinates ``z = (x, y, ℓ_θ θ_loc, w, h)`` (all m), ``θ_loc`` θ wrapped into
``[mid − π, mid + π)`` (``mid`` the slice's middle angle, :func:`corral.geometry.angles.wrap_near`)
and ℓ_θ = ``theta_scale`` (m/rad).

This module needs NumPy, the standard library, corral's leaves and
:mod:`corral.geometry.angles` only (a robot runs it); it sits above :mod:`corral.geometry` and
below :mod:`corral.cspace` (README, "Layers").
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, cast, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ControlError
from .geometry.angles import TWO_PI, offset_from, wrap_near

__all__ = ["CellTable", "PlanTable", "pack", "split", "ranges", "outer_box", "outer_boxes",
           "cell_table", "locate", "locate_one", "containing", "containing_cells",
           "containing_rows", "slice_table", "clear_slice_tables",
           "slice_membership",
           "slices_holding", "outside", "field", "sigma", "speed_limited", "cell_field",
           "cell_velocity", "velocity_one", "to_local", "as_states", "KIND_NONE", "KIND_EXIT",
           "KIND_GOAL",
           "THETA"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
THETA = 2  # index of θ in a state and of ℓ_θ θ_loc in z
KIND_NONE, KIND_EXIT, KIND_GOAL = 0, 1, 2  # field_kind: no field, exit field, goal field
_CHUNK = 1 << 18  # rows x states per block of the batch point location (cache-sized)
_GRID_MIN_ROWS = 600  # slices with more rows than this use the (x, y) grid prefilter
_GRID_CHUNK = 1 << 14  # states per block of the grid point location
_HUGE = 1e300  # the outer box of a cell without a usable interior point (never expected)
_TINY = 1e-300  # floor of a grid cell's side (m): a guard against dividing by zero, not a tol
#: Slices are "uniform" (the fast slice lookup applies) when their widths and positions agree
#: with ``lo_0 + kΔ`` to this many radians (numerical: the angles are O(2π)), Δ is at least
#: UNIFORM_MIN_WIDTH rad and the table's angle tolerance is at most UNIFORM_MAX_TOL rad.
UNIFORM_SLICE_RAD = 1e-9
UNIFORM_MIN_WIDTH = 1e-3
UNIFORM_MAX_TOL = 1e-6


# -------------------------------------------------------------------- packing
def pack(parts: Sequence[Any], width: int = 0, dtype: Any = np.float64
         ) -> tuple[NDArray, IntArray]:
    """Ragged rows as one flat array plus offsets: part t is ``flat[off[t]:off[t+1]]``.

    Parameters
    ----------
    parts : sequence of array_like
        2-D arrays of ``width`` columns (or 1-D when ``width == 0``).
    width : int
        Columns of every part (0: the parts are 1-D).
    dtype
        Of the flat array (float64 by default).

    Returns
    -------
    flat : ndarray
        ``(sum of lengths, width)`` (or 1-D), the parts concatenated (values copied, not
        recomputed).
    off : (len(parts) + 1,) int64 ndarray
        ``off[0] = 0``, ``off[-1] = len(flat)``.
    """
    off = np.zeros(len(parts) + 1, np.int64)
    off[1:] = np.cumsum([len(p) for p in parts])
    if not len(parts):
        return (np.zeros((0, width), dtype) if width else np.zeros(0, dtype)), off
    return np.concatenate([np.asarray(p, dtype) for p in parts]), off


def split(flat: NDArray, off: ArrayLike) -> list[NDArray]:
    """The parts of :func:`pack`: views ``flat[off[t]:off[t+1]]``.

    Raises
    ------
    ValueError
        When ``off`` is not a partition of ``flat`` (starts at 0, ends at ``len(flat)``,
        never decreases).
    """
    o = np.asarray(off, np.int64)
    if o.ndim != 1 or len(o) == 0 or o[0] != 0 or o[-1] != len(flat) or np.any(np.diff(o) < 0):
        raise ValueError("bad offsets")
    b = o.tolist()
    return [flat[b[i]:b[i + 1]] for i in range(len(b) - 1)]


def ranges(starts: ArrayLike, lengths: ArrayLike) -> NDArray[np.intp]:
    """``concatenate([arange(s, s + n) for s, n in zip(starts, lengths)])`` without a loop:
    e.g. the rows of cells ``ids`` of a table are ``ranges(cell_row_start[ids], lens)``."""
    st = np.asarray(starts, np.intp)
    ln = np.asarray(lengths, np.intp)
    first = np.cumsum(ln) - ln
    return np.repeat(st - first, ln) + np.arange(int(ln.sum()), dtype=np.intp)


def _ro(x: ArrayLike, dtype: Any) -> NDArray:
    """A read-only C-contiguous array of ``dtype`` (native order); no copy when it already is
    one (``corral.geometry.hpoly.readonly`` imports SciPy; this module is NumPy-only)."""
    a = np.asarray(x)
    dt = np.dtype(dtype).newbyteorder("=")
    if not (a.dtype == dt and a.flags.c_contiguous and not a.flags.writeable):
        a = np.array(a, dtype=dt, copy=True, order="C")
        a.setflags(write=False)
    return a


def outer_box(A: ArrayLike, b: ArrayLike, vertices: ArrayLike, center: ArrayLike,
              feas: float) -> FloatArray:
    """(2, 4): a box holding ``{z : A z <= b + feas}`` (the cell as membership tests see it).

    With ``r = min_j (b_j − a_j·c) / |a_j|`` > 0 for the interior point c and
    ``t = feas / (r · min_j |a_j|)``, every z with ``A z <= b + feas`` satisfies
    ``c + (z − c) / (1 + t) ∈ P`` (row j: ``(t a_j·c + a_j·z) / (1 + t) <= b_j``), so
    ``z ∈ c + (1 + t)(P − c)``: the vertices' box scaled by ``1 + t`` about c holds it. A
    further margin ``feas`` covers the rounding of the vertices. If c is not interior
    (``r <= 0``, not expected: cells have a Chebyshev radius >= ``tol.min_radius``), the box
    is ``±_HUGE`` in every coordinate: the cell is then tested for every state.
    """
    A = np.asarray(A, float)
    b = np.asarray(b, float)
    c = np.asarray(center, float)
    V = np.asarray(vertices, float)
    na = np.linalg.norm(A, axis=1)
    r = float(np.min((b - A @ c) / na))
    if not r > 0:
        return np.vstack([np.full(4, -_HUGE), np.full(4, _HUGE)])
    t = feas / (r * float(np.min(na)))
    lo = c + (1.0 + t) * (V.min(axis=0) - c) - feas
    hi = c + (1.0 + t) * (V.max(axis=0) - c) + feas
    return np.vstack([lo, hi])


def outer_boxes(A: FloatArray, b: FloatArray, row_start: ArrayLike, vertices: FloatArray,
                vert_start: ArrayLike, centers: FloatArray, feas: float) -> FloatArray:
    """(n, 2, 4): :func:`outer_box` of n cells at once, from packed rows ``A`` (R, 4), ``b``
    (R,) with offsets ``row_start`` (n + 1,), packed vertices (V, 4) with offsets
    ``vert_start`` and interior points ``centers`` (n, 4) (m). The same formula, vectorised
    (sums may round in another order: equal to :func:`outer_box` within a few ulps, and as
    sound). Every cell needs at least one row and one vertex."""
    rs = np.asarray(row_start, np.intp)
    vs = np.asarray(vert_start, np.intp)
    n = len(centers)
    box = np.empty((n, 2, 4))
    if n == 0:
        return box
    own = np.repeat(np.arange(n), np.diff(rs))
    na = np.linalg.norm(A, axis=1)
    r = np.minimum.reduceat((b - np.einsum("ij,ij->i", A, centers[own])) / na, rs[:-1])
    t = feas / (np.where(r > 0, r, 1.0) * np.minimum.reduceat(na, rs[:-1]))
    c = centers
    box[:, 0] = c + (1.0 + t)[:, None] * (np.minimum.reduceat(vertices, vs[:-1], axis=0) - c)
    box[:, 1] = c + (1.0 + t)[:, None] * (np.maximum.reduceat(vertices, vs[:-1], axis=0) - c)
    box[:, 0] -= feas
    box[:, 1] += feas
    bad = ~(r > 0)
    box[bad, 0], box[bad, 1] = -_HUGE, _HUGE
    return box


# -------------------------------------------------------------------- the containment test
def outside(Z4: FloatArray, AT: FloatArray, bf: FloatArray) -> NDArray[np.bool_]:
    """``(n, R)``: row r is violated by point i, ``a_r·z_i > bf_r`` (the one containment test).

    ``Z4`` (n, 4) points ``(x, y, w, h)`` (m), ``AT`` (4, R) rows transposed, ``bf`` (R,) the
    offsets plus ``tol_feas``. The products are summed as ``((a₀x + a₁y) + a₂w) + a₃h``, the
    order the one-state path and the grid use, so every path gives the same bits: NumPy's
    ``einsum`` for this contraction accumulates over j in order with separate multiplies and
    adds (no fused multiply-add), i.e. exactly that sum, ~5× faster than four broadcast
    products (tests/test_table.py checks the equality on the running build).
    """
    # einsum, not @: BLAS threads for this thin product (k = 4) only contend with other work
    # on a loaded machine, and BLAS may fuse or reorder the sum
    return np.einsum("ij,jk->ik", Z4, AT) > bf


def _ordered(Z4: FloatArray, AT: FloatArray) -> FloatArray:
    """The sums of :func:`outside`, written out (the definition; for the tests)."""
    P = Z4[:, 0:1] * AT[0]
    P += Z4[:, 1:2] * AT[1]
    P += Z4[:, 2:3] * AT[2]
    P += Z4[:, 3:4] * AT[3]
    return P


def _outside_pairs(Zp: FloatArray, AT: FloatArray, bf: FloatArray) -> NDArray[np.bool_]:
    """:func:`outside` for pairs: point ``Zp[p]`` (p, 4) against its own cell's padded rows
    ``AT[p]`` (p, 4, r) (transposed), ``bf[p]`` (p, r); the same sum in the same order (this
    contraction, over the middle axis, accumulates in order like :func:`outside`'s: tested)."""
    return np.einsum("pk,pkr->pr", Zp, AT) > bf


# -------------------------------------------------------------------- the tables
@dataclass(frozen=True, eq=False)
class _SliceRows:
    """One slice's locatable cells, in rank order (ascending (cost-to-go, index)): rows
    transposed ``AT`` (4, R_k) (m), ``bf = b + tol_feas``, segment starts, cell ids, costs."""

    AT: FloatArray
    bf: FloatArray
    starts: NDArray[np.intp]
    ids: NDArray[np.intp]
    cost: FloatArray


@dataclass(frozen=True, eq=False)
class CellTable:
    """The cells of a C-space as plain read-only arrays (struct of arrays).

    n cells, q slices, R rows in all.

    Attributes
    ----------
    slice_lo, slice_hi : (q,) float64 ndarray
        Slice k is the closed interval ``[slice_lo[k], slice_hi[k]]`` of θ (rad, mod 2π).
    cell_slice : (n,) int64 ndarray
        Slice of every cell.
    cell_row_start : (n + 1,) int64 ndarray
        Cell i's rows are ``cell_A[cell_row_start[i]:cell_row_start[i+1]]`` (:func:`pack`).
    cell_A : (R, 4) float64 ndarray
        Rows over ``(x, y, w, h)`` (unit normals, dimensionless).
    cell_b : (R,) float64 ndarray
        Offsets, m: the cell is ``{A z <= b}`` (× its slice).
    cell_box : (n, 2, 4) float64 ndarray
        Lower and upper corners of a box holding ``{A z <= b + tol_feas}``
        (:func:`outer_box`), m; a prefilter only, it never changes an answer.
    cost_to_go : (n,) float64 ndarray
        The tie-break (least wins); +inf: the cell is never located (outside the goal's
        component). A C-space's table has every cost 0.
    tol_feas : float
        Membership slack of the rows, m.
    tol_angle : float
        Membership slack of the slices, rad.
    """

    slice_lo: FloatArray
    slice_hi: FloatArray
    cell_slice: IntArray
    cell_row_start: IntArray
    cell_A: FloatArray
    cell_b: FloatArray
    cell_box: FloatArray
    cost_to_go: FloatArray
    tol_feas: float
    tol_angle: float

    _TABLE_ARRAYS = (("slice_lo", np.float64), ("slice_hi", np.float64),
                     ("cell_slice", np.int64), ("cell_row_start", np.int64),
                     ("cell_A", np.float64), ("cell_b", np.float64),
                     ("cell_box", np.float64), ("cost_to_go", np.float64))

    def __post_init__(self) -> None:
        self._freeze(self._TABLE_ARRAYS)
        n = len(self.cell_slice)
        if (self.cell_row_start.shape != (n + 1,) or self.cell_A.shape != (len(self.cell_b), 4)
                or self.cell_box.shape != (n, 2, 4) or self.cost_to_go.shape != (n,)
                or self.slice_hi.shape != self.slice_lo.shape):
            raise ValueError("cell table arrays of inconsistent shapes")

    def _freeze(self, names: Sequence[tuple[str, Any]]) -> None:
        """Make the named arrays read-only of their dtypes (copied only when they are not)."""
        for name, dtype in names:
            object.__setattr__(self, name, _ro(getattr(self, name), dtype))

    # ---------------------------------------------------------------- sizes
    @property
    def num_cells(self) -> int:
        return len(self.cell_slice)

    @property
    def num_slices(self) -> int:
        return len(self.slice_lo)

    def cell_rows(self, cell: int) -> tuple[FloatArray, FloatArray]:
        """``(A, b)``: the 4-D rows of ``cell`` over ``(x, y, w, h)`` (m)."""
        r0, r1 = self.cell_row_start[cell], self.cell_row_start[cell + 1]
        return self.cell_A[r0:r1], self.cell_b[r0:r1]

    # ---------------------------------------------------------------- derived (cached)
    @cached_property
    def _widths(self) -> FloatArray:
        return self.slice_hi - self.slice_lo

    @cached_property
    def _mid(self) -> FloatArray:
        """Middle angle of every cell's slice (rad)."""
        return _ro(0.5 * (self.slice_lo + self.slice_hi), np.float64)[self.cell_slice]

    @cached_property
    def _slice_rows(self) -> tuple[_SliceRows | None, ...]:
        """Per slice, its cells of finite cost in rank order ((cost-to-go, index)): so the
        first cell holding a state is the one that wins; ``None`` when there is none."""
        out: list[_SliceRows | None] = []
        finite = np.isfinite(self.cost_to_go)
        for k in range(self.num_slices):
            ids = np.flatnonzero((self.cell_slice == k) & finite)
            if len(ids) == 0:
                out.append(None)
                continue
            ids = ids[np.lexsort((ids, self.cost_to_go[ids]))]
            r0, r1 = self.cell_row_start[ids], self.cell_row_start[ids + 1]
            lens = r1 - r0
            rows = ranges(r0, lens)
            starts = (np.cumsum(lens) - lens).astype(np.intp)
            AT = np.ascontiguousarray(self.cell_A[rows].T)
            out.append(_SliceRows(AT, self.cell_b[rows] + self.tol_feas, starts,
                                  ids.astype(np.intp), self.cost_to_go[ids].copy()))
        return tuple(out)

    @cached_property
    def _grids(self) -> tuple[_Grid | None, ...]:
        """Per slice with more than ``_GRID_MIN_ROWS`` rows: the (x, y) grid prefilter
        (``None``: the slice's rows are few, test them all)."""
        return tuple(None if t is None or len(t.bf) <= _GRID_MIN_ROWS
                     else _Grid.build(self, t.ids) for t in self._slice_rows)

    @cached_property
    def _float_grids(self) -> tuple[_FloatGrid | None, ...]:
        """Per slice: the one-state point location's plain-float grid (every slice)."""
        return tuple(None if t is None
                     else _FloatGrid(g if g is not None else _Grid.build(self, t.ids), t)
                     for t, g in zip(self._slice_rows, self._grids, strict=True))

    @cached_property
    def _uniform_slices(self) -> tuple[float, float] | None:
        """``(lo_0, Δ)`` when slice k is ``[lo_0 + kΔ, lo_0 + (k+1)Δ]`` and the q slices
        cover 2π (as ``corral.cspace.make_slices`` makes them), else ``None``. Then only the
        slices k₀ − 1, k₀, k₀ + 1 around ``k₀ = ⌊(θ − lo_0) mod 2π / Δ⌋`` can hold θ."""
        q = self.num_slices
        d = float(self._widths[0]) if q else 0.0
        k = np.arange(q)
        eps = UNIFORM_SLICE_RAD
        if (q == 0 or d < UNIFORM_MIN_WIDTH or abs(q * d - TWO_PI) > eps
                or np.max(np.abs(self.slice_lo - (self.slice_lo[0] + k * d))) > eps
                or np.max(np.abs(self._widths - d)) > eps or self.tol_angle > UNIFORM_MAX_TOL):
            return None
        return float(self.slice_lo[0]), d

    @cached_property
    def _slice_lists(self) -> tuple[list[float], list[float]]:
        """Slice bounds and widths as plain floats (one-state queries)."""
        return self.slice_lo.tolist(), self._widths.tolist()


@dataclass(frozen=True, eq=False)
class PlanTable(CellTable):
    """A :class:`CellTable` extended by the plan and the feedback fields (METHOD.md 6).

    Per cell i with ``field_kind[i] != KIND_NONE`` (exactly the cells of finite cost): the
    field ``V = (e − z) + ε σ(|t|/ρ) a`` (``KIND_EXIT``; ``e = exit_center[i]``,
    ``a = exit_normal[i]``, ``ρ = rho[i]``, ``ε = eps[i]``) or ``V = e − z`` (``KIND_GOAL``,
    ``e`` the goal), in scaled local coordinates (m), applied as ``u = λ gain V`` with the
    speed limit λ of :func:`speed_limited`. Field meanings, units and frames: docs/policy.md.

    Attributes
    ----------
    goal : (5,) float64 ndarray
        ``(x, y, θ, w, h)``.
    theta_scale : float
        ℓ_θ, m/rad.
    gain : float
        1/s. ``speed``: m/s (scaled); ``limit``: ``"norm"`` or ``"axis"``.
    successor, successor_edge : (n,) int64 ndarray
        Next cell and the graph edge to it (-1: goal cell or no field).
    field_kind, exit_kind, exit_row : (n,) int64 ndarray
        ``KIND_*``; the exit's edge kind (1 lateral, 2 rotational); the exit facet's row among
        the cell's 5-D rows (-1 without an exit).
    exit_normal, exit_center : (n, 5) float64 ndarray
        ``a`` (unit) and ``e`` (m, scaled local); ``exit_offset`` (n,): ``β`` with
        ``a·z = β`` the exit hyperplane (m); ``exit_radius`` (n,): r_E (m).
    rho, eps : (n,) float64 ndarray
        ρ and ε, m.
    exit_region_row_start, exit_region_A, exit_region_b
        The exit regions' 5-D rows (scaled local, m), packed as the cells' rows.
    """

    goal: FloatArray
    theta_scale: float
    gain: float
    speed: float
    limit: str
    successor: IntArray
    successor_edge: IntArray
    field_kind: IntArray
    exit_kind: IntArray
    exit_row: IntArray
    exit_normal: FloatArray
    exit_offset: FloatArray
    exit_center: FloatArray
    exit_radius: FloatArray
    rho: FloatArray
    eps: FloatArray
    exit_region_row_start: IntArray
    exit_region_A: FloatArray
    exit_region_b: FloatArray

    _PLAN_ARRAYS = (("goal", np.float64), ("successor", np.int64),
                    ("successor_edge", np.int64), ("field_kind", np.int64),
                    ("exit_kind", np.int64), ("exit_row", np.int64),
                    ("exit_normal", np.float64), ("exit_offset", np.float64),
                    ("exit_center", np.float64), ("exit_radius", np.float64),
                    ("rho", np.float64), ("eps", np.float64),
                    ("exit_region_row_start", np.int64), ("exit_region_A", np.float64),
                    ("exit_region_b", np.float64))

    def __post_init__(self) -> None:
        super().__post_init__()
        self._freeze(self._PLAN_ARRAYS)

    def exit_region_rows(self, cell: int) -> tuple[FloatArray, FloatArray]:
        """``(A, b)``: the exit region's rows (5-D, scaled local, m) inside the exit
        hyperplane ``exit_normal · z = exit_offset``; empty for goal cells."""
        r0, r1 = self.exit_region_row_start[cell], self.exit_region_row_start[cell + 1]
        return self.exit_region_A[r0:r1], self.exit_region_b[r0:r1]

    @cached_property
    def field_lists(self) -> list[tuple[int, float, tuple[float, ...], tuple[float, ...],
                                         float, float]]:
        """Per cell ``(kind, mid, e, a, ρ, ε)`` in plain floats (one-state queries)."""
        return [(int(k), float(m), tuple(e.tolist()), tuple(a.tolist()), float(r), float(p))
                for k, m, e, a, r, p in zip(self.field_kind, self._mid, self.exit_center,
                                            self.exit_normal, self.rho, self.eps, strict=True)]


def cell_table(cells: Sequence[Any], slice_lo: ArrayLike, slice_hi: ArrayLike, *,
               tol_feas: float, tol_angle: float, cost_to_go: ArrayLike | None = None
               ) -> CellTable:
    """The :class:`CellTable` of cells with ``A``, ``b``, ``vertices``, ``center`` and
    ``slice`` attributes (:class:`corral.cspace.Cell`); ``cost_to_go`` defaults to all 0 (the
    tie-break is then the least index). The boxes are :func:`outer_boxes` (vectorised)."""
    n = len(cells)
    A, start = pack([c.A for c in cells], 4)
    b, _ = pack([c.b for c in cells])
    V, vstart = pack([c.vertices for c in cells], 4)
    C = np.array([c.center for c in cells], float).reshape(n, 4)
    box = outer_boxes(A, b, start, V, vstart, C, tol_feas)
    cost = np.zeros(n) if cost_to_go is None else np.asarray(cost_to_go, float)
    return CellTable(slice_lo=np.asarray(slice_lo, float), slice_hi=np.asarray(slice_hi, float),
                     cell_slice=np.array([c.slice for c in cells], np.int64),
                     cell_row_start=start, cell_A=A, cell_b=b, cell_box=box, cost_to_go=cost,
                     tol_feas=float(tol_feas), tol_angle=float(tol_angle))


@dataclass(frozen=True, eq=False)
class _Grid:
    """A uniform (x, y) grid over one slice's cells: the cells whose outer box meets each grid
    cell, so a state is tested against a few cells only (exactly the same answer: a cell that
    holds a state has it in its box, and its box meets the state's grid cell).

    Cells are numbered by rank (their position in the slice's (cost-to-go, index) order), and
    every list is in rank order, so the first cell holding a state wins.
    """

    x0: float
    y0: float
    hx: float
    hy: float
    nx: int
    ny: int
    start: NDArray[np.intp]  # (nx·ny + 1,): candidates of grid cell g: cand[start[g]:start[g+1]]
    cand: NDArray[np.intp]
    box_lo: FloatArray  # (m, 4) per rank
    box_hi: FloatArray
    AT: FloatArray  # (m, 4, r_max) rows per rank (transposed), padded with 0 · z <= inf
    bf: FloatArray  # (m, r_max): b + tol_feas

    @classmethod
    def build(cls, tab: CellTable, ids: NDArray[np.intp]) -> _Grid:
        m = len(ids)
        box = tab.cell_box[ids]
        reg = np.all(np.abs(box) < _HUGE, axis=(1, 2))  # extents from the regular boxes
        ext = box[reg] if np.any(reg) else np.zeros((1, 2, 4))
        x0, y0 = float(ext[:, 0, 0].min()), float(ext[:, 0, 1].min())
        x1, y1 = float(ext[:, 1, 0].max()), float(ext[:, 1, 1].max())
        n_side = int(np.clip(np.ceil(np.sqrt(m)), 1, 256))
        nx = ny = n_side
        hx = max((x1 - x0) / nx, _TINY)
        hy = max((y1 - y0) / ny, _TINY)
        ix = cls._index(box[:, :, 0], x0, hx, nx)  # (m, 2): first and last column
        iy = cls._index(box[:, :, 1], y0, hy, ny)
        lists: list[list[int]] = [[] for _ in range(nx * ny)]
        for rank in range(m):  # ascending rank: every list comes out in rank order
            for gx in range(ix[rank, 0], ix[rank, 1] + 1):
                for gy in range(iy[rank, 0], iy[rank, 1] + 1):
                    lists[gx * ny + gy].append(rank)
        start = np.concatenate([[0], np.cumsum([len(li) for li in lists])]).astype(np.intp)
        cand = np.array([r for li in lists for r in li], np.intp)
        lens = tab.cell_row_start[ids + 1] - tab.cell_row_start[ids]
        rmax = int(lens.max())
        AT = np.zeros((m, 4, rmax))
        bf = np.full((m, rmax), np.inf)
        for rank, i in enumerate(ids):
            Ai, bi = tab.cell_rows(int(i))
            AT[rank, :, :len(bi)] = Ai.T
            bf[rank, :len(bi)] = bi + tab.tol_feas
        return cls(x0, y0, hx, hy, nx, ny, start, cand, np.ascontiguousarray(box[:, 0]),
                   np.ascontiguousarray(box[:, 1]), AT, bf)

    @staticmethod
    def _index(x: FloatArray, x0: float, h: float, n: int) -> NDArray[np.intp]:
        """Grid column of coordinates x (clipped: monotone in x, so an interval's columns
        run from its lower end's to its upper end's)."""
        return np.clip(np.floor((x - x0) / h), 0, n - 1).astype(np.intp)

    def pairs(self, Z4: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """All (state, rank) pairs with the state ``Z4[state]`` in the cell of that rank, by
        state then by rank."""
        g = (self._index(Z4[:, 0], self.x0, self.hx, self.nx) * self.ny
             + self._index(Z4[:, 1], self.y0, self.hy, self.ny))
        counts = self.start[g + 1] - self.start[g]
        ps = np.repeat(np.arange(len(Z4)), counts)
        pc = self.cand[ranges(self.start[g], counts)]
        Zp = Z4[ps]
        ok = np.all((Zp >= self.box_lo[pc]) & (Zp <= self.box_hi[pc]), axis=1)
        ps, pc, Zp = ps[ok], pc[ok], Zp[ok]
        inside = ~np.any(_outside_pairs(Zp, self.AT[pc], self.bf[pc]), axis=1)
        return ps[inside], pc[inside]


class _FloatGrid:
    """One slice's :class:`_Grid` in plain Python floats, for one state at a time: per grid
    cell the candidate ranks, per rank its outer box and its rows ``(a₀, a₁, a₂, a₃, b + tol)``.
    A state is tested against its grid cell's candidates in rank order; the first that holds
    it wins (as in the batch)."""

    def __init__(self, grid: _Grid, sr: _SliceRows):
        self.x0, self.y0, self.hx, self.hy = grid.x0, grid.y0, grid.hx, grid.hy
        self.nx, self.ny = grid.nx, grid.ny
        st = grid.start.tolist()
        cand = grid.cand.tolist()
        self.cand = [cand[st[g]:st[g + 1]] for g in range(len(st) - 1)]
        lens = np.diff(np.append(sr.starts, len(sr.bf))).tolist()
        self.cells = []
        for r, n in enumerate(lens):
            rows = [tuple(row) for row in np.column_stack([grid.AT[r, :, :n].T,
                                                           grid.bf[r, :n]]).tolist()]
            self.cells.append((tuple(grid.box_lo[r].tolist()), tuple(grid.box_hi[r].tolist()),
                               rows))
        self.ids: list[int] = sr.ids.tolist()
        self.cost: list[float] = sr.cost.tolist()

    def first(self, x: float, y: float, w: float, h: float) -> int:
        """Rank of the first cell holding ``(x, y, w, h)`` (m), or -1."""
        # the column of _Grid._index, clip(floor(q), 0, n - 1), without math.floor (which
        # raises on an overflowed q = inf)
        qx = (x - self.x0) / self.hx
        qy = (y - self.y0) / self.hy
        gx = 0 if qx < 0 else (self.nx - 1 if qx >= self.nx - 1 else int(qx))
        gy = 0 if qy < 0 else (self.ny - 1 if qy >= self.ny - 1 else int(qy))
        for r in self.cand[gx * self.ny + gy]:
            lo, hi, rows = self.cells[r]
            if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= w <= hi[2]
                    and lo[3] <= h <= hi[3]):
                continue
            for a0, a1, a2, a3, bf in rows:
                if a0 * x + a1 * y + a2 * w + a3 * h > bf:
                    break
            else:
                return r
        return -1


# -------------------------------------------------------------------- point location
def as_states(states: ArrayLike, *, one: bool = False) -> FloatArray:
    """Query states as float rows (n, 5) (a single (5,) state is a batch of one), or the one
    state (5,) with ``one``. A bad shape, a ragged list or a dtype that is not real numbers is
    a :class:`ControlError` naming what was given (NaN and inf are accepted: they are in no
    cell)."""
    try:
        a = np.asarray(states)
    except (ValueError, TypeError) as exc:  # ragged nested lists
        raise ControlError(f"states must be numbers of shape (5,) or (n, 5): {exc}") from None
    if a.dtype.kind not in "biuf":
        raise ControlError(f"states must be real numbers (x, y, theta, w, h); got dtype "
                           f"{a.dtype}")
    a = a.astype(np.float64, copy=False)
    if one:
        if a.shape != (5,):
            raise ControlError(f"a state is (x, y, theta, w, h); got shape {a.shape}")
        return a
    if a.ndim == 1 and a.size == 0:
        return np.zeros((0, 5))
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 5:
        raise ControlError(f"states are rows (x, y, theta, w, h) of shape (n, 5) or (5,); "
                           f"got shape {np.shape(states)}")
    return a


def slices_holding(tab: CellTable, theta: ArrayLike) -> NDArray[np.bool_]:
    """(n, q): θ (rad, (n,)) lies in the closed slice within ``tol_angle``:
    ``t = (θ − lo) mod 2π`` (:func:`corral.geometry.angles.offset_from`) with
    ``t <= hi − lo + tol_angle`` or ``t >= 2π − tol_angle`` (the formula of
    ``corral.cspace.slices.Slice.contains_angle``), evaluated on the candidate slices only
    when the slices are uniform."""
    th = np.asarray(theta, float)
    q = tab.num_slices
    u = tab._uniform_slices
    if u is None or q <= 3:
        t = offset_from(th[:, None], tab.slice_lo[None, :])
        return (t <= tab._widths + tab.tol_angle) | (t >= TWO_PI - tab.tol_angle)
    k0 = np.floor_divide(offset_from(th, u[0]), u[1]).astype(np.intp)
    K = (k0[:, None] + np.array([-1, 0, 1])) % q  # (n, 3) candidate slices
    t = offset_from(th[:, None], tab.slice_lo[K])
    hold = (t <= tab._widths[K] + tab.tol_angle) | (t >= TWO_PI - tab.tol_angle)
    M = np.zeros((len(th), q), bool)
    M[np.repeat(np.arange(len(th)), 3)[hold.ravel()], K[hold]] = True
    return M


def _slices_one(tab: CellTable, theta: float) -> list[int]:
    """:func:`slices_holding` for one θ in plain floats (the same formula, the same bits)."""
    lo, widths = tab._slice_lists
    q = len(lo)
    u = tab._uniform_slices
    if u is None or q <= 3:
        cand: Sequence[int] = range(q)
    else:
        k0 = int(offset_from(theta, u[0]) // u[1])
        cand = sorted({(k0 - 1) % q, k0 % q, (k0 + 1) % q})
    ta = tab.tol_angle
    out = []
    for k in cand:
        t = offset_from(theta, lo[k])
        if t <= widths[k] + ta or t >= TWO_PI - ta:
            out.append(k)
    return out


def locate_one(tab: CellTable, s: Sequence[float]) -> int:
    """:func:`locate` for one state ``(x, y, θ, w, h)`` in plain floats (the batch of one):
    the same containment test (each row's ``((a₀x + a₁y) + a₂w) + a₃h`` in Python floats,
    the same sum in the same order) and the same tie-break, on the few cells of the state's
    (x, y) grid cell (:class:`_FloatGrid`) instead of NumPy calls; -1 when no cell holds it."""
    if not all(map(math.isfinite, s)):
        return -1  # NaN compares False: it would pass every row
    x, y, th, w, h = s
    grids = tab._float_grids
    best, best_cost = -1, math.inf
    for k in _slices_one(tab, th):
        g = grids[k]
        if g is None:
            continue
        j = g.first(x, y, w, h)
        if j < 0:
            continue
        c, cand = g.cost[j], g.ids[j]
        if c < best_cost or (c == best_cost and cand < best):
            best, best_cost = cand, c
    return best


def locate(tab: CellTable, states: ArrayLike) -> NDArray[np.intp]:
    """THE point location: the winning cell of each state ``(x, y, θ, w, h)``.

    Parameters
    ----------
    tab : CellTable
        Its ``tol_feas`` (m) and ``tol_angle`` (rad) are the membership slacks.
    states : (n, 5) or (5,) array_like
        m, rad, m, m (θ any value).

    Returns
    -------
    (n,) intp ndarray
        Among the cells of finite cost holding the state (closed, within the tolerances: the
        module's containment test) the least cost-to-go wins, then the least index; -1 when
        none holds it or the state has NaN or inf entries.

    Raises
    ------
    ControlError
        States that are not real numbers of shape (n, 5) or (5,).
    """
    S = as_states(states)
    n = len(S)
    if n == 1:
        return np.array([locate_one(tab, S[0].tolist())], np.intp)
    best = np.full(n, -1, np.intp)
    best_cost = np.full(n, np.inf)
    if n == 0:
        return best
    finite = np.isfinite(S).all(axis=1)  # NaN compares False: it would pass every row
    M = slices_holding(tab, np.where(finite, S[:, THETA], 0.0))
    M[~finite] = False
    Z4 = S[:, [0, 1, 3, 4]]

    def keep(s: NDArray[np.intp], j: NDArray[np.intp], sr: _SliceRows) -> None:
        c, cand = sr.cost[j], sr.ids[j]
        better = (c < best_cost[s]) | ((c == best_cost[s]) & (cand < best[s]))
        best[s[better]] = cand[better]
        best_cost[s[better]] = c[better]

    for k, sr in enumerate(tab._slice_rows):
        if sr is None:
            continue
        sub = np.flatnonzero(M[:, k])
        if len(sub) == 0:
            continue
        grid = tab._grids[k]
        if grid is not None:
            for i in range(0, len(sub), _GRID_CHUNK):
                s = sub[i:i + _GRID_CHUNK]
                ps, pc = grid.pairs(Z4[s])
                first = np.ones(len(ps), bool)  # pairs run by state, then by rank
                first[1:] = ps[1:] != ps[:-1]
                keep(s[ps[first]], pc[first], sr)
            continue
        chunk = max(1, _CHUNK // len(sr.bf))
        for i in range(0, len(sub), chunk):
            s = sub[i:i + chunk]
            inside = ~np.logical_or.reduceat(outside(Z4[s], sr.AT, sr.bf), sr.starts, axis=1)
            j = np.argmax(inside, axis=1)  # the first cell holding it: least (cost, index)
            hit = inside[np.arange(len(s)), j]
            keep(s[hit], j[hit], sr)
    return best


def slice_membership(tab: CellTable, Z4: ArrayLike, k: int
                     ) -> tuple[NDArray[np.bool_], NDArray[np.intp]]:
    """Membership of 4-D points ``(x, y, w, h)`` (n, 4) in slice k's cells of finite cost
    (the containment test of :func:`locate`; θ is not looked at).

    Returns
    -------
    inside : (n, m_k) bool ndarray
        Columns in rank order (ascending (cost-to-go, index); a C-space: index order).
    ids : (m_k,) intp ndarray
        The cells of the columns.
    """
    P = np.atleast_2d(np.asarray(Z4, float))
    sr = tab._slice_rows[k]
    if sr is None:
        return np.zeros((len(P), 0), bool), np.zeros(0, np.intp)
    return _inside_rows(P, sr.AT, sr.bf, sr.starts), sr.ids


def _inside_rows(P: FloatArray, AT: FloatArray, bf: FloatArray, starts: NDArray[np.intp]
                 ) -> NDArray[np.bool_]:
    """(n, m): points ``P`` (n, 4) inside each of m cells whose rows are the columns of
    ``AT`` (4, R) with offsets ``bf`` (``b + tol_feas``), cell j's from ``starts[j]`` on (in
    chunks of :data:`_CHUNK` products)."""
    out = np.empty((len(P), len(starts)), bool)
    chunk = max(1, _CHUNK // len(bf))
    for i in range(0, len(P), chunk):
        out[i:i + chunk] = ~np.logical_or.reduceat(outside(P[i:i + chunk], AT, bf), starts,
                                                   axis=1)
    return out


def _states_in_slices(tab: CellTable, S: FloatArray
                      ) -> tuple[NDArray[np.bool_], FloatArray]:
    """``(M, Z4)`` of the query states ``S`` (n, 5, from :func:`as_states`): which of
    ``tab``'s slices hold each (n, q; a state with a NaN or inf entry none) and their
    ``(x, y, w, h)``."""
    finite = np.isfinite(S).all(axis=1)
    M = slices_holding(tab, np.where(finite, S[:, THETA], 0.0))
    M[~finite] = False
    return M, S[:, [0, 1, 3, 4]]


def containing(tab: CellTable, states: ArrayLike) -> NDArray[np.bool_]:
    """(n, num_cells): every cell of finite cost holding each state (the test of
    :func:`locate`, without the tie-break; :func:`locate` is the first column set in the
    (cost-to-go, index) order). States with NaN or inf entries are in no cell."""
    S = as_states(states)
    out = np.zeros((len(S), tab.num_cells), bool)
    if len(S) == 0:
        return out
    M, Z4 = _states_in_slices(tab, S)
    for k in range(tab.num_slices):
        sub = np.flatnonzero(M[:, k])
        if len(sub) == 0:
            continue
        inside, ids = slice_membership(tab, Z4[sub], k)
        out[np.ix_(sub, ids)] = inside
    return out


def containing_cells(cells: Sequence[Any], slice_lo: ArrayLike, slice_hi: ArrayLike,
                     states: ArrayLike, *, tol_feas: float, tol_angle: float
                     ) -> NDArray[np.bool_]:
    """:func:`containing` on ``cell_table(cells, slice_lo, slice_hi, tol_feas=, tol_angle=)``
    (every cost 0), without making the table: the rows of only the slices that hold a state.

    The same answer bit for bit: the same slice test (:func:`slices_holding`, on a table of
    the slices alone) and, per slice, the same containment test on the same arrays (the
    slice's rows in index order, transposed, ``b + tol_feas``, the same states), which is
    what :func:`slice_membership` evaluates. For a first query on a C-space whose table is
    not made yet (a lazy plan): the table's boxes and every slice's rows cost more than the
    two states' test (tests/test_plan_small.py compares the two on random states)."""
    n = len(cells)

    def rows_of(need: list[int]) -> list[SliceCells]:
        cell_slice = np.fromiter((c.slice for c in cells), np.int64, n)
        out: list[SliceCells] = []
        for k in need:
            ids = np.flatnonzero(cell_slice == k)
            if len(ids) == 0:
                out.append(None)
                continue
            sel = [cells[i] for i in ids.tolist()]
            # the values of pack()'s flat rows (a copy of each cell's rows, in index order)
            A = np.concatenate([c.A for c in sel]).astype(np.float64, copy=False)
            b = np.concatenate([c.b for c in sel]).astype(np.float64, copy=False)
            lens = np.array([len(c.b) for c in sel], np.intp)
            out.append((A, b, np.cumsum(lens) - lens, ids))
        return out

    return containing_rows(n, rows_of, slice_lo, slice_hi, states, tol_feas=tol_feas,
                           tol_angle=tol_angle)


#: One slice's cells for :func:`containing_rows`: ``(A, b, starts, ids)``, their rows
#: concatenated in index order ((R, 4) and (R,), m), each cell's first row, and the cells'
#: indices (ascending); None when the slice has no cell.
SliceCells = tuple[FloatArray, FloatArray, NDArray[np.intp], NDArray[np.intp]] | None


def containing_rows(n: int, rows_of: Callable[[list[int]], list[SliceCells]],
                    slice_lo: ArrayLike, slice_hi: ArrayLike, states: ArrayLike, *,
                    tol_feas: float, tol_angle: float) -> NDArray[np.bool_]:
    """:func:`containing_cells` of ``n`` cells whose rows ``rows_of(need)`` gives (called
    once, with ``need`` the slices, ascending, that hold a state; one :data:`SliceCells`
    per slice of ``need``): whoever holds the cells' rows concatenated
    already (a lazy plan's tasks, :func:`corral.cspace.build.cells_holding`) hands them
    without a part per cell. The same test on the same arrays, so the same answer."""
    S = as_states(states)
    out = np.zeros((len(S), n), bool)
    if len(S) == 0 or n == 0:
        return out
    slices = slice_table(slice_lo, slice_hi, tol_feas=tol_feas, tol_angle=tol_angle)
    # per state the slices holding it, in plain floats (:func:`_slices_one`: the formula of
    # :func:`slices_holding` with the same bits; a few states, so no (n, q) arrays)
    finite = cast(list[bool], np.isfinite(S).all(axis=1).tolist())
    holds = [_slices_one(slices, th) if ok else []
             for th, ok in zip(S[:, THETA].tolist(), finite, strict=True)]
    need = sorted({k for h in holds for k in h})
    if not need:
        return out
    Z4 = S[:, [0, 1, 3, 4]]
    for k, got in zip(need, rows_of(need), strict=True):
        if got is None:
            continue
        A, b, starts, ids = got
        sub = np.array([j for j, h in enumerate(holds) if k in h], np.intp)
        out[np.ix_(sub, ids)] = _inside_rows(Z4[sub], np.ascontiguousarray(A.T),
                                             b + tol_feas, starts)
    return out


_MEMO_LOCK = threading.Lock()


def remember(memo: dict, key: Any, value: Any, limit: int) -> None:
    """Put ``key: value`` into ``memo`` as its most recent entry, first dropping the least
    recent ones (dict order) while it holds ``limit`` or more: the process's small memos
    (:func:`slice_table`'s, :func:`corral.cspace.build.build_inputs`', the planner's group
    layouts). One lock for all: threads that plan at once on many scenarios must not evict the
    same key twice."""
    with _MEMO_LOCK:
        memo.pop(key, None)
        while len(memo) >= limit:
            memo.pop(next(iter(memo)))
        memo[key] = value


#: :func:`slice_table`'s memo: the last few slice sets' tables (a scenario's queries share
#: theirs), keyed on the bounds (rad) and tolerances; emptied by
#: ``corral.cspace.rows.clear_row_cache`` (registered by ``corral.cspace.build``).
_SLICE_TABLES: dict[tuple, CellTable] = {}
_SLICE_TABLES_MAX = 8


def clear_slice_tables() -> None:
    """Forget :func:`slice_table`'s memo."""
    _SLICE_TABLES.clear()


def slice_table(slice_lo: ArrayLike, slice_hi: ArrayLike, *, tol_feas: float,
                tol_angle: float) -> CellTable:
    """A :class:`CellTable` of the slices alone (no cells), for their tests
    (:func:`slices_holding`, :func:`_slices_one`), memoised: its cached parts (the widths,
    the uniform-slices test) are made once per slice set, not once per query."""
    lo = np.asarray(slice_lo, float)
    hi = np.asarray(slice_hi, float)
    key = (lo.tobytes(), hi.tobytes(), float(tol_feas), float(tol_angle))
    tab = _SLICE_TABLES.get(key)
    if tab is None:
        z = np.zeros(0, np.int64)
        tab = CellTable(slice_lo=lo, slice_hi=hi, cell_slice=z,
                        cell_row_start=np.zeros(1, np.int64), cell_A=np.zeros((0, 4)),
                        cell_b=np.zeros(0), cell_box=np.zeros((0, 2, 4)),
                        cost_to_go=np.zeros(0), tol_feas=float(tol_feas),
                        tol_angle=float(tol_angle))
        remember(_SLICE_TABLES, key, tab, _SLICE_TABLES_MAX)
    return tab


# -------------------------------------------------------------------- the field law
def speed_limited(U: FloatArray, speed: float, limit: str) -> FloatArray:
    """Rows of ``U`` (n, 5), scaled m/s, scaled down to ``speed`` where they exceed it
    (``limit``: ``"norm"``, the Euclidean norm summed in coordinate order, or ``"axis"``, the
    largest component)."""
    if limit == "norm":
        n = np.sqrt(_rowdot(U, U))
    else:
        n = np.max(np.abs(U), axis=1)
    lam = np.where(n > speed, speed / np.where(n > 0, n, 1.0), 1.0)
    return U * lam[:, None]


def sigma(s: FloatArray | float) -> FloatArray:
    """The exit-steering profile σ(s) = cos(π s) for s < 1, −1 beyond (dimensionless;
    continuous, C¹, σ(0) = 1, σ < 0 for s > 1/2, |σ| <= 1)."""
    s = np.asarray(s, float)
    return np.where(s < 1.0, np.cos(np.pi * np.minimum(s, 1.0)), -1.0)


def _rowdot(P: FloatArray, Q: FloatArray) -> FloatArray:
    """Row-wise dot products of (n, 5) arrays, summed in coordinate order (as the one-state
    path sums them)."""
    d = P[:, 0] * Q[:, 0]
    for i in range(1, P.shape[1]):
        d += P[:, i] * Q[:, i]
    return d


@overload
def field(kind: int, e: Sequence[float], a: Sequence[float], rho: float, eps: float,
          z: Sequence[float], *, gain: float, speed: float, limit: str) -> list[float]: ...


@overload
def field(kind: NDArray[np.int64], e: FloatArray, a: FloatArray, rho: FloatArray,
          eps: FloatArray, z: FloatArray, *, gain: float, speed: float,
          limit: str) -> FloatArray: ...


def field(kind: Any, e: Any, a: Any, rho: Any, eps: Any, z: Any, *, gain: float,
          speed: float, limit: str) -> Any:
    """THE field law: the applied velocity ``u`` (scaled m/s) at scaled local points ``z``.

    ``V = (e − z) + ε σ(|t|/ρ) a`` for ``KIND_EXIT`` (``t = D − (D·a) a`` the part of
    ``D = z − e`` across the unit exit normal ``a``; ``σ(s) = cos(π s)`` for ``s < 1``, −1
    beyond) and ``V = e − z`` for ``KIND_GOAL``; ``u = λ gain V`` with the speed limit λ of
    :func:`speed_limited` (METHOD.md 6).

    Parameters
    ----------
    kind : (n,) int ndarray, or int
        ``KIND_EXIT`` or ``KIND_GOAL`` per row.
    e, a : (n, 5) ndarray
        Exit centre (or goal) and unit exit normal (ignored for goal rows), scaled local, m.
    rho, eps : (n,) ndarray
        ρ and ε (m; ignored for goal rows).
    z : (n, 5) ndarray
        Points, scaled local (m).
    gain, speed, limit
        1/s, m/s, ``"norm"`` or ``"axis"``.

    Returns
    -------
    (n, 5) ndarray
        Scaled m/s. One point (``kind`` an int, the rest plain floats and length-5
        sequences) is a batch of one: a list of 5 floats, with the same operations in the same
        order (the same bits as its row in a batch), without NumPy's per-call cost.
    """
    if isinstance(kind, (int, np.integer)):
        return _field_one(int(kind), e, a, float(rho), float(eps), z, gain, speed, limit)
    D = np.asarray(z, float) - e
    V = -D
    ex = np.flatnonzero(kind == KIND_EXIT)
    if len(ex):
        ax = a[ex]
        De = D[ex]
        t = De - _rowdot(De, ax)[:, None] * ax
        s = np.sqrt(_rowdot(t, t)) / rho[ex]
        V[ex] = -De + (eps[ex] * sigma(s))[:, None] * ax
    return speed_limited(gain * V, speed, limit)


def _field_one(kind: int, e: Sequence[float], a: Sequence[float], rho: float, eps: float,
               z: Sequence[float], gain: float, speed: float, limit: str) -> list[float]:
    """:func:`field` at one point, in plain floats (the same operations in the same order)."""
    D = [z[i] - e[i] for i in range(5)]
    if kind == KIND_EXIT:
        da = D[0] * a[0] + D[1] * a[1] + D[2] * a[2] + D[3] * a[3] + D[4] * a[4]
        t = [D[i] - da * a[i] for i in range(5)]
        r = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3]
                      + t[4] * t[4]) / rho
        es = eps * (math.cos(math.pi * r) if r < 1.0 else -1.0)
        U = [gain * (-D[i] + es * a[i]) for i in range(5)]
    else:
        U = [gain * -D[i] for i in range(5)]
    if limit == "norm":
        n = math.sqrt(U[0] * U[0] + U[1] * U[1] + U[2] * U[2] + U[3] * U[3] + U[4] * U[4])
    else:
        n = max(abs(u) for u in U)
    if n > speed:
        lam = speed / n
        U = [u * lam for u in U]
    return U


def _cells(tab: PlanTable, cell: int | ArrayLike, n: int) -> NDArray[np.intp]:
    """One cell, or one per state, as (n,) indices of cells with a field; ControlError
    otherwise."""
    c = np.asarray(cell)
    if c.dtype.kind not in "iu":
        raise ControlError(f"cells are integers; got dtype {c.dtype}")
    try:
        ci = np.broadcast_to(c.astype(np.intp), (n,))
    except ValueError:
        raise ControlError(f"one cell, or one per state: got {c.shape} cells for "
                           f"{n} states") from None
    if n and (np.any(ci < 0) or np.any(ci >= tab.num_cells)
              or np.any(tab.field_kind[ci] == KIND_NONE)):
        raise ControlError("a cell is not in the goal's component")
    return ci


def to_local(tab: CellTable, cells: NDArray[np.intp], S: FloatArray, theta_scale: float
             ) -> FloatArray:
    """Scaled local coordinates (n, 5) of physical states ``S`` (n, 5) in each row's cell's
    slice: θ wrapped near the slice's middle (:func:`corral.geometry.angles.wrap_near`),
    times ``theta_scale`` (m/rad)."""
    Z = np.array(S, float)
    Z[:, THETA] = theta_scale * wrap_near(Z[:, THETA], tab._mid[cells])
    return Z


def cell_field(tab: PlanTable, cell: int | ArrayLike, Z: ArrayLike, *,
               gain: float | None = None, speed: float | None = None,
               limit: str | None = None) -> FloatArray:
    """The applied field (scaled m/s) of ``cell`` (one int, or one per row) at scaled local
    points ``Z`` (n, 5): :func:`field` with the table's parameters, and its ``gain`` (1/s),
    ``speed`` (m/s) and ``limit`` unless given (e.g. a runtime's own gain or speed).

    Raises
    ------
    ControlError
        A cell without a field, or shapes that do not match.
    """
    Zf = np.atleast_2d(np.asarray(Z, float))
    ci = _cells(tab, cell, len(Zf))
    return field(tab.field_kind[ci], tab.exit_center[ci], tab.exit_normal[ci], tab.rho[ci],
                 tab.eps[ci], Zf, gain=tab.gain if gain is None else gain,
                 speed=tab.speed if speed is None else speed,
                 limit=tab.limit if limit is None else limit)


def cell_velocity(tab: PlanTable, cell: int | ArrayLike, states: ArrayLike) -> FloatArray:
    """``(ẋ, ẏ, θ̇, ẇ, ḣ)`` (n, 5), m/s and rad/s, of the field of ``cell`` (one int, or one
    per state) at physical states ``(x, y, θ, w, h)``, whether or not they lie in it.

    Raises
    ------
    ControlError
        Bad states, a cell without a field, or shapes that do not match.
    """
    S = as_states(states)
    ci = _cells(tab, cell, len(S))
    Z = to_local(tab, ci, S, tab.theta_scale)
    U = field(tab.field_kind[ci], tab.exit_center[ci], tab.exit_normal[ci], tab.rho[ci],
              tab.eps[ci], Z, gain=tab.gain, speed=tab.speed, limit=tab.limit)
    U[:, THETA] /= tab.theta_scale
    return U


def velocity_one(tab: PlanTable, cell: int, state: Sequence[float]) -> list[float]:
    """:func:`cell_velocity` for one cell and one state in plain floats (the batch of one:
    the same bits as its row in a batch)."""
    kind, mid, e, a, rho, eps = tab.field_lists[cell]
    x, y, th, w, h = state
    L = tab.theta_scale
    U = field(kind, e, a, rho, eps, (x, y, L * wrap_near(th, mid), w, h), gain=tab.gain,
              speed=tab.speed, limit=tab.limit)
    U[THETA] /= L
    return U
