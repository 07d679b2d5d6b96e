"""The env under the real physics: the physics observation, time and energy rewards, SOC."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import agri_gym
import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.env import PHYSICS_CHANNELS, AgriSprayEnv
from planners.missions.splitting import split

ART = "S.....\n..#...\n......\n.##..."
T40 = DroneSpec.preset("t40")
# a small tank, so that the 5 m cells of the test fields need several sorties
DRONES = {
    "paper": DroneSpec(),
    "paper-tank": DroneSpec(tank_l=0.15, battery_s=60.0, turnaround_s=7.0),
    "turns": DroneSpec(motion="stop-and-turn", speed_mps=6.0),
    "turns-tank": DroneSpec(motion="stop-and-turn", speed_mps=6.0, tank_l=0.15, turnaround_s=7.0),
    "t40-paper": dataclasses.replace(T40, motion="paper", tank_l=None, battery_wh=None),
    "t40-paper-tank": dataclasses.replace(T40, motion="paper", tank_l=4.0),
    "t40": dataclasses.replace(T40, tank_l=None, battery_wh=None),
    "t40-tank": dataclasses.replace(T40, tank_l=4.0),
}


def _field(name: str) -> Field:
    field = Field.from_ascii(ART, cell_width_m=11.0 if name.startswith("t40") else 5.0)
    return field.with_drone(DRONES[name]).with_dose(100.0 if name.startswith("t40") else 20.0)


def _tours(field: Field) -> list[tuple[int, ...]]:
    """Greedy's, serpentine's and a random valid one (split into sorties where limited)."""
    out = [tuple(planners.make(name).plan(field, seed=0).tour) for name in ("greedy", "serpentine")]
    rng = np.random.default_rng(3)
    others = [int(t) for t in field.targets if t != field.start]
    order = [field.start, *(int(c) for c in rng.permutation(others))]
    out.append(tuple(split(field, order)) if field.drone.limited else tuple(order))
    return out


@pytest.mark.parametrize("observation", ["canvas", "physics"])
@pytest.mark.parametrize("name", list(DRONES))
def test_return_is_minus_the_scorers_objective(name: str, observation: str) -> None:
    field = _field(name)
    rewards = ["time", "energy"] if field.drone.has_energy_model else ["time"]
    for tour in _tours(field):
        score = score_tour(field, tour)
        assert score.valid, score.problems
        for reward in rewards:
            env = AgriSprayEnv(field, observation=observation, reward=reward)
            got = agri_gym.replay(env, tour)
            want = score.mission_time_s if reward == "time" else score.energy_wh
            assert want is not None
            assert got == pytest.approx(-want, rel=1e-9, abs=1e-9), (name, reward, tour)


@pytest.mark.parametrize("name", ["turns-tank", "t40-tank"])
def test_a_random_policy_episode_scores_as_its_return(name: str) -> None:
    field = _field(name)
    for reward in ["time", "energy"] if field.drone.has_energy_model else ["time"]:
        env = AgriSprayEnv(field, observation="physics", reward=reward)
        _, info = env.reset(seed=0)
        rng = np.random.default_rng(5)
        total, done = 0.0, False
        while not done:
            action = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, r, term, trunc, info = env.step(action)
            total += float(r)
            done = term or trunc
        score = score_tour(field, env.tour)
        assert score.valid and score.sorties >= 2
        want = score.mission_time_s if reward == "time" else score.energy_wh
        assert total == pytest.approx(-want, rel=1e-9)  # type: ignore[operator]
        if reward == "energy":
            assert info["energy_wh"] == pytest.approx(score.energy_wh, rel=1e-9)


def test_physics_observation_shows_turns_station_and_sortie_state() -> None:
    field = _field("turns-tank")
    env = AgriSprayEnv(field, observation="physics")
    obs, info = env.reset(seed=0)
    assert obs.shape == (len(PHYSICS_CHANNELS), field.rows, field.cols)
    assert env.observation_space.contains(obs)
    ch = {name: k for k, name in enumerate(PHYSICS_CHANNELS)}
    assert obs[ch["station"], 0, 0] == 1.0 and obs[ch["station"]].sum() == 1.0
    dose, tank = field.target_dose_l[0], field.drone.tank_l
    assert obs[ch["at_rest"]].min() == 1.0  # the first sortie has sprayed the start already
    assert obs[ch["liquid_left"]].max() == pytest.approx(1.0 - dose / tank)
    assert (obs[ch["offered"]].ravel() == info["action_mask"]).all()
    obs, *_ = env.step(env.cell_to_action(1))  # east along row 0
    assert obs[ch["heading_x"], 0, 0] == 1.0 and obs[ch["heading_y"], 0, 0] == 0.0
    assert obs[ch["at_rest"]].max() == 0.0
    left = obs[ch["liquid_left"], 0, 0]
    assert 0.0 < left < 1.0
    assert left == pytest.approx(1.0 - 2 * dose / tank)
    # going on east extends the run; turning south costs a stop: the marginal channel says so
    m = obs[ch["marginal_time"]]
    assert m[0, 2] < m[1, 1]
    _, straight, *_ = env.step(env.cell_to_action(2))
    assert -straight == pytest.approx(m[0, 2] * env.layout.max_leg_s, rel=1e-6)
    # the station's action is offered once the sortie has sprayed a target
    assert obs[ch["offered"], 0, 0] == 1.0


def test_battery_soc_in_info_by_time_and_by_energy() -> None:
    field = _field("paper-tank")
    env = AgriSprayEnv(field)
    _, info = env.reset(seed=0)
    assert info["battery_soc"] == 1.0 and info["energy_wh"] is None
    _, r, *_, info = env.step(env.cell_to_action(1))
    assert info["battery_soc"] == pytest.approx(1.0 + float(r) / 60.0)
    field = _field("t40-tank")
    env = AgriSprayEnv(field, observation="physics")
    _, info = env.reset(seed=0)
    _, r, *_, info = env.step(env.cell_to_action(1))
    used = info["energy_wh"] / T40.battery_wh  # type: ignore[operator]
    assert 0.0 < used < 0.1 and info["battery_soc"] == pytest.approx(1.0 - used)
    # back at the station: a fresh battery, a full tank, at rest
    _, _, *_, info = env.step(env.cell_to_action(field.start))
    assert info["battery_soc"] == 1.0 and info["liquid_left"] == 1.0 and info["sorties"] == 2
    assert not info["action_mask"][env.cell_to_action(field.start)]  # pointless now


def test_default_behaviour_is_unchanged() -> None:
    field = Field.from_ascii(ART)
    env = gym.make("AgriSpray-v0", field=field)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6, field.rows, field.cols)
    assert info["battery_soc"] == 1.0 and info["liquid_left"] == 1.0
    assert env.unwrapped._flight is None  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["paper", "turns-tank", "t40-tank"])
def test_check_env_passes_for_the_physics_mode(name: str) -> None:
    check_env(AgriSprayEnv(_field(name), observation="physics"), skip_render_check=True)
    if DRONES[name].has_energy_model:
        check_env(
            AgriSprayEnv(_field(name), observation="physics", reward="energy"),
            skip_render_check=True,
        )


def test_bad_reward_arguments() -> None:
    with pytest.raises(ValueError, match="reward must be one of"):
        AgriSprayEnv(Field.from_ascii(ART), reward="fuel")
    with pytest.raises(ValueError, match="needs a drone with a power model"):
        AgriSprayEnv(Field.from_ascii(ART), reward="energy")
    with pytest.raises(ValueError, match="observation must be one of"):
        AgriSprayEnv(Field.from_ascii(ART), observation="physic")


def test_energy_penalty_is_in_watt_hours() -> None:
    field = _field("t40-tank")
    env = AgriSprayEnv(field, reward="energy", invalid_action_penalty_s=10.0)
    env.reset(seed=0)
    _, r, *_, info = env.step(env.cell_to_action(field.start))  # nothing to bring home
    assert info["invalid_action"]
    full = T40.empty_mass_kg + 4.0  # type: ignore[operator]
    assert -float(r) == pytest.approx(10.0 * float(T40.power_w(0.0, full)) / 3600.0)
    assert math.isfinite(float(r))


@pytest.mark.parametrize("name", ["turns-tank", "paper-tank"])
def test_the_physics_view_without_the_dense_matrix_is_the_dense_views(name: str) -> None:
    # past the dense limit the leg row to every target is computed once a position and read by
    # the observation and the sortie mask: a row kept from an earlier position would show here
    field = _field(name)
    dense = AgriSprayEnv(field, observation="physics")
    rows = AgriSprayEnv(field, observation="physics", dense_limit=0)
    rng = np.random.default_rng(3)
    dense.reset()
    rows.reset()
    while dense.action_masks().any():
        np.testing.assert_array_equal(dense.action_masks(), rows.action_masks())
        # in seconds: the observation divides by the layout's longest leg, which without the
        # matrix is an upper bound of it
        a, b = dense.state, rows.state
        assert a.marginal_s is not None and b.marginal_s is not None
        np.testing.assert_allclose(a.marginal_s, b.marginal_s, rtol=1e-9, atol=1e-12)
        if name == "paper-tank":  # at constant speed a target's marginal time is its leg's
            todo = np.flatnonzero(b.uncovered)
            legs = rows.layout.leg_times_s(b.position, todo)
            np.testing.assert_allclose(b.marginal_s[todo], legs, rtol=1e-12)
        action = int(rng.choice(np.flatnonzero(dense.action_masks())))
        _, _, done, _, info_a = dense.step(action)
        _, _, _, _, info_b = rows.step(action)
        assert info_a["mission_time_s"] == pytest.approx(info_b["mission_time_s"], rel=1e-12)
        if done:
            break
    assert dense.tour == rows.tour and len(dense.tour) > field.n_targets
