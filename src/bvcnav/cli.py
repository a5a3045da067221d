"""The ``bvcnav`` command line: parse arguments, call the library, write files.

Subcommands are registered by small ``_add_*_parser(sub)`` functions; each sets
``func(args) -> int`` (the exit code), which :func:`main` calls. Exit codes:

* 0 -- every robot reached its goal (``run``), or the command succeeded;
* 1 -- the run ended with robots deadlocked or timed out (results are written);
* 2 -- bad input (bad flag, invalid scenario, unknown built-in, controller or
  option, unreadable result file): one line ``bvcnav: error: <message>`` on
  stderr and nothing written;
* 3 -- the run violated safety: a pair of robots closer than ``2 r_s`` or a
  robot outside the workspace (results are written, for inspection);
* 130 -- interrupted (Ctrl-C).

Only the standard library is imported at module level: ``--version``,
``--help`` and argument errors never load numpy, numba, SciPy or matplotlib.
Everything the run needs is validated before the simulation starts, so bad
input never leaves files behind.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import re
import sys
import time
import tomllib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

from . import __version__

__all__ = ["main", "build_parser", "parse_option", "EXIT_OK", "EXIT_INCOMPLETE", "EXIT_USAGE", "EXIT_UNSAFE"]

EXIT_OK = 0
EXIT_INCOMPLETE = 1
EXIT_USAGE = 2
EXIT_UNSAFE = 3
EXIT_INTERRUPTED = 130

#: The built-in scenarios, named here so that parsing needs no import of
#: :mod:`bvcnav.scenarios` (tests check it equals ``scenarios.BUILTINS``).
BUILTIN_NAMES = (
    "intersection",
    "circle",
    "random",
    "cross",
    "cross_convex",
    "bottleneck",
    "obstacles",
    "formation",
    "blocks_groups",
    "warehouse",
    "mixed",
    "mixed_circle",
    "menge_4square",
    "menge_circle",
    "crowdnav_circle",
    "crowdnav_square",
    "steerbench_4way_confusion",
    "steerbench_curves",
    "steerbench_doorway_twoway",
    "steerbench_double_squeeze",
    "steerbench_frogger",
    "steerbench_oncoming_obstacle",
    "steerbench_simple",
    "steerbench_surprise",
    "steerbench_wall_squeeze",
    "menge_headon",
    "menge_swap",
    "menge_concave",
    "menge_bottleneck",
    "menge_goal_distance",
    "menge_stadium",
    "menge_maze",
)
#: Built-ins that take ``--n`` and ``--seed`` (others reject one or both in their factory).
_FIXED_BUILTINS = ("intersection",)
#: The registered controllers as listed in ``--help`` (tests check it against the registry).
CONTROLLER_HELP = (
    "geometric (default), mpc, ilqr, diffdrive, diffdrive_mpc, orca, cbf, apf, straight; "
    "NAME+shield for orca, cbf, apf, straight"
)

#: Bounds checked before simulating (a run beyond them would exhaust memory or time).
MAX_ROBOTS = 1_000_000
MAX_SEED = 2**63 - 1
#: Trajectory and target storage of a run, ``(max_steps + 1) * n * 2 * 8`` bytes each.
MAX_TRAJECTORY_BYTES = 4 * 2**30
#: Longest output directory name derived from a scenario name.
MAX_NAME_LENGTH = 64

_PICTURES = ("snapshots.png", "final.png", "animation.gif")
#: The interactive replay page (``run --html``, ``view``).
REPLAY_HTML = "replay.html"

#: Where a pip user finds the scenario file format (the loader's docstring).
_FORMAT_HELP = "python -m pydoc bvcnav.scenarios.loader"


class UsageError(ValueError):
    """Bad input found by the command line; ``main`` prints it on one line and exits 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump; main maps it to exit 2
        raise UsageError(f"{message} (see '{self.prog} --help')")


_EXIT_EPILOG = """\
Exit status: 0 all robots reached their goals; 1 some deadlocked or timed
out (files still written); 2 bad input (one line on stderr, nothing
written); 3 safety violated: robots closer than 2*safety_radius or outside
the workspace (files still written); 130 interrupted.
"""

_RUN_EPILOG = f"""\
SCENARIO is a TOML file (format: {_FORMAT_HELP}) or a built-in:
  intersection   3 robots crossing a square intersection (fixed; no --n/--seed)
  circle         N robots (default 100) on a circle swap to antipodes; the
                 radius is 20 m for N <= 100 and 20*N/100 m above, so the
                 spacing between neighbours stays that of Guo & Zuo
  random         N robots (default 50) with random starts and goals in a box
  cross          a 4-arm corridor cross as a union of convex regions; N = 4, 8
                 or 12 robots (default 12), each going to another arm
  cross_convex   the same cross as Guo & Zuo model it: its convex hull plus a
                 center region (robots may cut corners)
  bottleneck     two groups swap rooms through a doorway (N even, default 10)
  obstacles      N robots (default 30) cross a seeded field of convex obstacles
  formation      N unlabelled robots (default 100) from a grid spell "BVC" (CAPT
                 assignment, goal swaps)
  blocks_groups  RVO2's Blocks layout without obstacles: four groups (N = 100)
                 each sent to one shared corner point (goal slots laid out)
  warehouse      lifelong pick-and-drop among shelves: N robots (default 50)
                 get a new station on every arrival for 120 s
  mixed          a mixed fleet (radii 0.15 / 0.3 / 0.6 m, speeds 1.5 / 1.0 /
                 0.5 m/s): two groups cross (N = 60)
  mixed_circle   the same mix on a circle swap (N = 60)

Files written to DIR (default out/<scenario name>/, the name reduced to
letters, digits, '.', '_' and '-'):
  trajectory.npz  trajectory.csv  snapshots.png  final.png  animation.gif
  replay.html     (with --html: the interactive replay page, opens from disk)
  metrics.json    (written last: its presence means the run completed)

{_EXIT_EPILOG}
examples:
  bvcnav run intersection
  bvcnav run circle --n 50 --seed 3 --out out/c50
  bvcnav run random --n 20 --no-gif --quiet
  bvcnav run circle --html           also write out/circle/replay.html
  bvcnav run random --n 100000 --record-every 50 --no-gif
                                     keep every 50th step (and the last)
  bvcnav run my_scenario.toml --controller geometric --option KEY=VALUE
"""

_RENDER_EPILOG = """\
Re-draws snapshots.png, final.png and animation.gif in DIR from its
trajectory.npz (cells are recomputed from the saved positions). Exit
status 0, or 2 when DIR holds no readable trajectory.npz.

examples:
  bvcnav render out/intersection
  bvcnav render out/circle --no-gif
"""

_VIEW_EPILOG = """\
Writes DIR/replay.html (or --out FILE) from DIR's trajectory.npz: one
self-contained page (data and script inlined, no network) to play, pause,
scrub, pan and zoom the run, toggle cells, paths, targets and goals, and
click a robot for its id, status, speed and distances. Cells are recomputed
for every K-th step (--cells-every; default: every step up to 200,000
robot-cells, else the smallest K that fits). Exit status 0, or 2 when DIR
holds no readable trajectory.npz.

examples:
  bvcnav view out/circle
  bvcnav view out/circle --cells-every 5 --out circle.html
"""

_MAIN_EPILOG = f"""\
examples:
  bvcnav run intersection            simulate and write results to out/intersection/
  bvcnav run circle --n 100          Guo & Zuo's 100-robot circle swap
  bvcnav render out/circle           re-draw the pictures of a saved run
  bvcnav view out/circle             write out/circle/replay.html, the interactive replay
  bvcnav run --help                  all options of a command

{_EXIT_EPILOG}"""


# --------------------------------------------------------------------- argument types


def _int_in(name: str, low: int, high: int):
    """An argparse type: an integer in ``[low, high]``; the message names the flag."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer in [{low}, {high:,}], got {text}")
        return value

    parse.__name__ = name  # argparse names the type in some messages
    return parse


def _positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (used by ``bvcnav bench`` too)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _finite_values(key: str, value: object) -> None:
    """Reject NaN and infinities anywhere in an option value (controllers expect finite numbers)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"--option {key}: expected a finite number, got {value}")
    if isinstance(value, list):
        for item in value:
            _finite_values(key, item)
    if isinstance(value, dict):
        for item in value.values():
            _finite_values(key, item)


def parse_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` with VALUE a TOML or JSON literal -> ``(key, value)``.

    Raises
    ------
    UsageError
        For a missing ``=``, an unparsable value, or a non-finite number.

    Examples
    --------
    >>> parse_option("horizon=10"), parse_option("gains=[1.0, 2.5]"), parse_option('mode="fast"')
    (('horizon', 10), ('gains', [1.0, 2.5]), ('mode', 'fast'))
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise UsageError(f"--option {text!r}: expected KEY=VALUE")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except (tomllib.TOMLDecodeError, RecursionError):
        try:
            value = json.loads(raw)
        except (json.JSONDecodeError, RecursionError):
            raise UsageError(
                f"--option {key}: cannot parse {raw!r} as a TOML/JSON literal (quote strings: {key}='\"text\"')"
            ) from None
    _finite_values(key, value)
    return key, value


def _controller_options(pairs: list[str]) -> dict:
    options: dict = {}
    for text in pairs:
        key, value = parse_option(text)
        if key in options:
            raise UsageError(f"--option {key}: given twice")
        options[key] = value
    return options


# --------------------------------------------------------------------- validation


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _deadlock_options(pairs: list[str]):
    """DeadlockOptions from ``--deadlock KEY=VALUE`` pairs (None when none are given)."""
    if not pairs:
        return None
    from .navigation import DeadlockOptions

    names = {f.name for f in dataclasses.fields(DeadlockOptions)}
    options: dict = {}
    for text in pairs:
        try:
            key, value = parse_option(text)
        except UsageError as exc:  # the same parsing as --option, named after this flag
            raise UsageError(str(exc).replace("--option", "--deadlock", 1)) from None
        if key not in names:
            raise UsageError(f"--deadlock {key}: unknown navigation option (not a field of bvcnav.DeadlockOptions)")
        if key in options:
            raise UsageError(f"--deadlock {key}: given twice")
        options[key] = value
    try:
        return DeadlockOptions(**options)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"--deadlock: {exc}") from None


def _checked_controller(name: str, options: dict, scenario):
    """The controller, built and reset for ``scenario`` so that a bad name or option fails before the run.

    Any error of construction or reset (where controllers check their options
    against the scenario and allocate their solvers) is bad input; the message
    names the option that fails on its own, or the controller.
    """
    from .controllers import controller_for_kinematics, make_controller

    try:
        name = controller_for_kinematics(name, scenario)  # "geometric" means "diffdrive" for wheeled robots
        controller = make_controller(name, **options)
        controller.reset(scenario)
    except Exception as exc:
        message = _one_line(exc)
        if message.startswith(("controller", "--option")):
            raise UsageError(message) from None
        culprit = _failing_option(name, options, scenario) if len(options) > 1 else next(iter(options), None)
        where = f"--option {culprit}" if culprit is not None else f"--controller {name}"
        # our own option checks raise ValueError with a message naming the field; other
        # exceptions (a solver's TypeError, ...) keep their class name as a hint
        detail = message if isinstance(exc, ValueError) else f"{type(exc).__name__}: {message}"
        raise UsageError(f"{where}: {detail}") from None
    return controller


def _failing_option(name: str, options: dict, scenario) -> str | None:
    """The first option with which, alone, the controller fails to build or reset."""
    from .controllers import make_controller

    for key, value in options.items():
        try:
            make_controller(name, **{key: value}).reset(scenario)
        except Exception:
            return key
    return None


def _load_scenario_file(path: Path):
    from .scenarios import load_scenario

    try:
        return load_scenario(path)
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None


def _builtin_scenario(spec: str, n: int | None, seed: int | None, max_steps: int | None = None):
    import inspect

    from .scenarios import BUILTINS
    from .scenarios import circle as circle_scenario

    factory = cast(Callable[..., Any], BUILTINS[spec])
    # --max-steps goes to the generator, so its own size check sees the steps asked for
    extra = (
        {"max_steps": max_steps}
        if max_steps is not None and "max_steps" in inspect.signature(factory).parameters
        else {}
    )
    if spec in _FIXED_BUILTINS:
        for flag, value in (("--n", n), ("--seed", seed)):
            if value is not None:
                raise UsageError(f"{flag}: the {spec} scenario is fixed (3 robots, no randomness)")
        return factory(**extra)
    if spec == "circle":
        count = 100 if n is None else n
        # Keep Guo & Zuo's spacing (100 robots on a 20 m circle) for larger n.
        radius = 20.0 * max(count, 100) / 100
        return circle_scenario(n=count, radius=radius, seed=0 if seed is None else seed, **extra)
    kwargs = {k: v for k, v in (("n", n), ("seed", seed)) if v is not None}
    return factory(**kwargs, **extra)


def _scenario(args):
    """The scenario named by ``args.scenario`` with --n / --seed / --max-steps applied.

    Raises
    ------
    ValueError
        With a message naming the field (a :class:`~bvcnav.scenarios.ScenarioError`
        from the loader, or a :class:`UsageError` for the flags).
    """
    spec = args.scenario
    path = Path(spec)
    if not spec.strip() or "\0" in spec or (spec not in BUILTIN_NAMES and path.is_dir()):
        raise UsageError(f"SCENARIO: expected a built-in name or a .toml file, got {spec!r}")
    if spec not in BUILTIN_NAMES and (path.suffix == ".toml" or path.exists()):
        for flag, value in (("--n", args.n), ("--seed", args.seed)):
            if value is not None:
                raise UsageError(f"{flag}: applies only to the built-in scenarios, not to {spec}")
        make = lambda: _load_scenario_file(path)  # noqa: E731
    elif spec in BUILTIN_NAMES:
        make = lambda: _builtin_scenario(spec, args.n, args.seed, args.max_steps)  # noqa: E731
    else:
        raise UsageError(
            f"SCENARIO: {spec!r} is neither a built-in ({', '.join(sorted(BUILTIN_NAMES))}) nor an existing .toml file"
        )
    try:
        scenario = make()
        if args.max_steps is not None:
            scenario = scenario.replace(max_steps=args.max_steps)
    except ValueError as exc:
        # a built-in generator names its parameter; the user gave it as a flag
        for field, flag, value in (
            ("max_steps", "--max-steps", args.max_steps),
            ("n", "--n", args.n),
            ("seed", "--seed", args.seed),
        ):
            if value is not None and str(exc).startswith(f"{field}:"):
                raise UsageError(f"{flag}: {str(exc).removeprefix(f'{field}:').strip()}") from None
        raise
    except (ArithmeticError, TypeError, MemoryError, RecursionError) as exc:  # trouble inside validation
        raise UsageError(f"SCENARIO {spec}: {_one_line(exc)}") from None
    _check_run_size(
        scenario, "--max-steps" if args.max_steps is not None else "max_steps", getattr(args, "record_every", 1)
    )
    return scenario


def _check_run_size(scenario, field: str, record_every: int = 1) -> None:
    """The run's duration is finite and its recorded trajectory fits in :data:`MAX_TRAJECTORY_BYTES`.

    With ``--record-every K`` the run keeps ``ceil(steps / K) + 1`` configurations.
    """
    steps, n = scenario.max_steps, scenario.n_robots
    if not math.isfinite(steps * scenario.dt):
        raise UsageError(f"dt: {scenario.dt:g} s times {field} {steps} overflows")
    kept = -(-steps // record_every) + 1
    need = 2 * kept * n * 2 * 8
    if need > MAX_TRAJECTORY_BYTES:
        most = (MAX_TRAJECTORY_BYTES // (2 * n * 2 * 8) - 1) * record_every
        hint = "" if most < 1 else f"at most {most:,} steps for {n:,} robots"
        if record_every == 1:
            hint += ", or keep fewer steps with --record-every K"
        raise UsageError(
            f"{field}: {steps:,} steps of {n:,} robots need {need / 2**30:.1f} GiB of trajectory; {hint.lstrip(', ')}"
        )


_UNSAFE_NAME_CHARS = re.compile(r"[^A-Za-z0-9._-]+")


def safe_dirname(name: str) -> str:
    """A scenario name reduced to one safe path component (the default ``out/<name>``).

    Runs of characters other than letters, digits, ``.``, ``_`` and ``-`` become
    ``_``; leading dots and underscores are dropped (no ``..``, no hidden
    directory); the result is at most :data:`MAX_NAME_LENGTH` characters and
    never empty.

    Examples
    --------
    >>> safe_dirname("head_on"), safe_dirname("../../escaped"), safe_dirname("/etc/x y"), safe_dirname("..")
    ('head_on', 'escaped', 'etc_x_y', 'scenario')
    """
    component = _UNSAFE_NAME_CHARS.sub("_", name).lstrip("._")[:MAX_NAME_LENGTH].rstrip("._")
    return component or "scenario"


def _output_dir(out: str | None, scenario) -> Path:
    """The directory to write into; checked to be (or to be creatable as) a writable directory."""
    if out is None:
        path = Path("out") / safe_dirname(scenario.name)
    elif out.strip() == "":
        raise UsageError("--out: expected a directory, got ''")
    elif "\0" in out:
        raise UsageError("--out: the path contains a NUL character")
    else:
        path = Path(out)
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out: {path} exists and is not a directory")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"--out: {existing} is not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UsageError(f"--out: {existing} is not writable")
    return path


@dataclasses.dataclass(frozen=True)
class _RunPlan:
    """Everything ``bvcnav run`` needs, validated."""

    scenario: Any
    controller_name: str
    controller: Any
    options: dict
    out: Path
    record_every: int = 1
    deadlock: Any = None


def _plan(args) -> _RunPlan:
    """Validate every input of ``bvcnav run``; warnings raised meanwhile are shown only if it succeeds."""
    if args.cells_every is not None and not args.html:
        raise UsageError("--cells-every: applies only with --html")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        options = _controller_options(args.option)
        deadlock = _deadlock_options(args.deadlock)
        scenario = _scenario(args)
        out = _output_dir(args.out, scenario)
        controller = _checked_controller(args.controller, options, scenario)
    for w in caught:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    name = controller.name or args.controller
    return _RunPlan(scenario, name, controller, options, out, args.record_every, deadlock)


# --------------------------------------------------------------------- progress and output


def _terminal_columns() -> int:
    """Width of stderr's terminal; 80 when it reports 0 columns (some ptys) or none."""
    try:
        columns = os.get_terminal_size(sys.stderr.fileno()).columns
    except (OSError, ValueError, AttributeError):
        columns = 0
    return columns if columns > 0 else 80


class _Progress:
    """A tqdm bar on stderr that appears after 1 s; every method is a no-op when disabled.

    Parameters
    ----------
    total : int
    enabled : bool
    desc : str
    unit : str
        Shown as ``<desc>: <n>/<total> <unit>``.
    """

    #: Seconds before the bar appears (short runs show none).
    DELAY = 1.0

    def __init__(self, total: int, enabled: bool, desc: str, unit: str):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                file=sys.stderr,
                delay=self.DELAY,
                ncols=_terminal_columns(),
                leave=False,
                desc=desc,
                bar_format="{desc}: {n_fmt}/{total_fmt} " + unit + " |{bar}| {postfix} [{elapsed}<{remaining}]",
            )

    def set(self, n: int, postfix: str = "") -> None:
        if self.bar is not None:
            self.bar.n = n
            self.bar.set_postfix_str(postfix, refresh=False)
            self.bar.refresh()

    def describe(self, desc: str) -> None:
        if self.bar is not None:
            self.bar.set_description_str(desc, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _OptionErrors:
    """Wraps a controller so that a failure inside a step names the ``--option`` values.

    Everything else is delegated, so the simulation sees the wrapped controller.
    Some controllers allocate their solvers at the first step (a huge
    ``horizon`` fails only then): that becomes a :class:`UsageError`.

    Parameters
    ----------
    controller : Controller
    options : dict
        The options the controller was built with.
    """

    def __init__(self, controller, options: dict):
        self._controller = controller
        self._options = options

    def __getattr__(self, name):
        return getattr(self._controller, name)

    def reset(self, scenario) -> None:
        self._controller.reset(scenario)

    def step(self, inp):
        try:
            return self._controller.step(inp)
        except Exception as exc:
            if not self._options:
                raise
            given = ", ".join(f"--option {k}" for k in self._options)
            raise UsageError(
                f"{given}: the controller failed with them: {type(exc).__name__}: {_one_line(exc)}"
            ) from None


@contextlib.contextmanager
def _stdout_silenced(enabled: bool):
    """Send file descriptor 1 to /dev/null (C libraries such as OSQP print there directly)."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no file descriptor 1
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        _flush_c_stdout()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _flush_c_stdout() -> None:
    """Flush the C library's stdout buffer (text printed by compiled solvers)."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).fflush(None)


def _simulate(plan: _RunPlan, threads: int | None, show_progress: bool, quiet: bool):
    """Run the simulation with a progress bar of arrived robots; returns the result."""
    from .simulation import Simulator
    from .threads import set_threads

    scenario = plan.scenario
    bar = _Progress(scenario.n_robots, show_progress, f"{scenario.name}: arrived", "robots")
    limit = scenario.max_steps  # lifelong scenarios: replaced by their time budget below
    try:
        if threads is not None:
            set_threads(threads)
        with _stdout_silenced(quiet):
            sim = Simulator(
                scenario,
                cast(Any, _OptionErrors(plan.controller, plan.options)),
                record_every=plan.record_every,
                deadlock=plan.deadlock,
            )
            limit = sim.step_limit
            while sim.step_count < limit and not sim.done:
                sim.step()
                if show_progress:
                    bar.set(int(sim.reached.sum()), f"step {sim.step_count}/{limit}")
            result = sim.result()
    finally:
        if threads is not None:
            set_threads(None)
        bar.close()
    # simulate() records the options it was given; here they went to the controller instance.
    return dataclasses.replace(
        result, controller=plan.controller_name, options={**result.options, "controller_options": dict(plan.options)}
    )


def _render(result, out: Path, *, gif: bool, show_progress: bool) -> dict[str, float]:
    """Write the pictures into ``out`` atomically; returns seconds spent per file."""
    from . import viz
    from .io import atomic_path

    frames = len(viz.frame_steps(result)) if gif else 0
    bar = _Progress(2 + frames, show_progress, "rendering", "parts")
    timings = {}
    figures: tuple[tuple[str, Callable[..., Any]], ...] = (
        ("snapshots.png", viz.snapshots_figure),
        ("final.png", viz.trajectories_figure),
    )
    try:
        for k, (name, make) in enumerate(figures):
            bar.describe(f"rendering {name}")
            t0 = time.perf_counter()
            with atomic_path(out / name) as tmp:
                viz.save_png(make(result), tmp)
            timings[name] = time.perf_counter() - t0
            bar.set(k + 1)
        if gif:
            bar.describe("rendering animation.gif")
            t0 = time.perf_counter()
            with atomic_path(out / "animation.gif") as tmp:
                viz.animate(result, tmp, progress=lambda k, n: bar.set(2 + k, f"frame {k}/{n}"))
            timings["animation.gif"] = time.perf_counter() - t0
    finally:
        bar.close()
    return timings


def _safety_violations(metrics: dict) -> int:
    return int(metrics.get("collisions", 0)) + int(metrics.get("workspace_violations", 0))


def _exit_status(metrics: dict) -> int:
    if _safety_violations(metrics):
        return EXIT_UNSAFE
    return EXIT_OK if metrics["success"] else EXIT_INCOMPLETE


def _summary(result, out: Path, files: list[str], timings: dict[str, float], wall: float) -> str:
    """The lines printed after a run: status, safety, makespan, times, files."""
    import numpy as np

    m = result.metrics
    sc = result.scenario
    from .simulation import STATUSES

    status = np.asarray(result.status)
    shown = [s for s in STATUSES if s != "removed" or (status == s).any()]  # "removed": fleet changes only
    counts = ", ".join(f"{s} {int(np.count_nonzero(status == s))}" for s in shown)
    held = getattr(result, "held_by", None)
    if held is not None and not m["success"]:  # why the unfinished robots stand: the rules holding them
        held = np.asarray(held)[status != "reached"]
        names, n_held = np.unique(held[held != ""], return_counts=True)
        if len(names):
            counts += "; held by " + ", ".join(f"{k} {c}" for k, c in zip(names, n_held, strict=True))
    limit = 2 * sc.safety_radius
    dmin = m["min_distance"]
    ok = "ok" if not m["collisions"] else "VIOLATED"
    makespan = f"{m['makespan_s']:.1f} s" if m["makespan_s"] is not None else "- (not all robots reached)"
    lines = [
        f"bvcnav {__version__}: scenario {sc.name}, {sc.n_robots} robots, controller {result.controller}",
        f"  status        {counts}  ({'success' if m['success'] else 'FAILED'})",
        (
            f"  min distance  {m.get('min_normalised_distance', float('nan')):.4f} of r_i + r_j (>= 1 safe)  [{ok}]; "
            f"collisions {m['collisions']}"
            if sc.radii is not None
            else f"  min distance  {dmin:.4f} m  vs 2*r_s = {limit:.4f} m  [{ok}]; collisions {m['collisions']}"
        ),
        f"  workspace     {m['workspace_violations']} violations",
        f"  makespan      {makespan}  ({result.steps} steps of {sc.dt:g} s)",
        f"  step time     {m['mean_step_ms']:.2f} ms mean; deadlock events {m['deadlock_events']}",
        f"  wall time     {wall:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in timings.items())})",
        f"  files         {out}/: {' '.join(files)}",
    ]
    if _safety_violations(m):
        lines.append("  SAFETY VIOLATED: exit status 3")
    if "animation.gif" not in timings and (out / "animation.gif").exists():
        lines.append("  note          animation.gif is from an earlier run (not rewritten: --no-gif)")
    return "\n".join(lines)


def _cmd_run(args) -> int:
    from .space3d.cli3d import run_3d, wants_3d  # standard library only

    if wants_3d(args.scenario):
        if args.record_every != 1:
            raise UsageError("--record-every: 3D scenarios record every step (not supported for them yet)")
        if args.deadlock:
            raise UsageError("--deadlock: applies to 2D scenarios (3D swarms have no navigation layer options)")
        return run_3d(args)
    t_start = time.perf_counter()
    plan = _plan(args)  # everything validated before anything is written

    from .io import METRICS_JSON, TRAJECTORY_CSV, TRAJECTORY_NPZ, remove_stale_temporaries, save_result

    show_progress = not args.quiet and sys.stderr.isatty()
    t_plan = time.perf_counter()
    result = _simulate(plan, args.threads, show_progress, args.quiet)
    timings = {"validate": t_plan - t_start, "simulate": time.perf_counter() - t_plan}

    out = plan.out
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        remove_stale_temporaries(out)
        (out / METRICS_JSON).unlink(missing_ok=True)  # absent until this run is complete
        timings.update(_render(result, out, gif=not args.no_gif, show_progress=show_progress))
        if args.html:
            timings[REPLAY_HTML] = _write_replay(result, out / REPLAY_HTML, args.cells_every)
        t_save = time.perf_counter()
        save_result(result, out)  # npz, csv, then metrics.json last
        timings["save"] = time.perf_counter() - t_save
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if still empty
        raise
    extra = ["goals.csv"] if result.goal_history is not None else []
    pictures = [f for f in (*_PICTURES, REPLAY_HTML) if f in timings]
    files = [TRAJECTORY_NPZ, TRAJECTORY_CSV, *extra, *pictures, METRICS_JSON]
    if not args.quiet:
        print(_summary(result, out, files, timings, time.perf_counter() - t_start))
    return _exit_status(result.metrics)


def _cmd_render(args) -> int:
    from .io import load_result, remove_stale_temporaries

    t_start = time.perf_counter()
    out = Path(args.dir)
    from .space3d.output import is_3d_npz

    if is_3d_npz(out / "trajectory.npz"):
        from .space3d.output import load_result_3d
        from .viz.space3d import save_pictures_3d

        remove_stale_temporaries(out)
        save_pictures_3d(load_result_3d(out), out, gif=not args.no_gif)
        if not args.quiet:
            print(f"bvcnav render: {out}/ (3D); {time.perf_counter() - t_start:.1f} s")
        return EXIT_OK
    result = load_result(out)
    remove_stale_temporaries(out)
    show_progress = not args.quiet and sys.stderr.isatty()
    timings = _render(result, out, gif=not args.no_gif, show_progress=show_progress)
    if not args.quiet:
        files = ", ".join(f"{k} ({v:.1f} s)" for k, v in timings.items())
        print(f"bvcnav render: {out}/: {files}; {time.perf_counter() - t_start:.1f} s")
    return EXIT_OK


def _write_replay(result, path: Path, cells_every: int | None) -> float:
    """Write the replay page to ``path`` atomically; returns the seconds it took."""
    from .viz.replay import write_replay

    t0 = time.perf_counter()
    write_replay(result, path, cells_every)
    return time.perf_counter() - t0


def _view_target(args) -> Path:
    """Where ``bvcnav view`` writes: ``--out FILE`` or ``DIR/replay.html``; checked before any work."""
    if args.out is None:
        return Path(args.dir) / REPLAY_HTML
    if not args.out.strip() or "\0" in args.out:
        raise UsageError(f"--out: expected a file name, got {args.out!r}")
    path = Path(args.out)
    if path.is_dir():
        raise UsageError(f"--out: {path} is a directory (expected a file such as {path / REPLAY_HTML})")
    if not path.parent.is_dir():
        raise UsageError(f"--out: {path.parent} is not an existing directory")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise UsageError(f"--out: {path.parent} is not writable")
    return path


def _cmd_view(args) -> int:
    from .io import load_result

    t_start = time.perf_counter()
    target = _view_target(args)
    result = load_result(Path(args.dir))
    _write_replay(result, target, args.cells_every)
    if not args.quiet:
        size = target.stat().st_size / 2**20
        wall = time.perf_counter() - t_start
        print(f"bvcnav view: {target} ({size:.1f} MiB, {wall:.1f} s); open it in a browser")
    if args.open:
        import webbrowser

        webbrowser.open(target.resolve().as_uri())
    return EXIT_OK


# --------------------------------------------------------------------- parser


def _add_run_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="simulate a scenario and write results and pictures",
        description="Simulate SCENARIO and write metrics, trajectories and pictures to DIR.",
        epilog=_RUN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="TOML file or built-in name ("
        + ", ".join(BUILTIN_NAMES)
        + "; 3D: sphere, formation3d, layers, rvo2_sphere)",
    )
    p.add_argument("--controller", default="geometric", metavar="NAME", help=f"controller: {CONTROLLER_HELP}")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="controller option, VALUE a TOML/JSON literal (10, 0.5, true, [1, 2], '\"text\"'); repeatable",
    )
    p.add_argument(
        "--deadlock",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="navigation option (a field of bvcnav.DeadlockOptions: right_offset=false, "
        "route_carrot_steps=2, ...), VALUE a TOML/JSON literal; repeatable",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default out/<scenario name>/)")
    p.add_argument(
        "--seed", type=_int_in("seed", 0, MAX_SEED), metavar="S", help="random seed of a built-in (default 0)"
    )
    p.add_argument("--n", type=_int_in("n", 1, MAX_ROBOTS), metavar="N", help="number of robots of a built-in")
    p.add_argument(
        "--max-steps", type=_int_in("max-steps", 1, 10**9), metavar="K", help="override the scenario's max_steps"
    )
    p.add_argument(
        "--threads",
        type=_int_in("threads", 1, 4096),
        metavar="T",
        help="kernel threads for runs of >= 2,048 robots (default: all cores)",
    )
    p.add_argument(
        "--record-every",
        type=_int_in("record-every", 1, 10**9),
        default=1,
        metavar="K",
        help="keep every K-th step in the trajectory files and pictures (always the first and the last; "
        "metrics still cover every step; default 1)",
    )
    p.add_argument("--no-gif", action="store_true", help="skip animation.gif (the slowest file)")
    p.add_argument("--html", action="store_true", help="also write replay.html, the interactive replay page")
    _add_cells_every(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary, no solver output")
    p.set_defaults(func=_cmd_run)


def _add_cells_every(p) -> None:
    p.add_argument(
        "--cells-every",
        type=_int_in("cells-every", 1, 10**9),
        metavar="K",
        help="replay page: store the cells of every K-th step (default: all up to 200,000 robot-cells)",
    )


def _add_view_parser(sub) -> None:
    p = sub.add_parser(
        "view",
        help="write the interactive replay page of a saved run",
        description="Write replay.html, an interactive replay of a run saved by 'bvcnav run'.",
        epilog=_VIEW_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dir", metavar="DIR", help="a directory holding trajectory.npz")
    _add_cells_every(p)
    p.add_argument("--out", metavar="FILE", help="the page to write (default DIR/replay.html)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.add_argument("--quiet", action="store_true", help="no summary line")
    p.set_defaults(func=_cmd_view)


def _add_render_parser(sub) -> None:
    p = sub.add_parser(
        "render",
        help="re-draw the pictures of a saved run",
        description="Re-draw the PNGs and the GIF of a run saved by 'bvcnav run'.",
        epilog=_RENDER_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dir", metavar="DIR", help="a directory holding trajectory.npz")
    p.add_argument("--no-gif", action="store_true", help="skip animation.gif")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_cmd_render)


def _add_bench_parser(sub, command: str | None) -> None:
    """Register ``bvcnav bench``: the real parser only when it is the command (its module imports
    the whole package); otherwise a placeholder so that ``bvcnav --help`` lists it."""
    if command == "bench":
        try:
            from .bench.cli import add_parser
        except ImportError:
            return
        add_parser(sub)
    else:
        sub.add_parser("bench", help="run a benchmark suite: scenarios x controllers x seeds")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``bvcnav`` argument parser with every subcommand registered.

    Parameters
    ----------
    argv : list of str, optional
        The arguments to be parsed; when given, the ``bench`` subcommand is
        imported only if it is the command (keeps ``--version`` and ``run`` light).
    """
    parser = _Parser(
        prog="bvcnav",
        description="Multi-robot collision avoidance with Buffered Voronoi Cells.",
        epilog=_MAIN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"bvcnav {__version__}")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
    _add_run_parser(sub)
    _add_render_parser(sub)
    _add_view_parser(sub)
    command = next((a for a in argv if not a.startswith("-")), None) if argv is not None else "bench"
    _add_bench_parser(sub, command)
    return parser


def _exit_on_interrupt() -> None:
    """On SIGINT print one line and exit 130 immediately.

    A ``KeyboardInterrupt`` raised at an arbitrary point can land in a
    ``finally`` clause, a finaliser or a library thread and print a traceback
    there; exiting from the handler cannot. Files are written to temporary
    names and renamed into place, so nothing half-written is left under a
    final name, and the next run removes the temporaries.
    """
    import signal

    def handler(signum, frame):
        os.write(2, b"bvcnav: interrupted\n")
        os._exit(EXIT_INTERRUPTED)

    with contextlib.suppress(ValueError):  # not the main thread: keep the default
        signal.signal(signal.SIGINT, handler)


def _error(message: str) -> int:
    print(f"bvcnav: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: list[str] | None = None) -> int:
    """Run the ``bvcnav`` command line; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    if argv is None:  # the real command line: Ctrl-C ends it at once, whatever it was doing
        _exit_on_interrupt()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = build_parser(argv).parse_args(argv)
        return int(args.func(args))
    except SystemExit as exc:  # --help / --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except ValueError as exc:  # UsageError, ScenarioError, bad result files
        return _error(_one_line(exc))
    except OSError as exc:  # e.g. the output directory is not writable
        where = f" {exc.filename}" if exc.filename else ""
        return _error(f"cannot access{where}: {exc.strerror or exc}")
    except KeyboardInterrupt:
        print("bvcnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
