"""Controllers by name: ``make_controller("geometric")``.

Register a new controller with :func:`register_controller`; every place that
takes a controller name (``simulate``, the CLI, benchmark suites) then accepts it.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from .base import Controller, StepInput, StepOutput
from .geometric import GeometricController

__all__ = [
    "Controller",
    "StepInput",
    "StepOutput",
    "register_controller",
    "make_controller",
    "available_controllers",
    "controller_for_kinematics",
]

_REGISTRY: dict[str, Callable[..., Controller]] = {}


def register_controller(name: str, factory: Callable[..., Controller]) -> None:
    """Make ``factory(**options)`` available under ``name``."""
    _REGISTRY[name] = factory


def available_controllers() -> list[str]:
    """Names accepted by :func:`make_controller`."""
    return sorted(_REGISTRY)


def make_controller(name: str, **options) -> Controller:
    """Instantiate a registered controller.

    Raises
    ------
    ValueError
        For an unknown name or option; the message lists the valid ones.
    """
    if name not in _REGISTRY:
        raise ValueError(f"controller: unknown controller {name!r} (choose from: {', '.join(available_controllers())})")
    factory = _REGISTRY[name]
    params = inspect.signature(factory).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        valid = [k for k, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]
        for key in options:
            if key not in valid:
                raise ValueError(
                    f"controller {name!r}: unknown option {key!r} (valid options: {', '.join(valid) or 'none'})"
                )
    return factory(**options)


def controller_for_kinematics(name, scenario):
    """``name``, or ``"diffdrive"`` for ``"geometric"`` on a ``kinematics = "diff_drive"`` scenario.

    "geometric" names the geometric BVC controller of the scenario's robots
    (Zhou et al. 2017, Alg. 1 for single integrators; its unicycle form for
    differential drive). Anything but a name is returned unchanged.
    """
    if name == "geometric" and getattr(scenario, "kinematics", "") == "diff_drive":
        return "diffdrive"
    return name


register_controller("geometric", GeometricController)
from .mpc import MPCController  # noqa: E402

register_controller("mpc", MPCController)
from .ilqr import ILQRController  # noqa: E402

register_controller("ilqr", ILQRController)
from .diffdrive import DiffDriveController  # noqa: E402

register_controller("diffdrive", DiffDriveController)
from . import baselines as _baselines  # noqa: F401,E402  (registers orca, cbf, apf, straight and X+shield)
from .diffdrive_mpc import DiffDriveMPCController  # noqa: E402

register_controller("diffdrive_mpc", DiffDriveMPCController)
