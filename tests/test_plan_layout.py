"""``pipeline.planning_scenario``'s memo of the group layout (``pipeline._group_layout``): the
layout of a fresh computation, field for field; a new one for another group, controller or
abstraction object; forgotten by ``clear_row_cache``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import corral.pipeline as pl
from corral.cspace.rows import clear_row_cache
from corral.robots.constraints import group_layout
from corral.scenario import State, load_scenario

from .conftest import EXAMPLES


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.tobytes() == y.tobytes()
        else:
            assert x == y, f.name


@pytest.mark.parametrize("name", ["paper", "doorway", "room_32_32_4"])
def test_memoised_layout_is_the_fresh_one(name):
    clear_row_cache()
    assert not pl._LAYOUTS
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    s1, lay1 = pl.planning_scenario(sc)
    assert len(pl._LAYOUTS) == 1
    fresh = group_layout(sc.abstraction, sc.group, None, tol=sc.tol)
    _same(lay1, fresh)
    # another query on the same scenario (start and goal changed): the same layout object
    other = sc.with_(start=State(*sc.goal.as_array()), goal=State(*sc.start.as_array()))
    s2, lay2 = pl.planning_scenario(other)
    assert lay2 is lay1 and s2.cspace_hash == s1.cspace_hash
    # another controller, another group: their own layouts, as computed fresh
    for ctrl in ("voronoi", "navigation"):
        _same(pl.planning_scenario(sc, ctrl)[1], group_layout(sc.abstraction, sc.group, ctrl,
                                                              tol=sc.tol))
    g = dataclasses.replace(sc.group, robots=sc.group.robots + 3)
    lay3 = pl.planning_scenario(sc.with_(group=g))[1]
    assert lay3 is not lay1
    _same(lay3, group_layout(sc.abstraction, g, None, tol=sc.tol))
    # an equal abstraction that is another object: computed again (its own ``user``)
    ab = dataclasses.replace(sc.abstraction)
    lay4 = pl.planning_scenario(sc.with_(abstraction=ab))[1]
    assert lay4.user is ab
    clear_row_cache()
    assert not pl._LAYOUTS
