"""The GA plans its mission for energy: sector loops evolved for their exact sortie energy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy_costs import sorties_energy_j
from planners.ga import GAPlanner
from planners.ga.planner import ENERGY_SWEEP_TURNS_MAX_TARGETS
from planners.search.legs import leg_costs
from planners.search.tour_costs import LoopEnergyCost, make_tour_cost

pytest.importorskip("pygad")

T40 = DroneSpec.preset("t40")
# (rows, cols, dose L/ha, tank L): 2, 4 and 5 sorties of 11 m T40 cells
FIELDS = [(6, 6, 150.0, 40.0), (5, 8, 150.0, 20.0), (6, 7, 200.0, 25.0)]
MOTIONS = ("stop-and-turn", "paper")


def _field(motion: str, rows: int, cols: int, dose: float, tank: float) -> Field:
    drone = dataclasses.replace(T40, motion=motion, tank_l=tank)
    return Field.rectangle(rows, cols, cell_width_m=11.0).with_drone(drone).with_dose(dose)


def test_energy_missions_never_use_more_wh_than_time_missions() -> None:
    strictly = 0
    for motion in MOTIONS:
        for spec in FIELDS:
            field = _field(motion, *spec)
            got = {}
            for objective in ("time", "energy"):
                result = GAPlanner(generations=15, objective=objective).plan(field, seed=0)
                score = score_tour(field, result.tour)
                assert score.valid, (motion, spec, objective, score.problems)
                assert score.sorties >= 2
                got[objective] = score.energy_wh
                assert "fitness" in result.info
            assert got["energy"] <= got["time"] * (1 + 1e-9), (motion, spec, got)
            strictly += got["energy"] < got["time"] * (1 - 1e-6)
    assert strictly >= 1  # the energy sweep won somewhere (measured: 3 of 6)


def test_the_energy_fitness_ran_and_is_reported() -> None:
    field = _field("paper", 5, 8, 150.0, 20.0)
    result = GAPlanner(generations=15, objective="energy").plan(field, seed=0)
    assert result.info["kept"] == "energy sweep"
    assert result.info["fitness"] == "sweep loops: sortie energy (J)"
    loops = result.info["loop_subproblems"]
    assert loops and all(r["fitness"].startswith("sortie energy") for r in loops)
    assert len(result.info["energy_candidates"]) == 2


def test_make_passes_the_objective_and_still_polishes() -> None:
    field = _field("paper", 5, 8, 150.0, 20.0)
    planner = planners.make("ga", objective="energy", generations=10)
    result = planner.plan(field, seed=0)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert "energy_candidates" in result.info  # the GA planned for energy itself
    assert "energy_polish" in result.info  # and the wrapper re-split and polished after
    own = score_tour(field, result.info["time_tour"]).energy_wh
    assert score.energy_wh <= own * (1 + 1e-9)


def test_loop_energy_cost_is_the_sortie_energy() -> None:
    field = _field("stop-and-turn", 5, 8, 150.0, 20.0)
    pos = field.target_position
    rng = np.random.default_rng(0)
    others = [int(c) for c in field.targets if c != field.start]
    rows = np.array([[pos[field.start], *pos[rng.permutation(others)[:6]]] for _ in range(4)])
    want = sorties_energy_j(field, [[int(c) for c in field.targets[r[1:]]] for r in rows])
    assert np.allclose(LoopEnergyCost(field)(rows), want, rtol=1e-12)


def test_bad_objective() -> None:
    with pytest.raises(ValueError, match="objective"):
        GAPlanner(objective="fuel")
    field = _field("paper", 5, 8, 150.0, 20.0)
    with pytest.raises(ValueError, match="closed"):
        make_tour_cost(field, leg_costs(field, 4, 100), closed=False, objective="energy")


def test_no_energy_sweep_on_large_stop_and_turn_fields_under_a_limit() -> None:
    field = _field("stop-and-turn", 9, 9, 150.0, 20.0)
    assert field.n_targets > ENERGY_SWEEP_TURNS_MAX_TARGETS
    result = GAPlanner(generations=5, objective="energy").plan(field, seed=0, time_limit_s=2.0)
    assert score_tour(field, result.tour).valid
    assert "no energy sweep" in result.info["fitness"]
    assert "energy_candidates" not in result.info
