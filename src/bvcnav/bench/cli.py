"""``bvcnav bench SUITE.toml``: run a benchmark suite (registered by :mod:`bvcnav.cli`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cli import _positive_int

__all__ = ["add_parser"]

_EPILOG = """\
SUITE is a TOML file listing scenarios, controllers and seeds (schema in
docs/bench.md). Every scenario x controller x seed is one run.

Files written to DIR (default out/bench/<suite name>/):
  runs/<run-id>.json  one record per finished run (atomic; used by --resume)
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


def _cmd_bench(args) -> int:
    from .runner import run_suite
    from .suite import load_suite

    suite = load_suite(args.suite)
    if args.scheduler is not None and args.workers is not None:
        raise ValueError("--workers: the Dask cluster sets its own workers; drop --workers when using --scheduler")
    if any(c.name.startswith("orca") for c in suite.controllers):
        try:
            import pyrvo  # noqa: F401
        except ImportError:
            raise ValueError("controller 'orca' needs the optional extra: pip install bvcnav[orca]") from None
    out = Path(args.out) if args.out is not None else Path("out") / "bench" / suite.name
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    runs = suite.runs()
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(runs), unit="run", file=sys.stderr, dynamic_ncols=True, leave=False, desc=suite.name)

    def on_record(record):
        if bar is not None:
            bar.set_postfix_str(record["run_id"], refresh=False)
            bar.update(1)

    try:
        if bar is not None and args.resume:
            done = sum((out / "runs" / f"{r.run_id}.json").is_file() for r in runs)
            bar.update(done)
        res = run_suite(
            suite, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, on_record=on_record
        )
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        skipped = f", {res.skipped} already done" if res.skipped else ""
        extra = f"; skipped unregistered optional controllers: {', '.join(suite.skipped)}" if suite.skipped else ""
        print(
            f"bvcnav bench {suite.name}: {res.total} runs ({res.ran} run now{skipped}) in {res.wall_time_s:.1f} s"
            f"{extra}\n  {out}/: results.csv summary.md success_vs_n.png ms_per_step_vs_n.png runs/"
        )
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
    p.add_argument("--resume", action="store_true", help="continue an interrupted bench in DIR; finished runs are kept")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing summary line")
    p.set_defaults(func=_cmd_bench)
