import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agri_gym import CellKind, DroneSpec, Field, lower_bound_s, score_tour, travel_time_matrix
from agri_gym.generators import irregular_suite, parse_size, random_irregular_field


def test_rectangle_basics():
    f = Field.rectangle(3, 4)
    assert (f.rows, f.cols, f.n_targets, f.start) == (3, 4, 12, 0)
    assert f.centre_m(5) == (7.5, 7.5)  # row 1, col 1, 5 m cells
    assert f.to_ascii() == "S...\n....\n...."


def test_ascii_roundtrip_and_kinds():
    art = "..-\n#S.\n..."
    f = Field.from_ascii(art)
    assert f.to_ascii() == art
    assert f.kinds[2] is CellKind.FREE and f.kinds[3] is CellKind.NOFLY
    assert f.start == 4
    assert list(f.targets) == [0, 1, 4, 5, 6, 7, 8]
    assert f.target_position[2] == -1 and f.target_position[4] == 2


def test_euclidean_without_obstacles():
    f = Field.rectangle(3, 3)
    t = travel_time_matrix(f)
    assert t[0, 8] == pytest.approx(math.hypot(2, 2))  # 5 m cells at 5 m/s: 1 s per cell width
    assert t[0, 1] == pytest.approx(1.0)
    assert t[0, 5] == pytest.approx(math.hypot(2, 1))


def test_hand_computed_detours_around_a_nofly_centre(ring_field):
    t = travel_time_matrix(ring_field)
    pos = ring_field.target_position
    # top-middle to bottom-middle: half diagonal to the obstacle's corner, its side, half diagonal
    assert t[pos[1], pos[7]] == pytest.approx(1 + math.sqrt(2))
    assert t[pos[3], pos[5]] == pytest.approx(1 + math.sqrt(2))
    # corner to opposite corner: two straight legs via an obstacle corner, 2 * sqrt(2.5)
    assert t[pos[0], pos[8]] == pytest.approx(math.sqrt(10))
    # the knight's move from the corner clips the obstacle: via its corner (2, 1) instead
    assert t[pos[0], pos[5]] == pytest.approx(math.sqrt(2.5) + math.sqrt(0.5))
    # unobstructed legs keep their Euclidean value
    assert t[pos[0], pos[2]] == pytest.approx(2.0)
    assert t[pos[1], pos[5]] == pytest.approx(math.sqrt(2))
    path = ring_field.leg_waypoints_m(1, 7)
    assert path[0] == (7.5, 2.5) and path[-1] == (7.5, 12.5) and len(path) == 4


def test_time_scales_with_width_and_speed():
    f = Field.rectangle(2, 2, cell_width_m=10.0, drone=DroneSpec(speed_mps=2.0))
    assert travel_time_matrix(f)[0, 1] == pytest.approx(5.0)
    s = score_tour(f, [0, 1, 3, 2])
    assert s.flight_time_s == pytest.approx(15.0) and s.distance_m == pytest.approx(30.0)


def test_diagonal_pinch_is_blocked():
    # S at the top-left may not squeeze between the two no-fly cells touching at a corner
    with pytest.raises(ValueError, match="cannot be reached"):
        Field.from_ascii("S#.\n#..")
    g = Field.from_ascii(".#.\nS#.\n...")
    t = travel_time_matrix(g)
    pos = g.target_position
    # (0,0) -> (0,2): around the wall of two no-fly cells, not through it
    assert t[pos[0], pos[2]] > 2.0 + 1.0


def test_no_skirting_along_the_border():
    # the only way from col 1 to col 3 above the obstacle would run along the field's edge
    f = Field.from_ascii("S.#.\n.#..\n....")
    t = travel_time_matrix(f)
    pos = f.target_position
    direct_over_border = 2.0 * math.sqrt(0.5) + 1.0
    assert t[pos[1], pos[3]] > direct_over_border + 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rows": 0, "cols": 3}, "rows"),
        ({"rows": 3, "cols": -1}, "cols"),
        ({"rows": 2.5, "cols": 3}, "rows"),
        ({"rows": 3, "cols": 3, "cell_width_m": 0.0}, "cell_width_m"),
        ({"rows": 3, "cols": 3, "cell_width_m": float("nan")}, "cell_width_m"),
        ({"rows": 3, "cols": 3, "cell_width_m": float("inf")}, "cell_width_m"),
        ({"rows": 3, "cols": 3, "start": (3, 0)}, "outside"),
        ({"rows": 3, "cols": 3, "start": (0, -1)}, "outside"),
    ],
)
def test_rectangle_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Field.rectangle(**kwargs)


@pytest.mark.parametrize("speed", [0.0, -5.0, float("nan"), float("inf"), "fast"])
def test_bad_speed(speed):
    with pytest.raises(ValueError, match="speed_mps"):
        DroneSpec(speed_mps=speed)


@pytest.mark.parametrize(
    ("art", "match"),
    [
        ("", "empty"),
        ("S..\n..", "ragged"),
        ("S.x\n...", "unknown character"),
        ("S.S\n...", "more than one start"),
        ("##\n--", "no target"),
        ("S.#\n###\n#..", "cannot be reached"),
    ],
)
def test_from_ascii_bad_input(art, match):
    with pytest.raises(ValueError, match=match):
        Field.from_ascii(art)


def test_start_on_nofly_or_free_rejected():
    kinds = (CellKind.NOFLY, CellKind.TARGET, CellKind.FREE, CellKind.TARGET)
    with pytest.raises(ValueError, match=r"no-fly|nofly"):
        Field(2, 2, kinds, start=0)
    with pytest.raises(ValueError, match="free"):
        Field(2, 2, kinds, start=2)
    with pytest.raises(ValueError, match="entries"):
        Field(2, 2, kinds[:3], start=1)


def test_field_is_frozen_and_hashable():
    f = Field.rectangle(2, 3)
    with pytest.raises(AttributeError):
        f.rows = 4  # type: ignore[misc]
    assert f == Field.rectangle(2, 3) and hash(f) == hash(Field.rectangle(2, 3))


@st.composite
def fields(draw):
    rows = draw(st.integers(2, 6))
    cols = draw(st.integers(2, 6))
    seed = draw(st.integers(0, 2**31))
    return random_irregular_field(np.random.default_rng(seed), rows, cols)


@given(fields())
def test_travel_times_are_a_metric(f):
    t = travel_time_matrix(f)
    assert np.allclose(t, t.T, atol=0)
    assert np.all(np.diag(t) == 0)
    assert np.all(t[~np.eye(len(t), dtype=bool)] > 0)
    # triangle inequality: t[i,k] <= t[i,j] + t[j,k] for all i, j, k
    assert np.all(t[:, None, :] <= t[:, :, None] + t[None, :, :] + 1e-9)
    # never shorter than the straight line
    xy = np.array([f.centre_m(c) for c in f.targets]) / f.drone.speed_mps
    euclid = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    assert np.all(t >= euclid - 1e-9)
    if not f.has_obstacles:
        assert np.allclose(t, euclid)


def test_lower_bound_exact_on_corner_rectangles():
    for rows, cols in [(3, 3), (4, 5), (6, 6), (10, 10)]:
        assert lower_bound_s(Field.rectangle(rows, cols)) == pytest.approx(rows * cols - 1)


def test_lower_bound_below_optimum_on_obstacle_field(ring_field):
    import itertools

    others = [int(c) for c in ring_field.targets if c != ring_field.start]
    best = min(
        score_tour(ring_field, (ring_field.start, *p)).flight_time_s
        for p in itertools.permutations(others)
    )
    assert lower_bound_s(ring_field) <= best + 1e-9
    assert best == pytest.approx(7.0)  # the ring can be flown with 7 side steps


def test_irregular_suite_is_valid():
    suite = irregular_suite()
    assert len(suite) >= 5
    assert len({f.name for f in suite}) == len(suite)
    assert any(f.has_obstacles for f in suite)


@pytest.mark.parametrize("bad", ["6x", "x6", "0x3", "6-6", "axb", "", "6x6x6"])
def test_parse_size_bad(bad):
    with pytest.raises(ValueError, match="size"):
        parse_size(bad)


def test_parse_size_good():
    assert parse_size("6x6") == (6, 6) and parse_size(" 3X4 ") == (3, 4)


def test_rectangle_refuses_a_name_that_is_no_string_by_naming_it() -> None:
    # the deep fuzz run's finding: `name or default` asked an array for its truth value
    with pytest.raises(ValueError, match="name must be a str"):
        Field.rectangle(1, 1, name=np.array([False, False]))  # type: ignore[arg-type]
