"""Make way's compiled pass equals the pass it replaced, bit for bit.

Make way only moves target points (every robot still moves inside its
buffered Voronoi cell, Zhou et al. 2017, Theorem 1); what must not change is
which parked robots make way, for which mover and where. The pass scans
fewer grid cells per mover (its disc's cells, widened by a rounding margin,
one contiguous range per row) than the one kept in
``tests/_make_way_reference.py`` (one ring more, cell by cell): compared on
hypothesis crowds on coarse lattices (anchors exactly on the disc, the strip's
edges and the mover's line, equal ``along`` for several movers), far from the
origin, with mixed radii; and whole runs are unchanged.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav.navigation.yielding import make_way_targets

from ._make_way_reference import make_way_kernel_reference

SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def crowds(draw):
    """Positions and anchors on a lattice, lattice directions, lengths, movers and parked robots."""
    n = draw(st.integers(2, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    lattice = draw(st.sampled_from([0.25, 0.5, 0.1]))
    side = draw(st.integers(2, 10))
    shift = draw(st.sampled_from([0.0, 1234.5, -1e5, 3e7]))  # far from the origin: the cell ranges' margin
    jitter = rng.choice([0.0, 1e-3], (n, 1)) * rng.standard_normal((n, 2))
    p = rng.integers(0, side, (n, 2)) * lattice + jitter + shift
    g = np.where(rng.random((n, 1)) < 0.5, p, rng.integers(0, side, (n, 2)) * lattice + shift)
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [0.6, 0.8], [0.0, 0.0]])
    u = np.where(rng.random((n, 1)) < 0.6, dirs[rng.integers(0, len(dirs), n)], rng.standard_normal((n, 2)))
    u /= np.maximum(np.hypot(u[:, 0], u[:, 1]), 1e-300)[:, None]
    length = rng.choice([0.0, lattice, 2 * lattice, 1.0, 2.5], n)
    movers = rng.random(n) < draw(st.sampled_from([0.3, 0.7, 1.0]))
    parked = rng.random(n) < draw(st.sampled_from([0.1, 0.5, 1.0]))
    extra = None if draw(st.booleans()) else rng.choice([0.0, 0.05, -0.02], n)
    return p, u, length, movers, parked, g, extra


@SETTINGS
@given(crowds(), st.sampled_from([0.25, 0.5, 0.3, 1e-3]))
def test_make_way_targets_equal_the_previous_pass(crowd, clearance):
    p, u, length, movers, parked, g, extra = crowd
    got = make_way_targets(p, u, length, movers, parked, g, clearance, extra)
    e = np.zeros(len(p)) if extra is None else extra
    rows, targets, served = make_way_kernel_reference(p, u, length, movers, parked, g, clearance, e)
    np.testing.assert_array_equal(got.rows, rows)
    np.testing.assert_array_equal(got.movers, served)
    np.testing.assert_array_equal(got.targets, targets)
    # every robot making way is a parked robot serving a mover, and its point lies on the strip's edge
    assert parked[got.rows].all() and movers[got.movers].all()
    assert not (got.rows == got.movers).any()
    # any array-like, unmodified: read-only float32 views give the result of their float64 values
    p32, u32, g32 = (np.asarray(a, dtype=np.float32) for a in (p, u, g))
    for a in (p32, u32, g32):
        a.flags.writeable = False
    got32 = make_way_targets(p32, u32, length.tolist(), movers, parked, g32, clearance, extra)
    rows32, targets32, served32 = make_way_kernel_reference(
        p32.astype(float), u32.astype(float), length, movers, parked, g32.astype(float), clearance, e
    )
    np.testing.assert_array_equal(got32.rows, rows32)
    np.testing.assert_array_equal(got32.targets, targets32)
    np.testing.assert_array_equal(got32.movers, served32)


def test_runs_with_the_previous_pass_patched_in_are_unchanged(monkeypatch):
    """A random crowd whose early arrivals make way: identical runs, every pair >= 2 r_s, progress."""
    from scipy.spatial.distance import pdist

    from bvcnav import Simulator, scenarios
    from bvcnav.geometry.vectors import distances
    from bvcnav.navigation import yielding

    sc = scenarios.random(100, seed=2)

    def run():
        sim = Simulator(sc)
        trace, aside = [], 0
        for _ in range(120):
            sim.step()
            trace.append(sim.positions.copy())
            aside += int(sim._nav._aside.sum())
        return np.array(trace), sim.status.copy(), aside

    got, got_status, got_aside = run()
    with monkeypatch.context() as m:
        m.setattr(yielding, "_make_way_kernel", make_way_kernel_reference)
        want, want_status, want_aside = run()
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_status, want_status)
    assert got_aside == want_aside > 0  # robots made way
    assert min(pdist(q).min() for q in got) >= 2 * sc.safety_radius - 1e-9  # Zhou et al. 2017, Theorem 1
    assert distances(got[-1], sc.goals).mean() < 0.5 * distances(sc.starts, sc.goals).mean()


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 60), st.sampled_from([1, 3, 10]), st.sampled_from([0, 2, 10]))
def test_make_way_stall_pass_equals_make_way_stalls(seed, n, window, cooldown):
    """The compiled stall counters equal :func:`make_way_stalls` of the hypot gaps, at exact ties too."""
    from bvcnav.navigation.yielding import make_way_stall_pass, make_way_stalls

    rng = np.random.default_rng(seed)
    step = rng.choice([0.1, 0.25], n)
    p = rng.integers(0, 4, (n, 2)) * 0.05
    target = p + rng.choice([0.0, 1.0], (n, 1)) * rng.integers(-3, 4, (n, 2)) * 0.05  # gaps of exactly one step
    target[rng.random(n) < 0.3] = np.nan  # no make-way point
    moved = rng.choice([0.0, 0.01, 0.1], n) * step  # exactly fraction * step: not stalled
    count = rng.integers(0, window + 1, n)
    off = rng.integers(0, 4, n)
    aside = rng.random(n) < 0.5
    want_count, want_off, ended = make_way_stalls(
        moved, step, 0.1, np.hypot(*(p - target).T), step, count, off, window, cooldown
    )
    want_aside = aside & ~ended
    got_count, got_off = make_way_stall_pass(p, target, moved, step, 0.1, count, off, window, cooldown, aside)
    np.testing.assert_array_equal(got_count, want_count)
    np.testing.assert_array_equal(got_off, want_off)
    np.testing.assert_array_equal(aside, want_aside)  # an ended episode: the robot is a mover again
    assert (got_off >= 0).all() and (got_count < window).all()
