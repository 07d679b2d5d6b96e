"""Planning for energy (issue 21, parts 3 and 5): the sortie energies, the split, the planners."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
from conftest import T40_ARTS, every_split, t40_field, t40_orders
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy_costs import SortieEnergies, estimated_build_s, sorties_energy_j
from agri_gym.motion import speed_phases, speed_phases_many
from planners.missions.energy_polish import polish_for_energy
from planners.missions.splitting import split, split_report, split_time_s

ARTS = T40_ARTS
T40 = DroneSpec.preset("t40")


@pytest.mark.parametrize("jerk", [None, 4.0])
def test_speed_phases_many_matches_one_by_one(jerk: float | None) -> None:
    d = np.array([0.0, 0.3, 2.0, 11.0, 19.6, 60.0, 400.0])
    duration, a0, j = speed_phases_many(d, 7.0, 2.5, jerk)
    for r, dist in enumerate(d):
        phases = speed_phases(float(dist), 7.0, 2.5, jerk)
        assert len(phases) == duration.shape[1]
        for p, (t, a, jj) in enumerate(phases):
            assert duration[r, p] == pytest.approx(t, abs=1e-12)
            if t > 0:
                assert a0[r, p] == pytest.approx(a, abs=1e-12)
                assert j[r, p] == pytest.approx(jj, abs=1e-12)


def _tour_with_sortie(field: Field, order: list[int], i: int, j: int) -> tuple[list[int], int]:
    """A tour flying ``o_1 .. o_{i-1}``, then ``o_i .. o_j``, then the rest; the sortie index."""
    m = len(order) - 1
    tour = [field.start, *order[1:i]]
    if i > 1:
        tour.append(field.start)
    tour += [*order[i : j + 1], field.start]
    if j < m:
        tour += [*order[j + 1 :], field.start]
    return tour, 1 if i > 1 else 0


@pytest.mark.parametrize("motion", ["paper", "stop-and-turn"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sortie_energies_match_the_scorer(motion: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    field = t40_field("S.......\n...#....\n........\n-.......", motion, 60.0)
    others = [int(t) for t in field.targets if t != field.start]
    if seed == 2:  # a serpentine order: long straight runs cut by the sorties
        order = [field.start, *sorted(others)]
    else:
        order = [field.start, *(int(c) for c in rng.permutation(others))]
    table = SortieEnergies(field, np.array(order))
    m = len(order) - 1
    pairs = [(i, j) for i in range(1, m + 1) for j in range(i, m + 1)]
    got = table.energies_j(np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]))
    full = table.table(m)
    for (i, j), e in zip(pairs, got, strict=True):
        tour, k = _tour_with_sortie(field, order, i, j)
        expected = score_tour(field, tour).sortie_energy_wh[k] * 3600.0
        assert e == pytest.approx(expected, rel=1e-9)
        assert full[i, j - i] == pytest.approx(e, rel=1e-12)


def _brute_force(field: Field, order: list[int], objective: str) -> float:
    best = np.inf
    for tour in every_split(field, order):
        score = score_tour(field, tour)
        if score.valid:
            value = score.energy_wh if objective == "energy" else score.mission_time_s
            best = min(best, float(value))  # type: ignore[arg-type]
    return best


def energy_cases() -> st.SearchStrategy[tuple[Field, list[int]]]:
    """Small T40 fields and random orders (:func:`conftest.t40_orders`)."""
    return t40_orders(battery_optional=False)


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.generate])
@given(energy_cases(), st.sampled_from(["energy", "time"]))
def test_split_under_energy_equals_brute_force(
    case: tuple[Field, list[int]], objective: str
) -> None:
    field, order = case
    expected = _brute_force(field, order, objective)
    if not np.isfinite(expected):
        with pytest.raises(ValueError, match="no split"):
            split(field, order, objective=objective)
        return
    tour = split(field, order, objective=objective)
    score = score_tour(field, tour)
    assert score.valid, score.problems
    value = score.energy_wh if objective == "energy" else score.mission_time_s
    assert value == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert [c for c in tour if c != field.start] == order[1:]


def test_split_objective_is_checked() -> None:
    field = t40_field(ARTS[0], "paper", 500.0)
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    with pytest.raises(ValueError, match="objective must be one of"):
        split(field, order, objective="fuel")
    plain = Field.from_ascii(ARTS[0]).with_drone(DroneSpec(tank_l=0.1))
    order = [plain.start, *(int(t) for t in plain.targets if t != plain.start)]
    with pytest.raises(ValueError, match="power model"):
        split(plain, order, objective="energy")


def _mission_field() -> Field:
    """23 T40 cells, 7 L each, a 60 Wh battery: six sorties or more, the battery binding."""
    art = "S.....\n..#...\n......\n......"
    return t40_field(art, "stop-and-turn", 600.0, battery_wh=60.0)


def test_sorties_energy_j_is_the_scorers() -> None:
    field = _mission_field()
    others = [int(t) for t in field.targets if t != field.start]
    sorties = [others[:3], others[3:5][::-1], [others[7]]]
    tour = [field.start, *others[:3], field.start, *others[3:5][::-1], field.start]
    tour += [others[7], field.start]
    got = sorties_energy_j(field, sorties)
    expected = np.asarray(score_tour(field, tour).sortie_energy_wh) * 3600.0
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    with pytest.raises(ValueError, match="a sortie needs a target"):
        sorties_energy_j(field, [[field.start]])


PLANNERS = ["greedy", "serpentine", "lkh", "exact", "sa", "ga", "pyvrp"]


#: Planners whose tour does not depend on the clock: their time-objective run is the same order.
CLOCK_FREE = {"greedy", "serpentine", "exact"}


@pytest.mark.parametrize("name", PLANNERS)
def test_energy_objective_never_uses_more_than_time(name: str) -> None:
    if name == "pyvrp":
        pytest.importorskip("pyvrp")
    field = _mission_field()
    result = planners.make(name, objective="energy").plan(field, seed=0, time_limit_s=2.0)
    energy = score_tour(field, result.tour)
    assert energy.valid, energy.problems
    # the guarantee: never more than the planner's own (time) mission that it re-split
    own = score_tour(field, result.info["time_tour"])
    assert own.valid, own.problems
    assert energy.energy_wh <= own.energy_wh * (1 + 1e-9)
    if name in CLOCK_FREE:
        timed = planners.make(name, objective="time").plan(field, seed=0, time_limit_s=2.0)
        assert tuple(timed.tour) == tuple(result.info["time_tour"])


def test_energy_objective_is_checked() -> None:
    with pytest.raises(ValueError, match="objective must be one of"):
        planners.make("greedy", objective="fuel")
    plain = Field.from_ascii(ARTS[0]).with_drone(DroneSpec(tank_l=0.1))
    with pytest.raises(ValueError, match="power model"):
        planners.make("greedy", objective="energy").plan(plain, seed=0)


def _order(field: Field) -> list[int]:
    return [field.start, *(int(t) for t in field.targets if t != field.start)]


def test_split_past_its_deadline_falls_back_to_a_valid_split() -> None:
    field = _mission_field()
    order = _order(field)
    # the deadline has passed: no sortie energy table, the time split instead (labelled)
    tour, how = split_report(field, order, objective="energy", deadline=0.0)
    assert how == "fallback: time split"
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert [c for c in tour if c != field.start] == order[1:]
    assert tour == split(field, order, objective="time", deadline=0.0)
    # with time to spare the same split is the optimal one, and uses no more energy
    best, how = split_report(field, order, objective="energy", deadline=time.perf_counter() + 60)
    assert how == "optimal"
    assert best == split(field, order, objective="energy")
    assert score_tour(field, best).energy_wh <= score.energy_wh * (1 + 1e-12)


def test_time_split_past_its_deadline_keeps_the_battery_in_wh() -> None:
    field = t40_field("S.....\n..#...\n......\n......", "stop-and-turn", 100.0, battery_wh=150.0)
    order = _order(field)
    # without battery_wh the time split's sorties would be over the battery
    lifted = field.with_drone(dataclasses.replace(field.drone, battery_wh=None))
    assert not score_tour(field, split(lifted, order)).valid
    tour, how = split_report(field, order, objective="time", deadline=0.0)
    # no time: the sorties over the battery cut where it runs out, none re-split exactly
    assert how.startswith("fallback: ") and how.endswith("(0 exactly, 1 cut at the battery)")
    score = score_tour(field, tour)
    assert score.valid, score.problems
    optimal, how = split_report(field, order, objective="time")
    assert how == "optimal"
    assert score_tour(field, optimal).valid
    assert score_tour(field, optimal).mission_time_s <= score.mission_time_s * (1 + 1e-12)
    # where the most-power bound leaves no split, the sortie is priced after all (valid)
    tight = _mission_field()
    tour, how = split_report(tight, _order(tight), objective="time", deadline=0.0)
    assert how.startswith("fallback: ")
    score = score_tour(tight, tour)
    assert score.valid, score.problems
    best = score_tour(tight, split(tight, _order(tight), objective="time"))
    assert best.mission_time_s <= score.mission_time_s * (1 + 1e-12)


def test_time_split_builds_no_energy_table_where_the_battery_does_not_bind() -> None:
    field = t40_field(ARTS[3], "stop-and-turn", 200.0, tank_l=10.0)
    order = _order(field)
    # the relaxation's sorties are within battery_wh: optimal even past the deadline
    tour, how = split_report(field, order, objective="time", deadline=0.0)
    assert how == "optimal"
    assert tour == split(field, order, objective="time")
    assert score_tour(field, tour).valid


def test_estimated_build_time_grows_with_the_targets() -> None:
    small = _mission_field()
    big = t40_field("S" + "." * 39 + "\n" + ("." * 40 + "\n") * 9, "stop-and-turn", 600.0)
    assert 0.0 < estimated_build_s(small) < estimated_build_s(big)
    assert split_time_s(big) > estimated_build_s(big)


def test_energy_objective_with_no_time_to_spare_is_valid_and_no_worse() -> None:
    field = _mission_field()
    result = planners.make("greedy", objective="energy").plan(field, seed=0, time_limit_s=1e-3)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    own = score_tour(field, result.info["time_tour"])
    assert score.energy_wh <= own.energy_wh * (1 + 1e-9)
    tour, info = polish_for_energy(field, result.info["time_tour"], deadline=0.0)
    assert info["resplit"] == "skipped: no time left"
    assert tour == tuple(result.info["time_tour"])
