"""One-lane passage detection (navigation.passage_shapes): stretches, open mouths, no duplicates.

A passage is a straight stretch whose free chord stays below the one-lane bound ``L = 2 r_s + 4 r_s``
and whose two mouths lead somewhere free: a bent corridor given as a non-convex workspace polygon is
no passage (its ends are walls), a V-shaped funnel's passage is the exit's own depth, and a straight
door between two wall blocks is what it always was.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import simulate
from bvcnav.navigation.passage_gates import open_passages
from bvcnav.navigation.passage_shapes import boundary_edges, free_chords, shape_passages, workspace_passages
from bvcnav.navigation.passages import find_all_passages, find_passages
from bvcnav.workspace import workspace_of

from .stepchecks import assert_steps_stay_in_cells, min_pair

RS = 0.2
WIDTH = 4 * RS  # passage_width_rs = 4 (eroded width)
BOUND = 2 * RS + WIDTH  # free chords below this are one lane


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def _corridor(points, width):
    """Simple polygon of a polyline ``points (K, 2)`` thickened to ``width`` with mitred joints."""
    p = np.asarray(points, float)
    d = np.diff(p, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    nrm = np.column_stack([-d[:, 1], d[:, 0]])
    off = np.empty_like(p)
    off[0], off[-1] = nrm[0], nrm[-1]
    m = nrm[:-1] + nrm[1:]
    off[1:-1] = m / np.einsum("ij,ij->i", m, nrm[1:])[:, None]  # mitre: unit offset from both segments
    return np.concatenate([p + 0.5 * width * off, (p - 0.5 * width * off)[::-1]])[::-1]


def _zigzag_line(segments=4, angle=50.0, seg_len=3.0):
    a = np.radians(angle)
    pts = [(-1.5, 0.0), (0.0, 0.0)]
    for k in range(segments):
        s = 1 if k % 2 == 0 else -1
        x, y = pts[-1]
        pts.append((x + seg_len * np.cos(a), y + s * seg_len * np.sin(a)))
    pts.append((pts[-1][0] + 1.5, pts[-1][1]))
    return np.array(pts)


def _along(line, s):
    """Points at arc lengths ``s`` along the polyline."""
    seg = np.diff(line, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    cum = np.r_[0.0, np.cumsum(ln)]
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    return line[k] + ((s - cum[k]) / ln[k])[:, None] * seg[k]


def _zigzag(n=6, width_rs=4.0, segments=2, angle=20.0):
    """A one-way single file through a bent one-lane corridor (the whole workspace, both ends closed)."""
    line = _zigzag_line(segments, angle)
    total = np.linalg.norm(np.diff(line, axis=0), axis=1).sum()
    gap = 2.3 * RS
    starts = _along(line, 0.3 + gap * np.arange(n))
    goals = _along(line, total - 0.3 - gap * np.arange(n)[::-1])
    return bvcnav.Scenario(
        name=f"zigzag_{n}",
        starts=starts,
        goals=goals,
        safety_radius=RS,
        workspace=_corridor(line, width_rs * RS),
        erode=True,
        max_steps=1500,
    )


def _funnel(n=12, exit_rs=4.0):
    """A room narrowing in a V (two triangles) to an exit ``exit_rs`` r_s wide and 0.3 m deep; goals beyond it."""
    w = exit_rs * RS
    top = np.array([[5.0, 8.0], [8.0, 4.0 + w / 2], [8.3, 4.0 + w / 2], [8.3, 8.0]])
    bot = np.array([[5.0, 0.0], [8.3, 0.0], [8.3, 4.0 - w / 2], [8.0, 4.0 - w / 2]])
    k = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(k), np.arange(k)), -1).reshape(-1, 2)[:n] * 0.6
    return bvcnav.Scenario(
        name=f"funnel_{n}",
        starts=g + [1.0, 4.0 - 0.3 * (k - 1)],
        goals=g + [10.5, 4.0 - 0.3 * (k - 1)],
        safety_radius=RS,
        workspace=_box(0.0, 0.0, 16.0, 8.0),
        obstacles=(top, bot),
        erode=True,
        max_steps=2000,
    )


def _door(width_rs=3.0):
    """Two 6 m rooms and a straight door 1 m long between two wall blocks."""
    w = width_rs * RS
    walls = (_box(-0.5, -3.0, 0.5, -w / 2), _box(-0.5, w / 2, 0.5, 3.0))
    return _box(-6.0, -3.0, 6.0, 3.0), walls


def _planned(sc):
    """The passages the navigator plans for ``sc`` (raw open gates, shaped)."""
    ws = workspace_of(sc)
    walls = None if sc.regions is not None or sc.workspace is None else sc.workspace
    raw = open_passages(find_all_passages(ws, WIDTH, walls=walls), ws)
    return raw, workspace_passages(raw, ws, WIDTH)


def _free(sc, pts):
    ws = workspace_of(sc)
    d, _ = ws.obstacle_distances(pts)
    return ws.in_regions(pts).any(axis=1) & (d.min(axis=1, initial=np.inf) >= ws.margin - 1e-9)


@pytest.mark.parametrize("segments, angle", [(2, 20.0), (4, 50.0)])
def test_a_closed_bent_corridor_has_no_passage(segments, angle):
    """Every gate of a zigzag corridor (end caps, segments, inner corners) ends at a wall: none is a passage."""
    sc = _zigzag(6, 4.0, segments, angle)
    raw, shaped = _planned(sc)
    assert len(raw) >= 2  # the pockets' gates are there
    assert shaped == []
    assert bvcnav.Simulator(sc)._nav.passages is None


def test_the_funnel_passage_is_the_exit_not_the_v():
    """The V is 8 m wide at x = 5 and the exit 0.3 m deep: the passage covers where the chord is one lane."""
    sc = _funnel(4, exit_rs=4.0)
    raw, (p,) = _planned(sc)
    assert raw[0].half_length == pytest.approx(1.65)  # the triangles' overlap along u
    assert p.width == pytest.approx(4 * RS)
    # the chord 0.8 + 2 (3.6 / 3) (8 - x) reaches the bound 1.2 at x = 8 - 0.4 / 2.4
    x0 = 8.0 - 0.4 / 2.4
    assert p.center[0] - p.half_length == pytest.approx(x0, abs=1e-6)
    assert p.center[0] + p.half_length == pytest.approx(8.3, abs=1e-6)
    t = np.linspace(-p.half_length, p.half_length, 41)[1:-1]
    ws = workspace_of(sc)
    ea, eb = boundary_edges(ws.obstacles, ws.regions[0])
    chords = free_chords(p.center + t[:, None] * p.u, p.n, ea, eb, BOUND)
    assert (chords < BOUND).all()
    exits = p.center + np.array([[-1.0], [1.0]]) * (p.half_length + 2 * RS + 0.2) * p.u
    assert _free(sc, exits).all()


def test_a_straight_door_is_unchanged():
    ws_poly, walls = _door(3.0)
    (p,) = find_passages(walls, RS, WIDTH)
    found = (p.half_length, p.center.tolist(), p.a.tolist(), p.b.tolist())
    (q,) = shape_passages([p], walls, ws_poly, RS, WIDTH)
    assert q is p  # its stretch is the blocks' overlap: centre and depth as found, bit for bit
    assert (q.half_length, q.center.tolist(), q.a.tolist(), q.b.tolist()) == found
    assert q.half_length == pytest.approx(0.5)


def test_a_gap_into_a_dead_end_is_no_passage():
    """A block leaves a one-lane gap to the bottom wall, and a second block closes the far side of the gap."""
    ws_poly = _box(-5.0, -2.0, 5.0, 2.0)
    block = _box(-0.5, -2.0 + 3 * RS, 0.5, 2.0)
    (p,) = find_passages([block], RS, WIDTH, walls=ws_poly)
    assert shape_passages([p], [block], ws_poly, RS, WIDTH) == [p]  # open on both sides
    plug = _box(0.5, -2.0, 1.0, 2.0)  # the gap now ends at a wall on its east side
    assert shape_passages([p], [block, plug], ws_poly, RS, WIDTH) == []


def test_a_gate_found_twice_is_one_passage():
    """A wall block given as two convex pieces: two gates to the wall below, one passage."""
    ws_poly = _box(-5.0, -2.0, 5.0, 2.0)
    pieces = [_box(-0.5, -2.0 + 3 * RS, 0.0, 2.0), _box(0.0, -2.0 + 3 * RS, 0.5, 2.0)]
    found = find_passages(pieces, RS, WIDTH, walls=ws_poly)
    assert len(found) == 2
    (p,) = shape_passages(found, pieces, ws_poly, RS, WIDTH)
    assert p.half_length == pytest.approx(0.5, abs=1e-6) and p.center[0] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
def test_the_zigzag_one_way_file_arrives(controller):
    """Six robots in single file through a bent one-lane corridor (was 0/6: passages at the dead-end caps)."""
    m = simulate(_zigzag(6, 4.0, 2, 20.0), controller, max_steps=600).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0


def test_the_funnel_evacuation_arrives_within_one_and_a_half_free_flow():
    """The exit's own depth (0.47 m, not the V's 3.3 m) admits the one-way flow without serialising it."""
    sc = _funnel(9, exit_rs=4.0)
    m = simulate(sc, "geometric").metrics
    free = simulate(sc, "geometric", deadlock={"passage_rule": False}).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["makespan_s"] <= 1.5 * free["makespan_s"]


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 40),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_funnel_and_zigzag_steps_stay_in_their_cells(seed, warmup, controller):
    """Random starts in the funnel room (shaped passage) and a zigzag file: each step lands in its cell."""
    rng = np.random.default_rng(seed)
    base = _funnel(4, exit_rs=4.0)
    starts = np.column_stack([rng.uniform(0.5, 4.5, 4), rng.uniform(0.5, 7.5, 4)])
    assume(min_pair(starts) >= 2 * RS + 1e-3)
    sc = bvcnav.Scenario(
        name="funnel_random",
        starts=starts,
        goals=base.goals,
        safety_radius=RS,
        workspace=base.workspace,
        obstacles=base.obstacles,
        erode=True,
    )
    for s in (sc, _zigzag(3, 4.0, 2, 20.0)):
        sim = bvcnav.Simulator(s, controller)
        for _ in range(warmup):
            sim.step()
        assert_steps_stay_in_cells(sim, 2, RS, label=controller)
