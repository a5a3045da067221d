"""Ports of public benchmark scenes (Menge, CrowdNav): the originals' layouts, and BVC runs that finish safely."""

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from bvcnav import ScenarioError, scenarios, simulate


def test_menge_4square_groups_mirror_through_the_origin():
    sc = scenarios.menge_4square(seed=1)
    assert sc.n_robots == 100 and sc.dt == 0.1
    np.testing.assert_array_equal(sc.goals, -sc.starts)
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
    assert pdist(sc.starts).min() >= 2 * 0.3 + 0.2
    assert pdist(sc.goals).min() >= 2 * 0.3 + 0.2


def test_bad_port_sizes_are_one_line_errors():
    with pytest.raises(ScenarioError, match="n: menge_4square needs four square groups"):
        scenarios.menge_4square(n=50)
    with pytest.raises(ScenarioError, match="n: crowdnav_circle placed only"):
        scenarios.crowdnav_circle(n=500)


@pytest.mark.parametrize(
    "sc",
    [
        scenarios.menge_4square(n=16, seed=2),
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
