"""orca+shield makes progress where the geometric controller does, and its step stays in the cell.

Small versions of the scenes where ``orca+shield`` used to stall: a one-way
tunnel (obstacles and regions), a crowd at ``v_max dt = 10 r_s``, goals on the
walls of a centres-only (``erode = false``) room, oncoming groups in a corridor.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario
from bvcnav.controllers.base import Controller, StepInput, StepOutput
from bvcnav.controllers.orca_params import orca_defaults, wall_rings
from bvcnav.controllers.shield import ShieldedController
from bvcnav.world import World

from .stepchecks import assert_steps_stay_in_cells, inside, min_pair

pytest.importorskip("pyrvo")

RS = 0.2


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def tunnel(n=10, w_rs=4.0, regions=False):
    """Two 5 m rooms joined by a 4 m tunnel ``w_rs`` r_s wide; ``n`` robots on a jittered grid go west -> east."""
    w, h, room = w_rs * RS, 2.0, 5.0
    nx = int(np.ceil(np.sqrt(n * (room - 1.3) / 4.0)))
    ny = int(np.ceil(n / nx))
    xs = -h - room + 0.5 + (np.arange(nx) + 0.5) * (room - 1.3) / nx
    ys = -2.0 + (np.arange(ny) + 0.5) * 4.0 / ny
    starts = np.array([(x, y) for y in ys for x in xs])[:n]
    starts = starts + np.random.default_rng(0).uniform(-0.05, 0.05, starts.shape)
    goals = starts + [2 * h + room - 0.2, 0.0]
    if regions:
        kw = dict(regions=(rect(-h - room, -2.5, -h + 0.3, 2.5), rect(-h - 0.6, -w / 2, h + 0.6, w / 2),
                           rect(h - 0.3, -2.5, h + room, 2.5)))  # fmt: skip
    else:
        kw = dict(workspace=rect(-h - room, -2.5, h + room, 2.5),
                  obstacles=(rect(-h, -2.5, h, -w / 2), rect(-h, w / 2, h, 2.5)))  # fmt: skip
    return Scenario(name="tunnel", starts=starts, goals=goals, erode=True, max_steps=1000, **kw)


def _assert_arrives_safely(sc, controller="orca+shield", **options):
    r = bvcnav.simulate(sc, controller, **options)
    m = r.metrics
    assert m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert m["success"], (m["reached"], [h for h in r.held_by if h])
    return m


@pytest.mark.parametrize("regions", [False, True])
def test_one_way_tunnel_everyone_arrives(regions):
    # aim="cell": robots whose route waypoint is hidden behind the tunnel's wall slide along it to
    # the mouth (the cell's closest point) instead of creeping against the wall and stalling.
    m = _assert_arrives_safely(tunnel(regions=regions), aim="cell")
    bound = 8.8  # s: the straight line at 1 m/s
    assert m["makespan_s"] <= 4 * bound


def test_fast_crowd_settles_at_ten_safety_radii_per_step():
    # v_max dt = 10 r_s: ORCA's horizons in seconds (2 s = 10 steps) kept the crowd circling its goals.
    g = (np.arange(3) - 1.0) * 0.8
    block = np.array([(x, y) for x in g for y in g])
    sc = Scenario(name="fast", starts=np.r_[block - [4.0, 0], block + [4.0, 0]],
                  goals=np.r_[block + [4.0, 0], block - [4.0, 0]], workspace=rect(-6, -3, 6, 3),
                  safety_radius=RS, max_speed=10.0, dt=0.2, goal_tolerance=0.05, max_steps=400)  # fmt: skip
    m = _assert_arrives_safely(sc)
    assert m["makespan_s"] <= 20 * 0.8  # 8 m at 10 m/s is 0.8 s


def test_goals_on_the_walls_of_a_centres_only_room():
    # erode = false: only centres must stay inside, so RVO2's walls sit r_s beyond the room
    starts = np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    goals = np.array([[-3.0, -2.0], [3.0, -2.0], [-3.0, 2.0], [3.0, 2.0]])  # on the walls x = +-3
    sc = Scenario(name="walls", starts=starts, goals=goals, workspace=rect(-3, -3, 3, 3), erode=False, max_steps=300)
    for controller in ("orca+shield", "orca"):
        _assert_arrives_safely(sc, controller)


def test_goals_on_an_obstacle_corner_centres_only():
    obstacle = rect(-1.0, -1.0, 1.0, 1.0)
    starts = np.array([[-2.5, 2.5], [2.5, -2.5]])
    goals = np.array([[1.0, 1.0], [-1.0, -1.0]])  # on the obstacle's corners
    sc = Scenario(name="corner", starts=starts, goals=goals, workspace=rect(-3, -3, 3, 3), obstacles=(obstacle,),
                  erode=False, max_steps=300)  # fmt: skip
    _assert_arrives_safely(sc)


def test_oncoming_groups_in_a_corridor_resolve():
    w = 5 * RS
    regions = (rect(-9.0, -2.0, -5.0, 2.0), rect(-6.0, -w / 2, 6.0, w / 2), rect(5.0, -2.0, 9.0, 2.0))
    xs = 4.5 - np.arange(2) * 2.6 * RS
    lane = np.array([-0.5, 0.5]) * 0.5 * w
    starts = np.r_[np.c_[-xs, lane], np.c_[xs, -lane]]
    gy = np.array([-0.3, 0.3])
    goals = np.r_[np.c_[[7.0, 7.0], gy], np.c_[[-7.0, -7.0], gy]]
    sc = Scenario(name="oncoming", starts=starts, goals=goals, regions=regions, erode=True, max_steps=1000)
    _assert_arrives_safely(sc)


def test_orca_defaults_scale_with_the_scene():
    base = orca_defaults(0.2, 1.0, 0.2)
    assert base == {"neighbor_dist": 3.0, "time_horizon": 2.0, "time_horizon_obst": 1.0}
    # every length times L and the speed times L: the same in r_s; times stay
    big = orca_defaults(0.2 * 25, 1.0 * 25, 0.2)
    assert big["neighbor_dist"] == pytest.approx(25 * 3.0) and big["time_horizon"] == pytest.approx(2.0)
    fast = orca_defaults(0.2, 10.0, 0.2)  # one step is 10 r_s
    assert fast["time_horizon"] >= 0.2 and fast["time_horizon_obst"] >= 0.2
    assert fast["neighbor_dist"] >= 2 * 10.0 * 0.2 + 2 * 0.2  # every pair that can meet within a step


def test_wall_rings_move_the_walls_out_by_the_radius():
    sc = Scenario(name="w", starts=[[0.0, 0.0]], goals=[[1.0, 0.0]], workspace=rect(-3, -3, 3, 3),
                  obstacles=(rect(1.5, -0.5, 2.5, 0.5),), erode=False)  # fmt: skip
    rings = wall_rings(sc, 0.2)
    assert len(rings) == 2
    outer, hole = rings
    np.testing.assert_allclose(np.abs(outer).max(axis=0), [3.2, 3.2])  # mitred: the corners stay square
    np.testing.assert_allclose(hole.min(axis=0), [1.7, -0.3])
    np.testing.assert_allclose(hole.max(axis=0), [2.3, 0.3])
    area = 0.5 * np.sum(outer[:, 0] * np.roll(outer[:, 1], -1) - np.roll(outer[:, 0], -1) * outer[:, 1])
    assert area < 0  # RVO2: clockwise = bounding obstacle


class _Wild(Controller):
    """A base controller that proposes arbitrary next positions (any length, any direction)."""

    name = "wild"
    uses_cells = False

    def __init__(self, steps):
        self.steps = np.asarray(steps, dtype=float)

    def step(self, inp: StepInput) -> StepOutput:
        return StepOutput(inp.positions + self.steps[: len(inp.positions)])


@st.composite
def _crowds(draw):
    n = draw(st.integers(2, 10))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts: list[np.ndarray] = []
    while len(pts) < n:  # collision-free, outside the obstacle grown by r_s, in the eroded box
        q = rng.uniform(-2.7, 2.7, size=2)
        if np.abs(q).max() < 0.5 + RS + 1e-6:
            continue
        if all(np.hypot(*(q - p)) >= 2 * RS for p in pts):
            pts.append(q)
    scale = draw(st.sampled_from([0.01, 0.2, 1.0, 5.0, 100.0]))
    steps = rng.normal(size=(n, 2)) * scale
    targets = rng.uniform(-3, 3, size=(n, 2))
    return np.array(pts), steps, targets


@settings(max_examples=80, deadline=None)
@given(_crowds(), st.sampled_from(["cell", "target"]))
def test_shielded_step_stays_in_the_cell(crowd, aim):
    """Whatever the base proposes, the shielded next position lies in the robot's cell (Zhou et al. 2017,
    Lemma 1) and moves at most v_max dt: every pair stays >= 2 r_s apart."""
    p, steps, targets = crowd
    sc = Scenario(name="box", starts=p, goals=p, workspace=rect(-3, -3, 3, 3),
                  obstacles=(rect(-0.5, -0.5, 0.5, 0.5),), erode=True)  # fmt: skip
    ctrl = ShieldedController(_Wild(steps), aim=aim)
    ctrl.reset(sc)
    world = World(sc)
    cells = world.cells(p, targets)
    out = ctrl.step(StepInput(p, targets, cells, 0, world))
    q = np.asarray(out.positions)
    for i in range(len(q)):
        assert inside(cells.cell(i), q[i]), i
    assert (np.linalg.norm(q - p, axis=1) <= sc.max_speed * sc.dt + 1e-9).all()
    assert min_pair(q) >= 2 * RS - 1e-9


def test_orca_shield_steps_stay_in_cells_in_the_tunnel():
    sim = bvcnav.Simulator(tunnel(n=6), controller="orca+shield", aim="cell")
    assert_steps_stay_in_cells(sim, 60, RS, label="orca+shield tunnel")


def test_aim_option_is_validated_and_defaults_to_the_target():
    with pytest.raises(ValueError, match="aim"):
        bvcnav.controllers.make_controller("orca+shield", aim="goal")
    assert bvcnav.controllers.make_controller("orca+shield").aim == "target"
    assert bvcnav.controllers.make_controller("orca+shield", aim="wall").aim == "wall"


def test_aim_wall_slides_along_the_tunnel_wall():
    # the obstacle tunnel: robot 6 creeps against the wall face beside the mouth with aim="target"
    _assert_arrives_safely(tunnel(), aim="wall")
