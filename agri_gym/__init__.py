"""AgriSpray: UAV coverage-spraying path planning on grid-mapped fields.

``import agri_gym`` registers the Gymnasium environments:

* ``AgriSpray-v0``: one fixed field (default: the paper's 6x6 from the corner).
* ``AgriSprayRandom-v0``: a new random field (rectangle or irregular, up to 8x8) at every reset,
  on a fixed 8x8 canvas, for training policies that generalise.

The one scorer is :func:`score_tour`; every flight time in the project comes from it.
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

from agri_gym.field import CellKind, DroneSpec, Field
from agri_gym.tour import TourScore, lower_bound_s, score_tour, travel_time_matrix

__all__ = [
    "ENV_IDS",
    "CellKind",
    "DroneSpec",
    "Field",
    "TourScore",
    "lower_bound_s",
    "make_random_env",
    "replay",
    "score_tour",
    "travel_time_matrix",
]

__version__ = "0.1.0"

ENV_IDS = ("AgriSpray-v0", "AgriSprayRandom-v0")


def replay(env: Any, tour: Any, *, seed: int | None = None) -> float:
    """Step a tour through an AgriSpray env; returns the episode return (see env.replay)."""
    from agri_gym.env import replay as _replay

    return _replay(env, tour, seed=seed)


def make_random_env(
    canvas: tuple[int, int] = (8, 8), irregular_probability: float = 0.5, **kwargs: Any
) -> Any:
    """An AgriSprayEnv drawing a random field up to ``canvas`` at every reset."""
    from functools import partial

    from agri_gym.env import AgriSprayEnv
    from agri_gym.generators import random_field

    generator = partial(
        random_field,
        max_rows=canvas[0],
        max_cols=canvas[1],
        irregular_probability=irregular_probability,
    )
    first = random_field(
        __import__("numpy").random.default_rng(0), max_rows=canvas[0], max_cols=canvas[1]
    )
    return AgriSprayEnv(first, canvas=canvas, field_generator=generator, **kwargs)


if "AgriSpray-v0" not in registry:
    register(id="AgriSpray-v0", entry_point="agri_gym.env:AgriSprayEnv")
    register(id="AgriSprayRandom-v0", entry_point="agri_gym:make_random_env")
