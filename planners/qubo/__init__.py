"""The paper's method: the QUBO and the planner that solves it, one module per job.

:mod:`planners.qubo.formulation` holds the QUBO, :mod:`planners.qubo.planner` the planner;
every public name is importable from here too.
"""

from __future__ import annotations

from planners.qubo.formulation import (
    MAX_TARGETS,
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
    AmplifyCloudError,
    QuboPlanner,
)

__all__ = [
    "BACKENDS",
    "DEFAULT_TIME_LIMIT_S",
    "DIRECT_MAX_TARGETS",
    "MAX_TARGETS",
    "PENALTIES",
    "AmplifyCloudError",
    "Penalty",
    "PenaltyQubo",
    "QuboFormulation",
    "QuboPlanner",
    "assignment_from_tour",
    "build_formulation",
    "decode_assignment",
    "greedy_repair",
    "resolve_penalty",
    "select_tour",
]
