"""The fleet QUBO (planners.qubo.fleet_model) and make("qubo", n_drones=K) on it (issue 22.2)."""

from __future__ import annotations

import itertools
import math
import os

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, FleetSpec
from agri_gym.costs import travel_time_matrix
from agri_gym.generators import random_irregular_field
from planners.engine import engine_client
from planners.fleet import score_fleet_plan
from planners.fleet.qubo_fleet import DECOMPOSITION_PATH, NATIVE_PATH, QuboFleetPlanner
from planners.qubo.fleet_model import (
    FLEET_MAX_TARGETS,
    FleetModel,
    build_fleet_model,
    solve_fleet_model,
)

amplify = pytest.importorskip("amplify")


def _station_first(field: Field) -> np.ndarray:
    """The field's travel-time matrix with the station at index 0 (as FleetSetup orders it)."""
    start = int(field.target_position[field.start])
    order = [start, *(p for p in range(field.n_targets) if p != start)]
    return travel_time_matrix(field)[np.ix_(order, order)]


def _brute_force(fm: FleetModel) -> float:
    """The model's least objective over every assignment of targets to K ordered routes.

    Each target gets a drone (K^m assignments), each drone's targets every order (at most P of
    them: the model's slots); a route's best order is found once per subset.
    """
    m, k_count = fm.targets, fm.drones
    best_route: dict[tuple[int, ...], float] = {(): 0.0}
    for size in range(1, fm.slots + 1):
        for subset in itertools.combinations(range(1, m + 1), size):
            best_route[subset] = min(
                fm.route_times_s([list(p)])[0] for p in itertools.permutations(subset)
            )
    share = m / k_count
    best = math.inf
    for labels in itertools.product(range(k_count), repeat=m):
        groups = [tuple(t + 1 for t in range(m) if labels[t] == k) for k in range(k_count)]
        if any(len(g) > fm.slots for g in groups):
            continue
        value = sum(best_route[g] for g in groups)
        value += fm.balance_s * sum((len(g) - share) ** 2 for g in groups)
        best = min(best, value)
    return best


def _irregular(seed: int, rows: int, cols: int, limit: int) -> Field:
    rng = np.random.default_rng(seed)
    while True:
        field = random_irregular_field(rng, rows, cols)
        if 6 <= field.n_targets <= limit:
            return field


TINY = [
    (Field.rectangle(2, 3), 2, True),
    (Field.rectangle(2, 3), 3, False),
    (Field.rectangle(2, 4), 2, False),
    (Field.rectangle(2, 4), 3, True),
    (_irregular(3, 3, 3, 9), 2, False),
    (_irregular(5, 3, 3, 9), 3, True),
]


@pytest.mark.parametrize(("field", "k_count", "closed"), TINY)
def test_the_engine_finds_the_fleet_models_optimum(
    field: Field, k_count: int, closed: bool
) -> None:
    fm = build_fleet_model(_station_first(field), k_count, closed=closed)
    assert fm.num_variables == (k_count * fm.slots) ** 2
    optimum = _brute_force(fm)
    ranked, info = solve_fleet_model(fm, engine_client(time_limit_s=0.3, seed=1))
    assert info["feasible_solutions"] >= 1 and len(ranked) == info["distinct_samples"]
    routes = ranked[0]
    assert info["least_objective_s"] == pytest.approx(optimum, rel=1e-9)
    assert sorted(t for r in routes for t in r) == list(range(1, fm.targets + 1))
    # the routes kept are the samples' least longest route, never below the model's own bound
    assert info["longest_route_s"] == pytest.approx(max(fm.route_times_s(routes)))


def test_the_models_objective_is_route_times_plus_balance() -> None:
    fm = build_fleet_model(_station_first(Field.rectangle(2, 4)), 3, closed=True)
    result = amplify.solve(fm.model, engine_client(time_limit_s=0.2, seed=0))
    assert len(result.solutions) >= 1
    for sol in result.solutions:
        routes = fm.decode(sol.values)
        assert routes is not None
        assert float(sol.objective) == pytest.approx(fm.objective_s(routes), rel=1e-9)
    # open routes drop the way home from the same routes
    open_fm = build_fleet_model(fm.times_s, 3, closed=False)
    routes = [[1, 2], [3, 4, 5], [6, 7]]
    homes = sum(float(fm.times_s[r[-1], 0]) for r in routes)
    assert fm.objective_s(routes) - open_fm.objective_s(routes) == pytest.approx(homes)


def test_the_callers_price_ranks_the_samples() -> None:
    fm = build_fleet_model(_station_first(Field.rectangle(3, 4)), 2, closed=False)

    def price(routes: list[list[int]]) -> float:  # the longest route loses: a reversed pricing
        return -max(fm.route_times_s(routes))

    ranked, info = solve_fleet_model(fm, engine_client(time_limit_s=0.2, seed=0), price=price)
    assert info["priced_samples"] == len(ranked) == info["distinct_samples"] >= 1
    prices = [price(r) for r in ranked]
    assert prices == sorted(prices)
    assert info["priced_makespan_s"] == prices[0]


def _tank(field: Field, share: float) -> Field:
    tank = float(field.target_dose_l.sum()) / share
    return field.with_drone(DroneSpec(motion=field.drone.motion, tank_l=tank, turnaround_s=30.0))


#: Small fields under both motion models, two with a tank that needs sorties.
SMALL = [
    Field.rectangle(3, 4),
    Field.rectangle(3, 4).with_drone(DroneSpec(motion="stop-and-turn")),
    _tank(Field.rectangle(4, 4), 3.5),
    _tank(Field.rectangle(3, 4).with_drone(DroneSpec(motion="stop-and-turn")), 3.5),
    _irregular(7, 4, 4, FLEET_MAX_TARGETS),
]


def _label(field: Field) -> str:
    return f"{field.name}-{field.drone.motion}-{field.drone.tank_l}"


@pytest.mark.parametrize("k_count", [2, 3])
@pytest.mark.parametrize("field", SMALL, ids=_label)
def test_make_qubo_plans_small_fleets_natively(field: Field, k_count: int) -> None:
    planner = planners.make("qubo", n_drones=k_count, backend="local")
    assert isinstance(planner, QuboFleetPlanner)
    result = planner.plan(field, seed=0, time_limit_s=1.0)
    assert result.info["fleet_path"] == NATIVE_PATH
    assert result.info["fleet_qubo"]["num_variables"] >= (field.n_targets - 1) ** 2
    assert result.info["fleet_qubo"]["closed"] == field.drone.limited
    assert len(result.tours) == k_count
    score = score_fleet_plan(field, result, FleetSpec(k_count))
    assert score.valid, score
    assert score.conflicts == ()
    assert result.info["feasible"] and result.info["conflicts"] == 0
    assert result.info["makespan_s"] == pytest.approx(score.makespan_s)
    if field.drone.tank_l is not None:  # the split cut the routes into sorties
        landings = sum(t.count(field.start) - 1 for t in result.tours)
        assert landings > k_count


def test_above_the_threshold_the_decomposition_runs() -> None:
    field = Field.rectangle(5, 5)
    assert field.n_targets > FLEET_MAX_TARGETS
    result = planners.make("qubo", n_drones=2, backend="local").plan(
        field, seed=0, time_limit_s=1.0
    )
    assert result.info["fleet_path"] == DECOMPOSITION_PATH
    assert "fleet_qubo" not in result.info
    score = score_fleet_plan(field, result, FleetSpec(2))
    assert score.valid and score.conflicts == ()


def test_the_threshold_is_a_setting() -> None:
    field = Field.rectangle(3, 4)
    planner = planners.make("qubo", n_drones=2, backend="local")
    assert isinstance(planner, QuboFleetPlanner)
    planner.max_targets = field.n_targets - 1
    result = planner.plan(field, seed=0, time_limit_s=1.0)
    assert result.info["fleet_path"] == DECOMPOSITION_PATH


def test_bad_input() -> None:
    field = Field.rectangle(2, 3)
    with pytest.raises(ValueError, match="more drones"):
        planners.make("qubo", n_drones=6, backend="local").plan(field, time_limit_s=0.5)
    with pytest.raises(ValueError, match="n_drones"):
        planners.make("qubo", n_drones=0, backend="local")
    times = _station_first(field)
    with pytest.raises(ValueError, match="drones"):
        build_fleet_model(times, 6)
    with pytest.raises(ValueError, match="cannot hold"):
        build_fleet_model(times, 2, slots=2)
    with pytest.raises(ValueError, match="balance_s"):
        build_fleet_model(times, 2, balance_s=-1.0)
    with pytest.raises(ValueError, match="square"):
        build_fleet_model(times[:, :3], 2)
    with pytest.raises(TypeError, match="qubo"):
        QuboFleetPlanner(2, qubo="local")  # type: ignore[arg-type]


@pytest.mark.cloud
@pytest.mark.skipif(not os.environ.get("AMPLIFY_TOKEN"), reason="needs AMPLIFY_TOKEN")
def test_amplify_ae_solves_the_fleet_model() -> None:
    field = Field.rectangle(3, 4)
    result = planners.make("qubo", n_drones=2, backend="amplify-ae").plan(
        field, seed=0, time_limit_s=5.0
    )
    assert result.info["fleet_path"] == NATIVE_PATH
    assert result.info["fleet_qubo"]["backend"] == "amplify-ae"
    score = score_fleet_plan(field, result, FleetSpec(2))
    assert score.valid and score.conflicts == ()
