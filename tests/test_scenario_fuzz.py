"""Fuzz the scenario boundary: perturbed scenario dicts through the loader's own function.

Every outcome is a valid :class:`Scenario` or a one-line :class:`ScenarioError`
that starts with a field path (``robots[3].start: ...``); never another
exception, never a warning.
"""

import copy
import math
import re
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav.scenarios import Scenario, ScenarioError, scenario_from_dict

BASE = {
    "name": "fuzz",
    "dt": 0.2,
    "safety_radius": 0.2,
    "max_speed": 1.0,
    "goal_tolerance": 0.05,
    "max_steps": 50,
    "workspace": {"polygon": [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]]},
    "center": {"position": [0.0, 0.0], "radius": 1.0},
    "robots": [{"start": [-5.0, 0.0], "goal": [5.0, 0.0]}, {"start": [5.0, 0.0], "goal": [-5.0, 0.0]}],
}
REGIONS = {
    "name": "fuzz_regions",
    "workspace": {
        "regions": [
            [[-8.0, -1.5], [8.0, -1.5], [8.0, 1.5], [-8.0, 1.5]],
            [[-1.5, -8.0], [1.5, -8.0], [1.5, 8.0], [-1.5, 8.0]],
        ],
        "erode": True,
    },
    "obstacles": [{"polygon": [[3.0, -0.5], [4.0, -0.5], [4.0, 0.5]]}],
    "robots": [{"start": [-6.0, 0.0], "goal": [0.0, 6.0]}, {"start": [0.0, -6.0], "goal": [6.0, 0.0]}],
}

# A field path: dotted keys with [k] indices, then ": " (or the file-level "scenario:").
FIELD = re.compile(r"^(scenario|[a-z_]+(\[\d+\])*(\.[A-Za-z_'\"0-9]+(\[\d+\])*)*)( and robots\[\d+\]\.\w+)?[: ]")

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-320, 1e308, -1e308, 1e15, 5e6, 1e12, 2**53 + 1.0]),
    st.text(max_size=12),
    st.text(alphabet="\x00\n/\\.. ab", max_size=6),
)
garbage = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)
polygons = st.lists(st.lists(st.floats(-20, 20, allow_nan=False), min_size=2, max_size=2), min_size=0, max_size=7)


def _paths(doc, prefix=()):
    """Every (path, value) in a nested dict / list document."""
    yield prefix, doc
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for k, v in enumerate(doc):
            yield from _paths(v, (*prefix, k))


def _set(doc, path, value):
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


def _delete(doc, path):
    for k in path[:-1]:
        doc = doc[k]
    del doc[path[-1]]


@st.composite
def documents(draw):
    doc = copy.deepcopy(draw(st.sampled_from([BASE, REGIONS])))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["garbage", "scalar", "polygon", "delete", "unknown", "scale", "dup"]))
        target = doc
        try:
            if action == "garbage":
                _set(doc, path, draw(garbage))
            elif action == "scalar":
                _set(doc, path, draw(scalars))
            elif action == "polygon":
                _set(doc, path, draw(polygons))
            elif action == "delete":
                _delete(doc, path)
            elif action == "unknown":
                for k in path[:-1]:
                    target = target[k]
                if isinstance(target, dict):
                    target[draw(st.text(min_size=1, max_size=8))] = draw(scalars)
            elif action == "scale":  # huge / tiny / shifted coordinates and parameters
                for k in path[:-1]:
                    target = target[k]
                v = target[path[-1]]
                f = draw(st.sampled_from([1e300, 1e12, 1e6, 1e-300, -1.0, 0.0]))
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    target[path[-1]] = v * f
                elif isinstance(v, list) and len(v) == 2 and all(isinstance(x, float) for x in v):
                    target[path[-1]] = [x + f for x in v]
            elif action == "dup" and "robots" in doc and isinstance(doc["robots"], list) and doc["robots"]:
                doc["robots"].append(copy.deepcopy(doc["robots"][0]))
        except (KeyError, IndexError, TypeError):
            pass  # the path vanished under an earlier mutation
    return doc


def _check(doc):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (overflow, invalid) fails the test
        try:
            sc = scenario_from_dict(doc)
        except ScenarioError as exc:
            msg = str(exc)
            assert "\n" not in msg and len(msg) < 400, msg
            # an unknown key is named as written (any text), with its table's path before it
            assert FIELD.match(msg) or ": unknown key (allowed: " in msg, f"no field path at the start of: {msg!r}"
            return None
    assert isinstance(sc, Scenario)
    assert np.isfinite(sc.starts).all() and np.isfinite(sc.goals).all()
    assert math.isfinite(sc.max_speed * sc.dt) and 1 <= sc.max_steps
    return sc


@given(documents())
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_perturbed_documents_give_a_scenario_or_a_field_error(doc):
    _check(doc)


@given(garbage)
@settings(max_examples=100, deadline=None)
def test_any_document_gives_a_scenario_or_a_field_error(doc):
    _check(doc)


def test_the_unperturbed_documents_are_valid():
    assert _check(copy.deepcopy(BASE)).n_robots == 2
    assert _check(copy.deepcopy(REGIONS)).obstacles is not None
