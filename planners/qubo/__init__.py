"""The paper's method: the QUBO and the planners that solve it, one module per job.

Rooms: :mod:`~planners.qubo.formulation` (the paper's QUBO), :mod:`~planners.qubo.direct` (it
solved whole by an Amplify client), :mod:`~planners.qubo.turns` (the stop-and-turn terms),
:mod:`~planners.qubo.sortie_model` (missions of sorties in one Amplify model),
:mod:`~planners.qubo.fleet_model` (K drones in one Amplify model), :mod:`~planners.qubo.slots`
(the permutation block both build),
:mod:`~planners.qubo.planner` (:class:`QuboPlanner`) and :mod:`~planners.qubo.sa` (the paper's
simulated-annealing baseline on the same QUBO, :class:`SAPlanner`). Every public name is
importable from here too.
"""

from __future__ import annotations

from planners.qubo.fleet_model import FLEET_MAX_TARGETS, FleetModel, build_fleet_model
from planners.qubo.formulation import (
    FORMULATION_MAX_TARGETS,
    PENALTIES,
    Penalty,
    PenaltyQubo,
    QuboFormulation,
    assignment_from_tour,
    build_formulation,
    decode_assignment,
    greedy_repair,
    resolve_penalty,
    select_tour,
)
from planners.qubo.planner import (
    BACKENDS,
    DEFAULT_TIME_LIMIT_S,
    DIRECT_MAX_TARGETS,
    QUBO_PAPER_PARAMS,
    AmplifyCloudError,
    QuboPlanner,
)
from planners.qubo.sa import SA_PAPER_PARAMS, SAPlanner, anneal_reads, default_beta_range
from planners.qubo.sortie_model import MISSION_MAX_TARGETS, build_mission_model
from planners.qubo.turns import TurnQubo, build_turn_qubo

__all__ = [
    "BACKENDS",
    "DEFAULT_TIME_LIMIT_S",
    "DIRECT_MAX_TARGETS",
    "FLEET_MAX_TARGETS",
    "FORMULATION_MAX_TARGETS",
    "MISSION_MAX_TARGETS",
    "PENALTIES",
    "QUBO_PAPER_PARAMS",
    "SA_PAPER_PARAMS",
    "AmplifyCloudError",
    "FleetModel",
    "Penalty",
    "PenaltyQubo",
    "QuboFormulation",
    "QuboPlanner",
    "SAPlanner",
    "TurnQubo",
    "anneal_reads",
    "assignment_from_tour",
    "build_fleet_model",
    "build_formulation",
    "build_mission_model",
    "build_turn_qubo",
    "decode_assignment",
    "default_beta_range",
    "greedy_repair",
    "resolve_penalty",
    "select_tour",
]
