"""Stored C-space + graph (``corral build``, ``--cspace FILE``): round trip, reuse, refusals."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from corral import ScenarioError, scenario_from_dict
from corral.cli import main
from corral.pipeline import plan_scenario
from corral.planning.store import FORMAT_VERSION, load_graph, read_meta, save_graph

from .conftest import small_dict
from .test_scenario_cli import toml_of

# another start and goal in the same workspace, with other costs
OTHER = {"start": {"x": 13.0, "y": 4.0, "theta_deg": 0, "width": 2.5, "height": 4.0},
         "goal": {"x": 2.6, "y": 6.0, "theta_deg": 0, "width": 3.0, "height": 2.4},
         "costs": {"lateral": 1.0, "rotation": 3.0}}


@pytest.fixture(scope="module")
def stored(tmp_path_factory, small_planned):
    f = tmp_path_factory.mktemp("store") / "small.npz"
    save_graph(f, small_planned.graph)
    return f, small_planned


def test_round_trip_is_exact(stored):
    f, planned = stored
    g0 = planned.graph
    g1 = load_graph(f, planned.scenario)
    cs0, cs1 = g0.cspace, g1.cspace
    assert cs1.cspace_hash == cs0.cspace_hash == planned.scenario.cspace_hash
    assert cs1.tol == cs0.tol and cs1.clearance == cs0.clearance
    assert [(s.lo, s.hi) for s in cs1.slices] == [(s.lo, s.hi) for s in cs0.slices]
    for a, b in [(cs0.districts, cs1.districts), (cs0.obstacles, cs1.obstacles)]:
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert len(cs1.cells) == len(cs0.cells)
    for x, y in zip(cs0.cells, cs1.cells, strict=True):
        assert (x.index, x.slice, x.district, x.radius) == (y.index, y.slice, y.district, y.radius)
        for u, v in [(x.A, y.A), (x.b, y.b), (x.vertices, y.vertices), (x.center, y.center)]:
            assert np.array_equal(u, v)
            assert not v.flags.writeable
    assert len(g1.edges) == len(g0.edges)
    for e, d in zip(g0.edges, g1.edges, strict=True):
        assert (e.index, e.u, e.v, e.kind) == (d.index, d.u, d.v, d.kind)
        r, s = e.region, d.region
        assert (r.kind, r.offset, r.theta, r.radius) == (s.kind, s.offset, s.theta, s.radius)
        assert (r.normal is None) == (s.normal is None)
        for u, v in [(r.A, s.A), (r.b, s.b), (r.center, s.center)]:
            assert np.array_equal(u, v)
        if r.normal is not None:
            assert np.array_equal(r.normal, s.normal)


def test_reuse_answers_another_start_goal_and_costs_like_a_fresh_build(stored):
    f, planned = stored
    other = scenario_from_dict(small_dict(**OTHER))
    assert other.cspace_hash == planned.scenario.cspace_hash
    reused = plan_scenario(other, cspace_file=f)
    fresh = plan_scenario(other, workers=1)
    assert reused.cspace_file == str(f) and fresh.cspace_file is None
    assert reused.plan is not None and fresh.plan is not None
    assert reused.plan.route != planned.plan.route  # really another query
    assert reused.plan.route == fresh.plan.route
    assert reused.plan.cost == fresh.plan.cost
    assert np.array_equal(reused.plan.cost_to_go, fresh.plan.cost_to_go)
    assert np.array_equal(reused.plan.successor, fresh.plan.successor)


def test_cli_build_then_plan_with_cspace_matches_a_full_plan(tmp_path):
    import tomllib

    base = tmp_path / "base.toml"
    other = tmp_path / "other.toml"
    _write_toml(base, small_dict())
    _write_toml(other, small_dict(**OTHER))
    assert tomllib.loads(other.read_text())["start"]["x"] == 13.0
    f = tmp_path / "cs.npz"
    assert main(["-q", "build", str(base), "--out", str(f), "--workers", "1"]) == 0
    assert read_meta(f)["version"] == FORMAT_VERSION
    assert main(["-q", "plan", str(other), "--out", str(tmp_path / "r"), "--cspace", str(f),
                 "--no-figures", "--coverage-samples", "200"]) == 0
    assert main(["-q", "plan", str(other), "--out", str(tmp_path / "n"), "--workers", "1",
                 "--no-figures", "--coverage-samples", "200"]) == 0
    r = json.loads((tmp_path / "r" / "plan.json").read_text())
    n = json.loads((tmp_path / "n" / "plan.json").read_text())
    assert r["cspace_file"] == str(f) and n["cspace_file"] is None
    for k in ("build_seconds", "plan_seconds", "cspace_file"):
        r.pop(k), n.pop(k)
    assert r == n


def _write_toml(path, d):
    path.write_text(toml_of(d))


# -- refusals ------------------------------------------------------------------------------

def _rewrite(src, dst, *, meta=None, drop=None, arrays=None):
    with np.load(src, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    m = json.loads(str(data["meta"]))
    m.update(meta or {})
    data["meta"] = np.array(json.dumps(m))
    data.update(arrays or {})
    if drop:
        del data[drop]
    with open(dst, "wb") as fh:
        np.savez_compressed(fh, **data)
    return dst


def test_refuses_another_workspace(stored):
    f, _ = stored
    moved = scenario_from_dict(small_dict(workspace={"clearance": 0.06}))
    with pytest.raises(ScenarioError, match="another workspace or abstraction"):
        load_graph(f, moved)
    other_ab = scenario_from_dict(small_dict(abstraction={"slice_deg": 30}))
    with pytest.raises(ScenarioError, match="rebuild it with `corral build`"):
        plan_scenario(other_ab, cspace_file=f)


def test_refuses_another_format_version(stored, tmp_path):
    f, planned = stored
    g = _rewrite(f, tmp_path / "v.npz", meta={"version": FORMAT_VERSION + 1})
    with pytest.raises(ScenarioError, match=f"version {FORMAT_VERSION + 1}"):
        load_graph(g, planned.scenario)


@pytest.mark.parametrize("damage", ["truncate", "flip", "text", "empty", "digest", "offsets",
                                    "missing", "format"])
def test_refuses_garbled_files(stored, tmp_path, damage):
    f, planned = stored
    g = tmp_path / "bad.npz"
    raw = f.read_bytes()
    if damage == "truncate":
        g.write_bytes(raw[: len(raw) // 2])
    elif damage == "flip":
        with zipfile.ZipFile(f) as z:
            info = z.getinfo("cell_A.npy")
        extra = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
        pos = info.header_offset + 30 + len(info.filename) + extra + info.compress_size // 2
        g.write_bytes(raw[:pos] + bytes([raw[pos] ^ 0xFF]) + raw[pos + 1:])
    elif damage == "text":
        g.write_text("not a C-space\n")
    elif damage == "empty":
        g.write_bytes(b"")
    elif damage == "digest":  # consistent archive, altered numbers
        with np.load(f) as z:
            A = z["cell_A"].copy()
        A[0, 0] += 1e-3
        _rewrite(f, g, arrays={"cell_A": A})
    elif damage == "offsets":  # altered and re-digested: the structural checks catch it
        from corral.planning.store import _digest

        with np.load(f) as z:
            data = {k: z[k] for k in z.files if k != "meta"}
        data["cell_rows_off"] = data["cell_rows_off"][:-1]
        _rewrite(f, g, arrays=data, meta={"digest": _digest(data, read_meta(f))})
    elif damage == "missing":
        _rewrite(f, g, drop="meta")
    elif damage == "format":
        _rewrite(f, g, meta={"format": "something-else"})
    with pytest.raises(ScenarioError, match="not a readable corral C-space file"):
        load_graph(g, planned.scenario)


def test_cli_refusal_is_exit_2_without_output(stored, tmp_path, capsys):
    f, _ = stored
    sc = tmp_path / "moved.toml"
    _write_toml(sc, small_dict(workspace={"clearance": 0.06}))
    out = tmp_path / "o"
    assert main(["-q", "plan", str(sc), "--out", str(out), "--cspace", str(f)]) == 2
    err = capsys.readouterr().err
    assert "another workspace or abstraction" in err and "Traceback" not in err
    assert not out.exists()
    assert main(["-q", "plan", str(sc), "--out", str(out), "--cspace",
                 str(tmp_path / "nope.npz")]) == 2
    assert "no such C-space file" in capsys.readouterr().err


def test_save_is_atomic_and_leaves_no_temporary_files(stored, tmp_path):
    _, planned = stored
    f = tmp_path / "sub" / "x.npz"
    save_graph(f, planned.graph)
    first = read_meta(f)["digest"]
    save_graph(f, planned.graph)  # replaced in place
    assert read_meta(f)["digest"] == first  # the same graph gives the same arrays
    assert sorted(p.name for p in f.parent.iterdir()) == ["x.npz"]


def test_stored_and_compressed_files_hold_the_same_graph(stored, tmp_path):
    """The default file stores its members, ``compress=True`` (as every file before it, d148126
    and earlier, was written) deflates them: both load to the same arrays and digest; a flipped
    byte in a deflated member is refused as in a stored one."""
    from corral.planning.store import _arrays

    f, planned = stored
    z = save_graph(tmp_path / "z.npz", planned.graph, compress=True)
    with zipfile.ZipFile(f) as a, zipfile.ZipFile(z) as b:
        assert {i.compress_type for i in a.infolist()} == {zipfile.ZIP_STORED}
        assert {i.compress_type for i in b.infolist()} == {zipfile.ZIP_DEFLATED}
        assert a.namelist() == b.namelist()
    assert z.stat().st_size < f.stat().st_size
    meta_f, meta_z = read_meta(f), read_meta(z)
    assert meta_f["digest"] == meta_z["digest"]
    g_f, g_z = load_graph(f, planned.scenario), load_graph(z, planned.scenario)
    a_f, a_z = _arrays(g_f), _arrays(g_z)
    assert a_f.keys() == a_z.keys()
    for k in a_f:
        assert a_f[k].dtype == a_z[k].dtype and np.array_equal(a_f[k], a_z[k], equal_nan=True), k
    raw = z.read_bytes()
    with zipfile.ZipFile(z) as zz:
        info = zz.getinfo("cell_A.npy")
    extra = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    pos = info.header_offset + 30 + len(info.filename) + extra + info.compress_size // 2
    bad = tmp_path / "bad.npz"
    bad.write_bytes(raw[:pos] + bytes([raw[pos] ^ 0xFF]) + raw[pos + 1:])
    with pytest.raises(ScenarioError, match="not a readable corral C-space file"):
        load_graph(bad, planned.scenario)


def test_cli_build_compress_option(tmp_path):
    """``corral build --compress`` deflates; without it the members are stored."""
    scen = tmp_path / "s.toml"
    scen.write_text(toml_of(small_dict()))
    for flag, kind in [([], zipfile.ZIP_STORED), (["--compress"], zipfile.ZIP_DEFLATED)]:
        out = tmp_path / f"c{len(flag)}.npz"
        assert main(["-q", "build", str(scen), "--out", str(out), "--workers", "1", *flag]) == 0
        with zipfile.ZipFile(out) as z:
            assert {i.compress_type for i in z.infolist()} == {kind}
