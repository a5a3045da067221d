"""One-thread CPU time of the whole ``Simulator.step`` against ORCA's fastest set, for A/B runs.

A lighter cousin of ``scaling.py`` for comparing two versions of bvcnav on a
shared machine: one scene per process, a serial and a 2-thread simulator and
RVO2's ``do_step`` with the ``4r/10/5`` set (:data:`scaling.ORCA_SETS`)
interleaved step by step, and one line with the medians and the ratio of CPU
times (what each costs on a core of its own). Alternate the versions::

    for src in /path/to/base/src src; do
        PYTHONPATH=$src python benchmarks/step_cpu.py circle 10000 30
    done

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


def main(kind: str, n: int, steps: int) -> None:
    sc = scene(kind, n)
    serial, threaded = Simulator(sc), Simulator(sc)
    orca = Orca(sc, ORCA_SETS["4r/10/5"])
    cpu1, wall2, orca_cpu, orca_wall = [], [], [], []
    for k in range(steps + 3):  # the first 3: the triangulation is built, the repair kernels load
        set_threads(1)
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


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit("usage: step_cpu.py {circle,random} N STEPS")
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
