"""One-thread CPU time of the whole ``Simulator.step`` against ORCA's fastest set, for A/B runs.

A lighter cousin of ``scaling.py`` for comparing two versions of bvcnav on a
shared machine: one scene per process, a serial and a 2-thread simulator and
RVO2's ``do_step`` with the ``4r/10/5`` set (:data:`scaling.ORCA_SETS`)
interleaved step by step, and one line with the medians and the ratio of CPU
times (what each costs on a core of its own). Alternate the versions::

    for src in /path/to/base/src src; do
        PYTHONPATH=$src python benchmarks/step_cpu.py circle 10000 30
    done

``--rules`` also prints the median main-thread CPU time per step of the
navigation rules of the serial simulator (the navigator's ``targets`` and
``update``, make way, the reactive yield), timed by wrapping those methods::

    PYTHONPATH=src python benchmarks/step_cpu.py random 10000 30 --rules

Needs the ``orca`` extra.
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see scaling.py

import numpy as np

from bvcnav import Simulator
from bvcnav.threads import set_threads
from scaling import ORCA_SETS, Orca, scene

#: Navigator methods timed by ``--rules`` (name printed, method).
RULES = {
    "navigation targets": "targets",
    "navigation update": "update",
    "make way": "_update_make_way",
    "blockers' yield": "_make_blockers_yield",
}


def _timed_rules(nav, acc: dict) -> None:
    """Wrap ``nav``'s rule methods so that each adds its thread CPU time to ``acc[name][-1]``."""
    for name, attr in RULES.items():
        method = getattr(nav, attr)

        def timed(*args, _method=method, _name=name, **kwargs):
            c0 = time.thread_time()
            try:
                return _method(*args, **kwargs)
            finally:
                acc[_name][-1] += time.thread_time() - c0

        setattr(nav, attr, timed)
        acc[name] = []


def main(kind: str, n: int, steps: int, rules: bool = False) -> None:
    sc = scene(kind, n)
    serial, threaded = Simulator(sc), Simulator(sc)
    acc: dict[str, list[float]] = {}
    if rules:
        _timed_rules(serial._nav, acc)
    orca = Orca(sc, ORCA_SETS["4r/10/5"])
    cpu1, wall2, orca_cpu, orca_wall = [], [], [], []
    for k in range(steps + 3):  # the first 3: the triangulation is built, the repair kernels load
        set_threads(1)
        for v in acc.values():
            v.append(0.0)
        c0 = time.thread_time()
        serial.step()
        c = time.thread_time() - c0
        set_threads(None)
        t0 = time.perf_counter()
        threaded.step()
        w = time.perf_counter() - t0
        ow, oc = orca.step()
        if k >= 3:
            cpu1.append(c)
            wall2.append(w)
            orca_cpu.append(oc)
            orca_wall.append(ow)

    def med(v):
        return float(np.median(v)) * 1e3

    print(
        f"{kind} {n}: 1 thread {med(cpu1):.3f} ms CPU, 2 threads {med(wall2):.3f} ms wall; ORCA 4r/10/5 "
        f"{med(orca_cpu):.3f} ms CPU, {med(orca_wall):.3f} ms wall; "
        f"1 thread / ORCA (CPU) {med(cpu1) / med(orca_cpu):.2f}, "
        f"2 threads / ORCA (wall) {med(wall2) / med(orca_wall):.2f}; load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    if rules:
        parts = ", ".join(f"{k} {med(v[3:]):.3f}" for k, v in acc.items())
        print(f"  rules, 1 thread, ms CPU a step (median; the update includes make way and the yield): {parts}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--rules"]
    if len(args) != 3:
        sys.exit("usage: step_cpu.py {circle,random} N STEPS [--rules]")
    main(args[0], int(args[1]), int(args[2]), rules="--rules" in sys.argv[1:])
