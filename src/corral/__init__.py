"""corral: move a group of robots through a cluttered 2-D workspace inside a virtual,
shape-changing rectangle, with guarantees (Ayanian & Kumar, ICRA 2010, and beyond).

Layers, bottom up: :mod:`corral.geometry` (arrays, polytopes, polygons), :mod:`corral.scenario`
(input values), :mod:`corral.cspace` (slices, C-obstacles, cells), :mod:`corral.planning`
(cell graph, Dijkstra feedback plan), :mod:`corral.viz` (matplotlib figures), :mod:`corral.cli`.
"""

from typing import TYPE_CHECKING, Any

from .errors import CorralError, GeometryError, MapError, NoPathError, PolicyError, ScenarioError
from .tolerance import DEFAULT_TOL, Tolerance

if TYPE_CHECKING:  # pragma: no cover
    from .geometry.rect import state_validity_checker
    from .jobs import PlanResult, RunResult, plan, run
    from .policy import Policy, load_policy
    from .scenario import Scenario, State, load_scenario, scenario_from_dict

# Imported on first use (PEP 562), so that ``corral.load_policy`` and ``corral.policy`` need
# NumPy only: a robot running an exported policy needs no SciPy, shapely or HiGHS.
_LAZY = {"Policy": "policy", "load_policy": "policy", "Scenario": "scenario",
         "State": "scenario", "load_scenario": "scenario", "scenario_from_dict": "scenario",
         "state_validity_checker": "geometry.rect", "plan": "jobs", "run": "jobs",
         "PlanResult": "jobs", "RunResult": "jobs"}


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
