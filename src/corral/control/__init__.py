"""Feedback control of the abstraction: per-cell fields to exit regions (METHOD.md 6).

The names below come from their submodules on first use (PEP 562), so that importing
:mod:`corral.control.config` (stdlib only: the robots' follow-speed bounds, used by
:mod:`corral.runtime` on a robot) does not pull in the planner and SciPy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..exports import lazy_exports

if TYPE_CHECKING:
    from .blend import Blend, blend_window, entry_row
    from .config import ControlConfig, control_config
    from .feedback import CellField, FeedbackPlan, build_feedback, policy_from_feedback, sigma

__all__ = ["Blend", "CellField", "ControlConfig", "FeedbackPlan", "blend_window",
           "build_feedback", "control_config", "entry_row", "policy_from_feedback", "sigma"]

#: Where each name of ``__all__`` lives.
_HOME = {"Blend": "blend", "blend_window": "blend", "entry_row": "blend",
         "ControlConfig": "config", "control_config": "config",
         "CellField": "feedback", "FeedbackPlan": "feedback", "build_feedback": "feedback",
         "policy_from_feedback": "feedback", "sigma": "feedback"}


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())
