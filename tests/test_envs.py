"""bvcnav.envs: the API checkers of Gymnasium and PettingZoo, the shield's guarantee, determinism."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import bvcnav.envs as envs  # noqa: E402
from bvcnav import scenarios  # noqa: E402
from bvcnav.envs.core import velocities_from_actions  # noqa: E402

R_S = 0.2


def _greedy(obs: np.ndarray) -> np.ndarray:
    """Full speed at the goal offset (columns 4:6 with the default features), slowing to land on it."""
    g = obs[..., 4:6].astype(float)
    return g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 0.2)


def _pairwise_min(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    return float(d[np.triu_indices(len(p), 1)].min())


@pytest.mark.parametrize("shield", [True, False])
def test_gymnasium_check_env_passes(shield):
    from gymnasium.utils.env_checker import check_env

    env = envs.NavigationEnv("random", scenario_options={"n": 5}, shield=shield, max_steps=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unbounded position boxes: a warning, not an error
        check_env(env, skip_render_check=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["min_distance"] >= 2 * R_S - 1e-9 or not shield


@pytest.mark.parametrize("shield", [True, False])
def test_pettingzoo_parallel_api_test_passes(shield):
    from pettingzoo.test import parallel_api_test

    env = envs.parallel_env(scenario="random", scenario_options={"n": 5}, shield=shield, max_steps=40)
    parallel_api_test(env, num_cycles=60)
    obs, _ = env.reset(seed=1)
    assert set(obs) == set(env.possible_agents) and env.positions.shape == (5, 2)


def test_gymnasium_make_by_id_and_make_vec():
    env = gym.make("bvcnav/Navigation-v0", scenario="intersection", max_steps=10)
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, env.unwrapped.observation.size()) and info["positions"].shape == (3, 2)
    sync = gym.make_vec("bvcnav/Navigation-v0", num_envs=2, vectorization_mode="sync", scenario="intersection")
    fast = gym.make_vec(
        "bvcnav/Navigation-v0", num_envs=2, vectorization_mode="vector_entry_point", scenario="intersection"
    )
    assert isinstance(fast, envs.NavigationVectorEnv)
    o1, _ = sync.reset(seed=3)
    o2, _ = fast.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)
    a = np.stack([_greedy(o1[k]) for k in range(2)]).astype(np.float32)
    r1 = sync.step(a)
    r2 = fast.step(a)
    np.testing.assert_allclose(r1[0], r2[0], atol=1e-5)  # same next observations
    np.testing.assert_allclose(r1[1], r2[1], atol=1e-9)  # same rewards: they moved toward the goals
    assert (r2[1] > 0).all()


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(2, 9),
    scene_seed=st.integers(0, 2**16),
    action_seed=st.integers(0, 2**16),
    extreme=st.booleans(),
)
def test_random_actions_through_the_shield_never_collide(n, scene_seed, action_seed, extreme):
    env = envs.NavigationEnv("random", scenario_options={"n": n, "box": 0.8 * np.sqrt(n) + 1.0}, max_steps=25)
    env.reset(seed=scene_seed)
    rng = np.random.default_rng(action_seed)
    box = env.simulator.scenario.workspace
    for _ in range(25):
        a = rng.uniform(-1, 1, (n, 2))
        if extreme:  # corners of the action box, toward each other
            a = np.sign(a) * 5.0
        _, _, term, trunc, info = env.step(a.astype(np.float32))
        p = env.positions
        assert _pairwise_min(p) >= 2 * R_S - 1e-9
        assert not info["collided"].any()
        assert (p.min(axis=0) >= box.min(axis=0) - 1e-9).all() and (p.max(axis=0) <= box.max(axis=0) + 1e-9).all()
        assert (info["intervention"] >= 0).all()
        if term or trunc:
            break


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(num_envs=st.integers(1, 6), n=st.integers(2, 7), seed=st.integers(0, 2**16))
def test_random_actions_through_the_batched_shield_never_collide(num_envs, n, seed):
    venv = envs.NavigationVectorEnv("random", num_envs, scenario_options={"n": n, "box": 0.7 * np.sqrt(n) + 1.0})
    venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        _, _, _, _, info = venv.step(rng.uniform(-1, 1, venv.action_space.shape))
        for p in venv.positions:
            assert _pairwise_min(p) >= 2 * R_S - 1e-9
        assert not info["collided"].any()


def test_determinism_under_a_seed():
    def rollout(seed):
        env = envs.NavigationEnv(lambda rng: scenarios.random(6, seed=rng), max_steps=15)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        out = [obs]
        for _ in range(15):
            obs, r, *_ = env.step(rng.uniform(-1, 1, (6, 2)))
            out.append(obs)
            out.append(np.array([r]))
        return np.concatenate([o.reshape(-1) for o in out])

    a, b, c = rollout(4), rollout(4), rollout(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)  # the generator drew another scene


def test_without_shield_head_on_collides_and_terminates_with_the_shield_it_does_not():
    sc = scenarios.Scenario("head_on", starts=[[-1.0, 0.0], [1.0, 0.0]], goals=[[1.0, 0.0], [-1.0, 0.0]])
    toward = np.array([[1.0, 0.0], [-1.0, 0.0]], dtype=np.float32)
    raw = envs.NavigationEnv(sc, shield=False, max_steps=30)
    raw.reset(seed=0)
    for _ in range(30):
        _, r, term, trunc, info = raw.step(toward)
        if term:
            break
    assert term and info["collided"].all() and r < 0  # collision penalty
    assert _pairwise_min(raw.positions) < 2 * R_S
    safe = envs.NavigationEnv(sc, shield=True, max_steps=30)
    safe.reset(seed=0)
    for _ in range(30):
        _, _, term, trunc, info = safe.step(toward)
        assert not term and _pairwise_min(safe.positions) >= 2 * R_S - 1e-9
    assert trunc and (info["intervention"] > 0.9).all()  # pressed together: the shield holds the full command
    assert info["rewards"].max() < 0  # the intervention penalty


def test_greedy_robots_arrive_park_and_terminate_the_episode():
    env = envs.NavigationEnv("random", scenario_options={"n": 4, "box": 6.0}, max_steps=200)
    obs, _ = env.reset(seed=2)
    bonus = 0.0
    for _ in range(200):
        obs, _, term, trunc, info = env.step(_greedy(obs).astype(np.float32))
        bonus += info["arrived"].sum()
        parked = info["parked"]
        if term or trunc:
            break
    assert term and parked.all() and bonus == 4  # each arrival paid once
    np.testing.assert_allclose(env.positions, env.simulator.goals, atol=env.simulator.scenario.goal_tolerance)


def test_parallel_agents_terminate_on_arrival_and_park():
    env = envs.parallel_env(scenario="random", scenario_options={"n": 4, "box": 6.0}, max_steps=200)
    obs, _ = env.reset(seed=2)
    ended: list[str] = []
    while env.agents:
        acts = {a: _greedy(o) for a, o in obs.items()}
        obs, _, term, trunc, _ = env.step(acts)
        ended += [a for a in term if term[a] or trunc[a]]
        before = env.positions
    assert sorted(ended) == sorted(env.possible_agents)
    assert np.array_equal(before, env.positions)  # parked robots stay put
    assert _pairwise_min(env.positions) >= 2 * R_S - 1e-9


def test_vector_env_matches_single_envs_and_autoresets():
    opts = {"n": 6}
    venv = envs.NavigationVectorEnv("random", 3, scenario_options=opts, max_steps=8)
    singles = [envs.NavigationEnv("random", scenario_options=opts, max_steps=8) for _ in range(3)]
    obs, _ = venv.reset(seed=11)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=11 + k)[0] for k, e in enumerate(singles)]))
    rng = np.random.default_rng(0)
    for _ in range(8):
        a = rng.uniform(-1, 1, venv.action_space.shape)
        obs, r, term, trunc, _ = venv.step(a)
        res = [e.step(a[k]) for k, e in enumerate(singles)]
        np.testing.assert_allclose(venv.positions, np.stack([e.positions for e in singles]), atol=1e-12)
        np.testing.assert_allclose(r, [x[1] for x in res], atol=1e-9)
    assert trunc.all()
    obs, r, term, trunc, _ = venv.step(np.ones(venv.action_space.shape))  # next-step autoreset
    assert (r == 0).all() and not term.any() and not trunc.any()
    np.testing.assert_array_equal(venv.positions[0], venv.scenarios[0].starts)


@pytest.mark.parametrize("cell", ["rays", "halfplanes"])
def test_cell_observation_of_a_lone_robot_is_its_distance_to_the_walls(cell):
    box = [[-2.0, -1.0], [3.0, -1.0], [3.0, 1.0], [-2.0, 1.0]]
    sc = scenarios.Scenario("lone", starts=[[0.0, 0.0]], goals=[[1.0, 0.0]], workspace=box)
    cfg = {"features": ("cell",), "cell": cell, "n_rays": 4, "max_edges": 4, "sensing_range": 10.0}
    obs, _ = envs.NavigationEnv(sc, observation=cfg).reset(seed=0)
    if cell == "rays":  # east, north, west, south
        np.testing.assert_allclose(obs[0], [3.0, 1.0, 2.0, 1.0], atol=1e-6)
    else:
        rows = obs[0].reshape(4, 4)
        np.testing.assert_allclose(sorted(rows[:, 2]), [1.0, 1.0, 2.0, 3.0], atol=1e-6)
        assert (rows[:, 3] == 1).all() and np.allclose(np.linalg.norm(rows[:, :2], axis=1), 1.0)


def test_neighbour_observation_lists_the_nearest_first_and_pads():
    sc = scenarios.Scenario("three", starts=[[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]], goals=[[5, 5], [6, 6], [7, 7]])
    cfg = {"features": ("neighbours",), "k_neighbours": 3}
    obs, _ = envs.NavigationEnv(sc, observation=cfg).reset(seed=0)
    rows = obs[0].reshape(3, 5)
    np.testing.assert_allclose(rows[0], [1, 0, 0, 0, 1])
    np.testing.assert_allclose(rows[1], [0, 3, 0, 0, 1])
    np.testing.assert_allclose(rows[2], 0)  # only two other robots: a padded row


def test_sources_toml_builtin_generator_and_errors(tmp_path):
    path = tmp_path / "pair.toml"
    path.write_text(
        'name = "pair"\n[[robots]]\nstart = [0.0, 0.0]\ngoal = [2.0, 0.0]\n'
        "[[robots]]\nstart = [0.0, 2.0]\ngoal = [2.0, 2.0]\n"
    )
    obs, _ = envs.NavigationEnv(str(path)).reset(seed=0)
    assert obs.shape[0] == 2
    with pytest.raises(ValueError, match="scenario: 'nope' is neither a built-in"):
        envs.NavigationEnv("nope")
    with pytest.raises(ValueError, match="scenario_options: 'random' has no option 'm'"):
        envs.NavigationEnv("random", scenario_options={"m": 3})
    with pytest.raises(ValueError, match="observation.features: unknown feature 'speed'"):
        envs.NavigationEnv("intersection", observation={"features": ("speed",)})
    with pytest.raises(ValueError, match="reward: unknown term 'bonus'"):
        envs.NavigationEnv("intersection", reward={"bonus": 1.0})
    counts = iter([3, 4])
    gen = envs.NavigationEnv(lambda rng: scenarios.random(next(counts), seed=rng))
    with pytest.raises(ValueError, match="generator returned 4 robots, expected 3"):
        gen.reset(seed=0)
    env = envs.NavigationEnv("intersection")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: must be finite"):
        env.step(np.full((3, 2), np.nan))


def test_actions_of_any_layout_are_read_not_written():
    a = np.asfortranarray(np.array([[3.0, 4.0], [0.1, 0.0]], dtype=np.float32))
    a.setflags(write=False)
    v = velocities_from_actions(a, 2, 2.0)
    np.testing.assert_allclose(v, [[2**0.5, 2**0.5], [0.2, 0.0]], atol=1e-7)  # clipped to the box, then the disc
    assert a[0, 0] == 3.0
    np.testing.assert_allclose(velocities_from_actions([[0.5, 0.5], [1, 1]], 2, 1.0)[1], [2**-0.5] * 2)


@settings(max_examples=20, deadline=None)
@given(m=st.integers(1, 9), blocks=st.integers(1, 4), k=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_nearest_neighbours_stay_in_their_environment_and_match_brute_force(m, blocks, k, seed):
    from bvcnav.envs.observations import _nearest

    p = np.random.default_rng(seed).normal(size=(m * blocks, 2))
    idx, ok = _nearest(p, k, blocks)
    for r in range(m * blocks):
        b = r // m
        others = sorted((j for j in range(b * m, (b + 1) * m) if j != r), key=lambda j: np.sum((p[j] - p[r]) ** 2))
        assert list(idx[r][ok[r]]) == others[:k]
