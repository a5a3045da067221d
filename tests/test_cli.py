"""End-to-end tests of the ``bvcnav`` command line (Agg backend, temporary directories)."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import types

import numpy as np
import pytest
from PIL import Image

import bvcnav
from bvcnav import cli
from bvcnav.cli import main, parse_option

FILES = ("metrics.json", "trajectory.npz", "trajectory.csv", "snapshots.png", "final.png", "animation.gif")


@pytest.fixture(autouse=True)
def _agg(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")


@pytest.fixture(scope="module")
def intersection_run(tmp_path_factory):
    """One full ``bvcnav run intersection`` shared by the read-only tests."""
    out = tmp_path_factory.mktemp("run") / "intersection"
    rc = main(["run", "intersection", "--out", str(out), "--quiet"])
    return rc, out


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("bvcnav: error: ")
    assert "Traceback" not in err
    return lines[0]


def test_run_intersection_succeeds_and_writes_every_file(intersection_run):
    rc, out = intersection_run
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)  # no temporary files left behind

    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] is True
    assert metrics["min_distance"] >= 0.4  # 2 r_s: no pair ever closer
    assert metrics["collisions"] == 0
    assert metrics["status_counts"] == {"reached": 3, "deadlock": 0, "timeout": 0, "removed": 0}
    assert metrics["scenario"] == "intersection" and metrics["controller"] == "geometric"
    assert metrics["bvcnav_version"] == bvcnav.__version__

    steps = metrics["steps"]
    with np.load(out / "trajectory.npz") as data:
        positions = data["positions"]
        assert positions.shape == (steps + 1, 3, 2)
        assert list(data["status"]) == ["reached"] * 3
        np.testing.assert_allclose(positions[0], data["starts"])
        # every robot ends within goal_tolerance of its goal
        assert np.all(np.linalg.norm(positions[-1] - data["goals"], axis=1) <= float(data["goal_tolerance"]))
        assert "workspace" in data.files and "center_position" in data.files

    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "step,t,robot,x,y"
    assert len(lines) - 1 == (steps + 1) * 3
    table = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 3:].reshape(steps + 1, 3, 2), positions, atol=1e-8)
    np.testing.assert_allclose(table[:, 1], table[:, 0] * 0.2)

    for name in ("snapshots.png", "final.png"):
        with Image.open(out / name) as im:
            assert im.format == "PNG" and im.width > 400 and im.height > 400
    with Image.open(out / "snapshots.png") as im:
        assert im.width > 2.5 * im.height  # three panels side by side
    with Image.open(out / "animation.gif") as im:
        assert im.format == "GIF" and im.n_frames > 1
        assert im.n_frames <= 150


def test_summary_reports_status_min_distance_and_files(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "random", "--n", "5", "--seed", "1", "--no-gif", "--out", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "reached 5, deadlock 0, timeout 0" in stdout
    assert "2*r_s = 0.4000 m" in stdout and "[ok]" in stdout
    assert "makespan" in stdout and str(out) in stdout
    assert len(stdout.splitlines()) <= 24  # one screen


def test_timeout_exits_1_and_still_writes_results(tmp_path):
    out = tmp_path / "short"
    assert main(["run", "intersection", "--max-steps", "5", "--no-gif", "--quiet", "--out", str(out)]) == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] is False
    assert metrics["status_counts"]["timeout"] == 3
    assert metrics["makespan_s"] is None
    with np.load(out / "trajectory.npz") as data:
        assert data["positions"].shape == (6, 3, 2)
        assert list(data["status"]) == ["timeout"] * 3
    assert (out / "snapshots.png").exists() and not (out / "animation.gif").exists()


BAD_ROBOT = """\
name = "bad"
[[robots]]
start = [0.0, 0.0, 1.0]
goal = [1.0, 0.0]
"""


def test_bad_toml_is_one_line_naming_the_field_and_writes_nothing(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BAD_ROBOT)
    out = tmp_path / "never"
    proc = subprocess.run(
        [sys.executable, "-m", "bvcnav.cli", "run", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["bvcnav: error: robots[0].start: expected 2 numbers, got 3"]
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert not out.exists()


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", "no_such_scenario"], "SCENARIO: 'no_such_scenario' is neither a built-in"),
        (["run", "intersection", "--controller", "nope"], "controller: unknown controller 'nope'"),
        (["run", "intersection", "--option", "bogus=1"], "unknown option 'bogus'"),
        (["run", "intersection", "--option", "bogus"], "--option 'bogus': expected KEY=VALUE"),
        (["run", "intersection", "--n", "5"], "--n: the intersection scenario is fixed"),
        (["run", "random", "--n", "0"], "argument --n: expected an integer in [1, 1,000,000], got 0"),
        (["run", "random", "--frobnicate"], "unrecognized arguments: --frobnicate"),
        (["run", "random", "--threads", "0"], "argument --threads: expected an integer in [1, 4,096], got 0"),
        (["run", "missing.toml"], "missing.toml: cannot read scenario file"),
        (["run", "intersection", "--deadlock", "bogus=1"], "--deadlock bogus: unknown navigation option"),
        (["run", "intersection", "--deadlock", "give_way"], "--deadlock 'give_way': expected KEY=VALUE"),
        (["run", "intersection", "--deadlock", "give_way=3"], "deadlock.give_way: expected true or false, got 3"),
        (["run", "intersection", "--deadlock", "stall_steps=nan"], "--deadlock stall_steps: expected a finite"),
        (["run", "sphere", "--deadlock", "give_way=false"], "--deadlock: applies to 2D scenarios"),
        (["render", "nowhere"], "no such file"),
        ([], "required: COMMAND"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys, args, expected):
    monkeypatch.chdir(tmp_path)  # default --out would be ./out/<name>
    assert main(args) == 2
    assert expected in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_render_recreates_the_pictures_from_the_npz(intersection_run, tmp_path, capsys):
    _, original = intersection_run
    out = tmp_path / "copy"
    shutil.copytree(original, out)
    metrics_before = (out / "metrics.json").read_bytes()
    sizes = {}
    for name in ("snapshots.png", "final.png", "animation.gif"):
        with Image.open(out / name) as im:
            sizes[name] = (im.size, getattr(im, "n_frames", 1))
        (out / name).unlink()
    assert main(["render", str(out)]) == 0
    assert "animation.gif" in capsys.readouterr().out
    for name, (size, frames) in sizes.items():
        with Image.open(out / name) as im:
            assert (im.size, getattr(im, "n_frames", 1)) == (size, frames)
    assert (out / "metrics.json").read_bytes() == metrics_before  # render never touches results


def test_incomplete_run_leaves_no_metrics_json(tmp_path, monkeypatch):
    """metrics.json is written last: a run that dies while drawing leaves none (and no temp files)."""
    import bvcnav.viz

    def broken(*args, **kwargs):
        raise RuntimeError("disk full while drawing")

    monkeypatch.setattr(bvcnav.viz, "animate", broken)
    out = tmp_path / "r"
    with pytest.raises(RuntimeError):
        main(["run", "random", "--n", "3", "--quiet", "--out", str(out)])
    names = sorted(p.name for p in out.iterdir())
    assert "metrics.json" not in names
    assert not any(".tmp" in n for n in names)


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"bvcnav {bvcnav.__version__}"
    for args in ([], ["run"], ["render"]):
        assert main([*args, "--help"]) == 0
        text = capsys.readouterr().out
        assert "examples:" in text and "bvcnav" in text
    assert main(["run", "--help"]) == 0
    assert "--option KEY=VALUE" in capsys.readouterr().out


def test_seed_and_n_select_the_builtin(tmp_path):
    runs = {}
    for seed in (1, 1, 2):
        out = tmp_path / f"s{seed}_{len(runs)}"
        assert main(["run", "random", "--n", "5", "--seed", str(seed), "--no-gif", "--quiet", "--out", str(out)]) == 0
        with np.load(out / "trajectory.npz") as data:
            runs[len(runs)] = data["starts"]
    assert runs[0].shape == (5, 2)
    np.testing.assert_array_equal(runs[0], runs[1])  # same seed, same scenario
    assert not np.allclose(runs[0], runs[2])


def test_circle_radius_scales_above_100_robots():
    ns = argparse.Namespace(scenario="circle", n=200, seed=None, max_steps=None)
    sc = cli._scenario(ns)
    np.testing.assert_allclose(np.linalg.norm(sc.goals, axis=1), 40.0)
    ns.n = 30
    np.testing.assert_allclose(np.linalg.norm(cli._scenario(ns).goals, axis=1), 20.0)


def test_parse_option_reads_toml_and_json_literals():
    assert parse_option("horizon=10") == ("horizon", 10)
    assert parse_option("weight = 0.5") == ("weight", 0.5)
    assert parse_option("warm=true") == ("warm", True)
    assert parse_option('mode="fast"') == ("mode", "fast")
    assert parse_option("gains=[1, 2.5]") == ("gains", [1, 2.5])
    assert parse_option('table={"a": 1}') == ("table", {"a": 1})
    with pytest.raises(ValueError, match="TOML/JSON literal"):
        parse_option("mode=fast")


def test_bench_subcommand_hook_dispatches_to_its_func(monkeypatch, capsys):
    """A ``bvcnav.bench.cli.add_parser`` is registered and its ``func`` is called by main."""
    calls = []

    def add_parser(sub):
        p = sub.add_parser("bench", help="benchmarks")
        p.add_argument("--fail", action="store_true")

        def func(args):
            if args.fail:
                raise ValueError("suite: unknown suite 'x'")
            calls.append(args)
            return 0

        p.set_defaults(func=func)

    package = types.ModuleType("bvcnav.bench")
    package.__path__ = []
    module = types.ModuleType("bvcnav.bench.cli")
    module.add_parser = add_parser
    monkeypatch.setitem(sys.modules, "bvcnav.bench", package)
    monkeypatch.setitem(sys.modules, "bvcnav.bench.cli", module)
    assert main(["bench"]) == 0 and len(calls) == 1
    assert main(["bench", "--fail"]) == 2
    assert _error_line(capsys) == "bvcnav: error: suite: unknown suite 'x'"


def test_threads_option_runs_serially_and_gives_the_same_run(tmp_path):
    """--threads 1 and the default give identical trajectories (threads never change results)."""
    import json

    import numba
    import numpy as np

    from bvcnav import threads

    runs = []
    for extra in (["--threads", "1"], []):
        out = tmp_path / str(len(runs))
        assert main(
            ["run", "random", "--n", "2100", "--max-steps", "3", "--no-gif", "--quiet", "--out", str(out), *extra]
        ) in (0, 1)
        runs.append(np.load(out / "trajectory.npz")["positions"])
    assert np.array_equal(runs[0], runs[1])
    assert runs[0].shape[0] == 4 and not np.array_equal(runs[0][0], runs[0][-1])  # robots moved
    metrics = json.loads((tmp_path / "0" / "metrics.json").read_text())
    assert metrics["collisions"] == 0
    if numba.config.NUMBA_NUM_THREADS > 1:
        assert threads.use_threads(threads.PARALLEL_MIN_N)  # restored after the serial run


def test_deadlock_option_reaches_the_navigation_layer(tmp_path):
    # --deadlock sets bvcnav.DeadlockOptions of the run: without the right offset the
    # 20-robot random crowd still succeeds safely, in a different number of steps (39 vs 44).
    runs = {}
    for label, extra in (("default", []), ("no_offset", ["--deadlock", "right_offset=false"])):
        out = tmp_path / label
        args = ["run", "random", "--n", "20", "--no-gif", "--quiet", "--out", str(out), *extra]
        assert main(args) == 0
        runs[label] = json.loads((out / "metrics.json").read_text())
    for m in runs.values():
        assert m["success"] and m["collisions"] == 0 and m["min_distance"] >= 0.4 - 1e-9
    assert runs["no_offset"]["steps"] != runs["default"]["steps"]
