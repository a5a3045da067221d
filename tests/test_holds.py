"""Which navigation rule holds a robot (``Simulator.holds``, ``SimulationResult.held_by``).

Progress: robots a rule parks on purpose are labelled with that rule while they
wait, are never flagged stuck for it, and still arrive; a run cut short says
which rule held each unfinished robot, in the result, ``metrics.json`` and the
CLI summary.
"""

import json

import numpy as np

from bvcnav import Simulator, simulate
from bvcnav.cli import main
from bvcnav.io import metrics_record
from bvcnav.navigation import HOLD_RULES

from .test_passages import _door


def test_robots_waiting_for_a_one_lane_door_are_labelled_and_never_flagged():
    sim = Simulator(_door(2))  # two each way through a door one robot wide
    waited = np.zeros(4, dtype=bool)
    while not sim.done and sim.step_count < 600:
        sim.step()
        holds, status = sim.holds, sim.status
        assert set(holds) <= {"", *HOLD_RULES}
        waiting = holds == "passage"
        assert not (status[waiting] == "stuck").any()  # waiting on purpose is not a deadlock
        assert (holds[status == "reached"] == "").all()
        waited |= waiting
    assert waited.any()  # somebody waited for the token
    assert sim.done and sim.result().metrics["success"]  # and everybody crossed


def test_a_run_cut_short_names_the_rule_holding_each_unfinished_robot():
    res = simulate(_door(2, max_steps=8))
    unfinished = res.status != "reached"
    assert unfinished.any()
    assert res.held_by is not None and res.held_by.shape == res.status.shape
    assert (res.held_by[unfinished] == "passage").any()
    counts = metrics_record(res)["held_counts"]
    assert counts.get("passage", 0) >= 1
    assert sum(counts.values()) <= int(unfinished.sum())
    assert (res.held_by[~unfinished] == "").all()


def test_cli_summary_and_metrics_agree_on_the_rules_holding_robots(tmp_path, capsys):
    out = tmp_path / "bn"
    rc = main(["run", "bottleneck", "--max-steps", "40", "--no-gif", "--out", str(out)])
    assert rc == 1  # nobody is through the door yet
    metrics = json.loads((out / "metrics.json").read_text())
    held = metrics["held_counts"]
    assert set(held) <= set(HOLD_RULES)
    assert sum(held.values()) <= metrics["status_counts"]["timeout"] + metrics["status_counts"]["deadlock"]
    summary = capsys.readouterr().out
    status_line = next(line for line in summary.splitlines() if line.strip().startswith("status"))
    for rule, n in held.items():
        assert f"{rule} {n}" in status_line
    assert ("held by" in status_line) == bool(held)
