"""Tests of the grid (eq 1-3)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from subsearch_env.grid import (
    MOVES,
    NEIGHBOURS,
    Grid,
    cell_size_from_sweep,
    chebyshev,
    manhattan,
    sweep_time_s,
)
from subsearch_env.scenario import Scenario

grids = st.builds(
    Grid,
    st.integers(1, 12),
    st.integers(1, 12),
    st.floats(1.0, 1000.0, allow_nan=False, allow_infinity=False),
)


# --- construction and validation ---------------------------------------------------------
def test_from_scenario_keeps_nx_ny_order():
    s = Scenario(grid_shape=(20, 10), cell_size_m=250.0, initial_position_m=(100.0, 100.0, -10))
    g = Grid.from_scenario(s)
    assert (g.nx, g.ny, g.cell_size_m) == (20, 10, 250.0)
    assert g.shape == (10, 20)
    assert g.n_cells == 200 and g.m_g == 20
    assert g.extent_m == s.extent_m


@pytest.mark.parametrize(
    "args, name",
    [
        ((0, 3, 1.0), "nx"),
        ((3, 0, 1.0), "ny"),
        ((3.5, 3, 1.0), "nx"),
        ((True, 3, 1.0), "nx"),
        ((3, 3, 0.0), "cell_size_m"),
        ((3, 3, -2.0), "cell_size_m"),
        ((3, 3, float("nan")), "cell_size_m"),
        ((3, 3, "1"), "cell_size_m"),
    ],
)
def test_bad_grid_raises_naming_argument(args, name):
    with pytest.raises(ValueError, match=name):
        Grid(*args)


def test_grid_is_frozen_and_hashable():
    g = Grid(3, 4, 10.0)
    with pytest.raises(AttributeError):
        g.nx = 5  # type: ignore[misc]
    assert g == Grid(3, 4, 10.0) and hash(g) == hash(Grid(3, 4, 10.0))


# --- eq 1 and 2 -------------------------------------------------------------------------
def test_label_eq1_values():
    g = Grid(4, 3, 100.0)
    assert g.label(0.0, 0.0) == 0
    assert g.label(99.9, 0.0) == 0
    assert g.label(100.0, 0.0) == 1
    assert g.label(350.0, 250.0) == 3 + 4 * 2
    assert g.label(150.0, 120.0) == 1 + 4 * 1


def test_label_is_row_major_flat_index():
    g = Grid(5, 3, 2.0)
    a = np.arange(g.n_cells).reshape(g.shape)
    ix, iy = 4, 2
    lab = int(g.label(ix * 2.0 + 1.0, iy * 2.0 + 1.0))
    assert a.reshape(-1)[lab] == a[iy, ix]


def test_centre_y_erratum_fixed():
    g = Grid(4, 5, 300.0)
    lab = int(g.label_of(1, 2))  # row 2
    x, y = g.centre(lab)
    assert y == pytest.approx(2.5 * 300.0)  # the paper's eq 2 would give 2 + 150
    assert x == pytest.approx(1.5 * 300.0)


@settings(max_examples=60, deadline=None)
@given(grids, st.data())
def test_eq1_eq2_round_trip(g, data):
    lab = data.draw(st.integers(0, g.n_cells - 1))
    x, y = g.centre(lab)
    assert int(g.label(x, y)) == lab
    ix, iy = g.unravel(lab)
    assert int(g.label_of(ix, iy)) == lab
    assert (int(ix), int(iy)) == (lab % g.nx, lab // g.nx)
    # any point of the cell has the same label (away from the edges, where i * G_s / G_s
    # may round below i in floating point)
    fx, fy = data.draw(st.floats(1e-6, 0.999)), data.draw(st.floats(1e-6, 0.999))
    px, py = (ix + fx) * g.cell_size_m, (iy + fy) * g.cell_size_m
    assert int(g.label(px, py)) == lab


def test_centre_vectorised_and_bounds():
    g = Grid(3, 2, 10.0)
    x, y = g.centre(np.arange(6))
    np.testing.assert_allclose(x, [5, 15, 25, 5, 15, 25])
    np.testing.assert_allclose(y, [5, 5, 5, 15, 15, 15])
    with pytest.raises(ValueError, match="label"):
        g.centre(6)
    with pytest.raises(ValueError, match="label"):
        g.centre(-1)


def test_off_grid_points():
    g = Grid(4, 3, 100.0)
    xs = np.array([-0.1, 50.0, 400.01, 50.0, 50.0, np.nan, np.inf, 400.0])
    ys = np.array([50.0, -5.0, 50.0, 300.5, np.nan, 50.0, 50.0, 300.0])
    ix, iy, inside = g.cell_index(xs, ys)
    np.testing.assert_array_equal(inside, [False] * 7 + [True])
    np.testing.assert_array_equal(ix[:7], -1)
    np.testing.assert_array_equal(iy[:7], -1)
    # the far corner belongs to the last cell (the grid is the closed rectangle)
    assert (ix[7], iy[7]) == (3, 2)
    np.testing.assert_array_equal(g.label(xs, ys), [-1] * 7 + [11])


def test_nearest_cell_clips():
    g = Grid(4, 3, 100.0)
    ix, iy = g.nearest_cell([-50.0, 1000.0, 150.0], [-1.0, 1000.0, 250.0])
    np.testing.assert_array_equal(ix, [0, 3, 1])
    np.testing.assert_array_equal(iy, [0, 2, 2])
    with pytest.raises(ValueError, match="finite"):
        g.nearest_cell(np.nan, 0.0)


# --- distances and moves -------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(grids, st.integers(-3, 14), st.integers(-3, 14))
def test_distance_maps_match_loops(g, cx, cy):
    d1 = g.manhattan_from(cx, cy)
    dinf = g.chebyshev_from(cx, cy)
    assert d1.shape == g.shape and d1.dtype == np.int64
    for iy in range(g.ny):
        for ix in range(g.nx):
            assert d1[iy, ix] == abs(ix - cx) + abs(iy - cy)
            assert dinf[iy, ix] == max(abs(ix - cx), abs(iy - cy))


def test_distance_maps_batched():
    g = Grid(5, 4, 1.0)
    cx, cy = np.array([0, 4, 2]), np.array([0, 3, 1])
    d = g.manhattan_from(cx, cy)
    assert d.shape == (3, 4, 5)
    for b in range(3):
        np.testing.assert_array_equal(d[b], g.manhattan_from(int(cx[b]), int(cy[b])))
    assert g.max_manhattan == int(d.max())
    np.testing.assert_array_equal(manhattan(0, 0, [1, 3], [2, -1]), [3, 4])
    np.testing.assert_array_equal(chebyshev(0, 0, [1, 3], [2, -1]), [2, 3])


def test_moves_are_the_8_connected_set_plus_stay():
    assert MOVES.shape == (9, 2) and tuple(MOVES[0]) == (0, 0)
    assert [tuple(m) for m in MOVES[1:5]] == [(0, 1), (1, 1), (1, 0), (1, -1)]  # N NE E SE
    assert len({tuple(m) for m in MOVES}) == 9
    assert NEIGHBOURS.shape == (8, 2)
    assert all(max(abs(dx), abs(dy)) == 1 for dx, dy in NEIGHBOURS)
    with pytest.raises(ValueError):
        MOVES[0, 0] = 1


def test_move_clips_at_edges_and_matches_chebyshev():
    g = Grid(3, 3, 1.0)
    ix, iy = g.move(np.zeros(9, int), np.zeros(9, int), np.arange(9))
    assert g.contains(ix, iy).all()
    assert tuple(g.move(1, 1, 2)) == (2, 2)  # NE
    assert tuple(g.move(2, 2, 2)) == (2, 2)  # NE at the corner: stays
    # every move changes the position by Chebyshev distance <= 1
    assert (chebyshev(1, 1, *g.move(1, 1, np.arange(9))) <= 1).all()


def test_neighbour_labels():
    g = Grid(3, 2, 1.0)
    lab = g.neighbour_labels(0, 0)
    assert lab.shape == (8,)
    # N, NE, E valid; SE, S, SW, W, NW off the grid
    np.testing.assert_array_equal(lab, [3, 4, 1, -1, -1, -1, -1, -1])
    assert g.neighbour_labels(np.array([0, 1]), np.array([0, 1])).shape == (2, 8)


# --- eq 3 ---------------------------------------------------------------------------------
def test_eq3_cell_size_values():
    assert cell_size_from_sweep(100.0, 3, 0.1) == pytest.approx(300.0 - 100.0 * 0.1 * 2)
    assert cell_size_from_sweep(100.0, 1, 0.5) == pytest.approx(100.0)
    assert cell_size_from_sweep(75.0, 4, 0.0) == pytest.approx(300.0)
    assert cell_size_from_sweep(120.0, 3, 0.25) == pytest.approx(360.0 - 60.0)


def test_eq3_sweep_time():
    assert sweep_time_s(280.0, 3, 2.0) == pytest.approx(420.0)
    # paper: a 300 m cell swept in 30 min (1800 s) with 3 legs needs v = 0.5 m/s
    assert sweep_time_s(300.0, 3, 0.5) == pytest.approx(1800.0)


@pytest.mark.parametrize(
    "fn, args, name",
    [
        (cell_size_from_sweep, (0.0, 3, 0.1), "swath_width_m"),
        (cell_size_from_sweep, (100.0, 0, 0.1), "turns"),
        (cell_size_from_sweep, (100.0, 2.5, 0.1), "turns"),
        (cell_size_from_sweep, (100.0, 3, 1.0), "overlap"),
        (cell_size_from_sweep, (100.0, 3, -0.1), "overlap"),
        (sweep_time_s, (-1.0, 3, 1.0), "cell_size_m"),
        (sweep_time_s, (300.0, 3, 0.0), "speed_ms"),
    ],
)
def test_eq3_validation(fn, args, name):
    with pytest.raises(ValueError, match=name):
        fn(*args)
