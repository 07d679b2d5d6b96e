"""``fleet-mtsp``: the project's min-max mTSP search (:func:`planners.mtsp.solve`) as a fleet.

K closed routes from the station on :func:`agri_gym.costs.travel_time_matrix` (the memetic
search of docs/mtsp.md: giant tours, the optimal split, moves inside and between routes), the
longest as short as possible; a closed route is the right picture of a drone whose sorties
all come home. Each route is then flown as the project flies any drone's targets
(:func:`planners.fleet.plan_from_pieces`: its best cut into sorties, the stagger, and the
re-split of the routes' concatenation with the take-off offsets), re-scored by
:func:`agri_gym.score_fleet`. Routes whose longest travel time alone exceeds the row-by-row
sweep's greedy makespan (a search cut short on a big field) give way to the sweep, said in
``info["fallback"]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from planners import mtsp
from planners.fleet.native import FleetSetup, NativeFleetPlanner

__all__ = ["FleetMTSPPlanner"]


@dataclass
class FleetMTSPPlanner(NativeFleetPlanner):
    """The min-max mTSP search as a fleet planner."""

    name: ClassVar[str] = "fleet-mtsp"
    resplit: ClassVar[bool] = True
    sweep_guard: ClassVar[bool] = True

    def solve(self, setup: FleetSetup) -> tuple[list[list[int]], dict[str, Any]]:
        """The routes (module docstring)."""
        with setup.watch.solver():
            result = mtsp.solve(
                setup.times_s,
                setup.fleet.n_drones,
                depot=0,
                objective="minmax",
                time_limit_s=setup.search_s,
                seed=setup.seed,
            )
        routes = [[int(c) for c in r if c != 0] for r in result.routes]
        info = {"mtsp_objective_s": float(result.objective), "mtsp": dict(result.info)}
        return routes, info
