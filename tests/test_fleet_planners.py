"""The fleet's planners (issue 22): the min-max split, moves, the stagger, every planner with
``n_drones``, the references, the per-drone mission files and the multi-agent env."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.fleet import FleetSpec, score_fleet
from planners.base import PlanResult
from planners.fleet import (
    check_drones,
    fleet_plan_from_order,
    improve_pieces,
    minmax_split,
    piece_mission,
    score_fleet_plan,
    stagger,
)

DRONES = {
    "paper": DroneSpec(),
    "paper-tank": DroneSpec(tank_l=0.12),
    "stop-and-turn": DroneSpec(motion="stop-and-turn"),
    "stop-and-turn-tank": DroneSpec(motion="stop-and-turn", tank_l=0.12),
}


def _best_mission_s(fld: Field, body: list[int]) -> float:
    """Brute force: the least mission time of one drone over ``body`` (every cut into sorties)."""
    cover = fld.targets[np.isin(fld.targets, body)]
    if not fld.drone.limited:
        return score_tour(fld, (fld.start, *body), cover=cover).mission_time_s
    best = np.inf
    for mask in range(2 ** (len(body) - 1)):
        tour = [fld.start]
        for i, c in enumerate(body):
            tour.append(c)
            if i < len(body) - 1 and mask >> i & 1:
                tour.append(fld.start)
        score = score_tour(fld, (*tour, fld.start), cover=cover)
        if score.valid:
            best = min(best, score.mission_time_s)
    return best


@pytest.mark.parametrize("kind", list(DRONES))
@pytest.mark.parametrize("k", [2, 3])
def test_minmax_split_matches_brute_force(kind: str, k: int) -> None:
    fld = Field.rectangle(2, 4).with_drone(DRONES[kind])
    rng = np.random.default_rng(k)
    others = [int(t) for t in fld.targets if t != fld.start]
    order = [fld.start, *(int(c) for c in rng.permutation(others))]
    split = minmax_split(fld, order, k)
    m = len(order) - 1
    brute = min(
        max(_best_mission_s(fld, order[a:b]) for a, b in itertools.pairwise((1, *cuts, m + 1)))
        for cuts in itertools.combinations(range(2, m + 1), k - 1)
    )
    assert split.makespan_s == pytest.approx(brute, rel=1e-9)
    score = score_fleet(fld, split.tours, fleet=FleetSpec(k, separation_m=0.0, station_slots=k))
    assert score.valid, score.problems
    assert score.makespan_s == pytest.approx(split.makespan_s, rel=1e-9)


@pytest.mark.parametrize("kind", ["paper", "stop-and-turn-tank"])
@pytest.mark.parametrize("offsets", [(0.0, 2.5, 6.0), (0.0, 0.5, 30.0), (0.0, 30.0, 30.0)])
def test_minmax_split_with_offsets_matches_brute_force(
    kind: str, offsets: tuple[float, ...]
) -> None:
    fld = Field.rectangle(2, 4).with_drone(DRONES[kind])
    order = [int(c) for c in fld.targets]
    split = minmax_split(fld, order, 3, offsets_s=offsets)
    m = len(order) - 1
    brute = min(
        max(
            _best_mission_s(fld, order[a:b]) + off
            for (a, b), off in zip(itertools.pairwise((1, *cuts, m + 1)), offsets, strict=True)
        )
        for cuts in itertools.combinations(range(2, m + 1), 2)
    )
    assert split.makespan_s == pytest.approx(brute, rel=1e-9)
    assert split.makespan_s == pytest.approx(
        max(t + o for t, o in zip(split.times_s, offsets, strict=True))
    )


@pytest.mark.parametrize(
    ("n_drones", "match"),
    [(0, "n_drones"), (1.5, "n_drones"), (True, "n_drones"), (9, "more drones")],
)
def test_bad_drone_counts_are_refused(n_drones: object, match: str) -> None:
    fld = Field.rectangle(3, 3)
    with pytest.raises(ValueError, match=match):
        check_drones(fld, n_drones)
    with pytest.raises(ValueError, match=match):
        planners.plan_fleet(fld, "greedy", n_drones, seed=0, time_limit_s=1)  # type: ignore[arg-type]


def test_other_bad_fleet_input_is_refused() -> None:
    fld = Field.rectangle(3, 3)
    with pytest.raises(ValueError, match="separation_m"):
        planners.make("greedy", fleet=FleetSpec(2, separation_m=-1.0))
    with pytest.raises(ValueError, match="fleet is for 3 drones"):
        planners.make("greedy", n_drones=2, fleet=FleetSpec(3))
    with pytest.raises(TypeError, match="FleetSpec"):
        planners.make("greedy", n_drones=2, fleet="two")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="must not decrease"):
        minmax_split(fld, [int(c) for c in fld.targets], 2, offsets_s=[5.0, 1.0])
    with pytest.raises(ValueError, match="giant order"):
        minmax_split(fld, [fld.start, 1, 2], 2)
    with pytest.raises(ValueError, match="start_s has 1 entries for 2 tours"):
        PlanResult((0, 1), 0.0, 0.0, "x", {}, tours=((0, 1), (0, 2)), start_s=(0.0,))


def test_moves_never_raise_the_makespan_and_help_a_bad_split() -> None:
    fld = Field.rectangle(4, 6)
    body = [int(c) for c in fld.targets if c != fld.start]
    pieces = [body[:4], body[4:]]  # a lopsided split
    before = max(piece_mission(fld, [fld.start, *p])[0] for p in pieces)
    new, times, stats = improve_pieces(
        fld, pieces, np.zeros(2), deadline=time.perf_counter() + 5, rng=np.random.default_rng(0)
    )
    assert sorted(c for p in new for c in p) == sorted(body)
    assert stats.kept > 0 and max(times) < before
    assert stats.after_s == pytest.approx(max(times)) and stats.before_s == pytest.approx(before)


def test_the_stagger_removes_the_take_off_conflict() -> None:
    fld = Field.rectangle(4, 8)
    order = [int(c) for c in fld.targets]
    tours = minmax_split(fld, order, 3).tours
    fleet = FleetSpec(3)
    at_once = score_fleet(fld, tours, fleet=fleet)
    assert at_once.conflicts and not at_once.valid  # reported, not raised
    starts, score = stagger(fld, tours, fleet, deadline=time.perf_counter() + 30)
    assert starts[0] == 0.0 and all(b > a for a, b in itertools.pairwise(starts))
    assert score.valid and not score.conflicts, score.problems


def test_the_stagger_falls_back_to_flying_one_after_another() -> None:
    fld = Field.rectangle(3, 4)
    tours = minmax_split(fld, [int(c) for c in fld.targets], 2).tours
    starts, score = stagger(fld, tours, FleetSpec(2), deadline=time.perf_counter() - 1)
    first = score_fleet(fld, tours[:1], fleet=FleetSpec(1)).makespan_s
    assert starts[1] > first  # after drone 1 has landed for good
    assert score.valid and not score.conflicts


FIELD_FOR = {
    "paper": Field.rectangle(5, 5),
    "stop-and-turn-tank": Field.rectangle(4, 5).with_drone(
        DroneSpec(motion="stop-and-turn", tank_l=0.3)
    ),
}


@pytest.mark.parametrize("name", planners.available())
def test_every_planner_plans_two_conflict_free_drones(name: str) -> None:
    for fld in FIELD_FOR.values():
        try:
            result = planners.make(name, n_drones=2).plan(fld, seed=0, time_limit_s=3.0)
        except ImportError as exc:  # an optional extra (torch, amplify, ...) not installed
            pytest.skip(f"{name}: {exc}")
        assert len(result.tours) == 2 and len(result.start_s) == 2
        assert result.tour == result.tours[0]
        score = score_fleet_plan(fld, result, FleetSpec(2))
        assert score.valid and not score.conflicts, (name, score.problems)
        assert result.info["feasible"] is True
        assert result.info["makespan_s"] == pytest.approx(score.makespan_s)


def test_one_drone_is_the_planner_itself() -> None:
    fld = Field.rectangle(4, 4)
    one = planners.make("serpentine", n_drones=1).plan(fld, seed=0)
    assert one.tours == (one.tour,) and one.start_s == (0.0,)
    assert one.tour == planners.make("serpentine").plan(fld, seed=0).tour


def test_more_drones_cut_the_makespan() -> None:
    fld = Field.rectangle(12, 16)
    spans = []
    for k in (1, 2, 3):
        r = planners.plan_fleet(fld, "serpentine", k, seed=0, time_limit_s=5.0)
        spans.append(score_fleet_plan(fld, r, FleetSpec(k)).makespan_s)
    assert spans[0] > spans[1] > spans[2]
    assert spans[0] / spans[1] > 1.6


def test_fleet_plan_from_order_reports_its_steps() -> None:
    fld = Field.rectangle(4, 6).with_drone(DroneSpec(tank_l=0.3))
    plan = fleet_plan_from_order(
        fld, [int(c) for c in fld.targets], FleetSpec(2), deadline=time.perf_counter() + 10
    )
    assert plan.score.valid and not plan.score.conflicts
    assert {"split_makespan_s", "moves", "makespan_s", "conflicts"} <= set(plan.info)


def test_one_mission_file_per_drone(tmp_path: Path) -> None:
    pytest.importorskip("shapely")
    pytest.importorskip("pyproj")
    from shapely.geometry import box

    from agri_gym.geo import field_from_polygon, validate_plan
    from agri_gym.geo.fleet_missions import fleet_mission_paths, write_fleet_missions

    fld = field_from_polygon(box(9.0, 51.5, 9.0006, 51.5003), 10.0)
    result = planners.plan_fleet(fld, "serpentine", 3, seed=0, time_limit_s=5.0)
    written = write_fleet_missions(fld, result.tours, tmp_path / "m.plan", start_s=result.start_s)
    paths = [p for p, _ in written]
    assert paths == fleet_mission_paths(tmp_path / "m.plan", 3)
    assert [p.name for p in paths] == ["m-1.plan", "m-2.plan", "m-3.plan"]
    assert [t for _, t in written] == list(result.start_s)
    for p in paths:
        assert validate_plan(json.loads(p.read_text())) == []
    with pytest.raises(ValueError, match="start_s has 1 entries"):
        write_fleet_missions(fld, result.tours, tmp_path / "m.plan", start_s=[0.0])
    with pytest.raises(ValueError, match="empty"):
        write_fleet_missions(fld, [result.tours[0], ()], tmp_path / "m.plan")


@pytest.mark.parametrize("name", ["fleet-mtsp", "fleet-ortools", "fleet-pyvrp"])
@pytest.mark.parametrize("field_kind", list(FIELD_FOR))
def test_the_native_fleet_planners_plan_conflict_free_fleets(name: str, field_kind: str) -> None:
    extra = {"fleet-ortools": "ortools", "fleet-pyvrp": "pyvrp"}.get(name)
    if extra:
        pytest.importorskip(extra)
    fld = FIELD_FOR[field_kind]
    result = planners.plan_fleet(fld, name, 3, seed=0, time_limit_s=3.0)
    assert len(result.tours) == 3 and result.planner == name
    score = score_fleet_plan(fld, result, FleetSpec(3))
    assert score.valid and not score.conflicts, score.problems
    assert result.info["makespan_s"] == pytest.approx(score.makespan_s)
    with pytest.raises(ValueError, match="n_drones"):
        planners.make(name, n_drones=0)


def test_the_fleet_env_passes_the_parallel_api_test() -> None:
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import parallel_api_test

    from agri_gym.env import AgriSprayFleetEnv

    parallel_api_test(AgriSprayFleetEnv(Field.rectangle(4, 4), n_drones=2), num_cycles=200)
    limited = Field.rectangle(3, 4).with_drone(DroneSpec(tank_l=0.15))
    parallel_api_test(AgriSprayFleetEnv(limited, n_drones=3), num_cycles=200)


@pytest.mark.parametrize("field_kind", list(FIELD_FOR))
def test_the_fleet_env_replays_a_plan_to_score_fleets_makespan(field_kind: str) -> None:
    pytest.importorskip("pettingzoo")
    from agri_gym.env.fleet_env import AgriSprayFleetEnv, replay_fleet

    fld = FIELD_FOR[field_kind]
    plan = planners.plan_fleet(fld, "serpentine", 2, seed=0, time_limit_s=3.0)
    env = AgriSprayFleetEnv(fld, n_drones=2, start_s=plan.start_s, launches_s=plan.launches_s)
    makespan = replay_fleet(env, plan.tours)
    score = score_fleet_plan(fld, plan, FleetSpec(2))
    assert makespan == pytest.approx(score.makespan_s, rel=1e-12)
    assert env.score is not None and env.score.valid
    assert [tuple(t) for t in env.fleet_tours()] == [tuple(t) for t in plan.tours]


def test_the_fleet_env_refuses_bad_input() -> None:
    pytest.importorskip("pettingzoo")
    from agri_gym.env.fleet_env import AgriSprayFleetEnv

    fld = Field.rectangle(3, 3)
    with pytest.raises(ValueError, match="n_drones"):
        AgriSprayFleetEnv(fld, n_drones=0)
    with pytest.raises(ValueError, match="more drones"):
        AgriSprayFleetEnv(fld, n_drones=9)
    with pytest.raises(ValueError, match="start_s has 1 entries"):
        AgriSprayFleetEnv(fld, n_drones=2, start_s=[0.0])
    with pytest.raises(ValueError, match="fleet is for 3"):
        AgriSprayFleetEnv(fld, n_drones=2, fleet=FleetSpec(3))
