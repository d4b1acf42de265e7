"""Explained infeasibility (docs/explain.md): districts and doorways, the blocking passage's
width against the construction, the finer-slice verdict, and the CLI outputs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corral import scenario_from_dict
from corral.cli import main
from corral.pipeline import plan_scenario
from corral.planning.explain import bottleneck, explain_no_path, min_side

from .conftest import EXAMPLES

CLEARANCE = 0.05

# Two rooms, a wall at x = 4.8..5.2 with a door y = DOOR_LO..DOOR_HI (0.93 m: the smallest side
# allowed, 1.2 m, does not fit). Districts: 1 west room, 2 and 3 the east room.
DOOR_LO, DOOR_HI = 2.57, 3.5


def door_dict(lo: float = DOOR_LO, hi: float = DOOR_HI, min_side: float = 1.2) -> dict:
    return {
        "name": "door",
        "workspace": {
            "boundary": [[0, 0], [10, 0], [10, 6], [0, 6]],
            "obstacles": [[[4.8, 0], [5.2, 0], [5.2, lo], [4.8, lo]],
                          [[4.8, hi], [5.2, hi], [5.2, 6], [4.8, 6]]],
            "districts": [[[0, 0], [5, 0], [5, 6], [0, 6]],
                          [[5, 0], [7.5, 0], [7.5, 6], [5, 6]],
                          [[7.5, 0], [10, 0], [10, 6], [7.5, 6]]],
            "clearance": CLEARANCE,
        },
        "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [min_side, 3.0],
                        "height": [min_side, 3.0]},
        "start": {"x": 2.5, "y": 3.0, "theta_deg": 0, "width": 2.0, "height": 2.0},
        "goal": {"x": 8.0, "y": 3.0, "theta_deg": 0, "width": 2.0, "height": 2.0},
        # a group that fits every shape here (2 x 2 grid: w, h >= 0.4), so that the geometry
        # alone decides; tests/test_spacing.py has the door closed by the group's rows
        "group": {"robots": 4, "radius": 0.1},
    }


# Two rooms joined by a 45° channel CHANNEL m wide across (centre line y = x - 2, x = 4..8):
# a 1 m square at 45° fits; 30° slices (middles 0°, 30°, ...) have no box that fits.
CHANNEL = 1.3


def diagonal_dict(channel: float = CHANNEL, slice_deg: float = 30,
                  offset: float = -15) -> dict:
    a = channel / math.sqrt(2.0)  # vertical half-offset of the faces from the centre line
    return {
        "name": "diagonal",
        "workspace": {
            "boundary": [[0, 0], [12, 0], [12, 8], [0, 8]],
            "obstacles": [[[4, 0], [8, 0], [8, 6 - a], [4, 2 - a]],
                          [[4, 2 + a], [8, 6 + a], [8, 8], [4, 8]]],
            "districts": [[[0, 0], [4, 0], [4, 8], [0, 8]],
                          [[4, 0], [8, 0], [8, 8], [4, 8]],
                          [[8, 0], [12, 0], [12, 8], [8, 8]]],
            "clearance": CLEARANCE,
        },
        "abstraction": {"slice_deg": slice_deg, "slice_offset_deg": offset,
                        "width": [1.0, 3.0], "height": [1.0, 3.0]},
        "start": {"x": 2.0, "y": 4.0, "theta_deg": 0, "width": 1.5, "height": 1.5},
        "goal": {"x": 10.0, "y": 4.0, "theta_deg": 0, "width": 1.5, "height": 1.5},
    }


def explained(d: dict, **kw):
    p = plan_scenario(scenario_from_dict(d))
    assert p.plan is None, "the scene was built to be blocked"
    return p, explain_no_path(p.scenario, p.graph, p.error.certificate, **kw)


@pytest.fixture(scope="module")
def door():
    return explained(door_dict())


@pytest.fixture(scope="module")
def diagonal():
    return explained(diagonal_dict())


def test_door_names_districts_and_doorway(door):
    p, ex = door
    assert ex.reason == "disconnected"
    assert ex.start_districts == (1,)
    assert set(ex.goal_districts) == {2, 3}
    assert [d.districts for d in ex.frontier] == [(1, 2)]
    d = ex.doorway(1, 2)
    assert d is not None and not d.disc_fits
    assert d.open_width == pytest.approx(DOOR_HI - DOOR_LO, abs=1e-9)
    assert ex.passage is not None and ex.passage.doorway == (1, 2)
    # the start component's cells really are all in district 1 and meet no other district
    cells = p.cspace.cells
    assert {cells[c].district for c in p.error.certificate.start_component} == {1}
    assert "district 1 of 3" in ex.text and "doorway 1|2" in ex.text


def test_door_needed_width_matches_construction(door):
    _, ex = door
    width = DOOR_HI - DOOR_LO
    P = ex.passage
    assert P.width == pytest.approx(width, abs=1e-9)
    assert math.dist(*P.segment) == pytest.approx(width, abs=1e-9)
    assert P.needed_side == pytest.approx(width - 2 * CLEARANCE, abs=1e-9)
    assert P.min_side == pytest.approx(1.2) and P.too_narrow
    assert ex.geometry_blocks and ex.verdict == "geometry" and ex.finer_slice_helps is False
    assert ex.refinement is None  # nothing to rebuild: proven blocked
    assert f"≤ {width - 2 * CLEARANCE:.3f} m" in ex.text and "geometry closes it" in ex.text


def test_door_threshold_is_the_needed_side():
    """With the smallest side below the needed one the same door passes (0.6 m: the 30° box
    is then 0.6 sin 15° + 0.6 = 0.755 m across, under 0.93 - 0.1)."""
    sc = scenario_from_dict(door_dict(min_side=0.6))
    assert min_side(sc) == pytest.approx(0.6)
    assert plan_scenario(sc).plan is not None


def test_closed_wall_is_separated():
    _, ex = explained(_closed_door())
    assert ex.separated and ex.geometry_blocks and ex.passage is None
    assert ex.verdict == "geometry"
    assert "separate parts of the workspace" in ex.text


def _closed_door() -> dict:
    d = door_dict()
    d["workspace"]["obstacles"] = [[[4.8, 0], [5.2, 0], [5.2, 6], [4.8, 6]]]
    return d


def test_diagonal_finer_slice_opens_it(diagonal):
    p, ex = diagonal
    assert ex.start_districts == (1,) and ex.goal_districts == (3,)
    P = ex.passage
    assert P is not None and P.district == 2
    assert P.width == pytest.approx(CHANNEL, abs=1e-9)
    assert P.needed_side == pytest.approx(CHANNEL - 2 * CLEARANCE, abs=1e-9)
    assert not P.too_narrow and not ex.geometry_blocks
    assert ex.verdict == "slices" and ex.finer_slice_helps is True
    assert ex.refinement.opened == (15.0, -7.5)
    assert "slice_deg = 15°" in ex.text


def test_diagonal_verdict_holds_on_the_full_scene():
    """Independently of the explanation: the full scene at the reported slices has a path."""
    d = diagonal_dict(slice_deg=15, offset=-7.5)
    assert plan_scenario(scenario_from_dict(d)).plan is not None


def test_start_uncovered_is_said():
    """The start rectangle fits, but its 30° box does not (box half-width 1.225 m > 1 m from
    the west wall): the start is in no cell. The door is wide enough here."""
    d = door_dict(lo=1.0, hi=5.0)
    d["start"].update(x=1.05)
    _, ex = explained(d, refine=())
    assert ex.reason == "start_uncovered" and ex.start_component_size == 0
    assert not ex.geometry_blocks and ex.verdict == "unknown"
    assert ex.finer_slice_helps is None
    assert "lies in no cell" in ex.text and "not tried" in ex.text


@settings(max_examples=25, deadline=None)
@given(lo=st.floats(0.5, 4.5), width=st.floats(0.05, 1.0), thick=st.floats(0.05, 1.0))
def test_bottleneck_width_is_the_gap(lo, width, thick):
    """A door of any width in a wall of any thickness: the bottleneck is the door."""
    d = door_dict()
    hi = lo + width
    x0, x1 = 5.0 - thick / 2, 5.0 + thick / 2
    d["workspace"]["obstacles"] = [[[x0, 0], [x1, 0], [x1, lo], [x0, lo]],
                                   [[x0, hi], [x1, hi], [x1, 6], [x0, 6]]]
    d["workspace"]["districts"] = "auto"
    d["start"].update(y=3.0)
    sc = scenario_from_dict(d)
    got = bottleneck(sc, [2.5, 3.0], [8.0, 3.0])
    assert got is not None
    w, seg, pt = got
    assert w == pytest.approx(width, abs=1e-9)
    assert x0 - 1e-3 <= pt[0] <= x1 + 1e-3 and lo - 1e-3 <= pt[1] <= hi + 1e-3


def test_bottleneck_none_when_way_is_wide():
    sc = scenario_from_dict(door_dict(lo=0.5, hi=5.5))
    assert bottleneck(sc, [2.5, 3.0], [8.0, 3.0]) is None


def test_explanation_dict_is_json(door):
    _, ex = door
    d = json.loads(json.dumps(ex.to_dict()))
    assert d["verdict"] == "geometry" and d["passage"]["doorway"] == [1, 2]
    assert d["text"] == ex.text


def test_cli_blocked_example(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["-q", "plan", str(EXAMPLES / "blocked.toml"), "--out", str(out),
                 "--coverage-samples", "0"])
    assert code == 3
    j = json.loads((out / "plan.json").read_text())
    assert j["status"] == "no_path"
    ex = j["explanation"]
    assert ex["verdict"] == "geometry" and ex["start_districts"] == [1]
    assert ex["passage"]["width"] == pytest.approx(1.0, abs=1e-9)
    assert ex["passage"]["needed_side"] == pytest.approx(0.9, abs=1e-9)
    assert (out / "no_path.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "geometry closes it" in printed and "≤ 0.900 m" in printed


def test_cli_diagonal_no_figures(tmp_path, capsys):
    """The slice-blocked scene through the CLI, written from a dict: plan.json explains it even
    without figures."""
    from .test_scenario_cli import write

    out = tmp_path / "out"
    code = main(["-q", "plan", str(write(tmp_path, diagonal_dict())), "--out", str(out),
                 "--coverage-samples", "0", "--no-figures"])
    assert code == 3
    ex = json.loads((out / "plan.json").read_text())["explanation"]
    assert ex["verdict"] == "slices" and ex["finer_slice_helps"] is True
    assert ex["refinement"]["opened"] == {"slice_deg": 15.0, "slice_offset_deg": -7.5}
    assert not (out / "no_path.png").exists()
    assert "finer slice_deg would open it" in capsys.readouterr().out


def test_refinement_skipped_over_district_limit(diagonal):
    p, _ = diagonal
    ex = explain_no_path(p.scenario, p.graph, p.error.certificate, max_refine_districts=2)
    assert ex.refinement.skipped and ex.refinement.tried == ()
    assert ex.verdict == "unknown" and ex.finer_slice_helps is None
    assert "not tried" in ex.text


def test_plot_explanation_draws_the_passage(door):
    from corral.viz.explain import plot_explanation

    p, ex = door
    arts = plot_explanation(ex, p)
    ax = arts[0].axes
    assert "geometry closes it" in ax.get_title()
    # the passage segment is drawn where it was measured
    drawn = [ln.get_xydata() for ln in ax.get_lines()]
    assert any(len(X) == 2 and abs(np.ptp(X[:, 1]) - (DOOR_HI - DOOR_LO)) < 1e-9 for X in drawn)
