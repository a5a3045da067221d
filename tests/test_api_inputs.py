"""Every public entry point accepts any real array-like and refuses malformed input.

Part 1 (input kinds x entry points): read-only, Fortran-ordered, strided,
float32, int and list inputs give exactly the result of a plain float64 array
and leave the caller's array untouched (values and flags). Scenes have 60
robots, above ``SMALL_N``, so the Triangle / Qhull path runs (the read-only
crash was there). Coordinates are small integers, exact in every dtype.

Part 2 (malformed input): wrong shapes, index ranges, dtypes and parameters
that would break the guarantee raise a one-line ``ValueError`` that names the
argument, before any unchecked kernel runs.
"""

import numpy as np
import pytest

from bvcnav import buffered_voronoi_cells, closest_points, compute_cells, safe_velocities
from bvcnav.cells import Cells, open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.controllers.shield import shielded_positions
from bvcnav.geometry.halfplanes import cell_halfplanes, inside_cells, max_violation
from bvcnav.geometry.kinetic import KineticDelaunay
from bvcnav.geometry.neighbours import voronoi_neighbours
from bvcnav.geometry.vectors import distances

RS = 0.2
N = 60


def _scene():
    rng = np.random.default_rng(0)
    flat = rng.choice(30 * 30, N, replace=False)  # distinct integer grid points, >= 1 m apart
    p = np.stack([flat % 30, flat // 30], axis=1).astype(float)
    goals = p[::-1].copy()
    vel = rng.integers(-3, 4, size=p.shape).astype(float)
    return p, goals, vel


P, GOALS, VEL = _scene()
BOX = np.array([[-5.0, -5.0], [40.0, -5.0], [40.0, 40.0], [-5.0, 40.0]])
WS = np.array([[-4.0, -6.0], [38.0, -4.0], [36.0, 37.0], [-3.0, 35.0]])
CELLS = compute_cells(P, RS, bounds=BOX)
PTR, IDX = CELLS.neighbour_ptr, CELLS.neighbour_idx
BASE_V = np.concatenate([BOX] * N)
BASE_OFF = np.arange(0, 4 * N + 1, 4)


# --- input kinds ----------------------------------------------------------


def readonly(a):
    a = np.array(a)
    a.setflags(write=False)
    return a


def strided(a):
    big = np.zeros((len(a), 2 * a.shape[1]) if a.ndim == 2 else (2 * len(a),), dtype=a.dtype)
    view = big[:, ::2] if a.ndim == 2 else big[::2]
    view[...] = a
    return view


KINDS = {
    "float64": np.array,
    "readonly": readonly,
    "fortran": np.asfortranarray,
    "strided": strided,
    "float32": lambda a: np.asarray(a, dtype=np.float32),
    "int": lambda a: np.asarray(a, dtype=np.int32),
    "list": lambda a: np.asarray(a).tolist(),
}


def index_kind(kind):
    """The kind for integer arrays (offsets, neighbour indices): float kinds do not apply."""
    return KINDS["int"] if kind == "float32" else KINDS[kind]


def as_cells(c, kind):
    # cell vertices are not integers: float32 / int would change their values, so those kinds
    # apply to the offsets only
    vertex_kind = np.array if kind in ("float32", "int") else KINDS[kind]
    return Cells(vertex_kind(c.vertices), index_kind(kind)(c.offsets), c.neighbour_ptr, c.neighbour_idx)


def kd_neighbours(points, lo, hi):
    return KineticDelaunay().neighbours(points, lo, hi, RS)


# name -> (function of the converter pair (f, fi) returning a result, list of input arrays it converts)
ENTRY_POINTS = {
    "compute_cells": lambda f, fi: compute_cells(f(P), RS),
    "compute_cells_bounds": lambda f, fi: compute_cells(f(P), RS, bounds=f(BOX)),
    "compute_cells_workspace": lambda f, fi: compute_cells(f(P), RS, f(WS)),
    "compute_cells_base_polygons": lambda f, fi: compute_cells(f(P), RS, base_polygons=(f(BASE_V), fi(BASE_OFF))),
    "compute_cells_neighbour_graph": lambda f, fi: compute_cells(
        f(P), RS, bounds=f(BOX), neighbour_graph=(fi(PTR), fi(IDX))
    ),
    "buffered_voronoi_cells": lambda f, fi: buffered_voronoi_cells(f(P), RS, f(WS)),
    "closest_points": lambda f, fi: closest_points(f.cells(CELLS), f(GOALS)),
    "open_plane_bounds": lambda f, fi: open_plane_bounds(f(P), f(GOALS)),
    "safe_velocities": lambda f, fi: safe_velocities(f(P), f(VEL), RS, 0.5),
    "safe_velocities_workspace": lambda f, fi: safe_velocities(f(P), f(VEL), RS, 0.5, f(WS)),
    "shielded_positions": lambda f, fi: shielded_positions(f.cells(CELLS), f(P), f(P + VEL)),
    "geometric_step": lambda f, fi: geometric_step(f.cells(CELLS), f(P), f(GOALS), 0.3),
    "kinetic_neighbours": lambda f, fi: kd_neighbours(f(P), f(BOX[0]), f(BOX[2])),
    "voronoi_neighbours": lambda f, fi: voronoi_neighbours(f(P)),
    "voronoi_neighbours_qhull": lambda f, fi: voronoi_neighbours(f(P), "qhull"),
    "max_violation": lambda f, fi: max_violation(cell_halfplanes(f.cells(CELLS)), f(P)),
    "inside_cells": lambda f, fi: inside_cells(cell_halfplanes(f.cells(CELLS)), f(GOALS)),
    "distances": lambda f, fi: distances(f(P), f(GOALS)),
    "distances_to_point": lambda f, fi: distances(f(P), f(GOALS[0])),
}


class Recorder:
    """Converts arrays to one kind and remembers every input it made, to check them afterwards."""

    def __init__(self, kind, convert):
        self.kind, self.convert, self.made = kind, convert, []

    def __call__(self, a):
        x = self.convert(np.asarray(a))
        snapshot = np.array(x, copy=True)
        flags = (x.flags.writeable, x.flags.c_contiguous, x.flags.f_contiguous) if isinstance(x, np.ndarray) else None
        self.made.append((x, snapshot, flags))
        return x

    def cells(self, c):
        cc = as_cells(c, self.kind)
        self(np.zeros(0))  # keep indices aligned; cells arrays are checked below
        self.made.append((cc.vertices, np.array(cc.vertices, copy=True), None))
        return cc

    def assert_untouched(self):
        for x, snapshot, flags in self.made:
            np.testing.assert_array_equal(np.asarray(x), snapshot)
            if flags is not None:
                assert (x.flags.writeable, x.flags.c_contiguous, x.flags.f_contiguous) == flags


def flatten(result):
    """A result as a list of arrays (Cells, tuples, lists of cells)."""
    if isinstance(result, Cells):
        return [result.vertices, result.offsets, result.neighbour_ptr, result.neighbour_idx]
    if isinstance(result, tuple | list):
        return [np.asarray(a) for r in result for a in flatten(r)]
    return [np.asarray(result)]


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "float64"])
@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_every_input_kind_gives_the_float64_result_and_leaves_the_input_untouched(entry, kind):
    call = ENTRY_POINTS[entry]
    expected = flatten(call(Recorder("float64", np.array), Recorder("float64", np.array)))
    f, fi = Recorder(kind, KINDS[kind]), Recorder(kind, index_kind(kind))
    got = flatten(call(f, fi))
    assert len(got) == len(expected)
    for g, e in zip(got, expected):
        assert g.dtype == e.dtype
        np.testing.assert_array_equal(g, e)
    f.assert_untouched()
    fi.assert_untouched()


def test_read_only_scenario_starts_with_triangle_path():
    """The reported crash: Scenario.starts is read-only, 50 robots use the Delaunay backend."""
    from bvcnav import scenarios

    sc = scenarios.random(50, seed=0)
    assert not sc.starts.flags.writeable
    cells = compute_cells(sc.starts, sc.safety_radius)
    assert np.all(cells.counts >= 3)  # a collision-free start: every robot has a cell
    nxt, _ = geometric_step(cells, sc.starts, sc.goals, sc.max_speed * sc.dt)
    d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2) + np.eye(len(nxt)) * 1e9
    assert d.min() >= 2 * sc.safety_radius
    v = safe_velocities(sc.starts, np.zeros_like(sc.starts), sc.safety_radius, sc.dt)
    np.testing.assert_array_equal(v, 0.0)  # standing still is safe and kept


# --- malformed input ------------------------------------------------------

P50 = P[:50]
CELLS50 = compute_cells(P50, RS)
CELLS5 = compute_cells(P[:5], RS)
CW_BOX = BOX[::-1]


def cells_with(offsets=None, vertices=None):
    return Cells(
        CELLS50.vertices if vertices is None else vertices,
        CELLS50.offsets if offsets is None else offsets,
        CELLS50.neighbour_ptr,
        CELLS50.neighbour_idx,
    )


def graph(ptr, idx):
    return lambda: compute_cells(P50, 0.1, neighbour_graph=(ptr, idx))


GOOD_PTR = np.arange(0, 50 * 9 + 1, 9)
GOOD_IDX = (np.arange(50 * 9) // 9 + 1 + np.arange(50 * 9) % 9) % 50  # the 9 next robots: no self loops


BAD = {
    # neighbour graphs that used to segfault or give wrong cells
    "graph_short_ptr": (
        graph(np.arange(0, 91, 9), np.full(90, 10**9)),
        r"^neighbour_graph: expected offsets of shape \(51,\)",
    ),
    "graph_index_range": (
        graph(GOOD_PTR, np.full(450, 10**9)),
        r"^neighbour_graph: indices must be in \[0, 50\), got 1000000000$",
    ),
    "graph_negative_index": (graph(GOOD_PTR, -GOOD_IDX - 1), r"^neighbour_graph: indices must be in \[0, 50\), got -"),
    "graph_ptr_past_idx": (
        graph(np.r_[GOOD_PTR[:-1], 500], GOOD_IDX),
        r"^neighbour_graph: offsets must end at .* 450, got 500",
    ),
    "graph_ptr_decreasing": (
        graph(np.r_[0, 20, GOOD_PTR[2:]], GOOD_IDX),
        r"^neighbour_graph: offsets must be non-decreasing",
    ),
    "graph_ptr_start": (graph(GOOD_PTR + 1, GOOD_IDX), r"^neighbour_graph: offsets must start at 0"),
    "graph_float_dtype": (
        graph(GOOD_PTR.astype(float), GOOD_IDX),
        r"^neighbour_graph: offsets: expected integers, got dtype float64",
    ),
    "graph_not_pair": (lambda: compute_cells(P50, 0.1, neighbour_graph=GOOD_PTR), r"^neighbour_graph: expected a pair"),
    # base polygons
    "base_offsets_past_vertices": (
        lambda: compute_cells(P50, RS, base_polygons=(BOX, np.r_[0, np.full(50, 40)])),
        r"^base_polygons: offsets must end at the number of vertices 4, got 40",
    ),
    "base_offsets_shape": (
        lambda: compute_cells(P50, RS, base_polygons=(BOX, [0, 4])),
        r"^base_polygons: expected offsets of shape \(51,\)",
    ),
    "base_clockwise": (
        lambda: compute_cells(P[:1], RS, base_polygons=(CW_BOX, [0, 4])),
        r"^base_polygons: .*polygon 0 is clockwise",
    ),
    "base_nan": (
        lambda: compute_cells(P[:1], RS, base_polygons=(np.where(BOX > 30, np.nan, BOX), [0, 4])),
        r"^base_polygons: vertices: expected finite",
    ),
    # cells that do not match the positions, or are corrupt
    "geometric_cells_5_positions_50": (
        lambda: geometric_step(CELLS5, P50, P50, 0.1),
        r"^cells: expected cells of 50 robots .*got 5",
    ),
    "geometric_targets_shape": (
        lambda: geometric_step(CELLS50, P50, P[:49], 0.1),
        r"^targets: expected shape \(50, 2\)",
    ),
    "geometric_negative_max_step": (
        lambda: geometric_step(CELLS50, P50, P50, -10),
        r"^max_step: expected a number >= 0, got -10",
    ),
    "geometric_nan_max_step": (
        lambda: geometric_step(CELLS50, P50, P50, np.nan),
        r"^max_step: expected a finite number, got nan",
    ),
    "geometric_complex_positions": (
        lambda: geometric_step(CELLS50, P50 + 0j, P50, 0.1),
        r"^positions: expected real numbers, got complex",
    ),
    "geometric_not_cells": (
        lambda: geometric_step((CELLS50.vertices, CELLS50.offsets), P50, P50, 0.1),
        r"^cells: expected a Cells",
    ),
    "closest_one_target_for_50": (
        lambda: closest_points(CELLS50, P[:1]),
        r"^targets: expected shape \(50, 2\) \(one row per robot\), got \(1, 2\)",
    ),
    "closest_offsets_past_vertices": (
        lambda: closest_points(cells_with(offsets=CELLS50.offsets * 2), P50),
        r"^cells.offsets: offsets must end at the number of vertices",
    ),
    "closest_offsets_decreasing": (
        lambda: closest_points(
            cells_with(offsets=np.r_[0, CELLS50.offsets[2], CELLS50.offsets[1], CELLS50.offsets[3:]]), P50
        ),
        r"^cells.offsets: offsets must be non-decreasing",
    ),
    "closest_nan_vertices": (
        lambda: closest_points(cells_with(vertices=CELLS50.vertices * np.nan), P50),
        r"^cells.vertices: expected finite",
    ),
    "closest_nan_targets": (lambda: closest_points(CELLS50, P50 * np.nan), r"^targets: expected finite"),
    "shielded_desired_shape": (lambda: shielded_positions(CELLS50, P50, P[:3]), r"^desired: expected shape \(50, 2\)"),
    "shielded_cells_mismatch": (lambda: shielded_positions(CELLS5, P50, P50), r"^cells: expected cells of 50 robots"),
    # positions
    "positions_complex": (lambda: compute_cells(P50 + 1j, RS), r"^positions: expected real numbers, got complex"),
    "positions_nan": (
        lambda: compute_cells(np.r_[P50[:-1], [[np.nan, 0]]], RS),
        r"^positions: expected finite numbers",
    ),
    "positions_inf": (
        lambda: compute_cells(np.r_[P50[:-1], [[np.inf, 0]]], RS),
        r"^positions: expected finite numbers",
    ),
    "positions_shape": (
        lambda: compute_cells(np.zeros((50, 3)), RS),
        r"^positions: expected an array of shape \(N, 2\), got shape \(50, 3\)",
    ),
    "positions_empty": (lambda: compute_cells(np.zeros((0, 2)), RS), r"^positions: expected at least 1 row,"),
    "positions_strings": (lambda: compute_cells([["a", "b"]], RS), r"^positions: expected real numbers"),
    "positions_bool": (lambda: compute_cells(np.ones((3, 2), bool), RS), r"^positions: expected real numbers"),
    "positions_ragged": (lambda: compute_cells([[0, 1], [2]], RS), r"^positions: expected an array of real numbers"),
    # parameters that would break the guarantee
    "margin_nan": (
        lambda: compute_cells(P50, RS, numerical_margin=np.nan),
        r"^numerical_margin: expected a finite number, got nan",
    ),
    "margin_negative": (
        lambda: compute_cells(P50, RS, numerical_margin=-0.3),
        r"^numerical_margin: expected a number >= 0, got -0.3",
    ),
    "margin_complex": (
        lambda: compute_cells(P50, RS, numerical_margin=1e-9 + 1j),
        r"^numerical_margin: expected a real number",
    ),
    "bvc_margin_negative": (lambda: buffered_voronoi_cells(P50, RS, numerical_margin=-1), r"^numerical_margin: "),
    "radius_negative": (lambda: compute_cells(P50, -0.2), r"^safety_radius: expected a number >= 0"),
    "radius_nan": (lambda: compute_cells(P50, np.nan), r"^safety_radius: expected a finite number"),
    "radius_string": (lambda: compute_cells(P50, "0.2"), r"^safety_radius: expected a real number"),
    "radius_complex": (lambda: compute_cells(P50, 0.2 + 0j), r"^safety_radius: expected a real number"),
    "bounds_clockwise": (
        lambda: compute_cells(P50, RS, bounds=CW_BOX),
        r"^bounds: expected counter-clockwise vertices",
    ),
    "bounds_nan": (lambda: compute_cells(P50, RS, bounds=BOX * np.nan), r"^bounds: expected finite numbers"),
    "bounds_reflex": (
        lambda: compute_cells(P50, RS, bounds=np.r_[BOX, [[20.0, 20.0]]]),
        r"^bounds: expected a convex polygon",
    ),
    "bounds_two_vertices": (
        lambda: compute_cells(P50, RS, bounds=BOX[:2]),
        r"^bounds: a polygon needs at least 3 vertices",
    ),
    "bounds_degenerate": (
        lambda: compute_cells(P50, RS, bounds=[[0, 0], [1, 1], [2, 2]]),
        r"^bounds: expected a polygon with positive area",
    ),
    "workspace_complex": (lambda: compute_cells(P50, RS, WS + 0j), r"^workspace: expected real numbers, got complex"),
    "neighbours_backend": (lambda: compute_cells(P50, RS, neighbours="delaunay"), r"^backend: expected one of"),
    # the shield
    "velocities_nan": (
        lambda: safe_velocities(P50, np.full((50, 2), np.nan), RS, 0.1),
        r"^velocities: expected finite numbers",
    ),
    "velocities_shape": (lambda: safe_velocities(P50, VEL, RS, 0.1), r"^velocities: expected shape \(50, 2\)"),
    "velocities_complex": (
        lambda: safe_velocities(P50, VEL[:50] + 1j, RS, 0.1),
        r"^velocities: expected real numbers, got complex",
    ),
    "positions_complex_shield": (
        lambda: safe_velocities(P50 + 1j, VEL[:50], RS, 0.1),
        r"^positions: expected real numbers, got complex",
    ),
    "dt_zero": (lambda: safe_velocities(P50, VEL[:50], RS, 0.0), r"^dt: expected a number > 0, got 0"),
    "dt_nan": (lambda: safe_velocities(P50, VEL[:50], RS, np.nan), r"^dt: expected a finite number"),
    "shield_radius_nan": (lambda: safe_velocities(P50, VEL[:50], np.nan, 0.1), r"^safety_radius: "),
    # other entry points
    "bounds_targets_shape": (lambda: open_plane_bounds(P50, P[:3]), r"^targets: expected shape \(50, 2\)"),
    "bounds_points_empty": (lambda: open_plane_bounds(np.zeros((0, 2))), r"^points: expected at least 1 row,"),
    "kinetic_region_shape": (
        lambda: KineticDelaunay().neighbours(P, [0, 0, 0], [1, 1], RS),
        r"^region_lo: expected shape \(2,\)",
    ),
    "kinetic_margin_negative": (
        lambda: KineticDelaunay().neighbours(P, BOX[0], BOX[2], -1),
        r"^margin: expected a number >= 0",
    ),
    "kinetic_points_nan": (
        lambda: KineticDelaunay().neighbours(P * np.nan, BOX[0], BOX[2], RS),
        r"^points: expected finite",
    ),
    "kinetic_points_empty": (
        lambda: KineticDelaunay().neighbours(np.zeros((0, 2)), BOX[0], BOX[2], RS),
        r"^points: expected at least 1",
    ),
    "neighbours_complex": (lambda: voronoi_neighbours(P + 1j), r"^points: expected real numbers, got complex"),
    "halfplanes_k_max": (lambda: cell_halfplanes(CELLS50, 2.5), r"^k_max: expected an integer"),
    "halfplanes_k_max_small": (lambda: cell_halfplanes(CELLS50, 1), r"^k_max: expected at least"),
    "violation_shape": (lambda: max_violation(cell_halfplanes(CELLS50), P[:3]), r"^points: expected shape \(50, 2\)"),
    "inside_tol_nan": (lambda: inside_cells(cell_halfplanes(CELLS50), P50, tol=np.nan), r"^tol: "),
    "distances_shape": (lambda: distances(P50, P[:3]), r"^b: expected shape \(50, 2\)"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_input_raises_a_value_error_naming_the_argument(case):
    call, message = BAD[case]
    with pytest.raises(ValueError, match=message) as info:
        call()
    assert "\n" not in str(info.value)  # one line


@pytest.mark.parametrize("magnitude", [1e6, 1e160, 1e300, 1.7e308])
@pytest.mark.parametrize("dt", [1e-3, 0.2, 1e10])
def test_huge_velocities_end_inside_the_cells(magnitude, dt):
    """No overflow, no NaN, and p + v dt lies in the robot's cell (so pairs stay >= 2 r_s apart)."""
    rng = np.random.default_rng(1)
    v = rng.normal(size=P50.shape)
    v = magnitude * (v / np.abs(v).max(axis=1, keepdims=True))  # components up to `magnitude`
    u = safe_velocities(P50, v, RS, dt)
    assert np.all(np.isfinite(u))
    q = P50 + u * dt
    d = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(50) * 1e9
    assert d.min() >= 2 * RS
    # a huge command moves the robot toward the commanded direction, not backwards
    moved = np.einsum("ij,ij->i", u, v / magnitude) >= 0  # (q* - p).(q - p) >= 0 for a projection
    assert moved.all()


def test_a_robot_listing_itself_gets_an_empty_cell_and_stays_put():
    """Self loops are not refused (finding them is 5x the range check) but are safe."""
    ptr, idx = CELLS50.neighbour_ptr, CELLS50.neighbour_idx.copy()
    idx[ptr[3]] = 3
    cells = compute_cells(P50, RS, neighbour_graph=(ptr, idx))
    assert cells.counts[3] == 0
    nxt, _ = geometric_step(cells, P50, GOALS[:50], 0.3)
    np.testing.assert_array_equal(nxt[3], P50[3])


def test_csr_check_can_refuse_self_loops():
    from bvcnav.validation import check_csr

    with pytest.raises(ValueError, match=r"^g: robot 0 lists itself as a neighbour$"):
        check_csr(GOOD_PTR, np.r_[0, GOOD_IDX[1:]], 50, "g", no_self=True)
    ptr, idx = check_csr(GOOD_PTR.tolist(), GOOD_IDX.astype(np.int32), 50, "g", no_self=True)
    assert ptr.dtype == idx.dtype == np.int64
