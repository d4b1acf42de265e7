"""Exact convex decomposition of ``C minus int(O)`` (METHOD.md section 4).

For a convex cell C and a convex C-obstacle O = {g_i . z <= f_i}, with only the rows that cut C
kept and ordered,

    C \\ int(O) = ∪_i  C ∩ {g_i . z >= f_i} ∩ {g_j . z <= f_j, j < i}

(pieces with disjoint interiors). Cheap tests run first: vertex signs decide most cases; a
linear programme runs only when they cannot. :func:`decompose` runs each obstacle's step
compiled (:mod:`corral.cspace.fastsub`); :func:`subtract_all` is the same step in Python
(batched LPs through :func:`~corral.geometry.hpoly.chebyshev_balls_stacked`, HiGHS where the
kernel cannot decide), used where the compiled step gives up and as its reference in the tests.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, overload

import numpy as np
from numpy.typing import NDArray

from ..geometry.hpoly import (
    LP_DECISION_GUARD_REL,
    VERTEX_MERGE_REL,
    chebyshev_balls,
    chebyshev_balls_stacked,
    count_lps,
    vertices,
)
from ..tolerance import REL_FEAS, Tolerance, vertex_on_facet

if TYPE_CHECKING:  # the C kernels are imported on first use, not with corral
    from .fastsub import Flat

__all__ = ["Piece", "Pieces", "make_piece", "subtract", "subtract_all", "decompose",
           "decompose_flat"]

FloatArray = NDArray[np.float64]

@dataclass(frozen=True, eq=False)
class Piece:
    """A full-dimensional convex piece with its rows (irredundant), vertices and ball."""

    A: FloatArray
    b: FloatArray
    V: FloatArray
    center: FloatArray
    radius: float


def make_piece(A: FloatArray, b: FloatArray, *, tol: Tolerance) -> Piece | None:
    """The piece ``{A z <= b}``, or ``None`` when it is thinner than ``tol.min_radius``.

    Redundant rows are dropped: a row is kept when at least d vertices lie on it.
    """
    A = np.ascontiguousarray(A, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    from .fastsub import make_piece_flat  # the C kernel loads on the first build, not on import

    keep, V, x, status = make_piece_flat(A, b, min_radius=tol.min_radius, feas=tol.feas,
                                         rel_feas=REL_FEAS, guard_rel=LP_DECISION_GUARD_REL,
                                         merge_rel=VERTEX_MERGE_REL)
    count_lps("smalllp", 1)
    if status == 0:  # the compiled steps of the lines below
        d = A.shape[1]
        return Piece(A=A[keep], b=b[keep], V=V, center=x[:d], radius=float(x[d]))
    if status == 1:
        return None
    C, R = chebyshev_balls([(A, b)], decide_at=(tol.min_radius,))
    if not R[0] > tol.min_radius:
        return None
    return _piece(A, b, C[0], float(R[0]), tol)


def _piece(A: FloatArray, b: FloatArray, c: FloatArray, r: float, tol: Tolerance) -> Piece:
    """The piece ``{A z <= b}`` with Chebyshev ball ``(c, r)``, ``r > tol.min_radius``."""
    V = vertices(A, b, c, method="bases")
    d = A.shape[1]
    tight = np.abs(V @ A.T - b) <= vertex_on_facet(b, tol)
    keep = tight.sum(axis=0) >= d
    return Piece(A=A[keep], b=b[keep], V=V, center=c, radius=float(r))


def subtract(piece: Piece, G: FloatArray, f: FloatArray, *,
             tol: Tolerance) -> list[Piece]:
    """Convex pieces of ``piece \\ int({G z <= f})``; the piece itself when they do not overlap."""
    return subtract_all([piece], G, f, tol=tol)


def subtract_all(pieces: Sequence[Piece], G: FloatArray, f: FloatArray, *,
                 tol: Tolerance) -> list[Piece]:
    """:func:`subtract` for each of ``pieces``, concatenated in order.

    The cheap tests run per piece on its vertices; the linear programmes that remain for the
    whole list are solved in one batch (:func:`~corral.geometry.hpoly.chebyshev_balls`): the
    overlap tests and the candidate pieces together.
    """
    eps = tol.feas
    slots: list[list[Piece]] = []
    pending: list[tuple[int, Piece, NDArray[np.intp], FloatArray]] = []
    for idx, p in enumerate(pieces):
        s = p.V @ G.T - f  # (nv, r): > 0 outside row j
        # some row of O has all of C on its outer side: disjoint interiors
        if np.any(s.min(axis=0) >= -eps):
            slots.append([p])
            continue
        cutting = np.flatnonzero(s.max(axis=0) > eps)
        slots.append([])
        if len(cutting) == 0:
            continue  # C inside O
        pending.append((idx, p, cutting, s))
    if not pending:
        return [q for sl in slots for q in sl]
    # inconclusive by vertices: a separating hyperplane may be one of C's rows. The overlap
    # test and the candidate pieces go into one batch (the candidates of a piece whose
    # overlap turns out thin are dropped unused: fewer HiGHS calls pay for them).
    # Each block's LP rows are [A, ||a||] (the Chebyshev LP), stacked for the compiled
    # kernel (hpoly.chebyshev_balls_stacked): the row norms are taken once per piece and once
    # for the obstacle, not per block.
    Gn = np.column_stack([G, np.linalg.norm(G, axis=1)])
    Gneg = np.column_stack([-G, Gn[:, -1]])
    mats: list[FloatArray] = []
    rhs: list[FloatArray] = []
    sizes: list[int] = []
    owner: list[int] = []  # -1 - k: the overlap test of pending[k]; else the slot
    for k, (idx, p, cutting, s) in enumerate(pending):
        Pn = np.column_stack([p.A, np.linalg.norm(p.A, axis=1)])
        mp = len(p.b)
        mats += [Pn, Gn]
        rhs += [p.b, f]
        sizes.append(mp + len(f))
        owner.append(-1 - k)
        # order: the row leaving most of C outside first gives the largest first piece. The
        # distances are compared in steps of tol.feas, so rows at the same distance (common:
        # symmetric obstacles) stay in row order whatever the last bits of the vertices
        # (which depend on the interior point Qhull was given)
        far = np.round(s[:, cutting].max(axis=0) / tol.feas)
        cutting = cutting[np.argsort(-far, kind="stable")]
        for i, j in enumerate(cutting):
            prev = cutting[:i]
            mats += [Pn, Gneg[j:j + 1], Gn[prev]]
            rhs += [p.b, -f[j:j + 1], f[prev]]
            sizes.append(mp + 1 + i)
            owner.append(idx)
    M = np.concatenate(mats)
    bb = np.concatenate(rhs)
    starts = np.zeros(len(sizes) + 1, np.intp)
    np.cumsum(sizes, out=starts[1:])
    C, R = chebyshev_balls_stacked(M, bb, starts, decide_at=(tol.min_radius,))
    thin = {pending[-1 - o][0] for o, r in zip(owner, R, strict=True)
            if o < 0 and not r > tol.min_radius}
    for k in thin:
        slots[k] = [pieces[k]]
    for q, (o, c, r) in enumerate(zip(owner, C, R, strict=True)):
        if o >= 0 and o not in thin and r > tol.min_radius:
            lo, hi = starts[q], starts[q + 1]
            slots[o].append(_piece(M[lo:hi, :-1], bb[lo:hi], c, float(r), tol))
    return [q for sl in slots for q in sl]


class Pieces(Sequence[Piece]):
    """The pieces of flat arrays ``(A, b, ra, V, va, C, R)`` (:mod:`corral.cspace.fastsub`)
    as a sequence of :class:`Piece` views, made when first asked for; ``flat`` holds the
    arrays themselves (a build keeps those: 10^4 pieces a map, one object each was a third
    of the Python around the kernels)."""

    def __init__(self, flat: Flat) -> None:
        self.flat = flat
        self._list: list[Piece] | None = None

    @classmethod
    def empty(cls, d: int = 4) -> Pieces:
        """No pieces (in d dimensions)."""
        flat = _to_flat([], d=d)
        for a in flat:
            a.setflags(write=False)
        return cls(flat)

    def __getstate__(self) -> dict:  # the arrays only (a worker sends them back)
        return {"flat": self.flat, "_list": None}

    def _pieces(self) -> list[Piece]:
        if self._list is None:
            self._list = _from_flat(self.flat)
        return self._list

    def __len__(self) -> int:
        return len(self.flat[6])

    @overload
    def __getitem__(self, i: int) -> Piece: ...

    @overload
    def __getitem__(self, i: slice) -> list[Piece]: ...

    def __getitem__(self, i: int | slice) -> Piece | list[Piece]:
        return self._pieces()[i]

    def __iter__(self) -> Iterator[Piece]:
        return iter(self._pieces())

    def __repr__(self) -> str:
        return f"Pieces({len(self)})"


def decompose(base: Piece, obstacles: Sequence[tuple[FloatArray, FloatArray]], *,
              tol: Tolerance) -> Pieces:
    """Convex pieces, disjoint interiors, whose union is ``base`` minus every obstacle's interior.

    :func:`decompose_flat`'s arrays as :class:`Pieces` (read-only views).
    """
    return Pieces(decompose_flat(base, obstacles, tol=tol))


def decompose_flat(base: Piece, obstacles: Sequence[tuple[FloatArray, FloatArray]], *,
                   tol: Tolerance) -> Flat:
    """:func:`decompose`'s pieces as flat arrays ``(A, b, ra, V, va, C, R)`` (see
    :mod:`corral.cspace.fastsub`), read-only, new (not the base's); a build keeps them so
    (10^4 pieces a map: one object each was a third of the Python around the kernels).

    Parameters
    ----------
    base : Piece
    obstacles : sequence of (G, f)
        Convex C-obstacles as rows.

    The steps run compiled, one obstacle after the other in one call
    (:func:`corral.cspace.fastsub.decompose_steps`: each step as
    :func:`corral.cspace.fastsub.subtract_flat`, the same steps as :func:`subtract_all`); a
    step it gives up (an LP the kernel cannot certify, a radius near 0 or ``tol.min_radius``,
    a vertex search that fails) is redone by :func:`subtract_all`, which asks HiGHS or Qhull
    there, so the decisions are the same; the compiled call then goes on with the next step.
    """
    from . import fastsub  # the C kernel loads on the first build, not on import

    flat = first = _to_flat([base])
    obstacles = obstacles if isinstance(obstacles, (list, tuple)) else list(obstacles)
    n = len(obstacles)
    start = 0
    while start < n:
        res, stop, n_lp = fastsub.decompose_steps(
            flat, obstacles, start, feas=tol.feas, min_radius=tol.min_radius,
            rel_feas=REL_FEAS, guard_rel=LP_DECISION_GUARD_REL, merge_rel=VERTEX_MERGE_REL)
        count_lps("smalllp", n_lp)
        if res is not None:
            flat = res
        if stop == n or len(flat[6]) == 0:
            break
        # the compiled step `stop` gave up where HiGHS or Qhull must decide
        count_lps("compiled_steps_redone", 1)
        G, f = obstacles[stop]
        flat = _to_flat(subtract_all(_from_flat(flat), G, f, tol=tol))
        if len(flat[6]) == 0:
            break
        start = stop + 1
    # the result is frozen (the cells keep it); never the base's arrays, which are the
    # caller's (no step ran, or a kernel handing its input back)
    if any(np.may_share_memory(flat[i], first[i]) for i in (0, 1, 3, 5)):
        flat = _copy_flat(flat)
    for a in flat:
        a.setflags(write=False)
    return flat


def _to_flat(pieces: Sequence[Piece], *, d: int = 4) -> Flat:
    """Pieces as the flat arrays of :mod:`corral.cspace.fastsub`: writable C-contiguous
    float64 arrays (the compiled kernel is specialised on those; it does not write to its
    inputs). One piece (a task's base): its own arrays when they are such, no stacking."""
    d = d if not pieces else pieces[0].A.shape[1]
    if len(pieces) == 1:
        p = pieces[0]
        return (_writable(p.A), _writable(p.b), np.array([0, len(p.b)], np.int64),
                _writable(p.V), np.array([0, len(p.V)], np.int64),
                _writable(np.reshape(p.center, (1, -1))),
                np.array([p.radius], float))
    ra = np.zeros(len(pieces) + 1, np.int64)
    va = np.zeros(len(pieces) + 1, np.int64)
    np.cumsum([len(p.b) for p in pieces], out=ra[1:])
    np.cumsum([len(p.V) for p in pieces], out=va[1:])
    if not pieces:
        return (np.zeros((0, d)), np.zeros(0), ra, np.zeros((0, d)), va, np.zeros((0, d)),
                np.zeros(0))
    return (np.ascontiguousarray(np.vstack([p.A for p in pieces])),
            np.concatenate([p.b for p in pieces]), ra,
            np.ascontiguousarray(np.vstack([p.V for p in pieces])), va,
            np.ascontiguousarray(np.vstack([p.center for p in pieces])),
            np.array([p.radius for p in pieces], float))


def _writable(a: NDArray) -> FloatArray:
    """``a`` when it is a writable C-contiguous float64 array, else such a copy (what
    ``np.require(a, float, "CW")`` does, at a tenth of its cost: four arrays a task)."""
    if (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous
            and a.flags.writeable):
        return a
    return np.array(a, np.float64, order="C")


def _copy_flat(flat: Flat) -> Flat:
    A, b, ra, V, va, C, R = flat
    return (A.copy(), b.copy(), ra.copy(), V.copy(), va.copy(), C.copy(), R.copy())


def _from_flat(flat: Flat) -> list[Piece]:
    """The pieces of flat arrays, as views."""
    A, b, ra, V, va, C, R = flat
    rl = ra.tolist()
    vl = va.tolist()
    return [Piece(A=A[rl[i]:rl[i + 1]], b=b[rl[i]:rl[i + 1]], V=V[vl[i]:vl[i + 1]],
                  center=C[i], radius=r) for i, r in enumerate(R.tolist())]
