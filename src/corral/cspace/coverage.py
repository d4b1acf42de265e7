"""Conservatism, measured: how much of the truly free state space the cells cover.

Slicing θ over-approximates the rectangle, so some truly free states lie in no cell. The
coverage is the fraction of sampled truly-free states (exact polygon test, shape rows held)
that lie in a cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely import contains_xy

from ..geometry.rect import clearance
from ..scenario import Scenario
from .build import CSpace

__all__ = ["Coverage", "sample_states", "truly_free", "coverage"]


@dataclass(frozen=True)
class Coverage:
    """Result of :func:`coverage`.

    Attributes
    ----------
    fraction : float
        Covered / free (``nan`` when no free sample was found).
    free : int
        Truly free samples.
    covered : int
        Free samples lying in some cell.
    drawn : int
        Samples drawn in all.
    seed : int or None
    """

    fraction: float
    free: int
    covered: int
    drawn: int
    seed: int | None

    def to_dict(self) -> dict:
        return {"fraction": self.fraction, "free_samples": self.free, "covered": self.covered,
                "drawn": self.drawn, "seed": self.seed}


def sample_states(scenario: Scenario, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` states uniform in boundary-bbox × [0, 2π) × shape polygon, (n, 5)."""
    minx, miny, maxx, maxy = scenario.workspace.boundary_polygon.bounds
    V = scenario.abstraction.shape_vertices
    lo, hi = V.min(axis=0), V.max(axis=0)
    out = np.empty((0, 2))
    ab = scenario.abstraction
    H, K = ab.shape_rows()
    while len(out) < n:
        s = rng.uniform(lo, hi, size=(2 * n, 2))
        s = s[np.all(s @ H.T <= K, axis=1)]
        out = np.vstack([out, s])
    xy = rng.uniform([minx, miny], [maxx, maxy], size=(n, 2))
    th = rng.uniform(0.0, 2.0 * np.pi, size=(n, 1))
    return np.column_stack([xy, th, out[:n]])


def truly_free(scenario: Scenario, states: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Exact test: the true rectangle keeps ``clearance`` from obstacles and boundary."""
    ws = scenario.workspace
    inside = contains_xy(ws.boundary_polygon, states[:, 0], states[:, 1])
    ok = np.zeros(len(states), bool)
    if np.any(inside):
        gap = clearance(states[inside], ws.blocked)
        ok[inside] = gap >= ws.clearance
    return ok


def coverage(cspace: CSpace, scenario: Scenario, *, samples: int = 2000,
             rng: np.random.Generator | None = None, seed: int | None = 0,
             max_draws: int = 50) -> Coverage:
    """Fraction of ``samples`` truly-free states (exact test) that lie in a cell.

    Parameters
    ----------
    samples : int
        Number of truly free states wanted.
    rng : numpy.random.Generator, optional
        Defaults to ``numpy.random.default_rng(seed)``.
    max_draws : int
        Give up after drawing ``max_draws * samples`` states.
    """
    rng = rng if rng is not None else np.random.default_rng(seed)
    free_states = []
    nfree = drawn = 0
    while nfree < samples and drawn < max_draws * samples:
        S = sample_states(scenario, samples, rng)
        drawn += len(S)
        F = S[truly_free(scenario, S)]
        free_states.append(F)
        nfree += len(F)
    F = np.vstack(free_states)[:samples] if free_states else np.zeros((0, 5))
    if len(F) == 0:
        return Coverage(float("nan"), 0, 0, drawn, seed)
    covered = int(np.count_nonzero(cspace.locate(F) >= 0))
    return Coverage(covered / len(F), len(F), covered, drawn, seed)
