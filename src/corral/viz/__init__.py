"""Figures (matplotlib lives only here). Each ``plot_x(obj, ax=None, **kw)`` returns its artists."""
