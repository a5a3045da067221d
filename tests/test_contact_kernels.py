"""The compiled pair passes of the open carrot and the head-on rules equal the k-d tree code they replaced.

Both rules only choose targets (every robot still moves inside its buffered
Voronoi cell, Zhou et al. 2017, Theorem 1); what must not change is which
robots they pick: the flags are compared bit for bit with the SciPy k-d tree
implementations kept in ``tests/_contact_reference.py``, on hypothesis crowds
with pairs at exactly the search radius, coincident targets, parked robots,
mixed radii and read-only float32 input; and whole runs are unchanged.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import Simulator, scenarios
from bvcnav.navigation.head_on import head_on_state
from bvcnav.navigation.open_carrot import open_carrot_targets, straight_conflict_free

from ._contact_reference import head_on_state_reference, open_carrot_targets_reference, straight_conflict_free_reference

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def crowds(draw):
    """Positions on a coarse lattice (many pairs at exactly the radius), steps and last steps."""
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lattice = draw(st.sampled_from([0.25, 0.5, 0.1]))
    side = draw(st.integers(2, 8))
    p = rng.integers(0, side, (n, 2)) * lattice + rng.choice([0.0, 1e-3], (n, 1)) * rng.standard_normal((n, 2))
    p = p + draw(st.sampled_from([0.0, 1234.5, -1e5]))  # far from the origin: the grid's floor of the cell index
    s = rng.choice([0.0, 0.1, 0.2], (n, 1)) * rng.standard_normal((n, 2))
    w = rng.choice([0.0, 0.1, 0.2], (n, 1)) * rng.standard_normal((n, 2))
    return p, s, w, rng


@SETTINGS
@given(crowds(), st.sampled_from([0.0, 1.0, 3.0]), st.sampled_from([0.0, 10.0]), st.sampled_from([0.25, 0.5, 0.6]))
def test_straight_conflict_free_equals_the_kd_tree_reference(crowd, horizon, parked_h, clearance):
    p, s, w, rng = crowd
    n = len(p)
    rows = rng.random(n) < 0.7
    parked = rng.random(n) < 0.3
    args = dict(rows=rows, parked=parked, parked_horizon=parked_h)
    got = straight_conflict_free(p, s, w, clearance, horizon, **args)
    want = straight_conflict_free_reference(p, s, w, clearance, horizon, **args)
    np.testing.assert_array_equal(got, want)
    # any array-like, unmodified: read-only float32 views give the flags of their float64 values
    p32, s32, w32 = (np.asarray(a, dtype=np.float32) for a in (p, s, w))
    for a in (p32, s32, w32):
        a.flags.writeable = False
    got32 = straight_conflict_free(p32, s32, w32[::1], clearance, horizon, **args)
    want32 = straight_conflict_free_reference(p32, s32, w32, clearance, horizon, **args)
    np.testing.assert_array_equal(got32, want32)


@SETTINGS
@given(crowds(), st.sampled_from([0.0, 1.0]), st.sampled_from([0.0, 10.0]), st.sampled_from([0.0, 0.3]))
def test_open_carrot_targets_equal_the_kd_tree_reference(crowd, horizon, parked_h, reach):
    p, _, w, rng = crowd
    n = len(p)
    targets = p + rng.choice([0.0, 0.1, 2.0], (n, 1)) * rng.standard_normal((n, 2))
    rows, parked = rng.random(n) < 0.8, rng.random(n) < 0.2
    args = (p, targets, rows, w, reach, 0.5, horizon, 0.2)
    got = open_carrot_targets(*args, parked=parked, parked_horizon=parked_h)
    want = open_carrot_targets_reference(*args, parked=parked, parked_horizon=parked_h)
    np.testing.assert_array_equal(got, want)
    # on the line to the target, at most reach ahead (or the target itself)
    moved = np.any(got != targets, axis=1)
    assert np.all(np.linalg.norm(got[moved] - p[moved], axis=1) <= reach * (1 + 1e-12))


@SETTINGS
@given(crowds(), st.sampled_from([0.25, 0.5, 0.65]), st.booleans(), st.sampled_from([0.1, -1.0]))
def test_head_on_state_equals_the_kd_tree_reference(crowd, contact, mixed, toward):
    p, s, _, rng = crowd
    n = len(p)
    nominal = p + 3.0 * s
    same = rng.random(n) < 0.2
    nominal[same] = p[same]  # at the target: no heading
    stall = rng.integers(0, 4, n)
    detour = rng.integers(0, 2, n) * rng.integers(0, 3, n)
    idle = rng.random(n) < 0.1
    radii = rng.choice([0.1, 0.15, 0.2], n) if mixed else None
    kw = dict(contact=contact, min_stall=2, radii=radii, toward=toward)
    got = head_on_state(p, nominal, stall, detour, idle, **kw)
    want = head_on_state_reference(p, nominal, stall, detour, idle, **kw)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_a_pair_at_exactly_the_radius_is_a_pair():
    # 0.5 apart (exact in binary), clearance 0.5: query_pairs' d <= r takes the pair; so must the grid
    p = np.array([[0.0, 0.0], [0.5, 0.0], [7.0, 7.0]])
    s = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    w = np.array([[0.0, 0.0], [-0.1, 0.0], [0.0, 0.0]])
    for h in (0.0, 2.0):
        np.testing.assert_array_equal(
            straight_conflict_free(p, s, w, 0.5, h), straight_conflict_free_reference(p, s, w, 0.5, h)
        )
    nominal = np.array([[1.0, 0.0], [-1.0, 0.0], [7.0, 7.0]])
    args = (p, nominal, [2, 2, 2], [0, 0, 0], [False] * 3)
    got, want = head_on_state(*args, contact=0.5, min_stall=2), head_on_state_reference(*args, contact=0.5, min_stall=2)
    np.testing.assert_array_equal(got[0], want[0])
    assert got[0].tolist() == [True, True, False] and got[1].tolist() == [False, False, True]


def _run_digest(sim, steps):
    out = []
    for _ in range(steps):
        out.append(np.array(sim.step()))
    return np.stack(out), sim.status


def test_random_crowd_runs_unchanged_with_the_reference_passes(monkeypatch):
    """A random crowd (open carrot and head-on rules on) steps the same with the k-d tree passes: safe and moving."""
    import bvcnav.navigation.head_on as ho
    import bvcnav.navigation.open_carrot as oc

    sc = scenarios.random(150, seed=3)
    new, status_new = _run_digest(Simulator(sc), 60)
    monkeypatch.setattr(oc, "open_carrot_targets", open_carrot_targets_reference)
    monkeypatch.setattr(ho, "head_on_state", head_on_state_reference)
    old, status_old = _run_digest(Simulator(sc), 60)
    np.testing.assert_array_equal(new, old)
    np.testing.assert_array_equal(status_new, status_old)
    d = np.linalg.norm(new[:, :, None] - new[:, None], axis=-1) + np.eye(sc.n_robots) * 1e9
    assert d.min() >= 2 * sc.safety_radius - 1e-9  # Zhou et al. 2017, Theorem 1
    start = np.asarray(sc.starts)
    goal = np.asarray(sc.goals)
    assert np.linalg.norm(new[-1] - goal, axis=1).sum() < np.linalg.norm(start - goal, axis=1).sum()
