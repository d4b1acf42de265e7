"""Robots inside the abstraction (METHOD.md section 7): control laws in the rectangle's local
frame, composed with the abstraction's motion; shape constraints from the group; ``robots.csv``
and an independent containment verifier.

Main entry: :func:`simulate_group` ``(t, states, group, controller, *, rng, gain, ...)`` →
:class:`GroupRun`.
"""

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
