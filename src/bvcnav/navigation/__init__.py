"""Navigation layer: which point each robot aims at, every step.

It only chooses target points and never touches cells or buffers, so every
BVC controller stays collision-free whatever it decides (Zhou et al. 2017,
Lemma 1 / Theorem 1).

``navigator``
    :class:`Navigator`: two-phase navigation through a center region (Guo &
    Zuo, section II-A), route following, deadlock detection and resolution
    (right-hand rule, yielding; :class:`DeadlockOptions`).
``routing``
    :class:`Router`: waypoint routes through unions of convex regions and
    around obstacles (region graph + visibility roadmap).
"""

from .navigator import HOLD_RULES, DeadlockOptions, Navigator

__all__ = ["DeadlockOptions", "Navigator", "HOLD_RULES"]
