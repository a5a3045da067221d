"""The command line on bad input: exit status, one error line naming the field, nothing written.

Also: the safety-violation exit status, output paths that stay inside ``--out`` /
``out/``, files the run did not write left alone, stale temporaries, silenced
solver output, the progress bar, and the lazy imports behind a fast ``--version``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import cli
from bvcnav.cli import EXIT_UNSAFE, main

DATA = Path(__file__).parent / "data"
SRC = Path(cli.__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _agg(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("bvcnav: error: ")
    assert "Traceback" not in err
    return lines[0]


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _write(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


TWO_ROBOTS = "[[robots]]\nstart = [-1.0, 0.0]\ngoal = [1.0, 0.0]\n[[robots]]\nstart = [1.0, 0.0]\ngoal = [-1.0, 0.0]\n"


# --------------------------------------------------------------------- bad input: exit 2, nothing written


@pytest.mark.parametrize(
    "args, field",
    [
        (["run", "random", "--seed", "-1"], "--seed"),
        (["run", "random", "--n", "99999999999999999999"], "--n"),
        (["run", "random", "--max-steps", "0"], "--max-steps"),
        (["run", "intersection", "--out", ""], "--out"),
        (["run", "intersection", "--controller", "apf", "--option", "repulsion=nan"], "--option repulsion"),
        (["run", "intersection", "--controller", "apf", "--option", "gains=[1, inf]"], "--option gains"),
        (["run", "intersection", "--controller", "mpc", "--option", "horizon={a=1}"], "--option horizon"),
        (["run", "intersection", "--option", "x=" + "[" * 5000], "--option x"),
        (["run", "circle", "--n", "1000000", "--max-steps", "1000000"], "--max-steps"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(tmp_path, monkeypatch, capsys, args, field):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert field in _error_line(capsys)
    assert _files(tmp_path) == []


def test_run_exits_2_for_a_scenario_with_an_overflowing_duration(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path / "dt.toml", 'name = "d"\ndt = 1e308\n' + TWO_ROBOTS)
    assert main(["run", str(path)]) == 2
    assert "dt: " in _error_line(capsys)
    assert _files(tmp_path) == ["dt.toml"]


def test_non_utf8_scenario_file_is_named(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path / "latin1.toml", b'name = "caf\xe9"\n')
    assert main(["run", str(path)]) == 2
    line = _error_line(capsys)
    assert "latin1.toml" in line and "UTF-8" in line


def test_repro_duplicate_starts_exit_2_naming_a_robot(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(DATA / "cli_dupstart0.toml")]) == 2
    assert re.search(r"robots\[\d\]", _error_line(capsys))
    assert _files(tmp_path) == []


def test_out_that_is_a_file_or_unwritable_exits_2(tmp_path, capsys):
    blocker = _write(tmp_path / "file", "x")
    assert main(["run", "intersection", "--out", str(blocker / "sub")]) == 2
    assert "--out" in _error_line(capsys)
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions
            pytest.skip("running as root")
        assert main(["run", "intersection", "--out", str(locked / "o")]) == 2
        assert "not writable" in _error_line(capsys)
    finally:
        locked.chmod(0o700)


# --------------------------------------------------------------------- bvcnav render on damaged files


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("saved") / "run"
    assert main(["run", "intersection", "--max-steps", "20", "--no-gif", "--quiet", "--out", str(out)]) == 1
    return out


def _damaged(kind: str, original: bytes, tmp: Path) -> bytes:
    if kind == "empty":
        return b""
    if kind == "truncated":
        return original[: len(original) // 2]
    if kind == "bit-flipped":
        data = bytearray(original)
        for k in range(len(data) // 3, len(data) // 3 + 64):
            data[k] ^= 0xFF
        return bytes(data)
    if kind == "npy":
        np.save(tmp / "x.npy", np.zeros(3))
        return (tmp / "x.npy").read_bytes()
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["empty", "truncated", "bit-flipped", "npy"])
def test_render_of_a_damaged_npz_exits_2_naming_the_file(saved_run, tmp_path, capsys, kind):
    target = tmp_path / "d"
    target.mkdir()
    (target / "trajectory.npz").write_bytes(_damaged(kind, (saved_run / "trajectory.npz").read_bytes(), tmp_path))
    assert main(["render", str(target), "--quiet"]) == 2
    assert "trajectory.npz" in _error_line(capsys)
    assert _files(target) == ["trajectory.npz"]


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda d: d.pop("positions"), "positions"),
        (lambda d: d.update(positions=np.array("text")), "positions"),
        (lambda d: d.update(dt=np.array(["a", "b"])), "dt"),
        (lambda d: d.update(status=np.array(["flying"] * 3)), "status"),
        (lambda d: d.update(metrics=np.str_("{not json")), "metrics"),
        (lambda d: d.update(starts=np.zeros((3, 3))), "starts"),
    ],
)
def test_render_of_npz_with_missing_or_mistyped_keys_exits_2_naming_the_key(saved_run, tmp_path, capsys, edit, key):
    with np.load(saved_run / "trajectory.npz") as data:
        arrays = {k: data[k] for k in data.files}
    edit(arrays)
    target = tmp_path / "d"
    target.mkdir()
    np.savez(target / "trajectory.npz", **arrays)
    assert main(["render", str(target), "--quiet"]) == 2
    assert key in _error_line(capsys)
    assert _files(target) == ["trajectory.npz"]


# --------------------------------------------------------------------- safety violations: exit 3


def test_a_run_with_collisions_exits_3_and_keeps_its_files(tmp_path, capsys):
    """Head-on robots driven straight at each other collide: never exit 0."""
    path = _write(tmp_path / "head_on.toml", 'name = "head_on"\n' + TWO_ROBOTS)
    out = tmp_path / "o"
    assert main(["run", str(path), "--controller", "straight", "--no-gif", "--out", str(out)]) == EXIT_UNSAFE
    assert "SAFETY VIOLATED" in capsys.readouterr().out
    assert (out / "metrics.json").exists()


# --------------------------------------------------------------------- output paths and files not ours


def test_scenario_name_cannot_escape_the_out_directory(tmp_path, monkeypatch):
    """The repro ``name = "../../escaped"`` writes into out/escaped/, never above."""
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    assert main(["run", str(DATA / "cli_trav.toml"), "--no-gif", "--quiet"]) == 0
    assert (work / "out" / "escaped" / "metrics.json").exists()
    assert sorted(p.name for p in tmp_path.rglob("*") if "out" not in p.parts) == ["a", "b"]


@pytest.mark.parametrize("name", ["\\u0000x", "a" * 10000])
def test_unprintable_or_huge_names_exit_2_before_simulating(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path / "s.toml", f'name = "{name}"\n' + TWO_ROBOTS)
    assert main(["run", str(path), "--no-gif", "--quiet"]) == 2
    assert _error_line(capsys).startswith("bvcnav: error: name:")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["/abs/path", "..", "a b\\\\c", " lead", "caf\u00e9 / 10"])
def test_any_scenario_name_maps_to_one_safe_directory(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    path = _write(tmp_path / "s.toml", f'name = "{name}"\n' + TWO_ROBOTS)
    assert main(["run", str(path), "--no-gif", "--quiet", "--max-steps", "3"]) in (0, 1)
    (made,) = (tmp_path / "out").iterdir()
    assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", made.name)
    assert (made / "metrics.json").exists()


def test_no_gif_never_deletes_an_animation_it_did_not_write(saved_run, tmp_path, capsys):
    out = tmp_path / "copy"
    shutil.copytree(saved_run, out)
    (out / "animation.gif").write_bytes(b"GIF89a not ours")
    assert main(["render", str(out), "--no-gif", "--quiet"]) == 0
    assert main(["run", "intersection", "--max-steps", "5", "--no-gif", "--out", str(out)]) == 1
    assert (out / "animation.gif").read_bytes() == b"GIF89a not ours"
    assert "animation.gif is from an earlier run" in capsys.readouterr().out


def test_stale_temporaries_of_dead_processes_are_removed(saved_run, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(saved_run, out)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = [out / f".snapshots.tmp{dead.pid}.png", out / f".trajectory.tmp{dead.pid}.npz"]
    kept = [out / f".final.tmp{os.getppid()}.png", out / ".notes.tmp1.txt", out / "mine.tmp.png"]
    for p in stale + kept:
        p.write_bytes(b"x")
    assert main(["run", "intersection", "--max-steps", "5", "--no-gif", "--quiet", "--out", str(out)]) == 1
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in kept)


def test_failed_rename_leaves_no_temporary(tmp_path, monkeypatch):
    from bvcnav.io import atomic_path

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied", str(dst))

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(PermissionError), atomic_path(tmp_path / "a.png") as tmp:
        tmp.write_bytes(b"x")
    assert list(tmp_path.iterdir()) == []


def test_failure_while_drawing_leaves_no_metrics_and_no_temporaries(tmp_path, monkeypatch):
    import bvcnav.viz

    def broken(*args, **kwargs):
        raise RuntimeError("disk full while drawing")

    monkeypatch.setattr(bvcnav.viz, "animate", broken)
    out = tmp_path / "r"
    with pytest.raises(RuntimeError):
        main(["run", "random", "--n", "3", "--quiet", "--out", str(out)])
    names = sorted(p.name for p in out.iterdir())
    assert "metrics.json" not in names and not any(".tmp" in n for n in names)


# --------------------------------------------------------------------- output: quiet, progress


def test_quiet_silences_output_that_controllers_print_on_file_descriptor_1(tmp_path, monkeypatch, capfd):
    from bvcnav.controllers import _REGISTRY, make_controller, register_controller

    def noisy():
        inner = make_controller("geometric")
        step = inner.step

        def loud_step(inp):
            os.write(1, b"Polishing not needed\n")  # as OSQP's C code does
            return step(inp)

        inner.step = loud_step
        return inner

    register_controller("noisy_test", noisy)
    try:
        out = tmp_path / "o"
        assert (
            main(["run", "intersection", "--controller", "noisy_test", "--quiet", "--no-gif", "--out", str(out)]) == 0
        )
    finally:
        _REGISTRY.pop("noisy_test")
    captured = capfd.readouterr()
    assert captured.out == "" and captured.err == ""


def test_progress_bar_counts_arrived_robots(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli._Progress, "DELAY", 0.0)
    plan = cli._RunPlan(
        scenario=cli._scenario(_args(scenario="intersection")),
        controller_name="geometric",
        controller=cli._checked_controller("geometric", {}, cli._scenario(_args(scenario="intersection"))),
        options={},
        out=tmp_path,
    )
    result = cli._simulate(plan, None, show_progress=True, quiet=False)
    err = capsys.readouterr().err
    assert "arrived" in err and "/3 robots" in err and f"step {result.steps}/" in err
    assert "3/3 robots" in err  # the last update: everyone home


def test_zero_column_terminal_gets_a_usable_width(monkeypatch):
    monkeypatch.setattr(os, "get_terminal_size", lambda fd=None: os.terminal_size((0, 0)))
    assert cli._terminal_columns() == 80


def _args(**kw):
    import argparse

    defaults = dict(scenario="intersection", n=None, seed=None, max_steps=None)
    return argparse.Namespace(**{**defaults, **kw})


# --------------------------------------------------------------------- lazy imports, help, lists in sync


def test_version_help_and_usage_errors_import_no_heavy_module():
    code = (
        "import sys, contextlib, io\n"
        "from bvcnav.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):\n"
        "    codes = [main(a) for a in (['--version'], ['--help'], ['run', '--help'], ['run', 'x', '--n', '0'],"
        " ['run', 'nope'], [])]\n"
        "heavy = sorted(m for m in ('numpy', 'numba', 'scipy', 'matplotlib', 'tqdm') if m in sys.modules)\n"
        "print(codes, heavy)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(SRC)}
    )
    assert proc.stdout.strip() == "[0, 0, 0, 2, 2, 2] []", proc.stderr


def test_static_name_lists_match_the_registries():
    from bvcnav.controllers import available_controllers
    from bvcnav.scenarios import BUILTINS

    assert set(cli.BUILTIN_NAMES) == set(BUILTINS)
    listed = set(re.findall(r"[a-z_]+", cli.CONTROLLER_HELP)) - {"default", "for"}
    for name in available_controllers():
        base, _, shield = name.partition("+")
        assert base in listed and (not shield or "NAME+shield" in cli.CONTROLLER_HELP), name


def test_help_points_to_docs_a_pip_user_has(capsys):
    assert main(["run", "--help"]) == 0
    text = capsys.readouterr().out
    assert "docs/" not in text and "python -m pydoc bvcnav.scenarios.loader" in text
    assert "3 safety violated" in " ".join(text.split())


def test_package_ships_py_typed():
    assert (SRC / "bvcnav" / "py.typed").is_file()


@pytest.mark.parametrize("delay", [0.3, 1.0, 2.0])
def test_sigint_at_any_time_exits_130_without_traceback(tmp_path, delay):
    proc = subprocess.Popen(
        [sys.executable, "-m", "bvcnav", "run", "circle", "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(SRC), "MPLBACKEND": "Agg"},
        cwd=tmp_path,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err
    assert proc.returncode in (130, -signal.SIGINT)


# --------------------------------------------------------------------- fuzz: any argument list


_VALUE = st.one_of(
    st.integers(-(10**21), 10**21).map(str),
    st.sampled_from(["0", "1", "3", "-1", "nan", "inf", "1e308", "", "x", "3.5", "0x10"]),
    st.text(min_size=0, max_size=6),
)
_OPTION = st.one_of(
    st.sampled_from(["gain=1", "repulsion=nan", "horizon={a=1}", "bogus", "=1", "x=[1,", 'mode="fast"']),
    st.tuples(st.sampled_from(["horizon", "gain", "repulsion", "speed"]), _VALUE).map("=".join),
)
_SCENARIO = st.sampled_from(
    ["intersection", "random", "circle", "cross", "nope", "missing.toml", str(DATA / "cli_dupstart0.toml"), ""]
)
_FLAG = st.one_of(
    st.tuples(st.sampled_from(["--n", "--seed", "--max-steps", "--threads"]), _VALUE),
    st.tuples(st.just("--out"), st.sampled_from(["", " ", "o", "a/b", "o/../p", "x\0y"])),  # relative: stays in cwd
    st.tuples(st.just("--option"), _OPTION),
    st.tuples(st.just("--controller"), st.sampled_from(["geometric", "straight", "apf", "nope", ""])),
    st.tuples(st.sampled_from(["--frobnicate", "-x", "--n"])),
)
_NAMED = re.compile(
    r"--[a-z-]+|SCENARIO|COMMAND|controller|\.toml|unrecognized|invalid choice|robots\[|argument|trajectory\.npz"
)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    command=st.sampled_from(["run", "run", "run", "render", "bogus"]),
    scenario=_SCENARIO,
    flags=st.lists(_FLAG, max_size=4),
)
def test_fuzz_any_argument_list_exits_cleanly(monkeypatch, capsys, command, scenario, flags):
    """Exit 0/1/2/3 only; exit 2 is one line naming the field, no traceback, nothing written."""
    monkeypatch.setattr(cli, "_render", lambda *a, **k: {})  # pictures are tested elsewhere
    argv = [command, scenario, *[part for flag in flags for part in flag]]
    # Keep accepted runs small and fast: few robots and steps (given last, so they win).
    if command == "run" and not any(f[0] in ("--n", "--max-steps") for f in flags):
        argv += ["--max-steps", "3"]
        if scenario in ("random", "circle"):
            argv += ["--n", "4"]
    if any(f[0] == "--n" and f[1:] and f[1].isdigit() and int(f[1]) > 50 for f in flags):
        argv += ["--n", "4"]
    if any(f[0] == "--max-steps" and f[1:] and f[1].isdigit() and int(f[1]) > 10 for f in flags):
        argv += ["--max-steps", "3"]
    with tempfile.TemporaryDirectory() as work:
        monkeypatch.chdir(work)
        rc = main(argv)
        captured = capsys.readouterr()
        assert rc in (0, 1, 2, 3), (argv, rc)
        assert "Traceback" not in captured.err
        if rc == 2:
            lines = captured.err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("bvcnav: error: "), (argv, captured.err)
            assert _NAMED.search(lines[0]), (argv, lines[0])
            assert os.listdir(work) == [], argv
