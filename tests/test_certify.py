"""Re-certification (issue 14, part 4): ``corral certify``, ``load_policy(..., scenario=)``,
``load_graph(..., certify=True)`` and ``--cspace`` prove a file's cells and exit regions safe
against the scenario's own geometry, whatever the file's digest or checksum says. A forged
file (a cell moved into an obstacle, its digest or checksum recomputed as an attacker would)
is refused naming the cell; a genuine one certifies."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import corral
from corral import scenario_from_dict
from corral.certify import (
    _Solver,
    certify_file,
    certify_graph,
    certify_policy,
    cobstacle_rows,
    load_graph,
    load_policy,
    slice_geometry,
)
from corral.cli import main
from corral.control import build_feedback, control_config
from corral.cspace.rows import cobstacle_rows as library_rows
from corral.cspace.slices import make_slices
from corral.errors import CertificationError, PolicyError
from corral.geometry.rect import clearance
from corral.planning.store import _digest, read_meta, save_graph
from corral.policy import _checksum, export_policy
from corral.tolerance import DEFAULT_TOL

from .conftest import small_dict
from .test_scenario_cli import write

FORGED = 0  # the cell moved into obstacle piece 1 (the small scene's cell 0: its goal cell)


@pytest.fixture(scope="module")
def scen_file(tmp_path_factory):
    return write(tmp_path_factory.mktemp("certify"), small_dict())


@pytest.fixture(scope="module")
def small_fp(small_planned):
    return build_feedback(small_planned.plan, control_config(small_planned.scenario))


def _shift(small_planned):
    """(x, y, w, h) translation that puts cell FORGED's centre on obstacle piece 1's."""
    sc = small_planned.scenario
    piece = np.asarray(sc.workspace.convex_obstacles[1])
    c = small_planned.cspace.cells[FORGED].center
    target = 0.5 * (piece.min(axis=0) + piece.max(axis=0))
    return np.array([target[0] - c[0], target[1] - c[1], 0.0, 0.0])


@pytest.fixture(scope="module")
def cspace_files(small_planned, tmp_path_factory):
    """A genuine C-space file and a forged one (cell FORGED moved, the digest recomputed)."""
    d = tmp_path_factory.mktemp("cspace")
    good = save_graph(d / "good.npz", small_planned.graph)
    with np.load(good, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    meta = json.loads(str(data.pop("meta")))
    delta = _shift(small_planned)
    r0, r1 = data["cell_rows_off"][FORGED], data["cell_rows_off"][FORGED + 1]
    data["cell_b"][r0:r1] += data["cell_A"][r0:r1] @ delta
    v0, v1 = data["cell_vert_off"][FORGED], data["cell_vert_off"][FORGED + 1]
    data["cell_V"][v0:v1] += delta
    data["cell_center"][FORGED] += delta
    meta["digest"] = _digest(data, meta)
    bad = d / "forged.npz"
    np.savez_compressed(bad, meta=np.array(json.dumps(meta, sort_keys=True)), **data)
    return good, bad, delta


def _forge_policy(pol, delta):
    """The policy with cell FORGED's rows moved by delta (and its box), as arrays + header
    with a recomputed checksum."""
    arrays = {k: np.array(v) for k, v in pol.arrays().items()}
    r0, r1 = arrays["cell_row_start"][FORGED], arrays["cell_row_start"][FORGED + 1]
    arrays["cell_b"][r0:r1] += arrays["cell_A"][r0:r1] @ delta
    arrays["cell_box"][FORGED] += delta
    header = pol.header()
    header["checksum"] = _checksum(header, arrays)
    return header, arrays


@pytest.fixture(scope="module")
def policy_files(small_fp, small_planned, tmp_path_factory):
    d = tmp_path_factory.mktemp("policy")
    pol = small_fp.policy
    good = {ext: export_policy(pol, d / f"good.{ext}") for ext in ("npz", "json")}
    header, arrays = _forge_policy(pol, _shift(small_planned))
    bad_npz = d / "forged.npz"
    np.savez_compressed(bad_npz, header=np.frombuffer(json.dumps(header).encode(), np.uint8),
                        **arrays)
    doc = dict(header)
    doc["arrays"] = {k: [None if isinstance(x, float) and math.isinf(x) else x
                         for x in v.tolist()] if k == "cost_to_go" else v.tolist()
                     for k, v in arrays.items()}
    bad_json = d / "forged.json"
    bad_json.write_text(json.dumps(doc))
    return good, {"npz": bad_npz, "json": bad_json}


# -- genuine files -------------------------------------------------------------------------

def test_genuine_files_certify_with_exit_0(scen_file, cspace_files, policy_files, capsys):
    good_policy, _ = policy_files
    for f in (cspace_files[0], good_policy["npz"], good_policy["json"]):
        assert main(["-q", "certify", str(scen_file), str(f)]) == 0
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and "certified" in out[0] and "146 cells" in out[0]


def test_paper_example_certifies(paper_planned):
    sc = paper_planned.scenario
    fp = build_feedback(paper_planned.plan, control_config(sc))
    for rep in (certify_graph(sc, paper_planned.graph), certify_policy(sc, fp.policy)):
        assert rep.ok, rep.summary()
        assert rep.cells == 422 and rep.samples == 422 * 8 and rep.pairs > 0


def test_load_with_certification_accepts_genuine_files(small_planned, cspace_files,
                                                       policy_files):
    sc = small_planned.scenario
    g = load_graph(cspace_files[0], sc, certify=True)
    assert len(g.cspace.cells) == len(small_planned.cspace.cells)
    for f in policy_files[0].values():
        assert load_policy(f, scenario=sc).num_cells == len(small_planned.cspace.cells)


# -- forged files --------------------------------------------------------------------------

def test_the_forged_cell_really_collides(small_planned, cspace_files):
    """The forgery is dangerous: the file's digest passes and its moved cell holds states
    whose true rectangle overlaps the obstacle."""
    sc = small_planned.scenario
    _, bad, _ = cspace_files
    g = load_graph(bad, sc)  # the digest was recomputed: accepted without certification
    cell = g.cspace.cells[FORGED]
    k = cell.slice
    sl = g.cspace.slices[k]
    V = cell.vertices
    S = np.column_stack([V[:, :2], np.full(len(V), sl.mid), V[:, 2:]])
    assert np.all(np.asarray(cell.A) @ V.T <= np.asarray(cell.b)[:, None] + 1e-9)
    assert np.min(clearance(S, sc.workspace.blocked)) == 0.0


def test_forged_cspace_is_refused_naming_the_cell(scen_file, small_planned, cspace_files,
                                                 capsys, tmp_path):
    _, bad, _ = cspace_files
    assert main(["-q", "certify", str(scen_file), str(bad)]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert f"cell {FORGED} (slice 0): cobstacle" in err[0] and "unsafe cell" in err[0]
    with pytest.raises(CertificationError, match=f"cell {FORGED} ") as ei:
        load_graph(bad, small_planned.scenario, certify=True)
    assert ei.value.exit_code == 4 and FORGED in ei.value.report.unsafe_cells
    # --cspace certifies by default: exit 4, nothing written; --no-certify trusts the digest
    out = tmp_path / "o"
    assert main(["-q", "plan", str(scen_file), "--out", str(out), "--cspace", str(bad),
                 "--no-figures", "--coverage-samples", "0"]) == 4
    assert f"cell {FORGED} " in capsys.readouterr().err and not out.exists()
    # (the moved cell is the goal's, so the trusted file then has no path: exit 3, no longer
    # a certification failure)
    assert main(["-q", "plan", str(scen_file), "--out", str(out), "--cspace", str(bad),
                 "--no-figures", "--coverage-samples", "0", "--no-certify"]) == 3
    assert "not certified" not in capsys.readouterr().err


def test_forged_cspace_witness_is_a_colliding_state_of_the_cell(small_planned, cspace_files):
    sc = small_planned.scenario
    _, bad, _ = cspace_files
    rep = certify_file(sc, bad)
    v = next(x for x in rep.violations if x.kind == "cobstacle" and x.cell == FORGED)
    w = np.array(v.witness)
    g = load_graph(bad, sc)
    cell = g.cspace.cells[FORGED]
    assert np.all(cell.A @ w[[0, 1, 3, 4]] <= cell.b + 1e-7)
    assert g.cspace.slices[cell.slice].contains_angle(w[2], tol=sc.tol)
    assert clearance(w[None, :], sc.workspace.blocked)[0] < sc.workspace.clearance
    assert v.value > 0.1  # the box is deep inside the obstacle's C-obstacle (m)


@pytest.mark.parametrize("ext", ["npz", "json"])
def test_forged_policy_is_refused_naming_the_cell(scen_file, small_planned, policy_files, ext,
                                                 capsys):
    _, bad = policy_files
    pol = load_policy(bad[ext])  # the checksum was recomputed: it loads without a scenario
    assert pol.num_cells == len(small_planned.cspace.cells)
    with pytest.raises(CertificationError, match=f"cell {FORGED} ") as ei:
        load_policy(bad[ext], scenario=small_planned.scenario)
    assert ei.value.exit_code == 4
    with pytest.raises(CertificationError, match=f"cell {FORGED} "):  # the package's name
        corral.load_policy(bad[ext], scenario=small_planned.scenario)
    assert main(["-q", "certify", str(scen_file), str(bad[ext])]) == 4
    err = capsys.readouterr().err
    assert f"cell {FORGED} (slice 0): cobstacle" in err and "Traceback" not in err


def test_policy_for_another_workspace_is_refused_with_a_scenario(policy_files):
    moved = scenario_from_dict(small_dict(workspace={"clearance": 0.06}))
    with pytest.raises(PolicyError, match="another workspace or abstraction"):
        load_policy(policy_files[0]["npz"], scenario=moved)


def _first_exit(pol):
    return int(np.flatnonzero(pol.field_kind == 1)[0])


def _replace(pol, **arrays):
    return dataclasses.replace(pol, **arrays)


def _forgeries(pol):
    i = _first_exit(pol)
    s = int(pol.successor[i])
    eps = np.array(pol.eps)
    eps[i] *= 1e3
    cost = np.array(pol.cost_to_go)
    cost[s] = cost[i] + 1.0
    Eb = np.array(pol.exit_region_b)
    Eb[pol.exit_region_row_start[i]:pol.exit_region_row_start[i + 1]] += 5.0
    goal = np.array(pol.goal)
    goal[0] -= 3.0
    lo = np.array(pol.slice_lo) + 0.05
    hi = np.array(pol.slice_hi) + 0.05
    goal_cell = int(np.flatnonzero(pol.field_kind == 2)[0])
    return {
        "tolerance": (None, _replace(pol, tol_feas=pol.tol_feas * 1e6)),
        "field": (i, _replace(pol, eps=eps)),
        "successor": (i, _replace(pol, cost_to_go=cost)),
        "exit": (i, _replace(pol, exit_region_b=Eb)),
        "goal": (goal_cell, _replace(pol, goal=goal)),
        "slice": (None, _replace(pol, slice_lo=lo, slice_hi=hi)),
    }


@pytest.mark.parametrize("kind", ["tolerance", "field", "successor", "exit", "goal", "slice"])
def test_policy_forgeries_of_the_field_and_plan(small_planned, small_fp, kind):
    """Each of these keeps every cell where it was, but breaks what the controller's proof
    needs: looser tolerances, too large an ε, cost that does not decrease, an exit region
    reaching out of the cell, a goal cell without the goal, other slices."""
    cell, pol = _forgeries(small_fp.policy)[kind]
    rep = certify_policy(small_planned.scenario, pol, samples=0)
    assert not rep.ok
    assert any(v.kind == kind and v.cell == cell for v in rep.violations), rep.violations


# -- independence of the checks ---------------------------------------------------------------

@pytest.mark.parametrize("which", ["small", "paper"])
def test_own_cobstacle_rows_are_the_library_rows(which, small_planned, paper_planned):
    planned = small_planned if which == "small" else paper_planned
    sc = planned.scenario
    mine = slice_geometry(sc)
    lib = make_slices(sc.abstraction, tol=sc.tol)
    assert len(mine) == len(lib)
    m = sc.workspace.clearance
    for a, b in zip(mine, lib, strict=True):
        assert (a.lo, a.hi, a.kappa) == pytest.approx((b.lo, b.hi, b.kappa), abs=1e-12)
        assert np.allclose(a.M, b.M, atol=1e-15) and np.allclose(a.axes, b.axes, atol=1e-15)
        for piece in sc.workspace.convex_obstacles:
            G, f = cobstacle_rows(piece, a, m)
            L, g = library_rows(piece, b, m, tol=sc.tol)
            F, H = np.column_stack([G, f]), np.column_stack([L, g])
            # every library row is one of ours and vice versa (ours keeps parallel duplicates)
            for X, Y in ((F, H), (H, F)):
                d = np.max(np.abs(X[:, None, :] - Y[None, :, :]), axis=2).min(axis=1)
                assert np.all(d <= 1e-9), (which, d.max())


def test_kappa_is_one_when_the_shapes_allow_thin_rectangles():
    thin = scenario_from_dict(small_dict(abstraction={
        "slice_deg": 20, "slice_offset_deg": -10, "width": [0.3, 5.9], "height": [2.1, 5.9],
        "w_plus_h": [2.4, 8.0]}))
    assert slice_geometry(thin)[0].kappa == 1.0 == make_slices(thin.abstraction,
                                                               tol=DEFAULT_TOL)[0].kappa
    small = scenario_from_dict(small_dict())
    assert slice_geometry(small)[0].kappa == pytest.approx(math.cos(math.radians(10)))


def test_sampling_catches_a_wrong_cobstacle_row(small_planned, cspace_files, monkeypatch):
    """With the C-obstacle rows replaced by rows of an obstacle 1 km away (a bug in (a)), the
    true-rectangle samples (f) still refuse the forged cell."""
    import corral.certify as C

    sc = small_planned.scenario
    _, bad, _ = cspace_files
    real = C.cobstacle_rows
    monkeypatch.setattr(C, "cobstacle_rows",
                        lambda piece, sl, margin: real(np.asarray(piece) + 1000.0, sl, margin))
    rep = certify_file(sc, bad, samples=16)
    kinds = {v.kind for v in rep.violations if v.cell == FORGED}
    assert "sample" in kinds and "cobstacle" not in kinds
    v = next(x for x in rep.violations if x.kind == "sample" and x.cell == FORGED)
    assert v.value < sc.workspace.clearance
    assert clearance(np.array(v.witness)[None, :], sc.workspace.blocked)[0] == v.value


def test_an_lp_the_solver_cannot_settle_is_not_safe(small_planned, monkeypatch):
    """No verdict rests on the solver's status: when no LP ends optimal, nothing is proved."""
    real_init = _Solver.__init__

    class NoRun:  # HiGHS that never runs: every model stays "not set", never optimal
        def __init__(self, h):
            self._h = h

        def __getattr__(self, k):
            return getattr(self._h, k)

        def run(self):
            return None

    def init(self, feas):
        real_init(self, feas)
        self.h = NoRun(self.h)

    monkeypatch.setattr(_Solver, "__init__", init)
    rep = certify_graph(small_planned.scenario, small_planned.graph, samples=0)
    assert not rep.ok and {v.kind for v in rep.violations} == {"uncertified"}
    assert len(rep.unsafe_cells) == len(small_planned.cspace.cells)


def test_the_duality_bound_bounds_the_maximum():
    from corral.certify import _LP

    s = _Solver(1e-9)
    M = np.array([[1.0, 0], [0, 1.0], [1.0, 1.0]])
    lps = [_LP(M, np.array([1.0, 2.0, 2.5]), np.array([1.0, 1.0]), np.full(2, -10.0),
               np.full(2, 10.0)),
           _LP(M, np.array([1.0, 2.0, 2.5]), np.array([1.0, 0.0]), np.full(2, -10.0),
               np.full(2, 10.0), np.array([[0.0, 1.0]]), np.array([2.0]))]
    got = s.solve(lps)
    assert got[0].value == pytest.approx(2.5) and 2.5 <= got[0].bound <= 2.5 + 1e-9
    assert got[1].value == pytest.approx(0.5) and 0.5 <= got[1].bound <= 0.5 + 1e-9
    assert all(g.feasible for g in got)
    # a deliberately poor solution still gets a valid (tightened) bound
    t = s.tighten(lps[0], got[0]._replace(bound=math.inf))
    assert 2.5 <= t.bound <= 2.5 + 1e-9


def test_meta_of_a_forged_file_is_not_what_certifies_it(small_planned, cspace_files):
    """Counts and hashes in meta are claims: certification reports its own counts."""
    _, bad, _ = cspace_files
    rep = certify_file(small_planned.scenario, bad)
    assert rep.cells == read_meta(bad)["cells"] == len(small_planned.cspace.cells)
    assert rep.checksum_ok is None and rep.file_kind == "cspace"
