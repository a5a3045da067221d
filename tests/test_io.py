"""Results to and from files: npz round trip, CSV layout, metrics.json, atomic writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bvcnav import Scenario, scenarios, simulate
from bvcnav.io import atomic_path, load_result, metrics_record, save_result


@pytest.fixture(scope="module")
def results():
    return {
        "intersection": simulate(scenarios.intersection()),  # workspace + center region
        "circle": simulate(scenarios.circle(n=6, radius=3.0, seed=2), max_steps=30),  # open plane, center
        "random": simulate(scenarios.random(n=4, seed=3)),  # workspace, no center
    }


@pytest.mark.parametrize("name", ["intersection", "circle", "random"])
def test_save_load_round_trip_rebuilds_the_result(results, tmp_path, name):
    result = results[name]
    paths = save_result(result, tmp_path / name)
    assert sorted(p.name for p in (tmp_path / name).iterdir()) == ["metrics.json", "trajectory.csv", "trajectory.npz"]
    loaded = load_result(paths["npz"].parent)
    sa, sb = result.scenario, loaded.scenario
    for field in ("name", "dt", "safety_radius", "max_speed", "goal_tolerance", "max_steps"):
        assert getattr(sb, field) == getattr(sa, field), field
    np.testing.assert_array_equal(sb.starts, sa.starts)
    np.testing.assert_array_equal(sb.goals, sa.goals)
    if sa.workspace is None:
        assert sb.workspace is None
    else:
        np.testing.assert_array_equal(sb.workspace, sa.workspace)
    if sa.center is None:
        assert sb.center is None
    else:
        np.testing.assert_array_equal(sb.center.position, sa.center.position)
        assert sb.center.radius == sa.center.radius
    np.testing.assert_array_equal(loaded.positions, result.positions)
    np.testing.assert_array_equal(loaded.targets, result.targets)
    np.testing.assert_array_equal(loaded.flagged_counts, result.flagged_counts)
    assert list(loaded.status) == list(result.status)
    assert loaded.controller == result.controller
    assert loaded.metrics == result.metrics
    assert loaded.cells is None
    assert loaded.options["deadlock"] == result.options["deadlock"]


def test_timed_out_result_round_trips_its_status(tmp_path):
    result = simulate(scenarios.intersection(), max_steps=3)
    save_result(result, tmp_path)
    loaded = load_result(tmp_path / "trajectory.npz")
    assert loaded.positions.shape == (4, 3, 2)
    assert list(loaded.status) == ["timeout"] * 3
    assert loaded.metrics["success"] is False


def test_csv_is_one_row_per_step_per_robot(results, tmp_path):
    result = results["circle"]
    save_result(result, tmp_path)
    steps, n = result.positions.shape[:2]
    text = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert text[0] == "step,t,robot,x,y"
    table = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    assert table.shape == (steps * n, 5)
    np.testing.assert_array_equal(table[:, 0], np.repeat(np.arange(steps), n))
    np.testing.assert_array_equal(table[:, 2], np.tile(np.arange(n), steps))
    np.testing.assert_allclose(table[:, 1], table[:, 0] * result.scenario.dt, atol=1e-12)
    np.testing.assert_allclose(table[:, 3:], result.positions.reshape(-1, 2), rtol=1e-9, atol=1e-9)


def test_metrics_json_holds_every_metric_plus_provenance(results, tmp_path):
    result = results["random"]
    save_result(result, tmp_path)
    record = json.loads((tmp_path / "metrics.json").read_text())
    assert set(result.metrics) <= set(record)
    assert {"scenario", "controller", "status_counts", "bvcnav_version", "controller_options"} <= set(record)
    assert sum(record["status_counts"].values()) == result.scenario.n_robots
    assert record["status_counts"]["reached"] == result.metrics["reached"]


def test_non_finite_metrics_become_null():
    """One robot has no pair: min_distance is inf, stored as JSON null (strict JSON has no inf)."""
    result = simulate(Scenario(name="one", starts=[[0.0, 0.0]], goals=[[1.0, 0.0]]))
    assert result.metrics["min_distance"] == np.inf
    record = metrics_record(result)
    assert record["min_distance"] is None
    json.dumps(record, allow_nan=False)


def test_atomic_path_leaves_the_target_untouched_on_error(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half written")
            raise RuntimeError("crash")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".json" and tmp.parent == tmp_path  # same directory: os.replace is atomic
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_save_result_removes_a_stale_metrics_json_first(results, tmp_path, monkeypatch):
    (tmp_path / "metrics.json").write_text('{"stale": true}')
    import bvcnav.io as io

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(io, "save_trajectory_csv", broken)
    with pytest.raises(OSError):
        save_result(results["random"], tmp_path)
    assert not (tmp_path / "metrics.json").exists()


def test_load_result_rejects_missing_and_foreign_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_result(tmp_path)
    np.savez(tmp_path / "trajectory.npz", positions=np.zeros((2, 1, 2)))
    with pytest.raises(ValueError, match="missing key 'format_version'"):
        load_result(tmp_path)


def test_regions_and_obstacles_round_trip(tmp_path):
    """A saved run of a non-convex workspace re-renders with its regions and obstacles."""
    from bvcnav import scenarios, simulate
    from bvcnav.io import load_result, save_result

    for sc in (scenarios.BUILTINS["cross"](), scenarios.BUILTINS["obstacles"](n=6, seed=1)):
        res = simulate(sc, max_steps=3)
        save_result(res, tmp_path / sc.name)
        back = load_result(tmp_path / sc.name).scenario
        assert back.erode == sc.erode
        for key in ("regions", "obstacles"):
            ours, theirs = getattr(sc, key), getattr(back, key)
            assert (ours is None) == (theirs is None)
            if ours is not None:
                assert len(ours) == len(theirs)
                assert all(np.allclose(a, b) for a, b in zip(ours, theirs))
