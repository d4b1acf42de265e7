"""Strict scenarios and bounded work (issue 14, parts 1 and 2).

Every unknown key or table is refused naming it and the nearest valid key, ``[control]``
included, at load (so ``corral plan`` refuses what ``corral run`` would); the shipped JSON Schema
has exactly the loader's keys and every documented key; and hostile inputs (outside the scene,
tiny slices, huge polygons, huge integers, non-UTF-8, deep nesting, huge files) end in exit 2
within seconds and under 1 GiB of address space.
"""

from __future__ import annotations

import copy
import importlib.resources
import json
import math
import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from corral import ScenarioError, load_scenario, scenario_from_dict
from corral.cli import main
from corral.limits import DEFAULT_LIMITS, Limits
from corral.scenario import SCENARIO_KEYS
from corral.tolerance import DEFAULT_TOL

from .conftest import EXAMPLES, ROOT, small_dict
from .test_scenario_cli import toml_of

DOCS = ROOT / "docs"
DATA = ROOT / "tests" / "data"


def schema() -> dict:
    return json.loads((importlib.resources.files("corral") / "scenario.schema.json").read_text())


def write(tmp_path: Path, d, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(toml_of(d))
    return p


def plan_cli(path: Path, tmp_path: Path, capsys) -> tuple[int, str]:
    out = tmp_path / "out"
    code = main(["-q", "plan", str(path), "--out", str(out), "--no-figures",
                 "--coverage-samples", "0"])
    err = capsys.readouterr().err
    if code == 2:
        assert not out.exists(), "nothing is written on a refused input"
    return code, err


# --------------------------------------------------------------------------------------------
# 1. strict scenarios


UNKNOWN = {
    # mutation, the dotted key named, the suggestion
    "workspace_clearence": (lambda d: d["workspace"].update(clearence=0.05),
                            "workspace.clearence", "did you mean `clearance`?"),
    "start_theta": (lambda d: d["start"].update(theta=0.5), "start.theta",
                    "did you mean `theta_deg`"),
    "costs_rotaton": (lambda d: d["costs"].update(rotaton=2.0), "costs.rotaton",
                      "did you mean `rotation`?"),
    "group_robot": (lambda d: d["group"].update(robot=4), "group.robot",
                    "did you mean `robots`?"),
    "abstraction_slice": (lambda d: d["abstraction"].update(slice_dg=10), "abstraction.slice_dg",
                          "did you mean `slice_deg`?"),
    "table_contorl": (lambda d: d.update(contorl={"speed": 0.3}), "contorl",
                      "unknown table; did you mean `control`?"),
    "table_unrelated": (lambda d: d.update(weather={"rain": 1}), "weather",
                        "unknown table; expected one of: name, workspace"),
    "top_key_nmae": (lambda d: d.update(nmae="x"), "nmae", "unknown key; did you mean `name`?"),
    "control_sped": (lambda d: d.update(control={"sped": 0.3}), "control.sped",
                     "did you mean `speed`?"),
    "resolution_without_map": (lambda d: d["workspace"].update(resolution=0.5),
                               "workspace.resolution", "only read with `map`"),
}


@pytest.mark.parametrize("case", sorted(UNKNOWN))
def test_unknown_keys_and_tables_are_refused_by_plan_naming_the_nearest_key(
        case, tmp_path, capsys):
    d = small_dict()
    mutate, key, hint = UNKNOWN[case]
    mutate(d)
    p = write(tmp_path, d)
    code, err = plan_cli(p, tmp_path, capsys)
    assert code == 2, err
    assert f"[{key}]" in err and hint in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert ei.value.key == key and ei.value.source == str(p)


def test_issue_message_verbatim():
    d = small_dict()
    d["workspace"]["clearence"] = 0.05
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.message == "`clearence`: unknown key in [workspace]; did you mean `clearance`?"


@pytest.mark.parametrize("bad,key", [({"speed": -1.0}, "control.speed"),
                                     ({"limit": "box"}, "control.limit"),
                                     ({"blend": 1}, "control.blend"),
                                     ({"eps_fraction": 1.5}, "control.eps_fraction")])
def test_control_values_are_checked_at_load(bad, key, tmp_path, capsys):
    """``corral plan`` (which never builds a controller) refuses a bad [control] value."""
    p = write(tmp_path, small_dict(control=bad))
    code, err = plan_cli(p, tmp_path, capsys)
    assert code == 2 and f"[{key}]" in err, err


def test_control_config_still_works_for_its_callers():
    from corral.control import ControlConfig, control_config

    scen = scenario_from_dict(small_dict(control={"speed": 0.3, "limit": "axis"}))
    cfg = control_config(scen, blend=False)
    assert (cfg.speed, cfg.limit, cfg.blend, cfg.theta_scale) == (0.3, "axis", False, 1.0)
    with pytest.raises(ScenarioError) as ei:
        ControlConfig(max_step=0.0)
    assert ei.value.key == "control.max_step"
    # a Scenario built by hand with a raw [control] table is checked when it is read
    with pytest.raises(ScenarioError) as ei:
        control_config(scen.with_(raw={"control": {"gian": 2.0}}))
    assert ei.value.key == "control.gian" and "did you mean `gain`?" in ei.value.message


def test_a_given_tol_is_kept_on_the_scenario():
    tol = DEFAULT_TOL.scaled(3.0)
    sc = scenario_from_dict(small_dict(), tol=tol)
    assert sc.tol == tol and sc.tolerance == tol
    default = scenario_from_dict(small_dict())
    assert default.tol != tol and default.tolerance is None
    assert sc.cspace_hash != default.cspace_hash
    assert sc.with_(name="x").tol == tol


# --------------------------------------------------------------------------------------------
# the JSON Schema: shipped, valid, and the same keys as the loader and the docs


def schema_keys(s: dict) -> dict[str, set[str]]:
    """{table: keys} of the schema ("" for the top level)."""
    props = s["properties"]
    out = {"": set(props)}
    for t, v in props.items():
        if "$ref" in v:
            v = s["$defs"][v["$ref"].rsplit("/", 1)[1]]
        if v.get("type") == "object":
            out[t] = set(v["properties"])
    return out


def test_schema_is_package_data_and_valid():
    jsonschema = pytest.importorskip("jsonschema")
    s = schema()
    jsonschema.Draft202012Validator.check_schema(s)
    text = (ROOT / "pyproject.toml").read_text()
    pkg = tomllib.loads(text)["tool"]["setuptools"]["package-data"]["corral"]
    assert "scenario.schema.json" in pkg
    assert any(r.startswith("jsonschema") for r in
               tomllib.loads(text)["project"]["optional-dependencies"]["test"])


def test_loader_keys_equal_the_schemas():
    assert {t: set(k) for t, k in SCENARIO_KEYS.items()} == schema_keys(schema())


SCENARIO_FILES = sorted(EXAMPLES.glob("*.toml")) + [DATA / "golden.toml"]


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_examples_validate_against_the_schema(path):
    jsonschema = pytest.importorskip("jsonschema")
    data = tomllib.loads(path.read_text())
    jsonschema.Draft202012Validator(schema()).validate(data)
    load_scenario(path)  # and the loader accepts them


def test_schema_refuses_what_the_loader_refuses():
    jsonschema = pytest.importorskip("jsonschema")
    v = jsonschema.Draft202012Validator(schema())
    for case in sorted(UNKNOWN):
        if case == "resolution_without_map":
            continue  # dependentRequired: covered below
        d = small_dict()
        UNKNOWN[case][0](d)
        assert not v.is_valid(d), case
    d = small_dict()
    d["workspace"]["resolution"] = 0.5
    assert not v.is_valid(d)
    assert v.is_valid(small_dict())


def doc_blocks() -> list[tuple[str, dict]]:
    """Every ```toml block of the scenario docs, parsed (robots.md has none today)."""
    out = []
    for name in ("scenario.md", "maps.md", "control.md", "robots.md"):
        text = (DOCS / name).read_text()
        for block in re.findall(r"```toml\n(.*?)```", text, flags=re.S):
            out.append((name, tomllib.loads(block)))
    return out


def control_doc_keys() -> set[str]:
    """The keys of the `[control]` table in docs/control.md (first column of its table)."""
    text = (DOCS / "control.md").read_text()
    section = text.split("## The `[control]` table", 1)[1].split("\n## ", 1)[0]
    keys: set[str] = set()
    for line in section.splitlines():
        if line.startswith("| `"):
            keys |= set(re.findall(r"`([a-z_]+)`", line.split("|")[1]))
    return keys


def test_documented_keys_equal_the_schemas():
    sk = schema_keys(schema())
    documented: dict[str, set[str]] = {t: set() for t in sk}
    blocks = doc_blocks()
    assert blocks, "no TOML blocks found"
    for name, d in blocks:
        for k, v in d.items():
            assert k in sk[""], f"{name}: unknown top-level key {k!r}"
            documented[""].add(k)
            if isinstance(v, dict):
                assert set(v) <= sk[k], f"{name}: [{k}] documents {set(v) - sk[k]}"
                documented[k] |= set(v)
    ck = control_doc_keys()
    assert ck and ck <= sk["control"], ck - sk["control"]
    documented["control"] |= ck
    documented[""].add("control")
    assert documented == sk, {t: sk[t] - documented[t] for t in sk}


def test_the_full_block_of_docs_scenario_md_is_a_valid_scenario():
    jsonschema = pytest.importorskip("jsonschema")
    text = (DOCS / "scenario.md").read_text()
    block = tomllib.loads(re.findall(r"```toml\n(.*?)```", text, flags=re.S)[0])
    jsonschema.Draft202012Validator(schema()).validate(block)
    scenario_from_dict(block)


def wrong_value(table: str, key: str):
    return 3 if table == "" and key != "name" else {"wrong": "type"}


@pytest.mark.parametrize("table,key", sorted(
    (t, k) for t, ks in SCENARIO_KEYS.items() for k in ks))
def test_every_schema_key_is_read_and_checked_by_the_loader(table, key):
    """A wrong value under each key of the format is refused naming that key: the loader reads
    every key the schema has (and, by test_loader_keys_equal_the_schemas, no other)."""
    d = small_dict()
    base = None
    if key in ("resolution", "origin"):  # read with a Moving AI map
        d["workspace"] = {"map": "golden.map", "clearance": 0.05}
        base = DATA
    if table == "":
        d[key] = wrong_value(table, key)
    else:
        d.setdefault(table, {})[key] = wrong_value(table, key)
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, base_dir=base)
    want = f"{table}.{key}" if table else key
    assert ei.value.key is not None and ei.value.key.startswith(want), (ei.value.key, str(ei.value))


# --------------------------------------------------------------------------------------------
# 2. bounded work for any input: a subprocess under a 1 GiB address-space limit


HOSTILE_RUNNER = r"""
import json, resource, sys, time
resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
from corral.cli import main
import contextlib, io
out = []
for path in json.loads(sys.argv[1]):
    err = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(err):
        code = main(["-q", "plan", path, "--out", path + ".out", "--no-figures",
                     "--coverage-samples", "0"])
    out.append({"path": path, "code": code, "err": err.getvalue(),
                "seconds": time.perf_counter() - t0})
print(json.dumps(out))
"""


def _hostile_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    """{case: (file, text the one-line error must hold)}."""
    files: dict[str, tuple[Path, str]] = {}

    def add(case: str, text: str | bytes, needle: str) -> None:
        p = tmp / f"{case}.toml"
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)
        files[case] = (p, needle)

    def mutated(f) -> str:
        d = small_dict()
        f(d)
        return toml_of(d)

    base = toml_of(small_dict())
    add("start_x_1000", mutated(lambda d: (d["start"].update(x=1000.0),
                                            d["goal"].update(x=1000.0))), "[start.x]")
    add("start_x_1e308", mutated(lambda d: (d["start"].update(x=1e308),
                                             d["goal"].update(x=1e308))), "[start.x]")
    add("goal_y_outside", mutated(lambda d: d["goal"].update(y=-50.0)), "[goal.y]")
    add("slice_1e-8", mutated(lambda d: d["abstraction"].update(slice_deg=1e-8,
                                                                slice_offset_deg=0.0)),
        "[abstraction.slice_deg]")
    ring = [[8 + 0.5 * math.cos(a), 4.5 + 0.5 * math.sin(a)]
            for a in np.linspace(0, 2 * math.pi, 10_000, endpoint=False)]
    add("obstacle_1e4_vertices", mutated(lambda d: d["workspace"]["obstacles"].append(ring)),
        "[workspace.obstacles[2]]")
    add("robots_2_63", mutated(lambda d: d["group"].update(robots=2**63 - 1)), "[group.robots]")
    add("robots_1e5", mutated(lambda d: d["group"].update(robots=100_000)), "[group.robots]")
    add("int_400_digits", base.replace("x = 2.5", "x = " + "1234567890" * 40, 1), "[start.x]")
    add("int_5000_digits", base.replace("x = 2.5", "x = " + "1234567890" * 500, 1),
        "not valid TOML")
    add("not_utf8", base.encode() + b"# caf\xe9\n", "not UTF-8")
    add("nested_100", base + "[control]\nspeed = " + "[" * 100 + "]" * 100 + "\n",
        "nested more than")
    add("nested_100000", base + "x = " + "[" * 100_000 + "]" * 100_000 + "\n",
        "nested too deeply")
    add("clearance_1e9", mutated(lambda d: d["workspace"].update(clearance=1e9)),
        "[workspace.clearance]")
    add("width_1e12", mutated(lambda d: d["abstraction"].update(width=[2.1, 1e12])),
        "[abstraction.width]")
    add("too_big_file", base + ("#" * 1023 + "\n") * (9 * 1024), "Limits.max_scenario_bytes")
    fifo = tmp / "fifo.toml"  # opening it for reading would wait for a writer forever
    os.mkfifo(fifo)
    files["fifo"] = (fifo, "not a regular file")
    return files


def test_hostile_inputs_exit_2_within_seconds_under_1_gib(tmp_path):
    files = _hostile_files(tmp_path)
    paths = [str(p) for p, _ in files.values()]
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", HOSTILE_RUNNER, json.dumps(paths)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    results = {Path(x["path"]).stem: x for x in json.loads(r.stdout.strip().splitlines()[-1])}
    bad = []
    for case, (p, needle) in files.items():
        x = results[case]
        ok = (x["code"] == 2 and needle in x["err"] and "Traceback" not in x["err"]
              and len(x["err"].strip().splitlines()) == 1 and x["seconds"] < 20
              and not Path(str(p) + ".out").exists())
        if not ok:
            bad.append((case, x["code"], round(x["seconds"], 2), x["err"][-300:]))
    assert not bad, bad
    assert time.perf_counter() - t0 < 200


def test_dict_input_counts_are_bounded_before_any_polygon_is_read():
    """Obstacles, districts, vertices per polygon and in total, nesting: refused at once."""
    tri = [[1, 1], [2, 1], [1, 2]]
    cases = {
        "workspace.obstacles": small_dict(workspace={
            "obstacles": [tri] * (DEFAULT_LIMITS.max_obstacles + 1)}),
        "workspace.districts": small_dict(workspace={
            "districts": [tri] * (DEFAULT_LIMITS.max_districts + 1)}),
        "workspace.obstacles[0]": small_dict(workspace={
            "obstacles": [np.zeros((10**6, 2))]}),
        "workspace.boundary": small_dict(workspace={
            "boundary": np.zeros((DEFAULT_LIMITS.max_polygon_vertices + 1, 2))}),
    }
    for key, d in cases.items():
        t0 = time.perf_counter()
        with pytest.raises(ScenarioError) as ei:
            scenario_from_dict(d)
        assert ei.value.key == key, (key, str(ei.value))
        assert "Limits.max_" in ei.value.message
        assert time.perf_counter() - t0 < 2.0, key
    # in total: many polygons each within the per-polygon bound
    lim = Limits(max_total_vertices=1000)
    circle = [[8 + 0.3 * math.cos(a), 4.5 + 0.3 * math.sin(a)]
              for a in np.linspace(0, 2 * math.pi, 300, endpoint=False)]
    d = small_dict(workspace={"obstacles": [copy.deepcopy(circle) for _ in range(4)]})
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, limits=lim)
    assert ei.value.key == "workspace.obstacles[3]" and "max_total_vertices" in ei.value.message
    deep: list = []
    for _ in range(DEFAULT_LIMITS.max_nesting + 5):
        deep = [deep]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(small_dict(control={"speed": deep}))
    assert "Limits.max_nesting" in ei.value.message


def test_limits_are_a_parameter():
    d = small_dict()
    d["group"]["robots"] = 50
    scenario_from_dict(d)
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, limits=Limits(max_robots=10))
    assert ei.value.key == "group.robots"
    d = small_dict()
    d["abstraction"].update(slice_deg=10, slice_offset_deg=-5)
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, limits=Limits(min_slice_deg=15.0))
    assert ei.value.key == "abstraction.slice_deg"


def test_huge_integers_are_a_clean_error_not_overflow():
    for where, key in ((("start", "x"), "start.x"), (("workspace", "clearance"),
                                                     "workspace.clearance"),
                       (("abstraction", "slice_deg"), "abstraction.slice_deg")):
        d = small_dict()
        d[where[0]][where[1]] = 10**400
        with pytest.raises(ScenarioError) as ei:
            scenario_from_dict(d)
        assert ei.value.key == key and "digits" in ei.value.message
    d = small_dict()
    d["workspace"]["obstacles"][0][0] = [10**400, 0]
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d)
    assert ei.value.key == "workspace.obstacles[0]"
