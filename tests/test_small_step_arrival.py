"""The navigator's arrival pass and the simulator's fused-step tail give the results of the code they replaced.

``bookkeeping.arrival_pass`` (who is home, who enters the center region) is
compared with the array expressions of ``Navigator.reached`` / ``_in_center``
it replaced (kept verbatim below) on hypothesis crowds, with points exactly on
the tolerance and on the region's rim; ``update_core_pass`` with the passes it
fuses, in their order; whole runs of the plain update equal the general path's
bit for bit, keep every pair ``>= 2 r_s`` apart and arrive.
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


@settings(max_examples=200, deadline=None)
@given(st.data(), st.integers(1, 30), st.booleans(), st.integers(0, 60), st.integers(1, 30), st.integers(1, 8))
def test_update_core_pass_equals_the_passes_it_fuses(data, n, with_centre, step, window, stall_steps):
    from bvcnav.navigation.bookkeeping import flag_pass, progress_pass, update_core_pass

    pts = lambda: np.array(data.draw(st.lists(st.tuples(_coord, _coord), min_size=n, max_size=n)), float)  # noqa: E731
    flags = lambda: np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool)  # noqa: E731
    ints = lambda lo, hi: np.array(data.draw(st.lists(st.integers(lo, hi), min_size=n, max_size=n)), np.int64)  # noqa: E731
    after, before, goals = pts(), pts(), pts()
    centre = np.array(data.draw(st.tuples(_coord, _coord)), float)
    tol = data.draw(st.floats(0.0, 2.0))
    radius = data.draw(st.floats(0.0, 20.0)) if with_centre else -1.0
    on_goal = flags()
    after[on_goal] = goals[on_goal] + [tol, 0.0]  # exactly on the tolerance circle
    phase, reached, holding, aside = flags(), flags(), flags(), flags()
    stall, last, detour, attempts = ints(0, 10), ints(0, 60), ints(0, 3), ints(0, 4)
    best = np.array(data.draw(st.lists(st.floats(0.0, 100.0) | st.just(np.inf), min_size=n, max_size=n)), float)
    prog_tol = 0.01

    # the passes of Navigator.update in order (the general path)
    p_phase, p_best, p_attempts = phase.copy(), best.copy(), attempts.copy()
    was, _ = flag_pass(stall, stall_steps, step, last, window, reached, holding, aside)
    r, switched, count = arrival_pass(after, goals, tol, centre, radius, p_phase)
    p_phase |= switched
    p_best[switched] = np.inf
    nominal = np.where(p_phase[:, None], goals, centre) if with_centre else goals
    dist = distances(after, nominal)
    nb, nl, moved, vel = progress_pass(
        after, before, dist, p_best, prog_tol, r, holding, aside, step + 1, last, detour, p_attempts
    )

    f_phase, f_best, f_attempts = phase.copy(), best.copy(), attempts.copy()
    got = update_core_pass(
        after, before, goals, tol, centre, radius, f_phase, stall, stall_steps, step, last, window,
        reached, holding, aside, f_best, prog_tol, detour, f_attempts,
    )  # fmt: skip
    want = (was, r, count, dist, nb, nl, moved, vel)
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(np.asarray(g), np.asarray(w))
    assert np.array_equal(f_phase, p_phase) and np.array_equal(f_best, p_best)
    assert np.array_equal(f_attempts, p_attempts)


def _run(sc, steps, deadlock):
    sim = Simulator(sc, deadlock=deadlock)
    trace = [sim.positions.copy()]
    for _ in range(steps):
        trace.append(sim.step().copy())
    return np.array(trace), sim.result()


def test_plain_update_runs_equal_the_general_path(monkeypatch):
    from bvcnav.navigation.navigator import Navigator

    scenes = [
        (scenarios.circle(24, radius=6.0, seed=0), 200, None),  # a center region: phase switches
        # without via points the plain update runs on every step: flags, detours, make way
        (scenarios.random(40, seed=3), 150, {"via_offset": False}),
    ]
    plain_steps = []
    fused = Navigator._update_plain

    def counted(self, before, after):
        plain_steps.append(1)
        return fused(self, before, after)

    monkeypatch.setattr(Navigator, "_update_plain", counted)
    plain = [_run(*scene) for scene in scenes]
    assert len(plain_steps) > 150  # the fused pass ran
    monkeypatch.setattr(Navigator, "_plain_update", lambda self: False)
    for (sc, k, dl), (trace, res) in zip(scenes, plain, strict=True):
        ref_trace, ref = _run(sc, k, dl)
        assert np.array_equal(trace, ref_trace)  # bit for bit
        assert np.array_equal(res.status, ref.status)
        assert res.metrics["deadlock_events"] == ref.metrics["deadlock_events"]
        assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9  # Zhou et al. 2017, Theorem 1
        assert int(np.sum(res.status == "reached")) > 0  # progress
