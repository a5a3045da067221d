"""The ``bvcnav`` command line: parse arguments, call the library, write files.

Subcommands are registered by small ``_add_*_parser(sub)`` functions; each sets
``func(args) -> int`` (the exit code), which :func:`main` calls. Exit codes:

* 0 -- every robot reached its goal (``run``), or the command succeeded;
* 1 -- the run ended with robots deadlocked or timed out (results are written);
* 2 -- bad input (bad flag, invalid scenario, unknown built-in, controller or
  option): one line ``bvcnav: error: <message>`` on stderr and nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from . import __version__
from .controllers import available_controllers, make_controller
from .scenarios import BUILTINS, Scenario, load_scenario
from .scenarios import circle as circle_scenario

__all__ = ["main", "build_parser"]

#: Files written by ``bvcnav run`` besides the pictures.
_PICTURES = ("snapshots.png", "final.png", "animation.gif")


class _UsageError(Exception):
    """Raised by the parser instead of printing usage and exiting."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump; main maps it to exit 2
        raise _UsageError(f"{message} (see '{self.prog} --help')")


_RUN_EPILOG = """\
SCENARIO is a TOML file (see docs/cli.md for the format) or a built-in:
  intersection   3 robots crossing a square intersection (fixed; no --n/--seed)
  circle         N robots (default 100) on a circle swap to antipodes; the
                 radius is 20 m for N <= 100 and 20*N/100 m above, so the
                 spacing between neighbours stays that of the spec
  random         N robots (default 50) with random starts and goals in a box
  cross          a 4-arm corridor cross as a union of convex regions; N = 4, 8
                 or 12 robots (default 12), each going to another arm
  cross_convex   the same cross as the spec models it: its convex hull plus a
                 center region (robots may cut corners)
  bottleneck     two groups swap rooms through a doorway (N even, default 10)
  obstacles      N robots (default 30) cross a seeded field of convex obstacles

Files written to DIR (default out/<scenario name>/):
  trajectory.npz  trajectory.csv  snapshots.png  final.png  animation.gif
  metrics.json    (written last: its presence means the run completed)

Exit status: 0 all robots reached their goals, 1 some deadlocked or timed
out (files still written), 2 bad input (nothing written).

examples:
  bvcnav run intersection
  bvcnav run circle --n 50 --seed 3 --out out/c50
  bvcnav run random --n 20 --no-gif --quiet
  bvcnav run my_scenario.toml --controller geometric --option KEY=VALUE
"""

_RENDER_EPILOG = """\
Re-draws snapshots.png, final.png and animation.gif in DIR from its
trajectory.npz (cells are recomputed from the saved positions).

examples:
  bvcnav render out/intersection
  bvcnav render out/circle --no-gif
"""

_MAIN_EPILOG = """\
examples:
  bvcnav run intersection            simulate and write results to out/intersection/
  bvcnav run circle --n 100          the spec's 100-robot circle swap
  bvcnav render out/circle           re-draw the pictures of a saved run
  bvcnav run --help                  all options of a command
"""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def parse_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` with VALUE a TOML or JSON literal -> ``(key, value)``.

    Examples
    --------
    >>> parse_option("horizon=10"), parse_option("gains=[1.0, 2.5]"), parse_option('mode="fast"')
    (('horizon', 10), ('gains', [1.0, 2.5]), ('mode', 'fast'))
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"--option {text!r}: expected KEY=VALUE")
    raw = raw.strip()
    try:
        return key, tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        raise ValueError(
            f"--option {key}: cannot parse {raw!r} as a TOML/JSON literal (quote strings: {key}='\"text\"')"
        ) from None


def _controller_options(pairs: list[str]) -> dict:
    options: dict = {}
    for text in pairs:
        key, value = parse_option(text)
        if key in options:
            raise ValueError(f"--option {key}: given twice")
        options[key] = value
    return options


def _scenario(args) -> Scenario:
    """The scenario named by ``args.scenario`` with --n / --seed / --max-steps applied."""
    spec = args.scenario
    path = Path(spec)
    if spec not in BUILTINS and (path.suffix == ".toml" or path.exists()):
        for flag, value in (("--n", args.n), ("--seed", args.seed)):
            if value is not None:
                raise ValueError(f"{flag}: applies only to the built-in scenarios circle and random, not to {spec}")
        scenario = load_scenario(path)
    elif spec == "intersection":
        for flag, value in (("--n", args.n), ("--seed", args.seed)):
            if value is not None:
                raise ValueError(f"{flag}: the intersection scenario is fixed (3 robots, no randomness)")
        scenario = BUILTINS["intersection"]()
    elif spec == "circle":
        n = 100 if args.n is None else args.n
        # Keep the spec's spacing (100 robots on a 20 m circle) for larger n.
        radius = 20.0 * max(n, 100) / 100
        scenario = circle_scenario(n=n, radius=radius, seed=0 if args.seed is None else args.seed)
    elif spec in BUILTINS:
        kwargs = {k: v for k, v in (("n", args.n), ("seed", args.seed)) if v is not None}
        scenario = BUILTINS[spec](**kwargs)
    else:
        raise ValueError(
            f"SCENARIO: {spec!r} is neither a built-in ({', '.join(sorted(BUILTINS))}) nor an existing .toml file"
        )
    if args.max_steps is not None:
        scenario = scenario.replace(max_steps=args.max_steps)
    return scenario


def _progress_bar(total: int, enabled: bool, unit: str = "step"):
    """A tqdm bar on stderr that appears only after 1 s; None when disabled."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr, delay=1.0, dynamic_ncols=True, leave=False)


def _render(result, out: Path, *, gif: bool, show_progress: bool) -> dict[str, float]:
    """Write the pictures into ``out`` atomically; returns seconds spent per file."""
    from . import viz
    from .io import atomic_path

    timings = {}
    t0 = time.perf_counter()
    with atomic_path(out / "snapshots.png") as tmp:
        viz.save_png(viz.snapshots_figure(result), tmp)
    timings["snapshots.png"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with atomic_path(out / "final.png") as tmp:
        viz.save_png(viz.trajectories_figure(result), tmp)
    timings["final.png"] = time.perf_counter() - t0
    if gif:
        t0 = time.perf_counter()
        frames = len(viz.frame_steps(result))
        bar = _progress_bar(frames, show_progress, unit="frame")
        if bar is not None:
            bar.set_description("animation.gif")
        try:
            with atomic_path(out / "animation.gif") as tmp:
                viz.animate(result, tmp, progress=None if bar is None else lambda k, n: bar.update(1))
        finally:
            if bar is not None:
                bar.close()
        timings["animation.gif"] = time.perf_counter() - t0
    else:
        (out / "animation.gif").unlink(missing_ok=True)  # never leave a GIF of an older run
    return timings


def _summary(result, out: Path, files: list[str], timings: dict[str, float], wall: float) -> str:
    m = result.metrics
    sc = result.scenario
    status = np.asarray(result.status)
    counts = ", ".join(f"{s} {int(np.count_nonzero(status == s))}" for s in ("reached", "deadlock", "timeout"))
    limit = 2 * sc.safety_radius
    dmin = m["min_distance"]
    ok = "ok" if dmin >= limit - 1e-9 else "VIOLATED"
    makespan = f"{m['makespan_s']:.1f} s" if m["makespan_s"] is not None else "- (not all robots reached)"
    render = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
    lines = [
        f"bvcnav {__version__}: scenario {sc.name}, {sc.n_robots} robots, controller {result.controller}",
        f"  status        {counts}  ({'success' if m['success'] else 'FAILED'})",
        f"  min distance  {dmin:.4f} m  vs 2*r_s = {limit:.4f} m  [{ok}]; collisions {m['collisions']}",
        f"  makespan      {makespan}  ({result.steps} steps of {sc.dt:g} s)",
        f"  step time     {m['mean_step_ms']:.2f} ms mean; deadlock events {m['deadlock_events']}",
        f"  wall time     {wall:.1f} s (rendering: {render or 'none'})",
        f"  files         {out}/: {' '.join(files)}",
    ]
    return "\n".join(lines)


def _cmd_run(args) -> int:
    from .io import METRICS_JSON, TRAJECTORY_CSV, TRAJECTORY_NPZ, save_result
    from .simulation import simulate

    t_start = time.perf_counter()
    # Validate everything before anything is written.
    scenario = _scenario(args)
    options = _controller_options(args.option)
    make_controller(args.controller, **options)
    out = Path(args.out) if args.out is not None else Path("out") / scenario.name
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")

    from .threads import set_threads

    show_progress = not args.quiet and sys.stderr.isatty()
    bar = _progress_bar(scenario.max_steps, show_progress)
    if bar is not None:
        bar.set_description(scenario.name)
    try:
        if args.threads is not None:
            set_threads(args.threads)
        result = simulate(
            scenario, args.controller, progress=None if bar is None else lambda k, n: bar.update(k - bar.n), **options
        )
    finally:
        if args.threads is not None:
            set_threads(None)
        if bar is not None:
            bar.close()

    out.mkdir(parents=True, exist_ok=True)
    (out / METRICS_JSON).unlink(missing_ok=True)  # absent until this run is complete
    timings = _render(result, out, gif=not args.no_gif, show_progress=show_progress)
    save_result(result, out)  # npz, csv, then metrics.json last
    files = [TRAJECTORY_NPZ, TRAJECTORY_CSV, *[f for f in _PICTURES if f in timings], METRICS_JSON]
    if not args.quiet:
        print(_summary(result, out, files, timings, time.perf_counter() - t_start))
    return 0 if result.metrics["success"] else 1


def _cmd_render(args) -> int:
    from .io import load_result

    t_start = time.perf_counter()
    out = Path(args.dir)
    result = load_result(out)
    show_progress = not args.quiet and sys.stderr.isatty()
    timings = _render(result, out, gif=not args.no_gif, show_progress=show_progress)
    if not args.quiet:
        files = ", ".join(f"{k} ({v:.1f} s)" for k, v in timings.items())
        print(f"bvcnav render: {out}/: {files}; {time.perf_counter() - t_start:.1f} s")
    return 0


def _add_run_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="simulate a scenario and write results and pictures",
        description="Simulate SCENARIO and write metrics, trajectories and pictures to DIR.",
        epilog=_RUN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", metavar="SCENARIO", help="TOML file or built-in name (" + ", ".join(BUILTINS) + ")")
    p.add_argument(
        "--controller",
        default="geometric",
        metavar="NAME",
        help=f"controller (default geometric; available: {', '.join(available_controllers())})",
    )
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="controller option, VALUE a TOML/JSON literal (10, 0.5, true, [1, 2], '\"text\"'); repeatable",
    )
    p.add_argument("--out", metavar="DIR", help="output directory (default out/<scenario name>/)")
    p.add_argument("--seed", type=_int, metavar="S", help="random seed of a built-in (circle, random; default 0)")
    p.add_argument("--n", type=_positive_int, metavar="N", help="number of robots of a built-in (circle, random)")
    p.add_argument("--max-steps", type=_positive_int, metavar="K", help="override the scenario's max_steps")
    p.add_argument(
        "--threads",
        type=_positive_int,
        metavar="T",
        help="kernel threads for runs of >= 2,048 robots (default: all cores)",
    )
    p.add_argument("--no-gif", action="store_true", help="skip animation.gif (the slowest file)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_cmd_run)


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


def build_parser() -> argparse.ArgumentParser:
    """The ``bvcnav`` argument parser with every subcommand registered."""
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
    try:
        from .bench.cli import add_parser as _add_bench
    except ImportError:
        _add_bench = None
    if _add_bench:
        _add_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``bvcnav`` command line; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except SystemExit as exc:  # --help / --version
        return exc.code if isinstance(exc.code, int) else 0
    except (_UsageError, ValueError) as exc:  # ScenarioError is a ValueError
        message = " ".join(str(exc).split())  # exactly one line
        print(f"bvcnav: error: {message}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. the output directory is not writable
        where = f" {exc.filename}" if exc.filename else ""
        print(f"bvcnav: error: cannot write{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bvcnav: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
