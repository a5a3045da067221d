"""The optimised simulator step moves every robot exactly as the step it replaced.

``tests/data/step_reference.npz`` holds trajectories recorded with the code
before the step was optimised (``python tests/test_step_reference.py``
re-records them; only do that for an intended change of behaviour). Every
recorded configuration must match to 1e-9 m (bit-identical on the machine
that recorded them; the tolerance absorbs another libm's last bits), and so
must the run's minimum distance, which stays >= 2 r_s (Zhou et al. 2017,
Theorem 1).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from bvcnav import Simulator, scenarios

DATA = Path(__file__).parent / "data" / "step_reference.npz"

#: name -> (scenario factory, steps (None: until done), stride of the recorded configurations).
#: The large scenes take the kinetic Delaunay and the threaded kernels (>= 2,048 robots).
SCENES = {
    "circle": (lambda: scenarios.circle(), None, 10),
    "random": (lambda: scenarios.random(), None, 10),
    "intersection": (lambda: scenarios.intersection(), None, 10),
    "circle_2100": (lambda: scenarios.circle(2100, radius=420.0, seed=0), 30, 30),
    "random_2100": (lambda: scenarios.random(2100, seed=1), 30, 30),
}


def _run(name: str) -> tuple[np.ndarray, float]:
    """(K, N, 2) every stride-th configuration after the start, and the last one; the run's min distance."""
    make, steps, stride = SCENES[name]
    sim = Simulator(make())
    limit = sim.step_limit if steps is None else steps
    frames = []
    while not sim.done and sim.step_count < limit:
        sim.step()
        if sim.step_count % stride == 0:
            frames.append(sim.positions.copy())
    frames.append(sim.positions.copy())
    return np.stack(frames), float(sim.result().metrics["min_distance"])


@pytest.mark.parametrize("name", list(SCENES))
def test_trajectories_match_the_reference(name):
    ref = np.load(DATA)
    frames, min_dist = _run(name)
    want = ref[f"{name}_frames"]
    assert frames.shape == want.shape, "a different number of steps to the end of the run"
    np.testing.assert_allclose(frames, want, rtol=0, atol=1e-9)
    assert abs(min_dist - float(ref[f"{name}_min_distance"])) <= 1e-9
    assert min_dist >= 2 * SCENES[name][0]().safety_radius - 1e-9


if __name__ == "__main__":  # re-record the reference (an intended behaviour change only)
    out = {}
    for key in SCENES:
        f, d = _run(key)
        out[f"{key}_frames"], out[f"{key}_min_distance"] = f, np.array(d)
        print(key, f.shape, d, file=sys.stderr)
    np.savez_compressed(DATA, **out)
