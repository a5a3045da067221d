"""examples/train_policy.py in a tiny configuration: it trains, evaluates, and the shield rows never collide."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("gymnasium")

ROOT = Path(__file__).resolve().parents[1]


def test_training_example_smoke_runs_and_the_shield_never_collides(capsys):
    spec = importlib.util.spec_from_file_location("train_policy", ROOT / "examples" / "train_policy.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rows = mod.main(
        ["--seeds", "1", "--generations", "2", "--population", "2", "--episodes", "1", "--robots", "4",
         "--box", "3", "--episode-steps", "15", "--eval-episodes", "3"]
    )  # fmt: skip
    assert len(rows) == 6  # greedy + two trained policies, each with the shield on and off
    for row in rows:
        if row["shield"]:
            assert row["collided"] == 0.0
    assert "| policy | shield at test |" in capsys.readouterr().out
