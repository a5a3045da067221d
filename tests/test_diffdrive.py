"""Differential-drive robots: exact arcs, the arc-vs-cell test, and the BVC guarantee along whole arcs."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist
from shapely.geometry import Point, Polygon

import bvcnav
from bvcnav import scenarios, simulate
from bvcnav.cells import Cells
from bvcnav.controllers import StepInput, make_controller
from bvcnav.geometry.polygon import points_in_polygon
from bvcnav.scenarios.loader import scenario_from_dict
from bvcnav.unicycle import arc_cell_violation, arc_points, integrate, wrap_angle
from bvcnav.world import World

from .test_cells import collision_free

SAMPLES = 257  # points per arc when checking densely


def _euler(p, th, v, w, dt, k=20000):
    p, th = np.array(p, float), np.array(th, float)
    h = dt / k
    for _ in range(k):
        p = p + h * v[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        th = th + h * w
    return p


@settings(max_examples=30, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-2, 2), st.floats(-10, 10), st.floats(0.01, 1.0))
def test_integrate_is_the_exact_arc(theta, v, w, dt):
    p1, th1 = integrate([[1.0, -2.0]], [theta], [v], [w], dt)
    fine = _euler([[1.0, -2.0]], [theta], np.array([v]), np.array([w]), dt)
    # Euler converges to the arc, O(h); the floor is the rounding of Euler's 20,000 additions to
    # coordinates of size ~2 (~1e-11 m), which a tiny speed cannot beat
    assert np.linalg.norm(p1 - fine) <= 1e-3 * abs(v) * dt + 1e-10
    assert abs(wrap_angle(th1[0] - theta - w * dt)) < 1e-9
    # the end point is on the circle of radius v / w around the centre of rotation
    if abs(w) > 1e-3:
        c = np.array([1.0, -2.0]) + v / w * np.array([-math.sin(theta), math.cos(theta)])
        assert abs(np.linalg.norm(p1[0] - c) - abs(v / w)) < 1e-9 * (1 + abs(v / w))


def test_integrate_accepts_any_array_like_without_modifying_it():
    p = np.array([[0.0, 0.0], [1.0, 1.0]], dtype=np.float32)[::-1]
    p.setflags(write=False)
    out, th = integrate(p, [0.0, 1.0], 1.0, 0.0, 0.5)
    assert np.array_equal(th, [0.0, 1.0])
    assert out.dtype == np.float64 and np.allclose(out, p + 0.5 * np.array([[1, 0], [math.cos(1), math.sin(1)]]))
    with pytest.raises(ValueError, match="headings"):
        integrate(p, [0.0], 1.0, 0.0, 0.5)


def _polygon_cell(rng, n):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    poly = np.stack([np.cos(ang), np.sin(ang)], 1) * rng.uniform(0.2, 3)
    return poly, Cells(poly, np.array([0, n]), np.zeros(2, np.int64), np.zeros(0, np.int64))


def _violation(poly, pts):
    """Largest signed distance outside the CCW polygon of each point, (M,)."""
    e = np.roll(poly, -1, axis=0) - poly
    nrm = np.column_stack([e[:, 1], -e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    return np.max(np.einsum("mkj,kj->mk", pts[:, None] - poly, nrm), axis=1)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 9))
def test_exact_arc_test_matches_dense_sampling(seed, k):
    rng = np.random.default_rng(seed)
    poly, cells = _polygon_cell(rng, k)
    if Polygon(poly).area < 1e-3:
        return
    p = rng.uniform(-1, 1, (1, 2)) * 0.5
    th, v, w, dt = rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(-15, 15), rng.uniform(0.05, 1.0)
    exact = arc_cell_violation(cells, p, [th], [v], [w], dt)[0]
    pts = arc_points(p, [th], [v], [w], dt, 20001)[0]
    sampled = _violation(poly, pts).max()
    assert exact >= sampled - 1e-12  # never misses a point outside
    assert exact <= sampled + abs(v) * dt / 20000  # and is the maximum, to the sampling resolution


def test_arc_bulge_is_caught_when_both_endpoints_are_inside():
    """A full circle ends where it began, inside the box, but leaves it on the way: an endpoint test misses it."""
    box = np.array([[-1.0, 0.0], [1.0, 0.0], [1.0, 0.5], [-1.0, 0.5]])
    cells = Cells(box, np.array([0, 4]), np.zeros(2, np.int64), np.zeros(0, np.int64))
    v, w, dt = 2 * math.pi * 0.3, 2 * math.pi, 1.0  # a full circle of radius 0.3: ends where it began
    viol = arc_cell_violation(cells, [[0.0, 0.1]], [0.0], [v], [w], dt)[0]
    assert viol == pytest.approx(0.1 + 0.6 - 0.5, abs=1e-9)  # top of the circle 0.7, edge at 0.5


def _scenario(pts, rs, box, max_speed, dt, turn=None):
    return bvcnav.Scenario(
        "prop",
        pts,
        pts,
        dt=dt,
        safety_radius=rs,
        max_speed=max_speed,
        workspace=box,
        kinematics="diff_drive",
        max_turn_rate=turn,
    )


@st.composite
def diffdrive_cases(draw):
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rs = draw(st.floats(0.05, 0.4))
    dense = draw(st.floats(1.3, 3.0))
    rng = np.random.default_rng(seed)
    side = dense * rs * np.sqrt(n) * 2
    pts = collision_free(n, rng, side=side, rs=rs)
    lo, hi = pts.min(0) - rs * draw(st.floats(0.0, 2.0)), pts.max(0) + rs * draw(st.floats(0.0, 2.0))
    box = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
    targets = rng.uniform(-2 * side, 2 * side, size=(n, 2))
    headings = rng.uniform(-np.pi, np.pi, n)
    speed = draw(st.floats(0.05, 5.0))
    turn = draw(st.one_of(st.none(), st.floats(0.1, 20.0)))
    turn_angle = draw(st.floats(0.1, 1.5))
    return pts, box, targets, headings, rs, speed, turn, turn_angle


@settings(max_examples=80, deadline=None)
@given(diffdrive_cases())
def test_one_step_keeps_all_pairs_2rs_apart_along_the_whole_arcs(case):
    pts, box, targets, headings, rs, speed, turn, turn_angle = case
    dt = 0.2
    sc = _scenario(pts, rs, box, speed, dt, turn)
    ctrl = make_controller("diffdrive", turn_angle=turn_angle)
    ctrl.reset(sc)
    ctrl.headings = headings.copy()
    world = World(sc)
    cells = world.cells(pts, targets)
    out = ctrl.step(StepInput(pts, targets, cells, 0, world))
    v, w = ctrl.v, ctrl.omega
    # limits: forward only, speed and turn rate, heading consistent with the executed turn rate
    wmax = turn if turn is not None else speed / rs
    assert np.all(v >= 0) and np.all(v <= speed * (1 + 1e-12))
    assert np.all(np.abs(w) <= wmax * (1 + 1e-12))
    assert np.allclose(wrap_angle(out.headings - headings - w * dt), 0, atol=1e-9)
    arcs = arc_points(pts, headings, v, w, dt, SAMPLES)  # (N, S, 2)
    assert np.allclose(arcs[:, -1], out.positions, atol=1e-12)
    for s in range(SAMPLES):  # every pair >= 2 r_s at every sampled instant
        assert pdist(arcs[:, s]).min() >= 2 * rs - 1e-9
    flat = arcs.reshape(-1, 2)
    assert points_in_polygon(flat, sc.workspace, 1e-9).all()
    for c, arc in zip(cells.as_list(), arcs):  # and inside its own cell
        poly = Polygon(c).buffer(1e-9)
        assert all(poly.contains(Point(q)) for q in arc[:: SAMPLES // 16])


def test_turning_in_place_never_moves_the_centre():
    pts = np.array([[0.0, 0.0], [3.0, 0.0]])
    sc = _scenario(pts, 0.2, None, 1.0, 0.2)
    ctrl = make_controller("diffdrive")
    ctrl.reset(sc)
    ctrl.headings = np.array([np.pi, 0.0])  # robot 0 faces away from its target
    targets = np.array([[2.0, 0.0], [5.0, 0.0]])
    world = World(sc)
    out = ctrl.step(StepInput(pts, targets, world.cells(pts, targets), 0, world))
    assert np.array_equal(out.positions[0], pts[0]) and ctrl.v[0] == 0
    assert abs(wrap_angle(out.headings[0] - np.pi)) == pytest.approx(ctrl.limits.max_turn_rate * 0.2)
    assert out.positions[1, 0] > pts[1, 0]  # robot 1 faces its target: it drives


def _check_run(result, rs):
    m = result.metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["min_distance"] >= 2 * rs - 1e-9
    h = result.headings
    assert h.shape == result.positions.shape[:2] and np.isfinite(h).all()
    turn = np.abs(wrap_angle(np.diff(h, axis=0)))
    assert turn.max() <= result.scenario.max_speed / rs * result.scenario.dt + 1e-9


def test_intersection_runs_to_success_with_diffdrive_robots():
    sc = scenarios.intersection().replace(kinematics="diff_drive")
    result = simulate(sc)  # "geometric" on a diff-drive scenario is the diffdrive controller
    assert result.controller == "diffdrive"
    _check_run(result, sc.safety_radius)


def test_circle_100_runs_to_success_with_diffdrive_robots():
    sc = scenarios.circle(n=100).replace(kinematics="diff_drive")
    result = simulate(sc, controller="diffdrive")
    _check_run(result, sc.safety_radius)
    # robots drive forward along their heading: the displacement is a chord of an arc, not sideways
    d = np.diff(result.positions, axis=0)
    moved = np.linalg.norm(d, axis=2) > 1e-6
    h = result.headings
    mid = h[:-1] + wrap_angle(h[1:] - h[:-1]) / 2  # an arc's chord points along its mean heading
    side = np.abs(-np.sin(mid) * d[..., 0] + np.cos(mid) * d[..., 1])
    assert side[moved].max() <= 1e-9


def test_holonomic_controller_refuses_diffdrive_robots():
    sc = scenarios.intersection().replace(kinematics="diff_drive")
    with pytest.raises(ValueError, match="diff_drive"):
        bvcnav.Simulator(sc, controller="mpc")


def test_toml_fields_and_errors_name_the_field():
    base = {
        "name": "dd",
        "kinematics": "diff_drive",
        "max_turn_rate": 2.0,
        "robots": [{"start": [0.0, 0.0], "goal": [3.0, 0.0], "heading": 1.0}, {"start": [0.0, 2.0], "goal": [3, 2]}],
    }
    sc = scenario_from_dict(base)
    assert sc.kinematics == "diff_drive" and sc.max_turn_rate == 2.0
    assert sc.headings[0] == 1.0 and np.isnan(sc.headings[1])
    sim = bvcnav.Simulator(sc)
    assert sim.controller.headings[0] == 1.0 and sim.controller.headings[1] == pytest.approx(0.0)  # faces its goal
    for change, field in (
        ({"kinematics": "tank"}, "kinematics"),
        ({"max_turn_rate": -1.0}, "max_turn_rate"),
        ({"kinematics": "single_integrator"}, "max_turn_rate"),
    ):
        with pytest.raises(bvcnav.ScenarioError, match=field):
            scenario_from_dict({**base, **change})
    bad = {**base, "robots": [{**base["robots"][0], "heading": "north"}, base["robots"][1]]}
    with pytest.raises(bvcnav.ScenarioError, match=r"robots\[0\]\.heading"):
        scenario_from_dict(bad)


def test_headings_saved_loaded_and_kept_when_robots_join(tmp_path):
    from bvcnav import io

    sc = scenarios.intersection().replace(kinematics="diff_drive")
    sim = bvcnav.Simulator(sc)
    for _ in range(5):
        sim.step()
    before = sim.controller.headings.copy()
    sim.add_robots([[3.0, 3.0]], [[-3.0, 3.0]])
    assert np.array_equal(sim.controller.headings[:3], before)  # robots that stay keep their headings
    assert sim.controller.headings[3] == pytest.approx(-3 * np.pi / 4)  # the new one faces its target (center)
    result = sim.run(200)
    assert result.metrics["collisions"] == 0 and result.headings.shape == (result.steps + 1, 4)
    assert np.isnan(result.headings[:5, 3]).all() and np.isfinite(result.headings[5:]).all()
    done = simulate(sc)
    io.save_result(done, tmp_path)
    back = io.load_result(tmp_path)
    assert back.scenario.kinematics == "diff_drive" and np.array_equal(back.headings, done.headings)
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0]
    assert header == "step,t,robot,x,y,theta"
