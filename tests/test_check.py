"""``corral run`` / ``corral check`` end to end, and the exact checker catching tampering."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from corral import scenario_from_dict
from corral.cli import main
from corral.verify import CSV_HEADER, check_trajectory, verify_run, write_manifest
from tests.conftest import small_dict


def _toml(d, path: Path) -> Path:
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        return json.dumps(v)

    lines = [f"name = {val(d['name'])}"]
    for table in ("workspace", "abstraction", "start", "goal", "control"):
        if table in d:
            lines.append(f"[{table}]")
            lines += [f"{k} = {val(v)}" for k, v in d[table].items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    scen = _toml(small_dict(), tmp / "small.toml")
    out = tmp / "out"
    assert main(["-q", "run", str(scen), "--out", str(out), "--frames", "4"]) == 0
    return scen, out


def _rows(out: Path):
    with (out / "abstraction.csv").open() as fh:
        return list(csv.reader(fh))


def _reseal(out: Path) -> None:
    """The forger also rewrites manifest.json: the check must catch the forged content."""
    write_manifest(out, command="run")


def _write_rows(out: Path, rows):
    with (out / "abstraction.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    _reseal(out)


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_run_writes_its_files(run_dir):
    _, out = run_dir
    assert sorted(p.name for p in out.iterdir()) == ["abstraction.csv", "manifest.json",
                                                     "plan.json", "robots.csv", "robots.gif",
                                                     "snapshots.png", "summary.json"]
    from PIL import Image

    with Image.open(out / "robots.gif") as im:
        assert im.n_frames == 4
    with Image.open(out / "snapshots.png") as im:
        assert im.size[0] > 500
    rows = _rows(out)
    assert tuple(rows[0]) == CSV_HEADER
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    t = data[:, 0]
    assert t[0] == 0 and np.all(np.diff(t) >= 0) and np.max(np.diff(t)) <= 0.05 + 1e-12
    summary = json.loads((out / "summary.json").read_text())
    plan = json.loads((out / "plan.json").read_text())
    for k in ("reached_goal", "duration", "min_clearance", "cells_visited", "max_velocity_jump",
              "robots_inside", "min_robot_distance", "max_robot_escape"):
        assert k in summary
    assert summary["robots_inside"] is True and summary["max_robot_escape"] == 0.0
    assert summary["reached_goal"] is True
    assert summary["cells_visited"] == [p["cell"] for p in plan["path"]]
    assert summary["min_clearance"] >= 0.05
    assert plan["status"] == "ok" and "control" in plan
    # the transitions are sampled: the cell column changes between two rows at the same time
    cells = data[:, 6].astype(int)
    ch = np.flatnonzero(cells[1:] != cells[:-1])
    assert len(ch) == len(summary["cells_visited"]) - 1
    assert np.all(t[ch] == t[ch + 1])


def test_check_passes_on_an_untouched_run(run_dir, capsys):
    scen, out = run_dir
    assert main(["check", str(scen), str(out)]) == 0
    assert "ok" in capsys.readouterr().out


def test_check_catches_a_sample_moved_into_an_obstacle(run_dir, tmp_path, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = _rows(bad)
    i = len(rows) // 2
    rows[i][1], rows[i][2] = "10.5", "6.0"  # centre inside obstacle 2
    _write_rows(bad, rows)
    assert main(["check", str(scen), str(bad)]) == 4
    err = capsys.readouterr().err
    assert "collision" in err and "obstacle 2" in err
    import re

    lo, hi = map(float, re.search(r"from t=([\d.]+) s to t=([\d.]+) s", err).groups())
    assert lo < float(rows[i][0]) < hi and hi - lo <= 0.1


def test_check_catches_leaving_the_boundary(run_dir, tmp_path, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = _rows(bad)
    rows[5][2] = "1.0"  # y = 1 with h about 3.8: the rectangle pokes below y = 0
    _write_rows(bad, rows)
    assert main(["check", str(scen), str(bad)]) == 4
    assert "boundary" in capsys.readouterr().err


def test_check_catches_a_collision_between_samples():
    """Two clear samples either side of the thin wall: only the dense check sees the hit."""
    scen = scenario_from_dict(small_dict())
    S = np.array([[3.0, 2.5, 0.0, 2.2, 2.2], [8.3, 2.5, 0.0, 2.2, 2.2]])
    t = np.array([0.0, 0.04])
    rep = check_trajectory(scen, t, S)
    assert not rep.ok
    v = rep.violations[0]
    assert v.kind == "collision" and v.where == "obstacle 1" and 0 < v.t < 0.04
    # and a harmless straight move passes, with a positive certified bound
    ok = check_trajectory(scen, t, np.array([[3.0, 2.5, 0.0, 2.2, 2.2], [3.0, 2.6, 0.0, 2.2, 2.2]]))
    assert ok.ok and ok.certified_min_clearance > 0


def test_check_catches_sample_gaps_and_wrong_cells(run_dir, tmp_path):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = _rows(bad)
    del rows[10:14]
    rows[-1][6] = "999"
    _write_rows(bad, rows)
    from corral import load_scenario

    rep = verify_run(load_scenario(scen), bad)
    kinds = {v.kind for v in rep.violations}
    assert {"sampling", "cells"} <= kinds


@pytest.mark.parametrize("damage", ["missing_csv", "header", "number", "summary"])
def test_check_garbled_files_exit_2(run_dir, tmp_path, damage, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    if damage == "missing_csv":
        (bad / "abstraction.csv").unlink()
    elif damage == "header":
        rows = _rows(bad)
        rows[0] = ["t", "x", "y"]
        _write_rows(bad, rows)
    elif damage == "number":
        rows = _rows(bad)
        rows[3][2] = "abc"
        _write_rows(bad, rows)
    else:
        (bad / "summary.json").write_text("{not json")
    assert main(["check", str(scen), str(bad)]) == 2
    assert "error" in capsys.readouterr().err
    assert main(["check", str(scen), str(tmp_path / "nowhere")]) == 2


def test_run_without_path_exits_3_and_writes_nothing(tmp_path, capsys):
    d = small_dict()
    d["workspace"]["obstacles"].append([[7.0, 0.0], [7.3, 0.0], [7.3, 9.0], [7.0, 9.0]])
    scen = _toml(d, tmp_path / "wall.toml")
    out = tmp_path / "out"
    assert main(["-q", "run", str(scen), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "no sequence of cells" in err
    assert "No path from the start to the goal" in err  # the explanation, in words
    assert not out.exists() or not any(out.iterdir())


def test_run_no_blend_reports_the_jump(tmp_path):
    scen = _toml(small_dict(), tmp_path / "s.toml")
    out = tmp_path / "o"
    assert main(["-q", "run", str(scen), "--out", str(out), "--no-blend", "--no-figures"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["blend"] is False and s["max_velocity_jump"] > 0.1
    assert main(["check", str(scen), str(out)]) == 0


def _robot_rows(out: Path) -> np.ndarray:
    from corral.robots import read_robots_csv

    return read_robots_csv(out / "robots.csv")


def _write_robot_rows(out: Path, R: np.ndarray) -> None:
    np.savetxt(out / "robots.csv", R, fmt=["%.17g", "%d", "%.17g", "%.17g"], delimiter=",",
               header="t,robot,x,y", comments="")
    _reseal(out)


def test_check_reverifies_the_robots(run_dir, capsys):
    scen, out = run_dir
    from corral import load_scenario

    rep = verify_run(load_scenario(scen), out)
    rob = rep.extra["robots"]
    summary = json.loads((out / "summary.json").read_text())
    assert rob["robots"] == 9 and rob["robots_inside"] is True
    assert rob["min_robot_distance"] == pytest.approx(summary["min_robot_distance"], abs=1e-9)
    assert main(["check", str(scen), str(out)]) == 0
    assert "9 robots inside" in capsys.readouterr().out


def test_check_catches_a_robot_moved_out_of_the_rectangle(run_dir, tmp_path, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    R = _robot_rows(bad)
    rows = np.flatnonzero(R[:, 1] == 4)
    i = rows[len(rows) // 2]
    ab = np.loadtxt(bad / "abstraction.csv", delimiter=",", skiprows=1)
    k = int(np.flatnonzero(ab[:, 0] == R[i, 0])[0])
    x, y, th, w, h = ab[k, 1:6]
    # 1 cm beyond the rectangle's +x side, in the world frame
    R[i, 2] = x + (w / 2 + 0.01) * np.cos(th)
    R[i, 3] = y + (w / 2 + 0.01) * np.sin(th)
    _write_robot_rows(bad, R)
    assert main(["check", str(scen), str(bad)]) == 4
    err = capsys.readouterr().err
    assert "robot_escape" in err and "robot 4" in err


@pytest.mark.parametrize("key", ["robots_inside", "min_robot_distance", "missing"])
def test_check_catches_false_robot_claims(run_dir, tmp_path, key, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    summary = json.loads((bad / "summary.json").read_text())
    if key == "robots_inside":
        summary["robots_inside"] = False
    elif key == "min_robot_distance":
        summary["min_robot_distance"] += 0.01
    else:
        (bad / "robots.csv").unlink()
    (bad / "summary.json").write_text(json.dumps(summary))
    _reseal(bad)
    assert main(["check", str(scen), str(bad)]) == 4
    assert "summary" in capsys.readouterr().err


def test_check_fails_on_overlapping_discs(run_dir, tmp_path, capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    R = _robot_rows(bad)
    t_last = R[-1, 0]
    last = np.flatnonzero(R[:, 0] == t_last)
    ab = np.loadtxt(bad / "abstraction.csv", delimiter=",", skiprows=1)
    centre = ab[-1, 1:3]
    p0 = R[last[0], 2:4]
    # robot 1 0.1 m from robot 0 towards the centre: still inside (the inner box is convex and
    # holds both points), but the discs (2 r = 0.3 m) overlap
    R[last[1], 2:4] = p0 + 0.1 * (centre - p0) / np.linalg.norm(centre - p0)
    _write_robot_rows(bad, R)
    summary = json.loads((bad / "summary.json").read_text())
    from corral import load_scenario

    measured = verify_run(load_scenario(scen), bad).extra["robots"]
    assert measured["min_robot_distance"] == pytest.approx(0.1, abs=1e-9)
    assert measured["robots_inside"] is True
    summary["min_robot_distance"] = measured["min_robot_distance"]
    (bad / "summary.json").write_text(json.dumps(summary))
    _reseal(bad)
    # spacing is a guarantee (docs/robots.md): an overlap is a violation, exit 4, naming them
    assert main(["check", str(scen), str(bad)]) == 4
    err = capsys.readouterr().err
    assert "robot_overlap" in err and "robots 0 and 1" in err and "0.1 m < 2 r = 0.3 m" in err
    # the untouched run passes
    assert main(["check", str(scen), str(out)]) == 0


def test_min_robot_distance_does_not_depend_on_row_order(run_dir):
    from corral import load_scenario
    from corral.verify import check_robots, read_run

    scen, out = run_dir
    rf = read_run(out)
    _, ordered = check_robots(load_scenario(scen), rf.t, rf.states, rf.robots)
    shuffled = rf.robots[np.random.default_rng(0).permutation(len(rf.robots))]
    _, measured = check_robots(load_scenario(scen), rf.t, rf.states, shuffled)
    assert measured["min_robot_distance"] == ordered["min_robot_distance"]
