"""Shared fixtures: small scenarios built in code, and the paper example planned once."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest

from corral import scenario_from_dict
from corral.pipeline import plan_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

SMALL: dict[str, Any] = {
    "name": "small",
    "workspace": {
        "boundary": [[0, 0], [16, 0], [16, 9], [0, 9]],
        "obstacles": [[[5.5, 0], [5.8, 0], [5.8, 4.9], [5.5, 4.9]],
                      [[10, 3], [11, 3], [11, 9], [10, 9]]],
        "districts": "auto",
        "clearance": 0.05,
    },
    "abstraction": {"slice_deg": 20, "slice_offset_deg": -10, "width": [2.1, 5.9],
                    "height": [2.1, 5.9], "w_plus_h": [4.2, 8.0]},
    "start": {"x": 2.5, "y": 2.5, "theta_deg": 0, "width": 3.3, "height": 3.8},
    "goal": {"x": 13.0, "y": 4.0, "theta_deg": 0, "width": 2.5, "height": 4.0},
    "costs": {"lateral": 1.0, "rotation": 1.0},
    "group": {"robots": 9, "radius": 0.15, "controller": "formation"},
}


def small_dict(**overrides: Any) -> dict[str, Any]:
    """A deep copy of SMALL with top-level tables updated: small_dict(workspace={...})."""
    d = copy.deepcopy(SMALL)
    for k, v in overrides.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            d[k].update(v)
        else:
            d[k] = v
    return d


def near_degenerate_dict(tri: list, *, boundary_x: float = 11.0,
                         goal_x: float = 9.2) -> dict[str, Any]:
    """The random-scene tests' room (test_sim.scenes(), boundary_x x 7 m, 30° slices) with one
    obstacle ``tri``: the template of the near-degenerate scenes Hypothesis found."""
    return {"name": "near-degenerate",
            "workspace": {"boundary": [[0, 0], [boundary_x, 0], [boundary_x, 7.0], [0, 7.0]],
                          "obstacles": [tri], "clearance": 0.05},
            "abstraction": {"slice_deg": 30, "slice_offset_deg": -15, "width": [1.5, 3.0],
                            "height": [1.5, 3.0], "w_plus_h": [3.0, 5.5]},
            "start": {"x": 1.8, "y": 1.8, "theta_deg": 0, "width": 2.0, "height": 2.0},
            "goal": {"x": goal_x, "y": 5.2, "theta_deg": 0, "width": 2.0, "height": 2.0}}


def control_dict(**control: Any) -> dict[str, Any]:
    """SMALL with a ``[control]`` table (empty: none)."""
    return small_dict(control=control) if control else small_dict()


@pytest.fixture(scope="session")
def small_feedback(small_planned):
    """``(scenario, planned, feedback plan)`` of SMALL with the default control settings."""
    from corral.control import build_feedback, control_config

    scen = small_planned.scenario
    return scen, small_planned, build_feedback(small_planned.plan, control_config(scen))


@pytest.fixture(scope="session")
def small_planned():
    return plan_scenario(scenario_from_dict(small_dict()))


@pytest.fixture(scope="session")
def paper_planned():
    from corral import load_scenario

    return plan_scenario(load_scenario(EXAMPLES / "paper.toml"))


def record_paper_tasks(monkeypatch, *where: tuple[Any, str]) -> tuple[Any, list[tuple]]:
    """``(scenario, calls)``: examples/paper.toml built serially with the decomposition function
    named by ``where`` (``(module, attribute)`` pairs, all bound to the same function: a module
    that imported it by name needs its own pair) recorded, one ``(base, obstacles, result)`` per
    task; the spies are removed before returning."""
    from corral import load_scenario
    from corral.cspace import build_cspace

    sc = load_scenario(EXAMPLES / "paper.toml")
    orig = getattr(*where[0])
    calls: list[tuple] = []

    def spy(base, obstacles, *, tol):
        out = orig(base, obstacles, tol=tol)
        calls.append((base, list(obstacles), out))
        return out

    for mod, name in where:
        monkeypatch.setattr(mod, name, spy)
    build_cspace(sc, workers=1)
    monkeypatch.undo()
    assert len(calls) > 100
    return sc, calls


def assert_bounded_memory(bad_calls: list[tuple], good, *, warm: int = 2000,
                          n: int = 10000) -> None:
    """Bad calls ``(exception, function, args)`` in turn, each expected to raise, and
    ``good()`` every tenth: ``warm`` of them (allocator pools, exception machinery), then ``n``,
    during which neither the traced Python memory (< 64 kB: a leaked result per good call is
    ~100 kB) nor the peak RSS (< 4 MiB: a buffer the C code never frees) may grow."""
    import contextlib
    import resource
    import tracemalloc

    def run(k: int) -> None:
        for i in range(k):
            exc, fn, args = bad_calls[i % len(bad_calls)]
            with contextlib.suppress(exc):
                fn(*args)
            if i % 10 == 0:
                good()

    run(warm)
    tracemalloc.start()
    try:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = tracemalloc.get_traced_memory()[0]
        run(n)
        t1 = tracemalloc.get_traced_memory()[0]
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    finally:
        tracemalloc.stop()
    assert t1 - t0 < 64 * 1024, (t0, t1)  # bytes
    assert after - before < 4 * 1024, (before, after)  # KiB


def forge_stored(f, dst, change):
    """A forged copy of the stored C-space ``f`` at ``dst``: ``change(arrays)`` applied to its
    members and the digest recomputed, as an attacker would (only the structural checks and
    certify can refuse it). Returns ``dst``."""
    import json

    import numpy as np

    from corral.planning.store import _digest, read_meta

    with np.load(f, allow_pickle=False) as z:
        data = {k: z[k].copy() for k in z.files if k != "meta"}
    meta = read_meta(f)
    change(data)
    meta["digest"] = _digest(data, meta)
    with open(dst, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta, sort_keys=True)), **data)
    return dst


def box_flat_args():
    """``(A, b, ra, V, va, C, R, tol)``: the flat-piece arguments of the compiled subtraction
    kernels for one piece, the box [-1, 1]^4 (8 rows; vertex and centre arrays of the right
    shapes), and their five tolerance arguments, for the kernels' bad-argument tests."""
    import numpy as np

    A = np.vstack([np.eye(4), -np.eye(4)])
    return (A, np.ones(8), np.array([0, 8], np.int64), np.zeros((16, 4)),
            np.array([0, 16], np.int64), np.zeros((1, 4)), np.ones(1),
            (1e-9, 0.01, 1e-9, 1e-9, 1e-10))
