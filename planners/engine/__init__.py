"""The local parallel annealing engine: a general QUBO solver, also as an Amplify custom client.

Two ways in:

* ``engine_client(time_limit_s=..., seed=..., num_replicas=..., device=...)`` gives an
  :class:`amplify.CustomClientProtocol` client, so ``amplify.solve(model, client)`` returns a normal
  Amplify result (feasibility judged by Amplify from the model's constraints);
* the numpy-level API: :func:`build_problem` (coefficients + one-hot groups) and
  :func:`anneal` -> :class:`EngineResult`.

Heavy pieces (numba kernels, torch, amplify) load only when first used.
"""

from __future__ import annotations

import os
from typing import Any

# GNU OpenMP's default spin-then-sleep wait makes every numba parallel launch cost milliseconds
# on a loaded machine (measured 4-7 ms vs 4 us with passive waiting on the 2-core dev box). It
# is read once, when the OpenMP runtime starts, so set it before any kernel runs.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

from planners.engine.anneal import DEVICES, EngineResult, anneal
from planners.engine.problem import PermBlock, QuboProblem, build_problem, energies

__all__ = [
    "DEVICES",
    "EngineResult",
    "PermBlock",
    "QuboProblem",
    "anneal",
    "build_problem",
    "energies",
    "engine_client",
    "warmup",
]


def engine_client(**params: Any) -> Any:
    """The engine as an Amplify custom client; see :class:`planners.engine.client.EngineClient`."""
    from planners.engine.client import EngineClient

    return EngineClient(**params)


def warmup(mode: str = "all") -> float:
    """Load or compile the numba kernels now (seconds taken); see ``cpu_driver.warmup``."""
    from planners.engine.cpu_driver import warmup as _warmup

    return _warmup(mode)
