"""Reference planners: what every benchmark row's gap is measured against.

All of them optimise (if at all) the travel-time matrix :func:`agri_gym.travel_time_matrix`,
a proxy of the one scorer's legs, and none reports a flight time.

* ``serpentine`` (:mod:`.heuristics`): a boustrophedon sweep, what an operator would fly.
  Optimal on a full rectangle started from a corner; elsewhere rows in order, skipping
  non-targets, so it is always a valid tour.
* ``greedy`` (:mod:`.heuristics`): nearest neighbour from the start (ties: lowest index).
* ``exact`` (:mod:`.exact`): Held-Karp for small fields, else a fast-tsp tour proven by the MST
  bound or handed to CP-SAT as its hint; ``info["optimal"]`` says whether it is proven.
* ``lkh`` (:mod:`.lkh`): LKH-3 via elkai in a child process with a hard deadline.
* ``fast-tsp`` (:mod:`.fasttsp`): the fast-tsp package's local search on 16-bit costs.
* ``ortools`` (:mod:`.routing`): OR-Tools routing, guided local search from nearest neighbour.

Every one honours ``plan(time_limit_s=...)`` as a wall-clock budget for the whole call (the
travel-time matrix included, when the call has to build it), within +10% at every size; see
each module for how. Open paths are closed into tours by a dummy node
(:mod:`._common`). The heavy solvers (ortools, elkai, fast_tsp) are imported inside ``plan``.
"""

from __future__ import annotations

from planners.reference._common import greedy_order, mst_bound_s
from planners.reference.exact import ExactPlanner, held_karp
from planners.reference.fasttsp import FastTSPPlanner
from planners.reference.heuristics import GreedyPlanner, SerpentinePlanner
from planners.reference.lkh import LKHPlanner
from planners.reference.routing import ORToolsPlanner

__all__ = [
    "ExactPlanner",
    "FastTSPPlanner",
    "GreedyPlanner",
    "LKHPlanner",
    "ORToolsPlanner",
    "SerpentinePlanner",
    "greedy_order",
    "held_karp",
    "mst_bound_s",
]
