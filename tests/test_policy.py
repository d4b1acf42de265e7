"""The portable policy (issue 7.4): an exported and reloaded policy answers exactly as the
in-memory FeedbackPlan, and both agree with the C-space's own point location and the per-cell
fields; damaged or mismatched files are rejected with a PolicyError; ``corral export``."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from corral import CorralError, PolicyError, load_policy, scenario_from_dict
from corral.cli import main
from corral.control import build_feedback, control_config, policy_from_feedback
from corral.errors import ControlError
from corral.policy import SCHEMA_VERSION, Policy, export_policy

from .conftest import small_dict
from .test_scenario_cli import write


@pytest.fixture(scope="module")
def small_fp(small_planned):
    return build_feedback(small_planned.plan, control_config(small_planned.scenario))


@pytest.fixture(scope="module")
def files(small_fp, tmp_path_factory):
    d = tmp_path_factory.mktemp("policy")
    return {ext: export_policy(small_fp, d / f"policy.{ext}", name="small")
            for ext in ("json", "npz")}


def sample_states(fp, rng, per_cell=8):
    """States inside every cell of the goal's component (random convex combinations of its
    vertices, θ uniform in its slice, shifted by whole turns), the exit-region centres (on
    shared facets and slice borders), and uniform states in a box around the scene (many
    outside every cell)."""
    cs = fp.plan.graph.cspace
    out = []
    for i, f in enumerate(fp.fields):
        if f is None:
            continue
        V = cs.cells[i].vertices
        Z4 = rng.dirichlet(np.full(len(V), 0.5), per_cell) @ V
        th = rng.uniform(f.lo, f.hi, len(Z4)) + 2 * np.pi * rng.integers(-2, 3, len(Z4))
        out.append(np.column_stack([Z4[:, :2], th, Z4[:, 2:]]))
    out.append(np.array([e.region.center for e in fp.plan.graph.edges]))
    out.append(rng.uniform([-1, -1, -7, 1.5, 1.5], [17, 10, 7, 6.5, 6.5], (1500, 5)))
    return np.vstack(out)


def reference_cells(fp, S):
    """Least cost-to-go, then least index, among the cells the C-space says hold each state."""
    cost = fp.plan.cost_to_go
    out = []
    for s in S:
        cand = [c for c in fp.plan.graph.cspace.cells_of_state(s) if np.isfinite(cost[c])]
        out.append(min(cand, key=lambda c: (cost[c], c)) if cand else -1)
    return np.array(out)


@pytest.mark.parametrize("ext", ["json", "npz"])
def test_loaded_policy_answers_as_the_feedback_plan(small_fp, files, ext):
    fp = small_fp
    pol = load_policy(files[ext])
    rng = np.random.default_rng(11)
    S = sample_states(fp, rng)
    assert len(S) > 2000
    cells = pol.locate(S)
    # every cell with a field is hit, and many states are outside
    assert set(cells[cells >= 0].tolist()) == {i for i, f in enumerate(fp.fields) if f}
    assert np.count_nonzero(cells < 0) > 200
    # point location: loaded == in-memory == the C-space's own (independent) membership
    assert np.array_equal(cells, fp.locate(S))
    sub = rng.choice(len(S), 400, replace=False)
    assert np.array_equal(cells[sub], reference_cells(fp, S[sub]))
    # velocities: loaded == in-memory bit for bit; == the per-cell field of the controller
    U = pol.velocity_batch(S)
    assert np.array_equal(U, fp.velocity_batch(S), equal_nan=True)
    assert np.array_equal(np.isnan(U).any(axis=1), cells < 0)
    inside = np.flatnonzero(cells >= 0)
    for c in np.unique(cells[inside]):
        idx = inside[cells[inside] == c]
        np.testing.assert_allclose(U[idx], fp.cell_velocity(int(c), S[idx]),
                                   rtol=1e-12, atol=1e-15)
    # one-state queries (their own fast path)
    for i in rng.choice(len(S), 300, replace=False):
        assert pol.cell_of(S[i]) == cells[i] == fp.cell_of(S[i])
        if cells[i] >= 0:
            v = pol.velocity(S[i])
            assert np.array_equal(v, fp.velocity(S[i]))
            np.testing.assert_allclose(v, U[i], rtol=1e-12, atol=1e-15)
        else:
            with pytest.raises(ControlError):
                pol.velocity(S[i])


def test_slice_borders_located_as_the_cspace_does(small_fp, small_planned):
    """θ on, just inside and just outside the slice borders (within and beyond tol_angle, in
    other turns): the same cells as the C-space's own ``contains_angle``/membership."""
    pol = small_fp.policy
    tol = small_planned.cspace.tol.angle
    rot = [e.region.center for e in small_planned.graph.edges if e.kind == "rotational"]
    assert len(rot) > 10
    S = []
    for c in rot:
        for d in (0.0, 0.5 * tol, -0.5 * tol, 2 * tol, -2 * tol, 1e-6, -1e-6):
            for turns in (-2, 0, 1):
                S.append([c[0], c[1], c[2] + d + 2 * np.pi * turns, c[3], c[4]])
    S = np.array(S)
    cells = pol.locate(S)
    assert np.array_equal(cells, reference_cells(small_fp, S))
    assert [pol.cell_of(s) for s in S] == cells.tolist()
    assert np.all(cells[::21] >= 0)  # the centres themselves are in the component


def test_non_finite_states_are_outside(small_fp, small_planned):
    s0 = small_planned.scenario.start.as_array()
    assert small_fp.policy.cell_of(s0) >= 0
    S = np.repeat(s0[None, :], 10, axis=0)
    for i in range(5):
        S[2 * i, i] = np.nan
        S[2 * i + 1, i] = np.inf if i != 2 else -np.inf
    pol = small_fp.policy
    assert np.all(pol.locate(S) == -1) and np.all(np.isnan(pol.velocity_batch(S)))
    for s in S:
        assert pol.cell_of(s) == -1
        with pytest.raises(ControlError):
            pol.velocity(s)


def test_grid_prefilter_changes_no_answer(small_fp, files, monkeypatch):
    """The (x, y) grid of outer boxes (used for slices with many rows) finds exactly the
    cells the exhaustive test finds; the outer boxes hold every state a cell holds."""
    import corral.table as mod

    rng = np.random.default_rng(13)
    S = sample_states(small_fp, rng)
    exhaustive = load_policy(files["npz"])
    assert all(g is None for g in exhaustive._grids)  # the small scene: few rows per slice
    monkeypatch.setattr(mod, "_GRID_MIN_ROWS", 0)
    gridded = load_policy(files["npz"])
    assert all(g is not None for g, t in zip(gridded._grids, gridded._slice_rows,
                                              strict=True) if t is not None)
    cells = gridded.locate(S)
    assert np.array_equal(cells, exhaustive.locate(S))
    assert np.array_equal(gridded.velocity_batch(S), exhaustive.velocity_batch(S),
                          equal_nan=True)
    ok = cells >= 0
    box = gridded.cell_box[cells[ok]]
    Z4 = S[ok][:, [0, 1, 3, 4]]
    assert np.all((Z4 >= box[:, 0]) & (Z4 <= box[:, 1]))
    # the boxes hold the cells' vertices
    cs = small_fp.plan.graph.cspace
    for c in cs.cells[:40]:
        V = c.vertices
        lo, hi = gridded.cell_box[c.index]
        assert np.all(V >= lo) and np.all(V <= hi)


def test_json_and_npz_hold_the_same_policy(small_fp, files, small_planned):
    a, b = load_policy(files["json"]), load_policy(files["npz"])
    assert a.header() == b.header()
    for name, arr in a.arrays().items():
        assert np.array_equal(arr, b.arrays()[name]), name
        assert not arr.flags.writeable
    assert a.schema_version == SCHEMA_VERSION and a.name == "small"
    assert a.cspace_hash == small_planned.scenario.cspace_hash
    assert a.num_cells == len(small_planned.cspace.cells)
    # the file's content is the plan's: rows, successors, exit regions
    plan = small_planned.plan
    for i, f in enumerate(small_fp.fields):
        A, bb = a.cell_rows(i)
        assert np.array_equal(A, small_planned.cspace.cells[i].A)
        assert np.array_equal(bb, small_planned.cspace.cells[i].b)
        if f is not None:
            assert a.successor[i] == plan.successor[i]
            EA, Eb = a.exit_region_rows(i)
            assert np.array_equal(EA, f.EA.reshape(-1, 5)) and np.array_equal(Eb, f.Eb)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.gain = 2.0


def test_scenario_hash_follows_goal_and_control(small_planned):
    from corral.pipeline import plan_scenario

    scen = small_planned.scenario
    h0 = policy_from_feedback(build_feedback(small_planned.plan, control_config(scen)))
    h1 = policy_from_feedback(build_feedback(small_planned.plan,
                                             control_config(scen, speed=0.3)))
    assert h0.scenario_hash != h1.scenario_hash and h0.cspace_hash == h1.cspace_hash
    other = scenario_from_dict(small_dict(goal={"x": 13.5}))
    p2 = plan_scenario(other, cspace=small_planned.cspace)
    h2 = policy_from_feedback(build_feedback(p2.plan, control_config(other)))
    assert h2.scenario_hash != h0.scenario_hash


def _rewrite_json(src: Path, dst: Path, edit) -> Path:
    doc = json.loads(src.read_text())
    edit(doc)
    dst.write_text(json.dumps(doc))
    return dst


def _rewrite_npz(src: Path, dst: Path, edit) -> Path:
    with np.load(src) as z:
        data = {k: z[k] for k in z.files}
    edit(data)
    np.savez(dst, **data)
    return dst


def _set_header(data, key, value):
    h = json.loads(data["header"].tobytes())
    h[key] = value
    data["header"] = np.frombuffer(json.dumps(h).encode(), np.uint8)


BAD_JSON = {
    "schema": (lambda d: d.update(schema_version=SCHEMA_VERSION + 1), "schema version"),
    "format": (lambda d: d.update(format="something-else"), "not a corral policy"),
    "value": (lambda d: d["arrays"]["eps"].__setitem__(
        d["arrays"]["field_kind"].index(1), 1e-3), "checksum"),
    "missing": (lambda d: d["arrays"].pop("cell_A"), "missing arrays cell_A"),
    "shape": (lambda d: d["arrays"].update(goal=[1.0, 2.0]), "checksum"),
    "type": (lambda d: d["arrays"].update(successor="x"), "garbled"),
    "header": (lambda d: d.pop("gain"), "header entry 'gain'"),
    "null": (lambda d: d["arrays"]["cell_A"][0].__setitem__(0, None), "'cell_A' is garbled"),
}


@pytest.mark.parametrize("case", sorted(BAD_JSON))
def test_damaged_json_rejected(files, tmp_path, case):
    edit, needle = BAD_JSON[case]
    p = _rewrite_json(files["json"], tmp_path / "p.json", edit)
    with pytest.raises(PolicyError, match=needle) as ei:
        load_policy(p)
    assert isinstance(ei.value, CorralError) and ei.value.exit_code == 2


BAD_NPZ = {
    "schema": (lambda d: _set_header(d, "schema_version", 0), "schema version"),
    "value": (lambda d: d.__setitem__("cell_b", d["cell_b"] + 1e-12), "checksum"),
    "missing": (lambda d: d.pop("rho"), "missing arrays rho"),
    "no_header": (lambda d: d.pop("header"), "no header"),
    "header": (lambda d: d.__setitem__("header", np.frombuffer(b"{nope", np.uint8)),
               "garbled header"),
}


@pytest.mark.parametrize("case", sorted(BAD_NPZ))
def test_damaged_npz_rejected(files, tmp_path, case):
    edit, needle = BAD_NPZ[case]
    p = _rewrite_npz(files["npz"], tmp_path / "p.npz", edit)
    with pytest.raises(PolicyError, match=needle):
        load_policy(p)


def test_truncated_wrong_and_mismatched_files_rejected(files, tmp_path):
    for ext in ("json", "npz"):
        raw = files[ext].read_bytes()
        p = tmp_path / f"cut.{ext}"
        p.write_bytes(raw[: len(raw) // 2])
        with pytest.raises(PolicyError):
            load_policy(p)
    (tmp_path / "x.json").write_text("[1, 2]")
    with pytest.raises(PolicyError, match="not a policy file"):
        load_policy(tmp_path / "x.json")
    with pytest.raises(PolicyError, match="no such file"):
        load_policy(tmp_path / "none.npz")
    with pytest.raises(PolicyError, match=".json or .npz"):
        load_policy(tmp_path / "x.txt")
    # an npz that is a zip but not NumPy's
    with zipfile.ZipFile(tmp_path / "z.npz", "w") as z:
        z.writestr("a.txt", "hello")
    with pytest.raises(PolicyError):
        load_policy(tmp_path / "z.npz")
    pol = load_policy(files["npz"])
    assert load_policy(files["npz"], expect_scenario_hash=pol.scenario_hash).num_cells
    with pytest.raises(PolicyError, match="scenario hash"):
        load_policy(files["npz"], expect_scenario_hash="0" * 64)


def test_consistency_checks_on_construction(files):
    pol = load_policy(files["npz"])
    arrays = pol.arrays()
    kw = {k: getattr(pol, k) for k in ("name", "cspace_hash", "scenario_hash", "corral_version",
                                      "theta_scale", "gain", "speed", "limit", "goal_tolerance",
                                      "blend", "blend_time", "tol_feas", "tol_angle")}
    succ = arrays["successor"].copy()
    succ[np.flatnonzero(arrays["field_kind"] == 1)[0]] = len(succ)  # out of range
    with pytest.raises(PolicyError, match="successor"):
        Policy(**kw, **{**arrays, "successor": succ})
    with pytest.raises(PolicyError, match="limit"):
        Policy(**{**kw, "limit": "box"}, **arrays)


def test_failed_export_leaves_nothing(small_fp, tmp_path):
    (tmp_path / "d.json").mkdir()
    with pytest.raises(PolicyError):
        export_policy(small_fp, tmp_path / "d.json")
    with pytest.raises(PolicyError):
        export_policy(small_fp, tmp_path / "p.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.json"]
    assert not any((tmp_path / "d.json").iterdir())


def test_loading_and_querying_needs_only_numpy(files):
    """A fresh interpreter loads a policy and queries it without importing SciPy, shapely,
    networkx or the C-space code: a robot needs NumPy (and corral's leaf modules) only."""
    code = (
        "import sys, numpy as np, corral\n"
        f"p = corral.load_policy({str(files['npz'])!r})\n"
        "p.velocity_batch(np.zeros((3, 5))); p.cell_of(np.zeros(5))\n"
        "bad = {'scipy', 'shapely', 'networkx', 'highspy', 'matplotlib'}\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & bad),"
        " sorted(m for m in sys.modules if m.startswith('corral')))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["[]", "['corral',", "'corral.archive',", "'corral.errors',",
                                "'corral.fileio',", "'corral.geometry',",
                                "'corral.geometry.angles',", "'corral.limits',",
                                "'corral.policy',", "'corral.table',", "'corral.tolerance']"]


def test_cli_export_round_trip(tmp_path, small_fp, capsys):
    scen_file = write(tmp_path, small_dict())
    for ext in ("npz", "json"):
        out = tmp_path / "sub" / f"policy.{ext}"
        assert main(["-q", "export", str(scen_file), "--out", str(out)]) == 0
        pol = load_policy(out)
        assert pol.name == "small"
        S = sample_states(small_fp, np.random.default_rng(12), per_cell=2)
        assert np.array_equal(pol.velocity_batch(S), small_fp.velocity_batch(S),
                              equal_nan=True)
        assert "wrote" in capsys.readouterr().err
    # a bad suffix fails before planning, exit 2, nothing written
    assert main(["-q", "export", str(scen_file), "--out", str(tmp_path / "p.txt")]) == 2
    assert "json or .npz" in capsys.readouterr().err
    assert not (tmp_path / "p.txt").exists()


def test_cli_export_no_path_exit_3(tmp_path):
    d = small_dict()
    d["workspace"]["obstacles"].append([[7, 0], [7.4, 0], [7.4, 9], [7, 9]])  # a full wall
    out = tmp_path / "p.npz"
    assert main(["-q", "export", str(write(tmp_path, d)), "--out", str(out)]) == 3
    assert not out.exists()
