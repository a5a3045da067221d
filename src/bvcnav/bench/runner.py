"""Run a suite's grid on a local process pool or a Dask cluster, resumably.

Layout of the output directory ``DIR``::

    DIR/runs/<run-id>.json   one record per finished run (written atomically)
    DIR/results.csv          rebuilt from the records, in grid order
    DIR/summary.md, DIR/*.png  (see :mod:`bvcnav.bench.summary`)

A record is written with a temporary file and ``os.replace`` as soon as its run
finishes, so an interrupted bench loses at most the runs in flight; with
``resume=True`` every run whose record exists is skipped. Runs are
deterministic given (scenario, seed, controller); only the timing columns
(``wall_time_s``, ``cpu_time_s``, ``mean_step_ms``) differ between repetitions.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .suite import RunSpec, Suite

__all__ = ["run_one", "run_suite", "BenchResult", "TIMING_COLUMNS", "read_records", "write_results_csv"]

#: Columns that measure time and so differ between otherwise identical runs.
TIMING_COLUMNS = ("wall_time_s", "cpu_time_s", "mean_step_ms")
#: Leading columns of results.csv; metric columns follow, then ``wall_time_s``.
ID_COLUMNS = ("scenario", "controller", "seed", "N")


@dataclass(frozen=True)
class BenchResult:
    """What :func:`run_suite` did.

    Attributes
    ----------
    out : Path
    total : int
        Runs in the grid.
    skipped : int
        Runs already recorded (resume).
    ran : int
        Runs executed now.
    wall_time_s : float
    """

    out: Path
    total: int
    skipped: int
    ran: int
    wall_time_s: float


def _plain(value):
    """JSON-ready scalar (numpy scalars to Python)."""
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def run_one(spec: RunSpec) -> dict:
    """Build the scenario, simulate it, return the record (a JSON-ready dict)."""
    from ..simulation import simulate

    t0 = time.perf_counter()
    c0 = time.process_time()
    scenario = spec.scenario.build(spec.seed)
    result = simulate(scenario, spec.controller.name, **spec.controller.options)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "run_id": spec.run_id,
        "scenario": spec.scenario.label,
        "controller": spec.controller.label,
        "seed": spec.seed,
        "N": scenario.n_robots,
        "metrics": {k: _plain(v) for k, v in result.metrics.items()},
        "wall_time_s": wall,
        "cpu_time_s": cpu,
    }


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _record_path(out: Path, run_id: str) -> Path:
    return out / "runs" / f"{run_id}.json"


def read_records(out: Path, runs: list[RunSpec]) -> list[dict]:
    """Records of ``runs`` found in ``out/runs``, in the order of ``runs``."""
    records = []
    for spec in runs:
        path = _record_path(out, spec.run_id)
        if path.is_file():
            records.append(json.loads(path.read_text(encoding="utf-8")))
    return records


def _cell(value) -> str:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def write_results_csv(records: list[dict], path: Path) -> None:
    """One row per run: ids, every metric key (first-seen order), wall and CPU time."""
    keys: list[str] = []
    for r in records:
        for k in r["metrics"]:
            if k not in keys:
                keys.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*ID_COLUMNS, *keys, "wall_time_s", "cpu_time_s"])
    for r in records:
        w.writerow(
            [
                r["scenario"],
                r["controller"],
                r["seed"],
                r["N"],
                *[_cell(r["metrics"].get(k)) for k in keys],
                _cell(r["wall_time_s"]),
                _cell(r.get("cpu_time_s")),
            ]
        )
    _write_atomic(path, buf.getvalue())


def _ignore_sigint() -> None:
    """Pool initializer: Ctrl-C is handled by the parent; one kernel thread per worker
    (the workers already use every core)."""
    import signal

    from ..threads import set_threads

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    set_threads(1)


def _iter_local(todo: list[RunSpec], workers: int):
    if workers == 1 or len(todo) <= 1:
        for spec in todo:
            yield run_one(spec)
        return
    import multiprocessing

    # spawn: workers must not inherit threads (tqdm, dask) or numba state.
    ctx = multiprocessing.get_context("spawn")
    pool = ctx.Pool(min(workers, len(todo)), initializer=_ignore_sigint)
    finished = False
    try:
        yield from pool.imap_unordered(run_one, todo, chunksize=1)
        finished = True
    finally:
        if finished:
            pool.close()
        else:  # interrupted or failed: stop the runs in flight now, records so far are kept
            pool.terminate()
        pool.join()


def _iter_dask(todo: list[RunSpec], scheduler):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise ValueError("--scheduler needs the optional extra: pip install bvcnav[dask]") from None
    own = not isinstance(scheduler, Client)
    client = Client(scheduler, set_as_default=False) if own else scheduler
    try:
        futures = [
            client.submit(run_one, spec, key=f"bvcnav-run-{spec.run_id}-{os.getpid()}-{time.time_ns()}", pure=False)
            for spec in todo
        ]
        try:
            for fut in as_completed(futures, loop=client.loop):
                yield fut.result()
        finally:
            client.cancel(futures)
    finally:
        if own:
            client.close()


def run_suite(
    suite: Suite,
    out,
    *,
    workers: int | None = None,
    scheduler=None,
    resume: bool = False,
    on_record: Callable[[dict], None] | None = None,
    summary: bool = True,
) -> BenchResult:
    """Run every not-yet-recorded run of ``suite`` and write the results.

    Parameters
    ----------
    suite : Suite
    out : str or Path
        Output directory (created).
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 1 runs in this process).
    scheduler : str or dask.distributed.Client, optional
        A Dask scheduler address (``tcp://host:port``) or client; replaces the local pool.
    resume : bool
        Skip runs already recorded in ``out/runs``. Without it, a directory
        holding records is an error.
    on_record : callable(record), optional
        Called after each record is written (progress bars; tests).
    summary : bool
        Write summary.md and the plots.

    Returns
    -------
    BenchResult
    """
    t0 = time.perf_counter()
    out = Path(out)
    runs = suite.runs()
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {workers!r}")
    runs_dir = out / "runs"
    existing = sorted(runs_dir.glob("*.json")) if runs_dir.is_dir() else []
    if existing and not resume:
        raise ValueError(
            f"--out: {out} already holds {len(existing)} finished runs; "
            f"pass --resume to continue them, or choose another --out"
        )
    runs_dir.mkdir(parents=True, exist_ok=True)
    for stale in runs_dir.glob(".*.tmp"):  # a record half-written when a bench was killed
        stale.unlink(missing_ok=True)
    done = {p.stem for p in existing}
    todo = [spec for spec in runs if spec.run_id not in done]
    # Largest scenarios first, so the slowest runs do not trail at the end of
    # the pool (the records are re-ordered into grid order for results.csv).
    sizes = {spec.scenario.label: spec.scenario.build(spec.seed).n_robots for spec in todo}
    todo.sort(key=lambda spec: -sizes[spec.scenario.label])
    source = _iter_dask(todo, scheduler) if scheduler is not None else _iter_local(todo, workers)
    ran = 0
    try:
        for record in source:
            _write_atomic(_record_path(out, record["run_id"]), json.dumps(record, indent=1) + "\n")
            ran += 1
            if on_record is not None:
                on_record(record)
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    records = read_records(out, runs)
    write_results_csv(records, out / "results.csv")
    if summary:
        from .summary import write_summary

        write_summary(out / "results.csv", out, title=suite.name)
    return BenchResult(out, len(runs), len(runs) - len(todo), ran, time.perf_counter() - t0)
