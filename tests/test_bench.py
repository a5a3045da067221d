"""Benchmark suites: parsing, local vs Dask runs, resume after interruption, CLI errors."""

import csv
import json
import textwrap
from pathlib import Path

import pytest

from bvcnav import ScenarioError
from bvcnav.bench import TIMING_COLUMNS, load_suite, run_suite, suite_from_dict
from bvcnav.cli import main

SMALL = Path(__file__).resolve().parents[1] / "benchmarks" / "suites" / "small.toml"


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def small_suite():
    return load_suite(SMALL)


@pytest.fixture(scope="module")
def reference(small_suite, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    res = run_suite(small_suite, out, workers=1)
    assert (res.total, res.ran, res.skipped) == (8, 8, 0)
    return out


def test_small_suite_results(reference):
    rows = _rows(reference / "results.csv")
    assert len(rows) == 8
    assert [(r["scenario"], r["controller"], r["seed"]) for r in rows][:3] == [
        ("circle6", "geometric", "0"),
        ("circle6", "geometric", "1"),
        ("circle6", "straight", "0"),
    ]
    with open(reference / "results.csv") as f:
        header = next(csv.reader(f))
    assert header[:4] == ["scenario", "controller", "seed", "N"] and header[-2:] == ["wall_time_s", "cpu_time_s"]
    for key in ("success", "collisions", "min_distance", "mean_step_ms", "deadlocked"):
        assert key in header
    # The checks are real: geometric never collides, straight does on the circle.
    geo = [r for r in rows if r["controller"] == "geometric"]
    assert all(int(r["collisions"]) == 0 and float(r["min_distance"]) >= 0.4 - 1e-9 for r in geo)
    assert any(int(r["collisions"]) > 0 for r in rows if r["controller"] == "straight")
    summary = (reference / "summary.md").read_text()
    assert "## circle6" in summary and "## random8" in summary and "| straight |" in summary
    assert (reference / "success_vs_n.png").stat().st_size > 1000
    assert (reference / "ms_per_step_vs_n.png").stat().st_size > 1000


def test_local_pool_matches_in_process(small_suite, reference, tmp_path):
    run_suite(small_suite, tmp_path, workers=2, summary=False)
    assert _rows(tmp_path / "results.csv") == _rows(reference / "results.csv")


def test_dask_matches_local(small_suite, reference, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1", protocol="tcp", dashboard_address=":0"
    ) as cluster:
        res = run_suite(small_suite, tmp_path, scheduler=cluster.scheduler_address, summary=False)
    assert res.ran == 8
    assert _rows(tmp_path / "results.csv") == _rows(reference / "results.csv")


class _Interrupt(Exception):
    pass


def test_interrupted_bench_resumes_without_rerunning(small_suite, reference, tmp_path):
    finished = []

    def crash_after_three(record):
        finished.append(record["run_id"])
        if len(finished) == 3:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        run_suite(small_suite, tmp_path, workers=1, on_record=crash_after_three)
    assert len(list((tmp_path / "runs").glob("*.json"))) == 3
    assert not list((tmp_path / "runs").glob(".*tmp"))  # no half-written records
    with pytest.raises(ValueError, match=r"^out: .* pass resume=True") as err:
        run_suite(small_suite, tmp_path, workers=1)
    assert "--" not in str(err.value)  # the library names its parameters, not CLI flags
    again = []
    res = run_suite(small_suite, tmp_path, workers=1, resume=True, on_record=lambda r: again.append(r["run_id"]))
    assert (res.skipped, res.ran) == (3, 5)
    assert not set(again) & set(finished)  # nothing finished was re-run
    assert _rows(tmp_path / "results.csv") == _rows(reference / "results.csv")
    # The three records kept from before the crash are still the originals.
    for run_id in finished:
        assert json.loads((tmp_path / "runs" / f"{run_id}.json").read_text())["run_id"] == run_id


def test_killed_bench_process_resumes(small_suite, reference, tmp_path):
    """SIGKILL a real `bvcnav bench` mid-way; --resume completes it identically."""
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bvcnav.cli", "bench", str(SMALL), "--workers", "1", "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and len(list((out / "runs").glob("*.json"))) < 2:
            time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait()
    kept = {p.name for p in (out / "runs").glob("*.json")}
    assert 2 <= len(kept) < 8, "the bench finished before it was killed: nothing was tested"
    res = run_suite(small_suite, out, workers=1, resume=True, summary=False)
    assert res.ran == 8 - len(kept)
    assert _rows(out / "results.csv") == _rows(reference / "results.csv")


BAD = [
    (
        'name = "x"\nbogus = 1\n[[scenarios]]\nbuiltin = "intersection"\n[[controllers]]\nname = "geometric"\n',
        "bogus: unknown key",
    ),
    (
        'name = "x"\n[[scenarios]]\nbuiltin = "circle"\nparams = { m = 3 }\n[[controllers]]\nname = "geometric"\n',
        "scenarios[0].params.m: unknown parameter",
    ),
    (
        'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n[[controllers]]\nname = "nope"\n',
        "controllers[0].name: unknown controller 'nope'",
    ),
    (
        'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n[[controllers]]\nname = "cbf"\noptions = { gama = 1 }\n',
        "controllers[0].options.gama: unknown option (valid options: ",
    ),
    (
        'name = "x"\nseeds = [1, "a"]\n[[scenarios]]\nbuiltin = "random"\n[[controllers]]\nname = "geometric"\n',
        "seeds[1]: expected an integer",
    ),
    ('name = "x"\n[[scenarios]]\nfile = "missing.toml"\n[[controllers]]\nname = "geometric"\n', "scenarios[0].file:"),
    (
        'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n[[controllers]]\nname = "geometric"\n'
        '[[controllers]]\nname = "geometric"\n',
        "controllers[1].label: duplicate label",
    ),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_suite_is_one_line_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["bench", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("bvcnav: error: ")
    assert message in err
    assert not (tmp_path / "out").exists()  # nothing written


def test_optional_controller_is_skipped():
    suite = suite_from_dict(
        {
            "name": "x",
            "scenarios": [{"builtin": "intersection"}],
            "controllers": [{"name": "geometric"}, {"name": "future", "optional": True}],
        }
    )
    assert [c.label for c in suite.controllers] == ["geometric"] and suite.skipped == ("future",)
    with pytest.raises(ScenarioError, match="deterministic"):
        suite_from_dict(
            {
                "name": "x",
                "scenarios": [{"builtin": "intersection", "seeds": [1]}],
                "controllers": [{"name": "geometric"}],
            }
        )


def test_only_restricts_a_controller_to_some_scenarios():
    suite = suite_from_dict(
        {
            "name": "x",
            "seeds": [0, 1],
            "scenarios": [{"builtin": "intersection"}, {"builtin": "random", "params": {"n": 4}}],
            "controllers": [{"name": "geometric"}, {"name": "apf", "only": ["intersection"]}],
        }
    )
    assert [r.run_id for r in suite.runs()] == [
        "intersection__geometric__s0",
        "intersection__apf__s0",
        "random__geometric__s0",
        "random__geometric__s1",
    ]
    with pytest.raises(ScenarioError, match=r"controllers\[1\].only\[0\]: no scenario labelled 'nope'"):
        suite_from_dict(
            {
                "name": "x",
                "scenarios": [{"builtin": "intersection"}],
                "controllers": [{"name": "geometric"}, {"name": "apf", "only": ["nope"]}],
            }
        )


def test_cli_bench_end_to_end(tmp_path, capsys):
    suite = tmp_path / "tiny.toml"
    suite.write_text(
        textwrap.dedent("""
        name = "tiny"
        max_steps = 20
        [[scenarios]]
        builtin = "intersection"
        [[controllers]]
        name = "straight+shield"
    """)
    )
    out = tmp_path / "out"
    assert main(["bench", str(suite), "--out", str(out), "--workers", "1"]) == 0
    assert "1 runs (1 run now)" in capsys.readouterr().out
    assert main(["bench", str(suite), "--out", str(out), "--workers", "1"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["bench", str(suite), "--out", str(out), "--resume", "--quiet"]) == 0
    assert len(_rows(out / "results.csv")) == 1
