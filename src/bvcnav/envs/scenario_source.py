"""Where an environment's scenario comes from at each ``reset(seed=...)``.

An environment accepts a fixed :class:`~bvcnav.Scenario`, a TOML path, a
built-in name (:data:`bvcnav.scenarios.BUILTINS`) or a generator
``callable(rng) -> Scenario``. A generator (and a seeded built-in: ``circle``,
``random``, ``obstacles``) is called at every reset with the environment's
``numpy.random.Generator``, so ``reset(seed=s)`` always draws the same scene.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import cast

import numpy as np

from ..scenarios import BUILTINS, Scenario, load_scenario

__all__ = ["ScenarioSource"]


class ScenarioSource:
    """A scenario, or a seeded generator of scenarios with a fixed robot count.

    Parameters
    ----------
    scenario : Scenario, str, os.PathLike or callable(rng) -> Scenario
        A scenario; a ``.toml`` path; a built-in name; or a generator.
    options : dict, optional
        Keyword arguments of a built-in (``{"n": 8}`` for ``"random"``).

    Attributes
    ----------
    example : Scenario
        A first draw (seed 0): the spaces are built from it.
    n_robots : int
        Robots of every scenario drawn.
    """

    def __init__(self, scenario, options: dict | None = None) -> None:
        opts = dict(options or {})
        self._fixed: Scenario | None = None
        self._make: Callable[[np.random.Generator], Scenario] | None = None
        if isinstance(scenario, Scenario):
            self._fixed = scenario
        elif isinstance(scenario, str) and scenario in BUILTINS:
            factory = cast(Callable[..., Scenario], BUILTINS[scenario])
            params = inspect.signature(factory).parameters
            for key in opts:
                if key not in params or key == "seed":
                    valid = ", ".join(k for k in params if k != "seed")
                    raise ValueError(f"scenario_options: {scenario!r} has no option {key!r} (valid: {valid})")
            if "seed" in params and params["seed"].default is not None:  # seeded generators
                self._make = lambda rng: factory(seed=rng, **opts)
            else:
                self._fixed = factory(**opts)
        elif isinstance(scenario, str | Path):
            if opts:
                raise ValueError("scenario_options: only built-in scenarios take options")
            if not Path(scenario).is_file():
                builtins = ", ".join(sorted(BUILTINS))
                raise ValueError(f"scenario: {str(scenario)!r} is neither a built-in ({builtins}) nor a TOML file")
            loaded = load_scenario(scenario)
            if not isinstance(loaded, Scenario):
                raise ValueError(f"scenario: {str(scenario)!r} is a 3D scenario; the environments are 2D")
            self._fixed = loaded
        elif callable(scenario):
            if opts:
                raise ValueError("scenario_options: a generator takes none (bind them in the callable)")
            self._make = scenario
        else:
            raise ValueError(
                "scenario: expected a Scenario, a built-in name, a TOML path or callable(rng) -> Scenario, "
                f"got {type(scenario).__name__}"
            )
        self.example = self.draw(np.random.default_rng(0))
        self.n_robots = self.example.n_robots

    @property
    def is_generator(self) -> bool:
        """Whether every reset draws a new scenario."""
        return self._make is not None

    def draw(self, rng: np.random.Generator) -> Scenario:
        """The scenario of the next episode (the fixed one, or the generator's draw)."""
        if self._make is None:
            assert self._fixed is not None
            return self._fixed
        sc = self._make(rng)
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenario: the generator returned {type(sc).__name__}, expected a Scenario")
        if hasattr(self, "example") and sc.n_robots != self.n_robots:
            raise ValueError(
                f"scenario: the generator returned {sc.n_robots} robots, expected {self.n_robots} every time "
                "(the spaces are fixed)"
            )
        return sc
