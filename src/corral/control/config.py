"""The optional ``[control]`` table of a scenario file.

Validated by the scenario loader (:func:`corral.scenario.control_values`, so that ``corral
plan`` refuses what ``corral run`` would) and made into a :class:`ControlConfig` here from
``scenario.raw["control"]``. Every key is optional::

    [control]
    speed = 0.5            # m/s, speed limit in the scaled metric (x, y, ℓ_θ θ, w, h)
    theta_scale = 1.0      # m/rad, ℓ_θ (default: costs.theta_scale)
    gain = 1.0             # 1/s, k of V = k (e - z) and of the goal attractor
    limit = "norm"         # "norm": |u| <= speed; "axis": every scaled component <= speed
    blend = true           # continuous u_A at cell transitions (see corral.control.feedback)
    blend_time = 1.0       # s, longest blending window
    goal_tolerance = 0.01  # m, stop when |z - g| (scaled metric) is below it
    sample_dt = 0.05       # s, output sampling period of the simulation
    max_step = 0.01        # s, longest integration step
    rho_fraction = 0.5     # ρ = rho_fraction · r_E
    eps_fraction = 0.5     # ε = eps_fraction · (the largest ε the proof allows)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal

from ..errors import ScenarioError
from ..scenario import CONTROL_LIMITS, Scenario, control_values

__all__ = ["ControlConfig", "control_config", "LIMITS"]

LIMITS = CONTROL_LIMITS


@dataclass(frozen=True)
class ControlConfig:
    """Parameters of the abstraction's feedback controller and of its simulation.

    Attributes
    ----------
    speed : float
        Speed limit, m/s, in the scaled metric (θ multiplied by ``theta_scale``).
    theta_scale : float
        ℓ_θ, m/rad.
    gain : float
        k, 1/s.
    limit : {"norm", "axis"}
        How ``speed`` bounds u: its Euclidean norm, or each scaled component. Either way u is a
        positive multiple of the unlimited field, so no path changes.
    blend : bool
        Blend the field after each cell transition (time bump) so u_A is continuous.
    blend_time : float
        Longest blending window, s.
    goal_tolerance : float
        Stop when the scaled distance to the goal is below it, m.
    sample_dt : float
        Output sampling period, s.
    max_step : float
        Longest integration step, s.
    rho_fraction, eps_fraction : float
        In (0, 1): ρ = rho_fraction · r_E, ε = eps_fraction · ε_max.
    """

    speed: float = 0.5
    theta_scale: float = 1.0
    gain: float = 1.0
    limit: Literal["norm", "axis"] = "norm"
    blend: bool = True
    blend_time: float = 1.0
    goal_tolerance: float = 0.01
    sample_dt: float = 0.05
    max_step: float = 0.01
    rho_fraction: float = 0.5
    eps_fraction: float = 0.5

    def __post_init__(self) -> None:
        control_values(asdict(self))  # the rules of the [control] table (ScenarioError)

    @property
    def speed_bound(self) -> float:
        """Upper bound of |u| (scaled metric, m/s) implied by the limit."""
        return self.speed if self.limit == "norm" else self.speed * 5 ** 0.5

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def control_config(scenario: Scenario, **overrides: Any) -> ControlConfig:
    """The scenario's ``[control]`` table as a :class:`ControlConfig`.

    Parameters
    ----------
    scenario : Scenario
    **overrides
        Replace single values (e.g. ``blend=False``); ``None`` values are ignored.

    Raises
    ------
    ScenarioError
        Naming the ``control.<key>`` that is wrong (unknown keys included).
    """
    raw = scenario.raw.get("control", {}) if isinstance(scenario.raw, Mapping) else {}
    try:
        vals: dict[str, Any] = {"theta_scale": scenario.costs.theta_scale, **control_values(raw)}
        vals.update({k: v for k, v in overrides.items() if v is not None})
        return ControlConfig(**vals)
    except ScenarioError as exc:
        if exc.source is None and scenario.source:
            raise exc.with_source(scenario.source) from None
        raise
