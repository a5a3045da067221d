"""The compiled reactive-yield pass equals the k-d tree loop it replaced.

The yield only moves target points (every robot still moves inside its
buffered Voronoi cell, Zhou et al. 2017, Theorem 1); what must not change is
which robots it sends aside and where: the pass is compared bit for bit with
the loop kept in ``tests/_yield_reference.py``, on hypothesis crowds on coarse
lattices (pairs at exactly the yield radius, robots exactly on a flagged
robot's line or exactly abreast of it, equal distances to the goals), far from
the origin, with parked, holding, contracting, detouring and yielding robots;
and whole runs with the loop patched back in are unchanged.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from bvcnav import Simulator, scenarios
from bvcnav.geometry.vectors import distances
from bvcnav.navigation.yield_kernels import _candidates, _rounding_pairs, blockers_yield

from . import _yield_reference

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def states(draw):
    """A navigator's state at a resolution: positions on a lattice, targets, flags, counters."""
    n = draw(st.integers(2, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lattice = draw(st.sampled_from([0.25, 0.5, 0.1, 0.3]))
    side = draw(st.integers(2, 8))
    shift = draw(st.sampled_from([0.0, 1234.5, -1e5]))  # far from the origin: the grid's floor of the cell index
    jitter = rng.choice([0.0, 1e-3], (n, 1)) * rng.standard_normal((n, 2))
    p = rng.integers(0, side, (n, 2)) * lattice + jitter + shift
    nominal = rng.integers(-2, side + 2, (n, 2)) * lattice + shift  # lattice targets: exactly on / abreast lines
    same = rng.random(n) < 0.1
    nominal[same] = p[same]  # at the target: dist 0, no direction
    goals = np.where(rng.random((n, 1)) < 0.5, nominal, rng.integers(0, side, (n, 2)) * lattice + shift)
    idx = np.flatnonzero(rng.random(n) < draw(st.sampled_from([0.1, 0.4, 1.0])))
    flags = {
        "reached": rng.random(n) < 0.3,
        "holding": rng.random(n) < 0.1,
        "contracting": rng.random(n) < draw(st.sampled_from([0.0, 0.1])),
        "detour_left": np.where(rng.random(n) < 0.1, 5, 0).astype(np.int64),
        "yield_left": np.where(rng.random(n) < 0.1, 3, 0).astype(np.int64),
    }
    flags["detour_left"][idx] = 4  # the flagged robots started their detours
    return p, nominal, goals, idx, flags, rng


def _run(fn, p, nominal, goals, idx, flags, yield_parked, priority, radius, distance, yield_steps):
    n = len(p)
    out = {
        "waypoint": np.full((n, 2), np.nan),
        "yield_left": flags["yield_left"].copy(),
        "stall_count": np.arange(n, dtype=np.int64),
        "last_progress": np.arange(n, dtype=np.int64) * 2,
        "best_distance": np.linspace(1.0, 2.0, n),
    }
    events = fn(
        idx, p, nominal, distances(p, nominal), distances(p, goals), flags["reached"], flags["holding"],
        flags["contracting"], flags["detour_left"], out["yield_left"], yield_parked, priority, radius, distance,
        yield_steps, 17, out["waypoint"], out["stall_count"], out["last_progress"], out["best_distance"],
    )  # fmt: skip
    return events, out


@SETTINGS
@given(
    states(),
    st.sampled_from([(True, False), (False, True), (True, True)]),
    st.sampled_from([0.5, 0.75, 1.0, 0.3]),
    st.sampled_from([0, 1, 10]),
)
def test_blockers_yield_equals_the_kd_tree_loop(state, who, radius, yield_steps):
    p, nominal, goals, idx, flags, _ = state
    args = (p, nominal, goals, idx, flags, *who, radius, 0.6, yield_steps)
    got_events, got = _run(blockers_yield, *args)
    want_events, want = _run(_yield_reference.blockers_yield_loop, *args)
    assert got_events == want_events
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    # every robot sent aside goes sideways by the yield distance, and only robots that may yield
    moved = ~np.isnan(got["waypoint"][:, 0])
    assert not (moved & (flags["detour_left"] > 0)).any()
    assert not (moved & flags["contracting"]).any()
    if yield_steps > 0:
        np.testing.assert_allclose(np.hypot(*(got["waypoint"][moved] - p[moved]).T), 0.6, rtol=1e-9)


def test_a_sign_left_to_the_rounding_is_numpys():
    """Robots almost exactly abreast of the flagged robot: the pass asks numpy for the sign of ``off @ u``."""
    rng = np.random.default_rng(3)
    n = 200
    theta = rng.uniform(0, 2 * np.pi, n)
    u = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    p = np.zeros((2 * n, 2))
    p[0::2] = rng.uniform(-5, 5, (n, 2))
    p[1::2] = p[0::2] + 0.3 * np.stack([-u[:, 1], u[:, 0]], axis=1)  # abreast: ahead ~ 1e-17 either sign
    nominal = p.copy()
    nominal[0::2] += 3.0 * u
    flags = {
        "reached": np.tile([False, True], n),
        "holding": np.zeros(2 * n, dtype=bool),
        "contracting": np.zeros(2 * n, dtype=bool),
        "detour_left": np.tile([4, 0], n).astype(np.int64),
        "yield_left": np.zeros(2 * n, dtype=np.int64),
    }
    idx = np.arange(0, 2 * n, 2)
    start, near = _candidates(p, p[idx], 0.5)
    assert len(_rounding_pairs(idx, p, nominal, distances(p, nominal), start, near, 0.5)) >= n // 2
    args = (p, nominal, nominal, idx, flags, True, False, 0.5, 0.6, 10)
    got_events, got = _run(blockers_yield, *args)
    want_events, want = _run(_yield_reference.blockers_yield_loop, *args)
    assert got_events == want_events > 0
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def _digest(sc, monkeypatch=None, steps=80, **deadlock):
    if monkeypatch is not None:
        _yield_reference.patch(monkeypatch)
    sim = Simulator(sc, deadlock=deadlock or None)
    trace = []
    for _ in range(steps):
        sim.step()
        trace.append(sim.positions.copy())
    return np.array(trace), sim.status.copy(), sim._nav.yield_events


def test_runs_with_the_loop_patched_in_are_unchanged(monkeypatch):
    """Random crowds with parked and (with ``priority``) moving robots yielding: identical runs."""
    for sc, opts in [
        (scenarios.random(120, seed=1), {"priority": True}),
        (scenarios.random(80, seed=1), {}),
    ]:
        got, got_status, got_events = _digest(sc, **opts)
        with monkeypatch.context() as m:
            want, want_status, want_events = _digest(sc, m, **opts)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_status, want_status)
        assert got_events == want_events > 0
        # every pair stays >= 2 r_s apart (Zhou et al. 2017, Theorem 1)
        assert min(pdist(q).min() for q in got) >= 2 * sc.safety_radius - 1e-9
        # and the robots make progress toward their goals
        start = distances(sc.starts, sc.goals)
        assert distances(got[-1], sc.goals).mean() < 0.8 * start.mean()
