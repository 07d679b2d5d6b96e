"""Tour costs, candidate lists and the local search every heuristic shares.

Rooms: :mod:`~planners.search.legs` (candidate lists and the dense matrix as the kernels' leg
costs), :mod:`~planners.search.moves_kernels` (2-opt / or-opt in numba),
:mod:`~planners.search.tour_costs` (costs of many tours at once) and
:mod:`~planners.search.local_search` (the searches built on them),
:mod:`~planners.search.turn_descent` (a descent priced by the motion model's own terms) and
:mod:`~planners.search.turn_kicks` (kicks out of its local optima for a budget left over).
"""

from __future__ import annotations

from planners.search.legs import DENSE_MAX_TARGETS, LegCosts, leg_costs
from planners.search.local_search import descend, local_search, two_opt
from planners.search.tour_costs import LegSumCost, MotionCost, TourCost, make_tour_cost
from planners.search.turn_descent import TurnDescent, TurnDescentResult
from planners.search.turn_kicks import TurnKicks, TurnKicksResult

__all__ = [
    "DENSE_MAX_TARGETS",
    "LegCosts",
    "LegSumCost",
    "MotionCost",
    "TourCost",
    "TurnDescent",
    "TurnDescentResult",
    "TurnKicks",
    "TurnKicksResult",
    "descend",
    "leg_costs",
    "local_search",
    "make_tour_cost",
    "two_opt",
]
