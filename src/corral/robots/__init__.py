"""Robots inside the abstraction (METHOD.md section 7): control laws in the rectangle's local
frame, composed with the abstraction's motion; shape constraints from the group; ``robots.csv``
and an independent containment verifier.

Main entry: :func:`simulate_group` ``(t, states, group, controller, *, rng, gain, ...)`` →
:class:`GroupRun`.

The names below come from their submodules on first use (PEP 562), so that the NumPy-only laws
(:mod:`corral.robots.controllers`, :mod:`corral.robots.unicycle`, :mod:`corral.robots.frame`,
used by :mod:`corral.runtime` on a robot) do not pull in shapely (the shape constraints) and
SciPy (the simulation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..exports import lazy_exports

if TYPE_CHECKING:
    from .constraints import (
        GroupLayout,
        ShapeRequirement,
        check_group_fits,
        choose_grid,
        coverage_requirement,
        grid_requirement,
        group_layout,
        group_requirement,
    )
    from .controllers import (
        CONTROLLERS,
        formation_targets,
        grid_shape,
        navigation_field,
        navigation_kappa,
        navigation_value,
        safe_step,
        spacing_scale,
        voronoi_centroids,
    )
    from .frame import (
        AbstractionTrajectory,
        RobotError,
        inner_half_extents,
        to_local,
        world_positions,
        world_velocity,
    )
    from .output import (
        CSV_HEADER,
        RobotViolation,
        read_robots_csv,
        robots_rows,
        robots_summary,
        verify_robots,
        write_robots_csv,
    )
    from .simulate import GroupRun, initial_positions, simulate_group

__all__ = [
    "AbstractionTrajectory",
    "CONTROLLERS",
    "CSV_HEADER",
    "GroupLayout",
    "GroupRun",
    "RobotError",
    "RobotViolation",
    "ShapeRequirement",
    "check_group_fits",
    "choose_grid",
    "coverage_requirement",
    "formation_targets",
    "grid_requirement",
    "grid_shape",
    "group_layout",
    "group_requirement",
    "initial_positions",
    "inner_half_extents",
    "navigation_field",
    "navigation_kappa",
    "navigation_value",
    "read_robots_csv",
    "robots_rows",
    "robots_summary",
    "safe_step",
    "simulate_group",
    "spacing_scale",
    "to_local",
    "verify_robots",
    "voronoi_centroids",
    "world_positions",
    "world_velocity",
    "write_robots_csv",
]

#: Where each name of ``__all__`` lives.
_HOME = {"AbstractionTrajectory": "frame", "CONTROLLERS": "controllers", "CSV_HEADER": "output",
         "GroupLayout": "constraints", "GroupRun": "simulate", "RobotError": "frame",
         "RobotViolation": "output", "ShapeRequirement": "constraints",
         "check_group_fits": "constraints", "choose_grid": "constraints",
         "coverage_requirement": "constraints", "formation_targets": "controllers",
         "grid_requirement": "constraints", "grid_shape": "controllers",
         "group_layout": "constraints", "group_requirement": "constraints",
         "initial_positions": "simulate", "inner_half_extents": "frame",
         "navigation_field": "controllers", "navigation_kappa": "controllers",
         "navigation_value": "controllers", "read_robots_csv": "output", "robots_rows": "output",
         "robots_summary": "output", "safe_step": "controllers", "simulate_group": "simulate",
         "spacing_scale": "controllers", "to_local": "frame", "verify_robots": "output",
         "voronoi_centroids": "controllers", "world_positions": "frame",
         "world_velocity": "frame", "write_robots_csv": "output"}


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
