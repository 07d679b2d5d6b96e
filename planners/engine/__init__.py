"""The local parallel annealing engine: a general QUBO solver, also as an Amplify custom client.

Two ways in:

* ``engine_client(time_limit_s=..., seed=..., num_replicas=..., device=...)`` gives an
  :class:`amplify.CustomClientProtocol` client, so ``amplify.solve(model, client)`` returns a normal
  Amplify result (feasibility judged by Amplify from the model's constraints);
* the numpy-level API: :func:`build_problem` (coefficients + one-hot groups) and
  :func:`anneal` -> :class:`EngineResult`.

Rooms: :mod:`~planners.engine.problem` (the QUBO and its one-hot structure),
:mod:`~planners.engine.packed` (flat arrays for the kernels), :mod:`~planners.engine.tempering`
(replica exchange), the numba kernels (``*_kernels.py``) and their driver
(:mod:`~planners.engine.cpu_driver`), the torch backend (:mod:`~planners.engine.gpu`),
:mod:`~planners.engine.anneal` (the entry point) and :mod:`~planners.engine.client` (Amplify).
The engine imports nothing else of ``planners``. torch and amplify load only when first used.
"""

from __future__ import annotations

import os
from typing import Any

# GNU OpenMP's default spin-then-sleep wait makes every numba parallel launch cost milliseconds
# on a loaded machine (measured 4-7 ms vs 4 us with passive waiting on the 2-core dev box). It
# is read once, when the OpenMP runtime starts, so set it before any kernel runs.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

from planners.engine.anneal import anneal
from planners.engine.client import EngineClient, problem_from_amplify
from planners.engine.cpu_driver import warmup
from planners.engine.problem import PermBlock, QuboProblem, build_problem, energies
from planners.engine.run import DEVICES, EngineResult, first_distinct, resolve_device

__all__ = [
    "DEVICES",
    "EngineClient",
    "EngineResult",
    "PermBlock",
    "QuboProblem",
    "anneal",
    "build_problem",
    "energies",
    "engine_client",
    "first_distinct",
    "problem_from_amplify",
    "resolve_device",
    "warmup",
]


def engine_client(**params: Any) -> EngineClient:
    """The engine as an Amplify custom client; see :class:`planners.engine.client.EngineClient`."""
    return EngineClient(**params)
