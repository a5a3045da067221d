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

A run is identified by ``<scenario label>__<controller label>__s<seed>``.
Labels may not contain ``__`` nor start or end with ``_``, so the first ``__``
of an id ends the scenario label and the next one the controller label: two
different runs never share an id. A run's *definition* (what it computes:
scenario content, controller name and options, seed, max_steps) has a stable
SHA-256 :attr:`RunSpec.definition_hash`, stored in its record, so a resumed
bench can tell a record of an edited run from a current one.
"""

from __future__ import annotations

import datetime
import hashlib
import inspect
import json
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

from ..controllers import available_controllers, make_controller
from ..scenarios import BUILTINS, Scenario, ScenarioError, scenario_from_dict

__all__ = [
    "Suite",
    "ScenarioSpec",
    "ControllerSpec",
    "RunSpec",
    "load_suite",
    "suite_from_dict",
    "MAX_ROBOTS",
    "DEFINITION_FORMAT",
]

_TOP = {"name", "seeds", "max_steps", "scenarios", "controllers"}
_SCEN = {"label", "builtin", "file", "params", "seeds", "max_steps"}
_CTRL = {"name", "label", "options", "optional", "only"}
_LABEL = re.compile(r"^[A-Za-z0-9_.+-]+$")
#: Separator of the parts of a run id; labels may not contain it.
ID_SEPARATOR = "__"
#: Largest robot count a suite may ask a built-in for (``params.n``): a bound
#: checked before anything is allocated, so a typo cannot exhaust the memory.
MAX_ROBOTS = 100_000
#: Version of the run definition layout; part of every definition hash.
DEFINITION_FORMAT = 1

#: The scenario generators by name (typed: the registry's own dict is inferred as plain functions).
_GENERATORS = cast("dict[str, Callable[..., Scenario]]", BUILTINS)
#: Exceptions a built-in generator or a scenario file may raise for bad input.
_BUILD_ERRORS = (ScenarioError, ValueError, TypeError, MemoryError, OverflowError)
#: Exceptions a controller may raise for bad options (ImportError: a missing extra).
_CONTROLLER_ERRORS = (ValueError, TypeError, OverflowError, ImportError)


def _canonical(value: Any) -> str:
    """Canonical JSON of a definition: sorted keys, no whitespace, stable floats."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=True)


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario of a suite: a built-in with parameters, or a file.

    Attributes
    ----------
    label : str
    builtin : str or None
        Built-in generator name (``file`` is None then).
    file : str or None
        Resolved path of the scenario file, for messages.
    params : dict
        Keyword arguments of the built-in (never ``seed``).
    seeds : tuple of int
    max_steps : int or None
        Overrides the scenario's own ``max_steps``.
    file_text : str or None
        The scenario file's content as validated; runs build from it, so a run
        computes exactly what its definition hash describes.
    n_robots : tuple of int
        Robot count for each of ``seeds`` (filled in by validation).
    """

    label: str
    builtin: str | None
    file: str | None
    params: dict
    seeds: tuple[int, ...]
    max_steps: int | None
    file_text: str | None = None
    n_robots: tuple[int, ...] = ()

    def build(self, seed: int) -> Scenario:
        """The scenario for ``seed`` (ignored by deterministic scenarios)."""
        if self.file_text is not None:
            sc = scenario_from_dict(tomllib.loads(self.file_text))
        else:
            sc = _generator(self.builtin)(**self._kwargs(seed))
        if self.max_steps is not None:
            sc = sc.replace(max_steps=self.max_steps)
        return sc

    def _kwargs(self, seed: int) -> dict:
        kwargs = dict(self.params)
        if "seed" in inspect.signature(_generator(self.builtin)).parameters:
            kwargs["seed"] = seed
        return kwargs

    def definition(self) -> dict:
        """What the scenario computes: built-in and params, or the file's SHA-256; max_steps."""
        if self.file_text is not None:
            source: dict = {"file_sha256": hashlib.sha256(self.file_text.encode("utf-8")).hexdigest()}
        else:
            source = {"builtin": self.builtin, "params": self.params}
        return {**source, "max_steps": self.max_steps}


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of a suite."""

    label: str
    name: str
    options: dict
    only: tuple[str, ...] | None = None

    def definition(self) -> dict:
        """What the controller computes: its registered name and options."""
        return {"name": self.name, "options": self.options}


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid: picklable, so it can go to any worker."""

    scenario: ScenarioSpec
    controller: ControllerSpec
    seed: int

    @property
    def run_id(self) -> str:
        """``<scenario label>__<controller label>__s<seed>``, unique in a suite."""
        sep = ID_SEPARATOR
        return f"{self.scenario.label}{sep}{self.controller.label}{sep}s{self.seed}"

    @property
    def n_robots(self) -> int:
        """Robot count of this run's scenario (0 if the spec was not validated)."""
        ns = self.scenario.n_robots
        return ns[self.scenario.seeds.index(self.seed)] if ns else 0

    def definition(self) -> dict:
        """Everything that determines the run's result (labels and timing excluded)."""
        return {
            "format": DEFINITION_FORMAT,
            "scenario": self.scenario.definition(),
            "controller": self.controller.definition(),
            "seed": self.seed,
        }

    @property
    def definition_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`definition`."""
        return hashlib.sha256(_canonical(self.definition()).encode("utf-8")).hexdigest()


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


# ---------------------------------------------------------------- field checks
def _err(msg: str) -> ScenarioError:
    return ScenarioError(msg)


def _generator(name: str | None) -> Callable[..., Scenario]:
    if name is None or name not in BUILTINS:
        raise _err(f"builtin: unknown built-in {name!r} (choose from: {', '.join(sorted(BUILTINS))})")
    return _GENERATORS[name]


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
    if ID_SEPARATOR in value or value.startswith("_") or value.endswith("_"):
        raise _err(
            f"{where}: {value!r} contains '__' or starts or ends with '_', which would make run ids "
            f"(<scenario>__<controller>__s<seed>) ambiguous; use single '_' or '-' inside the label"
        )
    return value


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise _err(f"{where}: expected a table, got {type(value).__name__}")
    return value


def _plain_values(table: dict, where: str) -> dict:
    """``table`` with every value checked to be JSON-representable (so it can be hashed)."""
    for key, value in table.items():
        _plain_value(value, f"{where}.{key}")
    return dict(table)


def _plain_value(value, where: str) -> None:
    if isinstance(value, (datetime.date, datetime.time)):
        raise _err(f"{where}: expected a number, string, boolean, array or table, got a TOML date/time")
    if isinstance(value, list):
        for k, item in enumerate(value):
            _plain_value(item, f"{where}[{k}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            _plain_value(item, f"{where}.{key}")


def _one_line(exc: BaseException) -> str:
    """The exception's message on one line, or its type name when it has none."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _field_message(where: str, keys, exc: BaseException) -> str:
    """``where.KEY: rest`` when the message starts with one of ``keys``, else ``where: message``.

    Library messages name their own parameter first (``horizon: expected ...``,
    ``controller 'cbf': option gamma: ...``, ``controller 'cbf': unknown option 'gama' ...``);
    this re-roots that name under the suite path of the table that holds it.
    """
    text = _one_line(exc)
    body = re.sub(r"^controller '[^']*': ", "", text)
    unknown = re.match(r"^unknown option '([^']*)'(.*)$", body)
    if unknown and unknown.group(1) in keys:
        return f"{where}.{unknown.group(1)}: unknown option{unknown.group(2)}"
    head, sep, rest = body.removeprefix("option ").partition(":")
    if sep and head in keys:
        return f"{where}.{head}:{rest}"
    return f"{where}: {text}"


# ------------------------------------------------------------------- scenarios
def _bound_params(params: dict, where: str) -> None:
    """Bounds checked before a built-in runs: robot count, finite numbers."""
    for key, value in params.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise _err(f"{where}.{key}: expected a finite number, got {value!r}")
    n = params.get("n")
    if isinstance(n, (int, float)) and not isinstance(n, bool) and n > MAX_ROBOTS:
        raise _err(f"{where}.n: expected at most {MAX_ROBOTS} robots in a bench, got {n!r}")


def _builtin_params(name, params: dict, where: str) -> bool:
    """Check a built-in's name and parameter names; returns whether it takes a seed."""
    if not isinstance(name, str) or name not in BUILTINS:
        raise _err(f"{where}.builtin: unknown built-in {name!r} (choose from: {', '.join(sorted(BUILTINS))})")
    sig = inspect.signature(_GENERATORS[name]).parameters
    valid = sorted(p for p in sig if p != "seed")
    for key in params:
        if key not in valid:
            raise _err(f"{where}.params.{key}: unknown parameter of {name} (valid: {', '.join(valid)})")
    _bound_params(params, f"{where}.params")
    return "seed" in sig


def _file_text(value, base_dir: Path, where: str) -> tuple[str, str]:
    """Resolved path and content of a scenario file."""
    if not isinstance(value, str):
        raise _err(f"{where}.file: expected a path string, got {value!r}")
    path = Path(value)
    if not path.is_absolute():
        path = base_dir / path
    if not path.is_file():
        raise _err(f"{where}.file: {path} does not exist")
    try:
        return str(path), path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _err(f"{where}.file: cannot read {path} ({_one_line(exc)})") from None


def _built(spec: ScenarioSpec, where: str) -> tuple[ScenarioSpec, Scenario]:
    """Build ``spec`` for every seed; returns it with ``n_robots`` and its first scenario."""
    if spec.builtin is None:
        field_, keys = f"{where}.file", set()
    else:
        field_, keys = f"{where}.params", set(inspect.signature(_generator(spec.builtin)).parameters) - {"seed"}
    first = None
    ns = []
    for seed in spec.seeds:
        at_seed = f" (seed {seed})" if len(spec.seeds) > 1 else ""
        try:
            sc = spec.build(seed)
        except tomllib.TOMLDecodeError as exc:
            raise _err(f"{field_}: invalid TOML ({_one_line(exc)})") from None
        except (MemoryError, OverflowError) as exc:
            detail = " ".join(str(exc).split())
            kind = f"{type(exc).__name__}: {detail}" if detail else type(exc).__name__
            raise _err(f"{field_}: too large to build ({kind}){at_seed}; reduce it") from None
        except _BUILD_ERRORS as exc:
            raise _err(_field_message(field_, keys, exc) + at_seed) from None
        first = sc if first is None else first
        ns.append(sc.n_robots)
    if max(ns) > MAX_ROBOTS:
        raise _err(f"{field_}: {max(ns)} robots, more than the {MAX_ROBOTS} a bench allows")
    assert first is not None  # seeds is never empty
    return replace(spec, n_robots=tuple(ns)), first


def _scenario(raw, k: int, default_seeds: tuple[int, ...], top_steps, base_dir: Path) -> ScenarioSpec:
    """The validated ``scenarios[k]`` table (not built yet)."""
    where = f"scenarios[{k}]"
    t = _table(raw, where)
    _unknown(t, _SCEN, where)
    if ("builtin" in t) == ("file" in t):
        raise _err(f"{where}: expected exactly one of 'builtin' or 'file'")
    params = _plain_values(_table(t.get("params", {}), f"{where}.params"), f"{where}.params")
    steps = _int(t["max_steps"], f"{where}.max_steps", 1) if "max_steps" in t else top_steps
    file = text = name = None
    if "builtin" in t:
        name = t["builtin"]
        seeded = _builtin_params(name, params, where)
        label = t.get("label", name)
    else:
        if params:
            raise _err(f"{where}.params: only built-ins take params; edit the scenario file instead")
        file, text = _file_text(t["file"], base_dir, where)
        seeded = False
        label = t.get("label", Path(file).stem)
    if seeded:
        seeds = _seeds(t["seeds"], f"{where}.seeds") if "seeds" in t else default_seeds
    else:
        if "seeds" in t:
            raise _err(f"{where}.seeds: this scenario is deterministic (no seed parameter); remove 'seeds'")
        seeds = (0,)
    return ScenarioSpec(_label(label, f"{where}.label"), name, file, params, seeds, steps, text)


# ----------------------------------------------------------------- controllers
def _controller_error(where: str, name: str, options: dict, scenario: Scenario, exc: BaseException) -> str:
    """One line naming the option that made ``name`` fail (found by trying each alone)."""
    if isinstance(exc, ImportError):
        return f"{where}.name: {_one_line(exc)}"
    message = _field_message(f"{where}.options", options, exc)
    if message.startswith(f"{where}.options: "):
        for key, value in options.items():
            if _controller_failure(name, {key: value}, scenario) is not None:
                return f"{where}.options.{key}: invalid value {value!r} ({_one_line(exc)})"
    return message


def _controller_failure(name: str, options: dict, scenario: Scenario) -> BaseException | None:
    """The exception raised by constructing ``name`` and resetting it on ``scenario``, if any."""
    try:
        make_controller(name, **options).reset(scenario)
    except _CONTROLLER_ERRORS as exc:
        return exc
    return None


def _controller(raw, k: int, labels: list[str], first_scenario: dict[str, Scenario]) -> ControllerSpec | str:
    """The validated ``controllers[k]``, or its name if it is optional and not registered.

    The controller is constructed once with its options and reset on the first
    scenario it will run, which is where controllers check their options.
    """
    where = f"controllers[{k}]"
    t = _table(raw, where)
    _unknown(t, _CTRL, where)
    if "name" not in t:
        raise _err(f"{where}.name: missing required key")
    name = t["name"]
    optional = t.get("optional", False)
    if not isinstance(optional, bool):
        raise _err(f"{where}.optional: expected true or false, got {optional!r}")
    if not isinstance(name, str) or name not in available_controllers():
        if optional and isinstance(name, str):
            return name
        raise _err(f"{where}.name: unknown controller {name!r} (choose from: {', '.join(available_controllers())})")
    label = _label(t.get("label", name), f"{where}.label")
    options = _plain_values(_table(t.get("options", {}), f"{where}.options"), f"{where}.options")
    only = _only(t, where, labels)
    scenario = first_scenario[only[0] if only else labels[0]]
    exc = _controller_failure(name, options, scenario)
    if exc is not None:
        raise _err(_controller_error(where, name, options, scenario, exc))
    return ControllerSpec(label, name, options, only)


def _only(t: dict, where: str, labels: list[str]) -> tuple[str, ...] | None:
    if "only" not in t:
        return None
    if not isinstance(t["only"], list) or not t["only"]:
        raise _err(f"{where}.only: expected a non-empty list of scenario labels, got {t['only']!r}")
    for k, lab in enumerate(t["only"]):
        if lab not in labels:
            raise _err(f"{where}.only[{k}]: no scenario labelled {lab!r} (labels: {', '.join(labels)})")
    return tuple(t["only"])


def _unique(labels: list[str], key: str, what: str) -> None:
    """Labels must differ, also in more than letter case (records are files named by them)."""
    seen: dict[str, str] = {}
    for k, lab in enumerate(labels):
        other = seen.get(lab.casefold())
        if other is not None:
            kind = "duplicate label" if other == lab else f"label differing from {other!r} only in letter case:"
            raise _err(f"{key}[{k}].{what}: {kind} {lab!r} (give each entry a distinct 'label')")
        seen[lab.casefold()] = lab


# ------------------------------------------------------------------------ suite
def _top(data: dict) -> tuple[str, tuple[int, ...], int | None]:
    """Name, default seeds and max_steps of the suite; checks the required tables."""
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
    return data["name"], default_seeds, top_steps


def suite_from_dict(data: dict, base_dir: Path | str = ".") -> Suite:
    """Validate a parsed suite document; relative scenario files resolve against ``base_dir``.

    Every scenario is built for every seed, and every controller is constructed
    with its options and reset on its first scenario, so a bad field fails
    here, before anything is written.

    Raises
    ------
    ScenarioError
        One line naming the field, e.g. ``scenarios[1].params.n: ...`` or
        ``controllers[0].options.horizon: ...``.
    """
    base_dir = Path(base_dir)
    name, default_seeds, top_steps = _top(data)
    specs = [_scenario(raw, k, default_seeds, top_steps, base_dir) for k, raw in enumerate(data["scenarios"])]
    _unique([s.label for s in specs], "scenarios", "label")
    scenarios: list[ScenarioSpec] = []
    first: dict[str, Scenario] = {}
    for k, spec in enumerate(specs):
        built, first[spec.label] = _built(spec, f"scenarios[{k}]")
        scenarios.append(built)
    labels = [s.label for s in scenarios]
    controllers: list[ControllerSpec] = []
    skipped: list[str] = []
    for k, raw in enumerate(data["controllers"]):
        c = _controller(raw, k, labels, first)
        if isinstance(c, str):
            skipped.append(c)
        else:
            controllers.append(c)
    if not controllers:
        raise _err("controllers: every controller is optional and none is registered")
    _unique([c.label for c in controllers], "controllers", "label")
    return Suite(name, tuple(scenarios), tuple(controllers), tuple(skipped))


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
