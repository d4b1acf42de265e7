"""The whole job in the library (issue 13): ``corral.plan`` and ``corral.run`` take a Scenario, a
path or a dict, return frozen typed results, and hold exactly what ``corral plan`` and
``corral run`` write (apart from the wall times, ``*_seconds``)."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np
import pytest

import corral
from corral import NoPathError, ScenarioError, scenario_from_dict
from corral.cli import main
from corral.cli.common import to_jsonable

from .conftest import EXAMPLES, small_dict
from .test_scenario_cli import write


def untimed(d: Any) -> Any:
    """``d`` as JSON would read it back, without the wall times (``*_seconds``, ``seconds``)."""
    def strip(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items()
                    if not (k.endswith("_seconds") or k == "seconds")}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x
    return strip(json.loads(json.dumps(to_jsonable(d))))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """SMALL as a Scenario, a path (str and Path) and a dict."""
    folder = tmp_path_factory.mktemp("lib")
    path = write(folder, small_dict())
    return {"scenario": scenario_from_dict(small_dict()), "str": str(path), "path": path,
            "dict": small_dict()}


def test_plan_takes_a_scenario_a_path_or_a_dict(inputs):
    results = {k: corral.plan(v, coverage_samples=200, seed=5) for k, v in inputs.items()}
    first = untimed(results["scenario"].plan_json)
    assert first["status"] == "ok" and first["seed"] == 5 and 0 < first["coverage"] <= 1
    for k, res in results.items():
        assert isinstance(res, corral.PlanResult), k
        assert res.ok and res.error is None and res.explanation is None, k
        assert untimed(res.plan_json) == first, k
        assert res.planned.plan is not None
        assert list(res.planned.plan.route) == [p["cell"] for p in first["path"]]


def test_run_takes_a_scenario_a_path_or_a_dict(inputs):
    results = {k: corral.run(v, seed=3) for k, v in inputs.items()}
    ref = results["scenario"]
    assert ref.ok and ref.reached_goal and ref.robots is not None
    assert ref.summary["seed"] == 3 and ref.plan_json["seed"] == 3
    for k, res in results.items():
        assert isinstance(res, corral.RunResult), k
        assert untimed(res.summary) == untimed(ref.summary), k
        assert untimed(res.plan_json) == untimed(ref.plan_json), k
        np.testing.assert_array_equal(res.run.states, ref.run.states)
        np.testing.assert_array_equal(res.robots.positions, ref.robots.positions)


@pytest.mark.parametrize("extra,kwargs", [
    ([], {}),
    (["--no-robots", "--no-blend", "--speed", "0.7", "--seed", "9"],
     {"robots": False, "blend": False, "speed": 0.7, "seed": 9}),
    (["--controller", "voronoi", "--max-time", "3"],
     {"controller": "voronoi", "max_time": 3.0}),
])
def test_run_result_is_what_the_cli_writes(inputs, tmp_path, extra, kwargs):
    out = tmp_path / "out"
    code = main(["-q", "run", str(inputs["path"]), "--out", str(out), "--no-figures", *extra])
    res = corral.run(inputs["path"], **kwargs)
    assert code == (0 if res.ok else 1)
    assert untimed(res.summary) == untimed(json.loads((out / "summary.json").read_text()))
    assert untimed(res.plan_json) == untimed(json.loads((out / "plan.json").read_text()))
    assert (out / "robots.csv").exists() == (res.robots is not None)
    if "max_time" in kwargs:
        assert not res.reached_goal and not res.ok and res.summary["max_time"] == 3.0


def test_plan_result_is_what_the_cli_writes(inputs, tmp_path):
    out = tmp_path / "out"
    assert main(["-q", "plan", str(inputs["path"]), "--out", str(out), "--no-figures",
                 "--coverage-samples", "150", "--seed", "4"]) == 0
    res = corral.plan(inputs["path"], coverage_samples=150, seed=4)
    assert untimed(res.plan_json) == untimed(json.loads((out / "plan.json").read_text()))


@pytest.mark.parametrize("flags,kwargs", [
    (["--cspace", "{f}"], {"cspace_file": "{f}"}),
    (["--cspace", "{f}", "--no-certify"], {"cspace_file": "{f}", "certify": False}),
    (["--lazy"], {"lazy": True}),
])
def test_build_options_are_the_cli_options(inputs, tmp_path, flags, kwargs):
    f = tmp_path / "cs.npz"
    if "cspace_file" in kwargs:
        assert main(["-q", "build", str(inputs["path"]), "--out", str(f)]) == 0
    flags = [x.format(f=f) for x in flags]
    kwargs = {k: v.format(f=f) if isinstance(v, str) else v for k, v in kwargs.items()}
    out = tmp_path / "out"
    code = main(["-q", "run", str(inputs["path"]), "--out", str(out), "--no-figures", *flags])
    res = corral.run(inputs["dict"], **kwargs)
    assert code == 0 and res.ok
    written = json.loads((out / "plan.json").read_text())
    assert untimed(res.plan_json) == untimed(written)
    assert untimed(res.summary) == untimed(json.loads((out / "summary.json").read_text()))
    assert ("lazy" in written) == ("lazy" in kwargs)
    assert written["cspace_file"] == kwargs.get("cspace_file")


def test_run_reuses_a_plan(inputs):
    p = corral.plan(inputs["scenario"])
    r = corral.run(p, seed=2)
    assert r.planned is p.planned and r.scenario is inputs["scenario"]
    again = corral.run(p.planned, seed=2)
    assert untimed(again.summary) == untimed(r.summary)
    assert untimed(corral.run(inputs["dict"], seed=2).summary) == untimed(r.summary)


def test_no_path_is_a_result_with_its_explanation(tmp_path):
    blocked = EXAMPLES / "blocked.toml"
    res = corral.plan(blocked)
    assert not res.ok and isinstance(res.error, NoPathError)
    assert res.explanation is not None
    assert res.plan_json["status"] == "no_path"
    assert res.plan_json["explanation"] == res.explanation.to_dict()
    out = tmp_path / "out"
    assert main(["-q", "plan", str(blocked), "--out", str(out), "--no-figures",
                 "--coverage-samples", "0"]) == 3
    assert untimed(res.plan_json) == untimed(json.loads((out / "plan.json").read_text()))
    assert "explanation" not in corral.plan(blocked, explain=False).plan_json
    with pytest.raises(NoPathError):
        corral.plan(blocked, raise_on_no_path=True)
    with pytest.raises(NoPathError):
        corral.run(blocked)
    with pytest.raises(NoPathError):
        corral.run(res)


def test_results_are_frozen(inputs):
    p = corral.plan(inputs["scenario"])
    r = corral.run(p, robots=False)
    assert r.robots is None and "robots_inside" not in r.summary
    for obj, name in [(p, "planned"), (p, "plan_json"), (r, "summary"), (r, "report")]:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(obj, name, None)


@pytest.mark.parametrize("call,needle", [
    (lambda s: corral.plan(s, seed=-1), "seed"),
    (lambda s: corral.plan(s, seed=1.5), "seed"),
    (lambda s: corral.plan(s, coverage_samples=10**9), "coverage_samples"),
    (lambda s: corral.run(s, speed=0), "speed"),
    (lambda s: corral.run(s, max_time=float("nan")), "max_time"),
    (lambda s: corral.run(s, controller="teleport"), "controller"),
    (lambda s: corral.run(42), "scenario"),
    (lambda s: corral.plan(["a"]), "scenario"),
])
def test_bad_arguments_are_scenario_errors_before_planning(inputs, monkeypatch, call, needle):
    import corral.jobs

    def no_planning(*a, **k):
        raise AssertionError("planned before the arguments were checked")

    monkeypatch.setattr(corral.jobs, "plan_scenario", no_planning)
    with pytest.raises(ScenarioError, match=needle):
        call(inputs["scenario"])


def test_bad_control_table_fails_before_planning(monkeypatch):
    import corral.jobs

    monkeypatch.setattr(corral.jobs, "plan_scenario", lambda *a, **k: pytest.fail("planned"))
    with pytest.raises(ScenarioError, match="control.nope"):
        corral.run(small_dict(control={"nope": 1}))


def test_the_functions_are_not_shadowed_by_a_module():
    """``corral.plan``/``corral.run`` stay the functions once their module is imported (a module
    ``corral/run.py`` would replace the attribute on import)."""
    import corral.jobs

    assert corral.plan is corral.jobs.plan and corral.run is corral.jobs.run
    assert {"plan", "run", "PlanResult", "RunResult"} <= set(dir(corral))
    assert {"plan", "run"} <= set(corral.__all__)
