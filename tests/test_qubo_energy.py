"""QUBO's mission model for energy: legs in joules at each slot's expected mass."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy_costs import cruise_energy_j_per_m
from planners.qubo.planner import QuboPlanner
from planners.qubo.sortie_model import MISSION_MAX_TARGETS, build_mission_model, slot_masses_kg

pytest.importorskip("amplify")

T40 = DroneSpec.preset("t40")


def _field(motion: str, rows: int, cols: int, dose: float, tank: float) -> Field:
    drone = dataclasses.replace(T40, motion=motion, tank_l=tank)
    return Field.rectangle(rows, cols, cell_width_m=11.0).with_drone(drone).with_dose(dose)


def test_slot_masses_follow_the_proxy() -> None:
    field = _field("paper", 3, 4, 150.0, 8.0)  # 12 cells of 1.815 L: 21.8 L, 3 sorties
    masses = slot_masses_kg(field, 3, 4)
    load = float(field.target_dose_l.sum()) / 3
    dose = float(field.target_dose_l.mean())
    want = 50.0 + np.maximum(load - dose * np.arange(4), 0.0)
    assert np.allclose(masses, want)
    # a tank below the mean load caps it
    assert slot_masses_kg(field, 1, 4)[0] == pytest.approx(50.0 + 8.0)


def test_energy_objective_of_a_mission_is_its_proxy_energy() -> None:
    field = _field("paper", 3, 4, 150.0, 8.0)
    pos = field.target_position
    others = [int(c) for c in field.targets if c != field.start]
    sorties = [others[:4], others[4:8], others[8:]]
    k_count, slots = 3, 4
    mm = build_mission_model(field, k_count, slots, objective="energy")
    column = {p: c for c, p in enumerate(mm.others)}
    x = np.zeros((k_count, slots, k_count * slots), dtype=np.int8)
    idle = iter(range(len(mm.others), k_count * slots))
    for k, cells in enumerate(sorties):
        for p in range(slots):
            x[k, p, column[int(pos[cells[p]])] if p < len(cells) else next(idle)] = 1
    values = {mm.variables[idx]: int(x[idx]) for idx in np.ndindex(x.shape)}
    got = float(mm.model.objective.substitute(values))
    masses = slot_masses_kg(field, k_count, slots)
    dist = field.distance_matrix_m
    s = int(pos[field.start])
    want = 0.0
    for cells in sorties:
        p_cells = [int(pos[c]) for c in cells]
        want += dist[s, p_cells[0]] * float(cruise_energy_j_per_m(field, masses[0]))
        for p in range(len(p_cells) - 1):
            rate = float(cruise_energy_j_per_m(field, masses[p + 1]))
            want += dist[p_cells[p], p_cells[p + 1]] * rate
        want += dist[p_cells[-1], s] * float(cruise_energy_j_per_m(field, 50.0))
    assert got == pytest.approx(want, rel=1e-9)  # no turnaround term: the station is free


@pytest.mark.parametrize(
    ("motion", "rows", "cols", "dose", "tank"),
    [
        ("stop-and-turn", 3, 4, 150.0, 8.0),
        ("stop-and-turn", 4, 4, 150.0, 10.0),
        ("stop-and-turn", 2, 6, 300.0, 12.0),
        ("paper", 2, 6, 300.0, 12.0),
    ],
)
def test_qubo_energy_missions_use_no_more_wh(
    motion: str, rows: int, cols: int, dose: float, tank: float
) -> None:
    field = _field(motion, rows, cols, dose, tank)
    assert field.n_targets <= MISSION_MAX_TARGETS
    got = {}
    for objective in ("time", "energy"):
        planner = planners.make("qubo", backend="local", objective=objective)
        result = planner.plan(field, seed=0, time_limit_s=1.0)
        score = score_tour(field, result.tour)
        assert score.valid, (objective, score.problems)
        assert score.sorties >= 3
        got[objective] = score.energy_wh
        if objective == "energy":
            models = result.info["mission_models"]
            assert {m["objective"] for m in models} == {"time", "energy"}
            assert result.info["mission_objective"] == "energy"
    # measured on these fields: 2.5-10 % less (the wrapper's polish included)
    assert got["energy"] <= got["time"] * (1 + 1e-9), got


def test_qubo_sweep_picks_its_sorties_by_energy() -> None:
    field = _field("paper", 5, 5, 150.0, 15.0)
    assert field.n_targets > MISSION_MAX_TARGETS
    planner = planners.make("qubo", backend="local", objective="energy")
    result = planner.plan(field, seed=0, time_limit_s=2.0)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert result.info["sweep_objective"] == "energy"
    assert all("energy_wh" in entry for entry in result.info["sweep"])


def test_bad_objective() -> None:
    with pytest.raises(ValueError, match="objective"):
        QuboPlanner(backend="local", objective="fuel")
