"""Feedback control of the abstraction: per-cell fields to exit regions (METHOD.md 6)."""

from .blend import Blend, blend_window, entry_row
from .config import ControlConfig, control_config
from .feedback import CellField, FeedbackPlan, build_feedback, policy_from_feedback, sigma

__all__ = ["Blend", "CellField", "ControlConfig", "FeedbackPlan", "blend_window",
           "build_feedback", "control_config", "entry_row", "policy_from_feedback", "sigma"]
