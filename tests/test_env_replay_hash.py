"""The env's step is what it was: fixed-seed random episodes hashed step by step.

Every observation, mask, termination flag and integer of each step (and of each reset) goes
into one SHA-256, bit for bit; the float64 scalars (rewards, times, energies in the info) go
into two sums, compared to 1e-12 of their size: those come from libm and numpy's SIMD loops,
whose last bit may differ on another CPU (an AVX-512 machine takes other code paths for
``pow`` and ``exp``), and a recorded digest must hold on every machine the tests run on. The
expected values were recorded from the code before the step was made faster (main at
4743e99). They change legitimately only when the env's documented behaviour changes: then
record the new ones (``print(_digest(...))``) and say why in the commit.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import numpy as np
import pytest

from agri_gym import DroneSpec, Field
from agri_gym.env import AgriSprayEnv
from agri_gym.env.state import TourView
from agri_gym.generators import realistic_field, scale_suite


def _feed(h: Any, value: Any, floats: list[float]) -> None:
    """Hash ``value``: arrays by dtype, shape and bytes, float64 scalars into ``floats``."""
    if isinstance(value, np.ndarray):
        h.update(f"a{value.dtype.str}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, dict):
        h.update(b"d")
        for key in sorted(value):
            h.update(key.encode())
            _feed(h, value[key], floats)
    elif isinstance(value, TourView):
        # append-only: its length and last cell tell it apart (hashing it whole is quadratic)
        h.update(f"v{len(value)}".encode())
        _feed(h, value[-1], floats)
    elif isinstance(value, (tuple, list)):
        h.update(f"t{len(value)}".encode())
        for item in value:
            _feed(h, item, floats)
    elif isinstance(value, Field):
        h.update(f"F{value.name}".encode())  # the env's own field, not a value it computed
    elif isinstance(value, (bool, np.bool_)):
        h.update(b"T" if value else b"N")
    elif isinstance(value, (int, np.integer)):
        h.update(f"i{int(value)}".encode())
    elif isinstance(value, (float, np.float64)):
        h.update(b"f")
        floats.append(float(value))
    elif isinstance(value, np.floating):  # float32 and below: exact (a float64 ulp rarely moves it)
        h.update(f"f{value.dtype.str}{float(value).hex()}".encode())
    elif value is None:
        h.update(b"0")
    else:
        raise TypeError(f"cannot hash a {type(value).__name__}")


def _digest(
    env: AgriSprayEnv, seeds: tuple[int, ...], steps: int, local: int = 0
) -> tuple[str, int, float, float]:
    """Random episodes: masked uniform (or within ``local`` cells), every 17th action invalid.

    Returns the digest, the count of float64 scalars, their sum and a weighted sum (each
    weighted by its place, so a change that moves one value is seen whatever the others do).
    """
    h = hashlib.sha256()
    floats: list[float] = []
    h_, w_ = env.canvas
    bad = (1.5, None, -1, h_ * w_, np.int64(0))
    for seed in seeds:
        rng = np.random.default_rng(seed)
        obs, info = env.reset(seed=seed)
        _feed(h, (obs, info), floats)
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
            _feed(h, (obs, reward, terminated, truncated, info), floats)
            _feed(h, env.action_masks(), floats)
            if terminated or truncated:
                obs, info = env.reset()
                _feed(h, (obs, info), floats)
    values = np.asarray(floats)
    weights = 1.0 + np.arange(values.size) % 101
    return h.hexdigest(), values.size, float(values.sum()), float((values * weights).sum())


def _check(got: tuple[str, int, float, float], key: str) -> None:
    digest, count, total, weighted = EXPECTED[key]
    assert got[0] == digest and got[1] == count
    # an ulp here and there moves a sum by ~1e-16 of itself; any real change by far more
    assert got[2] == pytest.approx(total, rel=1e-12, abs=1e-12)
    assert got[3] == pytest.approx(weighted, rel=1e-12, abs=1e-12)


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
    "irr100-window-uniform": (
        "ffa505578976039f9f784f4b2b7f2f8f331f7f64da23b61f56f947b33a82f671",
        19214,
        140553646.9420767,
        7171125080.857512,
    ),
    "irr100-window-local": (
        "4064f31750886d643e62ba67dc10d4aa44e1fdd2a66a48fca4f89605860e51d5",
        19214,
        15937445.939087955,
        813163316.579683,
    ),
    "limited-window": (
        "45db6cf9c3123ca1f4aeb0c4e6caee2e332f5651c164df32157341e879ada4b5",
        6414,
        3901996.8922492974,
        198511717.80937377,
    ),
    "limited-physics": (
        "3d41e69e579b48b6e635d184c5df11b48656a14d8781814e160f73d3e6d7e212",
        6414,
        3901996.8922492974,
        198511717.80937377,
    ),
    "limited-canvas": (
        "a9ff617032d635559251db1a66f213e32b1c87ccb22969530df66572efb70000",
        6414,
        3901996.8922492974,
        198511717.80937377,
    ),
    "energy-physics": (
        "1a6f525123b7a98246ca1457e7caa7d913a04040eb5ba219f39699f3770b72de",
        5512,
        700790.6569955244,
        35967296.55014759,
    ),
    "energy-window": (
        "c53c8e26e7be53177193f37e677e184a0736101662de3127e434a214b316bdbb",
        5512,
        700790.6569955244,
        35967296.55014759,
    ),
    "paper-6x6": (
        "0978dbe37ff1f4c96f728701bc4b1575eb92c173c0e9a131a6fa35d7b004d03d",
        6554,
        93252.1496171885,
        4769621.194597783,
    ),
}


@pytest.mark.parametrize("local", [0, 7])
def test_irregular_100_window_replays_bit_for_bit(irregular_100: Field, local: int) -> None:
    env = AgriSprayEnv(irregular_100, observation="window")
    key = f"irr100-window-{'local' if local else 'uniform'}"
    _check(_digest(env, (0, 1), 1200, local), key)


@pytest.mark.parametrize("observation", ["window", "physics", "canvas"])
def test_limited_field_replays_bit_for_bit(observation: str) -> None:
    env = AgriSprayEnv(_limited_field(), observation=observation, window=7)
    _check(_digest(env, (3, 4), 400), f"limited-{observation}")


@pytest.mark.parametrize("observation", ["physics", "window"])
def test_energy_field_replays_bit_for_bit(observation: str) -> None:
    env = AgriSprayEnv(_energy_field(), observation=observation, reward="energy", window=5)
    _check(_digest(env, (5, 6), 300), f"energy-{observation}")


def test_paper_6x6_replays_bit_for_bit() -> None:
    env = AgriSprayEnv()
    _check(_digest(env, (8, 9), 400), "paper-6x6")


def test_the_digest_sees_one_bit() -> None:
    a, b = hashlib.sha256(), hashlib.sha256()
    _feed(a, {"x": np.float32(1.0), "y": (1.0,)}, [])
    _feed(b, {"x": np.nextafter(np.float32(1.0), np.float32(2.0)), "y": (1.0,)}, [])
    assert a.hexdigest() != b.hexdigest()
    floats: list[float] = []
    _feed(hashlib.sha256(), {"r": 2.5, "i": 3, "a": np.zeros(2)}, floats)
    assert floats == [2.5]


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
