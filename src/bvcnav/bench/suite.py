"""Benchmark suites: parse and validate a suite TOML into a grid of runs.

Schema (see docs/bench.md; any key not listed is an error naming it)::

    name = "standard"            # required string
    seeds = [0, 1, 2]            # default seeds of seeded scenarios (default [0])
    max_steps = 1500             # optional: overrides every scenario's max_steps

    [[scenarios]]                # one table per scenario, at least one
    label = "circle16_sym"       # optional unique label (default: builtin name / file stem)
    builtin = "circle"           # exactly one of builtin / file
    file = "../scenarios/x.toml" # relative to the suite file
    params = { n = 16, perturbation = 0.0 }  # keyword arguments of the builtin
    seeds = [0]                  # optional per-scenario seeds
    max_steps = 800              # optional per-scenario override

    [[controllers]]              # one table per controller, at least one
    name = "orca"                # registered controller name
    label = "orca_th5"           # optional unique label (default: name)
    options = { time_horizon = 5.0 }
    optional = false             # true: silently skip if the name is not registered
    only = ["intersection"]      # optional: run this controller on these scenario labels only

Seeds are passed to built-ins that take a ``seed`` argument (circle, random);
scenario files and seedless built-ins (intersection) are deterministic and run
once, with seed 0.
"""

from __future__ import annotations

import inspect
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..controllers import available_controllers, make_controller
from ..scenarios import BUILTINS, Scenario, ScenarioError, load_scenario

__all__ = ["Suite", "ScenarioSpec", "ControllerSpec", "RunSpec", "load_suite", "suite_from_dict"]

_TOP = {"name", "seeds", "max_steps", "scenarios", "controllers"}
_SCEN = {"label", "builtin", "file", "params", "seeds", "max_steps"}
_CTRL = {"name", "label", "options", "optional", "only"}
_LABEL = re.compile(r"^[A-Za-z0-9_.+-]+$")


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of a suite: a built-in with parameters, or a file."""

    label: str
    builtin: str | None
    file: str | None
    params: dict
    seeds: tuple[int, ...]
    max_steps: int | None

    def build(self, seed: int) -> Scenario:
        """The scenario for ``seed`` (ignored by deterministic scenarios)."""
        if self.file is not None:
            sc = load_scenario(self.file)
        else:
            gen = BUILTINS[self.builtin]
            kwargs = dict(self.params)
            if "seed" in inspect.signature(gen).parameters:
                kwargs["seed"] = seed
            sc = gen(**kwargs)
        if self.max_steps is not None:
            sc = sc.replace(max_steps=self.max_steps)
        return sc


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a suite."""

    label: str
    name: str
    options: dict
    only: tuple[str, ...] | None = None


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid: picklable, so it can go to any worker."""

    scenario: ScenarioSpec
    controller: ControllerSpec
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.scenario.label}__{self.controller.label}__s{self.seed}"


@dataclass(frozen=True)
class Suite:
    """A parsed suite: the grid is scenarios x controllers x seeds, in file order."""

    name: str
    scenarios: tuple[ScenarioSpec, ...]
    controllers: tuple[ControllerSpec, ...]
    skipped: tuple[str, ...] = field(default=())

    def runs(self) -> list[RunSpec]:
        """Every run, ordered by scenario, then controller, then seed."""
        return [
            RunSpec(s, c, seed)
            for s in self.scenarios
            for c in self.controllers
            if c.only is None or s.label in c.only
            for seed in s.seeds
        ]


def _err(msg: str) -> ScenarioError:
    return ScenarioError(msg)


def _unknown(table: dict, allowed: set[str], where: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        prefix = f"{where}." if where else ""
        raise _err(f"{prefix}{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _int(value, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise _err(f"{where}: expected an integer >= {minimum}, got {value!r}")
    return value


def _seeds(value, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise _err(f"{where}: expected a non-empty list of integers, got {value!r}")
    seeds = tuple(_int(s, f"{where}[{k}]", 0) for k, s in enumerate(value))
    if len(set(seeds)) != len(seeds):
        raise _err(f"{where}: duplicate seeds in {list(seeds)}")
    return seeds


def _label(value, where: str) -> str:
    if not isinstance(value, str) or not _LABEL.match(value):
        raise _err(f"{where}: expected a label of letters, digits and _ . + -, got {value!r}")
    return value


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise _err(f"{where}: expected a table, got {type(value).__name__}")
    return value


def suite_from_dict(data: dict, base_dir: Path | str = ".") -> Suite:
    """Validate a parsed suite document; relative scenario files resolve against ``base_dir``.

    Every scenario is built once (seed = its first seed) and every controller is
    instantiated once, so a bad parameter fails here, before any run.

    Raises
    ------
    ScenarioError
        One line naming the field, e.g. ``scenarios[1].params.n: ...``.
    """
    base_dir = Path(base_dir)
    _unknown(data, _TOP, "")
    if "name" not in data:
        raise _err("name: missing required key")
    if not isinstance(data["name"], str) or not data["name"]:
        raise _err(f"name: expected a non-empty string, got {data['name']!r}")
    default_seeds = _seeds(data["seeds"], "seeds") if "seeds" in data else (0,)
    top_steps = _int(data["max_steps"], "max_steps", 1) if "max_steps" in data else None
    for key in ("scenarios", "controllers"):
        if key not in data:
            raise _err(f"{key}: missing required key (add at least one [[{key}]] table)")
        if not isinstance(data[key], list) or not data[key]:
            raise _err(f"{key}: expected at least one [[{key}]] table")

    scenarios: list[ScenarioSpec] = []
    for k, raw in enumerate(data["scenarios"]):
        where = f"scenarios[{k}]"
        t = _table(raw, where)
        _unknown(t, _SCEN, where)
        if ("builtin" in t) == ("file" in t):
            raise _err(f"{where}: expected exactly one of 'builtin' or 'file'")
        params = dict(_table(t.get("params", {}), f"{where}.params"))
        steps = _int(t["max_steps"], f"{where}.max_steps", 1) if "max_steps" in t else top_steps
        if "builtin" in t:
            name = t["builtin"]
            if name not in BUILTINS:
                raise _err(f"{where}.builtin: unknown built-in {name!r} (choose from: {', '.join(sorted(BUILTINS))})")
            sig = inspect.signature(BUILTINS[name]).parameters
            valid = sorted(p for p in sig if p != "seed")
            for key in params:
                if key not in valid:
                    raise _err(f"{where}.params.{key}: unknown parameter of {name} (valid: {', '.join(valid)})")
            seeded = "seed" in sig
            file = None
            label = t.get("label", name)
        else:
            if params:
                raise _err(f"{where}.params: only built-ins take params; edit the scenario file instead")
            name = None
            path = Path(t["file"]) if isinstance(t["file"], str) else None
            if path is None:
                raise _err(f"{where}.file: expected a path string, got {t['file']!r}")
            if not path.is_absolute():
                path = base_dir / path
            if not path.is_file():
                raise _err(f"{where}.file: {path} does not exist")
            seeded = False
            file = str(path)
            label = t.get("label", path.stem)
        if seeded:
            seeds = _seeds(t["seeds"], f"{where}.seeds") if "seeds" in t else default_seeds
        else:
            if "seeds" in t:
                raise _err(f"{where}.seeds: this scenario is deterministic (no seed parameter); remove 'seeds'")
            seeds = (0,)
        spec = ScenarioSpec(_label(label, f"{where}.label"), name, file, params, seeds, steps)
        try:
            spec.build(seeds[0])
        except ScenarioError as exc:
            raise _err(f"{where}: {exc}") from None
        except TypeError as exc:
            raise _err(f"{where}.params: {exc}") from None
        scenarios.append(spec)
    _unique([s.label for s in scenarios], "scenarios", "label")

    controllers: list[ControllerSpec] = []
    skipped: list[str] = []
    for k, raw in enumerate(data["controllers"]):
        where = f"controllers[{k}]"
        t = _table(raw, where)
        _unknown(t, _CTRL, where)
        if "name" not in t:
            raise _err(f"{where}.name: missing required key")
        name = t["name"]
        optional = t.get("optional", False)
        if not isinstance(optional, bool):
            raise _err(f"{where}.optional: expected true or false, got {optional!r}")
        if name not in available_controllers():
            if optional:
                skipped.append(name)
                continue
            raise _err(f"{where}.name: unknown controller {name!r} (choose from: {', '.join(available_controllers())})")
        options = dict(_table(t.get("options", {}), f"{where}.options"))
        try:
            make_controller(name, **options)
        except ValueError as exc:
            raise _err(f"{where}.options: {exc}") from None
        only = None
        if "only" in t:
            labels = [sc.label for sc in scenarios]
            if not isinstance(t["only"], list) or not t["only"]:
                raise _err(f"{where}.only: expected a non-empty list of scenario labels, got {t['only']!r}")
            for k2, lab in enumerate(t["only"]):
                if lab not in labels:
                    raise _err(f"{where}.only[{k2}]: no scenario labelled {lab!r} (labels: {', '.join(labels)})")
            only = tuple(t["only"])
        controllers.append(ControllerSpec(_label(t.get("label", name), f"{where}.label"), name, options, only))
    if not controllers:
        raise _err("controllers: every controller is optional and none is registered")
    _unique([c.label for c in controllers], "controllers", "label")
    return Suite(data["name"], tuple(scenarios), tuple(controllers), tuple(skipped))


def _unique(labels: list[str], key: str, what: str) -> None:
    seen = set()
    for k, lab in enumerate(labels):
        if lab in seen:
            raise _err(f"{key}[{k}].{what}: duplicate label {lab!r} (give each entry a distinct 'label')")
        seen.add(lab)


def load_suite(path) -> Suite:
    """Load and validate a suite TOML file (see the module docstring).

    Raises
    ------
    ScenarioError
        For a missing file, bad TOML or any invalid field (one line, naming it).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _err(f"{path}: cannot read suite file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _err(f"{path}: invalid TOML ({exc})") from None
    return suite_from_dict(data, path.parent)
