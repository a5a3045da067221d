"""Navigation lengths of a mixed fleet in each robot's own units.

A fleet of one radius ``r_s`` and one speed ``v`` measures the predictive
rules in units of ``r_s`` and of one step ``v dt``. In a mixed fleet (radii
``r_i``, speeds ``v_i``) the scenario's ``safety_radius`` and ``max_speed``
are those of the smallest and the fastest robot, so a rule that predicts
every robot at ``v dt`` sees a slow robot's conflicts ``v / v_i`` times too
early and too far ahead. The functions here rescale the inputs of the
predictive right offset (:mod:`bvcnav.navigation.flow`) to each robot's own
step ``s_i = v_i dt``; with one speed they return their inputs unchanged (the
same arrays), so uniform fleets move bit for bit as before.

:func:`own_carrot_targets` pulls far targets to a carrot a few of each
robot's own steps ahead. The geometric BVC step goes to the point of the
cell closest to the target (Zhou et al. 2017, Algorithm 1). A large slow
robot in a sparse mixed fleet has a wide cell and a goal hundreds of its
own steps away; the closest point to that goal lies on a far vertex of the
edge shared with a robot metres ahead, so the robot slid along that edge
at full speed, 40-50 degrees off its line, for its whole trip (``mixed(60,
0)``: the slowest robots 1.2x their straight lines, with no stall and no
rule active). A carrot ``k v_i dt`` ahead lies inside the cell until a
neighbour's edge is within ``k`` steps, so the robot keeps its line and
reacts late, as velocity obstacles with a finite time horizon do (van den
Berg et al. 2008).
"""

from __future__ import annotations

import numpy as np

__all__ = ["own_carrot_targets", "own_offset_steps"]


def own_offset_steps(
    rel: np.ndarray,
    steps: np.ndarray,
    horizons: np.ndarray,
    step_lengths: np.ndarray,
    horizon: float,
    left: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted steps and look-aheads of the right offset at each robot's own speed.

    Parameters
    ----------
    rel : (N, 2) array, m
        Target minus position of each robot.
    steps : (N, 2) array, m
        ``rel`` scaled to at most the fleet's largest step (as predicted for a uniform fleet).
    horizons : (N,) array, steps
        Look-ahead of each robot in steps of the largest step.
    step_lengths : (N,) array, m
        One step ``v_i dt`` of each robot.
    horizon : float, steps
        The rule's look-ahead (``offset_horizon_steps``).
    left : (N,) array, m, optional
        Distance to where the look-ahead ends (default ``|rel|``).

    Returns
    -------
    steps : (N, 2) array, m
        ``rel`` scaled to ``min(|rel|, v_i dt)``.
    horizons : (N,) array, steps
        ``min(horizon, left / (v_i dt))``, in the robot's own steps.
    """
    s = np.asarray(step_lengths, dtype=float)
    if s.size == 0 or np.all(s == s.max()):
        return steps, horizons
    rel = np.asarray(rel, dtype=float)
    d = np.hypot(rel[:, 0], rel[:, 1])
    f = np.minimum(d, s) / np.where(d > 0, d, 1.0)
    own = rel * f[:, None]
    left = d if left is None else np.asarray(left, dtype=float)
    return own, np.minimum(horizon, np.maximum(left, 0.0) / s)


def own_carrot_targets(positions, targets, rows, reach) -> np.ndarray:
    """``targets`` of robots ``rows`` pulled to at most ``reach_i`` from them along ``t_i - p_i``.

    Parameters
    ----------
    positions, targets : (N, 2) array-likes, m
    rows : (N,) bool array-like
        Robots whose target may move (heading for their nominal target).
    reach : float or (N,) array-like, m
        Largest distance of each carrot (``k v_i dt``).

    Returns
    -------
    (N, 2) new array, m
        The carrot ``p_i + min(1, reach_i / |t_i - p_i|) (t_i - p_i)`` for ``rows``, ``t_i`` for the others.
    """
    p = np.asarray(positions, dtype=float)
    t = np.array(targets, dtype=float)
    rel = t - p
    d = np.hypot(rel[:, 0], rel[:, 1])
    r = np.broadcast_to(np.asarray(reach, dtype=float), d.shape)
    pull = np.asarray(rows, dtype=bool) & (d > r)
    t[pull] = p[pull] + rel[pull] * (r[pull] / d[pull])[:, None]
    return t
