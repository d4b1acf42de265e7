"""``corral check`` against forged, stale and hostile run folders (corral issue 14, part 3).

Every forgery starts from a real small run (tests/test_check.py's fixture) and, unless the test
is about the manifest itself, re-seals ``manifest.json`` afterwards: the forger is assumed to
rewrite the manifest too, so the check has to catch the forged *content*. Tests that could eat
the machine on a regression run in a subprocess under ``RLIMIT_AS`` and a timeout.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from corral import load_scenario, scenario_from_dict
from corral.cli import main
from corral.geometry.rect import clearance
from corral.verify import check_trajectory, write_manifest
from tests.conftest import small_dict
from tests.test_check import _copy, _rows, _toml, _write_rows, run_dir  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
GiB = 2**30


def _reseal(d: Path) -> None:
    write_manifest(d, command="run")


def _edit_json(d: Path, file: str, **changes) -> dict:
    data = json.loads((d / file).read_text())
    data.update(changes)
    (d / file).write_text(json.dumps(data))
    _reseal(d)
    return data


def _check(scen: Path, d: Path, *extra: str) -> int:
    return main(["check", str(scen), str(d), *extra])


def _bounded(code: str, *, gib: float = 2.0, timeout: float = 120.0):
    """Run ``code`` in a fresh interpreter with its address space capped at ``gib`` GiB."""
    pre = textwrap.dedent(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_AS, ({int(gib * GiB)}, {int(gib * GiB)}))
        sys.path.insert(0, {str(ROOT)!r})
    """)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", pre + textwrap.dedent(code)], capture_output=True,
                       text=True, timeout=timeout, cwd=ROOT)
    return p, time.perf_counter() - t0


# ---- angles --------------------------------------------------------------------------------

THETA_90 = 1.0000000000000058e17  # a real angle: ≡ 90.05° (sin and cos reduce it exactly)


def test_an_unreduced_theta_is_the_angle_it_is(run_dir, tmp_path, capsys):  # noqa: F811
    scen, out = run_dir
    sc = load_scenario(scen)
    assert abs(math.degrees(math.atan2(math.sin(THETA_90), math.cos(THETA_90))) - 90) < 0.1
    rows = _rows(out)
    S = np.array([[float(v) for v in r[1:6]] for r in rows[1:]])
    turned = S.copy()
    turned[:, 2] = THETA_90
    # a sample whose rectangle, turned by 90°, hits something while the sample itself is clear
    hit = np.flatnonzero(clearance(turned, sc.workspace.blocked) < sc.workspace.clearance)
    assert len(hit), "the small run always has a sample that cannot turn by 90°"
    i = int(hit[len(hit) // 2]) + 1
    bad = _copy(out, tmp_path / "bad")
    rows[i][3] = repr(THETA_90)
    _write_rows(bad, rows)
    assert _check(scen, bad) == 4
    err = capsys.readouterr().err
    assert "collision" in err or "clearance" in err
    assert "θ changes by" in err  # the jump of 10¹⁷ rad between two samples is reported too


# ---- the boundary at any distance -----------------------------------------------------------

def test_a_run_far_outside_the_boundary_is_not_ok():
    sc = scenario_from_dict(small_dict())
    S = np.array([[1e4, 1e4, 0.0, 3.0, 3.0], [1e4, 1e4 + 0.01, 0.0, 3.0, 3.0]])
    rep = check_trajectory(sc, [0.0, 0.05], S)
    assert not rep.ok
    v = rep.violations[0]
    assert v.kind == "collision" and v.where == "boundary"
    assert rep.min_clearance == 0.0


def test_a_sample_far_outside_in_a_run_is_reported_without_densifying(run_dir, tmp_path):  # noqa: F811
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = _rows(bad)
    rows[20][1] = "1e12"  # 10¹² m away: the old check wanted 10¹⁴ dense samples
    _write_rows(bad, rows)
    p, secs = _bounded(f"""
        from corral.cli import main
        sys.exit(main(["check", {str(scen)!r}, {str(bad)!r}]))
    """)
    assert p.returncode == 4, p.stderr
    assert "boundary" in p.stderr and "Traceback" not in p.stderr
    assert secs < 60


# ---- claims of summary.json and plan.json ---------------------------------------------------

def _robots_drop(d: Path, robot: int | None = None, time_index: int | None = None) -> None:
    from tests.test_check import _robot_rows, _write_robot_rows

    R = _robot_rows(d)
    if robot is not None:
        R = R[R[:, 1] != robot]
        R[R[:, 1] > robot, 1] -= 1
    if time_index is not None:
        R = R[R[:, 0] != np.unique(R[:, 0])[time_index]]
    _write_robot_rows(d, R)


FORGERIES = {
    "min_clearance": lambda d, s, p: _edit_json(d, "summary.json",
                                                min_clearance=s["min_clearance"] + 0.01),
    "certified_min_clearance": lambda d, s, p: _edit_json(
        d, "summary.json", certified_min_clearance=s["certified_min_clearance"] + 0.002),
    "duration": lambda d, s, p: _edit_json(d, "summary.json", duration=s["duration"] + 1.0),
    "reached_goal": lambda d, s, p: _edit_json(d, "summary.json", reached_goal=False,
                                               stop_reason="max_time"),
    "samples": lambda d, s, p: _edit_json(d, "summary.json", samples=s["samples"] + 1),
    "required_clearance": lambda d, s, p: _edit_json(d, "summary.json", required_clearance=0.0),
    "robots": lambda d, s, p: _edit_json(d, "summary.json", robots=8),
    "robot_missing": lambda d, s, p: (_robots_drop(d, robot=8),
                                      _edit_json(d, "summary.json", robots=8)),
    "robots_at_a_time_missing": lambda d, s, p: _robots_drop(d, time_index=100),
    "name": lambda d, s, p: _edit_json(d, "summary.json", name="other"),
    "transitions": lambda d, s, p: _edit_json(d, "summary.json",
                                              transitions=s["transitions"][:-1]),
    "time_bound": lambda d, s, p: _edit_json(d, "summary.json", time_bound=1.0),
    "no_path": lambda d, s, p: _edit_json(d, "plan.json", path=[], status="no_path"),
    "cspace_hash": lambda d, s, p: _edit_json(d, "plan.json", cspace_hash="0" * 64),
    "control": lambda d, s, p: _edit_json(d, "plan.json",
                                          control={**p["control"], "goal_tolerance": 1.0}),
    "rotations": lambda d, s, p: _edit_json(d, "plan.json", rotations=3),
    "seed": lambda d, s, p: _edit_json(d, "plan.json", seed=7),
}


@pytest.mark.parametrize("claim", sorted(FORGERIES))
def test_every_claim_is_rederived(run_dir, tmp_path, claim, capsys):  # noqa: F811
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    s = json.loads((bad / "summary.json").read_text())
    p = json.loads((bad / "plan.json").read_text())
    FORGERIES[claim](bad, s, p)
    assert _check(scen, bad) == 4
    err = capsys.readouterr().err
    assert "violation:" in err and "Traceback" not in err


def test_claims_that_cannot_be_checked_are_listed(run_dir, tmp_path, capsys):  # noqa: F811
    scen, out = run_dir
    ok = _copy(out, tmp_path / "ok")
    _edit_json(ok, "summary.json", certified_safe=True)
    assert _check(scen, ok) == 0
    err = capsys.readouterr().err
    assert "summary.json:certified_safe" in err  # unknown: listed, not trusted
    assert "summary.json:sim_seconds" in err  # known but not re-derivable: listed


# ---- memory and size bounds -----------------------------------------------------------------

def test_a_huge_width_is_a_shape_violation_in_bounded_memory(run_dir, tmp_path):  # noqa: F811
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = _rows(bad)
    rows[30][4] = "1e7"  # w = 10⁷ m: the old dense count took 24 GB
    _write_rows(bad, rows)
    p, secs = _bounded(f"""
        from corral.cli import main
        sys.exit(main(["check", {str(scen)!r}, {str(bad)!r}]))
    """)
    assert p.returncode == 4, p.stderr
    assert "shape" in p.stderr and "Traceback" not in p.stderr
    assert secs < 60


def test_a_huge_run_file_is_refused_by_size_before_reading(run_dir, tmp_path):  # noqa: F811
    from corral.limits import DEFAULT_LIMITS

    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    rows = (bad / "abstraction.csv").read_bytes().split(b"\n", 1)[1]
    target = DEFAULT_LIMITS.max_input_bytes + 1
    with (bad / "abstraction.csv").open("ab") as fh:
        while fh.tell() < target:
            fh.write(rows)
    _reseal(bad)
    try:
        p, secs = _bounded(f"""
            from corral.cli import main
            sys.exit(main(["check", {str(scen)!r}, {str(bad)!r}]))
        """, gib=1.0)
    finally:
        (bad / "abstraction.csv").unlink()  # 256 MiB: not kept among pytest's tmp folders
    assert p.returncode == 2, p.stderr
    assert "max_input_bytes" in p.stderr and "Traceback" not in p.stderr
    assert secs < 30


def test_a_check_needing_too_many_dense_samples_is_refused(run_dir):  # noqa: F811
    """--max-dt 1e-9 asks for 5·10¹⁰ dense samples: refused by Limits.max_samples, exit 2."""
    scen, out = run_dir
    p, secs = _bounded(f"""
        from corral.cli import main
        sys.exit(main(["check", {str(scen)!r}, {str(out)!r}, "--max-dt", "1e-9"]))
    """)
    assert p.returncode == 2, p.stderr
    assert "max_samples" in p.stderr and "Traceback" not in p.stderr
    assert secs < 30


# ---- options and [control] sample_dt --------------------------------------------------------

@pytest.mark.parametrize("value", ["0", "-0.01", "nan", "inf"])
def test_max_dt_must_be_a_finite_positive_number(run_dir, value, capsys):  # noqa: F811
    scen, out = run_dir
    with pytest.raises(SystemExit) as exc:
        _check(scen, out, "--max-dt", value)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--max-dt" in err and "Traceback" not in err


def test_the_sample_gap_follows_control_sample_dt(tmp_path):
    scen = _toml(small_dict(control={"sample_dt": 0.1}), tmp_path / "s.toml")
    out = tmp_path / "out"
    assert main(["-q", "run", str(scen), "--out", str(out), "--no-robots"]) == 0
    assert _check(scen, out) == 0


# ---- stale outputs and the manifest ---------------------------------------------------------

def test_a_rerun_replaces_the_folder_whole(tmp_path):
    scen = _toml(small_dict(), tmp_path / "s.toml")
    out = tmp_path / "out"
    assert main(["-q", "run", str(scen), "--out", str(out), "--frames", "2"]) == 0
    assert (out / "robots.csv").exists()
    assert main(["-q", "run", str(scen), "--out", str(out), "--no-robots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["abstraction.csv", "manifest.json",
                                                     "plan.json", "summary.json"]
    assert _check(scen, out) == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
    man = json.loads((out / "manifest.json").read_text())
    assert man["complete"] is True and man["command"] == "run"
    assert man["scenario"]["cspace_hash"] == load_scenario(scen).cspace_hash
    assert set(man["files"]) == {"abstraction.csv", "plan.json", "summary.json"}


def test_a_foreign_folder_is_refused_and_left_alone(tmp_path, capsys):
    scen = _toml(small_dict(), tmp_path / "s.toml")
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["-q", "run", str(scen), "--out", str(out), "--no-robots"]) == 2
    assert "corral did not write" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert main(["-q", "plan", str(scen), "--out", str(out), "--no-figures",
                 "--coverage-samples", "0"]) == 2
    assert (out / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize("damage", ["missing", "incomplete", "absent", "unlisted", "digest",
                                    "plan_folder"])
def test_check_refuses_a_folder_whose_manifest_does_not_match(run_dir, tmp_path, damage,  # noqa: F811
                                                              capsys):
    scen, out = run_dir
    bad = _copy(out, tmp_path / "bad")
    if damage == "missing":
        (bad / "manifest.json").unlink(missing_ok=True)
    elif damage == "incomplete":
        man = json.loads((bad / "manifest.json").read_text())
        man["complete"] = False
        (bad / "manifest.json").write_text(json.dumps(man))
    elif damage == "absent":
        (bad / "robots.csv").unlink()
    elif damage == "unlisted":
        (bad / "robots-old.csv").write_bytes((bad / "robots.csv").read_bytes())
    elif damage == "digest":
        s = json.loads((bad / "summary.json").read_text())
        s["min_clearance"] = round(s["min_clearance"], 3)  # same claim, other bytes
        (bad / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    else:
        man = json.loads((bad / "manifest.json").read_text())
        man["command"] = "plan"
        (bad / "manifest.json").write_text(json.dumps(man))
    assert _check(scen, bad) == 2
    err = capsys.readouterr().err
    assert "manifest" in err and "Traceback" not in err


def _hidden(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if p.name.startswith(".out.")]


@pytest.mark.parametrize("existing", [False, True])
def test_sigterm_leaves_no_temporary_folder_and_no_half_written_out(tmp_path, existing):
    scen = _toml(small_dict(), tmp_path / "s.toml")
    out = tmp_path / "out"
    if existing:  # an earlier complete run must survive the interrupted one
        assert main(["-q", "run", str(scen), "--out", str(out), "--no-robots"]) == 0
        before = (out / "manifest.json").read_bytes()
    cmd = [sys.executable, "-m", "corral", "-q", "run", str(scen), "--out", str(out),
           "--frames", "400"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    try:
        deadline = time.monotonic() + 60
        # wait until the run writes its figures (its CSV and JSON files are already there)
        while time.monotonic() < deadline and not any(
                (tmp_path / h / "summary.json").exists() for h in _hidden(tmp_path)):
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        assert _hidden(tmp_path), "the run never started writing"
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0
    assert b"Traceback" not in err
    assert _hidden(tmp_path) == []
    if existing:
        assert (out / "manifest.json").read_bytes() == before
        assert _check(scen, out) == 0
    else:
        assert not out.exists()
