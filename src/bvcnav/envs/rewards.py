"""Per-robot rewards of one step.

With ``s = max_speed * dt`` (the longest step), ``d`` the distance to the goal
before and ``d'`` after the step, ``u`` the commanded and ``u*`` the executed
(shielded) velocity, robot ``i`` gets::

    r_i =   progress     * (d_i - d'_i) / s               in [-1, 1]: closing in at full speed is 1
          + arrival      * [i arrived this step]           once per episode
          - intervention * ||u_i - u*_i|| / max_speed      in [0, 2]: how much the shield changed
          - collision    * [i collided this step]          without the shield only

A robot collides when it is closer than ``2 r_s`` to another robot, or outside
the workspace. The intervention term teaches a policy to need the shield less;
the shield keeps it safe while it learns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RewardWeights", "step_rewards"]


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (module docstring); all finite and >= 0."""

    progress: float = 1.0
    arrival: float = 10.0
    intervention: float = 0.5
    collision: float = 10.0

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value < 0:
                raise ValueError(f"reward.{name}: expected a finite number >= 0, got {value!r}")

    @classmethod
    def of(cls, value) -> RewardWeights:
        """``value`` as weights: a RewardWeights, a dict of its fields, or None (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            valid = cls.__dataclass_fields__
            for key in value:
                if key not in valid:
                    raise ValueError(f"reward: unknown term {key!r} (valid: {', '.join(valid)})")
            return cls(**value)
        raise ValueError(f"reward: expected RewardWeights, dict or None, got {type(value).__name__}")


def step_rewards(
    weights: RewardWeights,
    dist_before: np.ndarray,
    dist_after: np.ndarray,
    arrived: np.ndarray,
    intervention: np.ndarray,
    collided: np.ndarray,
    *,
    max_step: float,
    max_speed: float,
) -> np.ndarray:
    """(..., N) rewards (module docstring); every argument has shape (..., N).

    Parameters
    ----------
    dist_before, dist_after : arrays, m
        Distance to the goal before and after the step.
    arrived, collided : bool arrays
    intervention : array, m/s
        ``||u - u*||``.
    max_step : float, m
        ``max_speed * dt``.
    max_speed : float, m/s
    """
    w = weights
    return (
        w.progress * (dist_before - dist_after) / max_step
        + w.arrival * arrived
        - w.intervention * intervention / max_speed
        - w.collision * collided
    )
