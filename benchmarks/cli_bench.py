"""Wall time of the ``bvcnav`` command line: quick answers and ``bvcnav run circle`` split by job.

Usage::

    PYTHONPATH=src python benchmarks/cli_bench.py            # both parts, median of 3 / 7
    PYTHONPATH=src python benchmarks/cli_bench.py --quick    # only the quick answers

Quick answers (median of 7 fresh processes): ``--version``, ``--help``, a bad
flag, a bad scenario file; the target is < 0.5 s each. ``bvcnav run circle``
(median of 3, warm caches: one unmeasured run first) is split into simulate /
snapshots.png / final.png / animation.gif as printed by the run's summary, plus
the process wall time (interpreter start, imports, files). Prints Markdown tables.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BAD_SCENARIO = 'name = "bad"\n[[robots]]\nstart = [0.0, 0.0, 1.0]\ngoal = [1.0, 0.0]\n'
_SPLIT = re.compile(r"wall time\s+([\d.]+) s \((.*)\)")


def _env() -> dict[str, str]:
    """This environment with PYTHONPATH made absolute (the runs happen in a temporary directory)."""
    paths = [str(Path(p).resolve()) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": os.pathsep.join(paths)}


def _wall(argv: list[str], cwd: str) -> tuple[float, str]:
    env = _env()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "bvcnav", *argv], capture_output=True, text=True, cwd=cwd, env=env)
    return time.perf_counter() - t0, proc.stdout


def quick_answers(repeats: int = 7) -> dict[str, float]:
    """Median seconds of each quick answer (fresh interpreter each time)."""
    with tempfile.TemporaryDirectory() as work:
        bad = Path(work) / "bad.toml"
        bad.write_text(BAD_SCENARIO)
        cases = {
            "bvcnav --version": ["--version"],
            "bvcnav run --help": ["run", "--help"],
            "bvcnav run random --n 0": ["run", "random", "--n", "0"],
            "bvcnav run bad.toml": ["run", str(bad)],
        }
        return {name: statistics.median(_wall(argv, work)[0] for _ in range(repeats)) for name, argv in cases.items()}


def circle_split(repeats: int = 3, extra: list[str] | None = None) -> dict[str, float]:
    """Median seconds of ``bvcnav run circle``: process wall, simulate, each picture."""
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as work:
        argv = ["run", "circle", "--out", "c", *(extra or [])]
        _wall(argv, work)  # warm numba / font caches
        for _ in range(repeats):
            wall, out = _wall(argv, work)
            match = _SPLIT.search(out)
            if match is None:
                raise RuntimeError(f"no timing line in the summary:\n{out}")
            row = {"process wall": wall, "run (summary)": float(match[1])}
            for part in match[2].replace("rendering: ", "").replace(";", ",").split(", "):
                name, seconds, _ = part.split()
                row[name] = float(seconds)
            rows.append(row)
        size = (Path(work) / "c" / "animation.gif").stat().st_size if "--no-gif" not in argv else 0
    median = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    median["animation.gif MB"] = size / 1e6
    return median


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the quick answers")
    args = parser.parse_args()
    print("| command | median wall time |\n|---|---|")
    for name, seconds in quick_answers().items():
        print(f"| `{name}` | {seconds:.3f} s |")
    if not args.quick:
        print("\n| `bvcnav run circle` | median of 3 |\n|---|---|")
        for name, value in circle_split().items():
            unit = "" if name.endswith("MB") else " s"
            print(f"| {name} | {value:.2f}{unit} |")


if __name__ == "__main__":
    main()
