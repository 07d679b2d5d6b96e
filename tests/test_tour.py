import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field, lower_bound_s, score_tour
from agri_gym.generators import random_irregular_field


def serpentine(rows, cols):
    return [
        r * cols + (c if r % 2 == 0 else cols - 1 - c) for r in range(rows) for c in range(cols)
    ]


def test_serpentine_is_the_paper_optimum(field_6x6):
    s = score_tour(field_6x6, serpentine(6, 6))
    assert s.valid and s.problems == ()
    assert s.flight_time_s == pytest.approx(35.0)
    assert s.distance_m == pytest.approx(175.0)
    assert s.coverage == 1.0 and len(s.leg_times_s) == 35


def test_hand_computed_tour_on_obstacle_field(ring_field):
    # around the ring clockwise: seven side steps of 1 s
    s = score_tour(ring_field, [0, 1, 2, 5, 8, 7, 6, 3])
    assert s.valid and s.flight_time_s == pytest.approx(7.0)
    # a leg across the obstacle is flown around it: 1 + sqrt(2) instead of 2
    s2 = score_tour(ring_field, [0, 1, 7, 8, 5, 2, 6, 3])
    expected = 1 + (1 + math.sqrt(2)) + 1 + 1 + 1 + math.sqrt(10) + 1
    assert s2.valid and s2.flight_time_s == pytest.approx(expected)
    assert sum(s2.leg_times_s) == pytest.approx(s2.flight_time_s)


@pytest.mark.parametrize(
    ("tour", "needle"),
    [
        ([], "empty"),
        ([1, 0, 2, 5, 8, 7, 6, 3], "not at the start"),
        ([0, 1, 2, 5, 8, 7, 6], "never visited: 3"),
        ([0, 1, 2, 5, 8, 7, 6, 3, 3], "more than once: 3"),
        ([0, 1, 4, 2, 5, 8, 7, 6, 3], "no-fly cells: 4"),
        ([0, 1, 2, 5, 8, 7, 6, 3, 99], "outside"),
        ([0, 1, 2, 5, 8, 7, 6, 3, -1], "outside"),
    ],
)
def test_bad_tours_are_reported_not_raised(ring_field, tour, needle):
    s = score_tour(ring_field, tour)
    assert not s.valid
    assert any(needle in p for p in s.problems), s.problems


def test_free_cell_in_tour_is_invalid_and_unflyable():
    f = Field.from_ascii("S.-\n...")
    s = score_tour(f, [0, 1, 2, 5, 4, 3])
    assert not s.valid and any("free" in p for p in s.problems)
    assert math.isinf(s.flight_time_s)


def test_partial_tour_coverage(ring_field):
    s = score_tour(ring_field, [0, 1, 2])
    assert s.coverage == pytest.approx(3 / 8) and s.flight_time_s == pytest.approx(2.0)


@pytest.mark.parametrize(
    "bad", ["0123", [0, 1.0, 2], [0, None], np.zeros((2, 2), dtype=int), np.array([0.0, 1.0]), 7]
)
def test_malformed_tours_raise(ring_field, bad):
    with pytest.raises(ValueError, match="tour"):
        score_tour(ring_field, bad)


def test_wrong_field_type_raises():
    with pytest.raises(ValueError, match="Field"):
        score_tour("6x6", [0, 1])  # type: ignore[arg-type]


def test_numpy_tours_accepted(field_6x6):
    s = score_tour(field_6x6, np.array(serpentine(6, 6), dtype=np.int32))
    assert s.valid and s.flight_time_s == pytest.approx(35.0)


@st.composite
def field_and_permutation(draw):
    rows, cols = draw(st.integers(2, 5)), draw(st.integers(2, 5))
    fld = random_irregular_field(np.random.default_rng(draw(st.integers(0, 2**31))), rows, cols)
    others = [int(c) for c in fld.targets if c != fld.start]
    perm = draw(st.permutations(others))
    return fld, (fld.start, *perm)


@given(field_and_permutation())
def test_any_permutation_is_valid_and_above_the_lower_bound(case):
    fld, tour = case
    s = score_tour(fld, tour)
    assert s.valid
    assert s.flight_time_s >= lower_bound_s(fld) - 1e-9


# ------------------------------------------------------------------------- stop-and-turn
SAT = DroneSpec(motion="stop-and-turn")


def test_paper_numbers_are_the_plain_legs(ring_field):
    tour = [0, 1, 7, 8, 5, 2, 6, 3]
    s = score_tour(ring_field, tour)
    arr = np.array(tour)
    legs = ring_field.leg_distances_m(arr[:-1], arr[1:]) / ring_field.drone.speed_mps
    assert s.leg_times_s == tuple(legs.tolist())
    assert s.flight_time_s == float(legs.sum()) and s.motion == "paper"
    # 0-1 | 1-7 around the obstacle (3 runs) | 7-8 | 8-5-2 straight up | 2-6 (one bend) | 6-3
    assert s.runs == 9


def test_stop_and_turn_check_value_and_bound(field_6x6):
    f = field_6x6.with_drone(SAT)
    s = score_tour(f, serpentine(6, 6))
    assert s.valid and s.motion == "stop-and-turn" and s.runs == 11
    assert s.flight_time_s == pytest.approx(42 + 10 * math.sqrt(2), abs=1e-9)
    assert s.distance_m == pytest.approx(175.0)
    assert lower_bound_s(f) == pytest.approx(35 + 7 * 2.0)
    assert lower_bound_s(field_6x6) == pytest.approx(35.0)  # paper bound untouched


def test_leg_times_are_increments_of_the_cut_tour(ring_field):
    f = ring_field.with_drone(SAT)
    tour = [0, 1, 2, 5, 8, 7, 6, 3]
    s = score_tour(f, tour)
    cut = [score_tour(f, tour[: k + 1]).flight_time_s for k in range(len(tour))]
    np.testing.assert_allclose(s.leg_times_s, np.diff(cut), atol=1e-12)
    # 0 -> 1 alone is a 5 m run; 1 -> 2 extends it to 10 m: 4 - 2 sqrt(2) more
    assert s.leg_times_s[0] == pytest.approx(2 * math.sqrt(2))
    assert s.leg_times_s[1] == pytest.approx(4 - 2 * math.sqrt(2))
    assert sum(s.leg_times_s) == pytest.approx(s.flight_time_s)


def test_unflyable_stop_and_turn_tour():
    f = Field.from_ascii("S.-\n...", drone=SAT)
    s = score_tour(f, [0, 1, 2, 5, 4, 3])
    assert not s.valid and math.isinf(s.flight_time_s) and s.runs == 0
    assert s.leg_times_s[0] == pytest.approx(2 * math.sqrt(2)) and math.isinf(s.leg_times_s[1])


@st.composite
def motion_case(draw):
    fld, tour = draw(field_and_permutation())
    v, a = draw(st.floats(1.0, 12.0)), draw(st.floats(0.3, 6.0))
    jerk = draw(st.one_of(st.none(), st.floats(0.3, 20.0)))
    return fld.with_drone(DroneSpec(v, "stop-and-turn", a, jerk)), tour


@given(motion_case())
def test_stop_and_turn_above_its_bound_and_the_paper_time(case):
    fld, tour = case
    paper_field = fld.with_drone(DroneSpec(fld.drone.speed_mps))
    s, paper = score_tour(fld, tour), score_tour(paper_field, tour)
    assert s.valid and s.runs == paper.runs
    assert s.flight_time_s >= lower_bound_s(fld) - 1e-9
    assert lower_bound_s(fld) > lower_bound_s(paper_field)
    assert s.flight_time_s > paper.flight_time_s
