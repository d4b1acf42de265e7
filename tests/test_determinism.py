"""Determinism: the same scenario gives the same outputs (timing fields aside) on every run and
with any ``--workers`` count; randomness comes only from ``--seed``, which is written out."""

from __future__ import annotations

import argparse
import json
import random

import numpy as np
import pytest

from corral import scenario_from_dict
from corral.cli import build_parser, main
from corral.cspace import build_cspace
from corral.planning import build_graph
from corral.planning.store import _arrays, _digest

from .conftest import small_dict
from .test_scenario_cli import toml_of


def untimed(x):
    """``x`` without its timing fields (every key named ``*_seconds``, at any depth)."""
    if isinstance(x, dict):
        return {k: untimed(v) for k, v in x.items() if not k.endswith("_seconds")}
    if isinstance(x, list):
        return [untimed(v) for v in x]
    return x


def read(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def scen_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("det") / "small.toml"
    p.write_text(toml_of(small_dict()))
    return p


def test_cells_and_edges_in_a_stable_order_with_any_workers():
    sc = scenario_from_dict(small_dict())
    graphs = [build_graph(build_cspace(sc, workers=w)) for w in (1, 2)]
    # one digest over every stored array: cells (rows, vertices, centres, slice, district)
    # and edges (u, v, kind, exit regions), in their order
    d1, d2 = (_digest(_arrays(g)) for g in graphs)
    assert d1 == d2
    for g in graphs:
        assert [(e.u, e.v) for e in g.edges] == sorted((e.u, e.v) for e in g.edges)
        assert [(c.slice, c.district) for c in g.cspace.cells] == sorted(
            (c.slice, c.district) for c in g.cspace.cells)


def test_plan_json_is_the_same_on_every_run_and_with_any_workers(scen_file, tmp_path):
    outs = []
    for i, w in enumerate(("1", "2")):
        out = tmp_path / f"p{i}"
        assert main(["-q", "plan", str(scen_file), "--out", str(out), "--workers", w,
                     "--seed", "5", "--coverage-samples", "300", "--no-figures"]) == 0
        outs.append(read(out / "plan.json"))
    a, b = outs
    assert a["seed"] == b["seed"] == 5
    assert a["coverage_detail"]["seed"] == 5
    assert "build_seconds" in a and "plan_seconds" in a  # the fields set aside do exist
    assert untimed(a) == untimed(b)


def _run_options() -> set[str]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return set(sub.choices["run"]._option_string_actions)


def test_run_outputs_are_the_same_for_a_seed_and_change_with_it(scen_file, tmp_path):
    # figures (snapshots, animation) are not what is compared here: skip them when possible
    quick = ["--no-figures"] if "--no-figures" in _run_options() else []

    def run(name, seed, workers):
        out = tmp_path / name
        code = main(["-q", "run", str(scen_file), "--out", str(out), "--seed", str(seed),
                     "--workers", workers, *quick])
        assert code == 0
        return out

    np_state, py_state = np.random.get_state(), random.getstate()
    a, b, c = run("a", 7, "1"), run("b", 7, "2"), run("c", 8, "1")
    # no global random state drawn from (or reseeded): only Generators made from --seed
    after = np.random.get_state()
    assert after[0] == np_state[0] and np.array_equal(after[1], np_state[1])
    assert after[2:] == np_state[2:] and random.getstate() == py_state
    for f in ("plan.json", "summary.json"):
        assert read(a / f)["seed"] == 7 and read(c / f)["seed"] == 8
        assert untimed(read(a / f)) == untimed(read(b / f))
    for f in ("abstraction.csv", "robots.csv"):
        assert (a / f).read_bytes() == (b / f).read_bytes()
    # the seed drives the robots' initial positions, and nothing else
    assert (a / "robots.csv").read_bytes() != (c / "robots.csv").read_bytes()
    assert (a / "abstraction.csv").read_bytes() == (c / "abstraction.csv").read_bytes()
    sa, sc = untimed(read(a / "summary.json")), untimed(read(c / "summary.json"))
    assert sa["planned_route"] == sc["planned_route"]
