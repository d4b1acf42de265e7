"""corral: move a group of robots through a cluttered 2-D workspace inside a virtual,
shape-changing rectangle, with guarantees (Ayanian & Kumar, ICRA 2010, and beyond).

Layers, bottom up: :mod:`corral.geometry` (arrays, polytopes, polygons), :mod:`corral.scenario`
(input values), :mod:`corral.cspace` (slices, C-obstacles, cells), :mod:`corral.planning`
(cell graph, Dijkstra feedback plan), :mod:`corral.viz` (matplotlib figures), :mod:`corral.cli`.
"""

from .errors import CorralError, GeometryError, MapError, NoPathError, PolicyError, ScenarioError
from .policy import Policy, load_policy
from .scenario import Scenario, State, load_scenario, scenario_from_dict
from .tolerance import DEFAULT_TOL, Tolerance

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_TOL",
    "CorralError",
    "GeometryError",
    "MapError",
    "NoPathError",
    "Policy",
    "PolicyError",
    "Scenario",
    "ScenarioError",
    "State",
    "Tolerance",
    "load_policy",
    "load_scenario",
    "scenario_from_dict",
]
