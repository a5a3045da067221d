"""``bvcnav bench SUITE.toml``: run a benchmark suite (registered by :mod:`bvcnav.cli`).

This module does not import :mod:`bvcnav.cli` (which imports it to register the
subcommand): its argument types are its own, and its errors are ``ValueError``
messages naming the flag, which :func:`bvcnav.cli.main` prints as one line with
exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["add_parser"]

_EPILOG = """\
SUITE is a TOML file listing scenarios, controllers and seeds (schema in
docs/bench.md). Every scenario x controller x seed is one run.

Files written to DIR (default out/bench/<suite name>/):
  runs/<run-id>.json  one record per finished run (atomic; used by --resume,
                      which re-runs the runs whose suite entry was edited)
  results.csv         one row per run: scenario, controller, seed, N, metrics, wall time
  summary.md          tables per scenario: success split by cause, distances, timing
  success_vs_n.png  ms_per_step_vs_n.png

Exit status: 0 the grid finished (failing runs are results, not errors),
2 bad input (bad suite file, existing DIR without --resume, missing extra).

examples:
  bvcnav bench benchmarks/suites/small.toml --workers 2
  bvcnav bench benchmarks/suites/standard.toml --out out/std --resume
  bvcnav bench benchmarks/suites/standard.toml --scheduler tcp://10.0.0.5:8786
"""


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _check_flags(args, out: Path) -> None:
    """Errors of flag combinations, named by flag, before anything is written."""
    from .runner import count_records

    if args.scheduler is not None and args.workers is not None:
        raise ValueError("--workers: the Dask cluster sets its own workers; drop --workers when using --scheduler")
    if args.scheduler is not None:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise ValueError("--scheduler: needs the optional extra: pip install bvcnav[dask]") from None
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    n = count_records(out)
    if n and not args.resume:
        raise ValueError(
            f"--out: {out} already holds {n} run records; pass --resume to continue them, or choose another --out"
        )


def _progress(args, suite, out: Path):
    """A tqdm bar over the runs, advanced past those already recorded; None when not wanted."""
    if args.quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    from .runner import recorded_runs

    runs = suite.runs()
    bar = tqdm(total=len(runs), unit="run", file=sys.stderr, dynamic_ncols=True, leave=False, desc=suite.name)
    if args.resume:
        bar.update(len(recorded_runs(out, runs)))
    return bar


def _closing_line(suite, res, out: Path) -> str:
    skipped = f", {res.skipped} already done" if res.skipped else ""
    rerun = f", {res.rerun} re-run because their suite entry changed" if res.rerun else ""
    extra = f"; skipped unregistered optional controllers: {', '.join(suite.skipped)}" if suite.skipped else ""
    return (
        f"bvcnav bench {suite.name}: {res.total} runs ({res.ran} run now{skipped}{rerun}) in {res.wall_time_s:.1f} s"
        f"{extra}\n  {out}/: results.csv summary.md success_vs_n.png ms_per_step_vs_n.png runs/"
    )


def _cmd_bench(args) -> int:
    from .runner import run_suite
    from .suite import load_suite

    suite = load_suite(args.suite)
    out = Path(args.out) if args.out is not None else Path("out") / "bench" / suite.name
    _check_flags(args, out)
    bar = _progress(args, suite, out)

    def on_record(record):
        if bar is not None:
            bar.set_postfix_str(record["run_id"], refresh=False)
            bar.update(1)

    try:
        res = run_suite(
            suite, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, on_record=on_record
        )
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        print(_closing_line(suite, res, out))
    return 0


def add_parser(subparsers) -> None:
    """Register the ``bench`` subcommand on ``subparsers``."""
    p = subparsers.add_parser(
        "bench",
        help="run a benchmark suite (scenarios x controllers x seeds)",
        description="Run every scenario x controller x seed of SUITE and summarise.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("suite", metavar="SUITE.toml", help="benchmark suite file")
    p.add_argument(
        "--workers",
        type=_positive_int,
        metavar="W",
        help="local worker processes (default: number of CPUs; 1 runs in-process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed cluster, e.g. tcp://host:8786 (needs bvcnav[dask])",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default out/bench/<suite name>/)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a bench in DIR: finished runs are kept, runs whose suite entry changed are run again",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing summary line")
    p.set_defaults(func=_cmd_bench)
