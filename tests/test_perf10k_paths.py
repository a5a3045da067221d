"""Roundabout paths' projection with the tangent shortcut: the previous kernel's arc lengths, bit for bit.

:func:`bvcnav.navigation.flow._tangent_projection` returns a tangent's arc
length without the arc's ``hypot``, cosine and sine when the tangents' distances
(``sqrt(dx^2 + dy^2)``) differ by more than ``1e-9`` of the coordinates'
magnitude and the nearer one beats the arc's lower bound ``| |p - c| - rho |``
by as much. The previous kernel (``tests/_paths_reference.py``) is the reference:
on hypothesis paths (lattice starts and goals, equal tangents, zero radii),
points on every piece, at the tangent points, centres, starts and goals, and
far from the origin, :meth:`RoundaboutPaths.project` and
:meth:`RoundaboutPaths.advance` give the same bits; and a run of a random
crowd on roundabout paths is the same with the previous kernel patched in,
every pair >= 2 r_s apart (Zhou et al. 2017, Theorem 1), robots arriving.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

import bvcnav.navigation.flow as flow
from bvcnav import Simulator, scenarios
from bvcnav.navigation.flow import roundabout_paths

from ._paths_reference import advance_reference, project_reference


@njit(cache=True)
def _decided(q, rows, s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2):
    """How many of the points the shortcut decides."""
    count = 0
    for k in range(len(rows)):
        count += flow._tangent_projection(rows[k], q[k, 0], q[k, 1], s, t1, t2, g, centre, radius, l1, arc)[0]
    return count


def _paths(rng, n, lattice, origin):
    """n paths (some without a disc: radius 0) and (M, 2) query points on and around them, and the rows."""
    if lattice:  # integer starts and goals: equal distances to the two tangents happen
        s = rng.integers(-6, 7, (n, 2)).astype(float)
        g = rng.integers(-6, 7, (n, 2)).astype(float)
    else:
        s = rng.uniform(-8, 8, (n, 2))
        g = rng.uniform(-8, 8, (n, 2))
    g[np.all(s == g, axis=1)] += 1.0
    u = (g - s) / np.linalg.norm(g - s, axis=1, keepdims=True)
    b = rng.choice([0.0, 0.5, 1.0, 2.0], n) * rng.uniform(0.2, 1.0, n)
    via = 0.5 * (s + g) + b[:, None] * np.column_stack([u[:, 1], -u[:, 0]])
    via[rng.random(n) < 0.15] = np.nan  # no path: zero radius and lengths
    paths = roundabout_paths(s + origin, g + origin, via + origin)
    rows = np.repeat(np.arange(n), 12)
    sigma = rng.uniform(-0.2, 1.2, len(rows)) * paths.length[rows]
    on = paths.point(sigma, rows)
    noise = rng.choice([0.0, 1e-12, 1e-3, 0.3, 2.0], (len(rows), 1)) * rng.normal(size=(len(rows), 2))
    q = on + noise
    k = len(rows) // 12
    special = [paths.t1, paths.t2, paths.centre, paths.start, paths.goal, 0.5 * (paths.t1 + paths.t2)]
    for t, pts in enumerate(special):  # exact pieces' ends and centres: ties and zero distances
        q[t * k : (t + 1) * k] = pts[rows[t * k : (t + 1) * k]]
    return paths, q, rows


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 30),
    lattice=st.booleans(),
    origin=st.sampled_from([0.0, 1234.5, 1e5, -3e7]),
    seed=st.integers(0, 2**31 - 1),
)
def test_projection_equals_the_previous_kernel(n, lattice, origin, seed):
    rng = np.random.default_rng(seed)
    paths, q, rows = _paths(rng, n, lattice, origin)
    got = paths.project(q, rows)
    angle = paths._angles(q, rows)
    want = project_reference(q, rows, angle, *paths._pieces())
    assert got.tobytes() == want.tobytes()


def test_the_shortcut_decides_most_points_and_not_all():
    """On these paths both ways are taken (the test above compares both)."""
    rng = np.random.default_rng(0)
    paths, q, rows = _paths(rng, 40, False, 0.0)
    decided = _decided(q, rows, *paths._pieces())
    assert 0.3 * len(rows) < decided < len(rows)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 30),
    lattice=st.booleans(),
    origin=st.sampled_from([0.0, 1234.5, 1e5, -3e7]),
    reach=st.floats(0.0, 3.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_advance_equals_the_previous_kernel(n, lattice, origin, reach, seed):
    """Followers at one point each (NaN progress for some): sigma, targets, who leaves: the same bits."""
    rng = np.random.default_rng(seed)
    paths, q, rows = _paths(rng, n, lattice, origin)
    pick = np.unique(rng.integers(0, len(rows), n)) if len(rows) else rows
    p = np.full((n, 2), 5.0 + origin)
    p[rows[pick]] = q[pick]
    active = paths.active.copy()
    active[rng.random(n) < 0.2] = False
    sigma = rng.uniform(0.0, 1.0, n) * paths.length
    sigma[rng.random(n) < 0.1] = np.nan
    targets = np.zeros((n, 2))
    a2, s2, t2 = active.copy(), sigma.copy(), targets.copy()
    left = paths.advance(p, active, sigma, targets, reach)
    r = np.flatnonzero(a2)
    pr = np.ascontiguousarray(p[r])
    gone = advance_reference(pr, r, paths._angles(pr, r), float(reach), a2, s2, t2, paths._pieces())
    np.testing.assert_array_equal(left, r[gone])
    assert active.tobytes() == a2.tobytes() and sigma.tobytes() == s2.tobytes() and targets.tobytes() == t2.tobytes()


def test_a_run_on_roundabout_paths_is_the_same_with_the_previous_kernel(monkeypatch):
    """A random crowd that takes roundabout paths: the same positions every step; pairs >= 2 r_s; arrivals."""
    sc = scenarios.random(80, seed=1)
    new = Simulator(sc)
    new_runs = []
    for _ in range(120):
        new.step()
        new_runs.append(new.positions.copy())
    calls = []

    def previous(p, rows, angle, reach, active, sigma, targets, pieces):
        calls.append(len(rows))
        return advance_reference(p, rows, angle, reach, active, sigma, targets, pieces)

    monkeypatch.setattr(flow, "_path_advance", previous)
    old = Simulator(sc)
    for k in range(120):
        old.step()
        np.testing.assert_array_equal(old.positions, new_runs[k])
        d = np.linalg.norm(new_runs[k][:, None] - new_runs[k][None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 2 * sc.safety_radius - 1e-9
    assert sum(calls) > 0  # robots followed roundabout paths
    assert new.reached.sum() >= 20  # and arrived
