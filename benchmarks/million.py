"""A million robots: per-step time and peak memory, with and without full recording.

1,000,000 robots on a jittered unit grid (jitter +-0.2 m, so pairs start >= 0.6 m
= 1.5 x 2 r_s apart), each heading 5 m right and 3 m up, step with the geometric
controller through :class:`bvcnav.Simulator` (cells + geometric step + the
separation and workspace checks + recording). Each recording mode runs in a
fresh process, so its peak RSS (``VmHWM``) is its own:

* ``memory``: every step kept in memory (the default, ``record_every=1``);
* ``thinned``: ``record_every=K`` in memory;
* ``stream``: ``record_every=K`` streamed to a temporary directory (``record_to``).

Usage::

    python benchmarks/million.py [--n 1000000] [--steps 10] [--record-every 1000]
                                 [--modes memory thinned stream]

Prints one row per mode: median wall time of ``sim.step()`` (steps 2..S; step 1
builds the first triangulation), median of the step's own compute time
(``step_times``), peak RSS, and the RSS at each phase (imports, scenario,
simulator, after the first step, after the last step), from which the growth
per step is the memory the recording keeps.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

GIB = 2**30


def _status_kib(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


def _rss() -> float:
    """Current resident set, GiB."""
    return _status_kib("VmRSS") * 1024 / GIB


def _hwm() -> float:
    """Peak resident set so far, GiB."""
    return _status_kib("VmHWM") * 1024 / GIB


def jittered_grid_scenario(n: int, seed: int = 0):
    """``n`` robots on a jittered unit grid, each going (5, 3) m away."""
    import numpy as np

    from bvcnav import Scenario

    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(float(side)), np.arange(float(side))), -1).reshape(-1, 2)[:n]
    starts = g + np.random.default_rng(seed).uniform(-0.2, 0.2, g.shape)
    return Scenario(name=f"grid{n}", starts=starts, goals=starts + [5.0, 3.0], max_steps=100)


def child(mode: str, n: int, steps: int, every: int) -> dict:
    phases = {"start": _rss()}
    import numpy as np

    import bvcnav

    phases["imports"] = _rss()
    sc = jittered_grid_scenario(n)
    phases["scenario"] = _rss()
    with tempfile.TemporaryDirectory(prefix="bvcnav-million-") as tmp:
        record = {"memory": {}, "thinned": {"record_every": every}, "stream": {"record_every": every, "record_to": tmp}}
        sim = bvcnav.Simulator(sc, "geometric", **record[mode])
        phases["simulator"] = _rss()
        wall = []
        for k in range(steps):
            t0 = time.perf_counter()
            sim.step()
            wall.append(time.perf_counter() - t0)
            if k == 0:
                phases["step 1"] = _rss()
        phases[f"step {steps}"] = _rss()
        kept_rows = sim.recorded_rows
        res = sim.result()
        m = res.metrics
        phases["result"] = _rss()
        return {
            "mode": mode,
            "n": n,
            "steps": steps,
            "record_every": every if mode != "memory" else 1,
            "wall_step_s": float(np.median(wall[1:])) if steps > 1 else wall[0],
            "first_step_s": wall[0],
            "compute_step_s": float(np.median(res.step_times[1:])) if steps > 1 else float(res.step_times[0]),
            "peak_rss_gib": _hwm(),
            "phases_gib": phases,
            "rows_in_memory": kept_rows,
            "collisions": m["collisions"],
            "min_distance": m["min_distance"],
            "path_length_total": m["path_length_total"],
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--record-every", type=int, default=1000)
    ap.add_argument("--modes", nargs="+", default=["memory", "thinned", "stream"])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child, args.n, args.steps, args.record_every)))
        return
    print(
        f"# {args.n:,} robots, {args.steps} steps, geometric; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d %H:%M')}, load {os.getloadavg()[0]:.1f}"
    )
    rows = []
    for mode in args.modes:
        cmd = [sys.executable, __file__, "--child", mode, "--n", str(args.n), "--steps", str(args.steps),
               "--record-every", str(args.record_every)]  # fmt: skip
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    print(
        "\n| recording | step wall (median) | step compute (median) | first step | peak RSS | "
        "RSS growth per step | rows in memory | collisions | min distance m |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        ph = r["phases_gib"]
        growth = (ph[f"step {r['steps']}"] - ph["step 1"]) / max(1, r["steps"] - 1)
        label = {"memory": "every step, memory", "thinned": f"record_every={r['record_every']}, memory",
                 "stream": f"record_every={r['record_every']}, streamed"}[r["mode"]]  # fmt: skip
        print(
            f"| {label} | {r['wall_step_s']:.2f} s | {r['compute_step_s']:.2f} s | {r['first_step_s']:.2f} s | "
            f"{r['peak_rss_gib']:.2f} GiB | {growth * 1024:.0f} MiB | {r['rows_in_memory']} | "
            f"{r['collisions']} | {r['min_distance']:.3f} |"
        )
    print("\nRSS by phase (GiB):")
    for r in rows:
        print(f"  {r['mode']:8s} " + ", ".join(f"{k} {v:.2f}" for k, v in r["phases_gib"].items()))


if __name__ == "__main__":
    main()
