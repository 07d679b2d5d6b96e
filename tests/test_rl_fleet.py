"""One policy flying every drone: the env's ``cover``, the fleet env's physics views, rl-fleet."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.env import AgriSprayEnv
from agri_gym.field import CellKind
from agri_gym.fleet import FleetSpec, score_fleet
from agri_gym.generators import realistic_field
from planners.rl.policy import PHYSICS_WEIGHTS

needs_pettingzoo = pytest.mark.skipif(
    importlib.util.find_spec("pettingzoo") is None, reason="pettingzoo (the rl extra) is absent"
)


def _mission_field(n: int = 8, seed: int = 0) -> Field:
    base = realistic_field(np.random.default_rng(seed), n, n)
    tank = float(base.target_dose_l.sum()) / 3.0
    return base.with_drone(DroneSpec(6.0, motion="stop-and-turn", tank_l=tank, turnaround_s=30.0))


def _only(field: Field, cells: set[int]) -> Field:
    """``field`` with only ``cells`` (and the start) to spray, its drone's limits kept."""
    kinds = tuple(
        CellKind.FREE if k is CellKind.TARGET and i not in cells and i != field.start else k
        for i, k in enumerate(field.kinds)
    )
    return dataclasses.replace(field, kinds=kinds)


@pytest.mark.parametrize("observation", ["canvas", "physics", "window"])
def test_cover_takes_the_cells_out_of_the_mask_and_the_observation(observation: str) -> None:
    field = Field.rectangle(4, 5).with_drone(DroneSpec(motion="stop-and-turn", tank_l=0.3))
    env = AgriSprayEnv(field, observation=observation)
    env.reset()
    obs = env.cover([3, 7])
    mask = env.action_masks()
    assert not mask[env.cell_to_action(3)] and not mask[env.cell_to_action(7)]
    assert mask[env.cell_to_action(4)]
    if observation == "window":
        # the summary's uncovered share of the first block fell by the two cells
        fresh = AgriSprayEnv(field, observation="window").reset()[0]
        assert obs["summary"][0].sum() < fresh["summary"][0].sum()
    else:
        assert obs[0].ravel()[[3, 7]].tolist() == [0.0, 0.0]
        assert obs[1].ravel()[[3, 7]].tolist() == [1.0, 1.0]
    assert env.tour == (field.start,) and env.state.flight_time_s == 0.0
    _, reward, _, _, info = env.step(env.cell_to_action(3))
    assert info["invalid_action"] and reward < 0
    for bad in (3, 0, -1, 20, 2.5):
        with pytest.raises(ValueError, match="not a target still to spray"):
            env.cover([bad])
    # nothing is covered by a call that refuses one of its cells
    for bad in ([4, 999], [4, 4]):
        with pytest.raises(ValueError, match=r"not a target still to spray|given twice"):
            env.cover(bad)
        assert env.action_masks()[env.cell_to_action(4)] and env.state.n_uncovered == 17


def test_cover_of_every_target_left_leaves_nothing_to_offer() -> None:
    field = Field.rectangle(3, 4).with_drone(DroneSpec(tank_l=0.15))
    env = AgriSprayEnv(field, observation="physics")
    env.reset()
    env.step(env.cell_to_action(1))
    before = env.state.flight_time_s
    env.cover([c for c in field.targets.tolist() if c not in (field.start, 1)])
    assert not env.action_masks().any()  # not even the return: the drone is done
    # the last targets covered by another drone: this one flew home and landed
    assert env.tour == (field.start, 1, field.start)
    assert env.state.flight_time_s == pytest.approx(
        score_tour(_only(field, {1}), env.tour).flight_time_s
    )
    assert env.state.flight_time_s > before


@needs_pettingzoo
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), share=st.floats(0.2, 0.8))
def test_a_drone_covered_by_others_flies_its_own_targets_as_the_scorer_times_them(
    seed: int, share: float
) -> None:
    # two drones' tours replayed in the physics views: each view's flight time is score_tour's
    # for that drone alone on the field of its own targets, whatever the other one sprayed
    from agri_gym.env.fleet_env import AgriSprayFleetEnv, replay_fleet

    field = _mission_field(5, seed % 7)
    rng = np.random.default_rng(seed)
    others = [int(c) for c in rng.permutation(field.targets) if c != field.start]
    cut = max(1, min(len(others) - 1, int(share * len(others))))
    fleet = FleetSpec(2, separation_m=0.0)
    tours = []
    for piece in (others[:cut], others[cut:]):
        tour = planners.split(_only(field, set(piece)), [field.start, *piece])
        tours.append(tuple(tour))
    env = AgriSprayFleetEnv(field, n_drones=2, fleet=fleet, observation="physics")
    makespan = replay_fleet(env, tours)
    assert makespan == pytest.approx(score_fleet(field, tours, fleet=fleet).makespan_s)
    for d, tour in enumerate(tours):
        alone = score_tour(_only(field, set(tour)), tour)
        assert env.views[d].state.flight_time_s == pytest.approx(alone.flight_time_s, rel=1e-9)


@needs_pettingzoo
def test_the_physics_fleet_env_passes_the_parallel_api_test() -> None:
    from pettingzoo.test import parallel_api_test

    from agri_gym.env.fleet_env import AgriSprayFleetEnv

    parallel_api_test(
        AgriSprayFleetEnv(_mission_field(5), n_drones=2, observation="physics"), num_cycles=100
    )


@needs_pettingzoo
def test_the_physics_view_maps_canvas_cells_to_actions() -> None:
    from agri_gym.env.fleet_env import AgriSprayFleetEnv

    field = _mission_field(6, seed=1)
    env = AgriSprayFleetEnv(field, n_drones=2, observation="physics")
    obs, _ = env.reset()
    assert obs["drone_0"]["observation"].shape == env.views[0].observation_space.shape
    target = int(field.targets[1]) if field.targets[0] == field.start else int(field.targets[0])
    assert env.action_of_cell(env.views[0].cell_to_action(field.start)) == env.home
    assert env.action_of_cell(env.views[0].cell_to_action(target)) == int(
        field.target_position[target]
    )
    assert env.time_s("drone_1") == pytest.approx(env.start_s[1])
    not_target = int(np.flatnonzero(np.asarray(field.kind_grid).ravel() != CellKind.TARGET)[0])
    for bad in (not_target, -1, 10**6):
        with pytest.raises(ValueError, match="not a target"):
            env.action_of_cell(bad)
    with pytest.raises(ValueError, match="physics"):
        AgriSprayFleetEnv(field, n_drones=2).action_of_cell(0)
    with pytest.raises(ValueError, match="observation must be one of"):
        AgriSprayFleetEnv(field, n_drones=2, observation="pixels")


@needs_pettingzoo
def test_the_clock_waits_for_the_station_slot() -> None:
    # a 1 x 5 strip, one target a sortie here, 30 s turnarounds, one slot: drone 0 lands at 2 s
    # (5 m out and back at 5 m/s) and refills until 32 s; drone 1, off at 2 s, lands at 6 s
    # and waits 26 s for the slot: ready at 62 s
    from agri_gym.env.fleet_env import AgriSprayFleetEnv

    base = Field.rectangle(1, 5)
    field = base.with_drone(DroneSpec(tank_l=2.5 * float(base.target_dose_l[1]), turnaround_s=30.0))
    fleet = FleetSpec(2, separation_m=0.0)  # the drones share the strip: no separation check
    env = AgriSprayFleetEnv(field, 2, fleet, start_s=[0.0, 2.0], observation="physics")
    env.reset()
    env.step({"drone_0": 1, "drone_1": 2})
    env.step({"drone_0": env.home, "drone_1": env.home})
    assert env.time_s("drone_0") == pytest.approx(32.0)
    assert env.time_s("drone_1") == pytest.approx(62.0)
    _, _, done, _, _ = env.step({"drone_0": 3, "drone_1": 4})
    assert all(done.values()) and env.score is not None and env.score.valid
    assert sum(env.score.waits_s) == pytest.approx(26.0)  # the scorer's wait is the same


needs_rl = pytest.mark.skipif(
    any(importlib.util.find_spec(m) is None for m in ("sb3_contrib", "pettingzoo"))
    or not PHYSICS_WEIGHTS.is_file(),
    reason="the rl extra or the shipped physics policy is absent",
)


@needs_rl
def test_a_fleet_rollout_sprays_every_target_once_and_scores_as_the_scorer() -> None:
    from agri_gym.env.fleet_env import AgriSprayFleetEnv
    from planners.rl import fleet as rl_fleet

    field = _mission_field(8, seed=3)
    fleet = FleetSpec(3)
    planner = planners.make("rl-fleet", n_drones=3)
    tours, info = rl_fleet.fleet_rollout(planner.rl.model, field, fleet)
    sprayed = [c for t in tours for c in t if c != field.start]
    assert sorted(sprayed) == sorted(c for c in field.targets.tolist() if c != field.start)
    assert all(len(t) > 1 for t in tours)  # every drone flew
    env = AgriSprayFleetEnv(field, n_drones=3, fleet=fleet)
    score = score_fleet(field, tours, fleet=fleet, start_s=env.start_s)
    assert info["makespan_s"] == pytest.approx(score.makespan_s)
    assert info["conflicts"] == len(score.conflicts) and info["appended_after_deadline"] == 0


@needs_rl
def test_a_fleet_rollout_past_its_deadline_flies_the_least_marginal_time() -> None:
    from planners.rl import fleet as rl_fleet

    field = _mission_field(6, seed=5)
    planner = planners.make("rl-fleet", n_drones=2)
    tours, info = rl_fleet.fleet_rollout(planner.rl.model, field, FleetSpec(2), deadline=0.0)
    assert info["appended_after_deadline"] == info["steps"] > 0
    sprayed = sorted(c for t in tours for c in t if c != field.start)
    assert sprayed == sorted(c for c in field.targets.tolist() if c != field.start)
    # the first step: drone 0 from the station to the target it reaches soonest
    first = tours[0][1]
    legs = [field.leg_distance_m(field.start, int(c)) for c in field.targets if c != field.start]
    assert field.leg_distance_m(field.start, first) == pytest.approx(min(legs))


@needs_rl
@pytest.mark.parametrize("polish", ["local-search", None])
def test_rl_fleet_plans_a_conflict_free_fleet_that_replays_in_the_fleet_env(
    polish: str | None,
) -> None:
    from agri_gym.env.fleet_env import AgriSprayFleetEnv, replay_fleet
    from planners.fleet import score_fleet_plan

    field = _mission_field(8, seed=2)
    result = planners.make("rl-fleet", n_drones=2, polish=polish).plan(
        field, seed=0, time_limit_s=4.0
    )
    score = score_fleet_plan(field, result, FleetSpec(2))
    assert score.valid and not score.conflicts, score.problems
    assert result.info["makespan_s"] == pytest.approx(score.makespan_s)
    assert result.info["policy"]["shared_by"] == 2 and result.info["rollouts"] >= 1
    ways = ("pieces", "giant", "giant descended") if polish else ("pieces",)
    assert result.info["flown_as"] in ways
    for observation in ("grid", "physics"):
        env = AgriSprayFleetEnv(
            field,
            n_drones=2,
            start_s=result.start_s,
            launches_s=result.launches_s,
            observation=observation,
        )
        assert replay_fleet(env, result.tours) == pytest.approx(score.makespan_s, rel=1e-12)


@needs_rl
def test_rl_fleet_flies_rl_route_first_where_a_rollout_does_not_fit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from planners.fleet import score_fleet_plan
    from planners.rl import fleet as rl_fleet

    monkeypatch.setattr(rl_fleet, "fleet_rollout_estimate_s", lambda field, k: 1e9)
    field = _mission_field(6, seed=4)
    result = planners.make("rl-fleet", n_drones=2).plan(field, seed=0, time_limit_s=3.0)
    score = score_fleet_plan(field, result, FleetSpec(2))
    assert score.valid and not score.conflicts
    assert result.planner == "rl-fleet"
    assert result.info["fallback"].startswith("the fleet rollout (~1000000000.0 s")
    assert "rl's giant tour split for the fleet" in result.info["fallback"]


@needs_rl
def test_rl_fleet_refuses_a_policy_that_is_not_a_physics_policy() -> None:
    from planners.rl import DEFAULT_WEIGHTS

    with pytest.raises(ValueError, match="needs a physics policy"):
        planners.make("rl-fleet", n_drones=2, weights=DEFAULT_WEIGHTS)
    with pytest.raises(ValueError, match="polish"):
        planners.make("rl-fleet", n_drones=2, polish="2opt")


@needs_rl
def test_the_default_rl_fleet_is_the_shared_policy_up_to_its_size() -> None:
    from planners.fleet import FleetPlanner, score_fleet_plan
    from planners.rl.fleet import DEFAULT_ROUTE_FIRST_ABOVE, SharedPolicyFleetPlanner

    planner = planners.make("rl", n_drones=2)
    assert isinstance(planner, SharedPolicyFleetPlanner)
    assert planner.route_first_above == DEFAULT_ROUTE_FIRST_ABOVE and planner.route_first_canvas
    field = _mission_field(6, seed=1)
    result = planner.plan(field, seed=0, time_limit_s=3.0)
    assert result.info["flown_as"] in ("pieces", "giant", "giant descended")
    assert result.info["policy"]["shared_by"] == 2
    # the canvas policy's fields (the paper's motion, no limits) fly rl's route-first plan
    paper = Field.rectangle(5, 5)
    result = planner.plan(paper, seed=0, time_limit_s=3.0)
    assert result.info["fallback"].startswith("the paper's motion without a tank or battery")
    assert result.info["policy"]["shared_by"] == 0
    assert score_fleet_plan(paper, result, FleetSpec(2)).valid
    # a planner's own settings keep the route-first plan of that configuration
    assert isinstance(planners.make("rl", n_drones=2, polish=None), FleetPlanner)
    assert isinstance(planners.make("rl-policy", n_drones=2), FleetPlanner)
    assert isinstance(planners.make("rl", n_drones=2, objective="energy"), FleetPlanner)


@needs_rl
def test_rl_fleet_above_route_first_above_flies_the_route_first_plan() -> None:
    from planners.fleet import score_fleet_plan

    field = _mission_field(6, seed=4)
    planner = planners.make("rl-fleet", n_drones=2, route_first_above=field.n_targets - 1)
    result = planner.plan(field, seed=0, time_limit_s=3.0)
    assert result.info["fallback"].startswith(f"{field.n_targets} targets, over")
    assert score_fleet_plan(field, result, FleetSpec(2)).valid
    same = planners.make("rl-fleet", n_drones=2, route_first_above=field.n_targets)
    assert "flown_as" in same.plan(field, seed=0, time_limit_s=3.0).info
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="route_first_above"):
            planners.make("rl-fleet", n_drones=2, route_first_above=bad)
