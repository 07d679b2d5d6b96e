"""The spraying UAV: speed, motion model, tank, battery, power and time at the station.

A :class:`DroneSpec` is a frozen dataclass, so ``dataclasses.replace(spec, tank_l=40)`` gives
another drone. Every field is checked on construction (:mod:`agri_gym.checks`).
:meth:`DroneSpec.preset` gives the paper's drone and a DJI Agras T40-like one with a power model
(:mod:`agri_gym.rotor`), whose battery is then a budget in watt-hours (:mod:`agri_gym.energy`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agri_gym.checks import check_non_negative_float, check_positive_float, describe
from agri_gym.rotor import RotorModel

__all__ = ["MOTION_MODELS", "PRESETS", "DroneSpec", "t40_rotor"]

#: The motion models of :mod:`agri_gym.motion`.
MOTION_MODELS = ("paper", "stop-and-turn")


@dataclass(frozen=True)
class DroneSpec:
    """The spraying UAV. Defaults are the paper's (5 m/s, distance / speed).

    Attributes:
        speed_mps: cruise speed in metres per second (the paper's 5.0 m/s).
        motion: how a path turns into flight time (:mod:`agri_gym.motion`): ``"paper"``
            (distance / speed, no cost for turning) or ``"stop-and-turn"`` (the UAV stops at
            every change of heading and flies each straight run rest to rest).
        accel_mps2: acceleration and braking in m/s^2 (stop-and-turn only).
        jerk_mps3: an optional jerk limit in m/s^3 (S-curve profile; stop-and-turn only).
        tank_l: pesticide tank in litres; ``None`` is unlimited (one open path, as the paper).
        battery_s: flight time one battery gives, in seconds, under the motion model;
            ``None`` is unlimited.
        turnaround_s: seconds on the ground at the station to refill and swap the battery.
        swath_m: the spray width in metres; ``None`` is the field's cell width (one lane a row
            of cells). Missions of real fields space and clip their passes by it.
        empty_mass_kg: airframe and battery, no liquid (the power model's mass with an empty
            tank); ``None``: no energy model.
        liquid_density_kg_l: the sprayed liquid's density (1.0 kg/L, water).
        battery_wh: usable energy of one battery in watt-hours, a per-sortie limit like
            ``battery_s`` (inclusive, the same relative tolerance); needs ``rotor`` and
            ``empty_mass_kg``. ``None`` is unlimited.
        rotor: the power model (:class:`agri_gym.rotor.RotorModel`); ``None``: none.
        max_takeoff_kg: the heaviest take-off the drone may make (tank full); a tank heavier
            than that is refused. ``None``: no limit.
    """

    speed_mps: float = 5.0
    motion: str = "paper"
    accel_mps2: float = 2.5
    jerk_mps3: float | None = None
    tank_l: float | None = None
    battery_s: float | None = None
    turnaround_s: float = 90.0
    swath_m: float | None = None
    empty_mass_kg: float | None = None
    liquid_density_kg_l: float = 1.0
    battery_wh: float | None = None
    rotor: RotorModel | None = None
    max_takeoff_kg: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_mps", check_positive_float(self.speed_mps, "speed_mps"))
        if not isinstance(self.motion, str) or self.motion not in MOTION_MODELS:
            raise ValueError(f"motion must be one of {MOTION_MODELS}, got {describe(self.motion)}")
        object.__setattr__(self, "accel_mps2", check_positive_float(self.accel_mps2, "accel_mps2"))
        for name in ("jerk_mps3", "tank_l", "battery_s", "swath_m"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_positive_float(value, name))
        turnaround = check_non_negative_float(self.turnaround_s, "turnaround_s")
        object.__setattr__(self, "turnaround_s", turnaround)
        self._check_energy_fields()

    def _check_energy_fields(self) -> None:
        for name in ("empty_mass_kg", "battery_wh", "max_takeoff_kg"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_positive_float(value, name))
        density = check_positive_float(self.liquid_density_kg_l, "liquid_density_kg_l")
        object.__setattr__(self, "liquid_density_kg_l", density)
        if self.rotor is not None and not isinstance(self.rotor, RotorModel):
            raise ValueError(f"rotor must be a RotorModel, got {type(self.rotor).__name__}")
        if self.battery_wh is not None and not self.has_energy_model:
            raise ValueError("battery_wh needs a power model: set rotor and empty_mass_kg")
        if self.empty_mass_kg is None:
            return
        full = self.empty_mass_kg + (self.tank_l or 0.0) * self.liquid_density_kg_l
        if self.max_takeoff_kg is not None and full > self.max_takeoff_kg * (1 + 1e-9):
            tank = "an empty tank" if self.tank_l is None else f"a full {self.tank_l:g} L tank"
            raise ValueError(
                f"{tank} makes {full:g} kg, over the drone's maximum take-off mass of "
                f"{self.max_takeoff_kg:g} kg"
            )
        if self.rotor is not None:
            self._check_power(self.rotor, self.empty_mass_kg, full)

    def _check_power(self, rotor: RotorModel, empty_kg: float, full_kg: float) -> None:
        """The power model gives a finite, positive power over the drone's speeds and masses."""
        if not np.isfinite(full_kg):
            raise ValueError(
                f"empty_mass_kg + tank_l * liquid_density_kg_l is {full_kg:g} kg: not a finite mass"
            )
        speeds = np.array([0.0, self.speed_mps, 0.0, self.speed_mps])
        masses = np.array([empty_kg, empty_kg, full_kg, full_kg])
        with np.errstate(all="ignore"):
            power = rotor.power_w(speeds, masses)
        bad = np.flatnonzero(~(np.isfinite(power) & (power > 0)))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"the power model (rotor) gives {power[k]:g} W at {speeds[k]:g} m/s and "
                f"{masses[k]:g} kg: rotor, empty_mass_kg, tank_l and speed_mps must give a "
                "finite, positive power"
            )
        if self.battery_wh is not None:
            # the battery in joules over the least power: a finite endurance (the deep fuzz
            # run's finding: 5e304 Wh overflowed to an infinite hover time)
            with np.errstate(all="ignore"):
                endurance = self.battery_wh * 3600.0 / float(power.min())
            if not np.isfinite(endurance):
                raise ValueError(
                    f"battery_wh={self.battery_wh:g} gives an endless flight at "
                    f"{float(power.min()):g} W: battery_wh must give a finite endurance"
                )

    @property
    def limited(self) -> bool:
        """Whether the tank or the battery binds (missions of sorties that end at the station)."""
        return self.tank_l is not None or self.battery_s is not None or self.battery_wh is not None

    @property
    def has_energy_model(self) -> bool:
        """Whether energy is modelled (a rotor power model and an empty mass)."""
        return self.rotor is not None and self.empty_mass_kg is not None

    def power_w(self, speed_mps: float | np.ndarray, mass_kg: float | np.ndarray) -> np.ndarray:
        """Electrical power at ``speed_mps`` and ``mass_kg`` (:class:`~agri_gym.rotor.RotorModel`).

        Raises:
            ValueError: no power model, or a negative or NaN speed or mass.
        """
        if self.rotor is None:
            raise ValueError("this drone has no power model (DroneSpec.rotor)")
        v = np.asarray(speed_mps, dtype=float)
        m = np.asarray(mass_kg, dtype=float)
        if not (np.isfinite(v).all() and (v >= 0).all()):
            raise ValueError(f"speed_mps must be finite and >= 0, got {speed_mps!r}")
        if not (np.isfinite(m).all() and (m > 0).all()):
            raise ValueError(f"mass_kg must be finite and > 0, got {mass_kg!r}")
        return self.rotor.power_w(v, m)

    def hover_endurance_s(self, mass_kg: float) -> float:
        """How long one battery hovers the drone at ``mass_kg`` (``battery_wh`` / hover power)."""
        if self.battery_wh is None:
            raise ValueError("this drone has no battery in watt-hours (DroneSpec.battery_wh)")
        return float(self.battery_wh * 3600.0 / float(self.power_w(0.0, mass_kg)))

    @classmethod
    def preset(cls, name: str) -> DroneSpec:
        """A named drone: ``"paper"`` (the default drone) or ``"t40"`` (see :data:`PRESETS`).

        Raises:
            ValueError: an unknown name.
        """
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"unknown drone preset {name!r}; known: {', '.join(PRESETS)}")
        return cls(**PRESETS[name])  # type: ignore[arg-type]


def t40_rotor() -> RotorModel:
    """The power model of a DJI Agras T40-like drone, fitted to its published hover times.

    DJI's specifications (https://www.dji.com/support/product/t40): 50 kg with the battery and
    an empty tank, 90 kg maximum take-off for spraying, hovering 18 min at 50 kg and 7 min at
    90 kg on its 30,000 mAh, 52.22 V battery (1,566.6 Wh, of which 90 % usable: 1,409.9 Wh);
    eight 54-inch rotors in four coaxial pairs (disc area 4 x 1.478 m^2). Hover power is
    therefore 4,700 W at 50 kg and 12,085 W at 90 kg. The blade-profile power is Zeng's
    formula ``(delta / 8) rho s A (Omega R)^3`` with ``delta = 0.012``, solidity 0.08, all eight
    discs (11.82 m^2) and a 70 m/s tip speed: 596 W; the induced power at 50 kg is the rest,
    4,104 W; and the exponent that meets 90 kg is ``ln(11,489 / 4,104) / ln 1.8 = 1.7515``.
    The flat-plate drag area (0.5 m^2) is an estimate from the body's frontal area.
    """
    p50 = 1409.94 * 3600.0 / (18 * 60.0)
    p90 = 1409.94 * 3600.0 / (7 * 60.0)
    profile = 0.012 / 8.0 * 1.225 * 0.08 * 8 * math.pi * (54 * 0.0254 / 2) ** 2 * 70.0**3
    return RotorModel(
        blade_profile_w=profile,
        induced_w=p50 - profile,
        mass_ref_kg=50.0,
        exponent=math.log((p90 - profile) / (p50 - profile)) / math.log(90.0 / 50.0),
        tip_speed_mps=70.0,
        disc_area_m2=4 * math.pi * (54 * 0.0254 / 2) ** 2,
        drag_area_m2=0.5,
    )


#: The named drones of :meth:`DroneSpec.preset`: the paper's (today's default) and a DJI Agras
#: T40-like one (40 L tank, 11 m swath at its 7 m/s working speed, stop-and-turn flight, the
#: usable battery energy and the power model of :func:`t40_rotor`, 90 kg maximum take-off).
PRESETS: dict[str, dict[str, object]] = {
    "paper": {},
    "t40": {
        "speed_mps": 7.0,
        "motion": "stop-and-turn",
        "accel_mps2": 2.5,
        "tank_l": 40.0,
        "swath_m": 11.0,
        "empty_mass_kg": 50.0,
        "battery_wh": 1409.94,
        "rotor": t40_rotor(),
        "max_takeoff_kg": 90.0,
        "turnaround_s": 90.0,
    },
}
