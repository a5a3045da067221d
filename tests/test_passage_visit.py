"""PassageRule.update visits only the passages something can happen at: the same decisions as a pass
over every passage (the rule's state and the robots' positions, step by step)."""

import numpy as np
import pytest

from bvcnav import Scenario, Simulator
from bvcnav.navigation import passages as passages_module
from bvcnav.navigation.passages import PassageRule, _crosses


def _every_passage(self, x, start, wp, live):
    """The reference: every passage, and every robot's route tested against each gate."""
    uses = [(_crosses(start, wp, p.a, p.b) & live).any(axis=1) for p in self.passages]
    return np.arange(len(self.passages)), np.array(uses, dtype=bool).reshape(len(self.passages), len(x))


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _door(k: int) -> Scenario:
    """Two rooms joined by a door 3 r_s wide in a wall; k robots each way."""
    rs = 0.2
    walls = [_rect(-0.1, -2.5, 0.1, -1.5 * rs), _rect(-0.1, 1.5 * rs, 0.1, 2.5)]
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    return Scenario(
        name=f"door_{k}",
        starts=np.concatenate([west, east]),
        goals=np.concatenate([east, west]),
        safety_radius=rs,
        workspace=_rect(-4.5, -2.5, 4.5, 2.5),
        obstacles=walls,
        max_steps=120,
    )


def _shelves() -> Scenario:
    """Four shelves and five one-lane aisles; robots cross the rows both ways (many passages, most idle)."""
    shelves = [_rect(1.5, 1.0 + 2 * r, 10.5, 1.8 + 2 * r) for r in range(4)]
    starts = [[2.0, 0.5], [4.0, 0.5], [6.0, 0.5], [3.0, 8.6], [5.0, 8.6], [9.0, 8.6], [11.5, 2.0]]
    starts += [[0.6, 2.4], [11.4, 2.6]]  # the same aisle both ways
    goals = [[4.2, 6.4], [11.4, 8.6], [8.4, 4.4], [6.6, 2.4], [1.0, 0.5], [3.0, 4.4], [0.5, 6.0]]
    goals += [[11.4, 2.4], [0.6, 2.6]]
    return Scenario(
        name="shelves",
        starts=np.asarray(starts, dtype=float),
        goals=np.asarray(goals, dtype=float),
        workspace=_rect(0, 0, 12, 9.3),
        obstacles=shelves,
        erode=True,
        max_steps=120,
    )


def _trace(sc: Scenario, reference: bool, monkeypatch) -> list:
    with monkeypatch.context() as m:
        if reference:
            m.setattr(passages_module.PassageRule, "_active", _every_passage)
        sim = Simulator(sc, "geometric")
        rule = sim._nav.passages
        assert isinstance(rule, PassageRule)
        out = []
        for _ in range(sc.max_steps):
            sim.step()
            state = (rule.admitted, rule.waiting, rule.token, rule.turn, rule.slot, rule.staged, rule._deck_clear)
            out.append((np.array(sim.positions), *(np.array(a) for a in state)))
            if sim.done:
                break
        return out


@pytest.mark.parametrize("make", [lambda: _door(4), _shelves], ids=["door", "shelves"])
def test_visiting_the_busy_passages_only_changes_no_decision(make, monkeypatch):
    sc = make()
    fast, ref = _trace(sc, False, monkeypatch), _trace(sc, True, monkeypatch)
    assert len(fast) == len(ref)
    for a, b in zip(fast, ref):
        for u, v in zip(a, b):
            np.testing.assert_array_equal(u, v)
    # and the rule did something: robots were admitted and waited, and they made progress
    assert any((step[1] >= 0).any() for step in ref) and any((step[2] >= 0).any() for step in ref)
    x0, x1 = np.asarray(sc.starts), ref[-1][0]
    assert np.hypot(*(x1 - np.asarray(sc.goals)).T).mean() < 0.5 * np.hypot(*(x0 - np.asarray(sc.goals)).T).mean()
