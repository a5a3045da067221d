"""Closed-corridor scenes shared by the make-way tests (a single convex region, eroded)."""

from __future__ import annotations

import numpy as np

from bvcnav import Scenario


def closed_corridor_swap(
    per_side: int, width_rs: float, rs: float, *, length: float = 4.0, max_steps: int = 3000, name: str
) -> Scenario:
    """A closed corridor ``width_rs * rs`` wide, ``per_side`` robots at each end in lanes; the groups swap ends."""
    w = width_rs * rs
    lanes = max(1, int((w - 2 * rs) / (2 * rs + 0.05)) + 1)
    ys = np.linspace(-(w / 2 - rs - 0.01), w / 2 - rs - 0.01, lanes)
    a = [[-length / 2 + 0.3 + 0.5 * (i // lanes), ys[i % lanes]] for i in range(per_side)]
    b = [[length / 2 - 0.3 - 0.5 * (i // lanes), ys[i % lanes]] for i in range(per_side)]
    h, x = w / 2, length / 2
    return Scenario(
        name=name,
        starts=np.array(a + b),
        goals=np.array(b + a),
        regions=[[[-x, -h], [x, -h], [x, h], [-x, h]]],
        erode=True,
        safety_radius=rs,
        max_steps=max_steps,
    )


def corridor_with_parked(movers, parked, half_width: float, rs: float, *, name: str) -> Scenario:
    """Movers crossing a closed corridor (x in [-2, 2], ``|y| <= half_width``) past robots parked at their goals."""
    movers, parked = np.asarray(movers, dtype=float), np.asarray(parked, dtype=float)
    h = half_width
    return Scenario(
        name=name,
        starts=np.vstack([movers, parked]),
        goals=np.vstack([movers * [-1.0, 1.0], parked]),
        regions=[[[-2.0, -h], [2.0, -h], [2.0, h], [-2.0, h]]],
        erode=True,
        safety_radius=rs,
    )


def dead_end_entry(
    per_side: int, width_rs: float, rs: float, *, length: float = 4.0, max_steps: int = 1500, name: str
) -> Scenario:
    """One group enters a closed corridor's far end: the left group of :func:`closed_corridor_swap` alone.

    Each robot goes to the mirror slot of its start, so the robot at the front has the shallowest
    goal: parked there first, it walls off every deeper robot (docs/corridors_closed.md).
    """
    sc = closed_corridor_swap(per_side, width_rs, rs, length=length, max_steps=max_steps, name=name)
    n = sc.n_robots // 2
    return Scenario(
        name=name,
        starts=np.asarray(sc.starts)[:n],
        goals=np.asarray(sc.goals)[:n],
        regions=sc.regions,
        erode=True,
        safety_radius=rs,
        max_steps=max_steps,
    )
