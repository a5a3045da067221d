"""The compiled navigation kernels of the simulator step give the results of the array code they replaced.

The references below are the previous implementations, kept verbatim: the
make-way rule (a SciPy cKDTree ball query per mover, then array code over the
candidate pairs) and the roundabout paths' point / projection (array code over
the path rows). Results must be identical (same comparisons with the same
arithmetic); a point at exactly the search radius of a mover is the only place
the ball query and the grid may differ, and random inputs do not have one.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from bvcnav.navigation.flow import roundabout_paths, via_points
from bvcnav.navigation.yielding import make_way_targets


def _make_way_reference(positions, directions, lengths, movers, parked, anchors, clearance):
    """make_way_targets before the compiled grid: (rows, targets, movers)."""
    p = np.asarray(positions, dtype=float)
    u = np.asarray(directions, dtype=float)
    length = np.asarray(lengths, dtype=float)
    g = np.asarray(anchors, dtype=float)
    mv = np.flatnonzero(np.asarray(movers, dtype=bool) & (length > 0) & (np.abs(u).sum(axis=1) > 0))
    pk = np.flatnonzero(np.asarray(parked, dtype=bool))
    empty = (np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64))
    if len(mv) == 0 or len(pk) == 0:
        return empty
    tree = cKDTree(g[pk], balanced_tree=False, compact_nodes=False)
    near = tree.query_ball_point(p[mv], length[mv] + clearance)
    counts = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(mv))
    if counts.sum() == 0:
        return empty
    i = np.repeat(mv, counts)
    j = pk[np.concatenate([np.asarray(x, dtype=np.int64) for x in near if len(x)])]
    keep = i != j
    i, j = i[keep], j[keep]
    rel = g[j] - p[i]
    along = np.einsum("kj,kj->k", rel, u[i])
    lateral = u[i, 0] * rel[:, 1] - u[i, 1] * rel[:, 0]
    hit = (along > -clearance) & (along <= length[i]) & (np.abs(lateral) < clearance)
    i, j, along, lateral = i[hit], j[hit], along[hit], lateral[hit]
    if len(j) == 0:
        return empty
    order = np.lexsort((along, j))
    first = np.ones(len(order), dtype=bool)
    first[1:] = j[order][1:] != j[order][:-1]
    pick = order[first]
    i, j, lateral = i[pick], j[pick], lateral[pick]
    side = np.where(lateral >= 0, 1.0, -1.0)
    normal = np.column_stack([-u[i, 1], u[i, 0]])
    targets = g[j] + ((side * clearance - lateral) * 1.0)[:, None] * normal
    return j, targets, i


def _path_point_reference(paths, sigma, rows):
    sg = np.clip(sigma, 0.0, paths.length[rows])
    l1, arc = paths.l1[rows], paths.arc[rows]
    s, t1, t2, g = paths.start[rows], paths.t1[rows], paths.t2[rows], paths.goal[rows]
    f1 = np.where(l1 > 0, sg / np.where(l1 > 0, l1, 1.0), 1.0)[:, None]
    on1 = s + np.minimum(f1, 1.0) * (t1 - s)
    rho = paths.radius[rows]
    ang = paths.phi[rows] + np.where(rho > 0, (sg - l1) / np.where(rho > 0, rho, 1.0), 0.0)
    on_arc = paths.centre[rows] + rho[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    l2 = paths.l2[rows]
    f2 = np.where(l2 > 0, (sg - l1 - arc) / np.where(l2 > 0, l2, 1.0), 1.0)[:, None]
    on2 = t2 + np.clip(f2, 0.0, 1.0) * (g - t2)
    return np.where((sg <= l1)[:, None], on1, np.where((sg <= l1 + arc)[:, None], on_arc, on2))


def _path_project_reference(paths, p, rows):
    def on_segment(a, b, offset):
        e = b - a
        ee = np.einsum("ij,ij->i", e, e)
        f = np.clip(np.einsum("ij,ij->i", p - a, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        q = a + f[:, None] * e
        return offset + f * np.sqrt(ee), np.hypot(*(p - q).T)

    s1, d1 = on_segment(paths.start[rows], paths.t1[rows], 0.0)
    l1, arc = paths.l1[rows], paths.arc[rows]
    s3, d3 = on_segment(paths.t2[rows], paths.goal[rows], l1 + arc)
    rel = p - paths.centre[rows]
    da = np.mod(np.arctan2(rel[:, 1], rel[:, 0]) - paths.phi[rows], 2 * np.pi)
    sweep = paths.sweep[rows]
    da = np.where(da <= sweep, da, np.where(da - sweep < 2 * np.pi - da, sweep, 0.0))
    rho = paths.radius[rows]
    q = paths.centre[rows] + rho[:, None] * np.column_stack(
        [np.cos(paths.phi[rows] + da), np.sin(paths.phi[rows] + da)]
    )
    s2, d2 = l1 + rho * da, np.hypot(*(p - q).T)
    best = np.argmin(np.column_stack([d1, d2, d3]), axis=1)
    return np.choose(best, [s1, s2, s3])


def _assert_same(got, want):
    assert len(got.rows) == len(want[0])
    np.testing.assert_array_equal(got.rows, want[0])
    np.testing.assert_array_equal(got.targets, want[1])
    np.testing.assert_array_equal(got.movers, want[2])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    n=st.integers(0, 400),
    spacing=st.sampled_from([0.3, 1.0, 4.0]),
    reach=st.sampled_from([0.05, 0.5, 3.0]),
    share=st.floats(0.0, 1.0),
)
def test_make_way_kernel_equals_the_kdtree_rule(seed, n, spacing, reach, share):
    rng = np.random.default_rng(seed)
    side = spacing * np.sqrt(max(n, 1))
    p = rng.uniform(0, side, (n, 2))
    goals = p + rng.normal(0, spacing, (n, 2))
    parked = rng.random(n) < share
    movers = ~parked & (rng.random(n) < 0.9)
    anchors = np.where(parked[:, None], p + rng.normal(0, 0.05 * spacing, (n, 2)), goals)
    rel = goals - p
    dist = np.hypot(rel[:, 0], rel[:, 1])
    u = rel / np.where(dist > 0, dist, 1.0)[:, None]
    u[rng.random(n) < 0.05] = 0.0  # no direction: no strip
    length = np.minimum(dist, reach * rng.uniform(0.0, 2.0, n))
    length[rng.random(n) < 0.05] = 0.0
    c = 0.4 + 0.2 * spacing
    args = (p, u, length, movers, parked, anchors, c)
    _assert_same(make_way_targets(*args), _make_way_reference(*args))
    # read-only, strided float32 input is accepted and left untouched
    p32 = np.asfortranarray(p.astype(np.float32))
    p32.setflags(write=False)
    args32 = (p32, u, length, movers.tolist(), parked, anchors, c)
    _assert_same(make_way_targets(*args32), _make_way_reference(*args32))


def test_make_way_kernel_equals_the_kdtree_rule_on_ties_and_one_lane():
    # movers on one line, parked robots on it at equal distances from two movers
    x = np.arange(20, dtype=float)
    p = np.column_stack([x, np.zeros(20)])
    parked = np.zeros(20, dtype=bool)
    parked[5::3] = True
    u = np.where(np.arange(20)[:, None] % 2 == 0, [1.0, 0.0], [-1.0, 0.0])
    length = np.full(20, 3.0)
    args = (p, u, length, ~parked, parked, p, 0.6)
    _assert_same(make_way_targets(*args), _make_way_reference(*args))
    assert len(make_way_targets(*args).rows) == parked.sum()  # every parked robot is in a strip


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 200), scale=st.sampled_from([1.0, 2.5]))
def test_roundabout_point_and_projection_kernels_equal_the_array_code(seed, n, scale):
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 5.0 + rng.uniform(0, 0.5, n)
    s = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    g = -s + rng.normal(0, 0.3, (n, 2))
    via = via_points(s, g, 0.2, 0.9, 2)
    paths = roundabout_paths(s, g, via, radius_scale=scale)
    rows = np.flatnonzero(paths.active)
    if len(rows) == 0:
        rows = np.arange(n)  # inactive rows: degenerate paths, same arithmetic
    sigma = rng.uniform(-1.0, 1.1, len(rows)) * paths.length[rows]
    np.testing.assert_array_equal(paths.point(sigma, rows), _path_point_reference(paths, sigma, rows))
    q = paths.point(rng.uniform(0, 1, len(rows)) * paths.length[rows], rows) + rng.normal(0, 0.5, (len(rows), 2))
    np.testing.assert_array_equal(paths.project(q, rows), _path_project_reference(paths, q, rows))
    far = rng.normal(0, 20.0, (len(rows), 2))  # points anywhere: every piece and both arc ends
    np.testing.assert_array_equal(paths.project(far, rows), _path_project_reference(paths, far, rows))


def _flags(rng, n, share):
    return rng.random(n) < share


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 300), center=st.booleans(), packing=st.booleans())
def test_offset_input_and_rotation_kernels_equal_the_array_code(seed, n, center, packing):
    from bvcnav.navigation.bookkeeping import offset_inputs, offset_rotate

    rng = np.random.default_rng(seed)
    p = rng.uniform(-10, 10, (n, 2))
    t = p + rng.normal(0, 1.0, (n, 2)) * rng.choice([0.0, 0.01, 1.0, 5.0], (n, 1))
    free, reached = _flags(rng, n, 0.8), _flags(rng, n, 0.2)
    contracting = _flags(rng, n, 0.1) if packing else np.zeros(0, bool)
    phase = _flags(rng, n, 0.5) if center else np.zeros(0, bool)
    clearance, step, horizon, radius = 0.6, 0.2, 20.0, 3.0
    rel, steps, active, horizons, n_active = offset_inputs(
        p, t, free, reached, contracting, clearance, step, horizon, phase, radius
    )
    # the array code of Navigator._offset_targets
    rel0 = t - p
    dist = np.hypot(rel0[:, 0], rel0[:, 1])
    active0 = free & (dist > clearance) & ~reached
    if packing:
        active0 &= ~contracting
    with np.errstate(invalid="ignore", divide="ignore"):
        steps0 = rel0 * (np.minimum(dist, step) / np.where(dist > 0, dist, 1.0))[:, None]
    left = dist if not center else np.where(phase, dist, dist - radius)
    horizons0 = np.minimum(horizon, np.maximum(left, 0.0) / step)
    np.testing.assert_array_equal(rel, rel0)
    np.testing.assert_array_equal(active, active0)
    assert n_active == active0.sum()
    np.testing.assert_array_equal(steps, steps0)
    np.testing.assert_array_equal(horizons, horizons0)
    a = np.where(rng.random(n) < 0.5, rng.choice([0.0, np.pi / 12, np.pi / 3], n), 0.0)
    got = offset_rotate(p, t, rel, a)
    turned = a > 0
    if not turned.any():
        assert got is None
        return
    c, s = np.cos(a[turned]), np.sin(a[turned])
    r = rel0[turned]
    want = t.copy()
    want[turned] = p[turned] + np.column_stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]])
    np.testing.assert_array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 300))
def test_progress_and_stall_kernels_equal_the_array_code(seed, n):
    from bvcnav.navigation.bookkeeping import progress_pass, stall_pass

    rng = np.random.default_rng(seed)
    before = rng.uniform(-10, 10, (n, 2))
    after = before + rng.normal(0, 0.1, (n, 2)) * rng.choice([0.0, 1e-4, 1.0], (n, 1))
    left = rng.uniform(0, 5, n)
    best = np.where(rng.random(n) < 0.1, np.inf, left + rng.normal(0, 0.05, n))
    reached, holding, aside = _flags(rng, n, 0.2), _flags(rng, n, 0.1), _flags(rng, n, 0.1)
    step, tol = int(rng.integers(1, 100)), 0.02
    last = rng.integers(0, step + 1, n)
    detour, yielding = rng.integers(0, 3, n), rng.integers(0, 3, n)
    attempts = rng.integers(0, 4, n)
    stall = rng.integers(0, 12, n)
    waypoint = rng.normal(0, 1, (n, 2))
    was, ever = _flags(rng, n, 0.3), _flags(rng, n, 0.3)
    lengths = np.full(n, 0.2)
    att = attempts.copy()
    new_best, new_last, moved, velocity = progress_pass(
        after, before, left, best, tol, reached, holding, aside, step, last, detour, att
    )
    wp, ev = waypoint.copy(), ever.copy()
    new_stall, new_detour, new_yield, flagged, events = stall_pass(
        moved, lengths, 0.1, reached, holding, aside, stall, detour, yielding, wp, 8, step, new_last, 30, was, ev
    )
    # the array code of Navigator.update
    improved = left < best - tol
    best0 = np.where(improved, left, best)
    progressed = improved | reached | holding | aside
    last0 = np.where(progressed, step, last)
    attempts[progressed & (detour == 0)] = 0
    d = after - before
    moved0 = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    stalled = (moved0 < 0.1 * lengths) & ~reached & (yielding == 0)
    stalled &= ~(holding | aside)
    stall0 = np.where(stalled, stall + 1, 0)
    detour0 = np.maximum(detour - 1, 0)
    yield0 = np.maximum(yielding - 1, 0)
    waypoint[(detour0 == 0) & (yield0 == 0)] = np.nan
    flagged0 = (stall0 >= 8) | ((step - last0 >= 30) & ~(reached | holding | aside))
    ever |= flagged0
    for got, want in (
        (new_best, best0), (new_last, last0), (att, attempts), (moved, moved0), (velocity, d),
        (new_stall, stall0), (new_detour, detour0), (new_yield, yield0), (wp, waypoint), (flagged, flagged0),
        (ev, ever),
    ):  # fmt: skip
        np.testing.assert_array_equal(got, want)
    assert events == (flagged0 & ~was).sum()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 200), reach=st.sampled_from([0.0, 0.6, 5.0]))
def test_roundabout_advance_and_remaining_equal_the_array_code(seed, n, reach):
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    s = np.column_stack([5.0 * np.cos(angle), 5.0 * np.sin(angle)])
    g = -s + rng.normal(0, 0.3, (n, 2))
    paths = roundabout_paths(s, g, via_points(s, g, 0.2, 0.9, 2))
    active = paths.active & (rng.random(n) < 0.9)
    sigma = np.where(active, rng.uniform(0, 1, n) * paths.length, 0.0)
    sigma[rng.random(n) < 0.05] = np.nan
    targets = np.full((n, 2), np.nan)
    p = paths.point(rng.uniform(0, 1, n) * paths.length, np.arange(n)) + rng.normal(0, 0.4, (n, 2))
    # the array code of Navigator._advance_paths
    rows = np.flatnonzero(active)
    sig0, tgt0, act0 = sigma.copy(), targets.copy(), active.copy()
    new = np.maximum(sig0[rows], _path_project_reference(paths, p[rows], rows))
    sig0[rows] = new
    done = new + reach >= paths.length[rows]
    tgt0[rows] = _path_point_reference(paths, new + reach, rows)
    act0[rows[done]] = False
    tgt0[rows[done]] = np.nan
    got = paths.advance(p, active, sigma, targets, reach)
    np.testing.assert_array_equal(got, rows[done])
    np.testing.assert_array_equal(sigma, sig0)
    np.testing.assert_array_equal(targets, tgt0)
    np.testing.assert_array_equal(active, act0)
    # Navigator._path_remaining
    dist = rng.uniform(0, 10, n)
    want = dist.copy()
    d = p[active] - targets[active]
    want[active] = paths.length[active] - sigma[active] + np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    np.testing.assert_array_equal(paths.remaining(p, active, sigma, targets, dist), want)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 300), packing=st.booleans())
def test_make_way_inputs_equal_the_array_code(seed, n, packing):
    from bvcnav.navigation.yielding import make_way_inputs

    rng = np.random.default_rng(seed)
    p = rng.uniform(-10, 10, (n, 2))
    t = p + rng.normal(0, 1, (n, 2)) * rng.choice([0.0, 1.0], (n, 1))
    goals = p + rng.normal(0, 2, (n, 2))
    rel = t - p
    dist = np.sqrt(rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1])
    reached, aside, holding = _flags(rng, n, 0.3), _flags(rng, n, 0.2), _flags(rng, n, 0.1)
    yielding, detour = rng.integers(0, 2, n), rng.integers(0, 2, n)
    contracting = _flags(rng, n, 0.1) if packing else np.zeros(0, bool)
    side = aside.copy()
    u, length, movers, parked = make_way_inputs(
        p, t, dist, goals, reached, side, holding, yielding, detour, contracting, 1.5
    )
    # the array code of Navigator._update_make_way
    aside &= ~reached
    busy = holding | (yielding > 0) | (detour > 0)
    if packing:
        busy = busy | contracting
    parked0 = (reached | aside) & ~busy
    movers0 = ~(reached | aside | holding) & (yielding == 0)
    u0 = (t - p) / np.where(dist > 0, dist, 1.0)[:, None]
    d = p - goals
    length0 = np.minimum(np.maximum(dist, np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])), 1.5)
    for got, want in ((side, aside), (u, u0), (length, length0), (movers, movers0), (parked, parked0)):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("threads", [1, 2])
def test_roundabout_advance_on_threads_equals_the_array_code(threads):
    from bvcnav.threads import set_threads

    rng = np.random.default_rng(7)
    n = 5000
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    s = np.column_stack([60.0 * np.cos(angle), 60.0 * np.sin(angle)])
    g = -s + rng.normal(0, 0.3, (n, 2))
    paths = roundabout_paths(s, g, via_points(s, g, 0.2, 0.9, 2))
    active = paths.active.copy()
    sigma = np.where(active, rng.uniform(0, 1, n) * paths.length, 0.0)
    targets = np.full((n, 2), np.nan)
    p = paths.point(rng.uniform(0, 1, n) * paths.length, np.arange(n)) + rng.normal(0, 0.4, (n, 2))
    rows = np.flatnonzero(active)
    assert len(rows) > 2048  # the threaded kernel
    new = np.maximum(sigma[rows], _path_project_reference(paths, p[rows], rows))
    done = new + 0.6 >= paths.length[rows]
    want = _path_point_reference(paths, new + 0.6, rows)
    want[done] = np.nan
    set_threads(threads)
    try:
        got = paths.advance(p, active, sigma, targets, 0.6)
    finally:
        set_threads(None)
    np.testing.assert_array_equal(got, rows[done])
    np.testing.assert_array_equal(sigma[rows], new)
    np.testing.assert_array_equal(targets[rows], want)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 200))
def test_row_selection_kernels_equal_numpy_indexing(seed, n):
    from bvcnav.navigation.bookkeeping import compact_rows, select_targets

    rng = np.random.default_rng(seed)
    keep, first, second = _flags(rng, n, 0.6), _flags(rng, n, 0.3), _flags(rng, n, 0.3)
    p, steps, vel, base, a, b = (rng.normal(0, 1, (n, 2)) for _ in range(6))
    active, horizons = _flags(rng, n, 0.5), rng.uniform(0, 20, n)
    for got, want in zip(compact_rows(keep, p, steps, vel, active, horizons), (p, steps, vel, active, horizons)):
        np.testing.assert_array_equal(got, want[keep])
    want = np.where(second[:, None], b, np.where(first[:, None], a, base))
    np.testing.assert_array_equal(select_targets(base, first, a, second, b), want)
