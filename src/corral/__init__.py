"""corral: move a group of robots through a cluttered 2-D workspace inside a virtual,
shape-changing rectangle, with guarantees (Ayanian & Kumar, ICRA 2010, and beyond).

Layers, bottom up (a module imports only its own layer and those below, without a cycle; the
README states the same order and tests/test_layers.py enforces it): the leaves
:mod:`corral.errors`, :mod:`corral.tolerance`, :mod:`corral.limits`, :mod:`corral.archive`,
:mod:`corral.fileio`, :mod:`corral.exports` → :mod:`corral.geometry` (polytopes, polygons,
exact rectangle clearance)
→ :mod:`corral.table` (the runtime core: the cell table, point location, field law; NumPy
only) → :mod:`corral.maps` (map files to polygons) → :mod:`corral.scenario` (input values) →
:mod:`corral.cspace` (slices, C-obstacles, cells) → :mod:`corral.planning` (cell graph,
Dijkstra, the saved C-space) → :mod:`corral.policy` (the portable policy, NumPy only) →
:mod:`corral.control` (per-cell fields, answered through a policy) → :mod:`corral.sim` →
:mod:`corral.robots` → :mod:`corral.runtime` (the closed loop: poses in, commands out) →
:mod:`corral.verify`, :mod:`corral.certify` (re-certification, and the
certified loading) → :mod:`corral.pipeline`, :mod:`corral.jobs` (the run as a library call) →
:mod:`corral.viz` (matplotlib, only here) → :mod:`corral.cli`. This module is the facade above
them all: it imports the leaves only, and the rest on first use.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from .errors import CorralError, GeometryError, MapError, NoPathError, PolicyError, ScenarioError
from .tolerance import DEFAULT_TOL, Tolerance

if TYPE_CHECKING:  # pragma: no cover
    from .geometry.rect import state_validity_checker
    from .jobs import PlanResult, RunResult, plan, run
    from .policy import Policy
    from .scenario import Scenario, State, load_scenario, scenario_from_dict

# Imported on first use (PEP 562), so that ``corral.load_policy`` and ``corral.policy`` need
# NumPy only: a robot running an exported policy needs no SciPy, shapely or HiGHS.
_LAZY = {"Policy": "policy", "Scenario": "scenario",
         "State": "scenario", "load_scenario": "scenario", "scenario_from_dict": "scenario",
         "state_validity_checker": "geometry.rect", "plan": "jobs", "run": "jobs",
         "PlanResult": "jobs", "RunResult": "jobs"}


def load_policy(path: str | os.PathLike[str], *, scenario: Scenario | None = None,
                **options: Any) -> Policy:
    """Read a policy file and, given ``scenario``, re-certify it against the scenario's geometry.

    :func:`corral.certify.load_policy` (same parameters: ``format``, ``expect_scenario_hash``,
    ``scenario``, ``limits``); without ``scenario`` it reads with
    :func:`corral.policy.load_policy` and imports nothing but NumPy and corral's leaves.
    """
    if scenario is None:
        from .policy import load_policy as read

        return read(path, **options)
    from .certify import load_policy as certified

    return certified(path, scenario=scenario, **options)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = [
    "DEFAULT_TOL",
    "CorralError",
    "GeometryError",
    "MapError",
    "NoPathError",
    "PlanResult",
    "Policy",
    "PolicyError",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "State",
    "Tolerance",
    "load_policy",
    "load_scenario",
    "plan",
    "run",
    "scenario_from_dict",
    "state_validity_checker",
]
