"""AgriSpray: UAV coverage-spraying path planning on grid-mapped fields.

``import agri_gym`` registers the Gymnasium environments:

* ``AgriSpray-v0``: one fixed field (default: the paper's 6x6 from the corner).
* ``AgriSprayRandom-v0``: a new random field (rectangle or irregular) at every reset, on a fixed
  canvas (default 3x3 .. 8x8 on 8x8), for training policies that generalise; any size range
  with ``min_size`` / ``max_size`` or ``rows`` / ``cols`` (see :func:`make_random_env`).

Both take ``observation="window"`` for big fields (an egocentric window plus a global summary).

The one scorer is :func:`score_tour`; every flight time in the project comes from it. Planners
read the costs they optimise from :mod:`agri_gym.costs`. Real fields (boundary files in,
missions out) are in :mod:`agri_gym.geo`, which needs the ``geo`` extra and is never imported
here.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from agri_gym.bounds import fewest_sorties, lower_bound_s, mission_lower_bound_s
from agri_gym.costs import travel_time_matrix
from agri_gym.drone import DroneSpec
from agri_gym.env import AgriSprayEnv, EnvState, replay
from agri_gym.env.random_fields import make_random_env
from agri_gym.field import CellKind, Field
from agri_gym.fleet import FleetScore, FleetSpec, score_fleet
from agri_gym.sorties import SortiePlan, parse_sorties
from agri_gym.tour import TourScore, score_tour

__all__ = [
    "ENV_IDS",
    "AgriSprayEnv",
    "CellKind",
    "DroneSpec",
    "EnvState",
    "Field",
    "FleetScore",
    "FleetSpec",
    "SortiePlan",
    "TourScore",
    "fewest_sorties",
    "lower_bound_s",
    "make_random_env",
    "mission_lower_bound_s",
    "parse_sorties",
    "replay",
    "score_fleet",
    "score_tour",
    "travel_time_matrix",
]

__version__ = "0.3.9"

ENV_IDS = ("AgriSpray-v0", "AgriSprayRandom-v0")

if "AgriSpray-v0" not in registry:
    register(id="AgriSpray-v0", entry_point="agri_gym.env:AgriSprayEnv")
    register(id="AgriSprayRandom-v0", entry_point="agri_gym.env.random_fields:make_random_env")
