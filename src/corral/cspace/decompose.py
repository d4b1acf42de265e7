"""Exact convex decomposition of ``C minus int(O)`` (METHOD.md section 4).

For a convex cell C and a convex C-obstacle O = {g_i . z <= f_i}, with only the rows that cut C
kept and ordered,

    C \\ int(O) = ∪_i  C ∩ {g_i . z >= f_i} ∩ {g_j . z <= f_j, j < i}

(pieces with disjoint interiors). Cheap tests run first: vertex signs decide most cases; a
linear programme runs only when they cannot.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..geometry.hpoly import chebyshev_ball, vertices
from ..tolerance import DEFAULT_TOL, Tolerance

__all__ = ["Piece", "make_piece", "subtract", "decompose"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Piece:
    """A full-dimensional convex piece with its rows (irredundant), vertices and ball."""

    A: FloatArray
    b: FloatArray
    V: FloatArray
    center: FloatArray
    radius: float


def make_piece(A: FloatArray, b: FloatArray, *, tol: Tolerance = DEFAULT_TOL) -> Piece | None:
    """The piece ``{A z <= b}``, or ``None`` when it is thinner than ``tol.min_radius``.

    Redundant rows are dropped: a row is kept when at least d vertices lie on it.
    """
    c, r = chebyshev_ball(A, b)
    if c is None or r <= tol.min_radius:
        return None
    V = vertices(A, b, c)
    d = A.shape[1]
    tight = np.abs(V @ A.T - b) <= max(tol.feas, 1e-9 * max(1.0, float(np.abs(b).max())))
    keep = tight.sum(axis=0) >= d
    return Piece(A=A[keep], b=b[keep], V=V, center=c, radius=r)


def subtract(piece: Piece, G: FloatArray, f: FloatArray, *,
             tol: Tolerance = DEFAULT_TOL) -> list[Piece]:
    """Convex pieces of ``piece \\ int({G z <= f})``; the piece itself when they do not overlap."""
    s = piece.V @ G.T - f  # (nv, r): > 0 outside row j
    eps = tol.feas
    # some row of O has all of C on its outer side: disjoint interiors
    if np.any(s.min(axis=0) >= -eps):
        return [piece]
    cutting = np.flatnonzero(s.max(axis=0) > eps)
    if len(cutting) == 0:
        return []  # C inside O
    # inconclusive by vertices: a separating hyperplane may be one of C's rows
    c, r = chebyshev_ball(np.vstack([piece.A, G]), np.concatenate([piece.b, f]))
    if c is None or r <= tol.min_radius:
        return [piece]
    # order: the row leaving most of C outside first gives the largest first piece
    cutting = cutting[np.argsort(-s[:, cutting].max(axis=0), kind="stable")]
    out: list[Piece] = []
    for i, j in enumerate(cutting):
        prev = cutting[:i]
        A = np.vstack([piece.A, -G[j:j + 1], G[prev]])
        b = np.concatenate([piece.b, -f[j:j + 1], f[prev]])
        p = make_piece(A, b, tol=tol)
        if p is not None:
            out.append(p)
    return out


def decompose(base: Piece, obstacles: Sequence[tuple[FloatArray, FloatArray]], *,
              tol: Tolerance = DEFAULT_TOL) -> list[Piece]:
    """Convex pieces, disjoint interiors, whose union is ``base`` minus every obstacle's interior.

    Parameters
    ----------
    base : Piece
    obstacles : sequence of (G, f)
        Convex C-obstacles as rows.
    """
    pieces = [base]
    for G, f in obstacles:
        nxt: list[Piece] = []
        for p in pieces:
            nxt.extend(subtract(p, G, f, tol=tol))
        pieces = nxt
        if not pieces:
            break
    return pieces
