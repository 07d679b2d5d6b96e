"""The re-split for energy in any time left (issue 21): a window, parts of a mission."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterator

import numpy as np
import pytest
from conftest import T40_ARTS, every_split, t40_field, t40_orders
from hypothesis import Phase, assume, given, settings
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy_costs import build_units, estimated_build_s, sorties_energy_j
from planners.base import PlanResult
from planners.missions import energy_polish, splitting
from planners.missions.energy_polish import polish_for_energy, resplit_in_parts, tour_sorties
from planners.missions.route_first import SPLIT_RESERVE, route_first_split_second
from planners.missions.splitting import (
    energy_window,
    field_window,
    resplit_time_s,
    split,
    split_part,
    split_report,
    split_time_s,
)

ARTS = T40_ARTS
T40 = DroneSpec.preset("t40")


def small_cases() -> st.SearchStrategy[tuple[Field, list[int]]]:
    """Small T40 fields and random orders (:func:`conftest.t40_orders`)."""
    return t40_orders(battery_optional=True)


def _sorties_of(field: Field, tour: list[int]) -> list[list[int]]:
    return tour_sorties(field, tour)


def _brute_force(field: Field, order: list[int], objective: str, window: int) -> float:
    """The best valid split of ``order`` whose sorties hold at most ``window`` targets."""
    best = np.inf
    for tour in every_split(field, order):
        sorties = _sorties_of(field, tour)
        # the first sortie also carries the start itself, as the split counts it
        if max(len(s) for s in sorties) > window:
            continue
        score = score_tour(field, tour)
        if score.valid:
            value = score.energy_wh if objective == "energy" else score.mission_time_s
            best = min(best, float(value))  # type: ignore[arg-type]
    return best


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.generate])
@given(small_cases(), st.sampled_from(["energy", "time"]), st.integers(1, 3))
def test_split_within_a_window_equals_brute_force(
    case: tuple[Field, list[int]], objective: str, window: int
) -> None:
    field, order = case
    assume(field.drone.limited)  # an unlimited drone's split is its order, no returns
    expected = _brute_force(field, order, objective, window)
    if not np.isfinite(expected):
        with pytest.raises(ValueError, match="no split"):
            split(field, order, objective=objective, window=window)
        return
    tour = split(field, order, objective=objective, window=window)
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert max(len(s) for s in _sorties_of(field, list(tour))) <= window
    got = score.energy_wh if objective == "energy" else score.mission_time_s
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_the_window_binds_on_these_orders() -> None:
    """The window test above is not vacuous: a window of 1 costs energy where the tank holds 3."""
    field = t40_field(ARTS[3], "stop-and-turn", 200.0, tank_l=10.0)
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    assert energy_window(field, order) >= 3
    free = score_tour(field, split(field, order, objective="energy")).energy_wh
    narrow = score_tour(field, split(field, order, objective="energy", window=1)).energy_wh
    assert narrow == pytest.approx(_brute_force(field, order, "energy", 1), rel=1e-9)
    assert free < narrow  # type: ignore[operator]


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "3"])
def test_a_bad_window_is_refused(bad: object) -> None:
    field = t40_field(ARTS[0], "paper", 200.0, tank_l=10.0)
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    with pytest.raises(ValueError, match="window"):
        split(field, order, objective="energy", window=bad)  # type: ignore[arg-type]


def _prefix_then(field: Field, part: list[int]) -> Iterator[list[int]]:
    """Tours: every other target alone in a sortie, then every split of ``part``."""
    rest = [int(t) for t in field.targets if t != field.start and int(t) not in part]
    head = [field.start]
    for cell in rest:
        head += [cell, field.start]
    return every_split(field, [field.start, *part], head=head)


@pytest.mark.parametrize("motion", ["paper", "stop-and-turn"])
@pytest.mark.parametrize("seed", range(4))
def test_split_part_equals_brute_force_inside_a_mission(motion: str, seed: int) -> None:
    rng = np.random.default_rng(seed)
    field = t40_field("S.....\n......", motion, 200.0, tank_l=8.0, battery_wh=60.0)
    others = [int(t) for t in field.targets if t != field.start]
    part = [int(c) for c in rng.permutation(others)[:6]]
    best, best_tour = np.inf, None
    for tour in _prefix_then(field, part):
        score = score_tour(field, tour)
        if score.valid and score.energy_wh < best:  # type: ignore[operator]
            best, best_tour = float(score.energy_wh), tour  # type: ignore[arg-type]
    assert best_tour is not None
    sorties = split_part(field, part, first=False)
    assert [c for s in sorties for c in s] == part
    rest = [int(t) for t in field.targets if t != field.start and int(t) not in part]
    tour = [field.start]
    for sortie in [[c] for c in rest] + sorties:
        tour += [*sortie, field.start]
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert score.energy_wh == pytest.approx(best, rel=1e-9)
    # the whole order from the start: the energy split itself
    whole = [field.start, *part, *rest]
    flat = [field.start]
    for sortie in split_part(field, whole[1:], first=True):
        flat += [*sortie, field.start]
    assert score_tour(field, flat).energy_wh == pytest.approx(
        score_tour(field, split(field, whole, objective="energy")).energy_wh, rel=1e-9
    )


def _mission() -> tuple[Field, tuple[int, ...]]:
    """A T40 field of 60 targets and a serpentine mission split for time (several sorties)."""
    art = "S" + "." * 11 + "\n" + ("." * 12 + "\n") * 4
    field = t40_field(art, "stop-and-turn", 200.0, tank_l=20.0, battery_wh=400.0)
    order = [field.start, *sorted(int(t) for t in field.targets if t != field.start)]
    return field, split(field, order, objective="time")


class _FrozenClock:
    """``time`` for the polish: a clock that does not move (the test decides the time left)."""

    @staticmethod
    def perf_counter() -> float:
        return 0.0


def _energy(field: Field, tour: tuple[int, ...] | list[int]) -> float:
    return float(sorties_energy_j(field, tour_sorties(field, tour)).sum())


def test_no_time_for_the_whole_resplit_resplits_parts(monkeypatch: pytest.MonkeyPatch) -> None:
    field, own = _mission()
    sorties = tour_sorties(field, own)
    assert len(sorties) >= 4
    # an estimate of a second per target: the whole order (60 s) does not fit 30 s, runs do
    monkeypatch.setattr(energy_polish, "time", _FrozenClock)
    monkeypatch.setattr(energy_polish, "resplit_time_s", lambda f, o, w=None: float(len(o)))
    tour, info = polish_for_energy(field, own, deadline=30.0)
    assert info["resplit"].startswith("parts: ")
    assert f"of {len(sorties)} sorties" in info["resplit"]
    assert "smaller window" not in info["resplit"]
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert _energy(field, tour) <= _energy(field, own) * (1 + 1e-12)
    parts, how = resplit_in_parts(field, sorties, deadline=30.0)
    assert _energy(field, tour) <= float(sorties_energy_j(field, parts).sum()) * (1 + 1e-12)
    # the parts saved energy here (the time split's sorties are full; lighter ones cost less)
    assert float(sorties_energy_j(field, parts).sum()) < _energy(field, own)
    assert how == info["resplit"]


def test_a_sortie_too_long_for_its_window_is_split_in_a_smaller_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    field, own = _mission()
    sorties = tour_sorties(field, own)
    monkeypatch.setattr(energy_polish, "time", _FrozenClock)
    # a table of a second per target and window entry: only a window of 2 fits each sortie
    longest = max(len(s) for s in sorties) + 1

    def estimate(f: Field, o: list[int], w: int | None = None) -> float:
        return float(len(o) * (w if w is not None else len(o)))

    monkeypatch.setattr(energy_polish, "resplit_time_s", estimate)
    parts, how = resplit_in_parts(field, sorties, deadline=2.0 * longest / energy_polish.PART_SHARE)
    assert how.startswith(f"parts: {len(sorties)} of {len(sorties)}")
    assert "in a smaller window)" in how  # every sortie but a short last one
    tour = [field.start]
    for sortie in parts:
        tour += [*sortie, field.start]
    assert score_tour(field, tour).valid
    assert float(sorties_energy_j(field, parts).sum()) <= _energy(field, own) * (1 + 1e-12)


@pytest.mark.parametrize("left_s", [0.0, 1e-3, 0.05, 0.3])
def test_a_resplit_in_a_tiny_time_is_valid_no_worse_and_says_what_ran(left_s: float) -> None:
    field, own = _mission()
    tour, info = polish_for_energy(field, own, deadline=time.perf_counter() + left_s)
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert _energy(field, tour) <= _energy(field, own) * (1 + 1e-12)
    how = info["resplit"]
    assert how == "optimal" or how.startswith(("parts: ", "skipped: no time left", "fallback"))


def test_the_estimates_see_the_order_and_the_window() -> None:
    big = t40_field("S" + "." * 39 + "\n" + ("." * 40 + "\n") * 9, "stop-and-turn", 600.0)
    others = [int(t) for t in big.targets if t != big.start]
    rows = [big.start, *sorted(others)]  # straight rows of 40: runs cost more to build
    rng = np.random.default_rng(0)
    scattered = [big.start, *(int(c) for c in rng.permutation(others))]
    assert build_units(big, rows) > 2 * build_units(big, scattered)
    assert estimated_build_s(big, order=rows) > estimated_build_s(big, order=scattered)
    assert resplit_time_s(big, rows, 40) > resplit_time_s(big, rows, 4)
    assert resplit_time_s(big, rows[:50]) < resplit_time_s(big, rows)
    assert 1 <= energy_window(big, rows) <= field_window(big)


def _battery_field() -> Field:
    """A T40 field whose time split, the battery in Wh lifted, is over ``battery_wh``."""
    art = "S.....\n..#...\n......\n......"
    return t40_field(art, "stop-and-turn", 100.0, battery_wh=150.0)


def test_the_time_split_consults_the_order_estimate_before_building(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A far deadline but an order whose table is expected to take longer: the fallback."""
    field = _battery_field()
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    deadline = time.perf_counter() + 600.0
    assert split_report(field, order, objective="time", deadline=deadline)[1] == "optimal"
    monkeypatch.setattr(splitting, "resplit_time_s", lambda f, o, w=None: 1e6)
    tour, how = split_report(field, order, objective="time", deadline=deadline)
    assert how.startswith("fallback: ") and "re-split (0 exactly, " in how
    assert score_tour(field, tour).valid
    tour, how = split_report(field, order, objective="energy", deadline=deadline)
    assert how == "fallback: time split"
    assert score_tour(field, tour).valid


def test_route_first_keeps_the_split_s_expected_time_out_of_the_open_plan() -> None:
    field = _battery_field()
    assert field.drone.battery_wh is not None  # the time split may build the energy table
    assert split_time_s(field, "time") > 0.0
    seen: list[float | None] = []

    def plan_open(fld: Field, *, seed: int | None, time_limit_s: float | None) -> PlanResult:
        seen.append(time_limit_s)
        order = (fld.start, *(int(t) for t in fld.targets if t != fld.start))
        return PlanResult(order, 0.0, 0.0, "fake", {})

    for limit in (0.05, 1.0, 100.0):
        seen.clear()
        result = route_first_split_second(plan_open, field, seed=0, time_limit_s=limit)
        room = split_time_s(field, "time")
        assert seen[0] is not None
        assert seen[0] <= max(0.3 * limit, limit - room) + 1e-12
        assert seen[0] <= limit * (1.0 - SPLIT_RESERVE) + 1e-12
        assert score_tour(field, result.tour).valid


def test_the_time_split_repairs_its_sorties_over_the_battery_one_by_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """No time for the whole order's table, time for each sortie's: each re-split exactly."""
    art = "S.....\n..#...\n......\n......"
    field = t40_field(art, "stop-and-turn", 100.0, battery_wh=40.0, tank_l=8.0)
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    optimal = score_tour(field, split(field, order, objective="time"))
    # a second per target: the whole order (23 s) is late for 18 s; each sortie (<= 8) fits
    monkeypatch.setattr(splitting, "resplit_time_s", lambda f, o, w=None: float(len(o)))
    tour, how = split_report(field, order, objective="time", deadline=time.perf_counter() + 18.0)
    over = int(how.split()[1])
    assert (
        over >= 1 and how == f"fallback: {over} sorties over battery_wh re-split ({over} exactly)"
    )
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert [c for c in tour if c != field.start] == order[1:]
    assert score.mission_time_s >= optimal.mission_time_s * (1 - 1e-12)


@pytest.mark.parametrize("battery_s", [None, 400.0])
def test_no_time_for_any_sortie_s_table_cuts_at_the_battery(battery_s: float | None) -> None:
    art = "S.....\n..#...\n......\n......"
    field = t40_field(art, "stop-and-turn", 100.0, battery_wh=40.0, tank_l=8.0)
    field = field.with_drone(dataclasses.replace(field.drone, battery_s=battery_s))
    order = [field.start, *(int(t) for t in field.targets if t != field.start)]
    tour, how = split_report(field, order, objective="time", deadline=0.0)
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert [c for c in tour if c != field.start] == order[1:]
    optimal = score_tour(field, split(field, order, objective="time"))
    assert score.mission_time_s >= optimal.mission_time_s * (1 - 1e-12)
    if battery_s is None:  # cut where the battery runs out, each piece priced exactly
        assert how.endswith(" cut at the battery)")
        assert max(score.sortie_energy_wh) <= 40.0 * (1 + 1e-9)  # type: ignore[operator]
    else:  # battery_s too: the most-power bound keeps both
        assert how.endswith("(0 exactly)")
