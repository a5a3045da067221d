"""Built-in scenarios for goals as fleets use them: formations, shared destinations, lifelong tasks."""

from __future__ import annotations

import numpy as np

from ..goals import formation_points, hexagonal_slots
from .missions import Lifelong
from .model import Scenario, ScenarioError, builtin_count, builtin_length, check_run_size

__all__ = ["formation", "blocks_groups", "warehouse"]


def formation(
    n: int = 100,
    text: str = "BVC",
    seed=0,
    *,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 3000,
) -> Scenario:
    """A drone-show formation: ``n`` unlabelled robots from a grid spell ``text``.

    Starts: a square grid at spacing ``4 r_s`` south of the figure; goals: the
    letters' dots (:func:`bvcnav.goals.formation_points`) at spacing
    ``2.5 r_s``; the assignment is CAPT's (unlabelled).

    Parameters
    ----------
    n : int
    text : str
        Letters of the built-in dot font (``A B C N O R S T V X`` and space).
    seed : int
        Jitter of the grid (``0.25 r_s``), breaking exact symmetry.
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    rs = builtin_length(safety_radius, "safety_radius")
    try:
        goals = formation_points(text, n, 2.5 * rs)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    side = int(np.ceil(np.sqrt(n)))
    spacing = 4.0 * rs
    ij = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n].astype(float)
    grid = (ij - (side - 1) / 2) * spacing
    grid[:, 1] += goals[:, 1].min() - grid[:, 1].max() - 6 * rs  # below the figure
    rng = np.random.default_rng(seed)
    starts = grid + rng.uniform(-0.25 * rs, 0.25 * rs, grid.shape)
    return Scenario(
        name=f"formation_{text.strip().lower().replace(' ', '_')}",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=rs,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        assignment="unlabelled",
    )


def blocks_groups(
    n: int = 100,
    *,
    corner: float = 75.0,
    safety_radius: float = 2.0,
    dt: float = 0.25,
    max_speed: float = 2.0,
    goal_tolerance: float = 0.5,
    max_steps: int = 4000,
) -> Scenario:
    """Four groups of ``n / 4`` robots around the corners of a square swap to the opposite corners.

    The layout of RVO2's ``Blocks`` example (groups of 25 agents of radius 2 m,
    spacing 10 m around ``(+-75, +-75)``, each group sent to the opposite
    corner point) without its four obstacles: every group's goal is one point,
    so bvcnav lays out goal slots around it (:func:`bvcnav.goals.hexagonal_slots`)
    and assigns them unlabelled within the group.
    """
    n = builtin_count(n, "n")
    if n % 4:
        raise ScenarioError(f"n: expected a multiple of 4 (four equal groups), got {n}")
    per_group = n // 4
    check_run_size(n, max_steps)
    rs = builtin_length(safety_radius, "safety_radius")
    corners = corner * np.array([[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    spacing = 2 * rs + max(0.1 * rs, 1e-3)
    starts, goals, group = [], [], []
    for k, c in enumerate(corners):
        # RVO2 places a 5 x 5 block at 10 m spacing next to each corner
        side = int(np.ceil(np.sqrt(per_group)))
        ij = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:per_group]
        starts.append(c + np.sign(c) * 10.0 * ij)
        goals.append(hexagonal_slots(per_group, spacing, center=-c, field="goal_region"))
        group.append(np.full(per_group, k))
    return Scenario(
        name="blocks_groups",
        starts=np.concatenate(starts),
        goals=np.concatenate(goals),
        dt=dt,
        safety_radius=rs,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        assignment="unlabelled",
        group=np.concatenate(group),
    )


def warehouse(
    n: int = 50,
    *,
    duration_s: float = 120.0,
    seed=0,
    aisles: int | None = None,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.1,
) -> Scenario:
    """Lifelong pick-and-drop in a warehouse: shelves as obstacles, tasks at stations along the aisles.

    A room of ``(aisles + 1) * 4`` m by ``16 sqrt(n / 50)`` m holds ``aisles``
    shelf rows (obstacles; default ``4 sqrt(n / 50)``, 4 for ``n <= 50``);
    stations line both sides of every shelf; each robot that reaches its station gets a new one (seeded), for
    ``duration_s`` seconds (:class:`bvcnav.missions.LifelongMission`).
    """
    n = builtin_count(n, "n")
    rs = builtin_length(safety_radius, "safety_radius")
    scale = max(1.0, float(np.sqrt(n / 50.0)))
    aisles = max(1, round(4 * scale)) if aisles is None else builtin_count(aisles, "aisles")
    gap = 4.0
    width, height = (aisles + 1) * gap, 16.0 * scale
    room = np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
    shelves, stations = [], []
    for a in range(1, aisles + 1):
        x = a * gap
        y0, y1 = 0.25 * height, 0.75 * height
        shelves.append(np.array([[x - 0.4, y0], [x + 0.4, y0], [x + 0.4, y1], [x - 0.4, y1]]))
        ys = np.arange(y0 + 0.5, y1, 4 * rs + 0.2)
        stations += [np.stack([np.full_like(ys, x - 0.4 - 2 * rs), ys], 1)]
        stations += [np.stack([np.full_like(ys, x + 0.4 + 2 * rs), ys], 1)]
    st = np.concatenate(stations)
    rng = np.random.default_rng(seed)
    # robots start on a grid (spacing 4 r_s) in the free bands below and above the shelves
    pitch = 4 * rs + 0.1
    xs = np.arange(2 * rs + 0.3, width - 2 * rs - 0.3 + 1e-9, pitch)
    band = np.arange(2 * rs + 0.3, 0.25 * height - 3 * rs - 0.3 + 1e-9, pitch)
    grid = [np.stack(np.meshgrid(xs, y), -1).reshape(-1, 2) for y in (band, height - band)]
    slots = np.concatenate(grid)
    if len(slots) < n:
        raise ScenarioError(f"n: {n} robots do not fit in the free bands of this warehouse ({len(slots)} places)")
    starts = slots[np.argsort(np.abs(slots[:, 1] - 0.5 * height), kind="stable")[::-1][:n]]
    if len(st) < n + 1:
        raise ScenarioError(f"n: {n} robots need more than the {len(st)} stations")
    goals = st[rng.choice(len(st), n, replace=False)]
    return Scenario(
        name="warehouse",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=rs,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max(1, int(np.ceil(duration_s / dt))),
        workspace=room,
        obstacles=tuple(shelves),
        lifelong=Lifelong(duration_s, int(rng.integers(2**31)), st),
    )
