"""Deadlock detection and resolution (navigation layer)."""

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from bvcnav import DeadlockOptions, Scenario, compute_cells, load_scenario, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.base import Controller, StepOutput
from bvcnav.controllers.geometric import geometric_step
from bvcnav.navigation import Navigator

SUITE = Path(__file__).resolve().parents[1] / "benchmarks" / "scenarios"
RS = 0.2
OFF = DeadlockOptions(
    right_hand=False, vertex_rule=False, yield_parked=False, priority=False, right_offset=False, via_offset=False
)
REACTIVE = DeadlockOptions(right_offset=False, via_offset=False)
ALL_ON = DeadlockOptions(vertex_rule=True, priority=True, resolve_livelock=True)


def _min_pair_distance(p):
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    d[np.diag_indices(len(p))] = np.inf
    return d.min()


coords = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
points = st.lists(st.tuples(coords, coords), min_size=2, max_size=7)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    starts=points,
    goal_seed=st.integers(0, 2**16),
    stalls=st.integers(0, 60),
    options=st.sampled_from([DeadlockOptions(), ALL_ON]),
    boxed=st.booleans(),
)
def test_one_resolved_step_keeps_every_pair_apart(starts, goal_seed, stalls, options, boxed):
    p = np.array(starts, dtype=float)
    assume(_min_pair_distance(p) >= 2 * RS)
    rng = np.random.default_rng(goal_seed)
    goals = p[rng.permutation(len(p))]  # robots swap places: crowded, blocking
    ws = np.array([[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]) if boxed else None
    sc = Scenario(name="prop", starts=p, goals=goals, safety_radius=RS, workspace=ws)
    nav = Navigator(sc, options)
    for _ in range(stalls):  # standing still: robots get flagged, detours and yields start
        nav.update(p, p)
    targets = nav.targets(p)
    assert targets.shape == p.shape and np.isfinite(targets).all()
    bounds = None if ws is not None else open_plane_bounds(p, targets)
    cells = compute_cells(p, RS, ws, bounds=bounds)
    nxt, _ = geometric_step(cells, p, targets, sc.max_speed * sc.dt)
    assert _min_pair_distance(nxt) >= 2 * RS - 1e-9


@pytest.mark.parametrize("name", ["head_on", "crossing_4", "circle_sym_8", "circle_sym_16"])
def test_small_suite_members_succeed_with_resolution(name):
    res = simulate(load_scenario(SUITE / f"{name}.toml"), deadlock=REACTIVE)
    m = res.metrics
    assert m["success"], res.status
    assert m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["min_distance"] >= 2 * RS - 1e-9
    assert m["robots_ever_stuck"] >= 1  # the symmetric scenes do deadlock first


def test_without_resolution_symmetric_scenes_deadlock():
    for name in ("head_on", "circle_sym_8"):
        sc = load_scenario(SUITE / f"{name}.toml")
        res = simulate(sc, deadlock=OFF, max_steps=400)
        assert not res.metrics["success"]
        assert set(res.status) == {"deadlock"}
        assert res.metrics["steps"] == 400


@pytest.mark.parametrize(
    "options",
    [ALL_ON, DeadlockOptions(right_hand=False, vertex_rule=True), DeadlockOptions(flip_after=0, max_escalation=1)],
)
def test_resolution_variants_stay_safe_on_crossing(options):
    res = simulate(load_scenario(SUITE / "crossing_4.toml"), deadlock=options, max_steps=1500)
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert res.metrics["min_distance"] >= 2 * RS - 1e-9


class Oscillating(Controller):
    """Moves every robot 0.1 m east on even steps and back on odd ones (a livelock)."""

    name = "oscillating"
    uses_cells = False

    def step(self, inp):
        sign = 1.0 if inp.step % 2 == 0 else -1.0
        return StepOutput(inp.positions + [0.1 * sign, 0.0])


class Frozen(Controller):
    """Never moves."""

    name = "frozen"
    uses_cells = False

    def step(self, inp):
        return StepOutput(inp.positions.copy())


def test_livelock_is_flagged_and_ends_as_deadlock_at_max_steps():
    sc = Scenario(name="osc", starts=[[0.0, 0.0]], goals=[[5.0, 0.0]], max_steps=200)
    res = simulate(sc, controller=Oscillating(), deadlock=DeadlockOptions(progress_window=40))
    moved = np.linalg.norm(np.diff(res.positions, axis=0), axis=2)
    assert moved.min() > 0.05  # never "stalled": only the no-progress rule can catch it
    assert res.metrics["steps"] == 200
    assert list(res.status) == ["deadlock"]
    assert res.metrics["robots_ever_stuck"] == 1 and res.metrics["deadlock_events"] >= 1
    assert res.flagged_counts[:35].max() == 0 and res.flagged_counts[-1] == 1


@pytest.mark.parametrize("options", [DeadlockOptions(), ALL_ON, OFF])
def test_run_that_cannot_finish_ends_with_deadlock_or_timeout(options):
    sc = Scenario(name="frozen", starts=[[0.0, 0.0], [1.0, 0.0]], goals=[[3.0, 0.0], [1.0, 0.0]], max_steps=300)
    res = simulate(sc, controller=Frozen(), deadlock=options)
    assert res.metrics["steps"] == 300 and not res.metrics["success"]
    assert list(res.status) == ["deadlock", "reached"]
    short = simulate(sc, controller=Frozen(), deadlock=options, max_steps=5)
    assert list(short.status) == ["timeout", "reached"]


def test_options_are_validated():
    with pytest.raises(ValueError, match="deadlock.right_hand: expected true or false"):
        DeadlockOptions(right_hand=1)
    with pytest.raises(ValueError, match="deadlock.max_escalation"):
        DeadlockOptions(max_escalation=0)
    with pytest.raises(ValueError, match="unknown option"):
        simulate(load_scenario(SUITE / "head_on.toml"), deadlock={"vertexrule": True})


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("stall_steps", 1.5, "deadlock.stall_steps: expected an integer, got 1.5"),
        ("offset_angles", True, "deadlock.offset_angles: expected an integer, got True"),
        ("progress_window", float("nan"), "deadlock.progress_window: expected an integer, got nan"),
        ("offset_penalty_steps", float("nan"), "deadlock.offset_penalty_steps: expected a number, got nan"),
        ("route_carrot_steps", "3", "deadlock.route_carrot_steps: expected a number, got '3'"),
    ],
)
def test_every_integer_and_number_option_is_type_checked(key, value, message):
    # NaN compares false with every bound, so a range check alone let it through
    with pytest.raises(ValueError, match=re.escape(message)):
        DeadlockOptions(**{key: value})
    assert DeadlockOptions(offset_priority_steps=float("inf")).offset_priority_steps == float("inf")
