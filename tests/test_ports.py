"""Ports of public benchmark scenes (Menge, CrowdNav): the originals' layouts, and BVC runs that finish safely."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from bvcnav import ScenarioError, scenarios, simulate


def test_menge_4square_groups_mirror_through_the_origin_between_four_blocks():
    sc = scenarios.menge_4square(seed=1)
    assert sc.n_robots == 100 and sc.dt == 0.1
    np.testing.assert_array_equal(sc.goals, -sc.starts)
    assert len(sc.obstacles) == 4
    for block in sc.obstacles:  # 4 m squares, CCW, between +-1.333 and +-5.333 m
        x, y = block[:, 0], block[:, 1]
        assert np.isclose(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y), 16.0)
        assert np.allclose(np.sort(np.unique(np.abs(block))), [1.333, 5.333])
    assert sc.safety_radius == 0.35  # the free space is eroded by the largest radius
    big = sc.robot_radii == 0.35
    assert big.sum() == 25 and np.all(sc.robot_speeds[big] == 0.75) and np.all(sc.robot_speeds[~big] == 1.34)
    assert np.all(sc.starts[big] > 7.3 - 0.25)  # the big group starts north-east
    # every pair starts at least r_i + r_j apart (grid pitch 1.333 m, displacement <= 0.25 m)
    d = pdist(sc.starts)
    need = pdist(sc.robot_radii[:, None], lambda a, b: a[0] + b[0])
    assert np.all(d >= need)


@pytest.mark.parametrize("factory", [scenarios.crowdnav_circle, scenarios.crowdnav_square])
def test_crowdnav_draws_keep_crowdnavs_rejection_distance(factory):
    sc = factory(20, seed=3)
    assert sc.n_robots == 20 and sc.safety_radius == 0.3 and sc.dt == 0.25
    assert sc.goal_tolerance == 0.3  # CrowdNav: arrived within one radius
    assert pdist(sc.starts).min() >= 2 * 0.3 + 0.2
    assert pdist(sc.goals).min() >= 2 * 0.3 + 0.2


def test_bad_port_sizes_are_one_line_errors():
    with pytest.raises(ScenarioError, match="n: menge_4square needs four square groups"):
        scenarios.menge_4square(n=50)
    with pytest.raises(ScenarioError, match="n: crowdnav_circle could not place 500 humans"):
        scenarios.crowdnav_circle(n=500)


@pytest.mark.parametrize(
    "sc",
    [
        scenarios.menge_4square(n=16, seed=2),
        scenarios.menge_4square(seed=3),
        scenarios.menge_circle(n=24, seed=1),
        scenarios.crowdnav_circle(10, seed=5),
        scenarios.crowdnav_square(10, seed=6),
    ],
    ids=lambda sc: sc.name,
)
def test_ports_finish_without_collisions(sc):
    res = simulate(sc)
    m = res.metrics
    assert m["success"], m["reached"]
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1.0 - 1e-9


def test_crowdnav_square_keeps_each_humans_side_and_crosses_over():
    """CrowdNav draws the side once: every start and its goal are on opposite halves."""
    sc = scenarios.crowdnav_square(20, seed=4)
    assert np.all(np.sign(sc.starts[:, 0]) == -np.sign(sc.goals[:, 0]))
    assert np.all(np.abs(sc.starts) <= 5.0) and np.all(np.abs(sc.goals) <= 5.0)
