"""The fixed-cost cuts of the simulator step give the results of the code they replaced.

The compiled flag passes of the navigator are compared with the array
expressions they replaced (kept verbatim below), the validation fast paths
with the general path (same arrays returned, same errors), and whole runs with
the lazy rules (make way with nobody parked, the blockers' yield with nobody
able to yield) keep the safety and progress of a run. Measured positions
given to ``Simulator.step`` are still validated.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Simulator, scenarios
from bvcnav.navigation.bookkeeping import flag_pass, target_flags
from bvcnav.validation import as_points, check_nonnegative, check_number, max_abs

_counts = st.integers(1, 40)


def _state(draw, n):
    ints = st.integers(0, 4)
    arr = lambda s: np.array(draw(st.lists(s, min_size=n, max_size=n)))  # noqa: E731
    return {
        "detour_left": arr(ints).astype(np.int64),
        "rotating": arr(st.booleans()).astype(bool),
        "yield_left": arr(ints).astype(np.int64),
        "stall_count": arr(st.integers(0, 12)).astype(np.int64),
        "last_progress": arr(st.integers(0, 60)).astype(np.int64),
        "reached": arr(st.booleans()).astype(bool),
        "holding": arr(st.booleans()).astype(bool),
        "aside": arr(st.booleans()).astype(bool),
    }


@settings(max_examples=200, deadline=None)
@given(st.data(), _counts, st.integers(0, 80), st.integers(1, 40), st.integers(1, 10))
def test_flag_passes_equal_the_array_code(data, n, step, window, stall_steps):
    s = _state(data.draw, n)
    # the array code of Navigator.stuck / no_progress / _targets before the compiled passes
    stuck = s["stall_count"] >= stall_steps
    idle = s["reached"] | s["holding"] | s["aside"]
    no_progress = (step - s["last_progress"] >= window) & ~idle
    detour = (s["detour_left"] > 0) & s["rotating"]
    yielding = s["yield_left"] > 0
    free = ~(detour | yielding | (s["detour_left"] > 0) | no_progress | s["aside"])

    flagged, count = flag_pass(
        s["stall_count"], stall_steps, step, s["last_progress"], window, s["reached"], s["holding"], s["aside"]
    )
    assert np.array_equal(flagged, stuck | no_progress) and count == int((stuck | no_progress).sum())
    d, y, f, special = target_flags(
        s["detour_left"], s["rotating"], s["yield_left"], step, s["last_progress"], window,
        s["reached"], s["holding"], s["aside"],
    )  # fmt: skip
    assert np.array_equal(d, detour) and np.array_equal(y, yielding) and np.array_equal(f, free)
    assert special == int((detour | yielding).sum())


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from([0.0, -0.0]),
        min_size=2,
        max_size=40,
    )
)
def test_validation_fast_paths_agree_with_the_general_path(values):
    a = np.array(values[: len(values) // 2 * 2], dtype=float).reshape(-1, 2)
    # max_abs: the compiled pass equals numpy's two reductions (NaN in, NaN out)
    lo, hi = float(a.min()), float(a.max())
    want = max(-lo, hi) if lo == lo and hi == hi else float("nan")
    got = max_abs(a)
    assert (got == want) or (got != got and want != want)
    assert max_abs(a[::-1].T.copy().T) == got or got != got  # a non-C-contiguous copy takes the reductions
    # as_points: a C-contiguous float64 array is returned as is when finite, refused otherwise;
    # a read-only or strided one gets the same answer through the general path
    finite = bool(np.isfinite(a).all())
    for arr in (a, a.copy(order="F"), np.asarray(a.tolist())):
        ro = arr.copy()
        ro.setflags(write=False)
        for x in (arr, ro):
            if finite:
                out = as_points(x, "positions", len(a))
                assert np.array_equal(out, a) and out.flags.writeable and out.flags.c_contiguous
                assert (out is x) == (x.flags.c_contiguous and x.flags.writeable)
            else:
                with pytest.raises(ValueError, match="positions: expected finite numbers"):
                    as_points(x, "positions")


def test_float_fast_path_of_check_number_keeps_its_errors():
    assert check_nonnegative(0.2, "r") == 0.2 and check_number(-1.5, "x") == -1.5
    assert check_nonnegative(np.inf, "m", finite=False) == np.inf
    for bad, msg in ((float("nan"), "finite"), (np.inf, "finite"), (-0.1, ">= 0")):
        with pytest.raises(ValueError, match=f"r: expected a .*{msg}"):
            check_nonnegative(bad, "r")
    with pytest.raises(ValueError, match="x: expected a number > 0, got 0"):
        check_number(0.0, "x", low=0.0, strict=True)
    with pytest.raises(ValueError, match="x: expected a real number"):
        check_number(True, "x")


def test_measured_positions_are_still_validated():
    sim = Simulator(scenarios.circle(8, seed=0))
    p = np.array(sim.positions)
    p[3, 1] = np.nan
    with pytest.raises(ValueError, match="positions: must be finite"):
        sim.step(p)
    with pytest.raises(ValueError, match=r"positions: expected an array of shape \(8, 2\)"):
        sim.step(p[:5])
    # the simulator's own arrays are untouched by the refused calls: the next step is safe
    sim.step()
    assert np.isfinite(sim.positions).all()


@pytest.mark.parametrize("make", [lambda: scenarios.circle(60, seed=1), lambda: scenarios.random(60, seed=2)])
def test_runs_with_the_lazy_rules_stay_safe_and_finish(make):
    """Make way (nobody parked early on) and the blockers' yield (nobody able to yield) run lazily."""
    sc = make()
    sim = Simulator(sc)
    result = sim.run(max_steps=sc.max_steps)
    assert result.metrics["collisions"] == 0
    assert result.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert result.metrics["success"]
    # the flagged counts logged each step equal the navigator's flags
    assert result.flagged_counts[-1] == int(sim._nav.flagged.sum())


def test_max_abs_of_an_empty_array_raises_like_the_reductions():
    """The compiled pass must not read past an empty array (numba does not bounds-check)."""
    for a in (np.zeros((0, 2)), np.zeros((0, 2), dtype=np.float32)):
        with pytest.raises(ValueError):
            max_abs(a)
