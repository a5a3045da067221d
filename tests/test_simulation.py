"""Golden scenarios and simulator invariants."""

import numpy as np
import pytest

from bvcnav import DeadlockOptions, Scenario, scenarios, simulate


def test_intersection_reaches_success_spec_min_distance():
    res = simulate(scenarios.intersection())
    m = res.metrics
    assert m["success"] and m["reached"] == 3
    assert m["min_distance"] >= 0.4 and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert res.positions.shape == (m["steps"] + 1, 3, 2)
    assert list(res.status) == ["reached"] * 3
    # two-phase: every robot passed within the center region
    d = np.linalg.norm(res.positions - res.scenario.center.position, axis=2)
    assert np.all(d.min(axis=0) <= res.scenario.center.radius)


def test_circle_100_succeeds_without_collision():
    res = simulate(scenarios.circle(n=100))
    m = res.metrics
    assert m["success"] and m["collisions"] == 0
    assert m["min_distance"] >= 2 * 0.2 - 1e-9
    assert m["path_length_ratio"] >= 1.0


def test_head_on_pair_is_resolved_by_right_hand_rule_and_stalls_without():
    sc = Scenario(name="head_on", starts=[[-3.0, 0.0], [3.0, 0.0]], goals=[[3.0, 0.0], [-3.0, 0.0]], max_steps=600)
    reactive = {"right_offset": False, "via_offset": False}  # the predictive flow rules avoid the stall altogether
    with_rule = simulate(sc, deadlock=DeadlockOptions(**reactive))
    assert with_rule.metrics["success"] and with_rule.metrics["min_distance"] >= 0.4 - 1e-9
    assert with_rule.metrics["robots_ever_stuck"] == 2
    default = simulate(sc)
    assert default.metrics["success"] and default.metrics["robots_ever_stuck"] == 0
    without = simulate(sc, deadlock=DeadlockOptions(right_hand=False, **reactive))
    assert not without.metrics["success"]
    assert set(without.status) == {"deadlock"}
    assert without.metrics["steps"] == 600  # ends at max_steps, never loops forever


def test_timeout_status_when_out_of_steps():
    res = simulate(scenarios.intersection(), max_steps=5)
    assert not res.metrics["success"] and set(res.status) == {"timeout"}
    assert res.metrics["steps"] == 5 and res.metrics["makespan_s"] is None


def test_record_cells_gives_one_cell_set_per_configuration():
    res = simulate(scenarios.intersection(), record_cells=True, max_steps=20)
    assert len(res.cells) == len(res.positions)
    for cells, pos in zip(res.cells, res.positions):
        assert np.all(cells.counts >= 3)
        assert cells.n_robots == len(pos)


def test_results_invariant_under_permutation_translation_rotation():
    base = scenarios.random(12, seed=3)
    ang = 0.7
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    perm = np.random.default_rng(0).permutation(12)
    move = lambda x: x @ rot.T + [100.0, -40.0]  # noqa: E731
    moved = base.replace(starts=move(base.starts)[perm], goals=move(base.goals)[perm], workspace=move(base.workspace))
    a, b = simulate(base, max_steps=150), simulate(moved, max_steps=150)
    assert a.metrics["steps"] == b.metrics["steps"]
    assert np.allclose(move(a.positions)[:, perm], b.positions, atol=1e-6)
    assert list(a.status[perm]) == list(b.status)


def test_unknown_controller_and_option_are_clear_errors():
    sc = scenarios.intersection()
    with pytest.raises(ValueError, match="unknown controller 'nope'.*geometric"):
        simulate(sc, controller="nope")
    with pytest.raises(ValueError, match="unknown option 'gain'"):
        simulate(sc, gain=2.0)
    with pytest.raises(ValueError, match="deadlock: unknown option"):
        simulate(sc, deadlock={"rigth_hand": True})
