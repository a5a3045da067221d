"""Bench data integrity: unique run ids, definition-checked resume, whole-suite validation, CSV precision."""

import csv
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import ScenarioError
from bvcnav.bench import ControllerSpec, RunSpec, ScenarioSpec, load_suite, run_suite, suite_from_dict
from bvcnav.bench.runner import CSV_DECIMALS, _cell
from bvcnav.bench.suite import MAX_ROBOTS, _label
from bvcnav.cli import main
from bvcnav.scenarios import BUILTINS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
STANDARD = ROOT / "benchmarks" / "suites" / "standard.toml"


def _bench(path: Path, out: Path, *extra: str) -> int:
    return main(["bench", str(path), "--out", str(out), "--workers", "1", "--quiet", *extra])


def _one_error(capsys) -> str:
    """The CLI's stderr, checked to be exactly one ``bvcnav: error:`` line."""
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("bvcnav: error: "), err
    assert "Traceback" not in err
    return err.strip()


def _write(tmp_path: Path, text: str, name: str = "suite.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _csv_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------ run ids
def test_colliding_labels_are_refused_naming_the_label(tmp_path, capsys):
    """Labels 'a__geometric' + 'x' and 'a' + 'geometric__x' would share the id a__geometric__x__s0."""
    out = tmp_path / "out"
    assert _bench(DATA / "bench_collide.toml", out) == 2
    err = _one_error(capsys)
    assert "scenarios[0].label: 'a__geometric'" in err and "ambiguous" in err
    assert not out.exists()


@pytest.mark.parametrize("label", ["a__b", "_a", "a_", "__"])
def test_labels_that_could_make_ids_ambiguous_are_refused(label):
    with pytest.raises(ScenarioError, match=r"^scenarios\[0\]\.label: "):
        suite_from_dict(
            {
                "name": "x",
                "scenarios": [{"builtin": "intersection", "label": label}],
                "controllers": [{"name": "straight"}],
            }
        )


def test_labels_differing_only_in_case_are_refused():
    """Record files are named by the labels; on a case-insensitive file system they would collide."""
    with pytest.raises(
        ScenarioError, match=r"^controllers\[1\]\.label: label differing from 'geo' only in letter case"
    ):
        suite_from_dict(
            {
                "name": "x",
                "scenarios": [{"builtin": "intersection"}],
                "controllers": [{"name": "geometric", "label": "geo"}, {"name": "straight", "label": "GEO"}],
            }
        )


def _accepted(label: str) -> bool:
    try:
        _label(label, "label")
    except ScenarioError:
        return False
    return True


_labels = st.text(alphabet="a_-", min_size=1, max_size=6).filter(_accepted)


@settings(deadline=None, max_examples=300)
@given(st.tuples(_labels, _labels, st.integers(0, 20)), st.tuples(_labels, _labels, st.integers(0, 20)))
def test_run_ids_are_injective_over_accepted_labels(one, two):
    def run(scenario: str, controller: str, seed: int) -> RunSpec:
        spec = ScenarioSpec(scenario, "random", None, {}, (seed,), None)
        return RunSpec(spec, ControllerSpec(controller, "straight", {}), seed)

    assert (run(*one).run_id == run(*two).run_id) == (one == two)


# --------------------------------------------------------------- validation
def test_bad_controller_option_names_the_field_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    assert _bench(DATA / "bench_ctrl_bad_option.toml", out) == 2
    assert _one_error(capsys) == "bvcnav: error: controllers[0].options.horizon: expected an integer in 1..500, got 0"
    assert not out.exists()  # no runs/ directory either


def test_option_of_the_wrong_type_names_the_field(tmp_path, capsys):
    """A table where a number belongs made the controller raise a bare TypeError."""
    suite = _write(
        tmp_path,
        'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n'
        '[[controllers]]\nname = "mpc"\noptions = { horizon = { a = 1 } }\n',
    )
    out = tmp_path / "out"
    assert _bench(suite, out) == 2
    line = _one_error(capsys)
    assert line.startswith("bvcnav: error: controllers[0].options.horizon: ") and "{'a': 1}" in line
    assert not out.exists()


@pytest.mark.parametrize(
    "options,message",
    [
        ("{ gamma = -1 }", "controllers[0].options.gamma: expected a number > 0, got -1"),
        ("{ gama = 1 }", "controllers[0].options.gama: unknown option (valid options: "),
    ],
)
def test_controller_errors_are_rerooted_under_the_options_path(tmp_path, capsys, options, message):
    suite = _write(
        tmp_path,
        f'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n[[controllers]]\nname = "cbf"\noptions = {options}\n',
    )
    assert _bench(suite, tmp_path / "out") == 2
    assert message in _one_error(capsys)
    assert not (tmp_path / "out").exists()


def test_controller_is_checked_on_the_scenarios_it_runs(tmp_path, capsys):
    """The option error of the second controller is found although the first one is fine."""
    suite = _write(
        tmp_path,
        'name = "x"\n[[scenarios]]\nbuiltin = "intersection"\n'
        '[[controllers]]\nname = "geometric"\n[[controllers]]\nname = "ilqr"\noptions = { speed_fraction = 2.0 }\n',
    )
    assert _bench(suite, tmp_path / "out") == 2
    assert "controllers[1].options.speed_fraction: expected a number in (0, 1]" in _one_error(capsys)


def test_huge_robot_count_is_refused_before_allocating(tmp_path, capsys):
    suite = _write(
        tmp_path,
        'name = "x"\n[[scenarios]]\nbuiltin = "random"\nparams = { n = 10000000000 }\n'
        '[[controllers]]\nname = "geometric"\n',
    )
    assert _bench(suite, tmp_path / "out") == 2
    err = _one_error(capsys)
    assert (
        err == f"bvcnav: error: scenarios[0].params.n: expected at most {MAX_ROBOTS} robots in a bench, got 10000000000"
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "params,message",
    [
        ("{ n = 0 }", "scenarios[0].params.n: expected an integer >= 1, got 0"),
        ("{ n = 8, box = nan }", "scenarios[0].params.box: expected a finite number, got nan"),
        ("{ n = 8, box = inf }", "scenarios[0].params.box: expected a finite number, got inf"),
        ("{ n = 8, box = 1970-01-01 }", "scenarios[0].params.box: expected a number, string, boolean, array or table"),
    ],
)
def test_bad_builtin_params_name_the_parameter(tmp_path, capsys, params, message):
    suite = _write(
        tmp_path,
        f'name = "x"\n[[scenarios]]\nbuiltin = "random"\nparams = {params}\n[[controllers]]\nname = "geometric"\n',
    )
    assert _bench(suite, tmp_path / "out") == 2
    assert message in _one_error(capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "content,message",
    [
        ('name = "s"\n[[robots]]\nstart = [0.0, 0.0, 1.0]\ngoal = [1.0, 0.0]\n', "scenarios[0].file: robots[0].start:"),
        ('name = "s"\n[[robots]\n', "scenarios[0].file: invalid TOML"),
    ],
)
def test_bad_scenario_file_names_the_file_field(tmp_path, capsys, content, message):
    (tmp_path / "bad_scenario.toml").write_text(content)
    suite = _write(
        tmp_path, 'name = "x"\n[[scenarios]]\nfile = "bad_scenario.toml"\n[[controllers]]\nname = "straight"\n'
    )
    assert _bench(suite, tmp_path / "out") == 2
    assert message in _one_error(capsys)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("error", [MemoryError, OverflowError])
def test_generator_running_out_of_memory_names_the_params(monkeypatch, error):
    def huge(n: int = 1, seed=0):
        raise error("Unable to allocate 106. GiB")

    monkeypatch.setitem(BUILTINS, "huge", huge)
    with pytest.raises(ScenarioError, match=rf"^scenarios\[0\]\.params: too large to build \({error.__name__}: Unable"):
        suite_from_dict({"name": "x", "scenarios": [{"builtin": "huge"}], "controllers": [{"name": "geometric"}]})


def test_every_seed_is_built_during_validation(monkeypatch):
    """A seed on which the generator fails is reported before any run, naming the params."""
    from bvcnav.scenarios import intersection

    def picky(n: int = 3, seed=0):
        if seed == 2:
            raise ScenarioError("n: no placement found")
        return intersection()

    monkeypatch.setitem(BUILTINS, "picky", picky)
    with pytest.raises(ScenarioError, match=r"^scenarios\[0\]\.params\.n: no placement found \(seed 2\)$"):
        suite_from_dict(
            {
                "name": "x",
                "seeds": [0, 1, 2],
                "scenarios": [{"builtin": "picky"}],
                "controllers": [{"name": "straight"}],
            }
        )


# ------------------------------------------------------------------- resume
def _suite_text(n: int, *, gamma: float = 5.0, with_intersection: bool = True) -> str:
    text = 'name = "edit"\nseeds = [0, 1]\nmax_steps = 15\n'
    if with_intersection:
        text += '[[scenarios]]\nbuiltin = "intersection"\n'
    text += f'[[scenarios]]\nlabel = "rand"\nbuiltin = "random"\nparams = {{ n = {n} }}\n'
    text += '[[scenarios]]\nfile = "swap.toml"\n'
    text += '[[controllers]]\nname = "straight"\n'
    text += f'[[controllers]]\nname = "cbf"\noptions = {{ gamma = {gamma} }}\n'
    return text


_SWAP = """name = "swap"
dt = 0.2
[[robots]]
start = [-2.0, 0.0]
goal = [2.0, {goal_y}]
[[robots]]
start = [2.0, 0.0]
goal = [-2.0, 0.0]
"""


def _records(out: Path) -> dict[str, str]:
    return {p.stem: p.read_text() for p in (out / "runs").glob("*.json")}


def _run(suite: Path, out: Path, resume: bool) -> tuple[object, list[str]]:
    ran: list[str] = []
    res = run_suite(
        load_suite(suite), out, workers=1, resume=resume, summary=False, on_record=lambda r: ran.append(r["run_id"])
    )
    return res, ran


def _assert_one_row_per_run(suite: Path, out: Path) -> list[dict]:
    rows = _csv_rows(out / "results.csv")
    ids = [f"{r['scenario']}__{r['controller']}__s{r['seed']}" for r in rows]
    assert ids == [spec.run_id for spec in load_suite(suite).runs()]  # each run once, in grid order
    return rows


@pytest.fixture
def edited(tmp_path):
    """A finished bench of the suite, then the suite's file and scenario file as given to the test."""
    (tmp_path / "swap.toml").write_text(_SWAP.format(goal_y=0.5))
    suite = _write(tmp_path, _suite_text(4))
    out = tmp_path / "out"
    res, ran = _run(suite, out, resume=False)
    assert res.ran == res.total == 8 and len(set(ran)) == 8
    return tmp_path, suite, out


def test_resume_after_changing_params_reruns_exactly_those_runs(edited):
    _, suite, out = edited
    before = _records(out)
    suite.write_text(_suite_text(7))  # n: 4 -> 7
    res, ran = _run(suite, out, resume=True)
    assert sorted(ran) == ["rand__cbf__s0", "rand__cbf__s1", "rand__straight__s0", "rand__straight__s1"]
    assert (res.ran, res.rerun, res.skipped) == (4, 4, 4)
    after = _records(out)
    assert {k for k in before if before[k] == after[k]} == set(before) - set(ran)  # the others untouched
    rows = _assert_one_row_per_run(suite, out)
    assert {r["N"] for r in rows if r["scenario"] == "rand"} == {"7"}  # not the stale N = 4


def test_resume_after_changing_options_or_scenario_file_reruns_those_runs(edited):
    tmp_path, suite, out = edited
    suite.write_text(_suite_text(4, gamma=2.5))
    (tmp_path / "swap.toml").write_text(_SWAP.format(goal_y=1.0))
    res, ran = _run(suite, out, resume=True)
    expected = {"intersection__cbf__s0", "rand__cbf__s0", "rand__cbf__s1", "swap__cbf__s0", "swap__straight__s0"}
    assert set(ran) == expected and res.rerun == len(expected)
    _assert_one_row_per_run(suite, out)
    record = json.loads((out / "runs" / "swap__straight__s0.json").read_text())
    assert record["definition_hash"] == load_suite(suite).runs()[-2].definition_hash


def test_resume_unchanged_suite_runs_nothing(edited):
    _, suite, out = edited
    res, ran = _run(suite, out, resume=True)
    assert ran == [] and (res.skipped, res.rerun) == (8, 0)
    _assert_one_row_per_run(suite, out)


def test_resume_after_removing_a_scenario_reports_only_current_runs(edited):
    _, suite, out = edited
    suite.write_text(_suite_text(4, with_intersection=False))
    res, ran = _run(suite, out, resume=True)
    assert ran == [] and res.total == 6
    rows = _assert_one_row_per_run(suite, out)
    assert "intersection" not in {r["scenario"] for r in rows}


def test_resume_reruns_records_without_a_current_hash(edited):
    """A record of the older format (no hash) and a corrupt one are both run again."""
    _, suite, out = edited
    old = out / "runs" / "rand__straight__s0.json"
    record = json.loads(old.read_text())
    del record["definition_hash"]
    old.write_text(json.dumps(record))
    (out / "runs" / "rand__straight__s1.json").write_text("{ not json")
    res, ran = _run(suite, out, resume=True)
    assert sorted(ran) == ["rand__straight__s0", "rand__straight__s1"] and res.rerun == 2
    _assert_one_row_per_run(suite, out)


def test_cli_reports_reruns(edited, capsys):
    _, suite, out = edited
    suite.write_text(_suite_text(5))
    assert main(["bench", str(suite), "--out", str(out), "--workers", "1", "--resume"]) == 0
    assert "8 runs (4 run now, 4 already done, 4 re-run because their suite entry changed)" in capsys.readouterr().out


# --------------------------------------------------------------- precision
@pytest.mark.parametrize(
    "column,value,text",
    [
        ("makespan_s", 10.600000000000001, "10.6"),
        ("min_distance", 0.39999999999999997, "0.4"),
        ("min_distance", 0.399999990, "0.39999999"),  # a violation of 1e-8 m stays visible
        ("path_length_total", 21.34036747774789, "21.340367"),
        ("wall_time_s", 0.004504457999985334, "0.0045"),
        ("mean_step_ms", 0.09458331817571972, "0.09"),
        ("mean_sq_jerk", 22.564771788944253, "22.56477179"),
        ("mean_sq_jerk", 5.67e-27, "5.67e-27"),
        ("collisions", 9, "9"),
        ("success", True, "True"),
        ("min_distance", float("nan"), "nan"),
    ],
)
def test_csv_cells_are_rounded_to_their_precision(column, value, text):
    assert _cell(column, value) == text


def test_results_csv_has_no_float_noise(edited):
    _, _, out = edited
    checked = 0
    for row in _csv_rows(out / "results.csv"):
        for column, text in row.items():
            decimals = re.fullmatch(r"-?\d+\.(\d+)", text)
            if decimals:
                assert len(decimals.group(1)) <= CSV_DECIMALS.get(column, 10), (column, text)
                checked += 1
    assert checked > 50  # the float columns were there to check


# ------------------------------------------------------ library and CLI layers
def test_library_errors_name_parameters_not_flags(tmp_path):
    suite = suite_from_dict(
        {"name": "x", "scenarios": [{"builtin": "intersection"}], "controllers": [{"name": "straight"}]}
    )
    with pytest.raises(ValueError, match=r"^workers: expected an integer >= 1, got 0$"):
        run_suite(suite, tmp_path / "out", workers=0)
    assert not (tmp_path / "out").exists()


def test_bench_cli_does_not_import_the_main_cli():
    code = "import sys, bvcnav.bench.cli; print('bvcnav.cli' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


# ------------------------------------------------------------ standard suite
def test_standard_suite_validates_with_unique_ids():
    runs = load_suite(STANDARD).runs()
    ids = [r.run_id for r in runs]
    assert len(ids) == len(set(ids)) == 74
    assert len({r.definition_hash for r in runs}) == 74


def test_reduced_standard_suite_runs_end_to_end(tmp_path, capsys):
    """The standard suite's controllers on its two smallest scenarios, 5 steps each."""
    data = tomllib.loads(STANDARD.read_text())
    keep = [s for s in data["scenarios"] if s["label"] in ("intersection", "circle_sym_8")]
    for s in keep:
        s["max_steps"] = 5
        if "file" in s:
            s["file"] = str((STANDARD.parent / s["file"]).resolve())
    lines = [f'name = "reduced"\nseeds = {data["seeds"]}\n']
    for s in keep:
        lines.append("[[scenarios]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in s.items()))
    for c in data["controllers"]:
        if "only" in c:
            c["only"] = [label for label in c["only"] if label in ("intersection", "circle_sym_8")]
        lines.append("[[controllers]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in c.items()))
    suite = _write(tmp_path, "".join(lines))
    out = tmp_path / "out"
    assert main(["bench", str(suite), "--out", str(out), "--workers", "1"]) == 0
    assert "16 runs (16 run now)" in capsys.readouterr().out
    rows = _assert_one_row_per_run(suite, out)
    assert {r["controller"] for r in rows} == {c["name"] for c in data["controllers"]}
    assert (out / "summary.md").is_file()
