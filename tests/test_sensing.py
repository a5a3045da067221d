"""Sensing: bounded-noise cells are safe for every error in the bound; Gaussian cells keep the
per pair-step collision rate below delta (binomial test); range-limited cells equal full cells."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binom

import bvcnav
from bvcnav import scenarios
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.scenarios.loader import scenario_from_dict
from bvcnav.scenarios.model import ScenarioError
from bvcnav.sensing import Estimates, SensingModel
from bvcnav.uncertain_cells import (
    SensedCells,
    candidate_pairs,
    cells_from_estimates,
    equal_step_range,
    range_keeps_cells,
    safe_range,
)
from bvcnav.world import World

RS, STEP = 0.2, 0.2  # safety radius and max_speed * dt, m


def _min_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return float(d[np.triu_indices(len(p), 1)].min())


def _spread(raw: np.ndarray, gap: float) -> np.ndarray:
    """Points at least ``gap`` apart: raw points pushed onto a jittered grid of pitch ``gap``."""
    n = len(raw)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * gap
    return grid + raw * (0.45 * (gap - 2 * RS))


@st.composite
def bounded_cases(draw):
    n = draw(st.integers(2, 7))
    b = draw(st.sampled_from([0.01, 0.05, 0.1]))
    k = draw(st.integers(0, 2))
    gap = draw(st.floats(2 * RS + 1e-3, 2 * RS + 0.6))
    raw = np.array(draw(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=n, max_size=n)))
    p = _spread(raw, gap)

    # errors anywhere in the disc, the boundary included (where the proof is tight)
    def disc(m):
        r = np.array(draw(st.lists(st.sampled_from([0.0, 0.5, 1.0]), min_size=m, max_size=m))) * b
        a = np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=m, max_size=m)))
        return np.stack([r * np.cos(a), r * np.sin(a)], 1)

    moved = disc(n) / max(b, 1e-12) * STEP * k  # how far each neighbour moved during the delay
    targets = p + np.array(draw(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=n, max_size=n)))
    return p, b, k, disc, moved, targets


@settings(max_examples=150, deadline=None)
@given(bounded_cases())
def test_bounded_noise_cells_are_safe_for_any_error_in_the_bound(case):
    p, b, k, disc, moved, targets = case
    n = len(p)
    model = SensingModel(noise_bound=b, delay_steps=k)
    ptr, idx = candidate_pairs(p, safe_range(RS, STEP))
    own = p + disc(n)
    rows = np.repeat(np.arange(n), np.diff(ptr))
    seen = (p - moved)[idx] + disc(len(idx))  # a delayed view, off by at most b
    est = Estimates(own, ptr, idx, seen - own[rows])
    cells = cells_from_estimates(p, est, model, RS, STEP, {"bounds": open_plane_bounds(p, targets)})
    nxt, _ = geometric_step(cells, p, targets, STEP)
    assert np.all(np.linalg.norm(nxt - p, axis=1) <= STEP + 1e-12)
    assert _min_distance(nxt) >= 2 * RS - 1e-9


def test_sensing_model_errors_name_the_field():
    with pytest.raises(ValueError, match="sensing.noise_std: expected a finite number >= 0"):
        SensingModel(noise_std=-1.0)
    with pytest.raises(ValueError, match="sensing.noise_bound: give either"):
        SensingModel(noise_std=0.1, noise_bound=0.1)
    with pytest.raises(ValueError, match=r"sensing.collision_probability: expected a number in \(0, 0.5\)"):
        SensingModel(noise_std=0.1, collision_probability=0.0)
    with pytest.raises(ValueError, match="sensing.delay_steps: expected an integer >= 0"):
        SensingModel(delay_steps=1.5)


def _toml_dict(sensing: dict) -> dict:
    return {
        "name": "pair",
        "robots": [{"start": [0, 0], "goal": [2, 0]}, {"start": [2, 0.1], "goal": [0, 0]}],
        "sensing": sensing,
    }


def test_sensing_table_loads_and_unknown_keys_raise():
    sc = scenario_from_dict(_toml_dict({"noise_std": 0.02, "range": 5.0, "delay_steps": 1, "seed": 3}))
    assert sc.sensing == SensingModel(noise_std=0.02, range=5.0, delay_steps=1, seed=3)
    with pytest.raises(ScenarioError, match="sensing.sigma: unknown key"):
        scenario_from_dict(_toml_dict({"sigma": 0.1}))
    with pytest.raises(ScenarioError, match="sensing.range: expected"):
        scenario_from_dict(_toml_dict({"range": -1.0}))


def _collisions_in_range(model: SensingModel, seeds, steps=150):
    """(collisions, pair-steps) among pairs within sensing range, over seeded crowds crossing a circle."""
    hits = pairs = 0
    for seed in seeds:
        sc = scenarios.circle(n=24, seed=seed)
        r = bvcnav.simulate(sc, sensing=SensingModel(**{**model.__dict__, "seed": seed}), max_steps=steps)
        hits += r.metrics["collision_pair_steps"]
        pairs += r.metrics["pair_steps"]
    return hits, pairs


def test_gaussian_cells_keep_the_pair_step_collision_rate_below_delta():
    """Binomial test: if the true rate were delta, more than the 1 - 1e-6 quantile of
    Binomial(pair-steps, delta) collisions has probability < 1e-6 (false alarm), so a pass
    states rate <= delta at confidence 1 - 1e-6. Plain BVC on the same noise collides."""
    delta = 1e-2
    model = SensingModel(noise_std=0.05, collision_probability=delta, range=2.0)
    assert model.range >= equal_step_range(model, RS, STEP)
    hits, pairs = _collisions_in_range(model, range(4))
    assert pairs > 20 / delta  # enough pair-steps that a rate of delta would show ~20 collisions
    assert hits <= binom.ppf(1 - 1e-6, pairs, delta)
    plain = SensingModel(noise_std=0.05, range=2.0, compensate=False)
    plain_hits, plain_pairs = _collisions_in_range(plain, range(2))
    assert plain_hits / plain_pairs > delta  # the test has power: without the buffer robots collide


def test_range_limited_cells_equal_full_cells_when_range_covers_every_cell():
    sc = scenarios.random(40, seed=4)
    p = np.array(sc.starts)
    world = World(sc)
    full = world.cells(p, sc.goals)
    far = np.max([np.linalg.norm(full.cell(i) - p[i], axis=1).max() for i in range(len(p))])
    rng = 2 * (far + RS) + 1e-6
    sensed = SensedCells(SensingModel(range=rng), sc).cells(sc, p, world.base(p, sc.goals))
    assert range_keeps_cells(full, p, rng, RS).all()
    for i in range(len(p)):
        assert np.allclose(np.sort(sensed.cell(i), axis=0), np.sort(full.cell(i), axis=0), atol=1e-9)


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(K,) bool: points inside a CCW convex polygon."""
    e = np.roll(poly, -1, axis=0) - poly
    rel = pts[:, None] - poly[None]
    return (e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0] >= 0).all(axis=1)


def test_one_step_reachable_cell_equals_full_range_cell_above_equal_step_range():
    """Every point a robot can reach in one step is in its range-limited cell iff it is in its full cell."""
    sc = scenarios.random(60, seed=5)
    p = np.array(sc.starts)
    world = World(sc)
    rng = equal_step_range(SensingModel(), RS, STEP)
    assert rng == pytest.approx(safe_range(RS, STEP))
    full = world.cells(p, sc.goals)
    sensed = SensedCells(SensingModel(range=rng), sc).cells(sc, p, world.base(p, sc.goals))
    gen = np.random.default_rng(0)
    for i in range(len(p)):
        a, r = gen.uniform(0, 2 * np.pi, 300), STEP * np.sqrt(gen.random(300))
        pts = p[i] + np.stack([r * np.cos(a), r * np.sin(a)], 1)
        np.testing.assert_array_equal(_inside(sensed.cell(i), pts), _inside(full.cell(i), pts))


def test_simulator_warns_when_range_is_too_short_and_records_true_positions():
    sc = scenarios.circle(n=12)
    with pytest.warns(UserWarning, match="may not see each other"):
        bvcnav.Simulator(sc, sensing=SensingModel(range=0.5))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim = bvcnav.Simulator(sc, sensing=SensingModel(noise_bound=0.03, delay_steps=1, seed=1))
    result = sim.run(max_steps=600)
    assert result.metrics["collisions"] == 0 and result.metrics["min_distance"] >= 2 * RS - 1e-9
    assert result.metrics["success"]
    assert result.metrics["collision_rate"] == 0.0 and result.metrics["pair_steps"] > 0
    np.testing.assert_array_equal(result.positions[0], sc.starts)  # true positions, not estimates
