"""One tolerance per scene (issue 13): the scenario's ``tol`` reaches every function that
judges geometry in the pipeline, and ``corral run`` and ``corral check`` judge the robots at
the same tolerance."""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

import corral
from corral import scenario_from_dict
from corral.robots import robots_rows, robots_summary
from corral.robots.frame import inner_half_extents
from corral.tolerance import DEFAULT_TOL
from corral.verify import check_robots

from .test_degenerate import OBST, scene
from .test_invariance import scale

SRC = Path(corral.__file__).resolve().parent

#: The packages and modules of the pipeline: nothing in them may default ``tol`` to
#: ``DEFAULT_TOL``; every caller passes the scene's ``scenario.tol`` (or an object's ``.tol``).
PIPELINE = ("cspace", "planning", "control", "sim", "robots", "verify.py", "certify.py",
            "jobs.py", "pipeline.py", "policy.py")

#: The only functions of corral with a ``DEFAULT_TOL`` default, all outside the pipeline,
#: (module, function). A new one is a decision: add it here with its reason.
#: - geometry/hpoly.py, geometry/polygon.py: general-purpose leaf utilities (H-polytopes,
#:   polygon cleaning and convex pieces) usable without a scenario; every pipeline caller
#:   passes ``tol=`` (checked by the AST test below).
#: - scenario.py: ``scenario_from_dict`` and ``scene_tolerance`` use ``DEFAULT_TOL`` as the
#:   "not given" value that becomes the boundary-scaled scene tolerance; ``Abstraction.shape_ok``
#:   is an input check on a table (the loader passes ``scen.tol``).
#: - maps/: the map readers run while the scenario is being built (the loader passes its
#:   ``tol``) and are public readers of their own.
ALLOWED = {
    ("geometry/hpoly.py", "normalize_rows"), ("geometry/hpoly.py", "contains"),
    ("geometry/hpoly.py", "is_full_dim"),
    ("geometry/polygon.py", "clean_ring"), ("geometry/polygon.py", "is_convex"),
    ("geometry/polygon.py", "convex_pieces"), ("geometry/polygon.py", "polygon_from_halfplanes"),
    ("scenario.py", "scene_tolerance"), ("scenario.py", "scenario_from_dict"),
    ("scenario.py", "shape_ok"),
    ("maps/__init__.py", "load_map_workspace"), ("maps/__init__.py", "load_obstacles_file"),
    ("maps/msg.py", "grid_from_occupancy_msg"), ("maps/polyfile.py", "read_polygon_file"),
}


def _default_tol_functions(path: Path) -> list[tuple[str, int]]:
    """(function, line) of every function in ``path`` with a parameter defaulting to
    ``DEFAULT_TOL`` (or a dataclass field defaulting to it)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []

    def is_default(node: ast.AST | None) -> bool:
        return node is not None and any(
            isinstance(n, ast.Name) and n.id == "DEFAULT_TOL"
            or isinstance(n, ast.Attribute) and n.attr == "DEFAULT_TOL" for n in ast.walk(node))

    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            defaults = [*node.args.defaults, *node.args.kw_defaults]
            if any(is_default(d) for d in defaults):
                out.append((node.name, node.lineno))
        elif isinstance(node, ast.ClassDef):
            for st in node.body:
                if isinstance(st, ast.AnnAssign) and is_default(st.value):
                    out.append((f"{node.name}.{ast.unparse(st.target)}", st.lineno))
    return out


def _pipeline_files() -> list[Path]:
    files = []
    for name in PIPELINE:
        p = SRC / name
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    return files


def test_no_pipeline_function_defaults_to_DEFAULT_TOL():
    files = _pipeline_files()
    assert len(files) > 20  # the packages exist where the test looks
    bad = [f"{p.relative_to(SRC)}:{line} {name}" for p in files
           for name, line in _default_tol_functions(p)]
    assert bad == [], "tol must be a required keyword in the pipeline: " + ", ".join(bad)


def test_DEFAULT_TOL_defaults_are_only_the_listed_leaf_exceptions():
    found = {(p.relative_to(SRC).as_posix(), name) for p in SRC.rglob("*.py")
             for name, _ in _default_tol_functions(p)}
    assert not {m for m, _ in found} & {f"{n}.py" for n in PIPELINE}
    assert found == ALLOWED, (sorted(found - ALLOWED), sorted(ALLOWED - found))


# ---- corral run and corral check agree on robots_inside ----------------------------------------


@pytest.fixture(scope="module")
def mm_run():
    """A run of a scene in millimetres: its tolerance is ~10³ times the default's."""
    d = scale(scene(OBST), 1e3)
    d["group"] = {"robots": 4, "radius": 150.0, "controller": "formation"}
    d["control"] = {"speed": 500.0, "goal_tolerance": 10.0, "theta_scale": 1e3}
    sc = scenario_from_dict(d)
    assert sc.tol.feas > 100 * DEFAULT_TOL.feas
    return sc, corral.run(sc, seed=0)


def test_run_simulates_the_robots_at_the_scene_tolerance(mm_run):
    sc, res = mm_run
    assert res.robots is not None
    assert res.robots.tol == sc.tol


def test_run_and_check_agree_on_robots_inside_between_the_two_tolerances(mm_run):
    """A robot out of its rectangle by more than DEFAULT_TOL.feas but less than the scene's
    feas: inside for both the run's summary and the check (before, the run said ``False``
    and ``corral check`` reported the summary's claim as wrong)."""
    sc, res = mm_run
    g = res.robots
    e = math.sqrt(DEFAULT_TOL.feas * sc.tol.feas)  # between the two
    assert DEFAULT_TOL.feas < e < sc.tol.feas
    i, j = len(g.t) // 2, 0
    a = inner_half_extents(g.states, g.radius)[i]
    local = np.array(g.local)
    local[i, j] = [a[0] + e, 0.0]
    c, th = g.states[i, :2], g.states[i, 2]
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    pos = np.array(g.positions)
    pos[i, j] = c + rot @ local[i, j]
    bumped = dataclasses.replace(g, local=local, positions=pos)
    assert bumped.max_robot_escape == pytest.approx(e, rel=1e-3)
    summary = robots_summary(bumped)
    violations, measured = check_robots(sc, res.run.t, res.run.states, robots_rows(bumped),
                                        summary)
    assert measured["robots_inside"] is True
    assert summary["robots_inside"] is True
    assert violations == []


@pytest.mark.parametrize("bad", [dict(length=0.0), dict(feas=-1e-9), dict(match=float("nan")),
                                 dict(angle=float("inf")), dict(min_radius=0), dict(feas="1e-9"),
                                 dict(feas=True)])
def test_a_tolerance_must_be_positive_and_finite(bad):
    """Every tolerance divides or bounds something (``opposite_rows`` divides by ``length``):
    zero, negative, NaN, infinite or non-numeric ones are refused where they are made."""
    from corral.tolerance import Tolerance

    with pytest.raises(ValueError, match="must be a positive finite number"):
        Tolerance(**bad)


def test_numpy_floats_make_a_tolerance():
    import numpy as np

    from corral.tolerance import DEFAULT_TOL, Tolerance

    assert Tolerance(feas=np.float64(1e-9)) == DEFAULT_TOL
    assert DEFAULT_TOL.scaled(np.float64(37.0)).length == 37.0
