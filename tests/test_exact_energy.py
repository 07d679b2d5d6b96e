"""The exact least-energy mission (``make("exact", objective="energy")``) against brute force.

Brute force: every visiting order, each split for energy by ``planners.split`` (itself checked
against every split in ``test_energy_planning.py``), re-scored by ``score_tour``; the least
energy over all orders is the optimum of order and sorties jointly.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from planners.missions.splitting import split
from planners.reference.exact_energy import energy_order_count, optimal_energy_mission

T40 = DroneSpec.preset("t40")
# at most 5 targets besides the start: 120 orders each
ARTS = ["S..\n...", "S.#\n...", ".S.\n..-", "S...\n.#..", "..S\n#.."]


def _brute_force_wh(field: Field) -> float:
    others = [int(t) for t in field.targets if t != field.start]
    best = np.inf
    for perm in itertools.permutations(others):
        try:
            tour = split(field, [field.start, *perm], objective="energy")
        except ValueError:  # no split of this order fits the limits
            continue
        score = score_tour(field, tour)
        if score.valid:
            best = min(best, float(score.energy_wh))  # type: ignore[arg-type]
    return float(best)


def _case(seed: int) -> Field:
    """A tiny T40 field whose tank (2-3 cells) needs 2-3 sorties; some bind the battery too."""
    rng = np.random.default_rng(seed)
    art = ARTS[seed % len(ARTS)]
    base = Field.from_ascii(art, cell_width_m=11.0)
    rates = rng.uniform(500.0, 1200.0, size=(base.rows, base.cols))
    base = base.with_dose(rates)
    dose = base.target_dose_l
    tank = float(rng.uniform(2.0, 2.8)) * float(dose.max())
    motion = "stop-and-turn" if seed % 2 == 0 else "paper"
    limits: dict[str, float | None] = {"tank_l": tank, "turnaround_s": 90.0}
    if seed % 3 == 1:
        limits["battery_wh"] = float(rng.uniform(25.0, 40.0))  # binds on the long sorties
    if seed % 3 == 2:
        limits["battery_s"] = float(rng.uniform(25.0, 40.0))  # flight time, not energy
    drone = dataclasses.replace(T40, motion=motion, **limits)
    try:
        return base.with_drone(drone)
    except ValueError:  # a cell no sortie can serve within the battery: the tank alone
        return base.with_drone(dataclasses.replace(T40, motion=motion, tank_l=tank))


@pytest.mark.parametrize("seed", range(8))
def test_exact_energy_mission_equals_brute_force(seed: int) -> None:
    field = _case(seed)
    tour = optimal_energy_mission(field)
    assert tour is not None
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert score.sorties >= 2
    assert score.energy_wh == pytest.approx(_brute_force_wh(field), rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 4, 5])
def test_make_exact_energy_runs_the_exact_path_and_never_beats_time_on_wh(seed: int) -> None:
    field = _case(seed)
    energy = planners.make("exact", objective="energy").plan(field, seed=0, time_limit_s=20.0)
    timed = planners.make("exact").plan(field, seed=0, time_limit_s=20.0)
    assert energy.info["energy_path"].startswith("exact")
    assert energy.info["optimal"] is True
    e, t = score_tour(field, energy.tour), score_tour(field, timed.tour)
    assert e.valid and t.valid, (e.problems, t.problems)  # the time mission keeps battery_wh
    assert e.energy_wh <= t.energy_wh * (1 + 1e-9)
    assert tuple(energy.info["time_tour"]) == tuple(timed.tour)
    # the time objective is unchanged by the energy path
    assert timed.info.get("energy_path") is None


def test_a_larger_field_is_exact_and_saves_energy() -> None:
    """12 T40 cells, three to a sortie (9,031 orders): strictly less energy than for time."""
    base = Field.from_ascii("S...\n....\n....", cell_width_m=11.0).with_dose(800.0)
    field = base.with_drone(dataclasses.replace(T40, tank_l=40.0))
    assert energy_order_count(field) == 9_031
    energy = planners.make("exact", objective="energy").plan(field, seed=0, time_limit_s=30.0)
    timed = planners.make("exact").plan(field, seed=0, time_limit_s=30.0)
    e, t = score_tour(field, energy.tour), score_tour(field, timed.tour)
    assert e.valid, e.problems
    assert e.energy_wh < 0.95 * t.energy_wh  # measured 103.5 against 120.8 Wh


def test_exact_energy_falls_back_to_the_wrapper_and_says_why() -> None:
    field = _case(0)
    planner = planners.make("exact", objective="energy", energy_max_orders=3)
    result = planner.plan(field, seed=0, time_limit_s=5.0)
    assert "energy_max_orders" in result.info["energy_path"]
    assert result.info["energy_path"].startswith("wrapper")
    assert result.info["optimal"] is False
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    own = score_tour(field, result.info["time_tour"])
    assert score.energy_wh <= own.energy_wh * (1 + 1e-9)
    big = Field.rectangle(4, 5, cell_width_m=11.0).with_dose(300.0)
    big = big.with_drone(dataclasses.replace(T40, tank_l=20.0))
    result = planners.make("exact", objective="energy").plan(big, seed=0, time_limit_s=5.0)
    assert "mission_max_targets" in result.info["energy_path"]
    assert score_tour(big, result.tour).valid


def test_exact_energy_input_is_checked() -> None:
    with pytest.raises(ValueError, match="objective"):
        planners.make("exact", objective="fuel")
    with pytest.raises(ValueError, match="energy_max_orders"):
        planners.make("exact", objective="energy", energy_max_orders=0)
    plain = Field.from_ascii("S..\n...").with_drone(DroneSpec(tank_l=30.0))
    with pytest.raises(ValueError, match="power model"):
        planners.make("exact", objective="energy").plan(plain, seed=0, time_limit_s=1.0)
    with pytest.raises(ValueError, match="power model"):
        optimal_energy_mission(plain)
