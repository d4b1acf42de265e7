"""The one tolerance object of corral.

Every geometric decision (is a point inside, is a polytope empty, do two hyperplanes coincide)
takes a :class:`Tolerance`, passed explicitly as ``tol=``. No other module hard-codes a
tolerance literal.

Lengths are in the scenario's length unit (metres in the examples). A scenario built in
millimetres or at map coordinates far from the origin should use :meth:`Tolerance.scaled`
with its characteristic length, so that the tolerances keep their relative meaning.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["Tolerance", "DEFAULT_TOL", "REL_FEAS", "vertex_on_facet", "FACET_MATCH",
           "opposite_rows"]


@dataclass(frozen=True, slots=True)
class Tolerance:
    """Named tolerances, all absolute, in the scene's length unit.

    Attributes
    ----------
    feas : float
        Slack allowed when testing ``A @ z <= b`` for membership (m). Points within ``feas``
        of a facet count as on it.
    min_radius : float
        A polytope whose Chebyshev radius (largest inscribed ball, m) is below this is
        treated as empty or lower-dimensional and dropped. This is the only place where free
        space can be lost; the lost volume is at most ``min_radius`` thick.
    match : float
        Two unit-normal rows ``(a, b)`` describe the same hyperplane when ``a`` agrees to
        ``match`` (dimensionless) and ``b`` to ``match * length`` (m).
    length : float
        The scene's characteristic length (m); ``scaled`` uses it.
    angle : float
        Angles closer than this are equal (rad).
    """

    feas: float = 1e-9
    min_radius: float = 1e-6
    match: float = 1e-8
    length: float = 1.0
    angle: float = 1e-9

    def __post_init__(self) -> None:
        # every tolerance divides or bounds something (opposite_rows divides by length, the
        # simulator's time resolution by feas): a zero, negative, NaN or infinite one would
        # fail far from here, or silently decide nothing
        for name in ("feas", "min_radius", "match", "length", "angle"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or not 0.0 < v < float("inf"):
                raise ValueError(f"tolerance {name} must be a positive finite number, got {v!r}")

    def scaled(self, length: float) -> Tolerance:
        """Return the tolerances for a scene whose characteristic length is ``length`` (m).

        Length-valued tolerances are multiplied by ``length / self.length``.
        """
        if not length > 0:
            raise ValueError(f"characteristic length must be positive, got {length!r}")
        f = length / self.length
        return replace(
            self,
            feas=self.feas * f,
            min_radius=self.min_radius * f,
            length=length,
        )


#: Default tolerances for scenes measured in metres with extents of 1-1000 m.
DEFAULT_TOL = Tolerance()

#: Relative slack (dimensionless) of a vertex-on-facet test: a vertex computed from rows
#: ``A z <= b`` carries a rounding error that grows with ``|b|``, so it counts as on a facet
#: within ``max(tol.feas, REL_FEAS * max(1, max |b|))``. Numerical, not geometric: it does
#: not scale with the scene (``tol.feas`` does). Used by the cell construction
#: (corral.cspace.decompose) and the adjacency test (corral.planning.graph) alike.
REL_FEAS = 1e-9


def vertex_on_facet(b: ArrayLike, tol: Tolerance) -> float:
    """How far (m) a vertex of the polytope with offsets ``b`` may lie from a facet's
    hyperplane and count as on it: ``max(tol.feas, REL_FEAS * max(1, max |b|))``
    (:data:`REL_FEAS`). The decomposition keeps a row as a facet when d vertices lie on it by
    this rule (corral.cspace.decompose; its compiled twin computes the same threshold)."""
    import numpy as np  # here, not at module level: `corral --help` imports this module

    return max(tol.feas, REL_FEAS * float(np.abs(np.asarray(b, float)).max(initial=1.0)))

#: How far (dimensionless factor) a cell's row may lie from an exit hyperplane and still be
#: that cell's facet: the normals within ``FACET_MATCH * tol.match``, the offsets within
#: ``FACET_MATCH * tol.feas`` (m). The controller (corral.control.feedback) accepts an exit
#: hyperplane only as a facet of both cells of the edge by this test, the verifier
#: (corral.certify) checks stored edges by it, and the graph's candidate search
#: (corral.planning.graph.opposite_rows) must stay within it.
FACET_MATCH = 10.0


def opposite_rows(tol: Tolerance) -> float:
    """The Euclidean distance (dimensionless) within which a row ``(a, b / tol.length)`` of one
    cell and the negated row of another count as one hyperplane with opposite normals (the
    graph's lateral candidate test; the exit region's LP then decides).

    ``min(FACET_MATCH * tol.match, FACET_MATCH * tol.feas / tol.length)``: a distance of at most
    this bounds every normal component by ``FACET_MATCH * tol.match`` and the offset by
    ``FACET_MATCH * tol.feas``, so the hyperplane of every edge the graph makes is a facet of
    both its cells as the controller tests it, for any tolerances. At the defaults (and any
    ``Tolerance().scaled(L)``) it is 1e-8. A larger margin once joined two cells 3e-8 m apart
    along near-coincident C-obstacle facets (tests/test_sim.py's near-degenerate triangle),
    and building the fields refused the plan.
    """
    return min(FACET_MATCH * tol.match, FACET_MATCH * tol.feas / tol.length)
