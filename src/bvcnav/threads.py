"""When the batched kernels use several threads.

The per-robot kernels (cell clipping, closest points, the geometric step) are
independent across robots, so above :data:`PARALLEL_MIN_N` robots they run as
numba ``prange`` loops over contiguous chunks of robots, one chunk per thread.
Results do not depend on the thread count: every robot's cell is computed by
the same scalar code, only the order in which robots are visited changes.

Threads are used only from the main thread of a process (numba's default
"workqueue" threading layer must not be entered from two threads at once, and
a Dask or thread-pool worker is usually one of several threads), and never
below ``PARALLEL_MIN_N`` robots, where starting the threads costs more than it
saves. ``NUMBA_NUM_THREADS=1`` (or :func:`set_threads`) turns them off; the
sweep runner does so in its worker processes, which are already one per core.

Where numba runs on OpenMP (libgomp), idle worker threads spin by default; on a
shared machine a spinning worker takes the core the main thread's serial work
needs (measured: the 10,000-robot step 6x slower on 2 threads than on 1 at load
4). Importing this module therefore sets ``OMP_WAIT_POLICY=PASSIVE`` unless the
variable is already set (set it yourself, e.g. to ``ACTIVE``, to override).
"""

from __future__ import annotations

import os
import threading

# before numba starts its threading layer (the first threaded kernel call); see the module docstring
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba

__all__ = ["PARALLEL_MIN_N", "use_threads", "set_threads", "n_chunks"]

#: Fewest robots for which the kernels run multi-threaded.
PARALLEL_MIN_N = 2048

_enabled = True


def set_threads(n: int | None) -> None:
    """Use ``n`` threads in the batched kernels (``1`` = serial, ``None`` = all cores).

    Parameters
    ----------
    n : int or None
        Thread count, at most numba's ``NUMBA_NUM_THREADS`` (the core count by
        default).
    """
    global _enabled
    cores = int(getattr(numba.config, "NUMBA_NUM_THREADS"))  # set at import from the environment  # noqa: B009
    if n is None:
        n = cores
    if int(n) < 1:
        raise ValueError(f"threads: expected a count >= 1, got {n}")
    numba.set_num_threads(min(int(n), cores))
    _enabled = int(n) > 1


def use_threads(n_robots: int) -> bool:
    """Whether a kernel over ``n_robots`` robots should run multi-threaded now."""
    return (
        _enabled
        and n_robots >= PARALLEL_MIN_N
        and numba.get_num_threads() > 1
        and threading.current_thread() is threading.main_thread()
    )


def n_chunks(n_robots: int) -> int:
    """Number of robot chunks to hand to a ``prange`` kernel (1 = serial)."""
    return numba.get_num_threads() if use_threads(n_robots) else 1
