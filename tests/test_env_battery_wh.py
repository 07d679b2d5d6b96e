"""The env's action mask under a battery in Wh: no masked-valid episode overdraws it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agri_gym import DroneSpec, Field, score_tour
from agri_gym.energy_costs import sorties_energy_j
from agri_gym.env import AgriSprayEnv

T40 = DroneSpec.preset("t40")
ART = "S.......\n..#.....\n........\n.##.....\n........"
MOTIONS = ("stop-and-turn", "paper")


def _field(motion: str, battery_wh: float, tank_l: float | None = 40.0) -> Field:
    drone = dataclasses.replace(T40, motion=motion, battery_wh=battery_wh, tank_l=tank_l)
    return Field.from_ascii(ART, cell_width_m=11.0).with_drone(drone).with_dose(150.0)


def _battery_wh(motion: str) -> float:
    """A battery that binds: 1.6 times the costliest single-cell sortie of the field."""
    field = _field(motion, 1e6)
    one = sorties_energy_j(field, [[int(c)] for c in field.targets if c != field.start])
    return 1.6 * float(one.max()) / 3600.0


def _episode(env: AgriSprayEnv, seed: int, home_p: float) -> tuple[int, ...]:
    """A random policy over the masked-valid actions (home with chance ``home_p``)."""
    rng = np.random.default_rng(seed)
    _, info = env.reset(seed=seed)
    home = env.cell_to_action(env.field.start)
    for _ in range(10_000):
        valid = np.flatnonzero(info["action_mask"])
        assert valid.size, "the mask left no valid action"
        targets = valid[valid != home]
        if targets.size and (home not in valid or rng.random() >= home_p):
            action = int(rng.choice(targets))
        else:
            action = home
        _, _, terminated, truncated, info = env.step(action)
        assert not info["invalid_action"]
        if terminated or truncated:
            break
    return env.tour


@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("tank_l", [40.0, None])
def test_masked_episodes_stay_within_the_battery(motion: str, tank_l: float | None) -> None:
    battery = _battery_wh(motion)
    field = _field(motion, battery, tank_l)
    most = 0.0
    for seed in range(12):
        env = AgriSprayEnv(field)
        tour = _episode(env, seed, home_p=0.0 if seed % 2 else 0.15)
        score = score_tour(field, tour)
        assert score.valid, (seed, score.problems)
        assert max(score.sortie_energy_wh) <= battery * (1 + 1e-9)
        most = max(most, max(score.sortie_energy_wh) / battery)
        assert score.sorties >= 2
    # the battery binds: some sortie flew close to it
    assert most > 0.8


@pytest.mark.parametrize("motion", MOTIONS)
def test_a_target_masked_by_energy_only(motion: str) -> None:
    battery = _battery_wh(motion)
    field = _field(motion, battery, tank_l=None)  # no tank, no battery_s: energy alone binds
    assert field.drone.battery_s is None
    env = AgriSprayEnv(field)
    _, info = env.reset(seed=0)
    home = env.cell_to_action(field.start)
    found = False
    for _ in range(field.n_targets * 3):
        mask = info["action_mask"]
        uncovered = [int(c) for c in field.targets if c not in env.tour]
        masked = [c for c in uncovered if not mask[env.cell_to_action(c)]]
        if masked and mask[home]:
            # no tank and no time limit: only the energy masks it, and rightly
            last_home = max(i for i, c in enumerate(env.tour) if c == field.start)
            body = list(env.tour[last_home + 1 :])
            priced = sorties_energy_j(field, [[*body, masked[0]]])[0] / 3600.0
            assert priced > battery
            found = True
            break
        valid = [a for a in np.flatnonzero(mask) if a != home]
        _, _, terminated, _, info = env.step(int(valid[0]) if valid else home)
        if terminated:
            break
    assert found


def test_no_energy_check_without_battery_wh() -> None:
    # the same field without battery_wh and without a tank: one sortie covers it all
    field = _field("stop-and-turn", 1e6, tank_l=None)
    field = field.with_drone(dataclasses.replace(field.drone, battery_wh=None))
    tour = _episode(AgriSprayEnv(field), 0, home_p=0.0)
    score = score_tour(field, tour)
    assert score.valid, score.problems
    assert score.sorties == 1


@pytest.mark.parametrize("motion", MOTIONS)
def test_uneven_doses_stay_within_the_battery(motion: str) -> None:
    # per-cell doses, so the bounds' heaviest candidate differs from the others
    doses = np.random.default_rng(7).uniform(80.0, 300.0, (5, 8))
    base = Field.from_ascii(ART, cell_width_m=11.0).with_dose(doses)
    probe = base.with_drone(dataclasses.replace(T40, motion=motion, battery_wh=1e6))
    one = sorties_energy_j(probe, [[int(c)] for c in probe.targets if c != probe.start])
    battery = 1.5 * float(one.max()) / 3600.0
    field = base.with_drone(dataclasses.replace(T40, motion=motion, battery_wh=battery))
    for seed in range(8):
        tour = _episode(AgriSprayEnv(field), seed, home_p=0.1 if seed % 2 else 0.0)
        score = score_tour(field, tour)
        assert score.valid, (seed, score.problems)
        assert score.sorties >= 2
