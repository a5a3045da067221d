"""Environment steps per second of bvcnav.envs: single env, Gymnasium's SyncVectorEnv, the batched fast path.

One *env step* is one step of one environment (all its robots). For N = 1, 16
and 256 robots (``random`` scenarios, seeded), with the shield and without:

* ``single``: one :class:`bvcnav.envs.NavigationEnv` (a Simulator underneath);
* ``sync xB``: ``gymnasium.vector.SyncVectorEnv`` of B of them (the stock batching);
* ``fast xB``: :class:`bvcnav.envs.NavigationVectorEnv` (one cell computation and one
  projection for all B N robots per call).

Random actions, drawn before timing; medians over ``--repeats`` timed blocks.

    python benchmarks/env_bench.py [--repeats 5] [--steps 40] [--envs 16]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import bvcnav.envs as envs


def _timed(step, actions, steps: int, repeats: int) -> float:
    """Median wall time of ``steps`` calls of ``step`` (s)."""
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            step(actions[(r * steps + k) % len(actions)])
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench(n: int, b: int, shield: bool, steps: int, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    out = {}
    kw = {"scenario_options": {"n": n}, "shield": shield, "max_steps": 10**6}
    single = envs.NavigationEnv("random", **kw)
    single.reset(seed=0)
    single.step(np.zeros((n, 2)))  # warm caches
    acts = rng.uniform(-0.3, 0.3, (64, n, 2)).astype(np.float32)
    out["single"] = steps / _timed(single.step, acts, steps, repeats)
    sync = gym.vector.SyncVectorEnv([lambda: envs.NavigationEnv("random", **kw) for _ in range(b)])
    sync.reset(seed=0)
    bacts = rng.uniform(-0.3, 0.3, (16, b, n, 2)).astype(np.float32)
    sync.step(bacts[0])
    out["sync"] = b * steps / _timed(sync.step, bacts, steps, repeats)
    fast = envs.NavigationVectorEnv("random", b, **kw)
    fast.reset(seed=0)
    fast.step(bacts[0])
    out["fast"] = b * steps / _timed(fast.step, bacts, steps, repeats)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--envs", type=int, default=16, help="B, environments per batch")
    args = ap.parse_args()
    b = args.envs
    print(
        f"| N | shield | single env (steps/s) | sync x{b} (env steps/s) | fast x{b} (env steps/s) "
        "| fast / sync | fast robot-steps/s |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n in (1, 16, 256):
        for shield in (True, False):
            steps = args.steps if n < 256 else max(args.steps // 4, 5)
            r = bench(n, b, shield, steps, args.repeats)
            print(
                f"| {n} | {'on' if shield else 'off'} | {r['single']:,.0f} | {r['sync']:,.0f} | {r['fast']:,.0f} "
                f"| {r['fast'] / r['sync']:.1f}x | {r['fast'] * n:,.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
