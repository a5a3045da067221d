"""Train a small numpy policy with an evolution strategy, then compare it with and without the BVC shield.

The policy is linear and shared by every robot (decentralised): robot i acts
with ``a_i = tanh(W f_i + c)``, where ``f_i`` is its observation row (velocity,
goal offset, 4 nearest neighbours, 8 ray distances to its cell boundary)
scaled to steps of ``max_speed dt`` and to ``max_speed``. W and c are trained with OpenAI's evolution
strategy (Salimans et al. 2017: antithetic Gaussian perturbations, centred-rank
fitness), every perturbation's episodes stepped together in one
:class:`bvcnav.envs.NavigationVectorEnv` call.

Two policies are trained per seed: one behind the shield (it learns with the
guarantee, and the intervention penalty teaches it to need the shield less),
one on the raw dynamics (collisions end its episodes). Each is evaluated with
the shield on and off on scenes it never saw, next to the greedy reference
(full speed at the goal). Prints a Markdown table.

    python examples/train_policy.py                     # about 7 minutes on 2 shared cores
    python examples/train_policy.py --generations 2 --population 2 --eval-episodes 4   # smoke
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import bvcnav.envs as envs

FEATURES = ("velocity", "goal", "neighbours", "cell")


def make_env(num_envs: int, shield: bool, args) -> envs.NavigationVectorEnv:
    return envs.NavigationVectorEnv(
        "random",
        num_envs,
        scenario_options={"n": args.robots, "box": args.box},
        shield=shield,
        max_steps=args.episode_steps,
        observation={"features": FEATURES, "k_neighbours": 4, "n_rays": 8},
    )


def feature_scale() -> np.ndarray:
    """(D,) divisors: lengths in steps ``max_speed dt`` (0.2 m), velocities in ``max_speed`` (1 m/s)."""
    step, speed = 0.2, 1.0
    neighbour = [step, step, speed, speed, 1.0] * 4
    return np.array([speed, speed, step, step, *neighbour, *[step] * 8])


def act(theta: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Actions (B, N, 2) of B parameter vectors ``theta`` (B, P) on observations (B, N, D)."""
    b, _, d = obs.shape
    w = theta[:, : 2 * d].reshape(b, d, 2)
    c = theta[:, 2 * d :].reshape(b, 1, 2)
    f = obs / feature_scale()
    return np.tanh(np.einsum("bnd,bdk->bnk", f, w) + c)


def greedy(obs: np.ndarray) -> np.ndarray:
    """Reference: full speed at the goal, slowing down on the last step (goal offset: columns 2:4)."""
    g = obs[..., 2:4]
    return g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 0.2)


def rollout(env: envs.NavigationVectorEnv, policy, seed: int) -> dict[str, np.ndarray]:
    """One episode per environment; per environment: return, success, collision, arrivals, intervention."""
    obs, _ = env.reset(seed=seed)
    b = env.num_envs
    ret, live = np.zeros(b), np.ones(b, dtype=bool)
    success, collided = np.zeros(b, dtype=bool), np.zeros(b, dtype=bool)
    arrived, interv, steps = np.zeros(b), np.zeros(b), np.zeros(b)
    while live.any():
        obs, r, term, trunc, info = env.step(policy(obs))
        ret += np.where(live, r, 0.0)
        interv += np.where(live, info["intervention"].mean(axis=1), 0.0)
        steps += live
        collided |= live & info["collided"].any(axis=1)
        ended = live & (term | trunc)
        success |= ended & info["parked"].all(axis=1)
        arrived = np.where(ended, info["parked"].mean(axis=1), arrived)
        live &= ~ended
    return {"return": ret, "success": success, "collided": collided, "arrived": arrived, "intervention": interv / steps}


def centred_ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x)] = np.arange(len(x))
    return r / (len(x) - 1) - 0.5


def train(shield: bool, seed: int, args) -> tuple[np.ndarray, list[float]]:
    """OpenAI-ES on the mean return of ``args.episodes`` scenes per perturbation."""
    rng = np.random.default_rng(seed)
    pop, eps = args.population, args.episodes
    env = make_env(2 * pop * eps, shield, args)
    d = env.single_observation_space.shape[1]
    theta = np.zeros(2 * d + 2)
    curve = []
    for _ in range(args.generations):
        noise = rng.standard_normal((pop, theta.size))
        cand = theta + args.sigma * np.concatenate([noise, -noise])  # antithetic pairs
        per_env = np.repeat(cand, eps, axis=0)
        out = rollout(env, lambda o, th=per_env: act(th, o), seed=int(rng.integers(2**31)))
        fit = out["return"].reshape(2 * pop, eps).mean(axis=1)
        w = centred_ranks(fit)
        theta = theta + args.lr / (pop * args.sigma) * (w[:pop] - w[pop:]) @ noise
        curve.append(float(fit.mean()))
    return theta, curve


def evaluate(policy, shield: bool, seed: int, args) -> dict[str, float]:
    env = make_env(args.eval_episodes, shield, args)
    out = rollout(env, policy, seed)
    return {k: float(np.mean(v)) for k, v in out.items()}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2, help="training seeds")
    ap.add_argument("--generations", type=int, default=150)
    ap.add_argument("--population", type=int, default=8, help="antithetic pairs per generation")
    ap.add_argument("--episodes", type=int, default=2, help="scenes per perturbation")
    ap.add_argument("--sigma", type=float, default=0.1)
    ap.add_argument("--lr", type=float, default=0.2)
    ap.add_argument("--robots", type=int, default=8)
    ap.add_argument("--box", type=float, default=4.0, help="side of the square workspace, m")
    ap.add_argument("--episode-steps", type=int, default=80)
    ap.add_argument("--eval-episodes", type=int, default=50)
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    policies = [("greedy (reference)", None, lambda o: greedy(o))]
    for seed in range(args.seeds):
        for shield in (True, False):
            theta, curve = train(shield, seed, args)
            name = f"ES, trained {'with' if shield else 'without'} shield, seed {seed}"
            print(f"# {name}: mean return {curve[0]:.1f} -> {curve[-1]:.1f} ({time.perf_counter() - t0:.0f} s)")
            policies.append((name, theta, lambda o, th=theta: act(np.broadcast_to(th, (len(o), th.size)), o)))
    print("\n| policy | shield at test | success | episodes with a collision | robots arrived | intervention (m/s) |")
    print("|---|---|---:|---:|---:|---:|")
    for name, _, policy in policies:
        for shield in (True, False):
            r = evaluate(policy, shield, 10**6, args)  # scenes never used in training
            rows.append({"policy": name, "shield": shield, **r})
            print(
                f"| {name} | {'on' if shield else 'off'} | {r['success']:.0%} | {r['collided']:.0%} "
                f"| {r['arrived']:.0%} | {r['intervention']:.3f} |",
                flush=True,
            )
    print(f"\n{args.eval_episodes} test scenes per row; {time.perf_counter() - t0:.0f} s in all")
    return rows


if __name__ == "__main__":
    main()
