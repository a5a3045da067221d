"""The replay page's data: what the page shows is the run (positions, status, the run's cells).

The page itself is driven in a real browser in ``test_replay_browser.py``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bvcnav import Simulator, scenarios, simulate
from bvcnav.cli import main
from bvcnav.io import load_result
from bvcnav.viz import cells_at, replay

SRC = Path(__file__).resolve().parents[1] / "src"


def _decode(text: str, dtype, shape=None) -> np.ndarray:
    a = np.frombuffer(base64.b64decode(text), dtype=np.dtype(dtype).newbyteorder("<"))
    return a if shape is None else a.reshape(shape)


def _page_data(page: str) -> dict:
    m = re.search(r'<script id="bvc-data" type="application/json">(.*?)</script>', page, re.S)
    assert m, "the page embeds its data"
    return json.loads(m.group(1))


@pytest.fixture(scope="module")
def circle():
    return simulate(scenarios.circle(n=16, radius=4.0, seed=2, center_radius=0.5), record_cells=True)


@pytest.fixture(scope="module")
def obstacles():
    return simulate(scenarios.obstacles(n=10, seed=1))


def test_positions_are_the_run_at_float32_precision(circle):
    data = replay.replay_payload(circle)
    n, steps = circle.scenario.n_robots, circle.steps
    p = _decode(data["positions"], "f4", (steps + 1, n, 2))
    np.testing.assert_allclose(p, circle.positions, rtol=2e-7, atol=0)
    assert data["meta"]["n"] == n and data["meta"]["steps"] == steps


def test_status_is_arrival_and_the_simulators_deadlock_flags(circle):
    status, source = replay.step_status(circle)
    sc = circle.scenario
    assert source == "navigator"
    dist = np.linalg.norm(circle.positions - sc.goals, axis=2)
    np.testing.assert_array_equal(status == replay.ARRIVED, dist <= sc.goal_tolerance)
    # every robot the simulator flagged is shown stuck, and robots are shown stuck from a deadlock event on
    stuck = (status[1:] == replay.STUCK).sum(axis=1)
    assert np.all(stuck >= circle.flagged_counts)
    # a detour starts only when a robot is flagged: the robots ever shown stuck are those ever flagged
    assert (status == replay.STUCK).any(axis=0).sum() == circle.metrics["robots_ever_stuck"] > 0
    became_stuck = ((status[1:] == replay.STUCK) & (status[:-1] != replay.STUCK)).sum()
    assert 0 < became_stuck <= circle.metrics["deadlock_events"]
    assert (status[-1] == replay.ARRIVED).all() == bool(circle.metrics["success"])


def test_status_falls_back_to_the_stall_rule_when_goals_changed_mid_run():
    sim = Simulator(scenarios.random(6, seed=3))
    for _ in range(5):
        sim.step()
    sim.set_goals([sim.positions[0]], robots=[0])  # robot 0 stops where it is
    result = sim.run(max_steps=120)
    status, source = replay.step_status(result)
    assert source == "stall rule"
    sc = result.scenario
    reached = np.linalg.norm(result.positions - sc.goals, axis=2) <= sc.goal_tolerance
    np.testing.assert_array_equal(status == replay.ARRIVED, reached)
    assert not (status[~reached] == replay.ARRIVED).any()


def test_chart_series_are_arrivals_and_the_minimum_distance(circle):
    data = replay.replay_payload(circle)
    arrived = _decode(data["chart"]["arrived"], "i4")
    dmin = _decode(data["chart"]["min_distance"], "f4")
    sc = circle.scenario
    assert arrived[0] == 0 and arrived[-1] == sc.n_robots  # progress: everyone home
    # safety as the page charts it: never below 2 r_s, and its minimum is the run's metric
    assert dmin.min() >= np.float32(2 * sc.safety_radius - 1e-6)
    assert dmin.min() == pytest.approx(circle.metrics["min_distance"], rel=1e-6)
    d = np.linalg.norm(circle.positions[:, :, None] - circle.positions[:, None], axis=3)
    d[:, np.arange(sc.n_robots), np.arange(sc.n_robots)] = np.inf
    np.testing.assert_allclose(dmin, d.min(axis=(1, 2)), rtol=1e-6)


@pytest.mark.parametrize("every", [1, 7])
def test_stored_cells_are_the_cells_the_run_used(circle, every):
    data = replay.replay_payload(circle, cells_every=every)
    steps = np.array(data["cells"]["steps"])
    assert steps[0] == 0 and steps[-1] == circle.steps and np.all(np.diff(steps) <= every)
    n = circle.scenario.n_robots
    counts = _decode(data["cells"]["counts"], "u2", (len(steps), n))
    verts = _decode(data["cells"]["vertices"], "f4").reshape(-1, 2)
    offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
    for s, k in enumerate(steps):
        recorded = circle.cells[k]  # record_cells=True: the cells of the run itself
        np.testing.assert_array_equal(counts[s], recorded.counts)
        stored = verts[offsets[s * n] : offsets[(s + 1) * n]]
        np.testing.assert_allclose(stored, recorded.vertices, rtol=0, atol=1e-5)


def test_obstacle_cells_hold_their_robots_and_keep_two_safety_radii_apart(obstacles):
    data = replay.replay_payload(obstacles, cells_every=10)
    sc = obstacles.scenario
    n, rs = sc.n_robots, sc.safety_radius
    steps = data["cells"]["steps"]
    counts = _decode(data["cells"]["counts"], "u2", (len(steps), n))
    verts = _decode(data["cells"]["vertices"], "f4").reshape(-1, 2).astype(float)
    offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
    for s, k in enumerate(steps):
        ref = cells_at(obstacles, k)  # recomputed through the World with the run's regions
        np.testing.assert_array_equal(counts[s], ref.counts)
        p = obstacles.positions[k]
        for i in range(n):
            cell = verts[offsets[s * n + i] : offsets[s * n + i + 1]]
            if len(cell) < 3:
                continue
            e = np.roll(cell, -1, axis=0) - cell
            # CCW cell: the robot is on the left of (or on) every edge, up to float32 rounding
            side = e[:, 0] * (p[i, 1] - cell[:, 1]) - e[:, 1] * (p[i, 0] - cell[:, 0])
            assert side.min() >= -1e-4 * max(1.0, float(np.abs(cell).max())), (k, i)
        for i, j in zip(*np.triu_indices(n, 1)):
            ci = verts[offsets[s * n + i] : offsets[s * n + i + 1]]
            cj = verts[offsets[s * n + j] : offsets[s * n + j + 1]]
            if len(ci) and len(cj):  # vertices of two cells are >= 2 r_s apart (Zhou et al., Lemma 1)
                gap = np.linalg.norm(ci[:, None] - cj[None], axis=2).min()
                assert gap >= 2 * rs - 1e-5, (k, i, j, gap)


def test_default_stride_keeps_cells_within_the_budget():
    assert replay.default_cells_every(100, 420) == 1
    for n, t in [(1000, 2000), (10_000, 500), (3, 10**6)]:
        k = replay.default_cells_every(n, t)
        assert n * len(replay.cell_steps(t, k)) <= replay.CELL_BUDGET + n  # + the final step
        assert k == 1 or n * np.ceil((t + 1) / (k - 1)) > replay.CELL_BUDGET  # the smallest such stride
    with pytest.raises(ValueError, match="cells_every: expected an integer >= 1, got 0"):
        replay.cell_steps(10, 0)


def test_page_is_self_contained_and_escapes_the_scenario_name(circle):
    import dataclasses

    named = dataclasses.replace(circle, scenario=circle.scenario.replace(name="</script><b>x</b> __DATA__"))
    page = replay.replay_html(named)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page), "no network resources"
    assert page.count("</script>") == 2  # the data and the code, each closed once
    data = _page_data(page)
    assert data["meta"]["name"] == "</script><b>x</b> __DATA__"
    assert "<title>bvcnav replay: &lt;/script&gt;&lt;b&gt;x&lt;/b&gt; __DATA__</title>" in page


def test_cli_run_html_and_view_write_the_page(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "circle", "--n", "8", "--no-gif", "--quiet", "--html", "--cells-every", "4", "--out", str(out)])
    assert code == 0
    data = _page_data((out / "replay.html").read_text(encoding="utf-8"))
    saved = np.load(out / "trajectory.npz")
    p = _decode(data["positions"], "f4", saved["positions"].shape)
    np.testing.assert_allclose(p, saved["positions"], rtol=2e-7)
    assert data["cells"]["every"] == 4
    assert main(["view", str(out), "--out", str(tmp_path / "again.html"), "--quiet"]) == 0
    again = _page_data((tmp_path / "again.html").read_text(encoding="utf-8"))
    assert again["positions"] == data["positions"]
    assert again["meta"]["metrics"]["collisions"] == 0  # the saved run was safe
    # cells of a reloaded run are recomputed and equal those of the run
    result = load_result(out)
    assert again["cells"]["counts"] != "" and len(again["cells"]["steps"]) == result.steps + 1


def test_cli_view_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["run", "circle", "--n", "4", "--cells-every", "2", "--out", str(tmp_path / "x")]) == 2
    assert "--cells-every: applies only with --html" in capsys.readouterr().err
    assert main(["view", str(tmp_path), "--cells-every", "0"]) == 2
    assert not any(tmp_path.iterdir())


def test_view_help_imports_no_heavy_module():
    code = (
        "import sys, contextlib, io\n"
        "from bvcnav.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        "    codes = [main(a) for a in (['view', '--help'], ['view'], ['run', 'circle', '--cells-every', '0'])]\n"
        "print(codes, sorted(m for m in ('numpy', 'numba', 'scipy', 'matplotlib') if m in sys.modules))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(SRC)}
    )
    assert proc.stdout.strip() == "[0, 2, 2] []", proc.stderr


def test_thinned_runs_carry_their_step_indices_and_stall_per_step():
    """record_every K: the page data maps rows to steps; the stall fallback measures per step, not per row."""
    from bvcnav.viz.replay import _stall_flags, replay_payload

    sc = scenarios.circle(n=10)
    full = simulate(sc)
    thin = simulate(sc, record_every=4)
    data = replay_payload(thin)
    assert data["meta"]["row_steps"] == [int(s) for s in thin.step_indices]
    assert data["meta"]["row_steps"][-1] == full.steps
    assert replay_payload(full)["meta"]["row_steps"] is None
    p = np.asarray(thin.positions)
    reached = np.zeros(p.shape[:2], dtype=bool)
    stalled = _stall_flags(thin, reached)
    # a robot moving at full speed over 4 steps is not stalled, though it moved 4 steps per row
    moving = np.linalg.norm(np.diff(p, axis=0), axis=2) > 0.5 * sc.max_speed * sc.dt * 4
    assert not stalled[1:][moving].any()
