"""Run a suite's grid on a local process pool or a Dask cluster, resumably.

Layout of the output directory ``DIR``::

    DIR/runs/<run-id>.json   one record per finished run (written atomically)
    DIR/results.csv          rebuilt from the records, in grid order
    DIR/summary.md, DIR/*.png  (see :mod:`bvcnav.bench.summary`)

A record is written with a temporary file and ``os.replace`` as soon as its run
finishes, so an interrupted bench loses at most the runs in flight. Each record
holds the SHA-256 of its run's definition (:attr:`RunSpec.definition_hash`);
with ``resume=True`` a run is skipped only when its record exists *and* holds
the current hash, so a run whose suite entry was edited is run again (its
record replaced) rather than reported with stale numbers. Runs are
deterministic given their definition; only the timing columns
(``wall_time_s``, ``cpu_time_s``, ``mean_step_ms``) differ between repetitions.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .suite import RunSpec, Suite

__all__ = [
    "run_one",
    "run_suite",
    "BenchResult",
    "TIMING_COLUMNS",
    "CSV_DECIMALS",
    "read_records",
    "recorded_runs",
    "count_records",
    "write_results_csv",
]

#: Columns that measure time and so differ between otherwise identical runs.
TIMING_COLUMNS = ("wall_time_s", "cpu_time_s", "mean_step_ms")
#: Leading columns of results.csv; metric columns follow, then ``wall_time_s``.
ID_COLUMNS = ("scenario", "controller", "seed", "N")
#: Version of the record layout (2: records carry ``definition_hash``).
RECORD_FORMAT = 2
#: Decimal places of the float columns of results.csv: what the numbers can mean.
#: Distances to 1e-9 m, the tolerance of the collision test (a pair closer than
#: 2 r_s by less than that is not a collision); path lengths to 1e-6 m;
#: makespan to 1e-9 s (a multiple of dt); times to 0.01 ms. Any other float
#: column keeps 10 significant digits (1e-9 relative), which drops the
#: round-off noise of sums (``10.600000000000001``).
CSV_DECIMALS = {
    "makespan_s": 9,
    "min_distance": 9,
    "path_length_total": 6,
    "path_length_ratio": 6,
    "mean_step_ms": 2,
    "wall_time_s": 5,
    "cpu_time_s": 5,
}
_SIGNIFICANT = 10


@dataclass(frozen=True)
class BenchResult:
    """What :func:`run_suite` did.

    Attributes
    ----------
    out : Path
    total : int
        Runs in the grid.
    skipped : int
        Runs already recorded with their current definition (resume).
    ran : int
        Runs executed now.
    rerun : int
        Of ``ran``, runs whose record held another definition (the suite was
        edited since) and was replaced.
    wall_time_s : float
    """

    out: Path
    total: int
    skipped: int
    ran: int
    wall_time_s: float
    rerun: int = 0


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
    from .. import __version__
    from ..simulation import simulate

    t0 = time.perf_counter()
    c0 = time.process_time()
    scenario = spec.scenario.build(spec.seed)
    result = simulate(scenario, spec.controller.name, **spec.controller.options)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "record_format": RECORD_FORMAT,
        "run_id": spec.run_id,
        "definition_hash": spec.definition_hash,
        "definition": spec.definition(),
        "bvcnav_version": __version__,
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


def _current_record(out: Path, spec: RunSpec) -> dict | None:
    """The record of ``spec`` in ``out/runs`` if it exists and holds its current definition."""
    path = _record_path(out, spec.run_id)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # absent, or not a record (ValueError: bad JSON or UTF-8)
        return None
    if not isinstance(record, dict) or record.get("run_id") != spec.run_id:
        return None
    return record if record.get("definition_hash") == spec.definition_hash else None


def recorded_runs(out, runs: list[RunSpec]) -> set[str]:
    """Ids of ``runs`` whose record in ``out/runs`` holds their current definition."""
    out = Path(out)
    return {spec.run_id for spec in runs if _current_record(out, spec) is not None}


def count_records(out) -> int:
    """Number of run records (of any suite or definition) in ``out/runs``."""
    runs_dir = Path(out) / "runs"
    return sum(1 for _ in runs_dir.glob("*.json")) if runs_dir.is_dir() else 0


def read_records(out, runs: list[RunSpec]) -> list[dict]:
    """Current records of ``runs`` found in ``out/runs``: at most one per run, in the order of ``runs``."""
    out = Path(out)
    records = (_current_record(out, spec) for spec in runs)
    return [r for r in records if r is not None]


def _cell(column: str, value) -> str:
    """A results.csv cell: floats rounded to the column's precision (:data:`CSV_DECIMALS`)."""
    if value is None:
        return ""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    if not math.isfinite(value):
        return repr(value)
    if column in CSV_DECIMALS:
        rounded = round(value, CSV_DECIMALS[column])
    else:
        rounded = float(f"{value:.{_SIGNIFICANT}g}")
    return repr(rounded + 0.0)  # + 0.0: no "-0.0"


def write_results_csv(records: list[dict], path: Path) -> None:
    """One row per record: ids, every metric key (first-seen order), wall and CPU time."""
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
                *[_cell(k, r["metrics"].get(k)) for k in keys],
                _cell("wall_time_s", r["wall_time_s"]),
                _cell("cpu_time_s", r.get("cpu_time_s")),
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


def _require_dask() -> None:
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise ValueError("scheduler: a Dask scheduler needs the optional extra: pip install bvcnav[dask]") from None


def _iter_dask(todo: list[RunSpec], scheduler):
    from dask.distributed import Client, as_completed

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


def _check_workers(workers) -> int:
    if workers is None:
        return os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    return workers


def _prepare_out(out: Path, resume: bool) -> None:
    """Create ``out/runs``; refuse a directory holding records unless resuming."""
    n = count_records(out)
    if n and not resume:
        raise ValueError(
            f"out: {out} already holds {n} run records; pass resume=True to continue them, or choose another directory"
        )
    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    for stale in runs_dir.glob(".*.tmp"):  # a record half-written when a bench was killed
        stale.unlink(missing_ok=True)


def _todo(out: Path, runs: list[RunSpec]) -> tuple[list[RunSpec], int]:
    """Runs without a current record, largest scenarios first; and how many of them replace a record.

    Largest first, so the slowest runs do not trail at the end of the pool
    (the records are re-ordered into grid order for results.csv).
    """
    done = recorded_runs(out, runs)
    todo = [spec for spec in runs if spec.run_id not in done]
    stale = sum(_record_path(out, spec.run_id).exists() for spec in todo)
    todo.sort(key=lambda spec: -spec.n_robots)
    return todo, stale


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
    """Run every run of ``suite`` without a current record and write the results.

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
        Skip runs recorded in ``out/runs`` with their current definition; runs
        whose record holds another definition (an edited suite) are run again
        and their records replaced. Without it, a directory holding records is
        an error.
    on_record : callable(record), optional
        Called after each record is written (progress bars; tests).
    summary : bool
        Write summary.md and the plots.

    Returns
    -------
    BenchResult

    Raises
    ------
    ValueError
        For bad ``workers``, or records in ``out`` without ``resume``.
    """
    t0 = time.perf_counter()
    out = Path(out)
    runs = suite.runs()
    workers = _check_workers(workers)
    if scheduler is not None:
        _require_dask()
    _prepare_out(out, resume)
    todo, stale = _todo(out, runs)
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
    write_results_csv(read_records(out, runs), out / "results.csv")
    if summary:
        from .summary import write_summary

        write_summary(out / "results.csv", out, title=suite.name)
    return BenchResult(out, len(runs), len(runs) - len(todo), ran, time.perf_counter() - t0, stale)
