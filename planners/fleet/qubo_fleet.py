"""``make("qubo", n_drones=K)``: the fleet QUBO on small fields, the decomposition above.

Up to ``max_targets`` targets (:data:`planners.qubo.fleet_model.FLEET_MAX_TARGETS`, the start
included) the K drones are routed at once by the fleet model of
:mod:`planners.qubo.fleet_model` (the drone index in the variables), solved by the
QUBO planner's own client (the local engine, or Amplify AE where a token is set) for the
native fleet planners' search share of the budget (:class:`planners.fleet.native.FleetSetup`).
Of its samples, the one whose routes give the least makespan when each is cut into sorties
(:func:`planners.fleet.piece_mission`, the scorer's numbers) is flown as every native fleet
planner's routes are: each cut into sorties by the optimal split under the tank and the
battery, staggered conflict-free, the routes' concatenation re-split with the take-off
offsets, all re-scored by :func:`agri_gym.score_fleet`. Above the
threshold (and with one target to share) the QUBO planner plans a giant open path by its
decomposition and :class:`planners.fleet.FleetPlanner` splits it among the drones.
``info["fleet_path"]`` says which ran; the native path's ``info["fleet_qubo"]`` holds the
model's size and what its samples gave.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from math import inf
from typing import Any, ClassVar

from agri_gym.checks import check_positive_int
from agri_gym.field import Field, check_field
from planners.base import Planner, PlanResult
from planners.fleet.native import FleetSetup, NativeFleetPlanner
from planners.fleet.planner import FleetPlanner, plan_from_pieces
from planners.fleet.split import check_drones, piece_mission
from planners.qubo import QuboPlanner
from planners.qubo.fleet_model import FLEET_MAX_TARGETS, build_fleet_model, solve_fleet_model

__all__ = ["DECOMPOSITION_PATH", "NATIVE_PATH", "QuboFleetPlanner"]

#: ``info["fleet_path"]`` of the native path.
NATIVE_PATH = "fleet QUBO (the drone index in the variables: planners.qubo.fleet_model)"
#: ``info["fleet_path"]`` above the threshold.
DECOMPOSITION_PATH = "decomposition (a giant QUBO path, its min-max split: planners.fleet)"
#: Seconds kept from the search for Amplify's conversion and the decoding of the samples
#: (measured 0.02-0.06 s at 16 targets, K = 2-4).
CONVERSION_S = 0.06
#: Share of the budget for pricing the samples' routes after the search (each drone's route
#: cut into sorties by :func:`planners.fleet.piece_mission`, a few ms a sample at 16 targets).
PRICE_SHARE = 0.1
#: The best-priced samples flown whole (sorties, the stagger, the station's queue) to choose
#: among them (about 0.1 s each at 16 targets).
FLOWN_CANDIDATES = 4


@dataclass
class QuboFleetPlanner(NativeFleetPlanner):
    """The QUBO planner as a fleet planner (module docstring).

    Args:
        n_drones: the drones (1 .. the field's targets besides the start).
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``).
        qubo: the QUBO planner whose client solves the fleet model (default ``QuboPlanner()``).
        decomposition: the planner above the threshold (default ``FleetPlanner(qubo,
            n_drones, fleet)``).
        max_targets: the largest field (targets, the start included) planned natively.
    """

    qubo: QuboPlanner | None = None
    decomposition: Planner | None = None
    max_targets: int = FLEET_MAX_TARGETS
    name: ClassVar[str] = "qubo"
    resplit: ClassVar[bool] = True
    sweep_guard: ClassVar[bool] = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.qubo is None:
            self.qubo = QuboPlanner()
        if not isinstance(self.qubo, QuboPlanner):
            raise TypeError(f"qubo must be a QuboPlanner, got {type(self.qubo).__name__}")
        if self.decomposition is None:
            self.decomposition = FleetPlanner(self.qubo, self.n_drones, self.fleet)
        if not isinstance(self.decomposition, Planner):
            raise TypeError(
                f"decomposition must be a planner, got {type(self.decomposition).__name__}"
            )
        self.max_targets = check_positive_int(self.max_targets, "max_targets")

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan ``n_drones`` missions of ``field`` within ``time_limit_s`` (the whole call)."""
        field = check_field(field)
        check_drones(field, self.n_drones)
        if field.n_targets > self.max_targets or field.n_targets < 3:
            assert self.decomposition is not None  # set in __post_init__
            result = self.decomposition.plan(field, seed=seed, time_limit_s=time_limit_s)
            path = DECOMPOSITION_PATH
        else:
            result = super().plan(field, seed=seed, time_limit_s=time_limit_s)
            path = NATIVE_PATH
        info = {**result.info, "fleet_path": path, "fleet_max_targets": self.max_targets}
        return dataclasses.replace(result, info=info, planner=self.name)

    def solve(self, setup: FleetSetup) -> tuple[list[list[int]], dict[str, Any]]:
        """The drones' routes from the fleet model's samples (module docstring)."""
        assert self.qubo is not None  # set in __post_init__
        backend = self.qubo.resolved_backend()
        field, start = setup.field, setup.field.start

        def makespan(routes: list[list[int]]) -> float:
            """The longest drone's mission: its route cut into sorties, scorer's numbers."""
            return max(piece_mission(field, [start, *setup.cells(r)])[0] for r in routes)

        with setup.watch.solver():
            t0 = time.perf_counter()
            # the way home priced where the drones fly sorties (they end at the station)
            closed = setup.field.drone.limited
            fm = build_fleet_model(setup.times_s, setup.fleet.n_drones, closed=closed)
            build_s = time.perf_counter() - t0
            limit = max(0.02, setup.search_s - CONVERSION_S)
            client = self.qubo.client(backend, limit, setup.seed)
            t1 = time.perf_counter()
            ranked, info = solve_fleet_model(
                fm, client, price=makespan, deadline=t1 + limit + PRICE_SHARE * setup.limit_s
            )
            solve_s = time.perf_counter() - t1
            routes, flown = _flown_best(setup, ranked)
        info = {
            **info,
            **flown,
            "backend": backend,
            "solver_limit_s": limit,
            "build_s": build_s,
            "solve_s": solve_s,
        }
        return routes, {"fleet_qubo": info, "fallback": info.pop("fallback", "")}


def _flown_best(
    setup: FleetSetup, ranked: list[list[list[int]]]
) -> tuple[list[list[int]], dict[str, Any]]:
    """The best of the first :data:`FLOWN_CANDIDATES` samples as flown, and how many were.

    Each is flown whole (:func:`planners.fleet.plan_from_pieces`: sorties, the stagger, the
    station's queue) while the time left holds it and the final plan (three times the
    measured cost of one, plus the post-processing's estimate); the first stays when none is.
    """
    if not ranked:
        return [], {}
    deadline = setup.watch.started + setup.limit_s
    best: tuple[float, int] | None = None
    cost = 0.0
    flown = 0
    for i, routes in enumerate(ranked[:FLOWN_CANDIDATES]):
        if time.perf_counter() + 3 * cost + setup.post_s > deadline:
            break
        pieces = setup.pieces(routes)
        t0 = time.perf_counter()
        try:
            plan = plan_from_pieces(
                setup.field, pieces, setup.fleet, deadline=deadline, resplit=False
            )
        except ValueError:  # a piece no mission can fly
            continue
        cost = max(cost, time.perf_counter() - t0)
        flown += 1
        key = (plan.score.makespan_s if plan.score.valid and not plan.score.conflicts else inf, i)
        if best is None or key < best:
            best = key
    if best is None:
        return ranked[0], {"flown_candidates": 0}
    return ranked[best[1]], {"flown_candidates": flown, "flown_makespan_s": best[0]}
