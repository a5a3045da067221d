"""Results of runs with fleet changes (robots joining and leaving) save, load and render.

Their positions have one column per robot id, NaN while a robot is absent;
``load_result`` accepts exactly that (a robot absent throughout, or an
infinite coordinate, is still an error), and the pictures draw the cells of
the robots present at each step.
"""

from __future__ import annotations

import numpy as np
import pytest

import bvcnav
from bvcnav import Simulator
from bvcnav.cli import main
from bvcnav.io import load_result, save_result
from bvcnav.viz.scene import cells_at


def _fleet_run():
    sc = bvcnav.Scenario(
        name="three", starts=[[-2.0, 0.0], [2.0, 0.0], [0.0, 2.0]], goals=[[2.0, 0.0], [-2.0, 0.0], [0.0, -2.0]]
    )
    sim = Simulator(sc)
    for _ in range(3):
        sim.step()
    sim.add_robots([[3.0, 3.0]], [[-3.0, 3.0]])
    sim.step()
    sim.remove_robots([0])
    return sim.run(300)


def test_a_fleet_run_saves_loads_and_renders(tmp_path):
    res = _fleet_run()
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    save_result(res, tmp_path)
    back = load_result(tmp_path)
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(res.positions))
    assert list(back.status) == ["removed", "reached", "reached", "reached"]
    assert main(["render", str(tmp_path), "--no-gif", "--quiet"]) == 0
    assert (tmp_path / "final.png").stat().st_size > 0 and (tmp_path / "snapshots.png").stat().st_size > 0


@pytest.mark.parametrize("step", [0, 3, 4, -1])
def test_pictures_draw_the_cells_of_the_robots_present(step):
    res = _fleet_run()
    cells = cells_at(res, step if step >= 0 else len(res.positions) - 1)
    p = res.positions[step]
    present = ~np.isnan(p[:, 0])
    assert cells.n_robots == len(p)
    np.testing.assert_array_equal(cells.counts > 0, present)  # absent robots: empty cells
    for i in np.flatnonzero(present):  # each present robot's cell holds it
        c = cells.cell(i)
        edges = np.roll(c, -1, axis=0) - c
        rel = p[i] - c
        assert (edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0] >= -1e-9).all()


def test_load_result_still_rejects_a_robot_that_never_appears(tmp_path):
    res = _fleet_run()
    save_result(res, tmp_path)
    with np.load(tmp_path / "trajectory.npz", allow_pickle=False) as saved:
        data = dict(saved)
    data["positions"] = data["positions"].copy()
    data["positions"][:, 2] = np.nan
    np.savez(tmp_path / "broken.npz", **data)
    with pytest.raises(ValueError, match="positions"):
        load_result(tmp_path / "broken.npz")
