"""A robot parked at its goal inside a one-lane passage does not hold the passage's token for ever."""

import numpy as np

from bvcnav import Scenario, simulate


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _shelves(starts, goals) -> Scenario:
    """Two shelves 0.8 m deep with a 1.2 m aisle between them (one lane), open at both ends."""
    return Scenario(
        name="parked_in_aisle",
        starts=np.asarray(starts, dtype=float),
        goals=np.asarray(goals, dtype=float),
        workspace=_rect(0, 0, 12, 5.5),
        obstacles=[_rect(1.5, 1.0, 10.5, 1.8), _rect(1.5, 3.0, 10.5, 3.8)],
        erode=True,
        max_steps=400,
    )


def test_a_robot_parked_at_its_goal_in_the_aisle_lets_the_other_side_in():
    # robot 0 parks at the east end of the aisle; robot 1, coming from the north, goes deeper in: it
    # must be admitted (the parked robot's admission ends where it stands) and both arrive
    sc = _shelves([[5.4, 0.5], [9.0, 5.0]], [[10.2, 2.4], [9.6, 2.4]])
    r = simulate(sc, "geometric")
    assert r.metrics["reached"] == 2
    assert r.metrics["collisions"] == 0
    assert r.metrics["steps"] < 200
