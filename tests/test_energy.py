"""Energy, not minutes: the power model, the energy of a path, and the scorer's Wh (by hand)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy import path_energy_j
from agri_gym.motion import speed_phases
from agri_gym.rotor import GRAVITY, RotorModel

T40 = DroneSpec.preset("t40")


def _by_hand(rotor: RotorModel, v: float, m: float) -> float:
    """Zeng et al. (2019) eq. (12) with the induced term at mass m, written out again."""
    v0 = math.sqrt(m * GRAVITY / (2 * rotor.air_density * rotor.disc_area_m2))
    blade = rotor.blade_profile_w * (1 + 3 * v**2 / rotor.tip_speed_mps**2)
    induced = rotor.induced_w * (m / rotor.mass_ref_kg) ** rotor.exponent
    induced *= math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
    return blade + induced + 0.5 * rotor.air_density * rotor.drag_area_m2 * v**3


def test_t40_preset_hovers_18_and_7_minutes() -> None:
    # DJI: 18 min at 50 kg (empty tank), 7 min at 90 kg (full), on the same battery
    assert T40.hover_endurance_s(50.0) / 60 == pytest.approx(18.0, rel=0.05)
    assert T40.hover_endurance_s(90.0) / 60 == pytest.approx(7.0, rel=0.05)
    assert (T40.tank_l, T40.swath_m, T40.speed_mps) == (40.0, 11.0, 7.0)
    assert T40.empty_mass_kg + T40.tank_l * T40.liquid_density_kg_l == T40.max_takeoff_kg
    assert DroneSpec.preset("paper") == DroneSpec()


@pytest.mark.parametrize(("v", "m"), [(0.0, 50.0), (3.0, 62.5), (7.0, 70.0), (10.0, 90.0)])
def test_power_is_the_model_recomputed_by_hand(v: float, m: float) -> None:
    assert float(T40.power_w(v, m)) == pytest.approx(_by_hand(T40.rotor, v, m), rel=1e-12)


def test_with_the_ideal_exponent_it_is_zengs_model() -> None:
    # Zeng, Xu, Zhang (2019) Table I: W = 20 N, rho 1.225, A 0.503, U_tip 120, S_FP 0.0151
    p0 = 0.012 / 8 * 1.225 * 0.05 * 0.503 * 300**3 * 0.4**3
    pi = 1.1 * 20**1.5 / math.sqrt(2 * 1.225 * 0.503)
    assert (p0, pi) == pytest.approx((79.86, 88.63), abs=0.01)
    rotor = RotorModel(p0, pi, 20 / GRAVITY, 1.5, 120.0, 0.503, 0.0151)
    assert float(rotor.hover_power_w(20 / GRAVITY)) == pytest.approx(168.49, abs=0.01)
    # the paper's forward-flight power at 10 m/s and 20 m/s, from its eq. (12)
    v0 = math.sqrt(20 / (2 * 1.225 * 0.503))
    for v in (10.0, 20.0):
        zeng = (p0 * (1 + 3 * v**2 / 120**2)
                + pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
                + 0.5 * 1.225 * 0.0151 * v**3)  # fmt: skip
        assert float(rotor.power_w(v, 20 / GRAVITY)) == pytest.approx(zeng, rel=1e-9)


def test_a_straight_constant_speed_leg_costs_power_times_time() -> None:
    drone = dataclasses.replace(T40, motion="paper", tank_l=None, battery_wh=None)
    field = Field.rectangle(1, 2, cell_width_m=11.0).with_drone(drone).with_dose(20.0)
    score = score_tour(field, [0, 1])
    # one leg of 11 m at 7 m/s; on it the drone carries the second cell's dose (the first
    # one's is sprayed at take-off)
    mass = 50.0 + field.target_dose_l[1]
    expected = float(T40.power_w(7.0, mass)) * 11.0 / 7.0 / 3600.0
    assert score.energy_wh == pytest.approx(expected, rel=1e-12)
    assert score.sortie_energy_wh == pytest.approx((expected,))


def _fine_sum(length: float, mass: float, drone: DroneSpec, steps: int = 400_000) -> float:
    """The run's energy by a midpoint sum over its speed profile (joules)."""
    total, v = 0.0, 0.0
    for duration, a0, jerk in speed_phases(length, drone.speed_mps, drone.accel_mps2,
                                           drone.jerk_mps3):  # fmt: skip
        if duration <= 0:
            continue
        n = max(10, int(steps * duration / 60))
        t = (np.arange(n) + 0.5) * duration / n
        speed = np.maximum(v + a0 * t + 0.5 * jerk * t * t, 0.0)
        total += float(drone.power_w(speed, mass).sum()) * duration / n
        v = max(v + a0 * duration + 0.5 * jerk * duration**2, 0.0)
    return total


@pytest.mark.parametrize("jerk", [None, 4.0])
@pytest.mark.parametrize("length", [3.0, 11.0, 60.0])
def test_stop_and_turn_quadrature_within_a_tenth_of_a_percent(
    length: float, jerk: float | None
) -> None:
    drone = dataclasses.replace(T40, jerk_mps3=jerk)
    pts = np.array([[0.0, 0.0], [length, 0.0]])
    got = float(path_energy_j(pts, np.array([70.0]), drone).sum())
    assert got == pytest.approx(_fine_sum(length, 70.0, drone), rel=1e-3)
    # split in two segments of different mass, each gets its share
    pts3 = np.array([[0.0, 0.0], [length / 2, 0.0], [length, 0.0]])
    both = path_energy_j(pts3, np.array([70.0, 70.0]), drone)
    assert both.sum() == pytest.approx(got, rel=1e-6)
    lighter = path_energy_j(pts3, np.array([70.0, 60.0]), drone)
    assert lighter[0] == pytest.approx(both[0]) and lighter[1] < both[1]


def _mission_field(dose: float, battery_wh: float | None = None) -> Field:
    drone = dataclasses.replace(T40, battery_wh=battery_wh or T40.battery_wh)
    return Field.rectangle(8, 8, cell_width_m=11.0).with_drone(drone).with_dose(dose)


def test_energy_grows_with_the_dose() -> None:
    tour = planners.make("serpentine").plan(_mission_field(10.0)).tour
    energies = [score_tour(_mission_field(d), tour).energy_wh for d in (5.0, 10.0, 20.0)]
    assert energies[0] < energies[1] < energies[2]


def test_a_sortie_just_over_the_battery_is_reported() -> None:
    field = _mission_field(20.0)
    tour = planners.make("serpentine").plan(field).tour
    assert tour[-1] == field.start  # a mission ends at the station
    used = score_tour(field, tour).sortie_energy_wh[0]
    fits = score_tour(_mission_field(20.0, battery_wh=used * (1 + 1e-10)), tour)
    assert fits.valid, fits.problems
    over = score_tour(_mission_field(20.0, battery_wh=used * (1 - 1e-6)), tour)
    assert not over.valid
    assert any("sortie 1 uses" in p and "over the battery" in p for p in over.problems)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), dose=st.floats(5.0, 30.0), motion=st.sampled_from(
    ["paper", "stop-and-turn"]))  # fmt: skip
def test_energy_properties(seed: int, dose: float, motion: str) -> None:
    drone = dataclasses.replace(T40, motion=motion, tank_l=8.0, battery_wh=None)
    field = Field.rectangle(6, 7, cell_width_m=11.0).with_drone(drone).with_dose(dose)
    order = np.random.default_rng(seed).permutation(field.targets[field.targets != field.start])
    tour = planners.split(field, [field.start, *order.tolist()])
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert sum(score.sortie_energy_wh) == pytest.approx(score.energy_wh, rel=1e-9)
    # never below the cheapest power the drone can fly at (empty, at its best speed) x time
    speeds = np.linspace(0.0, drone.speed_mps, 200)
    floor = float(drone.power_w(speeds, drone.empty_mass_kg).min()) * score.flight_time_s
    assert score.energy_wh * 3600 >= floor


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"empty_mass_kg": -1.0}, "empty_mass_kg"),
        ({"empty_mass_kg": math.nan}, "empty_mass_kg"),
        ({"battery_wh": 0.0}, "battery_wh"),
        ({"liquid_density_kg_l": -0.1}, "liquid_density_kg_l"),
        ({"tank_l": 60.0}, "over the drone's maximum take-off mass"),
        ({"rotor": "fast"}, "rotor must be a RotorModel"),
        ({"rotor": None}, "battery_wh needs a power model"),
    ],
)
def test_bad_drone_is_a_value_error_naming_it(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(T40, **change)


def test_bad_rotor_and_preset_are_named() -> None:
    with pytest.raises(ValueError, match="exponent"):
        dataclasses.replace(T40.rotor, exponent=-1.0)
    with pytest.raises(ValueError, match="blade_profile_w"):
        dataclasses.replace(T40.rotor, blade_profile_w=math.inf)
    with pytest.raises(ValueError, match="unknown drone preset 'dji'"):
        DroneSpec.preset("dji")
    with pytest.raises(ValueError, match="mass_kg"):
        T40.power_w(5.0, -3.0)
    with pytest.raises(ValueError, match="no power model"):
        DroneSpec().power_w(5.0, 50.0)


def test_a_battery_that_would_never_run_out_is_refused() -> None:
    # the deep fuzz run's finding: 5e304 Wh over a few watts overflowed to an infinite endurance
    weak = RotorModel(
        blade_profile_w=1e-3,
        induced_w=1e-3,
        mass_ref_kg=50.0,
        exponent=1.5,
        tip_speed_mps=70.0,
        disc_area_m2=5.9,
        drag_area_m2=0.5,
    )
    with pytest.raises(ValueError, match=r"battery_wh=.*finite endurance"):
        DroneSpec(empty_mass_kg=1.0, rotor=weak, battery_wh=5e304)
    assert math.isfinite(
        DroneSpec(empty_mass_kg=1.0, rotor=weak, battery_wh=1e6).hover_endurance_s(1.0)
    )
