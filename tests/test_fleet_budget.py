"""The fleet planners' clock (issues 22 and 25): what they do when the budget is too short.

Every stage of a fleet plan reads one deadline; a stage the time left cannot hold is replaced
by a labelled cheaper one (``info["fallback"]``). These tests check that those fallbacks give
valid, conflict-free plans (re-scored by :func:`agri_gym.score_fleet`) and say so; how long a
call takes is measured by ``scripts/bench_time_limits.py --fleet K``, never asserted here.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.fleet import FleetSpec, score_fleet
from agri_gym.generators import realistic_field
from planners.base import PlanResult
from planners.fleet import native, score_fleet_plan
from planners.fleet.quick_split import quick_mission, quick_split, sweep_order
from planners.fleet.schedule import stagger_plan
from planners.fleet.split import minmax_split

#: The benchmark's drone (scripts/bench_fleet.py): stop-and-turn, 20 L, 15 min, 90 s refills.
DRONE = DroneSpec(motion="stop-and-turn", tank_l=20.0, battery_s=900.0, turnaround_s=90.0)


@pytest.fixture(scope="module")
def field_20ha() -> Field:
    """The fleet benchmark's 20 ha field (1,364 targets)."""
    fld = realistic_field(np.random.default_rng(41), 41, 41, cell_width_m=11.0, name="20ha")
    return fld.with_drone(DRONE)


def _rescored(fld: Field, result: PlanResult, k: int) -> None:
    assert len(result.tours) == k and len(result.start_s) == k
    score = score_fleet_plan(fld, result, FleetSpec(k))
    assert score.valid and not score.conflicts, score.problems[:3]
    assert result.info["feasible"] is True


@pytest.mark.parametrize("k", [2, 3])
def test_a_fleet_plan_at_a_tiny_budget_is_valid_and_says_what_it_skipped(
    field_20ha: Field, k: int
) -> None:
    result = planners.make("serpentine", n_drones=k).plan(field_20ha, seed=0, time_limit_s=0.05)
    _rescored(field_20ha, result, k)
    fallback = result.info["fallback"]
    assert "no time for the exact split" in fallback
    assert "reversed giant order skipped" in fallback


def test_a_fleet_plan_with_time_has_no_fallback() -> None:
    fld = Field.rectangle(4, 6).with_drone(DroneSpec(tank_l=0.3))
    result = planners.make("serpentine", n_drones=2).plan(fld, seed=0, time_limit_s=10.0)
    _rescored(fld, result, 2)
    assert result.info["fallback"] == ""


@pytest.mark.parametrize("name", ["fleet-mtsp", "fleet-ortools", "fleet-pyvrp"])
def test_the_native_fleet_planners_at_a_tiny_budget_are_valid(field_20ha: Field, name: str) -> None:
    try:
        planner = planners.make(name, n_drones=2)
        result = planner.plan(field_20ha, seed=0, time_limit_s=0.05)
    except ImportError as exc:  # ortools / pyvrp are optional extras
        pytest.skip(f"{name}: {exc}")
    _rescored(field_20ha, result, 2)
    assert result.info["fallback"]  # at 0.05 s something was cut short, and it is named


def test_no_matrix_in_the_budget_falls_back_to_the_sweep(
    field_20ha: Field, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(native, "dense_estimate_s", lambda field: 1e9)
    result = planners.make("fleet-mtsp", n_drones=3).plan(field_20ha, seed=0, time_limit_s=1.0)
    _rescored(field_20ha, result, 3)
    assert result.info["fallback"].startswith("no solver: the travel-time matrix")


@pytest.mark.parametrize(
    "drone",
    [
        DroneSpec(tank_l=0.12),
        DroneSpec(motion="stop-and-turn", tank_l=0.2, battery_s=60.0, turnaround_s=5.0),
        DroneSpec(motion="stop-and-turn"),
    ],
)
@pytest.mark.parametrize("k", [1, 2, 3])
def test_the_quick_split_flies_every_target_once_within_the_limits(
    drone: DroneSpec, k: int
) -> None:
    fld = Field.from_ascii("S.....\n..#...\n......\n...#..", name="quick").with_drone(drone)
    split = quick_split(fld, sweep_order(fld), k)
    assert len(split.tours) == k and len(split.bounds) == k + 1
    starts = []
    for r in range(k):  # one after another: no conflict, each mission checked by the scorer
        starts.append(sum(split.times_s[:r]) + 10.0 * r)
    score = score_fleet(fld, list(split.tours), fleet=FleetSpec(k), start_s=starts)
    assert score.valid, score.problems
    assert split.makespan_s == pytest.approx(max(split.times_s))


def test_the_quick_mission_halves_a_sortie_over_the_battery() -> None:
    fld = Field.rectangle(3, 8).with_drone(DroneSpec(motion="stop-and-turn", battery_s=40.0))
    order = [int(c) for c in fld.targets]
    t, tour = quick_mission(fld, order)
    score = score_tour(fld, tour)
    assert score.valid, score.problems
    assert score.sorties > 1 and max(score.sortie_times_s) <= 40.0 * (1 + 1e-9)
    assert t == pytest.approx(score.mission_time_s)


def test_the_stagger_past_its_deadline_flies_one_after_another_and_says_so() -> None:
    fld = Field.rectangle(4, 8)
    tours = minmax_split(fld, [int(c) for c in fld.targets], 3).tours
    out = stagger_plan(fld, tours, FleetSpec(3), deadline=time.perf_counter() - 1)
    assert "take off after the earlier ones land" in out.fallback
    again = score_fleet(fld, list(tours), fleet=FleetSpec(3), start_s=out.start_s)
    assert again.valid and not again.conflicts
    assert out.score.valid and out.score.makespan_s == pytest.approx(again.makespan_s)


def test_the_stagger_with_time_records_no_fallback() -> None:
    fld = Field.rectangle(4, 8)
    tours = minmax_split(fld, [int(c) for c in fld.targets], 3).tours
    out = stagger_plan(fld, tours, FleetSpec(3), deadline=time.perf_counter() + 30)
    assert out.fallback == "" and out.score.valid and not out.score.conflicts
    assert out.score == score_fleet(fld, list(tours), fleet=FleetSpec(3), start_s=out.start_s)


class _Recording:
    """A real planner (serpentine) that notes the budget each call was given."""

    def __init__(self) -> None:
        self.inner = planners.make("serpentine")
        self.name = "serpentine"
        self.limits: list[float] = []

    def plan(self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None):  # type: ignore[no-untyped-def]
        assert time_limit_s is not None
        self.limits.append(time_limit_s)
        return self.inner.plan(field, seed=seed, time_limit_s=time_limit_s)


@pytest.mark.parametrize("side", [20, 29])
def test_the_giant_gets_more_of_the_budget_where_the_moves_are_skipped(side: int) -> None:
    from planners.fleet import FleetPlanner
    from planners.fleet.planner import (
        GIANT_SHARE,
        GIANT_SHARE_WITHOUT_MOVES,
        MOVES_MAX_TARGETS,
        stagger_reserve_s,
    )
    from planners.fleet.quick_split import split_estimate_s

    fld = Field.rectangle(side, side).with_drone(DroneSpec(motion="stop-and-turn"))
    recording = _Recording()
    result = FleetPlanner(recording, 2, FleetSpec(2)).plan(fld, seed=0, time_limit_s=20.0)  # type: ignore[arg-type]
    _rescored(fld, result, 2)
    share = GIANT_SHARE if fld.n_targets <= MOVES_MAX_TARGETS else GIANT_SHARE_WITHOUT_MOVES
    assert (share == GIANT_SHARE) == (side == 20)  # 400 targets: moves; 841: none
    post = split_estimate_s(fld) + stagger_reserve_s(fld, 2)
    assert recording.limits == [pytest.approx(min(share * 20.0, max(3.0, 20.0 - post)), rel=0.05)]
