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

import logging
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

from ..errors import ScenarioError

if TYPE_CHECKING:
    from ..scenario import CONTROL_LIMITS as LIMITS
    from ..scenario import Scenario

__all__ = ["ControlConfig", "control_config", "LIMITS", "follow_speed_limit", "speed_tightening",
           "CORRECTION_SHARE", "max_half_diagonal", "feedforward_factor", "follow_speed"]

log = logging.getLogger(__name__)
#: The slowest the robots may make the abstraction: a follow-speed below this fraction of the
#: ``[control] speed`` given means limits too low to follow
#: any plan in reasonable time (ScenarioError naming the group's key).
MIN_FOLLOW_RATIO = 1e-3
#: Share of a robot's command radius kept for its own correction towards its target (the gain
#: term); the rest, ``1 − CORRECTION_SHARE``, bounds the frame's feed-forward.
CORRECTION_SHARE = 0.5
_SAID: set[str] = set()  # tightening messages already logged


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
        from ..scenario import control_values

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
    from ..scenario import control_values

    raw = scenario.raw.get("control", {}) if isinstance(scenario.raw, Mapping) else {}
    try:
        vals: dict[str, Any] = {"theta_scale": scenario.costs.theta_scale, **control_values(raw)}
        vals.update({k: v for k, v in overrides.items() if v is not None})
        cfg = ControlConfig(**vals)
        tight = speed_tightening(scenario, cfg)
        if tight is not None:
            if tight[1] not in _SAID:  # once per process, not at every call
                _SAID.add(tight[1])
                log.warning("%s", tight[1])
            cfg = replace(cfg, speed=tight[0])
        return cfg
    except ScenarioError as exc:
        if exc.source is None and scenario.source:
            raise exc.with_source(scenario.source) from None
        raise


def __getattr__(name: str) -> Any:
    if name == "LIMITS":  # corral.scenario.CONTROL_LIMITS, imported on first use (shapely)
        from ..scenario import CONTROL_LIMITS

        return CONTROL_LIMITS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def follow_speed_limit(scenario: Scenario, limit: str, theta_scale: float) -> float | None:
    """The largest abstraction speed limit (scaled metric, m/s) the scenario's robots can
    follow (:func:`corral.robots.unicycle.follow_speed` with the group's command radius and
    the largest half-diagonal of the shape rows); ``None`` for holonomic robots without
    ``max_speed``. docs/robots.md, "Differential-drive robots"."""
    U = scenario.group.command_radius
    if U is None:
        return None
    ab = scenario.abstraction
    return follow_speed(U, max_half_diagonal(ab.width, ab.height, ab.w_plus_h), theta_scale,
                        limit)


def speed_tightening(scenario: Scenario, cfg: ControlConfig) -> tuple[float, str] | None:
    """``(speed, message)`` when ``cfg.speed`` is above what the group's robots can follow
    (:func:`follow_speed_limit`), else ``None``.

    Raises
    ------
    ScenarioError
        Naming ``group.max_speed`` (or ``group.max_turn_rate`` / ``group.lookahead`` when the
        turn rate limits a unicycle) when the followable speed is below ``MIN_FOLLOW_RATIO``
        of the speed asked for: limits too low to follow any plan.
    """
    s = follow_speed_limit(scenario, cfg.limit, cfg.theta_scale)
    if s is None or s >= cfg.speed:
        return None
    g = scenario.group
    key = "group.max_speed"
    if g.unicycle and g.lookahead_distance * g.turn_rate_limit < (g.speed_limit or 0.0):
        key = "group.max_turn_rate"
    if s < MIN_FOLLOW_RATIO * cfg.speed:
        raise ScenarioError(f"the robots can follow the rectangle at {s:.3g} m/s only, less than "
                            f"{MIN_FOLLOW_RATIO:g} of the [control] speed {cfg.speed:g} m/s: "
                            "limits too low to follow any plan (docs/robots.md)", key=key)
    kind = "unicycle" if g.unicycle else "holonomic"
    return s, (f"[control] speed {cfg.speed:g} m/s tightened to {s:.4g} m/s so that the "
               f"{kind} robots (command radius {g.command_radius:.3g} m/s, {key}) can follow "
               "the rectangle (docs/robots.md, \"Differential-drive robots\")")


# ------------------------------------------------ the speed robots can follow (docs/robots.md)
def max_half_diagonal(width: tuple[float, float], height: tuple[float, float],
                      w_plus_h: tuple[float, float] = (0.0, math.inf)) -> float:
    """ρ_max = ½ max √(w² + h²) (m) over the shapes ``w ∈ width``, ``h ∈ height``,
    ``w + h ∈ w_plus_h`` (a convex function: its maximum is at a vertex of the polygon)."""
    (w0, w1), (h0, h1), s1 = width, height, w_plus_h[1]
    cands = [(w1, h1)]
    if w1 + h1 > s1:  # the sum row cuts the corner: its two ends
        cands = [(w1, max(h0, s1 - w1)), (max(w0, s1 - h1), h1)]
    return 0.5 * max(math.hypot(w, h) for w, h in cands)


def feedforward_factor(rho_max: float, theta_scale: float, limit: str) -> float:
    """κ (dimensionless) with ``‖ċ‖ + |θ̇| ρ_max + ½ ‖(ẇ, ḣ)‖ <= κ s`` for every abstraction
    velocity under the plan's speed limit ``s``.

    ``limit = "norm"`` (``‖(ẋ, ẏ, ℓ_θ θ̇, ẇ, ḣ)‖ <= s``): by Cauchy–Schwarz on
    ``(‖ċ‖, ℓ_θ |θ̇|, ‖(ẇ, ḣ)‖)`` with weights ``(1, ρ_max / ℓ_θ, ½)``,
    ``κ = √(1 + (ρ_max/ℓ_θ)² + ¼)``. ``limit = "axis"`` (each scaled component <= s):
    ``κ = √2 + ρ_max/ℓ_θ + √2/2``.
    """
    a = rho_max / theta_scale
    if limit == "norm":
        return math.sqrt(1.0 + a * a + 0.25)
    return math.sqrt(2.0) + a + math.sqrt(2.0) / 2.0


def follow_speed(command_radius: float, rho_max: float, theta_scale: float,
                 limit: str) -> float:
    """The largest abstraction speed limit ``s`` (scaled metric, m/s) that robots with this
    command radius (m/s) follow while keeping :data:`CORRECTION_SHARE` of it for their own
    correction: ``(1 − CORRECTION_SHARE) · command_radius / κ``."""
    return (1.0 - CORRECTION_SHARE) * command_radius / feedforward_factor(rho_max, theta_scale,
                                                                         limit)
