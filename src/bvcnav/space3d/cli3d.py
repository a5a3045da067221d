"""``bvcnav run`` for 3D scenarios: the built-ins sphere, formation, layers and 3D TOML files.

Writes into DIR: ``trajectory.npz`` (positions ``(T+1, N, 3)``),
``trajectory.csv`` (``step,t,robot,x,y,z``), ``snapshots.png`` (mplot3d
start / middle / end), ``projections.png`` (top and side views),
``final.png``, ``animation.gif``, and ``metrics.json`` last. Exit statuses as
in 2D. This module imports only the standard library at import time.
"""

from __future__ import annotations

import contextlib
import sys
import time
import tomllib
from pathlib import Path

__all__ = ["BUILTIN_NAMES_3D", "wants_3d", "run_3d"]

#: Built-in 3D scenarios of ``bvcnav run``.
BUILTIN_NAMES_3D = ("sphere", "formation3d", "layers", "rvo2_sphere")


def wants_3d(spec: str) -> bool:
    """Whether ``bvcnav run SPEC`` is a 3D run: a 3D built-in, or a readable TOML file describing a 3D scenario."""
    if spec in BUILTIN_NAMES_3D:
        return True
    path = Path(spec)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False  # the 2D path reports the problem
    from .scenario import is_3d_document

    return is_3d_document(data)


def _builtin(spec: str, n: int | None, seed: int | None):
    from ..cli import UsageError
    from . import builtin

    if spec == "sphere":
        kwargs: dict = {"n": 100 if n is None else n}
        if seed is not None:
            kwargs["seed"] = seed
        return builtin.sphere(**kwargs)
    if seed is not None:
        raise UsageError(f"--seed: the {spec} scenario has no randomness")
    if spec == "rvo2_sphere":
        if n is not None:
            raise UsageError("--n: the rvo2_sphere scenario has a fixed number of agents (809)")
        return builtin.rvo2_sphere()
    if spec == "formation3d":
        return builtin.formation() if n is None else builtin.formation(max(2, round(n ** (1 / 3))))
    return builtin.layers() if n is None else builtin.layers(max(1, round((n / 2) ** 0.5)))


def _scenario(args):
    from ..cli import UsageError
    from ..scenarios import load_scenario

    if args.scenario in BUILTIN_NAMES_3D:
        sc = _builtin(args.scenario, args.n, args.seed)
    else:
        for flag, value in (("--n", args.n), ("--seed", args.seed)):
            if value is not None:
                raise UsageError(f"{flag}: applies only to the built-in scenarios, not to {args.scenario}")
        sc = load_scenario(args.scenario)
    if args.max_steps is not None:
        try:
            sc = sc.replace(max_steps=args.max_steps)
        except ValueError as exc:
            raise UsageError(f"--max-steps: {str(exc).removeprefix('max_steps:').strip()}") from None
    return sc


def _summary(result, out: Path, wall: float) -> str:
    import numpy as np

    m, sc = result.metrics, result.scenario
    status = np.asarray(result.status)
    counts = ", ".join(f"{s} {int(np.count_nonzero(status == s))}" for s in ("reached", "deadlock", "timeout"))
    ok = "ok" if not m["collisions"] else "VIOLATED"
    makespan = f"{m['makespan_s']:.1f} s" if m["makespan_s"] is not None else "- (not all robots reached)"
    lines = [
        f"bvcnav: 3D scenario {sc.name}, {sc.n_robots} robots, downwash {sc.downwash:g}, "
        f"controller {result.controller}",
        f"  status        {counts}  ({'success' if m['success'] else 'FAILED'})",
        f"  min distance  {m['min_distance']:.4f} m (z scaled by 1/downwash) vs 2*r_s = {2 * sc.safety_radius:.4f} m"
        f"  [{ok}]; collisions {m['collisions']}",
        f"  workspace     {m['workspace_violations']} violations",
        f"  makespan      {makespan}  ({result.steps} steps of {sc.dt:g} s)",
        f"  step time     {m['mean_step_ms']:.2f} ms mean; deadlock events {m['deadlock_events']}",
        f"  wall time     {wall:.1f} s",
        f"  files         {out}/",
    ]
    if m["collisions"] or m["workspace_violations"]:
        lines.append("  SAFETY VIOLATED: exit status 3")
    return "\n".join(lines)


def run_3d(args) -> int:
    """``bvcnav run`` for a 3D scenario; returns the exit status (0, 1, 3; ValueError for bad input: 2)."""
    from ..cli import EXIT_INCOMPLETE, EXIT_OK, EXIT_UNSAFE, UsageError, _controller_options, _output_dir, _Progress
    from .simulation import CONTROLLERS_3D

    t0 = time.perf_counter()
    options = _controller_options(args.option)
    scenario = _scenario(args)
    if args.controller not in CONTROLLERS_3D:
        raise UsageError(f"--controller: 3D scenarios support {', '.join(CONTROLLERS_3D)}, got {args.controller!r}")
    out = _output_dir(args.out, scenario)
    from .simulation import Simulator3D

    sim = Simulator3D(scenario, args.controller, **options)  # rejects unknown options before anything is written
    show = not args.quiet and sys.stderr.isatty()
    bar = _Progress(scenario.n_robots, show, f"{scenario.name}: arrived", "robots")
    try:
        while sim.step_count < scenario.max_steps and not sim.done:
            sim.step()
            if show:
                bar.set(int(sim.reached.sum()), f"step {sim.step_count}/{scenario.max_steps}")
    finally:
        bar.close()
    result = sim.result()

    from ..io import remove_stale_temporaries
    from ..viz.space3d import save_pictures_3d
    from .output import save_result_3d

    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        remove_stale_temporaries(out)
        (out / "metrics.json").unlink(missing_ok=True)
        save_pictures_3d(result, out, gif=not args.no_gif)
        save_result_3d(result, out)
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()
        raise
    if not args.quiet:
        print(_summary(result, out, time.perf_counter() - t0))
    m = result.metrics
    if m["collisions"] or m["workspace_violations"]:
        return EXIT_UNSAFE
    return EXIT_OK if m["success"] else EXIT_INCOMPLETE
