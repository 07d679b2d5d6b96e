"""Reference ``fleet-pyvrp``: PyVRP's hybrid genetic search, bisected on the longest route.

PyVRP minimises the total; the min-max fleet problem is reached by a bisection on the maximum
route duration ``B`` (``VehicleType.shift_duration``): K vehicles from the depot (the station)
to a free end depot, the travel times of :func:`agri_gym.costs.travel_time_matrix` (ms). The
first solve has no bound (its longest route is the first feasible ``B``); each next one bounds
the routes by the middle of ``[lo, B]`` and either finds a feasible solution (its longest route
is the new ``B``) or not (``lo`` rises). The budget is shared out evenly over :data:`STEPS`
solves (fewer when a solve overruns its share: PyVRP builds its first population before it
looks at the clock). The solves run in a child process (:mod:`planners.reference.child`) that
is killed at the search's deadline; the best routes it sent by then stand (none: the planner
falls back to the row-by-row sweep, ``info["fallback"]``). The routes are flown by
:mod:`planners.fleet.native` (sorties, stagger, score).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from planners.fleet.native import FleetSetup, NativeFleetPlanner
from planners.reference.child import Send, run_in_child

__all__ = ["PyVRPFleetPlanner"]

#: Solves the budget is shared over (the first unbounded, then the bisection's).
STEPS = 8


@dataclass
class PyVRPFleetPlanner(NativeFleetPlanner):
    """PyVRP with a bisection on the maximum route duration, as a fleet reference."""

    name: ClassVar[str] = "fleet-pyvrp"

    def solve(self, setup: FleetSetup) -> tuple[list[list[int]], dict[str, Any]]:
        """The routes (module docstring); none (a fallback) when no solve ends in time."""
        deadline = time.perf_counter() + setup.search_s

        def work(send: Send) -> None:
            _bisect(setup, deadline, send)

        with setup.watch.solver():
            outcome = run_in_child(work, deadline)
        info: dict[str, Any] = {"in_child": outcome.in_child, "solves_received": outcome.sent}
        if outcome.error:
            info["error"] = outcome.error
        if outcome.latest is None:
            info["fallback"] = (
                f"PyVRP found no routes within its {setup.search_s:.2f} s (its first population "
                "is built before it reads the clock)"
            )
            return [], info
        routes, found = outcome.latest
        info.update(found)
        info["stopped_by"] = "finished" if outcome.finished else "deadline (child killed)"
        return routes, info


def _bisect(setup: FleetSetup, deadline: float, send: Send) -> None:
    """The bisection (module docstring); ``send((routes, info))`` after every better solve."""
    # pyvrp is an optional extra, kept out of import planners
    import pyvrp
    from pyvrp.stop import MaxRuntime

    cost = setup.cost_ms
    n, k = cost.shape[0], setup.fleet.n_drones
    size = n + 1  # the end depot at index n: free from everywhere
    matrix = np.zeros((size, size), dtype=np.int64)
    matrix[:n, :n] = cost
    locations = [pyvrp.Location(float(i), 0.0) for i in range(size)]
    clients = [pyvrp.Client(location=i) for i in range(1, n)]
    depots = [pyvrp.Depot(location=0), pyvrp.Depot(location=n)]

    def data(bound: int | None) -> Any:
        shift = 2**62 if bound is None else bound
        vehicle = pyvrp.VehicleType(k, start_depot=0, end_depot=1, shift_duration=shift)
        return pyvrp.ProblemData(locations, clients, depots, [vehicle], [matrix], [matrix])

    def longest(solution: Any) -> int:
        return max(int(r.duration()) for r in solution.routes())

    def report(solution: Any) -> None:
        routes = [[int(1 + a.idx) for a in r if a.is_client()] for r in solution.routes()]
        send((routes, {"bisection_bounds_ms": list(steps), "longest_ms": hi, "lower_ms": lo}))

    chunk = max(0.01, deadline - time.perf_counter()) / STEPS
    lo = int(max(cost[0, 1:].max(initial=0), 1))  # the farthest target from the station
    best = pyvrp.solve(data(None), stop=MaxRuntime(chunk), seed=setup.seed, display=False).best
    hi, steps = longest(best), [longest(best)]
    report(best)
    for _ in range(STEPS - 1):
        if hi - lo <= 1 or time.perf_counter() + chunk > deadline:
            break
        mid = (lo + hi) // 2
        # no warm start: a solution keeps the data it was made with (its old bound)
        result = pyvrp.solve(data(mid), stop=MaxRuntime(chunk), seed=setup.seed, display=False)
        steps.append(mid)
        if result.best.is_feasible():
            best, hi = result.best, min(mid, longest(result.best))
            report(best)
        else:
            lo = mid
