"""The env's step is bit-for-bit what it was: fixed-seed random episodes hashed step by step.

Every observation, mask, reward, termination flag and info value of each step (and of each
reset) goes into one SHA-256; the expected digests were recorded from the code before the
step was made faster (main at 4743e99), so any change of any value, however small, fails here.
A digest changes legitimately only when the env's documented behaviour changes: then record
the new one (``print(_digest(...))``) and say why in the commit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Any

import numpy as np
import pytest

from agri_gym import DroneSpec, Field
from agri_gym.env import AgriSprayEnv
from agri_gym.env.state import TourView
from agri_gym.generators import realistic_field, scale_suite


def _feed(h: Any, value: Any) -> None:
    """Hash ``value`` exactly: arrays by dtype, shape and bytes, floats by their hex."""
    if isinstance(value, np.ndarray):
        h.update(f"a{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        h.update(b"d")
        for key in sorted(value):
            h.update(key.encode())
            _feed(h, value[key])
    elif isinstance(value, TourView):
        # append-only: its length and last cell tell it apart (hashing it whole is quadratic)
        h.update(f"v{len(value)}".encode())
        _feed(h, value[-1])
    elif isinstance(value, (tuple, list)):
        h.update(f"t{len(value)}".encode())
        for item in value:
            _feed(h, item)
    elif isinstance(value, Field):
        h.update(f"F{value.name}".encode())  # the env's own field, not a value it computed
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"T" if value else b"N")
    elif isinstance(value, (int, np.integer)):
        h.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.floating)):
        h.update(f"f{float(value).hex()}".encode())
    elif value is None:
        h.update(b"0")
    else:
        raise TypeError(f"cannot hash a {type(value).__name__}")


def _digest(env: AgriSprayEnv, seeds: tuple[int, ...], steps: int, local: int = 0) -> str:
    """Random episodes: masked uniform (or within ``local`` cells), every 17th action invalid."""
    h = hashlib.sha256()
    h_, w_ = env.canvas
    bad = (1.5, None, -1, h_ * w_, np.int64(0))
    for seed in seeds:
        rng = np.random.default_rng(seed)
        obs, info = env.reset(seed=seed)
        _feed(h, (obs, info))
        for i in range(steps):
            mask = info["action_mask"]
            valid = np.flatnonzero(mask)
            action: Any
            if i % 17 == 16:
                action = bad[(i // 17) % len(bad)]  # covered start, padding, not an int
            elif local and valid.size:
                r, c = divmod(int(env.cell_to_action(info["tour"][-1])), w_)
                rr, cc = np.divmod(valid, w_)
                near = valid[(np.abs(rr - r) <= local) & (np.abs(cc - c) <= local)]
                pool = near if near.size else valid
                action = int(pool[int(rng.integers(pool.size))])
            else:
                action = int(valid[int(rng.integers(valid.size))])
            obs, reward, terminated, truncated, info = env.step(action)
            _feed(h, (obs, reward, terminated, truncated, info))
            _feed(h, env.action_masks())
            if terminated or truncated:
                obs, info = env.reset()
                _feed(h, (obs, info))
    return h.hexdigest()


@pytest.fixture(scope="module")
def irregular_100() -> Field:
    return scale_suite((100,))[1]


def _limited_field() -> Field:
    """A 24x24 irregular field with a tank and a battery (the paper's motion: fast to step)."""
    field = realistic_field(np.random.default_rng(7), 24, 24, name="limited-24")
    drone = DroneSpec(5.0, tank_l=2.0, battery_s=900.0)
    return field.with_drone(drone)


def _energy_field() -> Field:
    """The T40 with a tank and a binding battery in Wh, on a field with obstacles."""
    t40 = DroneSpec.preset("t40")
    drone = dataclasses.replace(t40, motion="stop-and-turn", battery_wh=60.0, tank_l=40.0)
    art = "S.......\n..#.....\n........\n.##.....\n........"
    return Field.from_ascii(art, cell_width_m=11.0).with_drone(drone).with_dose(150.0)


EXPECTED = {
    "irr100-window-uniform": "80b7282e5597fb0d5898b41d9ca0ac682bb6ea3c6c5196beda777b751285e5c9",
    "irr100-window-local": "b4ea6830be91588dc35dc1ded6c7ec29bc8aeabb4529a12c31820ee4a46150da",
    "limited-window": "b78ddce9a727deade864ddbdd5abaf89ee8f79691d4c89847f3c8894a245c016",
    "limited-physics": "1281a572b9320be6ee1ae7ad72bb0b3a456e220602d47fbe09ba794ca2f7ec8c",
    "limited-canvas": "8037973db8b2517ea54442ecfe261acd8ef5a612580bc39488be4e960910493c",
    "energy-physics": "552886e5a0e8c68ad696391916ddcf64c2256b0293d37a6ad17ecccbaf0a1f7d",
    "energy-window": "e7d01145f58068263f2ab8b7632559c8cba0f228f5477ffee478972e722d4f9e",
    "paper-6x6": "d4c91b44a02713bbcc0f0788e95b7b40b60c27ba438b28c3361010f94ec5dec4",
}


@pytest.mark.parametrize("local", [0, 7])
def test_irregular_100_window_replays_bit_for_bit(irregular_100: Field, local: int) -> None:
    env = AgriSprayEnv(irregular_100, observation="window")
    key = f"irr100-window-{'local' if local else 'uniform'}"
    assert _digest(env, (0, 1), 1200, local) == EXPECTED[key]


@pytest.mark.parametrize("observation", ["window", "physics", "canvas"])
def test_limited_field_replays_bit_for_bit(observation: str) -> None:
    env = AgriSprayEnv(_limited_field(), observation=observation, window=7)
    assert _digest(env, (3, 4), 400) == EXPECTED[f"limited-{observation}"]


@pytest.mark.parametrize("observation", ["physics", "window"])
def test_energy_field_replays_bit_for_bit(observation: str) -> None:
    env = AgriSprayEnv(_energy_field(), observation=observation, reward="energy", window=5)
    assert _digest(env, (5, 6), 300) == EXPECTED[f"energy-{observation}"]


def test_paper_6x6_replays_bit_for_bit() -> None:
    env = AgriSprayEnv()
    assert _digest(env, (8, 9), 400) == EXPECTED["paper-6x6"]


def test_the_digest_sees_one_bit() -> None:
    a, b = hashlib.sha256(), hashlib.sha256()
    _feed(a, {"x": np.float32(1.0), "y": (1.0,)})
    _feed(b, {"x": np.float32(1.0), "y": (math.nextafter(1.0, 2.0),)})
    assert a.hexdigest() != b.hexdigest()


def test_position_leg_distance_is_the_cell_leg(irregular_100: Field) -> None:
    rng = np.random.default_rng(11)
    targets = np.asarray(irregular_100.targets)
    pairs = rng.integers(0, targets.size, (200, 2))
    batched = irregular_100.leg_distances_m(targets[pairs[:, 0]], targets[pairs[:, 1]])
    for (pa, pb), want in zip(pairs.tolist(), batched.tolist(), strict=True):
        assert irregular_100.position_leg_distance_m(pa, pb) == want
        assert irregular_100.leg_distance_m(int(targets[pa]), int(targets[pb])) == want
    with pytest.raises(ValueError, match="must both be targets"):
        irregular_100.leg_distance_m(-1, int(targets[0]))
