"""Bent one-lane corridors (``passage_bends``) and one-way files through wide doors (``passage_admission``).

Detection: an L, a zigzag and a U corridor one lane wide between two rooms give one bend corridor
whose axis follows the corridor, whether the free space is a non-convex workspace polygon, a union of
regions or obstacles in a box; a T junction of one-lane aisles and a straight door give none; the axis
moves with the scene (translation, rotation; hypothesis). Progress: three robots each way through such
corridors all arrive with zero collisions (without the rule they freeze at the bend); every step lands
in the cell it started in (Zhou et al. 2017, Lemma 1). A one-way crowd through a funnel exit 6 r_s wide
is admitted as a file (``passage_file_admission``): as fast as with no passage rule.
"""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

shapely = pytest.importorskip("shapely")
from shapely.geometry import LineString, Polygon, box  # noqa: E402
from shapely.ops import unary_union  # noqa: E402

from bvcnav import Scenario, Simulator, simulate  # noqa: E402
from bvcnav.navigation.passage_admission import abreast_width, file_grant  # noqa: E402
from bvcnav.navigation.passage_bend_rule import PassageRules  # noqa: E402
from bvcnav.navigation.passage_bends import find_bend_corridors  # noqa: E402
from bvcnav.navigation.passage_gates import open_passages  # noqa: E402
from bvcnav.navigation.passage_shapes import workspace_passages  # noqa: E402
from bvcnav.navigation.passages import find_all_passages  # noqa: E402
from bvcnav.workspace import workspace_of  # noqa: E402

from .stepchecks import assert_steps_stay_in_cells  # noqa: E402
from .stepchecks import min_pair as _min_pair  # noqa: E402

RS = 0.2
AXES = {
    "L": ([(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)], "north"),
    "zig": ([(0.0, 0.0), (1.5, 0.0), (3.5, 1.5), (5.0, 1.5)], "east"),
    "U": ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.5), (0.4, 2.5)], "west"),
}


def _coords(poly) -> np.ndarray:
    return np.array(poly.exterior.coords)[:-1]


def bent(kind="L", w_rs=4.0, per_side=3, form="polygon", room=3.0, rot=0.0, shift=(0.0, 0.0)):
    """Two rooms joined by a one-lane corridor ``w_rs r_s`` wide along ``AXES[kind]``; robots swap rooms."""
    w = w_rs * RS
    pts, exit_dir = AXES[kind]
    x1, y1 = pts[-1]
    west = box(-room, -room / 2, 0.0, room / 2)
    if exit_dir == "north":
        east = box(x1 - room / 2, y1, x1 + room / 2, y1 + room)
    elif exit_dir == "east":
        east = box(x1, y1 - room / 2, x1 + room, y1 + room / 2)
    else:
        east = box(-room, y1 - 0.6, x1, y1 + room - 0.6)
    corr = LineString(pts).buffer(w / 2, join_style=2, cap_style=2, mitre_limit=10.0)
    free = unary_union([west, east, corr]).simplify(1e-9)

    def grid(b, k):
        x0, y0, x1_, y1_ = b.bounds
        nx = int(np.ceil(np.sqrt(k)))
        xs, ys = np.linspace(x0 + 0.5, x1_ - 0.5, nx), np.linspace(y0 + 0.5, y1_ - 0.5, nx)
        return np.array([(x, y) for x in xs for y in ys])[:k]

    c, s = np.cos(rot), np.sin(rot)
    R = np.array([[c, -s], [s, c]])

    def tf(p):
        return np.asarray(p, dtype=float) @ R.T + np.asarray(shift)

    A, B = grid(west, per_side), grid(east, per_side)
    kw = dict(starts=tf(np.r_[A, B]), goals=tf(np.r_[B, A]), erode=True, max_steps=800)
    if form == "polygon":
        return Scenario(name=f"bent_{kind}", workspace=tf(_coords(free)), **kw)
    if form == "obstacles":
        bx = box(*free.buffer(0.5, join_style=2).bounds)
        rest = bx.difference(free)
        X0, Y0, X1, Y1 = bx.bounds
        obs = []
        for q in (box(X0, Y0, X1, 0.0), box(X0, 0.0, X1, Y1)):  # two simple pieces (the scenario cuts them up)
            piece = rest.intersection(q)
            geoms = getattr(piece, "geoms", [piece])
            obs += [tf(_coords(g)) for g in geoms if g.geom_type == "Polygon" and g.area > 1e-9]
        return Scenario(name=f"bent_{kind}_obs", workspace=tf(_coords(bx)), obstacles=tuple(obs), **kw)
    ext = [np.array(p, dtype=float) for p in pts]
    d0, d1 = ext[1] - ext[0], ext[-1] - ext[-2]
    ext[0] = ext[0] - 0.6 * d0 / np.hypot(*d0)
    ext[-1] = ext[-1] + 0.6 * d1 / np.hypot(*d1)
    legs = [LineString([p, q]).buffer(w / 2, cap_style=3, join_style=2) for p, q in itertools.pairwise(ext)]
    regions = tuple(tf(_coords(Polygon(r).convex_hull)) for r in [west, east, *legs])
    return Scenario(name=f"bent_{kind}_reg", regions=regions, **kw)


def _bends(sc):
    ws = workspace_of(sc)
    walls = None if sc.regions is not None else sc.workspace
    width = 4 * sc.safety_radius
    user = getattr(sc, "_user_geometry", None) or {}
    pockets = user.get("workspace") is not None and len(user["workspace"]) != len(sc.workspace)
    gates = open_passages(find_all_passages(ws, width, walls=walls), ws)
    return find_bend_corridors(gates, workspace_passages(gates, ws, width, dead_ends=pockets), ws, width)


@pytest.mark.parametrize("form", ["polygon", "regions", "obstacles"])
@pytest.mark.parametrize("kind", sorted(AXES))
def test_one_bend_corridor_along_the_corridor(kind, form):
    (b,) = _bends(bent(kind, 4.0, form=form))
    pts = np.array(AXES[kind][0])
    # every vertex of the corridor's axis is within half a width of the found axis, and back
    assert b.axis_distance(pts).max() <= 0.5 * 4 * RS + 1e-6
    assert {tuple(np.round(m, 1)) for m in b.mouths} == {tuple(np.round(pts[0], 1)), tuple(np.round(pts[-1], 1))}
    assert b.width == pytest.approx(4 * RS, rel=0.05)


def test_no_bend_corridor_at_a_t_junction_or_a_straight_door():
    w = 4 * RS
    room = box(-3, -1.5, 0, 1.5)
    legs = [box(0, -w / 2, 4, w / 2), box(4 - w / 2, -3, 4 + w / 2, 3), box(2, 3, 6, 6), box(2, -6, 6, -3)]
    t = _coords(unary_union([room, *legs]).simplify(1e-9))
    sc = Scenario(name="t", starts=[[-2, 0], [4, 4.5]], goals=[[4, -4.5], [-2, 1]], workspace=t, erode=True)
    assert _bends(sc) == []
    door = unary_union([room, box(0, -w / 2, 3, w / 2), box(3, -1.5, 6, 1.5)])
    sc = Scenario(name="d", starts=[[-2, 0]], goals=[[5, 0]], workspace=_coords(door.simplify(1e-9)), erode=True)
    assert _bends(sc) == []


@settings(max_examples=8, deadline=None)
@given(rot=st.floats(-np.pi, np.pi), dx=st.floats(-20, 20), dy=st.floats(-20, 20))
def test_bend_corridor_moves_with_the_scene(rot, dx, dy):
    (b0,) = _bends(bent("zig", 4.0))
    (b,) = _bends(bent("zig", 4.0, rot=rot, shift=(dx, dy)))
    c, s = np.cos(rot), np.sin(rot)
    moved = b0.axis @ np.array([[c, -s], [s, c]]).T + [dx, dy]
    assert b.axis.shape == moved.shape
    err = min(np.abs(b.axis - moved).max(), np.abs(b.axis[::-1] - moved).max())  # A and B may swap
    assert err <= 0.05 * b.width, err


@pytest.mark.parametrize(
    "kind,form,w_rs", [("L", "polygon", 4.0), ("L", "obstacles", 3.0), ("zig", "regions", 3.0), ("U", "polygon", 4.0)]
)
def test_two_way_traffic_through_a_bend_arrives(kind, form, w_rs):
    sc = bent(kind, w_rs, form=form)
    r = simulate(sc, "geometric", max_steps=500)
    assert r.metrics["reached"] == sc.n_robots and r.metrics["collisions"] == 0
    assert r.metrics["workspace_violations"] == 0
    frozen = simulate(sc, "geometric", deadlock={"passage_bends": False}, max_steps=300)
    assert frozen.metrics["reached"] < sc.n_robots  # the freeze the rule removes


def test_bend_rule_moves_targets_only():
    sc = bent("L", 4.0)
    sim = Simulator(sc, "geometric")
    assert isinstance(sim._nav.passages, PassageRules)
    assert_steps_stay_in_cells(sim, 120, RS)
    assert _min_pair(np.asarray(sim.positions)) >= 2 * RS - 1e-9


def test_file_grant_only_one_way_and_two_abreast():
    g = np.array([True, False, True])
    wide = abreast_width(RS)
    assert wide == pytest.approx(6 * RS)
    assert file_grant(6 * RS, wide, g, False, False).tolist() == g.tolist()
    assert not file_grant(5 * RS, wide, g, False, False).any()  # fed in line, one at a time
    assert not file_grant(6 * RS, wide, g, True, False).any()  # the other side waits
    assert not file_grant(6 * RS, wide, g, False, True).any()


def _funnel(n, exit_rs):
    rng = np.random.default_rng(1)
    w = exit_rs * RS
    top = np.array([[5.0, 8.0], [8.0, 4.0 + w / 2], [8.3, 4.0 + w / 2], [8.3, 8.0]])
    bot = np.array([[5.0, 0.0], [8.3, 0.0], [8.3, 4.0 - w / 2], [8.0, 4.0 - w / 2]])
    k = int(np.ceil(np.sqrt(n)))
    st_ = np.array([(x, y) for x in np.linspace(1.0, 4.2, k) for y in np.linspace(1.0, 7.0, k)])[:n]
    st_ = st_ + rng.uniform(-0.03, 0.03, st_.shape)
    gl = st_ + [9.5, 0.0]
    room = np.array([[0.0, 0.0], [16.0, 0.0], [16.0, 8.0], [0.0, 8.0]])
    obs = (top, bot)
    return Scenario(name="funnel", starts=st_, goals=gl, workspace=room, obstacles=obs, erode=True, max_steps=600)


def test_one_way_file_through_a_funnel_6rs_is_as_fast_as_no_rule():
    sc = _funnel(20, 6.0)
    r = simulate(sc, "geometric", deadlock={"passage_file_admission": True})
    free = simulate(sc, "geometric", deadlock={"passage_rule": False})
    assert r.metrics["reached"] == sc.n_robots and r.metrics["collisions"] == 0
    assert r.metrics["makespan_s"] <= 1.1 * free.metrics["makespan_s"]
