import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

import agri_gym
from agri_gym import Field, replay, score_tour
from agri_gym.env import AgriSprayEnv
from agri_gym.generators import random_irregular_field


@pytest.mark.parametrize("env_id", agri_gym.ENV_IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", agri_gym.ENV_IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with pytest.warns(
        UserWarning
    ):  # SB3 notes the 6x8x8 float image is not a uint8 CnnPolicy image
        sb3_check_env(gym.make(env_id).unwrapped)


def test_default_is_the_paper_6x6():
    env = gym.make("AgriSpray-v0")
    base = env.unwrapped
    assert base.field == Field.rectangle(6, 6)
    assert env.action_space.n == 36
    assert env.observation_space.shape == (6, 6, 6)


def rollout(env, seed, steps=200):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [obs.copy()]
    for _ in range(steps):
        valid = np.flatnonzero(info["action_mask"])
        action = (
            int(rng.choice(valid)) if rng.random() < 0.9 else int(rng.integers(env.action_space.n))
        )
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append((obs.copy(), reward, terminated, truncated, info["tour"]))
        if terminated or truncated:
            obs, info = env.reset()
            trace.append(obs.copy())
    return trace


def _same(a, b):
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return all(_same(x, y) for x, y in zip(a, b, strict=True)) if isinstance(a, tuple) else a == b


@pytest.mark.parametrize("env_id", agri_gym.ENV_IDS)
def test_same_seed_same_trajectory(env_id):
    t1 = rollout(gym.make(env_id), seed=7)
    t2 = rollout(gym.make(env_id), seed=7)
    assert len(t1) == len(t2) and all(_same(a, b) for a, b in zip(t1, t2, strict=True))


def test_random_variant_draws_new_fields_per_reset():
    env = gym.make("AgriSprayRandom-v0")
    seen = set()
    env.reset(seed=3)
    seen.add(env.unwrapped.field)
    for _ in range(5):
        env.reset()
        seen.add(env.unwrapped.field)
    assert len(seen) > 1
    assert all(f.rows <= 8 and f.cols <= 8 for f in seen)


@pytest.mark.parametrize("env_id", agri_gym.ENV_IDS)
def test_pickle_round_trip(env_id):
    env = gym.make(env_id).unwrapped
    env.reset(seed=1)
    env.step(int(np.flatnonzero(env.action_masks())[0]))
    clone = pickle.loads(pickle.dumps(env))
    assert clone.tour == env.tour and clone.field == env.field
    a = int(np.flatnonzero(env.action_masks())[-1])
    r1 = env.step(a)
    r2 = clone.step(a)
    assert np.array_equal(r1[0], r2[0]) and r1[1] == r2[1]


def test_invalid_actions_do_not_move_and_cost_the_penalty(ring_field):
    env = AgriSprayEnv(ring_field, max_episode_steps=5)
    env.reset(seed=0)
    for bad in (0, 4):  # the start (covered) and the no-fly centre
        _, reward, _, truncated, info = env.step(bad)
        assert reward == -env.invalid_action_penalty_s and info["tour"] == (0,)
    assert info["invalid_actions"] == 2
    assert env.invalid_action_penalty_s == pytest.approx(
        float(agri_gym.travel_time_matrix(ring_field).max())
    )
    env.step(0), env.step(0)
    *_, truncated, info = env.step(0)
    assert truncated and info["invalid_actions"] == 5


def test_canvas_padding_is_invalid_and_marked():
    env = AgriSprayEnv(Field.rectangle(3, 3), canvas=(5, 5))
    obs, info = env.reset(seed=0)
    assert obs.shape == (6, 5, 5)
    assert obs[4].sum() == 9 and obs[4][:3, :3].all()
    assert not info["action_mask"].reshape(5, 5)[3:, :].any()
    _, reward, *_ = env.step(24)
    assert reward == -env.invalid_action_penalty_s
    _, reward, *_ = env.step(env.cell_to_action(4))  # cell (1,1) is canvas cell (1,1) = 6
    assert env.cell_to_action(4) == 6 and reward == pytest.approx(-np.sqrt(2))


def test_observation_channels(ring_field):
    env = AgriSprayEnv(ring_field)
    obs, _ = env.reset(seed=0)
    assert obs[2, 0, 0] == 1 and obs[2].sum() == 1  # the UAV on the start
    assert obs[1, 0, 0] == 1 and obs[0].sum() == 7
    assert obs[3, 1, 1] == 1 and obs[3].sum() == 1
    times = agri_gym.travel_time_matrix(ring_field)
    assert obs[5, 2, 2] == pytest.approx(times[0, -1] / times.max())
    assert obs.min() >= 0 and obs.max() <= 1


@st.composite
def field_and_tour(draw):
    rows, cols = draw(st.integers(2, 6)), draw(st.integers(2, 6))
    fld = random_irregular_field(np.random.default_rng(draw(st.integers(0, 2**31))), rows, cols)
    others = [int(c) for c in fld.targets if c != fld.start]
    return fld, (fld.start, *draw(st.permutations(others)))


@given(field_and_tour())
def test_replay_equals_score_and_mask_tracks_uncovered(case):
    fld, tour = case
    env = AgriSprayEnv(fld)
    _, info = env.reset(seed=0)
    total = 0.0
    for k, cell in enumerate(tour[1:], start=1):
        covered = set(tour[:k])
        expected = {int(c) for c in fld.targets} - covered
        assert {env.action_to_cell(a) for a in np.flatnonzero(info["action_mask"])} == expected
        assert np.array_equal(env.action_masks(), info["action_mask"])
        _, reward, terminated, truncated, info = env.step(env.cell_to_action(cell))
        total += reward
        assert terminated == (k == len(tour) - 1) and not truncated
    score = score_tour(fld, tour)
    assert total == pytest.approx(-score.flight_time_s, abs=1e-9)
    assert info["flight_time_s"] == pytest.approx(score.flight_time_s, abs=1e-9)
    assert info["tour"] == tour and info["coverage"] == 1.0
    assert replay(gym.make("AgriSpray-v0", field=fld), tour) == pytest.approx(
        -score.flight_time_s, abs=1e-9
    )


def test_replay_rejects_wrong_start(ring_field):
    with pytest.raises(ValueError, match="start"):
        replay(AgriSprayEnv(ring_field), [1, 0, 2])


@pytest.mark.parametrize("mode", ["rgb_array", "ansi"])
def test_render_modes(mode, ring_field):
    env = gym.make("AgriSpray-v0", field=ring_field, render_mode=mode)
    env.reset(seed=0)
    env.step(env.unwrapped.cell_to_action(1))
    frame = env.render()
    if mode == "rgb_array":
        assert frame.dtype == np.uint8 and frame.shape == (72, 72, 3)
        assert (frame == (200, 30, 30)).all(-1).any()  # the path is drawn
    else:
        assert frame.splitlines() == ["S@.", ".#.", "..."]


def test_human_render_mode_opens_a_window(ring_field, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = gym.make("AgriSpray-v0", field=ring_field, render_mode="human")
    env.reset(seed=0)
    env.step(1)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rows": 0}, "rows"),
        ({"speed": -1.0}, "speed"),
        ({"cell_width_m": float("nan")}, "cell_width_m"),
        ({"start": (9, 9)}, "outside"),
        ({"canvas": (2, 2)}, "canvas"),
        ({"canvas": (0, 6)}, "canvas"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"invalid_action_penalty_s": float("nan")}, "penalty"),
        ({"render_mode": "video"}, "render_mode"),
        ({"field": "6x6"}, "Field"),
    ],
)
def test_env_bad_kwargs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("AgriSpray-v0", **kwargs)


def test_out_of_space_actions_never_raise():
    env = AgriSprayEnv()
    env.reset(seed=0)
    _, reward, *_ = env.step(10_000)
    assert reward == -env.invalid_action_penalty_s
