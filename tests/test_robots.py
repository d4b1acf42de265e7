"""Robots inside the abstraction: containment, spacing, frame motion, shape rows, outputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from corral.robots import (
    AbstractionTrajectory,
    RobotError,
    check_group_fits,
    choose_grid,
    coverage_requirement,
    formation_targets,
    grid_requirement,
    grid_shape,
    navigation_kappa,
    navigation_value,
    read_robots_csv,
    robots_rows,
    robots_summary,
    simulate_group,
    to_local,
    verify_robots,
    voronoi_centroids,
    world_positions,
    write_robots_csv,
)
from corral.robots.controllers import navigation_field
from corral.scenario import CONTROLLERS, Abstraction, Group
from corral.tolerance import DEFAULT_TOL

TOL = DEFAULT_TOL
R = 0.15


def moving_box(duration: float = 8.0, dt: float = 0.05, *, w0: float = 3.0, h0: float = 2.6,
               dw: float = 1.2, dh: float = 0.9, omega: float = 0.6):
    """A rectangle that translates, turns and reshapes (shrinks to w0 - dw, h0 - dh)."""
    t = np.arange(0.0, duration + dt / 2, dt)
    w = w0 - dw * np.sin(np.pi * t / duration) ** 2
    h = h0 - dh * np.sin(2 * np.pi * t / duration) ** 2
    states = np.column_stack([0.7 * t, 0.5 * np.sin(t), omega * t, w, h])
    return t, states


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# --------------------------------------------------------------------------------------------
# containment


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("init", ["random", "jittered", "targets"])
def test_containment_on_a_translating_turning_shrinking_box(controller, init):
    if controller == "voronoi" and init == "targets":
        init = "jittered"
    t, S = moving_box()
    run = simulate_group(t, S, Group(9, R, controller), rng=rng(1), init=init, tol=TOL)
    assert run.positions.shape == (t.size, 9, 2)
    assert run.robots_inside
    assert run.max_robot_escape <= TOL.feas
    # the world positions are the composition c + R ℓ of the local ones
    assert np.allclose(to_local(run.states, run.positions), run.local, atol=TOL.feas)
    # and an independent check (GEOS) on the CSV rows agrees
    assert verify_robots(t, S, robots_rows(run), R, tol=TOL) == []


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), controller=st.sampled_from(CONTROLLERS),
       n=st.integers(1, 25), omega=st.floats(-2.0, 2.0), shrink=st.floats(0.0, 0.6))
def test_containment_on_random_trajectories(seed, controller, n, omega, shrink):
    g = np.random.default_rng(seed)
    t = np.arange(0.0, 3.0 + 1e-9, 0.05)
    knots = np.linspace(t[0], t[-1], 5)
    grid = grid_shape(n)
    req = grid_requirement(n, R, 2 * R, grid, (1.0, 1.0))
    wmin, hmin = req.width_min + 0.1, req.height_min + 0.1
    wk = wmin * (1 + g.uniform(0, 1, 5) * (1 - shrink) + shrink * (knots == knots[0]))
    hk = hmin * (1 + g.uniform(0, 1, 5))
    S = np.column_stack([
        np.interp(t, knots, g.uniform(-3, 3, 5)), np.interp(t, knots, g.uniform(-3, 3, 5)),
        omega * t + np.interp(t, knots, g.uniform(-1, 1, 5)),
        np.interp(t, knots, wk), np.interp(t, knots, hk)])
    run = simulate_group(t, S, Group(n, R, controller), rng=g, init="random",
                         gain=float(g.uniform(0.5, 30.0)), tol=TOL)
    assert run.robots_inside, run.max_robot_escape
    assert verify_robots(t, S, robots_rows(run), R, tol=TOL) == []


def test_theta_is_unwrapped():
    t, S = moving_box(duration=4.0, omega=2.0)
    Sw = S.copy()
    Sw[:, 2] = np.mod(Sw[:, 2] + np.pi, 2 * np.pi) - np.pi  # wrapped to [-pi, pi)
    a = simulate_group(t, S, Group(9, R, "formation"), rng=rng(3), tol=TOL)
    b = simulate_group(t, Sw, Group(9, R, "formation"), rng=rng(3), tol=TOL)
    assert np.allclose(a.positions, b.positions, atol=1e-9)
    assert a.time_scale_margin == pytest.approx(b.time_scale_margin)


# --------------------------------------------------------------------------------------------
# spacing


def test_formation_spacing_is_the_grid_pitch():
    t, S = moving_box()
    run = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", tol=TOL)
    pitch = np.minimum((S[:, 3] - 2 * R) / 2, (S[:, 4] - 2 * R) / 2)  # 3 x 3, spread 1
    assert np.all(run.min_distance_per_sample >= pitch - TOL.feas)
    assert np.allclose(run.min_distance_per_sample, pitch, atol=1e-9)


def test_formation_at_the_minimum_shape_has_spacing_d_min():
    d_min = 0.4
    req = grid_requirement(9, R, d_min, (3, 3))
    t = np.array([0.0, 1.0, 2.0])
    S = np.array([[0, 0, 0, 3.0, 3.0], [1, 0, 0.3, req.width_min, req.height_min],
                  [2, 0, 0.6, req.width_min, req.height_min]])
    run = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", gain=50.0,
                         tol=TOL)
    assert run.robots_inside
    assert run.min_distance_per_sample[-1] == pytest.approx(d_min, abs=1e-9)
    assert run.min_robot_distance >= d_min - TOL.feas


def test_jittered_start_keeps_spacing_for_formation_and_voronoi():
    t, S = moving_box(dw=0.0, dh=0.0)  # no shrinking: the jittered spacing is kept
    for ctrl in ("formation", "voronoi"):
        run = simulate_group(t, S, Group(16, R, ctrl), rng=rng(5), init="jittered", tol=TOL)
        assert run.min_distance_per_sample[0] >= 2 * R - TOL.feas
        assert run.min_robot_distance >= 2 * R, ctrl


def test_voronoi_spreads_robots_to_at_least_two_radii():
    # Lloyd's method guarantees no spacing; measured: from a random start (even overlapping
    # discs) the coverage configuration ends well above 2 r on this trajectory.
    t, S = moving_box(duration=12.0)
    run = simulate_group(t, S, Group(25, 0.1, "voronoi"), rng=rng(7), init="random", tol=TOL)
    assert run.robots_inside
    settled = run.min_distance_per_sample[t > 6.0]
    assert settled.min() >= 2 * 0.1


def test_navigation_spacing_is_measured_not_guaranteed():
    # The navigation functions only know the box, not the other robots; from a jittered start
    # the robots approach the targets along their own flow lines. We assert what we measure
    # on this trajectory: above 2 r.
    t, S = moving_box()
    run = simulate_group(t, S, Group(9, R, "navigation"), rng=rng(2), init="jittered", tol=TOL)
    assert run.robots_inside
    assert run.min_robot_distance >= 2 * R


# --------------------------------------------------------------------------------------------
# the frame-motion term and the shape feed-forward


def turning_box(omega: float = 1.5, duration: float = 4.0, dt: float = 0.01):
    t = np.arange(0.0, duration + dt / 2, dt)
    S = np.column_stack([0.5 * t, 0.2 * t, omega * t, np.full_like(t, 3.0),
                         np.full_like(t, 2.0)])
    return t, S


def test_turning_rectangle_keeps_stationary_targets_fixed_in_the_local_frame():
    t, S = turning_box()
    run = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", gain=5.0,
                         tol=TOL)
    g = formation_targets(9, (3, 3)) * (np.array([1.5, 1.0]) - R)
    assert np.max(np.abs(run.local - g[None])) <= TOL.feas
    assert run.robots_inside


def test_without_the_frame_motion_term_robots_drift_and_escape():
    omega, k = 1.5, 5.0
    t, S = turning_box(omega)
    run = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", gain=k,
                         frame_motion=False, max_step=0.05, tol=TOL)
    g = formation_targets(9, (3, 3)) * (np.array([1.5, 1.0]) - R)
    drift = np.linalg.norm(run.local[-1] - g, axis=1)
    # steady state of  ė = -k e - ω J (g + e):  |e| = ω |g| / sqrt(k² + ω²)
    theory = omega * np.linalg.norm(g, axis=1) / math.hypot(k, omega)
    assert np.allclose(drift, theory, rtol=0.05, atol=TOL.feas)
    assert not run.robots_inside
    assert run.max_robot_escape > 0.1


def test_composed_world_velocity_matches_the_motion():
    # p = c + R(θ) ℓ with ℓ fixed: the central difference of p must match ṗ = ċ + θ̇ J R ℓ up
    # to its truncation error dt² |p'''| / 6, |p'''| = ω³ |ℓ| on this trajectory.
    omega = 1.5
    t, S = turning_box(omega)
    run = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", gain=5.0,
                         tol=TOL)
    dt = t[1] - t[0]
    fd = (run.positions[2:] - run.positions[:-2]) / (2 * dt)
    bound = dt**2 * omega**3 * np.max(np.linalg.norm(run.local, axis=-1)) / 6
    err = np.max(np.linalg.norm(fd - run.velocities[1:-1], axis=-1))
    assert err <= 1.01 * bound
    # dropping the middle term of the composition is visible in the velocities
    no = simulate_group(t, S, Group(9, R, "formation"), rng=None, init="targets", gain=5.0,
                        frame_motion=False, tol=TOL)
    # at t = 0 both runs have ℓ = g; the velocities differ by exactly the term θ̇ J R ℓ
    gap = np.linalg.norm(no.velocities[0] - run.velocities[0], axis=-1)
    arm = np.linalg.norm(run.local[0], axis=-1)
    assert np.allclose(gap, omega * arm, rtol=1e-12, atol=1e-12)
    assert np.max(gap) > 100 * bound


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_needs_the_frame_motion_term(controller):
    t, S = turning_box(omega=1.5, dt=0.05)
    kw = dict(rng=rng(8), init="jittered", gain=5.0, tol=TOL)
    good = simulate_group(t, S, Group(9, R, controller), **kw)
    bad = simulate_group(t, S, Group(9, R, controller), frame_motion=False, **kw)
    assert good.robots_inside
    assert not bad.robots_inside


def test_shape_feedforward_is_needed_when_the_box_shrinks():
    t = np.arange(0.0, 2.0 + 1e-9, 0.05)
    S = np.column_stack([t * 0, t * 0, t * 0, 3.0 - 0.8 * t, 2.5 - 0.5 * t])
    kw = dict(rng=None, init="targets", gain=2.0, tol=TOL)
    good = simulate_group(t, S, Group(9, R, "formation"), **kw)
    bad = simulate_group(t, S, Group(9, R, "formation"), shape_feedforward=False, **kw)
    assert good.robots_inside
    assert not bad.robots_inside and bad.max_robot_escape > 0.1


def test_time_scale_margin():
    omega = 0.8
    t, S = turning_box(omega, dt=0.05)
    run = simulate_group(t, S, Group(9, R, "formation"), rng=rng(), gain=4.0, tol=TOL)
    assert run.abstraction_rate == pytest.approx(omega)
    assert run.time_scale_margin == pytest.approx(4.0 / omega)
    auto = simulate_group(t, S, Group(9, R, "formation"), rng=rng(), time_scale=25.0, tol=TOL)
    assert auto.time_scale_margin == pytest.approx(25.0)
    tr = AbstractionTrajectory.from_arrays(*moving_box(), tol=TOL)
    A = tr.states[:, 3:5] / 2 - R
    assert tr.max_relative_rate(R) >= np.max(np.abs(tr.sample_rates[:, 3:5]) / 2 / A)


# --------------------------------------------------------------------------------------------
# controllers


def test_voronoi_centroids_match_shapely_cells():
    g = rng(11)
    a, b = 2.5, 1.5
    P = g.uniform(-1, 1, (60, 2)) * [a, b]
    C, area = voronoi_centroids(P, [a, b], tol=TOL)
    box = shapely.box(-a, -b, a, b)
    cells = shapely.get_parts(shapely.voronoi_polygons(shapely.multipoints(P), extend_to=box))
    cells = shapely.intersection(cells, box)
    owner = [int(np.flatnonzero(shapely.contains_xy(c, P[:, 0], P[:, 1]))[0]) for c in cells]
    ref = np.array([[c.centroid.x, c.centroid.y] for c in cells])
    assert np.allclose(C[owner], ref, atol=1e-9)
    assert np.allclose(area[owner], shapely.area(cells), atol=1e-9)
    assert area.sum() == pytest.approx(4 * a * b)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7])
def test_voronoi_centroids_small_groups_tile_the_box(n):
    P = rng(n).uniform(-1, 1, (n, 2)) * [1.0, 2.0]
    C, area = voronoi_centroids(P, [1.0, 2.0], tol=TOL)
    assert area.sum() == pytest.approx(8.0)
    assert np.all(np.abs(C) <= [1.0, 2.0])


def test_navigation_function_decreases_and_converges_on_a_static_box():
    t = np.arange(0.0, 6.0 + 1e-9, 0.05)
    S = np.tile([1.0, 2.0, 0.3, 3.0, 2.0], (t.size, 1))
    run = simulate_group(t, S, Group(9, R, "navigation"), rng=rng(4), init="random", gain=3.0,
                         spacing=False, tol=TOL)
    A = np.array([1.5, 1.0]) - R
    Z = run.local / A
    kappa = navigation_kappa(run.targets)
    phi = np.array([navigation_value(z, run.targets, kappa) for z in Z])
    assert np.all(np.diff(phi, axis=0) <= 1e-12)
    assert np.max(np.abs(Z[-1] - run.targets)) < 1e-3
    assert np.all(phi < 1)


def test_navigation_kappa_leaves_only_the_goal_critical():
    xi = formation_targets(9, (3, 3), (2 / 3, 2 / 3))
    kappa = navigation_kappa(xi)
    z = np.stack(np.meshgrid(np.linspace(-0.999, 0.999, 181),
                             np.linspace(-0.999, 0.999, 181)), -1).reshape(-1, 2)
    for j in range(9):
        F = navigation_field(z, np.broadcast_to(xi[j], z.shape), np.full(len(z), kappa[j]))
        speed = np.linalg.norm(F, axis=1)
        far = np.linalg.norm(z - xi[j], axis=1) > 0.05
        # no critical point away from the goal: the field never (nearly) vanishes there
        assert speed[far].min() > 1e-4


def test_formation_targets_and_grid():
    assert grid_shape(9) == (3, 3)
    assert grid_shape(1000) == (32, 32)
    xi = formation_targets(9, (3, 3))
    assert sorted(set(np.round(xi[:, 0], 12))) == [-1.0, 0.0, 1.0]
    xi7 = formation_targets(7, (3, 3))  # the partial top row is centred
    top = xi7[xi7[:, 1] == 1.0]
    assert np.allclose(top[:, 0], [0.0])
    with pytest.raises(RobotError):
        formation_targets(10, (3, 3))


def test_reproducible_from_the_generator_only():
    t, S = moving_box(duration=2.0)
    a = simulate_group(t, S, Group(12, R, "voronoi"), rng=rng(9), tol=TOL)
    np.random.seed(123)  # global state must not matter
    b = simulate_group(t, S, Group(12, R, "voronoi"), rng=rng(9), tol=TOL)
    assert np.array_equal(a.positions, b.positions)
    with pytest.raises(RobotError):
        simulate_group(t, S, Group(12, R, "voronoi"), rng=None, init="random", tol=TOL)


def test_repeated_samples_are_dropped_and_jumps_refused():
    t, S = moving_box(duration=2.0)
    t2 = np.insert(t, 10, t[10])  # a cell transition logged twice (abstraction.csv does this)
    S2 = np.insert(S, 10, S[10], axis=0)
    a = simulate_group(t, S, Group(9, R, "voronoi"), rng=rng(1), tol=TOL)
    b = simulate_group(t2, S2, Group(9, R, "voronoi"), rng=rng(1), tol=TOL)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.positions, b.positions)
    assert verify_robots(t2, S2, robots_rows(b), R, tol=TOL) == []
    S2[10, 0] += 0.1
    with pytest.raises(RobotError, match="jumps"):
        simulate_group(t2, S2, Group(9, R, "voronoi"), rng=rng(1), tol=TOL)


def test_progress_and_memory_options():
    t, S = moving_box(duration=1.0)
    calls = []
    run = simulate_group(t, S, Group(9, R, "formation"), rng=rng(), record_velocities=False,
                         progress=lambda i, n: calls.append((i, n)), tol=TOL)
    ref = simulate_group(t, S, Group(9, R, "formation"), rng=rng(), tol=TOL)
    assert run.velocities is None and np.array_equal(run.positions, ref.positions)
    assert calls == [(i, t.size - 1) for i in range(1, t.size)]


def test_bad_inputs_raise():
    t, S = moving_box(duration=1.0)
    with pytest.raises(RobotError):
        simulate_group(t[::-1], S, Group(9, R), rng=rng(), tol=TOL)
    with pytest.raises(RobotError):
        simulate_group(t, S, Group(9, 2.0), rng=rng(), tol=TOL)  # rectangle too small for a robot
    with pytest.raises(RobotError):
        simulate_group(t, S, Group(9, R, "magic"), rng=rng(), tol=TOL)


# --------------------------------------------------------------------------------------------
# shape rows


def test_grid_rows():
    req = grid_requirement(9, 0.15, 0.3, (3, 3))
    assert req.width_min == pytest.approx(2 * 0.3 + 0.3)
    assert req.height_min == pytest.approx(0.9)
    assert req.w_plus_h_min == pytest.approx(1.8)
    H, K = req.rows()
    assert np.all(H @ [0.9, 0.9] <= K + TOL.feas)
    assert np.any(H @ [0.89, 0.9] > K)
    nav = grid_requirement(9, 0.15, 0.3, (3, 3), (2 / 3, 2 / 3), "navigation")
    assert nav.width_min == pytest.approx(0.3 + 3 * 0.3)  # cell centres: n_c · d_min + 2r


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 400), d=st.floats(0.3, 1.0), w=st.floats(0.4, 30), h=st.floats(0.4, 30))
def test_coverage_linear_rows_are_necessary(n, d, w, h):
    ab = Abstraction(slice_deg=20, width=(0.35, 30.0), height=(0.35, 30.0))
    req = coverage_requirement(n, 0.15, d, ab)
    assert req.inner_area_min == pytest.approx(math.sqrt(3) / 2 * n * d * d)
    fits_area = (w - 0.3) * (h - 0.3) >= req.inner_area_min and w > 0.3 and h > 0.3
    if fits_area and w <= 30 and h <= 30:
        assert req.violations(w, h, tol=TOL) == []


def test_check_group_fits():
    paper = Abstraction(slice_deg=20, width=(2.1, 5.9), height=(2.1, 5.9), w_plus_h=(4.2, 8.0))
    for ctrl in ("formation", "voronoi", "navigation"):
        assert check_group_fits(paper, Group(9, 0.15, ctrl), tol=TOL) == []
    tight = Abstraction(slice_deg=20, width=(0.8, 5.9), height=(2.1, 5.9))
    probs = check_group_fits(tight, Group(9, 0.15, "formation"), grid=(3, 3), tol=TOL)
    assert probs and all("width" in p for p in probs)
    # choosing the grid from the abstraction: a long thin range gets a long thin grid
    assert check_group_fits(tight, Group(9, 0.15, "formation"), tol=TOL) == []
    assert choose_grid(9, tight, 0.15, 0.3)[0] < 3
    crowd = check_group_fits(paper, Group(400, 0.15, "voronoi"), tol=TOL)
    assert crowd and "inner area" in crowd[0]
    assert check_group_fits(paper, Group(9, 0.15), d_min=0.2, tol=TOL)[0].startswith("d_min")


def test_grid_rows_match_simulation_spacing():
    n, d = 12, 0.35
    ab = Abstraction(slice_deg=20, width=(1.2, 4.0), height=(1.6, 4.0))
    grid = choose_grid(n, ab, R, d)
    assert check_group_fits(ab, Group(n, R), d_min=d, grid=grid, tol=TOL) == []
    t = np.array([0.0, 1.0])
    S = np.array([[0, 0, 0, 4.0, 4.0], [0, 0, 0, 1.2, 1.6]])
    run = simulate_group(t, S, Group(n, R, "formation"), rng=None, init="targets", grid=grid,
                         gain=1.0, tol=TOL)
    assert run.min_robot_distance >= d - TOL.feas


# --------------------------------------------------------------------------------------------
# outputs


def test_robots_csv_round_trip_and_verifier(tmp_path):
    t, S = moving_box(duration=2.0)
    run = simulate_group(t, S, Group(9, R, "voronoi"), rng=rng(), init="jittered", tol=TOL)
    path = write_robots_csv(tmp_path / "robots.csv", run)
    assert path.read_text().splitlines()[0] == "t,robot,x,y"
    rows = read_robots_csv(path)
    assert rows.shape == (t.size * 9, 4)
    assert np.array_equal(rows, robots_rows(run))
    assert verify_robots(t, S, rows, R, tol=TOL) == []
    summ = robots_summary(run)
    assert summ["robots_inside"] is True
    assert summ["min_robot_distance"] == run.min_robot_distance
    assert summ["max_robot_escape"] == 0.0
    # push robot 4 out at one sample: found, with the right amount
    bad = rows.copy()
    i = 10 * 9 + 4
    L = to_local(S[10:11], bad[i, 2:4][None, None, :])[0, 0]
    L[0] = S[10, 3] / 2 - R + 0.05  # 5 cm outside the inner box along body x
    L[1] = 0.0
    bad[i, 2:4] = world_positions(S[10:11], L[None, None, :])[0, 0]
    v = verify_robots(t, S, bad, R, tol=TOL)
    assert [x.robot for x in v] == [4]
    assert v[0].amount == pytest.approx(0.05, abs=1e-9)
    assert v[0].t == pytest.approx(t[10])
    # a missing row is reported
    v2 = verify_robots(t, S, rows[1:], R, tol=TOL)
    assert v2 and v2[0].kind == "rows"
    # dict rows (csv.DictReader style) are accepted
    dict_rows = [{"t": r[0], "robot": r[1], "x": r[2], "y": r[3]} for r in rows[:90]]
    assert verify_robots(t, S, dict_rows, R, tol=TOL) == []


# --------------------------------------------------------------------------------------------
# figures (smoke tests: they run and produce files / artists)


def test_plot_snapshots_and_animation(tmp_path):
    from corral.viz.robots import animate_run, plot_snapshots

    t, S = moving_box(duration=2.0)
    run = simulate_group(t, S, Group(9, R, "formation"), rng=rng(), init="jittered", tol=TOL)
    boundary = np.array([[-2, -3], [4, -3], [4, 3], [-2, 3]], float)
    obstacles = [np.array([[0.5, 2.0], [1.0, 2.0], [1.0, 2.5]], float)]
    arts = plot_snapshots(t, S, run, obstacles, boundary, times=[0.0, 1.0, 2.0])
    assert len(arts) > 6
    arts[0].axes.figure.savefig(tmp_path / "snap.png")
    assert (tmp_path / "snap.png").stat().st_size > 0
    calls = []
    out = animate_run(t, S, run, obstacles, boundary, tmp_path / "run.gif", fps=5,
                      max_frames=4, progress=lambda i, n: calls.append((i, n)))
    assert out.suffix == ".gif" and out.stat().st_size > 0
    assert calls[-1] == (4, 4)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["formation", "voronoi"])
def test_thousand_robots_stay_inside(controller):
    t, S = moving_box(w0=30.0, h0=26.0, dw=12.0, dh=9.0)
    run = simulate_group(t, S, Group(1000, R, controller), rng=rng(), init="jittered", tol=TOL)
    assert run.robots_inside
    assert run.min_robot_distance >= 2 * R - TOL.feas


# --------------------------------------------------------------------------------------------
# the whole hierarchy: planned and simulated abstraction, robots inside, re-checked from rows


def _robots_on_planned(planned, controller: str, seed: int = 0):
    from corral.control import build_feedback, control_config
    from corral.robots import group_requirement
    from corral.sim import simulate

    scen = planned.scenario
    fp = build_feedback(planned.plan, control_config(scen))
    r = simulate(fp, scen.start.as_array(), cell=planned.plan.start_cell)
    group = Group(scen.group.robots, scen.group.radius, controller)
    grid = group_requirement(group, abstraction=scen.abstraction).grid
    run = simulate_group(r.t, r.states, group, rng=rng(seed), grid=grid, rates=r.velocities,
                         tol=scen.tol)
    return r, run


@pytest.mark.parametrize("controller", ["formation", "voronoi"])
def test_paper_example_robots_stay_inside_at_every_sample(paper_planned, controller):
    r, run = _robots_on_planned(paper_planned, controller)
    assert r.reached_goal
    assert run.robots_inside and run.max_robot_escape == 0.0
    # independent re-check: GEOS on the true rectangle at every written sample
    assert verify_robots(r.t, r.states, robots_rows(run), R, tol=TOL) == []
    # spacing (measured on this example, seed 0: 0.430 m for both controllers, reached at
    # t = 0 by the initial positions; the targets are farther apart; 2 r = 0.3 m)
    assert run.min_robot_distance >= 2 * R


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_scenes_robots_stay_inside(seed):
    """Random obstacle layouts in the small scene; both controllers inside at every sample."""
    from corral import scenario_from_dict
    from corral.pipeline import plan_scenario
    from tests.conftest import small_dict

    g = np.random.default_rng(seed)
    obstacles = []
    for _ in range(3):  # three small boxes in the middle band, away from start and goal
        cx, cy = g.uniform(6.5, 9.5), g.uniform(0.8, 8.2)
        s = g.uniform(0.2, 0.6)
        obstacles.append([[cx - s, cy - s], [cx + s, cy - s], [cx + s, cy + s], [cx - s, cy + s]])
    d = small_dict()
    d["workspace"]["obstacles"] = obstacles
    planned = plan_scenario(scenario_from_dict(d))
    assert planned.plan is not None
    for controller in ("formation", "voronoi"):
        r, run = _robots_on_planned(planned, controller, seed)
        assert run.robots_inside, controller
        assert verify_robots(r.t, r.states, robots_rows(run), R, tol=TOL) == [], controller
