"""The runner shared by the public-benchmark suites (``menge_suite.py``, ``steerbench_suite.py``).

A suite is a list of jobs ``(scene name, seed or None, controller label)``; each job runs to a row
(a dict with ``name``, ``seed``, ``controller``, ``n``, ``success``, ``reached``, ``makespan`` (s or
None), ``min_normalised`` (min over the run of ``d_ij / (r_i + r_j)``), ``collisions`` and
``violations`` (-1: not measured), ``wall_s``; ``error`` when an ORCA run stopped). This module
runs the jobs (serially or in at most two forked workers), turns rows into one markdown table with
a makespan ratio column per baseline, and gives the suites' exit status.

The ORCA baseline of both suites uses Menge's own ORCA agent parameters (every core example,
``examples/core/*/*S.xml``: ``neighbor_dist`` 5 m, ``max_neighbors`` 10, ``<ORCA tau="3.0"
tauObst="0.15"/>``), since both suites port Menge's examples.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import sys
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from bvcnav import simulate
from liveness_suite import NO_RESOLUTION  # the script's directory is on sys.path

#: Menge's ORCA agent profile (``Common`` and ``ORCA`` elements of the examples' scene files).
MENGE_ORCA = dict(neighbor_dist=5.0, max_neighbors=10, time_horizon=3.0, time_horizon_obst=0.15)

#: The BVC controllers every suite runs by default.
BVC_CONTROLLERS = ("geometric", "mpc", "ilqr")


def common_arguments(doc: str, scenes: Iterable[str], controllers: Sequence[str]) -> argparse.ArgumentParser:
    """The options both suites take: --only, --controllers, --seeds, --workers."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--only", nargs="+", choices=sorted(scenes), help="scenes to run")
    ap.add_argument("--controllers", nargs="+", choices=list(controllers), default=list(BVC_CONTROLLERS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds of the seeded scenes")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (at most 2)")
    return ap


def jobs_of(names: Iterable[str], seeded, seeds: Sequence[int], labels: Sequence[str]) -> list[tuple]:
    """``(name, seed, label)`` for every scene, its seeds (``None`` once for a fixed scene) and label."""
    return [(n, s, c) for n in names for s in (seeds if n in seeded else [None]) for c in labels]


def scenario_of(builtins: dict, name: str, seed):
    """The built-in ``name`` drawn with ``seed`` (fixed scenes take none)."""
    return builtins[name]() if seed is None else builtins[name](seed=seed)


def simulate_row(sc, name: str, seed, controller: str, orca: dict) -> dict:
    """Run ``sc`` with ``controller`` (``"orca"``: RVO2 with ``orca`` parameters, navigation rules off)."""
    t0 = time.perf_counter()
    if controller == "orca":
        try:
            res = simulate(sc, controller="orca", deadlock=NO_RESOLUTION, **orca)
        except ValueError as exc:  # ORCA pushed a robot off the free space: the simulator refused a new goal
            return {
                "name": name,
                "seed": seed,
                "controller": controller,
                "n": sc.n_robots,
                "success": False,
                "reached": 0,
                "makespan": None,
                "min_normalised": float("nan"),
                "collisions": -1,
                "violations": -1,
                "wall_s": time.perf_counter() - t0,
                "error": str(exc),
            }
    else:
        res = simulate(sc, controller=controller)
    m = res.metrics
    return {
        "name": name,
        "seed": seed,
        "controller": controller,
        "n": sc.n_robots,
        "success": bool(m["success"]),
        "reached": int(m["reached"]),
        "makespan": m["makespan_s"] if m["success"] else None,
        "min_normalised": float(m["min_normalised_distance"]),
        "collisions": int(m["collisions"]),
        "violations": int(m["workspace_violations"]),
        "wall_s": time.perf_counter() - t0,
    }


def run_jobs(run_one: Callable[[tuple], dict], jobs: list, workers: int) -> list[dict]:
    """Rows of ``jobs`` in order; ``workers`` > 1 forks (at most) two worker processes."""
    if workers <= 1:
        return [run_one(j) for j in jobs]
    with mp.get_context("fork").Pool(min(workers, 2)) as pool:
        return pool.map(run_one, jobs, chunksize=1)


def _f(x, fmt: str = "{:.2f}") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def _ratio(row: dict, base: dict | None):
    """``row``'s makespan over ``base``'s on the same scene and seed, where both arrived."""
    if row["controller"].startswith("orca") or not (base and base["success"] and row["success"]):
        return None
    return row["makespan"] / base["makespan"]


def markdown(rows: list[dict], baselines: dict[str, str], order: Sequence[str], prefix: str = "") -> str:
    """One table: a row per run, sorted by scene, seed and ``order`` of controllers.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`simulate_row` (or of the same shape).
    baselines : dict
        Controller label -> column header: a ``makespan / ...`` column per baseline.
    order : sequence of str
        Controller labels in the order they are listed per scene.
    prefix : str
        Dropped from the scene names.
    """
    base = {lab: {(r["name"], r["seed"]): r for r in rows if r["controller"] == lab} for lab in baselines}
    head = (
        "| scene | seed | N | controller | success | makespan s | "
        + " | ".join(f"makespan / {h}" for h in baselines.values())
        + " | min d / (r_i + r_j) | collisions | workspace violations | wall s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    rank = {c: k for k, c in enumerate(order)}

    def place(r: dict) -> tuple:
        return r["name"], -1 if r["seed"] is None else r["seed"], rank.get(r["controller"], len(rank))

    for r in sorted(rows, key=place):
        key = (r["name"], r["seed"])
        ok = "yes" if r["success"] else f"NO {r['reached']}/{r['n']}"
        unmeasured = r["collisions"] < 0
        ratios = " | ".join(_f(_ratio(r, base[lab].get(key))) for lab in baselines)
        lines.append(
            f"| {r['name'].removeprefix(prefix)} | {'-' if r['seed'] is None else r['seed']} | {r['n']} "
            f"| {r['controller']} | {ok} | {_f(r['makespan'], '{:.1f}')} | {ratios} "
            f"| {_f(r['min_normalised'], '{:.3f}')} | {'-' if unmeasured else r['collisions']} "
            f"| {'-' if unmeasured else r['violations']} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def machine() -> str:
    """Processor, cores and Python version of this machine."""
    return f"{platform.processor() or platform.machine()}, {mp.cpu_count()} cores, Python {sys.version.split()[0]}"


def report(rows: list[dict], t0: float, baselines: dict[str, str], order: Sequence[str], prefix: str = "") -> int:
    """Print the table and the footer; 0 when every BVC run arrived with no collision and no violation, else 1."""
    print(markdown(rows, baselines, order, prefix))
    for r in rows:
        if "error" in r:
            print(f"\n{r['name']} seed {r['seed']} {r['controller']}: stopped: {r['error']}")
    print(f"\nwall {time.perf_counter() - t0:.0f} s, {machine()}")
    bvc = [r for r in rows if not r["controller"].startswith("orca")]
    return 0 if all(r["success"] and r["collisions"] == 0 and r["violations"] == 0 for r in bvc) else 1
