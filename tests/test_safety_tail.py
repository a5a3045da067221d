"""finish_step: whatever an optimiser plans, the executed step stays in the cell."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import compute_cells
from bvcnav.cells import closest_points, open_plane_bounds
from bvcnav.controllers.safety import INSIDE_TOL, finish_step

RS = 0.2


def _configuration(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = [rng.uniform(-3, 3, 2)]
    while len(pts) < n:
        c = rng.uniform(-3, 3, 2)
        if min(np.linalg.norm(c - q) for q in pts) >= 2 * RS:
            pts.append(c)
    return np.array(pts)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    n=st.integers(2, 25),
    scale=st.sampled_from([1e-3, 0.2, 5.0, 1e6]),
    nan_rows=st.integers(0, 3),
    use_targets=st.booleans(),
)
def test_executed_step_is_in_the_cell_and_short(seed, n, scale, nan_rows, use_targets):
    p = _configuration(seed, n)
    rng = np.random.default_rng(seed + 1)
    targets = rng.uniform(-5, 5, (n, 2))
    cells = compute_cells(p, RS, bounds=open_plane_bounds(p, targets))
    planned = p + scale * rng.standard_normal((n, 2))  # any plan, far outside or not
    planned[:nan_rows] = np.nan
    failed = rng.random(n) < 0.3
    max_step = 0.2
    safe = finish_step(cells, p, planned, max_step=max_step, failed=failed, targets=targets if use_targets else None)
    q = safe.positions
    assert np.isfinite(q).all()
    assert np.all(np.linalg.norm(q - p, axis=1) <= max_step + 1e-12)
    cp, inside = closest_points(cells, q)
    assert np.all(inside | (np.linalg.norm(cp - q, axis=1) <= INSIDE_TOL))
    d = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(n, 1)]
    assert d.min() >= 2 * RS - 1e-9
    assert safe.failed >= min(nan_rows, n)  # NaN plans count as failures
