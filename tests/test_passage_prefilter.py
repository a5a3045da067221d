"""find_passages skips pairs by their bounding boxes: the same passages as the exact gap of every pair."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import scenarios
from bvcnav.navigation.passages import _polygon_gap, find_passages
from bvcnav.workspace import workspace_of


def _exact_gates(obs, margin: float, width: float) -> list:
    """Gates ``(a, b)`` of every pair whose exact gap is one lane (``2 margin < w < 2 margin + width``)."""
    out = []
    for i in range(len(obs)):
        for j in range(i + 1, len(obs)):
            w, a, b = _polygon_gap(np.asarray(obs[i], float), np.asarray(obs[j], float))
            if w > 2 * margin and w - 2 * margin < width:
                out.append((a, b))
    return out


def _rotated_box(cx, cy, hx, hy, angle):
    c, s = np.cos(angle), np.sin(angle)
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return corners @ np.array([[c, s], [-s, c]]) + [cx, cy]


boxes = st.lists(
    st.tuples(
        st.floats(-6, 6),
        st.floats(-6, 6),
        st.floats(0.1, 2.0),
        st.floats(0.1, 2.0),
        st.floats(0, np.pi),
    ),
    min_size=2,
    max_size=9,
)


@settings(max_examples=60, deadline=None)
@given(boxes, st.floats(0.05, 0.5), st.floats(0.1, 2.0))
def test_prefiltered_passages_are_every_one_lane_pair(spec, margin, width):
    obs = [_rotated_box(*b) for b in spec]
    found = find_passages(obs, margin, width)
    exact = _exact_gates(obs, margin, width)
    assert len(found) == len(exact)
    for p, (a, b) in zip(found, exact):
        np.testing.assert_array_equal(p.a, a)
        np.testing.assert_array_equal(p.b, b)
        # a passage lets one robot through and not two side by side
        assert 2 * margin < p.width < 4 * margin + width


def test_the_maze_keeps_its_passages():
    sc = scenarios.MENGE_BUILTINS["menge_maze"]()
    ws = workspace_of(sc)
    width = 4 * sc.safety_radius  # 1 m corridors: 0.62 m free, one lane
    found = find_passages(ws.obstacles, ws.margin, width)
    exact = _exact_gates(ws.obstacles, ws.margin, width)
    assert len(found) == len(exact) > 300
    assert all(np.array_equal(p.a, a) and np.array_equal(p.b, b) for p, (a, b) in zip(found, exact))
