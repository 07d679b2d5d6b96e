"""The motion model against independent integrations of the speed profile."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field, score_tour
from agri_gym.costs import path_cost_terms
from agri_gym.generators import random_irregular_field
from agri_gym.motion import (
    HEADING_TOL_RAD,
    full_run_m,
    path_timing,
    rest_to_rest_time_s,
    run_overhead_s,
    same_heading,
    speed_phases,
    stop_overhead_s,
    tour_polyline,
    tour_time_s,
)

SAT = DroneSpec(motion="stop-and-turn")  # 5 m/s, 2.5 m/s^2


# ------------------------------------------------------------- independent reference integrators
def simulate_run(d: float, v: float, a: float) -> float:
    """Event-driven, exact integration of the bang-bang speed law along one straight run.

    The controller only knows the physics: brake when the braking distance reaches what is
    left, else accelerate up to v, else cruise. Each phase is integrated in closed form and
    ends at the first event (speed limit, braking point, rest).
    """
    x = s = t = 0.0
    for _ in range(10):
        left = d - x
        if left <= 1e-12 and s <= 1e-12:
            return t
        if s * s / (2 * a) >= left - 1e-12:  # brake to rest
            t += s / a
            x += s * s / (2 * a)
            s = 0.0
        elif s < v - 1e-12:  # accelerate until v or until braking must start
            tau_v = (v - s) / a
            # (s + a tau)^2 / 2a = left - s tau - a tau^2 / 2
            qa, qb, qc = a, 2 * s, s * s / a - left
            tau_b = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
            tau = min(tau_v, tau_b)
            x += s * tau + a * tau * tau / 2
            s += a * tau
            t += tau
        else:  # cruise until the braking point
            tau = (left - s * s / (2 * a)) / s
            x += s * tau
            t += tau
    raise AssertionError("the simulation did not come to rest")


def euler_run(d: float, v: float, a: float, dt: float = 1e-4) -> float:
    """A plain small-step integration of the same law (a sanity check of simulate_run)."""
    x = s = t = 0.0
    while True:
        acc = -a if s * s / (2 * a) >= d - x else (a if s < v else 0.0)
        s_new = min(v, max(s + acc * dt, 0.0))
        x += 0.5 * (s + s_new) * dt
        s = s_new
        t += dt
        if s == 0.0 and acc < 0:
            return t


def reference_time(field: Field, tour, v: float, a: float) -> tuple[float, int]:
    """Flight time by the slow road: every leg's waypoints, runs merged one segment at a time."""
    pts: list[tuple[float, float]] = [field.centre_m(tour[0])]
    for p, q in itertools.pairwise(tour):
        pts.extend(field.leg_waypoints_m(p, q)[1:])
    runs: list[float] = []
    heading = None
    for (x0, y0), (x1, y1) in itertools.pairwise(pts):
        length = math.hypot(x1 - x0, y1 - y0)
        h = math.atan2(y1 - y0, x1 - x0)
        diff = None if heading is None else abs((h - heading + math.pi) % (2 * math.pi) - math.pi)
        if diff is not None and diff <= 1e-9:
            runs[-1] += length
        else:
            runs.append(length)
        heading = h
    return sum(simulate_run(r, v, a) for r in runs), len(runs)


# ------------------------------------------------------------------------------ single runs
@pytest.mark.parametrize("d", [0.3, 5.0, 9.99, 10.0, 10.01, 25.0, 123.4])
def test_closed_form_equals_exact_integration(d):
    assert rest_to_rest_time_s(d, 5.0, 2.5) == pytest.approx(simulate_run(d, 5.0, 2.5), abs=1e-9)


@pytest.mark.parametrize("d", [2.0, 25.0])
def test_exact_integrator_agrees_with_small_steps(d):
    assert simulate_run(d, 5.0, 2.5) == pytest.approx(euler_run(d, 5.0, 2.5), abs=2e-3)


def test_hand_values():
    # 25 m: accelerate 2 s (5 m), cruise 3 s, brake 2 s; 5 m never reaches 5 m/s: 2 sqrt(2)
    assert rest_to_rest_time_s(25.0, 5.0, 2.5) == pytest.approx(7.0)
    assert rest_to_rest_time_s(5.0, 5.0, 2.5) == pytest.approx(2 * math.sqrt(2))
    assert full_run_m(SAT) == pytest.approx(10.0) and stop_overhead_s(SAT) == pytest.approx(2.0)
    # autopilot defaults quoted in the issue: ArduPilot ~6.5 s and PX4 ~2.4 s per stop
    ardu = DroneSpec(10.0, "stop-and-turn", 2.5, 1.0)
    px4 = DroneSpec(5.0, "stop-and-turn", 3.0, 4.0)
    assert stop_overhead_s(ardu) == pytest.approx(6.5)
    assert stop_overhead_s(px4) == pytest.approx(5 / 3 + 0.75)


def integrate_phases(phases):
    """Exact polynomial integration of constant-jerk phases -> (x, v, a, max v, max |a|)."""
    x = v = 0.0
    a_end = 0.0
    vmax = amax = 0.0
    for dur, a0, j in phases:
        x += v * dur + a0 * dur**2 / 2 + j * dur**3 / 6
        v_mid_candidates = [v, v + a0 * dur + j * dur**2 / 2]
        if j != 0.0 and 0 < -a0 / j < dur:  # speed extremum inside the phase
            tau = -a0 / j
            v_mid_candidates.append(v + a0 * tau + j * tau**2 / 2)
        vmax = max(vmax, *v_mid_candidates)
        v += a0 * dur + j * dur**2 / 2
        a_end = a0 + j * dur
        amax = max(amax, abs(a0), abs(a_end))
    return x, v, a_end, vmax, amax


@pytest.mark.parametrize(
    ("v", "a", "j"), [(5.0, 2.5, 1.0), (10.0, 2.5, 1.0), (5.0, 3.0, 4.0), (5.0, 2.5, 50.0)]
)
@pytest.mark.parametrize("d", [0.01, 0.5, 3.0, 10.0, 22.0, 40.0, 300.0])
def test_scurve_phases_fly_the_run_within_the_limits(v, a, j, d):
    phases = speed_phases(d, v, a, j)
    assert len(phases) == 7 and all(p[0] >= 0 for p in phases)
    x, v_end, a_end, vmax, amax = integrate_phases(phases)
    assert x == pytest.approx(d, abs=1e-9) and abs(v_end) < 1e-9 and abs(a_end) < 1e-9
    assert vmax <= v + 1e-9 and amax <= a + 1e-9
    assert all(abs(p[2]) <= j for p in phases)
    # acceleration is continuous from phase to phase (the S-curve's point)
    for (d0, a0, j0), (_, a1, _) in itertools.pairwise(phases):
        assert a0 + j0 * d0 == pytest.approx(a1, abs=1e-9)
    assert sum(p[0] for p in phases) == pytest.approx(rest_to_rest_time_s(d, v, a, j), abs=1e-9)
    # a jerk limit can only slow the run down
    assert rest_to_rest_time_s(d, v, a, j) >= rest_to_rest_time_s(d, v, a) - 1e-12


@pytest.mark.parametrize("d", [0.5, 5.0, 25.0, 200.0])
def test_trapezoid_phases_integrate_to_the_run(d):
    x, v_end, _, vmax, amax = integrate_phases(speed_phases(d, 5.0, 2.5))
    assert x == pytest.approx(d, abs=1e-9) and abs(v_end) < 1e-9
    assert vmax <= 5.0 + 1e-9 and amax <= 2.5 + 1e-12


def test_jerk_to_infinity_approaches_the_trapezoid():
    d = np.array([0.5, 5.0, 10.0, 25.0, 200.0])
    trap = rest_to_rest_time_s(d, 5.0, 2.5)
    gaps = [np.abs(rest_to_rest_time_s(d, 5.0, 2.5, j) - trap).max() for j in (1, 10, 1e3, 1e6)]
    assert all(g1 < g0 for g0, g1 in itertools.pairwise(gaps))
    assert gaps[-1] < 1e-5


@pytest.mark.parametrize("jerk", [None, 1.0, 4.0, 30.0])
def test_overhead_shape(jerk):
    # lower_bound_s relies on: concave up to full_run_m, constant after it; trapezoid monotone
    drone = DroneSpec(5.0, "stop-and-turn", 2.5, jerk)
    full = full_run_m(drone)
    d = np.linspace(0.0, full, 3001)
    o = run_overhead_s(d, drone)
    assert o[0] == 0.0 and (np.diff(o, 2) <= 1e-9).all()
    assert o[-1] == pytest.approx(stop_overhead_s(drone))
    beyond = run_overhead_s(np.linspace(full, 5 * full, 50), drone)
    np.testing.assert_allclose(beyond, stop_overhead_s(drone), atol=1e-9)
    if jerk is None:
        assert (np.diff(o) >= -1e-12).all()
    # what the bound uses, min(o, o_long), is non-decreasing in every case
    assert (np.diff(np.minimum(o, stop_overhead_s(drone))) >= -1e-12).all()


def test_scurve_overhead_can_exceed_its_long_run_value():
    drone = DroneSpec(5.0, "stop-and-turn", 2.5, 1.0)  # a never reached: pure jerk phases
    d = np.linspace(0.0, full_run_m(drone), 1001)
    assert run_overhead_s(d, drone).max() > stop_overhead_s(drone) + 0.3


def test_bad_distances_raise():
    with pytest.raises(ValueError, match="non-negative"):
        rest_to_rest_time_s(-1.0, 5.0, 2.5)
    with pytest.raises(ValueError, match="distance_m"):
        speed_phases(float("nan"), 5.0, 2.5)


# ------------------------------------------------------------------------------- whole tours
def serpentine(rows, cols):
    return [
        r * cols + (c if r % 2 == 0 else cols - 1 - c) for r in range(rows) for c in range(cols)
    ]


def test_check_value_of_the_issue():
    f = Field.rectangle(6, 6, drone=SAT)
    s = score_tour(f, serpentine(6, 6))
    assert s.valid and s.runs == 11
    assert s.flight_time_s == pytest.approx(42 + 10 * math.sqrt(2), abs=1e-9)
    assert reference_time(f, serpentine(6, 6), 5.0, 2.5)[0] == pytest.approx(56.142, abs=1e-3)


def test_a_straight_row_is_one_run_across_cells_and_legs():
    f = Field.rectangle(1, 6, drone=SAT)
    s = score_tour(f, [0, 1, 2, 3, 4, 5])
    assert s.runs == 1 and s.flight_time_s == pytest.approx(25 / 5 + 2)
    # reversing is a change of heading
    s2 = score_tour(f, [0, 2, 1, 3, 4, 5])
    assert s2.runs == 3  # out to 2, back to 1, out again to 5


def test_a_long_leg_over_cells_merges_with_its_neighbours():
    f = Field.rectangle(2, 4, drone=SAT)
    # 0 -> 1, 1 -> 3 (flies over 2), back along the second row, then 2 last
    tour = [0, 1, 3, 7, 6, 5, 4, 2]
    s = score_tour(f, tour)
    want, runs = reference_time(f, tour, 5.0, 2.5)
    assert s.runs == runs == 4  # 0-3, down, 7-4, diagonal up to 2
    assert s.flight_time_s == pytest.approx(want, abs=1e-9)
    # run 0 -> 3 is 15 m: 15/5 + 2 = 5 s
    assert s.leg_times_s[0] + s.leg_times_s[1] == pytest.approx(5.0)


def test_a_detour_bend_is_a_stop(ring_field):
    f = ring_field.with_drone(SAT)
    points, leg_end = tour_polyline(f, [1, 7])
    assert len(points) == 4 and leg_end.tolist() == [3]  # around the obstacle: two bends
    timing = path_timing(points, f.drone)
    assert timing.runs == 3
    # 1 -> corner (0.707 cells), along the obstacle's side (1 cell), corner -> 7
    side = math.sqrt(2) / 2 * 5.0
    want = 2 * float(rest_to_rest_time_s(side, 5.0, 2.5)) + float(rest_to_rest_time_s(5.0, 5, 2.5))
    assert timing.flight_time_s == pytest.approx(want, abs=1e-12)


def test_ring_tour_counts_its_sides(ring_field):
    f = ring_field.with_drone(SAT)
    s = score_tour(f, [0, 1, 2, 5, 8, 7, 6, 3])
    assert s.runs == 4  # three sides of 10 m, then 6 -> 3 (5 m)
    assert s.flight_time_s == pytest.approx(3 * 4.0 + 2 * math.sqrt(2))


@st.composite
def tour_case(draw):
    rows, cols = draw(st.integers(2, 5)), draw(st.integers(2, 5))
    seed = draw(st.integers(0, 2**31))
    fld = random_irregular_field(np.random.default_rng(seed), rows, cols)
    v = draw(st.floats(1.0, 12.0))
    a = draw(st.floats(0.5, 6.0))
    fld = fld.with_drone(DroneSpec(v, "stop-and-turn", a))
    others = [int(c) for c in fld.targets if c != fld.start]
    return fld, (fld.start, *draw(st.permutations(others))), v, a


@given(tour_case())
def test_scorer_agrees_with_step_by_step_integration(case):
    fld, tour, v, a = case
    s = score_tour(fld, tour)
    want, runs = reference_time(fld, tour, v, a)
    assert s.valid and s.runs == runs
    assert s.flight_time_s == pytest.approx(want, abs=1e-9 * max(1.0, want))
    assert sum(s.leg_times_s) == pytest.approx(s.flight_time_s, abs=1e-9 * max(1.0, want))
    assert tour_time_s(fld, tour) == pytest.approx(s.flight_time_s, abs=1e-9 * max(1.0, want))


@given(tour_case())
def test_runs_are_the_same_under_the_paper_model(case):
    fld, tour, _, _ = case
    paper = score_tour(fld.with_drone(DroneSpec(fld.drone.speed_mps)), tour)
    assert paper.runs == score_tour(fld, tour).runs
    assert paper.flight_time_s <= score_tour(fld, tour).flight_time_s


# ---------------------------------------------------------------------------- planner terms
@st.composite
def terms_case(draw):
    fld, tour, v, _ = draw(tour_case())
    a = draw(st.floats(0.5, 6.0))
    jerk = draw(st.one_of(st.none(), st.floats(0.5, 20.0)))
    return fld.with_drone(DroneSpec(v, "stop-and-turn", a, jerk)), tour


@given(terms_case())
def test_cost_terms_bound_the_flight_time_and_are_exact_when_they_say_so(case):
    fld, tour = case
    terms = path_cost_terms(fld)
    order = fld.target_position[list(tour)]
    true = tour_time_s(fld, tour)
    full = terms.total_s(order)
    if fld.drone.jerk_mps3 is None:
        assert full >= true - 1e-9
        assert terms.total_s(order, hops=False) >= full - 1e-9
    if terms.exact:
        assert full == pytest.approx(true, abs=1e-9 * max(1.0, true))


@given(st.integers(0, 2**31), st.integers(2, 5), st.integers(2, 5))
def test_cost_terms_exact_with_obstacles_when_runs_are_long(seed, rows, cols):
    # a = 10: full speed after 2.5 m < sqrt(2) * 5 m, so every multi-piece run is a full run
    fld = random_irregular_field(np.random.default_rng(seed), rows, cols)
    fld = fld.with_drone(DroneSpec(5.0, "stop-and-turn", 10.0))
    terms = path_cost_terms(fld)
    assert terms.exact
    rng = np.random.default_rng(seed)
    others = [int(c) for c in fld.targets if c != fld.start]
    tour = [fld.start, *rng.permutation(others).tolist()]
    true = tour_time_s(fld, tour)
    assert terms.total_s(fld.target_position[tour]) == pytest.approx(true, abs=1e-9)


def test_cost_terms_on_the_serpentine():
    f = Field.rectangle(6, 6, drone=SAT)
    terms = path_cost_terms(f)
    order = f.target_position[serpentine(6, 6)]
    assert terms.exact and terms.stop_s == pytest.approx(2.0)
    assert terms.total_s(order) == pytest.approx(42 + 10 * math.sqrt(2))
    # without the degree-4 terms every 5 m hop is charged a full stop: 35 + 11 * 2
    assert terms.total_s(order, hops=False) == pytest.approx(57.0)
    # a stop at 6 (end of row 0 -> down -> row 1), none at 1 (0 -> 1 -> 2 straight)
    assert terms.turn_s(4, 5, 11) == pytest.approx(2.0)
    assert terms.turn_s(0, 1, 2) == 0.0
    assert terms.turn_s(-1, 0, 1) == pytest.approx(2.0)  # the first run starts at rest
    assert terms.hop_s(4, 5, 11, 10) == pytest.approx(2 * math.sqrt(2) - 1 - 2)
    # vectorised over arrays of triples
    np.testing.assert_allclose(terms.turn_s([4, 0], [5, 1], [11, 2]), [2.0, 0.0])


def test_cost_terms_paper_model_is_the_travel_time_matrix(ring_field):
    from agri_gym import travel_time_matrix

    terms = path_cost_terms(ring_field)
    n = ring_field.n_targets
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    np.testing.assert_allclose(terms.pair_s(i, j), travel_time_matrix(ring_field), atol=1e-12)
    assert terms.stop_s == 0.0 and terms.exact
    assert not terms.turn_s(0, 1, 2).any()


_COMPONENT = st.one_of(
    st.just(0.0),
    st.integers(-4, 4).map(lambda k: 5.0 * k),
    st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False),
)


@given(
    st.tuples(_COMPONENT, _COMPONENT),
    st.tuples(_COMPONENT, _COMPONENT),
    st.floats(-3e-9, 3e-9),
    st.booleans(),
)
@example((0.0, 0.0), (-5.0, -5.0), 0.0, False)  # a zero vector: the products' signed zeros
@example((-0.0, 0.0), (5.0, -5.0), 0.0, False)
def test_same_heading_is_the_arctan2_test(u, w, tilt, rotate) -> None:
    """The arctan2-free test agrees with its definition (the arctan2 of the code before it,
    its dot a numpy sum), near the tolerance too."""
    a = np.array(u, dtype=float)
    b = np.array(w, dtype=float)
    if rotate:  # w: u turned by a few tolerances, the borderline cases
        c, s = np.cos(tilt), np.sin(tilt)
        b = np.array([a[0] * c - a[1] * s, a[0] * s + a[1] * c]) * 2.0
    cross = a[0] * b[1] - a[1] * b[0]
    dot = (a * b).sum(axis=-1)
    expected = bool(np.arctan2(abs(cross), dot) <= HEADING_TOL_RAD)
    assert bool(same_heading(a, b)) == expected
    both = same_heading(np.stack([a, b]), np.stack([b, a]))
    assert both.tolist() == [expected, expected]
