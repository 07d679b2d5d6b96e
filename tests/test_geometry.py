"""The geometry at scale: properties of distances, legs, paths, candidate lists and bounds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.sparse.csgraph import minimum_spanning_tree

import agri_gym.geometry as geometry
from agri_gym import CellKind, Field, lower_bound_s, score_tour
from agri_gym import _geometry_kernels as kernels
from agri_gym.field import MAX_CELLS, _unreachable_targets


@st.composite
def obstacle_fields(draw: st.DrawFn) -> Field:
    rows = draw(st.integers(2, 9))
    cols = draw(st.integers(2, 9))
    p_nofly = draw(st.sampled_from([0.1, 0.2, 0.3]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    grid = rng.choice([0, 1, 2], size=(rows, cols), p=[0.9 - p_nofly, 0.1, p_nofly])
    targets = np.flatnonzero(grid.ravel() == 0)
    if targets.size < 2:
        grid.ravel()[:2] = 0
        targets = np.flatnonzero(grid.ravel() == 0)
    start = int(targets[0])
    # targets cut off from the start become free cells: flyable, never sprayed
    grid.ravel()[_unreachable_targets(grid.astype(np.int8), start)] = CellKind.FREE
    return Field(rows, cols, tuple(int(k) for k in grid.ravel()), start)


def _polyline_length(points: list[tuple[float, float]]) -> float:
    return sum(math.dist(p, q) for p, q in itertools.pairwise(points))


@given(obstacle_fields())
def test_dense_matrix_is_a_metric_above_the_straight_line(field: Field) -> None:
    d = field.distance_matrix_m
    n = field.n_targets
    assert np.array_equal(d, d.T)
    assert np.all(np.diag(d) == 0)
    centres = np.array([field.centre_m(int(t)) for t in field.targets])
    euclid = np.sqrt(((centres[:, None] - centres[None]) ** 2).sum(-1))
    assert np.all(d >= euclid - 1e-9)
    if n >= 3:
        # triangle inequality through every intermediate target
        assert np.all(d[:, None, :] <= d[:, :, None] + d[None, :, :] + 1e-9)


@given(obstacle_fields(), st.integers(0, 2**31 - 1))
def test_pairwise_legs_equal_the_dense_matrix_and_the_drawn_path(field: Field, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.choice(field.targets, size=30)
    b = rng.choice(field.targets, size=30)
    fresh = Field(field.rows, field.cols, field.kinds, field.start)  # no dense matrix built
    legs = fresh.leg_distances_m(a, b)
    pos = field.target_position
    np.testing.assert_array_equal(legs, field.distance_matrix_m[pos[a], pos[b]])
    grid = field._geometry
    for x, y, leg in zip(a.tolist(), b.tolist(), legs.tolist(), strict=True):
        assert fresh.leg_distance_m(x, y) == leg  # the env's one-leg kernel, to the last bit
        path = fresh.leg_waypoints_m(x, y)
        assert path[0] == field.centre_m(x) and path[-1] == field.centre_m(y)
        assert _polyline_length(path) == pytest.approx(leg, abs=1e-9)
        for (px, py), (qx, qy) in itertools.pairwise(path):
            w = field.cell_width_m
            assert kernels.visible(px / w, py / w, qx / w, qy / w, grid.blocked, grid.real)
        for bx, by in path[1:-1]:  # every bend is a grid vertex next to exactly one no-fly cell
            vx, vy = round(bx / field.cell_width_m), round(by / field.cell_width_m)
            around = grid.blocked[vy : vy + 2, vx : vx + 2]
            assert around.sum() == 1


@given(obstacle_fields(), st.integers(1, 6))
def test_nearest_targets_are_the_smallest_flight_distances(field: Field, k: int) -> None:
    n = field.n_targets
    if k >= n:
        with pytest.raises(ValueError, match="k must be"):
            field.nearest_targets(k)
        return
    idx, dist = field.nearest_targets(k)
    d = field.distance_matrix_m
    assert idx.shape == dist.shape == (n, k)
    for p in range(n):
        others = np.sort(np.delete(d[p], p))[:k]
        np.testing.assert_allclose(dist[p], others, atol=1e-9)
        np.testing.assert_allclose(d[p, idx[p]], dist[p], atol=1e-9)
        assert p not in idx[p]


@given(obstacle_fields())
def test_sparse_mst_equals_the_dense_mst(field: Field) -> None:
    dense = float(minimum_spanning_tree(field.distance_matrix_m).sum())
    fresh = Field(field.rows, field.cols, field.kinds, field.start)
    assert fresh.mst_length_m() == pytest.approx(dense, abs=1e-9)
    assert lower_bound_s(fresh) == pytest.approx(dense / fresh.drone.speed_mps, abs=1e-9)


def test_a_wide_gap_still_gives_the_exact_mst() -> None:
    # two blocks of targets 8 cells apart across free cells: the short-edge graph is not
    # connected, so the bound has to widen its radius
    art = "S.--------..\n..--------..\n..--------.."
    field = Field.from_ascii(art)
    dense = float(minimum_spanning_tree(field.distance_matrix_m).sum())
    fresh = Field.from_ascii(art)
    assert fresh.mst_length_m() == pytest.approx(dense, abs=1e-9)
    assert dense == pytest.approx(5.0 * (10 + 9), abs=1e-9)  # 10 unit edges + the 9-cell jump


def test_hand_computed_squeeze_and_border_rules() -> None:
    # the diagonal between (0,0) and (1,1) squeezes between two no-fly cells: go around
    field = Field.from_ascii("....\n.S#.\n.#..\n....")
    d = field.leg_distances_m(np.array([5]), np.array([10]))[0] / field.cell_width_m
    assert math.sqrt(2) + 0.5 < d < 4.0
    # along the field's border next to a no-fly cell is allowed, straight
    field = Field.from_ascii("S..\n.#.\n...")
    assert field.leg_distances_m(np.array([0]), np.array([2]))[0] == pytest.approx(10.0)
    # through the middle of the obstacle it is not: half diagonal, side, half diagonal
    assert field.leg_distances_m(np.array([1]), np.array([7]))[0] == pytest.approx(
        5.0 * (1 + math.sqrt(2))
    )


def test_unreachable_targets_are_refused_without_building_distances() -> None:
    with pytest.raises(ValueError, match="cannot be reached"):
        Field.from_ascii("S.#.\n..#.\n###.")


def test_a_grid_too_big_is_refused_before_allocating() -> None:
    side = math.isqrt(MAX_CELLS) + 1
    with pytest.raises(ValueError, match="over the limit"):
        Field.rectangle(side, side)
    with pytest.raises(ValueError, match="over the limit"):
        Field(side, side, (), 0)


def test_a_dense_matrix_too_big_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    field = Field.rectangle(20, 20)
    monkeypatch.setattr(geometry, "MAX_DENSE_BYTES", 1000)
    with pytest.raises(ValueError, match="dense distance matrix of 400 targets"):
        field.distance_matrix_m  # noqa: B018
    # the pairwise path needs no dense matrix
    assert field.leg_distances_m(np.array([0]), np.array([399]))[0] == pytest.approx(
        5.0 * math.hypot(19, 19)
    )


def test_a_100x100_field_scores_a_full_tour_without_a_dense_matrix() -> None:
    rng = np.random.default_rng(3)
    grid = np.zeros((100, 100), dtype=np.int8)
    grid[rng.random((100, 100)) < 0.05] = CellKind.NOFLY
    grid[0, 0] = CellKind.TARGET
    grid.ravel()[_unreachable_targets(grid, 0)] = CellKind.FREE
    field = Field(100, 100, grid.ravel(), 0)
    tour = [int(t) for t in field.targets]
    score = score_tour(field, tour)
    assert score.valid
    assert "_dist" not in field.__dict__
    assert score.flight_time_s >= lower_bound_s(field) - 1e-9
    _idx, dist = field.nearest_targets(8)
    assert np.all(np.diff(dist, axis=1) >= 0)


@given(obstacle_fields())
def test_sparse_greedy_equals_dense_greedy(field: Field) -> None:
    from agri_gym import travel_time_matrix
    from planners.reference.common import greedy_order, greedy_order_sparse

    start = int(field.target_position[field.start])
    fresh = Field(field.rows, field.cols, field.kinds, field.start)
    assert greedy_order_sparse(fresh, start, k=3) == greedy_order(travel_time_matrix(field), start)


@given(obstacle_fields(), st.integers(0, 2**31 - 1))
def test_the_leaping_visibility_walk_answers_as_the_cell_walk(field: Field, seed: int) -> None:
    # visible_clear jumps open ground by the clearance (the corner view build's walk)
    grid = field._geometry
    rng = np.random.default_rng(seed)
    half = (
        np.stack(
            [rng.integers(0, 2 * field.cols + 1, 400), rng.integers(0, 2 * field.rows + 1, 400)], 1
        )
        / 2
    )
    ends = np.concatenate([half, rng.uniform(0, [field.cols, field.rows], (400, 2))])
    starts = np.roll(ends, 7, axis=0)
    for (px, py), (qx, qy) in zip(starts.tolist(), ends.tolist(), strict=True):
        want = kernels.visible(px, py, qx, qy, grid.blocked, grid.real)
        assert (
            kernels.visible_clear(px, py, qx, qy, grid.blocked, grid.real, grid.clearance) == want
        )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_leap_is_taken_and_changes_no_answer_on_open_fields(seed: int) -> None:
    from agri_gym.generators import realistic_field

    field = realistic_field(np.random.default_rng(seed), 48, 48)
    grid = field._geometry
    assert grid.clearance.max() >= 8  # open ground the walk leaps
    rng = np.random.default_rng(seed)
    points = grid.corners.points
    starts = grid.centres[rng.integers(0, grid.n, 3000)]
    ends = np.concatenate([points[rng.integers(0, len(points), 1500)],
                           rng.integers(0, 97, (1500, 2)) / 2])  # fmt: skip
    for (px, py), (qx, qy) in zip(starts.tolist(), ends.tolist(), strict=True):
        want = kernels.visible(px, py, qx, qy, grid.blocked, grid.real)
        assert (
            kernels.visible_clear(px, py, qx, qy, grid.blocked, grid.real, grid.clearance) == want
        )
