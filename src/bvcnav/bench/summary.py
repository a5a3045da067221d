"""``results.csv`` -> ``summary.md`` and plots (matplotlib is imported only in :func:`write_plots`).

Outcome of one run (each run has exactly one):

* ``success``   -- every robot reached its goal, with no collision and no
  workspace violation;
* ``collision`` -- some pair came closer than ``2 r_s`` (or a robot left the
  workspace) at any step, whether or not the robots arrived;
* ``deadlock``  -- no collision, but robots ended flagged as deadlocked;
* ``timeout``   -- no collision, no deadlock, but not all robots arrived within
  ``max_steps``.

Table columns (per scenario and controller, over seeds): success / collision /
deadlock / timeout rates; mean collision count (robot pairs closer than
``2 r_s``, summed over steps); the smallest minimum distance of any run; mean
makespan of the successful runs; mean path-length ratio (travelled / straight
line); mean squared jerk if the runs report ``mean_sq_jerk``; mean ms per step
(all robots); mean wall and CPU time per run (CPU time is the fairer
number on a shared machine).
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path

__all__ = ["read_results", "outcome", "write_summary", "summary_markdown", "write_plots", "OUTCOMES"]

OUTCOMES = ("success", "collision", "deadlock", "timeout")


def _parse(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_results(path) -> list[dict]:
    """Rows of a ``results.csv`` with numbers and booleans parsed."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    out = []
    for row in rows:
        parsed = {k: _parse(v) for k, v in row.items()}
        parsed["scenario"] = row["scenario"]
        parsed["controller"] = row["controller"]
        out.append(parsed)
    return out


def outcome(row: dict) -> str:
    """``success``, ``collision``, ``deadlock`` or ``timeout`` (see the module docstring)."""
    if (row.get("collisions") or 0) > 0 or (row.get("workspace_violations") or 0) > 0:
        return "collision"
    if row.get("success"):
        return "success"
    if (row.get("deadlocked") or 0) > 0:
        return "deadlock"
    return "timeout"


def _mean(values):
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(values) / len(values) if values else None


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _pct(k: int, n: int) -> str:
    return f"{100 * k / n:.0f}%" if n else "-"


def _group(rows, key):
    groups: dict = defaultdict(list)
    for r in rows:
        groups[key(r)].append(r)
    return groups


def _table(rows: list[dict], first: str, key) -> list[str]:
    jerk = any(r.get("mean_sq_jerk") is not None for r in rows)
    head = [
        first,
        "runs",
        "success",
        "collision",
        "deadlock",
        "timeout",
        "collisions",
        "min dist m",
        "makespan s",
        "path ratio",
        *(["mean sq jerk"] if jerk else []),
        "ms/step",
        "wall s",
        "cpu s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, group in _group(rows, key).items():
        n = len(group)
        counts = {o: sum(outcome(r) == o for r in group) for o in OUTCOMES}
        ok = [r for r in group if outcome(r) == "success"]
        cells = [
            str(name),
            str(n),
            *[_pct(counts[o], n) for o in OUTCOMES],
            _fmt(_mean([r.get("collisions") for r in group]), ".1f"),
            _fmt(min((r["min_distance"] for r in group if r.get("min_distance") is not None), default=None), ".3f"),
            _fmt(_mean([r.get("makespan_s") for r in ok]), ".1f"),
            _fmt(_mean([r.get("path_length_ratio") for r in group]), ".3f"),
            *([_fmt(_mean([r.get("mean_sq_jerk") for r in group]), ".3g")] if jerk else []),
            _fmt(_mean([r.get("mean_step_ms") for r in group]), ".2f"),
            _fmt(_mean([r.get("wall_time_s") for r in group]), ".1f"),
            _fmt(_mean([r.get("cpu_time_s") for r in group]), ".1f"),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def summary_markdown(rows: list[dict], title: str = "bench") -> str:
    """The summary: one overall table per controller, then one table per scenario."""
    lines = [
        f"# Benchmark summary: {title}",
        "",
        f"{len(rows)} runs. Outcomes: success (all arrived, no collision), collision (any pair "
        "< 2 r_s at any step), deadlock, timeout; see docs/bench.md for every column.",
        "",
        "## All scenarios, per controller",
        "",
        *_table(rows, "controller", lambda r: r["controller"]),
        "",
    ]
    for scen, group in _group(rows, lambda r: r["scenario"]).items():
        ns = sorted({r["N"] for r in group})
        seeds = sorted({r["seed"] for r in group})
        lines += [
            f"## {scen} (N = {', '.join(map(str, ns))}; seeds {', '.join(map(str, seeds))})",
            "",
            *_table(group, "controller", lambda r: r["controller"]),
            "",
        ]
    return "\n".join(lines)


def write_plots(rows: list[dict], out) -> list[Path]:
    """``success_vs_n.png`` and ``ms_per_step_vs_n.png``: one line per controller over N."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out)
    paths = []
    by_ctrl = _group(rows, lambda r: r["controller"])
    for fname, ylabel, value, log in (
        ("success_vs_n.png", "success rate", lambda g: sum(outcome(r) == "success" for r in g) / len(g), False),
        ("ms_per_step_vs_n.png", "ms per step (all robots)", lambda g: _mean([r.get("mean_step_ms") for r in g]), True),
    ):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for ctrl, group in by_ctrl.items():
            by_n = _group(group, lambda r: r["N"])
            ns = sorted(by_n)
            ys = [value(by_n[n]) for n in ns]
            ax.plot(ns, ys, marker="o", label=ctrl)
        ax.set_xlabel("number of robots N")
        ax.set_ylabel(ylabel)
        ax.set_xscale("log")
        if log:
            ax.set_yscale("log")
        else:
            ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / fname
        tmp = path.with_name(f".{fname}.tmp.png")
        fig.savefig(tmp)
        plt.close(fig)
        tmp.replace(path)
        paths.append(path)
    return paths


def write_summary(results_csv, out, title: str = "bench", plots: bool = True) -> Path:
    """Write ``summary.md`` (and the plots) for a ``results.csv``; returns the summary path."""
    out = Path(out)
    rows = read_results(results_csv)
    path = out / "summary.md"
    tmp = path.with_name(".summary.md.tmp")
    tmp.write_text(summary_markdown(rows, title) + "\n", encoding="utf-8")
    tmp.replace(path)
    if plots and rows:
        write_plots(rows, out)
    return path
