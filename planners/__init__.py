"""Planners: every solver behind one interface, ``planners.make(name, **params)``.

Planner modules are imported only when asked for, so ``import planners`` stays fast and heavy
optional dependencies (amplify, torch, stable-baselines3, pygad, ortools, elkai, fast_tsp) load
lazily.
"""

from __future__ import annotations

import importlib
from typing import Any

from planners.base import Planner, PlanResult, Stopwatch

__all__ = ["PlanResult", "Planner", "Stopwatch", "available", "engine_client", "make"]

# name -> "module:factory". The factory takes the params as keyword arguments.
_REGISTRY: dict[str, str] = {
    "qubo": "planners.qubo:QuboPlanner",
    "sa": "planners.sa:SAPlanner",
    "ga": "planners.ga:GAPlanner",
    "rl": "planners.rl:RLPlanner",
    "serpentine": "planners.reference:SerpentinePlanner",
    "greedy": "planners.reference:GreedyPlanner",
    "exact": "planners.reference:ExactPlanner",
    "lkh": "planners.reference:LKHPlanner",
    "fast-tsp": "planners.reference:FastTSPPlanner",
    "ortools": "planners.reference:ORToolsPlanner",
    "pyvrp": "planners.pyvrp_planner:PyVRPPlanner",
}


def available() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_REGISTRY)


def make(name: str, **params: Any) -> Planner:
    """Build a planner by registry name, e.g. ``make("qubo", backend="local")``."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown planner {name!r}; available: {', '.join(available())}")
    module_name, factory_name = _REGISTRY[name].split(":")
    factory = getattr(importlib.import_module(module_name), factory_name)
    planner: Planner = factory(**params)
    from planners.limits import with_limits

    # tank and battery: planners that plan one open path get route-first, split-second
    return with_limits(planner)


def engine_client(**params: Any) -> Any:
    """The local annealing engine as an Amplify custom client (see :mod:`planners.engine`)."""
    from planners.engine import engine_client as _engine_client

    return _engine_client(**params)
