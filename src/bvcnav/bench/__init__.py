"""Benchmark suites: a TOML grid of scenarios x controllers x seeds, run locally or on Dask.

Entry points::

    suite = load_suite("benchmarks/suites/standard.toml")
    run_suite(suite, "out/bench", workers=2)            # or scheduler="tcp://host:8786"
    bvcnav bench benchmarks/suites/standard.toml --out out/bench [--resume]
"""

from .runner import TIMING_COLUMNS, BenchResult, run_one, run_suite
from .suite import ControllerSpec, RunSpec, ScenarioSpec, Suite, load_suite, suite_from_dict
from .summary import write_summary

__all__ = [
    "Suite",
    "ScenarioSpec",
    "ControllerSpec",
    "RunSpec",
    "load_suite",
    "suite_from_dict",
    "run_suite",
    "run_one",
    "BenchResult",
    "TIMING_COLUMNS",
    "write_summary",
]
