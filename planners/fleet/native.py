"""What the fleet planners that route K drones natively share: the matrix, the checks, the result.

They (``fleet-mtsp`` here, the references ``fleet-ortools`` and ``fleet-pyvrp`` in
:mod:`planners.reference`) solve the min-max problem on the project's travel-time matrix
(:func:`agri_gym.costs.travel_time_matrix`, in integer milliseconds) with the station as the
depot and a free way home (open paths: a drone's route ends at its last target). Their routes
are then flown as the project flies any drone's targets: each cut into sorties by the optimal
split under tank and battery (route first, split second) and staggered conflict-free
(:func:`planners.fleet.plan_from_pieces`, without the project's own re-split), and re-scored by
:func:`agri_gym.score_fleet`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from agri_gym.checks import check_seed, check_time_budget
from agri_gym.costs import travel_time_matrix
from agri_gym.field import Field, check_field
from agri_gym.fleet import FleetSpec
from planners.base import (
    DENSE_BUDGET_SHARE,
    PlanResult,
    Stopwatch,
    default_budget_s,
    dense_estimate_s,
)
from planners.fleet.planner import (
    FleetPlan,
    check_fleet,
    fleet_plan_from_order,
    open_field,
    plan_from_pieces,
    stagger_reserve_s,
)
from planners.fleet.quick_split import (
    load_factor,
    pieces_estimate_s,
    quick_split,
    split_estimate_s,
    sweep_order,
)
from planners.fleet.split import check_drones

__all__ = [
    "MIN_SEARCH_SHARE",
    "MS",
    "SEARCH_SHARE",
    "FleetSetup",
    "NativeFleetPlanner",
    "fleet_result",
    "fleet_setup",
]

#: Integer costs: milliseconds.
MS = 1000.0
#: Share of the budget the solver gets (the split, the stagger and the scoring have the rest).
SEARCH_SHARE = 0.6
#: The least share of the budget the solver gets when the post-processing is estimated to
#: need more than what :data:`SEARCH_SHARE` leaves.
MIN_SEARCH_SHARE = 0.3


class FleetSetup:
    """A checked fleet problem: the field, the drones, the matrix and the clock.

    Attributes:
        field: the checked field.
        fleet: the fleet's rules.
        seed: the checked seed (0 for ``None``).
        limit_s: the whole call's budget.
        watch: the call's stopwatch.
        order_pos: target positions, the start first (matrix index -> ``field.targets``).
        times_s: the travel times in seconds, matrix index order (symmetric).
        cost_ms: the open-route matrix in ms (the way back to the depot, column 0, is free).
    """

    def __init__(
        self, field: Field, fleet: FleetSpec, seed: int | None, time_limit_s: float | None
    ) -> None:
        self.watch = Stopwatch()
        self.field = check_field(field)
        self.fleet = fleet
        check_drones(self.field, fleet.n_drones)
        self.seed = check_seed(seed) or 0
        self.limit_s = check_time_budget(time_limit_s, default_budget_s(self.field.n_targets))
        #: the post-processing's expected seconds (sortie tables, a re-split, the stagger).
        self.post_s = (
            pieces_estimate_s(self.field)
            + split_estimate_s(self.field)
            + 2 * stagger_reserve_s(self.field, fleet.n_drones)
        )
        #: why the solver is not run ("" when it is): the matrix alone would eat the budget
        #: (its estimate scaled by the machine's load, as the split's).
        self.fallback = ""
        dense = dense_estimate_s(self.field) * load_factor()
        if dense > DENSE_BUDGET_SHARE * self.limit_s:
            self.fallback = (
                f"no solver: the travel-time matrix ({dense:.1f} s expected) does not fit the "
                f"{self.limit_s:g} s budget; the row-by-row sweep split for the fleet instead"
            )
            self.order_pos: np.ndarray = np.zeros(0, dtype=np.int64)
            self.times_s: np.ndarray = np.zeros((0, 0))
            self.cost_ms: np.ndarray = np.zeros((0, 0), dtype=np.int64)
            return
        start = int(self.field.target_position[self.field.start])
        others = np.array([p for p in range(self.field.n_targets) if p != start], dtype=np.int64)
        self.order_pos = np.concatenate([[start], others])
        times = travel_time_matrix(open_field(self.field))[np.ix_(self.order_pos, self.order_pos)]
        self.times_s = times
        cost = np.rint(times * MS).astype(np.int64)
        cost[:, 0] = 0
        self.cost_ms = cost

    @property
    def search_s(self) -> float:
        """Seconds the solver may search."""
        wall = self.watch.wall_s
        share = SEARCH_SHARE * self.limit_s - wall
        # less where the post-processing is expected to need more, down to MIN_SEARCH_SHARE
        # (then the post-processing's cheaper fallbacks take over)
        least = min(share, MIN_SEARCH_SHARE * self.limit_s)
        return max(0.05, min(share, max(least, self.limit_s - wall - self.post_s)))

    def cells(self, route: list[int]) -> list[int]:
        """Matrix indices (clients) -> target cells."""
        return [int(self.field.targets[self.order_pos[i]]) for i in route]

    def pieces(self, routes: list[list[int]]) -> list[list[int]]:
        """Each drone's target cells: a drone left idle gets the last of the longest route's.

        Every drone flies, as :func:`agri_gym.score_fleet` expects one tour each.
        """
        pieces = [self.cells(r) for r in routes if r]
        while len(pieces) < self.fleet.n_drones:
            longest = max(range(len(pieces)), key=lambda r: len(pieces[r]))
            pieces.append([pieces[longest].pop()])
        return pieces


def fleet_setup(
    n_drones: object, fleet: object, field: Field, seed: int | None, time_limit_s: float | None
) -> FleetSetup:
    """Check everything and build the matrix (see :class:`FleetSetup`)."""
    return FleetSetup(field, check_fleet(n_drones, fleet), seed, time_limit_s)


def fleet_result(
    setup: FleetSetup,
    name: str,
    routes: list[list[int]],
    info: dict[str, Any],
    *,
    resplit: bool = False,
) -> PlanResult:
    """The references' routes (matrix indices) flown, staggered and scored: the PlanResult.

    A drone the solver left idle gets the last target of the longest route
    (:meth:`FleetSetup.pieces`). ``resplit``: also re-split
    the routes' concatenation with the take-off offsets (the project's own step; the
    references go without it).
    """
    deadline = setup.watch.started + setup.limit_s
    plan = plan_from_pieces(
        setup.field, setup.pieces(routes), setup.fleet, deadline=deadline, resplit=resplit
    )
    info = {
        **info,
        "feasible": plan.score.valid,
        "makespan_s": plan.score.makespan_s,
        "conflicts": len(plan.score.conflicts),
        "start_s": list(plan.start_s),
        "limits": "route first (the solver's routes), split second per drone",
        "fallback": "; ".join(n for n in (info.get("fallback", ""), plan.info["fallback"]) if n),
    }
    return _result(setup, name, plan, info)


def _result(setup: FleetSetup, name: str, plan: FleetPlan, info: dict[str, Any]) -> PlanResult:
    return PlanResult(
        plan.tours[0],
        setup.watch.wall_s,
        setup.watch.solver_s,
        name,
        info,
        tours=plan.tours,
        start_s=plan.start_s,
        launches_s=plan.launches_s,
    )


def _worse_than_sweep(setup: FleetSetup, routes: list[list[int]]) -> str:
    """Why the solver's routes lose to the row-by-row sweep for sure ("" when they may not).

    A route's travel time alone (its open path on the matrix) never exceeds its mission time,
    so a longest route above the sweep's greedy split's makespan (a few scorings) cannot win.
    """
    times = setup.times_s
    longest = max(
        (float(times[[0, *r[:-1]], r].sum()) for r in routes if r),
        default=0.0,
    )
    sweep = quick_split(setup.field, sweep_order(setup.field), setup.fleet.n_drones)
    if longest <= sweep.makespan_s:
        return ""
    return (
        f"the solver's longest route ({longest:.0f} s of travel alone) is longer than the "
        f"row-by-row sweep's whole mission ({sweep.makespan_s:.0f} s)"
    )


def _sweep_result(
    setup: FleetSetup, name: str, solver_info: dict[str, Any] | None = None
) -> PlanResult:
    """The fallback without the solver's routes: the row-by-row sweep, split and staggered."""
    deadline = setup.watch.started + setup.limit_s
    order = sweep_order(setup.field)
    plan = fleet_plan_from_order(setup.field, order, setup.fleet, deadline=deadline)
    solver_info = solver_info or {}
    notes = [setup.fallback, solver_info.get("fallback", ""), plan.info.get("fallback", "")]
    if solver_info:
        notes.insert(2, "the row-by-row sweep split for the fleet instead")
    info = {
        **solver_info,
        **plan.info,
        "feasible": plan.score.valid,
        "fallback": "; ".join(n for n in notes if n),
    }
    return _result(setup, name, plan, info)


@dataclass
class NativeFleetPlanner:
    """A planner that routes K drones at once (module docstring); a subclass gives ``solve``.

    Args:
        n_drones: the drones (1 .. the field's targets besides the start).
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``).
    """

    n_drones: int = 1
    fleet: FleetSpec | None = None
    handles_limits: ClassVar[bool] = True
    #: the registry name (:data:`planners.FLEET_PLANNERS`).
    name: ClassVar[str] = "fleet"
    #: re-split the routes' concatenation with the take-off offsets (the project's own split).
    resplit: ClassVar[bool] = False
    #: fly the row-by-row sweep instead of routes that cannot beat it (the project's planner;
    #: a reference's routes are its own, however poor).
    sweep_guard: ClassVar[bool] = False

    def __post_init__(self) -> None:
        self.fleet = check_fleet(self.n_drones, self.fleet)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan ``n_drones`` missions of ``field`` within ``time_limit_s`` (the whole call)."""
        setup = fleet_setup(self.n_drones, self.fleet, field, seed, time_limit_s)
        if setup.fallback:
            return _sweep_result(setup, self.name)
        routes, info = self.solve(setup)
        if not any(routes):  # the solver found nothing in time
            return _sweep_result(setup, self.name, info)
        worse = _worse_than_sweep(setup, routes) if self.sweep_guard else ""
        if worse:
            return _sweep_result(setup, self.name, {**info, "fallback": worse})
        return fleet_result(setup, self.name, routes, info, resplit=self.resplit)

    def solve(self, setup: FleetSetup) -> tuple[list[list[int]], dict[str, Any]]:
        """The drones' routes (matrix indices, the station 0 left out) and the solver's info."""
        raise NotImplementedError(f"{type(self).__name__} must define solve")
