"""Reference ``fleet-ortools``: OR-Tools routing in its min-max mode (a global span cost).

K vehicles leave the depot (the station) and end anywhere (the way back is free); a time
dimension accumulates the travel time of :func:`agri_gym.costs.travel_time_matrix` (ms) and
``SetGlobalSpanCostCoefficient`` prices the longest route above the total, so the search
(path-cheapest-arc, then guided local search until the time limit) minimises the makespan.
The search runs in a child process (:mod:`planners.reference.child`) killed just past its time
limit (its first solution can take longer than the limit at 3,000+ targets); without routes by
then the planner falls back to the row-by-row sweep (``info["fallback"]``). The routes are
flown by :mod:`planners.fleet.native` (sorties, stagger, score).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

from planners.fleet.native import FleetSetup, NativeFleetPlanner
from planners.reference.child import Send, run_in_child

__all__ = ["ORToolsSpanPlanner"]

#: Seconds past its own time limit the solver's child process is given before it is killed.
CHILD_GRACE_S = 0.05
#: The span cost per ms of the longest route, against 1 per ms of the total.
SPAN_COEFFICIENT = 100


@dataclass
class ORToolsSpanPlanner(NativeFleetPlanner):
    """OR-Tools' min-max vehicle routing as a fleet reference."""

    name: ClassVar[str] = "fleet-ortools"

    def solve(self, setup: FleetSetup) -> tuple[list[list[int]], dict[str, Any]]:
        """The routes (module docstring)."""
        # ortools is an optional extra, kept out of import planners
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        n, k = setup.cost_ms.shape[0], setup.fleet.n_drones
        manager = pywrapcp.RoutingIndexManager(n, k, 0)
        routing = pywrapcp.RoutingModel(manager)
        cb = routing.RegisterTransitMatrix(setup.cost_ms.tolist())  # evaluated in C++
        routing.SetArcCostEvaluatorOfAllVehicles(cb)
        routing.AddDimension(cb, 0, 2**40, True, "time")
        routing.GetDimensionOrDie("time").SetGlobalSpanCostCoefficient(SPAN_COEFFICIENT)
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
        params.local_search_metaheuristic = (
            routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        )
        limit_ms = max(50, int(setup.search_s * 1000))
        params.time_limit.FromMilliseconds(limit_ms)
        deadline = time.perf_counter() + setup.search_s + CHILD_GRACE_S

        def work(send: Send) -> None:
            solution = routing.SolveWithParameters(params)
            if solution is None:
                return
            routes = []
            for v in range(k):
                idx, route = routing.Start(v), []
                while not routing.IsEnd(idx):
                    node = manager.IndexToNode(idx)
                    if node != 0:
                        route.append(node)
                    idx = solution.Value(routing.NextVar(idx))
                routes.append(route)
            send((routes, int(solution.ObjectiveValue())))

        with setup.watch.solver():
            outcome = run_in_child(work, deadline)
        info: dict[str, Any] = {
            "params": {"span_coefficient": SPAN_COEFFICIENT, "time_limit_ms": limit_ms},
            "in_child": outcome.in_child,
        }
        if outcome.error:
            info["error"] = outcome.error
        if outcome.latest is None:
            info["fallback"] = (
                "OR-Tools returned no routes within its "
                f"{setup.search_s:.2f} s{' (killed)' if outcome.killed else ''}"
            )
            return [], info
        routes, info["objective_ms"] = outcome.latest
        return routes, info
