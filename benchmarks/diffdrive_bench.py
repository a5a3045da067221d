"""Differential-drive robots: the diffdrive BVC controller vs holonomic geometric and ORCA + tracking.

Runs Guo & Zuo's intersection (3 robots) and 100-robot circle with

* ``geometric``: holonomic robots (the reference),
* ``diffdrive``: unicycles, every swept arc inside the cell
  (:mod:`bvcnav.controllers.diffdrive`),
* ``diffdrive_mpc``: unicycles, sequential convex QPs over the unicycle model
  (:mod:`bvcnav.controllers.diffdrive_mpc`), the first arc tested exactly,
* ``diffdrive`` / ``diffdrive_mpc`` with ``max_acceleration = 2.5`` m/s^2 and
  ``max_turn_acceleration = 10`` rad/s^2 (``+accel``): the speed is then capped
  at ``max_accel dt`` = 0.5 m/s (a stop is one step away) and the turn rate
  ramps by 2 rad/s per step,
* ``orca+track``: ORCA (RVO2) computes holonomic velocities, a proportional
  heading controller tracks them with the same unicycle limits (the usual
  practice, RVO2 having no non-holonomic model); collisions are counted at
  step ends, as for every controller.

Columns: success (all robots arrived; collisions are counted separately), makespan (s), path length ratio
(path / straight line, mean over robots), collisions (pair-steps closer than
``2 r_s``), minimum distance (m), ms per step (whole simulation step, all
robots; median of ``--repeats`` runs).

``--deadlock``: the deadlock suite's small and dense scenes
(benchmarks/scenarios/*.toml) with ``kinematics = "diff_drive"``, the
``diffdrive`` controller with and without turning in place when the heading
blocks the arc (``turn_when_blocked``): success, steps, robots ever flagged stuck.

Usage::

    python benchmarks/diffdrive_bench.py [--repeats 3] [--deadlock]
"""

from __future__ import annotations

import argparse
import platform

import numpy as np

from bvcnav import scenarios, simulate
from bvcnav.controllers.base import Controller, StepInput, StepOutput
from bvcnav.controllers.baselines import ORCAController
from bvcnav.controllers.diffdrive import default_turn_rate, first_headings
from bvcnav.unicycle import integrate, wrap_angle


class ORCATracking(Controller):
    """ORCA's holonomic velocity tracked by a unicycle: ``v = |u| cos(e)`` (>= 0), ``omega = e / dt`` (clipped)."""

    name = "orca+track"
    uses_cells = False

    def reset(self, scenario) -> None:
        super().reset(scenario)
        self._orca = ORCAController()
        self._orca.reset(scenario)
        self.headings = first_headings(scenario)
        self._turn = default_turn_rate(scenario)

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        p = np.asarray(inp.positions, dtype=float)
        u = (self._orca.step(inp).positions - p) / sc.dt
        speed = np.hypot(u[:, 0], u[:, 1])
        e = np.where(speed > 1e-9, wrap_angle(np.arctan2(u[:, 1], u[:, 0]) - self.headings), 0.0)
        v = np.clip(speed * np.cos(e), 0.0, sc.max_speed)
        w = np.clip(e / sc.dt, -self._turn, self._turn)
        nxt, self.headings = integrate(p, self.headings, v, w, sc.dt)
        return StepOutput(nxt, headings=self.headings.copy())


def _runs(sc, make, repeats: int) -> tuple[dict, float]:
    ms = []
    for _ in range(repeats):
        r = simulate(sc, controller=make())
        ms.append(1e3 * float(np.median(r.step_times)))
    return r.metrics, float(np.median(ms))


DEADLOCK_SCENES = [
    "head_on",
    "crossing_4",
    "row_swap_6",
    "circle_sym_4",
    "circle_sym_8",
    "circle_sym_16",
    *(f"random_50_s{k}" for k in range(10)),
]


def deadlock_table(max_steps: int = 3000) -> None:
    """Deadlock scenes with diff-drive robots: turning when blocked on and off."""
    import sys
    from pathlib import Path

    from bvcnav.controllers import make_controller

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from deadlock_suite import load_suite

    print("| scene | turn when blocked | success | steps | robots ever stuck | collisions |")
    print("|---|---|---|---:|---:|---:|")
    for sc in load_suite(only=DEADLOCK_SCENES):
        dd = sc.replace(kinematics="diff_drive", max_steps=min(sc.max_steps, max_steps))
        for on in (False, True):
            r = simulate(dd, controller=make_controller("diffdrive", turn_when_blocked=on))
            m = r.metrics
            print(
                f"| {sc.name} | {'yes' if on else 'no'} | {'yes' if m['success'] else 'no'} | {r.steps} | "
                f"{m['robots_ever_stuck']} | {m['collisions']} |",
                flush=True,
            )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--deadlock", action="store_true", help="the deadlock scenes instead of the main table")
    args = ap.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}")
    if args.deadlock:
        deadlock_table()
        return
    cols = ["scenario", "robots", "controller", "all arrived", "makespan (s)", "path ratio", "collisions"]
    print("| " + " | ".join([*cols, "min distance (m)", "ms/step"]) + " |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|")
    cases = [("intersection", scenarios.intersection()), ("circle(n=100)", scenarios.circle(n=100))]
    for name, sc in cases:
        dd = sc.replace(kinematics="diff_drive")
        acc = dd.replace(max_acceleration=2.5, max_turn_acceleration=10.0)
        rows = [
            ("holonomic", "geometric", sc, lambda: "geometric"),
            ("diff-drive", "diffdrive", dd, lambda: "diffdrive"),
            ("diff-drive", "diffdrive_mpc", dd, lambda: "diffdrive_mpc"),
            ("diff-drive", "diffdrive+accel", acc, lambda: "diffdrive"),
            ("diff-drive", "diffdrive_mpc+accel", acc, lambda: "diffdrive_mpc"),
            ("diff-drive", "orca+track", dd, ORCATracking),
        ]
        for robots, label, scen, make in rows:
            try:
                m, ms = _runs(scen, make, args.repeats)
            except ImportError as exc:
                print(f"| {name} | {robots} | {label} | skipped: {exc} | | | | | |")
                continue
            print(
                f"| {name} | {robots} | {label} | {'yes' if m['success'] else 'no'} | {m['makespan_s']:.1f} | "
                f"{m['path_length_ratio']:.3f} | {m['collisions']} | {m['min_distance']:.4f} | {ms:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
