"""Hybrid simulation of the abstraction under the feedback plan."""

from .hybrid import Run, Transition, simulate

__all__ = ["Run", "Transition", "simulate"]
