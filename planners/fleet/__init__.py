"""A fleet of K drones from one station: the min-max split, moves, launch times, the planner.

Rooms: :mod:`~planners.fleet.split` (the exact min-max split of one order into K missions),
:mod:`~planners.fleet.moves` (inter-route relocations), :mod:`~planners.fleet.reserve` (every
sortie's launch time, conflict-free by construction, proved by :func:`agri_gym.score_fleet`),
:mod:`~planners.fleet.schedule` (the whole-drone take-off stagger, its fallback) and
:mod:`~planners.fleet.planner` (any planner made to plan K missions: ``planners.make(name,
n_drones=K)``).
"""

from __future__ import annotations

from planners.fleet.moves import MoveStats, improve_pieces
from planners.fleet.planner import (
    FleetPlan,
    FleetPlanner,
    check_fleet,
    fleet_plan_from_order,
    giant_order,
    open_field,
    plan_from_pieces,
    score_fleet_plan,
)
from planners.fleet.reserve import Reservation, reserve_plan
from planners.fleet.schedule import stagger
from planners.fleet.split import (
    FleetSplit,
    check_drones,
    check_giant_order,
    minmax_split,
    piece_mission,
)

__all__ = [
    "FleetPlan",
    "FleetPlanner",
    "FleetSplit",
    "MoveStats",
    "Reservation",
    "check_drones",
    "check_fleet",
    "check_giant_order",
    "fleet_plan_from_order",
    "giant_order",
    "improve_pieces",
    "minmax_split",
    "open_field",
    "piece_mission",
    "plan_from_pieces",
    "reserve_plan",
    "score_fleet_plan",
    "stagger",
]
