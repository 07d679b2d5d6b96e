"""Fuzzing the energy model and the fleet (issue 25): the same contract as the core's.

Entry points: the energy fields of :class:`~agri_gym.DroneSpec` (``empty_mass_kg``,
``liquid_density_kg_l``, ``battery_wh``, ``rotor``, ``max_takeoff_kg``, with the tank and the
speed they interact with), :class:`~agri_gym.rotor.RotorModel`, :class:`~agri_gym.fleet.FleetSpec`,
:func:`~agri_gym.fleet.score_fleet` and :func:`~agri_gym.score_tour` on fields whose drone has a
power model. Bad input is a ``ValueError`` or ``TypeError`` naming the problem; a bad plan is
reported (``FleetScore.problems``), never raised. The machinery (profiles, the watchdog, the
counts in ``results/fuzz/``) is :mod:`test_fuzz_core`'s and :mod:`fuzz_tally`'s::

    pytest -m slow -k deep tests/test_fuzz_fleet.py
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import strategies as st
from test_fuzz_core import (
    ANY,
    DEPTHS,
    FIELDS,
    NUMBERS,
    check_score_tour,
    fuzz,
    mostly,
    mutated_tour,
    permutation_of,
    refused,
    tours_of,
)

from agri_gym import DroneSpec, Field, score_tour
from agri_gym.drone import t40_rotor
from agri_gym.fleet import FleetScore, FleetSpec, score_fleet
from agri_gym.rotor import RotorModel

T40_ROTOR = t40_rotor()
ROTOR_VALID = {
    "blade_profile_w": st.floats(0.0, 2000.0),
    "induced_w": st.floats(1.0, 10_000.0),
    "mass_ref_kg": st.floats(1.0, 100.0),
    "exponent": st.floats(1.0, 2.5),
    "tip_speed_mps": st.floats(20.0, 200.0),
    "disc_area_m2": st.floats(0.1, 20.0),
    "drag_area_m2": st.floats(0.0, 2.0),
    "air_density": st.floats(0.5, 1.5),
}
ROTOR_KWARGS = st.fixed_dictionaries(
    {k: mostly(v, NUMBERS | ANY) for k, v in ROTOR_VALID.items() if k != "air_density"},
    optional={"air_density": mostly(ROTOR_VALID["air_density"], NUMBERS | ANY)},
)
ROTORS = mostly(
    st.just(T40_ROTOR) | st.builds(RotorModel, **ROTOR_VALID) | st.none(), NUMBERS | ANY
)
ENERGY_VALID = {
    "speed_mps": st.floats(0.5, 20.0),
    "motion": st.sampled_from(["paper", "stop-and-turn"]),
    "tank_l": st.one_of(st.none(), st.floats(0.05, 50.0)),
    "empty_mass_kg": st.one_of(st.none(), st.floats(1.0, 80.0)),
    "liquid_density_kg_l": st.floats(0.5, 2.0),
    "battery_wh": st.one_of(st.none(), st.floats(1.0, 5000.0)),
    "rotor": ROTORS,
    "max_takeoff_kg": st.one_of(st.none(), st.floats(1.0, 200.0)),
}
ENERGY_KWARGS = st.fixed_dictionaries(
    {}, optional={k: mostly(v, NUMBERS | ANY) for k, v in ENERGY_VALID.items()}
)
ENERGY_WORDS = (*ENERGY_VALID, "power model", "take-off", "mass", "rotor")


def _finite_positive(value: object) -> bool:
    return type(value) is float and math.isfinite(value) and value > 0


# ------------------------------------------------------------------ DroneSpec's energy
def check_energy_drone(kwargs: dict[str, Any]) -> str:
    try:
        drone = DroneSpec(**kwargs)
    except (ValueError, TypeError) as exc:
        return refused(exc, *ENERGY_WORDS)
    for name in ("empty_mass_kg", "battery_wh", "max_takeoff_kg"):
        value = getattr(drone, name)
        assert value is None or _finite_positive(value), (name, value)
    assert _finite_positive(drone.liquid_density_kg_l)
    assert drone.rotor is None or isinstance(drone.rotor, RotorModel)
    assert drone.battery_wh is None or drone.has_energy_model
    if drone.has_energy_model:  # the documented result: a finite power, a finite hover
        assert drone.empty_mass_kg is not None
        power = float(drone.power_w(drone.speed_mps, drone.empty_mass_kg))
        assert math.isfinite(power) and power > 0, power
        if drone.battery_wh is not None:
            assert 0 < drone.hover_endurance_s(drone.empty_mass_kg) < math.inf
    if drone.max_takeoff_kg is not None and drone.empty_mass_kg is not None:
        full = drone.empty_mass_kg + (drone.tank_l or 0.0) * drone.liquid_density_kg_l
        assert full <= drone.max_takeoff_kg * (1 + 1e-9)
    return "ok"


@pytest.mark.parametrize("depth", DEPTHS)
def test_fuzz_drone_energy(depth: str) -> None:
    """DroneSpec's energy fields and the tank and speed they depend on; rotors good and bad."""
    tally = fuzz(depth, "DroneSpec (energy)", ENERGY_KWARGS, check_energy_drone)
    assert tally["ok"] and tally["ValueError"]


def check_rotor(kwargs: dict[str, Any]) -> str:
    try:
        rotor = RotorModel(**kwargs)
    except (ValueError, TypeError) as exc:
        return refused(exc, *ROTOR_VALID)
    for name in ROTOR_VALID:
        value = getattr(rotor, name)
        assert type(value) is float and math.isfinite(value) and value >= 0, (name, value)
    return "ok"


@pytest.mark.parametrize("depth", DEPTHS)
def test_fuzz_rotor_model(depth: str) -> None:
    """RotorModel(...): every parameter, numbers of every kind and anything else."""
    tally = fuzz(depth, "RotorModel", ROTOR_KWARGS, check_rotor)
    assert tally["ok"] and tally["ValueError"]


# ---------------------------------------------------------------------- score_tour, energy
T40_SMALL = DroneSpec(
    speed_mps=7.0,
    motion="stop-and-turn",
    tank_l=0.1,
    empty_mass_kg=50.0,
    battery_wh=60.0,
    rotor=T40_ROTOR,
    max_takeoff_kg=90.0,
)
ENERGY_FIELDS = [
    Field.rectangle(3, 3, drone=T40_SMALL),
    Field.from_ascii("S..\n.#.\n...", drone=dataclasses.replace(T40_SMALL, tank_l=None)),
    Field.rectangle(2, 4, drone=dataclasses.replace(T40_SMALL, motion="paper", battery_wh=None)),
]


def one_target_sorties(field: Field) -> st.SearchStrategy[list[int]]:
    """Valid tours of a limited drone: back to the station after every target."""
    s = field.start
    return permutation_of(field).map(lambda p: [s, *(x for c in p[1:] for x in (c, s))])


ENERGY_SCORE_CASES = st.sampled_from(ENERGY_FIELDS).flatmap(
    lambda f: st.tuples(st.just(f), mostly(one_target_sorties(f), tours_of(f)))
)


def check_energy_score(case: tuple[Field, Any]) -> str:
    label = check_score_tour(case)
    if label == "valid":
        score = score_tour(*case)
        assert score.energy_wh is not None and math.isfinite(score.energy_wh)
        assert score.energy_wh > 0 and len(score.sortie_energy_wh) == score.sorties
    return label


@pytest.mark.parametrize("depth", DEPTHS)
def test_fuzz_score_tour_energy(depth: str) -> None:
    """score_tour on fields whose drone has a power model (and a battery in Wh)."""
    tally = fuzz(depth, "score_tour (energy)", ENERGY_SCORE_CASES, check_energy_score)
    assert tally["valid"] and tally["reported"]


# ------------------------------------------------------------------------------- FleetSpec
FLEET_VALID = {
    "n_drones": st.integers(1, 4),
    "separation_m": st.floats(0.0, 30.0),
    "station_slots": st.integers(1, 3),
    "step_s": st.one_of(st.none(), st.floats(0.05, 2.0)),
}
FLEET_KWARGS = st.fixed_dictionaries(
    {}, optional={k: mostly(v, NUMBERS | ANY) for k, v in FLEET_VALID.items()}
)


def check_fleet_spec(kwargs: dict[str, Any]) -> str:
    try:
        fleet = FleetSpec(**kwargs)
    except (ValueError, TypeError) as exc:
        return refused(exc, *FLEET_VALID)
    assert type(fleet.n_drones) is int and fleet.n_drones >= 1
    assert type(fleet.station_slots) is int and fleet.station_slots >= 1
    assert type(fleet.separation_m) is float and 0 <= fleet.separation_m < math.inf
    assert fleet.step_s is None or _finite_positive(fleet.step_s)
    return "ok"


@pytest.mark.parametrize("depth", DEPTHS)
def test_fuzz_fleet_spec(depth: str) -> None:
    """FleetSpec(n_drones, separation_m, station_slots, step_s): numbers of every kind."""
    tally = fuzz(depth, "FleetSpec", FLEET_KWARGS, check_fleet_spec)
    assert tally["ok"] and tally["ValueError"]


# ----------------------------------------------------------------------------- score_fleet
FLEET_FIELDS = [f for f in [*FIELDS, *ENERGY_FIELDS] if f.n_targets > 1]


@st.composite
def _shares(draw: st.DrawFn, field: Field) -> list[Any]:
    """One tour per drone: the targets shared out (perhaps badly), each from the station."""
    order = draw(permutation_of(field))[1:]
    k = draw(st.integers(1, 3))
    cuts = sorted(draw(st.lists(st.integers(0, len(order)), min_size=k - 1, max_size=k - 1)))
    bounds = [0, *cuts, len(order)]
    tours: list[Any] = [[field.start, *order[a:b]] for a, b in itertools.pairwise(bounds)]
    if field.drone.limited:  # sorties: back to the station after every target
        s = field.start
        tours = [[s, *(x for c in t[1:] for x in (c, s))] for t in tours]
    if draw(st.integers(0, 2)) == 0:  # one tour mutated, or a drone added or dropped
        what = draw(st.sampled_from(["mutate", "add", "drop"]))
        if what == "mutate":
            tours[draw(st.integers(0, k - 1))] = draw(mutated_tour(field))
        elif what == "add":
            tours.append(draw(tours_of(field)))
        elif len(tours) > 1:
            tours.pop()
    return tours


@st.composite
def _fleet_cases(draw: st.DrawFn) -> tuple[Any, Any, dict[str, Any]]:
    field = draw(mostly(st.sampled_from(FLEET_FIELDS), ANY))
    if not isinstance(field, Field):
        return field, draw(ANY), {}
    tours = draw(mostly(_shares(field), ANY | st.lists(tours_of(field), max_size=3)))
    k = max(len(tours), 1) if isinstance(tours, list) else 1
    kwargs: dict[str, Any] = {}
    if draw(st.booleans()):
        kwargs["fleet"] = draw(
            mostly(
                st.builds(
                    FleetSpec,
                    n_drones=mostly(st.just(k), st.integers(1, 4)),
                    separation_m=st.sampled_from([0.0, 1.0, 10.0]),
                    station_slots=st.integers(1, 2),
                    step_s=st.one_of(st.none(), st.floats(0.05, 1.0)),
                ),
                ANY,
            )
        )
    if draw(st.booleans()):
        kwargs["start_s"] = draw(
            mostly(
                st.lists(st.floats(0.0, 100.0), min_size=k, max_size=k),
                st.lists(NUMBERS, min_size=k, max_size=k)
                | st.sampled_from([[1e9] * k, [1e300] * k])
                | ANY,
            )
        )
    if draw(st.booleans()):  # each sortie's launch time (not before): good, short, or garbage
        row = st.lists(st.floats(0.0, 500.0), max_size=4)
        kwargs["launches_s"] = draw(
            mostly(
                st.lists(row, min_size=k, max_size=k),
                st.lists(st.lists(NUMBERS, max_size=3), min_size=k, max_size=k)
                | st.lists(row, max_size=4)
                | ANY,
            )
        )
    return field, tours, kwargs


FLEET_WORDS = ("tour", "fleet", "start_s", "launches_s", "drone", "Field", "separation", "step_s")


def check_score_fleet(case: tuple[Any, Any, dict[str, Any]]) -> str:
    field, tours, kwargs = case
    try:
        score = score_fleet(field, tours, **kwargs)
    except (ValueError, TypeError) as exc:
        return refused(exc, *FLEET_WORDS)
    assert isinstance(score, FleetScore) and isinstance(field, Field)
    assert score.valid == (not score.problems)
    assert len(score.drones) == len(tours) == len(score.waits_s) == len(score.holds_s)
    assert all(h >= 0 and math.isfinite(h) for h in score.holds_s)
    assert score.makespan_s >= 0 and not math.isnan(score.makespan_s)
    assert not (score.conflicts and score.valid)
    if score.valid:
        assert math.isfinite(score.makespan_s) and all(s.coverage <= 1.0 for s in score.drones)
    if len(tours) == 1 and not kwargs:  # one drone, no stagger: the tour's own score
        alone = score_tour(field, tours[0])
        assert score.valid == alone.valid, (score.problems, alone.problems)
        if alone.valid:
            assert math.isclose(score.makespan_s, alone.mission_time_s, rel_tol=1e-9)
    return "valid" if score.valid else "reported"


@pytest.mark.parametrize("depth", DEPTHS)
def test_fuzz_score_fleet(depth: str) -> None:
    """score_fleet(field, tours, fleet=, start_s=, launches_s=): shares good and bad, fleets,
    staggers and launch times."""
    tally = fuzz(depth, "score_fleet", _fleet_cases(), check_score_fleet)
    assert tally["valid"] and tally["reported"] and tally["ValueError"]


# ------------------------------------------------------------------------ what was found
def test_issue_25_energy_and_fleet_cases() -> None:
    # each raised another exception (OverflowError, a format TypeError, AttributeError,
    # numpy's MemoryError) or gave a NaN power before the fix
    with pytest.raises(ValueError, match="blade_profile_w"):
        dataclasses.replace(T40_ROTOR, blade_profile_w=10**400)
    with pytest.raises(ValueError, match="an empty tank makes 50 kg, over"):
        DroneSpec(empty_mass_kg=50.0, max_takeoff_kg=10.0)
    with pytest.raises(ValueError, match=r"power model \(rotor\) gives nan W"):
        DroneSpec(rotor=T40_ROTOR, empty_mass_kg=1e-300, speed_mps=30.0)
    with pytest.raises(ValueError, match="not a finite mass"):
        DroneSpec(rotor=T40_ROTOR, empty_mass_kg=1e308, tank_l=1e308)
    field = Field.rectangle(3, 3)
    two = [[0, 1, 2], [0, 3, 4, 5, 6, 7, 8]]
    with pytest.raises(TypeError, match="fleet must be a FleetSpec"):
        score_fleet(field, two, fleet="x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="start_s must be a sequence"):
        score_fleet(field, two, start_s=5)  # type: ignore[arg-type]
    for kwargs in ({"fleet": FleetSpec(2, step_s=1e-300)}, {"start_s": [0.0, 1e10]}):
        with pytest.raises(ValueError, match="over the limit of 10,000,000"):
            score_fleet(field, two, **kwargs)  # type: ignore[arg-type]
    assert np.isfinite(score_fleet(field, two, start_s=[0.0, 100.0]).makespan_s)
