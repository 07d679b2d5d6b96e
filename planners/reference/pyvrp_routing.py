"""Reference ``pyvrp``: PyVRP's hybrid genetic search on the sortie problem.

Each sortie is a vehicle leaving the station and coming back to it: capacity = the tank (dose
in microlitres), shift duration = the battery, fixed cost = the turnaround. Why not one vehicle
with *reload depots*: PyVRP's reloads limit the whole route's duration, not each sortie's, so
the battery could not be modelled per sortie. Two details of the mapping:

* PyVRP's depot carries no dose, but the start's own dose is sprayed in the first sortie: one
  vehicle of its own type has ``tank - start dose`` capacity, and its route is flown first
  (if it is unused, the route with the most spare tank goes first);
* PyVRP's fixed costs count one turnaround per sortie, one more than the mission has: a
  constant for a given number of sorties, and the number of sorties pays ``turnaround`` each,
  so the optimum is the same.

Costs are integer milliseconds of distance / speed: under stop-and-turn PyVRP still sees
distance / speed (it has no turn costs), and the tour is re-scored by the one scorer like every
planner's. Without tank and battery the tour is an open path (an end depot at zero distance
from every target). A route over the battery after rounding, or one the scorer refuses, is
replaced by :func:`planners.split` of PyVRP's visiting order (reported in ``info``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from agri_gym.checks import check_int, check_seed, check_time_limit
from agri_gym.costs import travel_time_matrix
from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL
from agri_gym.tour import score_tour
from planners.base import DENSE_BUDGET_SHARE, PlanResult, Stopwatch, dense_estimate_s
from planners.missions.splitting import battery_may_bind, split, split_time_s
from planners.reference.child import run_in_child
from planners.reference.common import greedy_order_sparse

__all__ = ["PyVRPPlanner"]

_MS = 1000.0  # integer costs in milliseconds
_UL = 1_000_000.0  # integer doses in microlitres


@dataclass
class PyVRPPlanner:
    """PyVRP (hybrid genetic search) within the time limit.

    Args:
        time_limit_s: default wall-clock budget of ``plan``.
        reserve_s: part of the budget kept for building the data and decoding.
        iterations: a work bound: one solve of at most this many iterations (PyVRP's
            ``MaxIterations``), the time limit still applying; the same seed then gives the
            same tour unless ``info["stopped_by"]`` is ``"time"``. ``None`` (default): solves
            in chunks until the time limit (each warm-started from the last best).
    """

    time_limit_s: float = 10.0
    reserve_s: float = 0.05
    iterations: int | None = None
    name: str = "pyvrp"
    handles_limits = True

    def __post_init__(self) -> None:
        check_time_limit(self.time_limit_s, None)
        reserve = self.reserve_s
        if (
            isinstance(reserve, bool)
            or not isinstance(reserve, (int, float))
            or not (math.isfinite(reserve) and reserve >= 0)
        ):
            raise ValueError(f"reserve_s must be a finite number >= 0, got {reserve!r}")
        if self.iterations is not None:
            self.iterations = check_int(self.iterations, "iterations", 1)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan a mission with PyVRP; see the module docstring for the mapping."""
        import pyvrp
        from pyvrp.stop import MaxIterations, MaxRuntime, MultipleCriteria

        if not isinstance(field, Field):
            raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
        seed = check_seed(seed)
        limit = check_time_limit(time_limit_s, self.time_limit_s) or self.time_limit_s
        watch = Stopwatch()
        drone = field.drone
        pos_start = int(field.target_position[field.start])
        estimate = dense_estimate_s(field)
        if estimate > DENSE_BUDGET_SHARE * limit:
            info: dict[str, Any] = {
                "limits": "none: PyVRP not started",
                "in_child": False,
                "params": {"time_limit_s": limit, "reserve_s": self.reserve_s, "cost_unit": "ms"},
            }
            why = (
                f"PyVRP not started: the dense matrix of {field.n_targets} targets would take "
                f"~{estimate:.0f} s of the {limit:g} s budget"
            )
            return self._greedy(field, pos_start, info, watch, why)
        others = np.array([p for p in range(field.n_targets) if p != pos_start], dtype=np.int64)
        order_pos = np.concatenate([[pos_start], others])
        times = travel_time_matrix(field)[np.ix_(order_pos, order_pos)]
        n = len(order_pos)
        limited = drone.limited
        size = n if limited else n + 1
        cost = np.zeros((size, size), dtype=np.int64)
        cost[:n, :n] = np.rint(times * _MS).astype(np.int64)
        locations = [pyvrp.Location(float(k), 0.0) for k in range(size)]
        dose = field.target_dose_l
        clients = [
            pyvrp.Client(location=k, delivery=[round(dose[order_pos[k]] * _UL)])
            for k in range(1, n)
        ]
        if limited:
            depots = [pyvrp.Depot(location=0)]
            # the scorer's own tolerance, so a tank filled exactly (4 cells of 37.5 mL in 0.15 L,
            # 149,999.99... uL in floats) is not a microlitre short
            slack = 1.0 + LIMIT_RTOL
            tank = math.floor(drone.tank_l * _UL * slack) if drone.tank_l is not None else 2**40
            start_dose = round(dose[pos_start] * _UL)
            shift = (
                math.floor(drone.battery_s * _MS * slack) if drone.battery_s is not None else 2**62
            )
            fixed = round(drone.turnaround_s * _MS)
            vehicle_types = [
                pyvrp.VehicleType(
                    1, capacity=[max(0, tank - start_dose)], fixed_cost=fixed, shift_duration=shift
                ),
                pyvrp.VehicleType(
                    max(1, n - 1), capacity=[tank], fixed_cost=fixed, shift_duration=shift
                ),
            ]
        else:
            depots = [pyvrp.Depot(location=0), pyvrp.Depot(location=n)]
            vehicle_types = [pyvrp.VehicleType(1, capacity=[2**40], start_depot=0, end_depot=1)]
        data = pyvrp.ProblemData(
            locations,
            clients,
            depots,
            vehicle_types,
            [cost],  # type: ignore[list-item]
            [cost],  # type: ignore[list-item]
        )
        deadline = watch.started + limit - self.reserve_s - _repair_room_s(field, limited)
        run_seed = seed or 0

        def work(send: Any) -> None:
            # PyVRP checks MaxRuntime between iterations only, and builds its first population
            # before the first check (seconds at 2,000 clients): solve in short chunks, each
            # warm-started from the last best, and stream every feasible best to the parent,
            # which stops the child at the deadline
            best_so_far = None
            while True:
                left = deadline - time.perf_counter()
                if left <= 0.01:
                    return
                chunk = max(0.05, min(left, max(0.5, 0.25 * (limit - self.reserve_s))))
                stop: Any = MaxRuntime(chunk)
                if self.iterations is not None:  # one solve, bounded by work (and the clock)
                    stop = MultipleCriteria([MaxIterations(self.iterations), MaxRuntime(left)])
                result = pyvrp.solve(
                    data,
                    stop=stop,
                    seed=run_seed,
                    display=False,
                    initial_solution=best_so_far,
                )
                best_so_far = result.best
                if best_so_far.is_feasible():
                    send(
                        (
                            [
                                (
                                    int(r.vehicle_type()),
                                    [int(1 + a.idx) for a in r if a.is_client()],
                                )
                                for r in best_so_far.routes()
                            ],
                            int(best_so_far.distance_cost() + best_so_far.fixed_vehicle_cost()),
                            int(result.num_iterations),
                        )
                    )
                if self.iterations is not None:
                    return

        with watch.solver():
            outcome = run_in_child(work, deadline)
        info = {
            "feasible": outcome.latest is not None,
            "limits": "native: sorties as vehicles (capacity = tank, shift = battery)"
            if limited
            else "none (open path, end depot at zero distance)",
            "in_child": outcome.in_child,
            "solutions_received": outcome.sent,
            "params": {
                "time_limit_s": limit,
                "reserve_s": self.reserve_s,
                "iterations": self.iterations,
                "cost_unit": "ms",
            },
        }
        if outcome.in_process_reason:
            info["in_process_reason"] = outcome.in_process_reason
        if outcome.error:
            info["error"] = outcome.error
        if outcome.latest is None:
            return self._greedy(field, pos_start, info, watch, "PyVRP found nothing in time")
        raw_routes, cost_ms, iterations = outcome.latest
        info["pyvrp_cost_ms"] = cost_ms
        info["iterations_last_chunk"] = iterations
        info["stopped_by"] = (
            "iterations"
            if self.iterations is not None and iterations >= self.iterations
            else "time"
        )
        routes = [(vt, [int(order_pos[k]) for k in visits]) for vt, visits in raw_routes]
        tour = self._tour(field, routes, limited)
        if limited:
            tour, info = self._checked(field, tour, routes, info, watch.started + limit)
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _greedy(
        self, field: Field, pos_start: int, info: dict[str, Any], watch: Stopwatch, why: str
    ) -> PlanResult:
        """The labelled fallback: the greedy order on candidate lists, split into sorties."""
        with watch.solver():
            order = greedy_order_sparse(field, pos_start)
        cells = [int(field.targets[p]) for p in order]
        info["fallback"] = f"greedy order + planners.split ({why})"
        try:
            tour = split(field, cells) if field.drone.limited else tuple(cells)
            info["feasible"] = True
        except ValueError:
            tour = ()
            info["feasible"] = False
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    @staticmethod
    def _tour(field: Field, routes: list[tuple[int, list[int]]], limited: bool) -> tuple[int, ...]:
        targets = field.targets
        if not limited:
            body = routes[0][1] if routes else []
            return (field.start, *(int(targets[p]) for p in body))
        firsts = [r for r in routes if r[0] == 0]
        rest = [r for r in routes if r[0] != 0]
        if not firsts and rest:
            dose = field.target_dose_l
            rest.sort(key=lambda r: float(dose[r[1]].sum()))
            firsts, rest = [rest[0]], rest[1:]
        tour = [field.start]
        for _, visits in firsts + rest:
            tour.extend(int(targets[p]) for p in visits)
            tour.append(field.start)
        return tuple(tour)

    @staticmethod
    def _checked(
        field: Field,
        tour: tuple[int, ...],
        routes: list[tuple[int, list[int]]],
        info: dict[str, Any],
        deadline: float,
    ) -> tuple[tuple[int, ...], dict[str, Any]]:
        # the scorer decides validity; choosing between two tours with it is not reporting
        if score_tour(field, tour).valid:
            return tour, info
        order = [c for c in tour if c != field.start]
        try:
            # by the budget's end (past it the split falls back to a valid one, split_report)
            fixed = split(field, [field.start, *order], deadline=deadline)
        except ValueError:
            return (), {**info, "feasible": False}
        info = {**info, "repaired": "split of PyVRP's visiting order (rounding or start dose)"}
        return fixed, {**info, "feasible": score_tour(field, fixed).valid}


def _repair_room_s(field: Field, limited: bool) -> float:
    """Seconds kept from the search for the repair split where ``battery_wh`` may bind.

    PyVRP's shift is ``battery_s`` only, so its routes may be over a battery in Wh; their repair
    (:func:`planners.split`) then builds the sortie energies (:func:`split_time_s`), which ran
    past the budget before (PyVRP's time rows of the energy benchmark: 8.9-10.0 s at 8 s on the
    battery-bound fields). Nothing is kept where the battery cannot bind.
    """
    return split_time_s(field, "time") if limited and battery_may_bind(field) else 0.0
