"""Runs whose step sizes or time limit ask for unbounded work are refused before any work
(exit 2 naming the key), within seconds."""

from __future__ import annotations

import dataclasses
import time

import pytest

from corral.cli import main
from corral.control import build_feedback
from corral.errors import ScenarioError
from corral.limits import Limits
from corral.sim import simulate

from .conftest import control_dict
from .test_scenario_cli import write


@pytest.mark.parametrize("change, key", [
    ({"sample_dt": 1e-7}, "control.sample_dt"),
    ({"max_step": 1e-9}, "control.max_step"),
])
def test_tiny_steps_are_refused_before_simulating(small_feedback, change, key):
    scen, planned, fp = small_feedback
    fp2 = build_feedback(planned.plan, dataclasses.replace(fp.config, **change))
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError) as ei:
        simulate(fp2, scen.start.as_array(), cell=planned.plan.start_cell)
    assert ei.value.key == key and "limit" in str(ei.value)
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("max_time", [float("inf"), float("nan"), -1.0, 1e12])
def test_unbounded_max_time_is_refused(small_feedback, max_time):
    scen, planned, fp = small_feedback
    with pytest.raises(ScenarioError):
        simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell, max_time=max_time)


def test_limits_are_the_callers_to_raise(small_feedback):
    scen, planned, fp = small_feedback
    with pytest.raises(ScenarioError, match="samples"):
        simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell,
                 limits=Limits(max_run_samples=10))
    run = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell)
    assert run.reached_goal


def test_cli_run_with_a_tiny_sample_dt_exits_2_fast(tmp_path, capsys):
    path = write(tmp_path, control_dict(sample_dt=1e-7))
    t0 = time.perf_counter()
    rc = main(["run", str(path), "--out", str(tmp_path / "o"), "--no-robots", "--workers", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "control.sample_dt" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 60
    assert not (tmp_path / "o").exists()
