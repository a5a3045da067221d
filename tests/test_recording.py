"""Recording policy: every K-th configuration, streamed to disk, with metrics over every step."""

from __future__ import annotations

import numpy as np
import pytest

import bvcnav
from bvcnav import Simulator, scenarios, simulate
from bvcnav.cli import main
from bvcnav.io import load_result, save_result
from bvcnav.metrics import path_lengths
from bvcnav.sensing import SensingModel
from bvcnav.smoothness import smoothness

#: Metrics that are rounding-exact sums over steps in a different order (math.fsum vs numpy's pairwise sum).
_SUMMED = ("mean_sq_accel", "mean_sq_jerk")
_TIMED = ("mean_step_ms",)


def _assert_same_metrics(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key in _TIMED:
            continue
        if key in _SUMMED:
            assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-300), key
        else:
            assert a[key] == b[key], key


def _kept(k: int, steps: int) -> list[int]:
    return sorted({*range(0, steps + 1, k), steps})


@pytest.fixture(scope="module")
def circle_runs():
    sc = scenarios.circle(n=16)
    return sc, simulate(sc), simulate(sc, record_every=7)


def test_record_every_keeps_multiples_of_k_the_first_and_the_last(circle_runs):
    sc, full, thin = circle_runs
    t = full.steps
    assert full.metrics["success"] and t % 7 != 0  # the last step is not a multiple: kept anyway
    assert thin.steps == t and thin.recorded_steps.tolist() == _kept(7, t)
    np.testing.assert_array_equal(thin.positions, full.positions[thin.recorded_steps])
    np.testing.assert_array_equal(thin.targets, full.targets[thin.recorded_steps[:-1]])
    np.testing.assert_array_equal(thin.times, thin.recorded_steps * sc.dt)
    assert len(thin.flagged_counts) == len(thin.step_times) == t  # per-step scalars: every step
    assert full.recorded_steps is None and full.positions.shape[0] == t + 1


def test_metrics_of_a_thinned_run_equal_those_of_the_full_run(circle_runs):
    _, full, thin = circle_runs
    assert thin.metrics["collisions"] == 0 and thin.metrics["min_distance"] >= 0.4 - 1e-9
    _assert_same_metrics(thin.metrics, full.metrics)
    # the thinned rows alone would understate the path length: it was measured at every step
    assert path_lengths(thin.positions).sum() < thin.metrics["path_length_total"]


def test_full_recording_metrics_are_the_functions_of_the_whole_trajectory(circle_runs):
    _, full, _ = circle_runs
    m = full.metrics
    assert m["path_length_total"] == float(path_lengths(full.positions).sum())
    s = smoothness(full.positions, full.scenario.dt)
    assert (m["mean_sq_accel"], m["mean_sq_jerk"]) == (s["mean_sq_accel"], s["mean_sq_jerk"])
    assert m["steps"] == len(full.positions) - 1 and m["collisions"] == 0


@pytest.mark.parametrize("k", [2, 5, 1000])
def test_metrics_equal_across_k_in_regions_worlds_and_with_headings(k):
    for sc in (scenarios.cross(n=8), scenarios.intersection().replace(kinematics="diff_drive")):
        full, thin = simulate(sc, max_steps=400), simulate(sc, max_steps=400, record_every=k)
        assert thin.metrics["collisions"] == 0 and thin.metrics["workspace_violations"] == 0
        _assert_same_metrics(thin.metrics, full.metrics)
        rows = thin.recorded_steps if thin.recorded_steps is not None else np.arange(full.steps + 1)
        assert rows.tolist() == _kept(k, full.steps)
        for name in ("regions", "headings"):
            a, b = getattr(full, name), getattr(thin, name)
            if a is not None:
                np.testing.assert_array_equal(b, a[rows])


def test_sensed_run_collision_rates_are_counted_at_every_step():
    sc = scenarios.random(12, seed=3).replace(sensing=SensingModel(noise_std=0.01, seed=1))
    full, thin = simulate(sc, max_steps=60), simulate(sc, max_steps=60, record_every=9)
    assert full.metrics["pair_steps"] > 0
    _assert_same_metrics(thin.metrics, full.metrics)


def _changing_fleet(**record) -> bvcnav.SimulationResult:
    """Three robots, one joins at step 3, one leaves at step 4; steps from measured positions too."""
    sc = bvcnav.Scenario(
        name="three", starts=[[-2.0, 0.0], [2.0, 0.0], [0.0, 2.0]], goals=[[2.0, 0.0], [-2.0, 0.0], [0.0, -2.0]]
    )
    sim = Simulator(sc, **record)
    for _ in range(3):
        sim.step()
    far = np.array([[30.0, 30.0]])
    sim.add_robots(far, far + [2.0, 0.0])
    sim.step()
    sim.remove_robots([0])
    sim.step(sim.positions + 0.01)  # measured positions replace the simulated ones
    return sim.run(300)


def test_streamed_result_equals_the_in_memory_result(tmp_path, circle_runs):
    sc, _, thin = circle_runs
    streamed = simulate(sc, record_every=7, record_to=tmp_path / "rec")
    assert isinstance(streamed.positions, np.memmap) and not streamed.positions.flags.writeable
    assert (tmp_path / "rec" / "positions.f64").stat().st_size == streamed.positions.nbytes
    for name in ("positions", "targets", "recorded_steps", "flagged_counts", "status"):
        np.testing.assert_array_equal(getattr(streamed, name), getattr(thin, name))
    _assert_same_metrics(streamed.metrics, thin.metrics)


@pytest.mark.parametrize("k", [1, 3])
def test_streamed_changing_fleet_equals_memory_and_k1(tmp_path, k):
    full = _changing_fleet()
    mem, disk = _changing_fleet(record_every=k), _changing_fleet(record_every=k, record_to=tmp_path)
    assert full.metrics["collisions"] == 0 and full.positions.shape[1] == 4
    rows = np.arange(full.steps + 1) if mem.recorded_steps is None else mem.recorded_steps
    for res in (mem, disk):
        np.testing.assert_array_equal(res.positions, full.positions[rows])  # NaN where absent, same places
        np.testing.assert_array_equal(res.targets, full.targets[rows[:-1]])
        _assert_same_metrics(res.metrics, full.metrics)


def test_streaming_keeps_no_configuration_in_memory(tmp_path):
    sc = scenarios.random(30, seed=2)
    mem = Simulator(sc, record_every=4)
    disk = Simulator(sc, record_every=4, record_to=tmp_path)
    for _ in range(40):
        mem.step()
        disk.step()
    assert disk.recorded_rows == 0
    assert mem.recorded_rows == 3 * 10  # positions, ids, targets of steps 0, 4, ..., 36 (the tail is 40)
    _assert_same_metrics(disk.result().metrics, mem.result().metrics)


def test_a_result_taken_mid_run_keeps_its_step_and_stays_valid():
    sc = scenarios.circle(n=10)
    sim = Simulator(sc, record_every=10)
    for _ in range(5):
        sim.step()
    early = sim.result()
    assert early.recorded_steps.tolist() == [0, 5] and early.steps == 5
    before = early.positions.copy()
    sim.step(sim.positions + 0.001)  # measured positions at step 5 replace the kept row
    res = sim.run(500)
    np.testing.assert_array_equal(early.positions, before)  # the earlier result is unchanged
    assert res.recorded_steps[:3].tolist() == [0, 5, 10] and res.metrics["collisions"] == 0
    np.testing.assert_allclose(res.positions[1], before[1] + 0.001)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "4", None])
def test_bad_record_every_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match="^record_every: expected an integer >= 1"):
        Simulator(scenarios.intersection(), record_every=bad)


def test_record_to_a_file_is_refused(tmp_path):
    f = tmp_path / "x"
    f.write_text("")
    with pytest.raises(ValueError, match="^record_to: .* is not a directory"):
        simulate(scenarios.intersection(), record_to=f)


def test_cli_record_every_writes_the_kept_steps(tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "o"
    assert main(["run", "circle", "--n", "12", "--record-every", "25", "--out", str(out), "--no-gif", "--quiet"]) == 0
    with np.load(out / "trajectory.npz") as saved:
        steps, pos, targets = saved["steps"], saved["positions"], saved["targets"]
        flagged = saved["flagged_counts"]
    t = int(steps[-1])
    assert steps.tolist() == _kept(25, t) and pos.shape == (len(steps), 12, 2)
    assert targets.shape == (len(steps) - 1, 12, 2) and flagged.shape == (t,)
    csv = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert sorted(set(csv[:, 0].astype(int))) == steps.tolist()
    np.testing.assert_allclose(csv[:, 3:5].reshape(len(steps), 12, 2), pos, rtol=1e-9, atol=1e-9)
    res = load_result(out)
    assert res.steps == t and res.recorded_steps.tolist() == steps.tolist()
    full = simulate(scenarios.circle(n=12))
    assert res.metrics["path_length_total"] == full.metrics["path_length_total"] and res.metrics["collisions"] == 0
    assert full.steps == t


@pytest.mark.parametrize("value", ["0", "-1", "x", "1.5"])
def test_cli_refuses_a_bad_record_every_with_one_line_and_writes_nothing(tmp_path, capsys, value):
    out = tmp_path / "o"
    assert main(["run", "intersection", "--record-every", value, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bvcnav: error:") and "--record-every" in err[0]
    assert not out.exists()


def test_saved_thinned_result_round_trips(tmp_path, circle_runs):
    _, _, thin = circle_runs
    save_result(thin, tmp_path)
    back = load_result(tmp_path)
    np.testing.assert_array_equal(back.positions, thin.positions)
    np.testing.assert_array_equal(back.recorded_steps, thin.recorded_steps)
    np.testing.assert_array_equal(back.targets, thin.targets)
    assert back.steps == thin.steps and back.metrics["collisions"] == 0
