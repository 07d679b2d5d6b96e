"""Tank and battery for planners that plan one open path: route first, split second.

A planner that does not model sorties itself plans the visiting order on the same field with
the limits lifted (one open path), and :func:`planners.split` inserts the optimal returns to the
station for that order. ``planners.make`` wraps every planner that does not declare
``handles_limits = True``, so every planner handles limits and says how in
``info["limits"]``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from agri_gym import Field
from planners.base import Planner, PlanResult, check_time_limit

__all__ = ["RouteFirstSplitSecond", "with_limits"]

#: Part of the budget kept for the split (a linear pass, milliseconds at 10,000 targets).
SPLIT_RESERVE = 0.05


class RouteFirstSplitSecond:
    """Wraps a planner: open path on the unlimited field, then :func:`planners.split`."""

    handles_limits = True

    def __init__(self, inner: Planner) -> None:
        self.inner = inner
        self.name = inner.name

    def __getattr__(self, item: str) -> Any:
        return getattr(self.inner, item)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan ``field``; with a finite tank or battery, plan the order and split it."""
        if not isinstance(field, Field) or not field.drone.limited:
            return self.inner.plan(field, seed=seed, time_limit_s=time_limit_s)
        from planners.split import split

        t0 = time.perf_counter()
        limit = check_time_limit(time_limit_s, None)
        inner_limit = None if limit is None else limit * (1.0 - SPLIT_RESERVE)
        open_drone = dataclasses.replace(field.drone, tank_l=None, battery_s=None)
        result = self.inner.plan(field.with_drone(open_drone), seed=seed, time_limit_s=inner_limit)
        info: dict[str, Any] = dict(result.info)
        info["limits"] = "route first (the planner's open path), split second (planners.split)"
        tour: tuple[int, ...] = ()
        if result.tour:
            try:
                tour = split(field, result.tour)
            except ValueError as exc:
                info["feasible"] = False
                info["split_error"] = str(exc)
        else:
            info["feasible"] = False
        return PlanResult(
            tour, time.perf_counter() - t0, result.solver_time_s, result.planner, info
        )


def with_limits(planner: Planner) -> Planner:
    """``planner`` itself if it models sorties (``handles_limits``), else wrapped."""
    if getattr(planner, "handles_limits", False):
        return planner
    return RouteFirstSplitSecond(planner)
