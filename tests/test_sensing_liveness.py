"""Sensing, second part: the per-pair constraint is safe (hypothesis), per-robot covariances keep the
per pair-step collision rate below delta (binomial test), robots arrive under noise, and controllers
without cells (ORCA) decide from the sensed positions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binom

import bvcnav
from bvcnav import scenarios
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.base import Controller, StepInput, StepOutput
from bvcnav.controllers.geometric import geometric_step
from bvcnav.sensing import Estimates, SensingModel
from bvcnav.uncertain_cells import candidate_pairs, cells_from_estimates, pair_constraints, safe_range

RS, STEP = 0.2, 0.2  # safety radius and max_speed * dt, m


def _min_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return float(d[np.triu_indices(len(p), 1)].min())


@st.composite
def tight_crowds(draw):
    """Robots 2 r_s to 2 r_s + 0.3 m apart (dense: most buffers exceed the gap), any errors in the bound."""
    n = draw(st.integers(3, 8))
    b = draw(st.sampled_from([0.01, 0.03, 0.05]))
    k = draw(st.integers(0, 2))
    gen = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    p = [np.zeros(2)]
    for _ in range(20 * n):  # each new robot 2 r_s .. 2 r_s + 0.3 m from a random earlier one, >= 2 r_s from all
        if len(p) == n:
            break
        a, gap = gen.uniform(0, 2 * np.pi), gen.uniform(2 * RS, 2 * RS + 0.3)
        q = p[gen.integers(len(p))] + gap * np.array([np.cos(a), np.sin(a)])
        if min(np.linalg.norm(q - x) for x in p) >= 2 * RS:
            p.append(q)
    p = np.array(p)

    def disc(m, radius):
        r = np.array(draw(st.lists(st.sampled_from([0.0, 0.7, 1.0]), min_size=m, max_size=m))) * radius
        a = np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=m, max_size=m)))
        return np.stack([r * np.cos(a), r * np.sin(a)], 1)

    targets = p + np.array(
        draw(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=len(p), max_size=len(p)))
    )
    return p, b, k, disc, targets


@settings(max_examples=150, deadline=None)
@given(tight_crowds())
def test_constraint_cells_keep_dense_crowds_safe_for_any_error_in_the_bound(case):
    """The clamped constraint (a robot may always stay or back off) is safe for every error in the bound,
    also where the buffers exceed the gaps; and robots are never left without a cell around them."""
    p, b, k, disc, targets = case
    n = len(p)
    model = SensingModel(noise_bound=b, delay_steps=k)
    ptr, idx = candidate_pairs(p, safe_range(RS, STEP))
    own = p + disc(n, b)
    rows = np.repeat(np.arange(n), np.diff(ptr))
    seen = (p - disc(n, k * STEP))[idx] + disc(len(idx), b)  # delayed by up to k steps, off by at most b
    est = Estimates(own, ptr, idx, seen - own[rows])
    cells = cells_from_estimates(p, est, model, RS, STEP, {"bounds": open_plane_bounds(p, targets)})
    nxt, _ = geometric_step(cells, p, targets, STEP)
    assert np.all(np.linalg.norm(nxt - p, axis=1) <= STEP + 1e-12)
    assert _min_distance(nxt) >= 2 * RS - 1e-9


@settings(max_examples=100, deadline=None)
@given(
    st.floats(0.4, 3.0),
    st.floats(0, 2 * np.pi),
    st.sampled_from([0.0, 0.02, 0.05, 0.1]),
    st.integers(0, 2),
    st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=20, max_size=20),
)
def test_constraint_polygon_is_inside_the_exact_constraint(dist, angle, b, k, pts):
    """Every point of the one-neighbour cell satisfies n_hat . x + chi |x| <= max(offset, 0)."""
    model = SensingModel(noise_bound=b, delay_steps=k)
    rel = dist * np.array([[np.cos(angle), np.sin(angle)]])
    pc = pair_constraints(model, rel, [RS], [RS], [STEP])
    est = Estimates(np.zeros((2, 2)), np.array([0, 1, 1]), np.array([1]), rel)
    p = np.array([[0.0, 0.0], rel[0]])
    cells = cells_from_estimates(p, est, model, RS, STEP, {"bounds": open_plane_bounds(p, p)})
    poly = cells.cell(0)
    if len(poly) == 0:
        return  # an empty cell: the robot stays put
    w = np.abs(np.array(pts))
    w = w / w.sum(axis=1, keepdims=True).clip(1e-12)  # convex combinations of up to 2 vertices and the centroid
    x = np.concatenate([poly, poly.mean(axis=0)[None], w[:, :1] * poly[0] + w[:, 1:] * poly[-1]])
    lhs = x @ pc.normals[0] + pc.chi[0] * np.linalg.norm(x, axis=1)
    assert np.all(lhs <= max(pc.offset[0], 0.0) + 1e-9)


def _circle_runs(model: SensingModel, seeds, n=24, steps=150, cov_of=None):
    hits = pairs = 0
    for seed in seeds:
        sc = scenarios.circle(n=n, seed=seed)
        kw = {**{k: getattr(model, k) for k in ("range", "delay_steps", "collision_probability", "compensate")}}
        m = SensingModel(**kw, noise_cov=cov_of(seed, n), seed=seed)
        r = bvcnav.simulate(sc, sensing=m, max_steps=steps)
        hits += r.metrics["collision_pair_steps"]
        pairs += r.metrics["pair_steps"]
    return hits, pairs


def _anisotropic(seed: int, n: int) -> np.ndarray:
    """(n, 2, 2) covariances: standard deviations 0.01..0.06 m, random axes (a fleet of unequal sensors)."""
    gen = np.random.default_rng(seed)
    sd = gen.uniform(0.01, 0.06, (n, 2))
    a = gen.uniform(0, np.pi, n)
    rot = np.stack([np.stack([np.cos(a), -np.sin(a)], -1), np.stack([np.sin(a), np.cos(a)], -1)], -2)
    return rot @ (sd[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, 1, 2)


def test_per_robot_covariance_keeps_the_pair_step_collision_rate_below_delta():
    """Binomial test at confidence 1 - 1e-6: more than the 1 - 1e-6 quantile of Binomial(pair-steps, delta)
    collisions would have probability < 1e-6 if the true rate were delta. Plain BVC on the same
    noise exceeds delta (the test has power)."""
    delta = 1e-2
    model = SensingModel(range=2.0, collision_probability=delta)
    hits, pairs = _circle_runs(model, range(4), cov_of=_anisotropic)
    assert pairs > 20 / delta
    assert hits <= binom.ppf(1 - 1e-6, pairs, delta)
    plain = SensingModel(range=2.0, compensate=False)
    plain_hits, plain_pairs = _circle_runs(plain, range(2), cov_of=_anisotropic)
    assert plain_hits / plain_pairs > delta


def test_noise_cov_is_validated_naming_the_robot():
    good = np.tile(np.eye(2) * 1e-3, (3, 1, 1))
    with pytest.raises(ValueError, match=r"sensing.noise_cov: expected an array of shape \(N, 2, 2\)"):
        SensingModel(noise_cov=np.eye(2))
    bad = good.copy()
    bad[1, 0, 1] = 1e-4
    with pytest.raises(ValueError, match=r"sensing.noise_cov\[1\]: expected a symmetric matrix"):
        SensingModel(noise_cov=bad)
    bad = good.copy()
    bad[2] = [[1e-3, 2e-3], [2e-3, 1e-3]]
    with pytest.raises(ValueError, match=r"sensing.noise_cov\[2\]: expected a positive semi-definite"):
        SensingModel(noise_cov=bad)
    bad = good.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="sensing.noise_cov: expected finite numbers"):
        SensingModel(noise_cov=bad)
    with pytest.raises(ValueError, match="give one of noise_std, noise_bound or noise_cov"):
        SensingModel(noise_std=0.1, noise_cov=good)
    with pytest.raises(ValueError, match=r"sensing.noise_cov: expected one covariance per robot \(12, 2, 2\)"):
        bvcnav.Simulator(scenarios.circle(n=12), sensing=SensingModel(noise_cov=good))
    read_only = np.tile(np.eye(2) * 1e-3, (12, 1, 1)).astype(np.float32)
    read_only.setflags(write=False)
    assert SensingModel(noise_cov=read_only).kind == "gaussian"


@pytest.mark.parametrize(
    ("scene", "model"),
    [
        ("circle", SensingModel(noise_std=0.02, seed=1)),
        ("circle", SensingModel(noise_std=0.05, seed=2)),
        ("random", SensingModel(noise_std=0.02, delay_steps=1, seed=3)),
    ],
)
def test_robots_arrive_under_noise(scene, model):
    """Progress: every robot reaches its goal, nobody collides on true positions."""
    sc = scenarios.circle(n=20) if scene == "circle" else scenarios.random(30, seed=1)
    m = bvcnav.simulate(sc, sensing=model, max_steps=1500).metrics
    assert m["success"], (m["reached"], m["n_robots"])
    assert m["collisions"] == 0


class _Recorder(Controller):
    """Moves every robot by a fixed displacement and remembers the positions it was given."""

    name = "recorder"
    uses_cells = False

    def step(self, inp: StepInput) -> StepOutput:
        self.seen = np.array(inp.positions)
        self.aim = np.array(inp.targets)
        return StepOutput(inp.positions + np.array([0.05, 0.0]))


def test_controllers_without_cells_see_estimates_and_move_by_displacements():
    sc = scenarios.circle(n=6)
    ctrl = _Recorder()
    sim = bvcnav.Simulator(sc, ctrl, sensing=SensingModel(noise_std=0.05, seed=4))
    p0, targets = np.array(sim.positions), np.array(sim.targets)
    p1 = np.array(sim.step())
    assert not np.allclose(ctrl.seen, p0)  # the controller decided from noisy positions
    np.testing.assert_allclose(ctrl.aim - ctrl.seen, targets - p0, atol=1e-12)  # targets from the true positions
    np.testing.assert_allclose(p1 - p0, np.tile([0.05, 0.0], (6, 1)), atol=1e-12)  # a displacement, applied to truth


def test_orca_under_noise_is_measured_on_true_positions():
    pytest.importorskip("pyrvo")
    sc = scenarios.circle(n=12)
    noisy = bvcnav.simulate(sc, "orca", sensing=SensingModel(noise_std=0.05, seed=0), max_steps=400)
    exact = bvcnav.simulate(sc, "orca", max_steps=400)
    assert noisy.metrics["pair_steps"] > 0 and "collision_rate" in noisy.metrics
    t = min(len(noisy.positions), len(exact.positions))
    assert not np.allclose(noisy.positions[:t], exact.positions[:t])  # the noise reached ORCA's decisions
    np.testing.assert_array_equal(noisy.positions[0], sc.starts)
