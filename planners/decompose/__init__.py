"""Decomposition of big fields into small path QUBOs, solved by one Amplify client.

See :mod:`planners.decompose.core` for the design, :mod:`planners.decompose.subqubo` for the
sub-problems and the path-cost interface (pair costs plus an optional turn term over three
consecutive cells), :mod:`planners.decompose.solvers` for the sub-QUBO solvers.
"""

from __future__ import annotations

# The engine's import sets OMP_WAIT_POLICY=passive, which only counts if it happens before
# any numba kernel (the field geometry's included) starts OpenMP.
import planners.engine  # noqa: F401
from planners.decompose.core import DecomposeSettings, decompose, default_budget_s, make_settings
from planners.decompose.solvers import (
    AmplifySolver,
    BatchResult,
    DwaveSASolver,
    EngineSolver,
    SubSolver,
)
from planners.decompose.subqubo import PathCost, SubPath, TurnCost

__all__ = [
    "AmplifySolver",
    "BatchResult",
    "DecomposeSettings",
    "DwaveSASolver",
    "EngineSolver",
    "PathCost",
    "SubPath",
    "SubSolver",
    "TurnCost",
    "decompose",
    "default_budget_s",
    "make_settings",
]
