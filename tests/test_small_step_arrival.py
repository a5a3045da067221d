"""The navigator's arrival pass and the simulator's fused-step tail give the results of the code they replaced.

``bookkeeping.arrival_pass`` (who is home, who enters the center region) is
compared with the array expressions of ``Navigator.reached`` / ``_in_center``
it replaced (kept verbatim below) on hypothesis crowds, with points exactly on
the tolerance and on the region's rim; whole runs with a center region keep
every pair ``>= 2 r_s`` apart and arrive.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Simulator, scenarios
from bvcnav.geometry.vectors import distances
from bvcnav.navigation.bookkeeping import arrival_pass

_coord = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(st.data(), st.integers(1, 40), st.floats(0.0, 2.0), st.floats(0.0, 10.0), st.booleans())
def test_arrival_pass_equals_the_array_code(data, n, tol, radius, with_centre):
    pts = lambda: np.array(data.draw(st.lists(st.tuples(_coord, _coord), min_size=n, max_size=n)), float)  # noqa: E731
    after, goals = pts(), pts()
    centre = np.array(data.draw(st.tuples(_coord, _coord)), float)
    # some robots exactly on the tolerance circle / the region's rim (the <= boundary)
    edge = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    after[edge] = goals[edge] + [tol, 0.0]
    rim = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    after[rim & ~edge] = centre + [0.0, radius]
    phase = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool)

    # the array code of Navigator.update before the compiled pass
    reached = distances(after, goals) <= tol
    switched = (distances(after, centre) <= radius) & ~phase if with_centre else np.zeros(n, dtype=bool)

    r, s, count = arrival_pass(after, goals, tol, centre, radius if with_centre else -1.0, phase)
    assert np.array_equal(r, reached) and np.array_equal(s, switched) and count == int(switched.sum())


def test_runs_with_a_center_region_stay_safe_and_arrive():
    sc = scenarios.circle(12, radius=4.0, seed=1)
    assert sc.center is not None  # the pass's center-region branch is the one exercised
    res = Simulator(sc).run(max_steps=600)
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert bool(np.all(res.status == "reached"))
