"""Invariance of the plan under rigid motions and uniform scaling of the whole scene.

A scene is transformed with its start, goal, shape rows and clearance:

- translation by ``(a, b)``: ``(x, y, θ, w, h) → (x + a, y + b, θ, w, h)``; slice ``k → k``.
- rotation by ``m · 90°`` about the origin: ``(x, y) → R(m·90°) (x, y)``, ``θ → θ + m·90°``,
  ``(w, h)`` unchanged (the body frame turns with the rectangle). Slices are
  ``[off + kΔ, off + (k+1)Δ]``; when Δ divides 90°, ``+m·90°`` maps slice ``k`` exactly onto
  slice ``(k + m·90°/Δ) mod q`` for *any* offset, so slice_deg is drawn from divisors of 90.
- scaling by ``s > 0``: every length (coordinates, w, h, width/height/w_plus_h bounds,
  clearance) times ``s``; θ unchanged; slice ``k → k``. ``scenario.tol`` scales with it.

The transformed scene must give the corresponding plan: a path exists in both or in neither;
start and goal lie in cells in both or in neither; sampled states lie in the cell union of
slice k exactly when their images lie in the cell union of the image slice (the free set is
canonical). Under translation and scaling (slice k -> k, the same arithmetic up to rounding)
the decomposition, the route and its cost are the same too. Under rotation they need not be:
the convex decomposition of a slice depends on the order and direction of the C-obstacle
facets, which turn with the scene (a 9 m x 6 m box with one square obstacle gives a 2-cell
route at 0° and a 3-cell route at 90°, same free set), and Dijkstra may break ties between
equal-cost routes differently. Every generated scene also passes the sampling checks of
``test_cspace`` (cells tile the model's free set; states in cells are truly free).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from corral import scenario_from_dict
from corral.cspace.coverage import sample_states
from corral.errors import ScenarioError
from corral.pipeline import plan_scenario

from .test_cspace import check_cells_truly_free, check_tiling

# ---- transformations of scenario dicts ------------------------------------------------------


def _map_points(d: dict[str, Any], f) -> dict[str, Any]:
    d = copy.deepcopy(d)
    ws = d["workspace"]
    ws["boundary"] = [list(f(x, y)) for x, y in ws["boundary"]]
    ws["obstacles"] = [[list(f(x, y)) for x, y in o] for o in ws["obstacles"]]
    for k in ("start", "goal"):
        d[k]["x"], d[k]["y"] = f(d[k]["x"], d[k]["y"])
    return d


def translate(d: dict[str, Any], a: float, b: float) -> dict[str, Any]:
    return _map_points(d, lambda x, y: (x + a, y + b))


def _rot90(x: float, y: float, m: int) -> tuple[float, float]:
    for _ in range(m % 4):
        x, y = -y, x  # exact in floating point
    return x, y


def rotate90(d: dict[str, Any], m: int) -> dict[str, Any]:
    out = _map_points(d, lambda x, y: _rot90(x, y, m))
    for k in ("start", "goal"):
        out[k]["theta_deg"] = out[k].get("theta_deg", 0.0) + 90.0 * m
    return out


def scale(d: dict[str, Any], s: float) -> dict[str, Any]:
    out = _map_points(d, lambda x, y: (s * x, s * y))
    out["workspace"]["clearance"] = s * out["workspace"].get("clearance", 0.0)
    for k in ("start", "goal"):
        out[k]["width"] *= s
        out[k]["height"] *= s
    ab = out["abstraction"]
    for q in ("width", "height", "w_plus_h"):
        if q in ab:
            ab[q] = [s * v for v in ab[q]]
    return out


def map_states(S: np.ndarray, kind: str, p: Any) -> np.ndarray:
    """Images of states (n, 5) under the transformation ``kind`` with parameter ``p``."""
    T = S.copy()
    if kind == "translate":
        T[:, 0] += p[0]
        T[:, 1] += p[1]
    elif kind == "rotate":
        c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][p % 4]
        T[:, 0] = c * S[:, 0] - s * S[:, 1]
        T[:, 1] = s * S[:, 0] + c * S[:, 1]
        T[:, 2] = S[:, 2] + p * math.pi / 2
    else:
        T[:, [0, 1, 3, 4]] *= p
    return T


def slice_shift(kind: str, p: Any, slice_deg: float, q: int) -> int:
    return int(round(p * 90.0 / slice_deg)) % q if kind == "rotate" else 0


# ---- generated scenes -----------------------------------------------------------------------


@st.composite
def small_scenes(draw) -> dict[str, Any]:
    W = draw(st.floats(9.0, 12.0))
    H = draw(st.floats(6.0, 8.0))
    obs = []
    for _ in range(draw(st.integers(0, 2))):
        x = draw(st.floats(3.0, W - 4.5))
        y = draw(st.floats(0.8, H - 2.5))
        a = draw(st.floats(0.3, 1.5))
        b = draw(st.floats(0.3, 1.5))
        if draw(st.booleans()):
            obs.append([[x, y], [x + a, y], [x + a, y + b], [x, y + b]])
        else:
            obs.append([[x, y], [x + a, y + 0.2 * b], [x + 0.4 * a, y + b]])
    sd = draw(st.sampled_from([45.0, 90.0]))
    off = draw(st.sampled_from([0.0, -sd / 2, -sd / 3]))
    return {
        "name": "inv",
        "workspace": {"boundary": [[0, 0], [W, 0], [W, H], [0, H]], "obstacles": obs,
                      "districts": "auto", "clearance": 0.05},
        "abstraction": {"slice_deg": sd, "slice_offset_deg": off, "width": [0.5, 2.0],
                        "height": [0.5, 2.0], "w_plus_h": [1.0, 3.5]},
        "start": {"x": 1.2, "y": 1.2, "theta_deg": 5.0, "width": 0.8, "height": 0.7},
        "goal": {"x": W - 1.2, "y": H - 1.2, "theta_deg": 5.0, "width": 0.7, "height": 0.8},
        "costs": {"kind": "unit"},
    }


transforms = st.one_of(
    st.tuples(st.just("translate"),
              st.tuples(st.sampled_from([-3.7, 12.25, 5e5]), st.sampled_from([2.1, -5e5]))),
    st.tuples(st.just("rotate"), st.integers(1, 3)),
    st.tuples(st.just("scale"), st.sampled_from([1e-3, 0.37, 4.0, 1e3])),
)


def transformed(d: dict[str, Any], kind: str, p: Any) -> dict[str, Any]:
    if kind == "translate":
        return translate(d, *p)
    if kind == "rotate":
        return rotate90(d, p)
    return scale(d, p)


def assert_corresponding(base, other, kind: str, p: Any, *, samples: int = 400,
                         seed: int = 0) -> None:
    cs, cs2 = base.cspace, other.cspace
    q = len(cs.slices)
    assert len(cs2.slices) == q
    m = slice_shift(kind, p, base.scenario.abstraction.slice_deg, q)
    per, per2 = cs.cells_per_slice, cs2.cells_per_slice
    assert (base.plan is None) == (other.plan is None), (base.error, other.error)
    if kind != "rotate":
        # slice k -> k and the same arithmetic up to rounding: the same decomposition
        assert per == per2
        if base.plan is not None:
            assert base.plan.route == other.plan.route
            assert math.isclose(base.plan.cost, other.plan.cost, rel_tol=1e-12)
    if base.plan is None:
        assert base.error.certificate.extra.get("reason") == \
            other.error.certificate.extra.get("reason")
    for which in ("start", "goal"):
        s0 = getattr(base.scenario, which).as_array()[None, :]
        s1 = map_states(s0, kind, p)[0]
        assert bool(cs.cells_of_state(s0[0])) == bool(cs2.cells_of_state(s1))
    rng = np.random.default_rng(seed)
    S = sample_states(base.scenario, samples, rng)
    T = map_states(S, kind, p)
    for k in range(q):
        a = cs.cells_containing(S[:, [0, 1, 3, 4]], k).any(axis=1)
        b = cs2.cells_containing(T[:, [0, 1, 3, 4]], (k + m) % q).any(axis=1)
        assert np.array_equal(a, b), (
            f"slice {k}: {int(np.sum(a != b))} sampled states disagree, e.g. "
            f"{S[np.flatnonzero(a != b)[0]].tolist()}")
        assert a.any() or per[k] == 0


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(small_scenes(), transforms)
def test_transformed_scene_gives_corresponding_plan(d, tr):
    kind, p = tr
    try:
        sc = scenario_from_dict(d)
    except ScenarioError:
        assume(False)  # an obstacle over the start or goal: not a scene
    base = plan_scenario(sc)
    other = plan_scenario(scenario_from_dict(transformed(d, kind, p)))
    # the cell union and the model's free set agree at sampled points, in both scenes
    check_tiling(base, n=300)
    check_tiling(other, n=300)
    check_cells_truly_free(other, per_cell=3)
    assert_corresponding(base, other, kind, p)


# ---- fixed cases: each transformation once, deterministically ---------------------------------

FIXED = {
    "name": "inv-fixed",
    "workspace": {"boundary": [[0, 0], [12, 0], [12, 8], [0, 8]],
                  "obstacles": [[[4, 1], [5, 1], [5, 5], [4, 5]], [[8, 4], [9.5, 3.5], [9, 6.5]]],
                  "districts": "auto", "clearance": 0.05},
    "abstraction": {"slice_deg": 45, "slice_offset_deg": -22.5, "width": [0.5, 2.0],
                    "height": [0.5, 2.0], "w_plus_h": [1.0, 3.5]},
    "start": {"x": 1.5, "y": 1.5, "theta_deg": 0, "width": 1.0, "height": 1.0},
    "goal": {"x": 10.5, "y": 6.8, "theta_deg": 0, "width": 1.0, "height": 0.8},
    "costs": {"kind": "unit"},
}


@pytest.fixture(scope="module")
def fixed_base():
    return plan_scenario(scenario_from_dict(FIXED))


@pytest.mark.parametrize("kind, p", [("translate", (5e5, -5e5)), ("rotate", 1), ("rotate", 2),
                                     ("scale", 1e3)])
def test_fixed_scene_transformations(fixed_base, kind, p):
    other = plan_scenario(scenario_from_dict(transformed(FIXED, kind, p)))
    assert fixed_base.plan is not None
    assert_corresponding(fixed_base, other, kind, p, samples=600)


def test_metric_cost_invariant_under_translation_and_scaling(fixed_base):
    d = copy.deepcopy(FIXED)
    d["costs"] = {"kind": "metric"}
    base = plan_scenario(scenario_from_dict(d), cspace=fixed_base.cspace)
    for kind, p, factor in [("translate", (5e5, -5e5), 1.0), ("scale", 1e3, 1e3)]:
        # θ costs are theta_scale · Δθ: theta_scale is a length, scaled with the scene
        d2 = transformed(d, kind, p)
        d2["costs"]["theta_scale"] = factor
        other = plan_scenario(scenario_from_dict(d2))
        assert other.plan.route == base.plan.route
        assert math.isclose(other.plan.cost, factor * base.plan.cost, rel_tol=1e-9)


def test_metric_cost_invariant_under_rotation(fixed_base):
    d = copy.deepcopy(FIXED)
    d["costs"] = {"kind": "metric"}
    base = plan_scenario(scenario_from_dict(d), cspace=fixed_base.cspace)
    other = plan_scenario(scenario_from_dict(rotate90(d, 1)))
    assert math.isclose(other.plan.cost, base.plan.cost, rel_tol=1e-9)
