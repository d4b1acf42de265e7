"""Spacing is a guarantee (issue 12 item 1, docs/robots.md "Spacing"): the planner plans with
the group's rows, the layout fits every allowed shape, the controllers keep discs apart by
construction, and ``corral check`` fails on an overlap."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from corral import jobs, scenario_from_dict
from corral.cli import main
from corral.pipeline import plan_scenario, planning_scenario
from corral.robots import group_layout
from corral.robots.controllers import (
    SPACING_MARGIN,
    STEP_CAP,
    formation_targets,
    jittered_grid,
    safe_step,
    spacing_ratio,
    spacing_scale,
)
from corral.scenario import Abstraction, Group
from corral.tolerance import DEFAULT_TOL

from .test_check import _reseal, _robot_rows, _write_robot_rows

R = 0.15
TOL = DEFAULT_TOL


def trap_dict(door: tuple[float, float] = (1.4, 2.6), robots: int = 6,
              rows: tuple[float, float] = (0.8, 2.0), wh: tuple[float, float] = (1.6, 3.2),
              side: float = 1.3) -> dict:
    """The issue's trap scene: two rooms, a door in a 0.2 m wall, shape rows that allow 0.8 m
    sides, 6 robots of radius 0.15 m (a 2 x 3 grid needs h >= 0.9, a 3 x 2 one w >= 0.9)."""
    lo, hi = door
    return {
        "name": "trap",
        "workspace": {
            "boundary": [[0, 0], [8, 0], [8, 4], [0, 4]],
            "obstacles": [[[3.9, 0], [4.1, 0], [4.1, lo], [3.9, lo]],
                          [[3.9, hi], [4.1, hi], [4.1, 4], [3.9, 4]]],
            "clearance": 0.05,
        },
        "abstraction": {"slice_deg": 10, "slice_offset_deg": -5, "width": list(rows),
                        "height": list(rows), "w_plus_h": list(wh)},
        "start": {"x": 1.5, "y": 2.0, "theta_deg": 0, "width": side, "height": side},
        "goal": {"x": 6.5, "y": 2.0, "theta_deg": 0, "width": side, "height": side},
        "group": {"robots": robots, "radius": R, "controller": "formation"},
    }


def nopath_dict() -> dict:
    """A door only shapes with a side <= ~0.87 m pass; 9 robots need a 3 x 3 grid (w, h >= 0.9;
    5 x 2 needs w >= 1.5, the largest width): the group's rows close it."""
    return trap_dict(door=(1.475, 2.525), robots=9, rows=(0.8, 1.5), wh=(1.6, 3.0), side=1.2)


@pytest.fixture(scope="module")
def trap_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("trap") / "trap.toml"
    p.write_text(_toml(trap_dict()))
    return p


# --------------------------------------------------------------------------------------------
# the trap reproduced, and closed


def test_trap_scene_reproduces_the_issue_with_the_scenarios_rows_alone():
    """Planned with the scenario's rows only (what corral did), the route squeezes the
    rectangle below what the group needs: the 2 x 3 grid's targets are closer than 2r there."""
    sc = scenario_from_dict(trap_dict())
    lonely = sc.with_(group=Group(1, R, "formation"))  # a group that adds no rows
    assert planning_scenario(lonely)[0] is lonely
    res = jobs.run(lonely, robots=False)
    h_min = float(res.run.states[:, 4].min())
    w_min = float(res.run.states[:, 3].min())
    assert min(h_min, w_min) < 0.9  # the route uses a shape too small for a 2 x 3 or 3 x 2 grid
    side = w_min if w_min < h_min else h_min
    pitch = (side - 2 * R) / 2  # a 3-robot line of the grid across that side
    assert pitch < 2 * R


def test_trap_rows_are_tightened_and_recorded(trap_file, tmp_path, capsys):
    sc = scenario_from_dict(trap_dict())
    planned_sc, layout = planning_scenario(sc)
    assert layout.tightened and planned_sc is not sc
    assert sorted(layout.grid) == [2, 3]
    # exactly one side row added (either orientation), at 2r + 2 * 2r
    added = [planned_sc.abstraction.width[0], planned_sc.abstraction.height[0]]
    assert sorted(added) == pytest.approx([0.8, 0.9])
    assert planned_sc.cspace_hash != sc.cspace_hash
    assert main(["plan", str(trap_file), "--out", str(tmp_path / "p"), "--no-figures",
                 "--coverage-samples", "0"]) == 0
    out = capsys.readouterr().out
    assert "tightened the scenario's" in out and "0.9" in out
    pj = json.loads((tmp_path / "p" / "plan.json").read_text())
    assert pj["group"]["tightened"] is True
    assert pj["group"]["rows_added"] in ("h ≥ 0.9", "w ≥ 0.9")
    assert pj["cspace_hash"] == planned_sc.cspace_hash
    assert main(["show", str(trap_file), "--out", str(tmp_path / "s")]) == 0
    assert "tightened the scenario's" in capsys.readouterr().out


@pytest.mark.parametrize("controller", ["formation", "voronoi", "navigation"])
def test_trap_scene_keeps_every_pair_apart(controller):
    sc = scenario_from_dict(trap_dict())
    res = jobs.run(sc, controller=controller, seed=3)
    assert res.ok
    g = res.robots
    assert g is not None and g.n_robots == 6
    d = g.min_distance_per_sample
    assert d.shape == g.t.shape
    assert float(np.min(d)) >= 2 * R  # at every sample, exactly
    # every shape of the route satisfies the group's rows
    lay = res.planned.layout
    assert lay is not None and lay.controller == controller
    V = res.run.states[:, 3:5]
    assert np.all(V[:, 0] >= lay.abstraction.width[0] - TOL.feas)
    assert np.all(V[:, 1] >= lay.abstraction.height[0] - TOL.feas)


def test_trap_run_and_check_pass_and_a_planted_overlap_fails(trap_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(trap_file), "--out", str(out), "--controller", "voronoi",
                 "--no-figures"]) == 0
    assert main(["check", str(trap_file), str(out)]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    Rw = _robot_rows(bad)
    k = len(Rw) // 2
    t = Rw[k, 0]
    at = np.flatnonzero(Rw[:, 0] == t)
    # robot 1 onto robot 0's spot plus 0.2 m towards robot 1 (both stay inside: the inner box
    # is convex and the move is along their segment)
    p0, p1 = Rw[at[0], 2:4], Rw[at[1], 2:4]
    Rw[at[1], 2:4] = p0 + 0.2 * (p1 - p0) / np.linalg.norm(p1 - p0)
    _write_robot_rows(bad, Rw)
    summary = json.loads((bad / "summary.json").read_text())
    summary["min_robot_distance"] = 0.2
    (bad / "summary.json").write_text(json.dumps(summary))
    _reseal(bad)
    assert main(["check", str(trap_file), str(bad)]) == 4
    err = capsys.readouterr().err
    assert "robot_overlap" in err and "robots 0 and 1" in err
    assert f"t={t:.6g} s" in err


def test_check_refuses_a_forged_group_claim(trap_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(trap_file), "--out", str(out), "--no-figures"]) == 0
    pj = json.loads((out / "plan.json").read_text())
    pj["group"]["tightened"] = False
    (out / "plan.json").write_text(json.dumps(pj))
    _reseal(out)
    capsys.readouterr()
    assert main(["check", str(trap_file), str(out)]) == 4
    assert "plan.json group" in capsys.readouterr().err


def test_no_path_because_of_the_group_names_the_group(tmp_path, capsys):
    sc = scenario_from_dict(nopath_dict())
    res = jobs.plan(sc)
    assert not res.ok and res.explanation is not None
    ex = res.explanation
    assert ex.verdict == "group" and ex.group is not None and ex.group.user_route
    assert "The robot group closes it" in ex.text and "w ≥ 0.9, h ≥ 0.9" in ex.text
    assert res.plan_json["explanation"]["group"]["user_route"] is True
    # the scenario's rows alone do leave a route
    alone = sc.with_(group=Group(1, R, "formation"))
    assert plan_scenario(alone).plan is not None
    # the CLI: exit 3, the group named on stdout
    p = tmp_path / "nopath.toml"
    d = nopath_dict()
    p.write_text(_toml(d))
    assert main(["plan", str(p), "--out", str(tmp_path / "o"), "--coverage-samples", "0"]) == 3
    assert (tmp_path / "o" / "no_path.png").is_file()  # the figure names the verdict too
    captured = capsys.readouterr()
    assert "The robot group closes it" in captured.out
    assert "error" in captured.err and "Traceback" not in captured.err


def test_a_group_that_fits_no_shape_is_a_scenario_error(tmp_path, capsys):
    d = trap_dict(robots=60)  # a 60-robot group needs far more than 2 m sides
    p = tmp_path / "crowd.toml"
    p.write_text(_toml(d))
    assert main(["plan", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "group.robots" in err and "keep their spacing" in err
    assert len(err.strip().splitlines()) == 1


def _toml(d: dict) -> str:
    ws, ab, g = d["workspace"], d["abstraction"], d["group"]
    lines = [f'name = "{d["name"]}"', "[workspace]", f"boundary = {ws['boundary']}",
             f"obstacles = {ws['obstacles']}", f"clearance = {ws['clearance']}",
             "[abstraction]", *(f"{k} = {json.dumps(v)}" for k, v in ab.items())]
    for k in ("start", "goal"):
        lines += [f"[{k}]", *(f"{kk} = {json.dumps(vv)}" for kk, vv in d[k].items())]
    lines += ["[group]", *(f"{k} = {json.dumps(v)}" for k, v in g.items())]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# the layout: every shape the rows allow keeps the spacing


@st.composite
def rows_and_group(draw):
    n = draw(st.integers(1, 40))
    r = draw(st.floats(0.02, 0.3))
    w0 = draw(st.floats(0.1, 3.0))
    h0 = draw(st.floats(0.1, 3.0))
    w1 = w0 + draw(st.floats(0.05, 6.0))
    h1 = h0 + draw(st.floats(0.05, 6.0))
    lo = draw(st.floats(0.0, w0 + h0 + 0.5 * (w1 - w0 + h1 - h0)))
    ctrl = draw(st.sampled_from(["formation", "voronoi", "navigation"]))
    return n, r, Abstraction(slice_deg=10, width=(w0, w1), height=(h0, h1),
                             w_plus_h=(lo, math.inf)), ctrl


@settings(max_examples=150, deadline=None)
@given(rows_and_group(), st.integers(0, 2**31 - 1))
def test_the_chosen_layout_keeps_spacing_at_every_allowed_shape(case, seed):
    n, r, ab, ctrl = case
    if len(ab.shape_vertices) < 3:
        return
    try:
        lay = group_layout(ab, Group(n, r, ctrl), tol=TOL)
    except ValueError:
        # refused only when no grid's rows leave a shape (w_plus_h has no upper bound here)
        for nc in range(1, n + 1):
            nr = -(-n // nc)
            kx, ky = ((nc if nc > 1 else 0, nr if nr > 1 else 0) if ctrl == "navigation"
                      else (nc - 1, nr - 1))
            assert not (2 * r * (1 + kx) < ab.width[1] - 1e-9
                        and 2 * r * (1 + ky) < ab.height[1] - 1e-9)
        return
    V = np.asarray(lay.abstraction.shape_vertices)
    assert len(V) >= 3
    # the tightened polygon is inside the user's: only lower bounds were raised
    assert lay.abstraction.width[1] == ab.width[1] and lay.abstraction.height[1] == ab.height[1]
    assert lay.abstraction.width[0] >= ab.width[0] and lay.abstraction.height[0] >= ab.height[0]
    if not lay.tightened:
        assert lay.abstraction is ab
    if np.any(lay.half_min <= 0):
        # a shape of side exactly 2r (a single line of robots, rows allowing w = 2r): no room
        # to move; the simulation refuses such a rectangle too (RobotError)
        assert np.all(lay.half_min > -TOL.feas)
        with pytest.raises(ValueError):
            _ = lay.scale
        return
    rng = np.random.default_rng(seed)
    # random shapes of the polygon (convex combinations of its vertices) and its vertices
    wts = rng.dirichlet(np.ones(len(V)), size=20)
    shapes = np.vstack([V, wts @ V])
    xi = lay.targets()
    z0 = lay.initial_zeta(rng)
    assert np.all(np.abs(z0) <= 1.0)
    assert spacing_ratio(z0, lay.scale) >= 1.0 - SPACING_MARGIN
    for w, h in shapes:
        A = np.array([w / 2 - r, h / 2 - r])
        assert np.all(A >= lay.half_min - TOL.feas)
        for Z in (xi, z0):
            P = Z * A
            if n > 1:
                D = np.linalg.norm(P[:, None] - P[None], axis=-1)
                D[np.diag_indices(n)] = np.inf
                assert D.min() >= 2 * r * (1 - 1e-12)


def test_the_layout_picks_the_orientation_that_fits():
    """6 robots: 3 x 2 needs w >= 0.9, h >= 0.6; 2 x 3 needs w >= 0.6, h >= 0.9. With h allowed
    down to 0.8 only 3 x 2 fits every shape (and nothing is tightened); transposed, 2 x 3."""
    ab = Abstraction(slice_deg=10, width=(0.95, 2.0), height=(0.8, 2.0))
    lay = group_layout(ab, Group(6, R, "formation"), tol=TOL)
    assert lay.grid == (3, 2) and not lay.tightened
    ab2 = Abstraction(slice_deg=10, width=(0.8, 2.0), height=(0.95, 2.0))
    lay2 = group_layout(ab2, Group(6, R, "formation"), tol=TOL)
    assert lay2.grid == (2, 3) and not lay2.tightened


# --------------------------------------------------------------------------------------------
# the safety filter


@pytest.mark.parametrize("n,grid", [(2, (2, 1)), (9, (3, 3)), (40, (7, 6)), (300, (18, 17))])
def test_safe_step_never_lets_two_robots_closer_than_one(n, grid):
    rng = np.random.default_rng(n)
    r = 0.1
    half_min = np.array([(grid[0] - 1) * r, (grid[1] - 1) * r]) * 1.02 + 1e-3
    sig = spacing_scale(half_min, r)
    z = jittered_grid(n, grid, 1.0, sig, rng)
    assert spacing_ratio(z, sig) >= 1.0
    for step in range(60):
        # adversarial proposals: everybody towards one point, or random jumps
        prop = (np.zeros_like(z) if step % 3 == 0 else z + rng.normal(scale=0.5, size=z.shape))
        new = safe_step(z, prop, sig)
        assert np.all(np.abs(new) <= 1.0)
        assert np.all(np.linalg.norm((new - z) * sig, axis=1) <= STEP_CAP * (1 + 1e-12))
        assert spacing_ratio(new, sig) >= 1.0
        z = new


def test_safe_step_moves_freely_when_nothing_is_near_and_keeps_a_close_pair_from_closing():
    sig = np.array([1.0, 1.0])
    z = np.array([[-0.5, 0.0], [0.5, 0.0]])  # η-distance 1: exactly spaced
    # proposals away from each other: accepted as they are (within the step cap)
    prop = z + [[-0.1, 0.05], [0.1, -0.05]]
    assert np.allclose(safe_step(z, prop, sig), prop)
    # straight at each other: held at distance 1
    new = safe_step(z, z[::-1], sig)
    assert np.linalg.norm(new[0] - new[1]) >= 1.0
    # a pair already too close (0.4) never gets closer along its line
    z2 = np.array([[-0.2, 0.0], [0.2, 0.0]])
    new2 = safe_step(z2, z2[::-1], sig)
    assert new2[1, 0] - new2[0, 0] >= 0.4 - 1e-12


def test_safe_step_refuses_bad_input():
    from corral.robots import RobotError

    with pytest.raises(RobotError):
        safe_step(np.zeros((3, 2)), np.zeros((2, 2)), [1.0, 1.0])
    with pytest.raises(RobotError):
        safe_step(np.full((2, 2), np.nan), np.zeros((2, 2)), [1.0, 1.0])
    with pytest.raises(RobotError):
        spacing_scale([0.0, 1.0], 0.1)


def test_formation_targets_at_the_smallest_shape_are_two_radii_apart():
    ab = Abstraction(slice_deg=10, width=(0.8, 2.0), height=(0.8, 2.0))
    for ctrl in ("formation", "voronoi", "navigation"):
        lay = group_layout(ab, Group(6, R, ctrl), tol=TOL)
        P = formation_targets(6, lay.grid, lay.spread) * lay.half_min
        D = np.linalg.norm(P[:, None] - P[None], axis=-1) + np.eye(6) * 9
        assert D.min() >= 2 * R * (1 - 1e-12)


def test_check_robots_ignores_a_heading_column(trap_file, tmp_path):
    """Unicycle runs write ``t, robot, x, y, heading``: the discs are checked the same way, and
    an overlap is still found."""
    from corral import load_scenario
    from corral.verify import check_robots, read_run

    out = tmp_path / "run"
    assert main(["run", str(trap_file), "--out", str(out), "--no-figures"]) == 0
    sc = load_scenario(trap_file)
    rf = read_run(out)
    R4 = rf.robots[:, :4]
    R5 = np.column_stack([R4, np.linspace(-3, 3, len(R4))])
    v4, m4 = check_robots(sc, rf.t, rf.states, R4)
    v5, m5 = check_robots(sc, rf.t, rf.states, R5)
    assert v4 == v5 == [] and m4 == m5
    R5[1, 2:4] = R5[0, 2:4] + [0.01, 0.0]  # robot 1 onto robot 0 at the first sample
    v5, _ = check_robots(sc, rf.t, rf.states, R5)
    assert [v.kind for v in v5 if v.kind == "robot_overlap"] == ["robot_overlap"]


def test_the_filter_keeps_voronoi_apart_where_the_bare_law_does_not():
    """A breathing, turning rectangle (±30 % shape, as benchmarks/scaling.py but harder): Lloyd
    coverage alone brings discs closer than 2r; with the buffered cells (the default) never."""
    from corral.robots import simulate_group

    t = np.linspace(0.0, 20.0, 401)
    w = 3.0 * (1 + 0.3 * np.sin(0.6 * t))
    h = 3.0 * (1 - 0.3 * np.sin(0.6 * t))
    S = np.column_stack([0.1 * t, np.zeros_like(t), 0.2 * t, w, h])
    n, r = 25, 0.2  # 5 x 5 grid: pitch at the smallest shape (2.1 - 0.4)/4 = 0.425 >= 0.4
    kw = dict(rng=np.random.default_rng(0), gain=4.0, tol=TOL)
    bare = simulate_group(t, S, Group(n, r, "voronoi"), spacing=False, **kw)
    safe = simulate_group(t, S, Group(n, r, "voronoi"), **kw)
    assert bare.min_robot_distance < 2 * r
    assert safe.min_robot_distance >= 2 * r
    assert safe.robots_inside and bare.robots_inside


def test_a_scene_without_a_group_table_is_planned_alone():
    """No [group]: no robots described, so the default group's rows are not added (the scene's
    plans, hashes and stored C-spaces stay as they were); a [group] table adds them."""
    d = trap_dict()
    del d["group"]
    sc = scenario_from_dict(d)
    assert planning_scenario(sc) == (sc, None)
    p = plan_scenario(sc)
    assert p.layout is None and "group" not in jobs.plan(sc).plan_json
    d["group"] = {"robots": 9, "radius": R}  # the default group, said explicitly
    sc2 = scenario_from_dict(d)
    planned, layout = planning_scenario(sc2)
    assert layout is not None and layout.tightened and planned.cspace_hash != sc2.cspace_hash


def test_unicycle_rows_keep_the_controlled_points_discs_apart():
    """A unicycle is driven through a point ε ahead of its axle, whose disc has radius r + ε:
    the group's rows are those of that radius."""
    ab = Abstraction(slice_deg=10, width=(0.5, 3.0), height=(0.5, 3.0))
    holo = group_layout(ab, Group(9, R, "formation"), tol=TOL)
    uni = Group(9, R, "formation", kinematics="unicycle", lookahead=0.05)
    lay = group_layout(ab, uni, tol=TOL)
    assert lay.radius == pytest.approx(R + 0.05)
    assert lay.requirement.width_min == pytest.approx(3 * 2 * (R + 0.05))
    assert lay.requirement.width_min > holo.requirement.width_min


def test_corral_run_fails_when_discs_overlap(trap_file, tmp_path, monkeypatch, capsys):
    """`corral run` answers an overlap as `corral check` does (exit 4), not with exit 0: with
    the buffered-cell filter switched off, bare Lloyd steps bring discs within 2r on the trap."""
    import corral.robots.simulate as simulate

    monkeypatch.setattr(simulate, "safe_step", lambda zeta, proposed, sigma: proposed)
    out = tmp_path / "run"
    code = main(["run", str(trap_file), "--out", str(out), "--controller", "voronoi",
                 "--no-figures"])
    err = capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["min_robot_distance"] < 2 * R  # the bare law did overlap
    assert code == 4 and "overlap" in err
