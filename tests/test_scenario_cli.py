"""Scenario validation and the CLI: clear errors (file and key named, exit 2, no traceback,
nothing written), exit 3 on no path, plan.json contents."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from corral import ScenarioError, load_scenario, scenario_from_dict
from corral.cli import main

from .conftest import EXAMPLES, small_dict


def toml_of(d) -> str:
    """A tiny TOML writer for the scenario dicts used here (tables of scalars and lists)."""
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, d, name="s.toml") -> Path:
    p = tmp_path / name
    p.write_text(toml_of(d))
    return p


BAD = {
    "missing_goal": (lambda d: d.pop("goal"), "goal"),
    "wrong_type": (lambda d: d["abstraction"].update(slice_deg="twenty"),
                   "abstraction.slice_deg"),
    "self_intersecting": (lambda d: d["workspace"]["obstacles"].append(
        [[1, 1], [2, 2], [1, 2], [2, 1]]), "workspace.obstacles[2]"),
    "start_in_collision": (lambda d: d["start"].update(x=5.6), "start"),
    "start_outside_shape": (lambda d: d["start"].update(width=6.5), "start.width"),
    "empty_shape_set": (lambda d: d["abstraction"].update(w_plus_h=[12.0, 13.0]),
                        "abstraction.w_plus_h"),
    "slice_not_dividing": (lambda d: d["abstraction"].update(slice_deg=25),
                           "abstraction.slice_deg"),
    "districts_gap": (lambda d: d["workspace"].update(
        districts=[[[0, 0], [8, 0], [8, 9], [0, 9]]]), "workspace.districts"),
    "districts_overlap": (lambda d: d["workspace"].update(
        districts=[[[0, 0], [9, 0], [9, 9], [0, 9]], [[8, 0], [16, 0], [16, 9], [8, 9]]]),
        "workspace.districts"),
    "district_not_convex": (lambda d: d["workspace"].update(
        districts=[[[0, 0], [16, 0], [16, 9], [8, 4], [0, 9]], [[0, 9], [8, 4], [16, 9]]]),
        "workspace.districts[0]"),
    "negative_clearance": (lambda d: d["workspace"].update(clearance=-1.0),
                           "workspace.clearance"),
    "bad_controller": (lambda d: d["group"].update(controller="swarm"), "group.controller"),
    "min_above_max": (lambda d: d["abstraction"].update(width=[5.0, 3.0]), "abstraction.width"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_file_and_key(case, tmp_path):
    d = small_dict()
    mutate, key = BAD[case]
    mutate(d)
    p = write(tmp_path, d)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert exc.value.source == str(p)
    assert exc.value.key is not None and exc.value.key.startswith(key), exc.value.key
    assert str(p) in str(exc.value)


def test_cli_bad_input_exit_2_no_traceback_nothing_written(tmp_path):
    d = small_dict()
    d["start"]["x"] = 5.6
    p = write(tmp_path, d)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "corral", "plan", str(p), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "s.toml" in r.stderr and "[start.x]" in r.stderr
    assert not out.exists()
    assert not any(x.name.startswith(".out.") for x in tmp_path.iterdir())


@pytest.mark.parametrize("content,needle", [
    ("name = [unclosed", "not valid TOML"),
    (None, "file not found"),
])
def test_unreadable_files(tmp_path, content, needle, capsys):
    p = tmp_path / "x.toml"
    if content is not None:
        p.write_text(content)
    code = main(["plan", str(p), "--out", str(tmp_path / "o")])
    assert code == 2
    assert needle in capsys.readouterr().err


def test_cli_plan_writes_plan_json_and_figures(tmp_path):
    p = write(tmp_path, small_dict())
    out = tmp_path / "out"
    assert main(["-q", "plan", str(p), "--out", str(out), "--coverage-samples", "300"]) == 0
    j = json.loads((out / "plan.json").read_text())
    for key in ("status", "cells", "cells_per_slice", "edges", "build_seconds", "cost", "path",
                "coverage"):
        assert key in j
    assert j["status"] == "ok"
    assert sum(j["cells_per_slice"]) == j["cells"]
    assert 0 < j["coverage"] <= 1
    for step in j["path"][:-1]:
        assert set(step) == {"cell", "slice", "district", "exit_center"}
        assert len(step["exit_center"]) == 5
    assert j["path"][-1]["exit_center"] is None
    assert len(j["path"]) == j["cost"] + 1  # unit costs, no rotation on this route
    for f in ("workspace.png", "cobstacles.png", "slices_overlay.png", "route.png"):
        assert (out / f).stat().st_size > 1000


def test_cli_no_path_exit_3_with_certificate(tmp_path):
    d = small_dict()
    d["workspace"]["obstacles"].append([[7, 0], [7.4, 0], [7.4, 9], [7, 9]])  # a full wall
    p = write(tmp_path, d)
    out = tmp_path / "out"
    code = main(["-q", "plan", str(p), "--out", str(out), "--no-figures",
                 "--coverage-samples", "0"])
    assert code == 3
    j = json.loads((out / "plan.json").read_text())
    assert j["status"] == "no_path"
    cert = j["certificate"]
    assert cert["start_component_size"] > 0 and cert["goal_component_size"] > 0


def test_show_writes_scene(tmp_path):
    assert main(["show", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "scene.png").stat().st_size > 1000


def test_scenario_values_are_frozen():
    sc = scenario_from_dict(small_dict())
    with pytest.raises(AttributeError):
        sc.name = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        sc.workspace.boundary[0, 0] = 3.0


def test_clockwise_obstacle_accepted_and_normalised():
    d = small_dict()
    d["workspace"]["obstacles"][0] = d["workspace"]["obstacles"][0][::-1]
    sc = scenario_from_dict(d)
    from shapely.geometry import Polygon

    assert Polygon(sc.workspace.obstacles[0]).exterior.is_ccw


def test_nonconvex_obstacle_split():
    d = small_dict()
    d["workspace"]["obstacles"] = [[[6, 1], [9, 1], [9, 5], [8, 5], [8, 2], [6, 2]]]
    sc = scenario_from_dict(d)
    assert len(sc.workspace.convex_obstacles) == 2


def test_show_reports_the_groups_rows_and_when_they_tighten(tmp_path, capsys):
    text = (EXAMPLES / "paper.toml").read_text()
    assert main(["show", str(EXAMPLES / "paper.toml"), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    # 3 x 3 grid at spacing 2 r = 0.3 m: w >= 2 * 0.3 + 2 * 0.15 = 0.9
    assert "grid 3 x 3" in out and "w >= 0.9," in out and "tightened" not in out
    assert "planning with the scenario's own rows, 2.1 ≤ w ≤ 5.9" in out
    big = tmp_path / "big.toml"
    big.write_text(text.replace("robots = 9", "robots = 100"))  # 10 x 10: w >= 3.0 > 2.1
    assert main(["show", str(big), "--out", str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "grid 10 x 10" in out and "w >= 3," in out
    # the planner will use the scenario's rows with the group's added
    assert "tightened the scenario's (w ≥ 3, h ≥ 3); planning with 3 ≤ w ≤ 5.9" in out
