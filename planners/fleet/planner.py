"""Any planner made to fly a fleet: a giant tour, its min-max split, moves, the stagger.

:class:`FleetPlanner` wraps a single-drone planner (what :func:`planners.make` builds with
``n_drones=K``): the planner plans one open path over the whole field with the tank and the
battery lifted (a giant tour; it gets :data:`GIANT_SHARE` of the budget, or
:data:`GIANT_SHARE_WITHOUT_MOVES` where step 2 is skipped), then
:func:`fleet_plan_from_order` turns it into one mission per drone:

1. :func:`~planners.fleet.split.minmax_split` cuts the order into ``K`` pieces and each piece into
   sorties, the longest mission as short as possible (exact for the order);
2. :func:`~planners.fleet.moves.improve_pieces` relocates targets between drones while that
   lowers the makespan;
3. :func:`~planners.fleet.reserve.reserve_plan` gives every sortie a launch time: when its drone
   is refilled, or later where its flight would come within the separation of a sortie
   launched before it (conflict-free by construction, proved by :func:`agri_gym.score_fleet`),
   with the drones in piece order and in reverse; only where that fails (the scorer's floats
   disagree) :func:`~planners.fleet.schedule.stagger` picks whole-drone take-off times instead,
   in piece order and in reverse (the farthest piece first), and
4. the split is redone with the stagger's offsets (a later drone gets a shorter piece) and
   staggered again;
5. all of it again on the reversed giant order; the conflict-free plan with the smallest
   scored makespan is kept.

The budget is the whole call's: the giant tour gets less than its share when the split and the
stagger are estimated to need more, and every step after it reads the one deadline (an exact
split the time left cannot hold is replaced by a labelled cheaper one, steps 2, 4 and 5 are
skipped; ``info["fallback"]`` says what was).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from agri_gym.checks import check_positive_int, check_seed, check_time_budget
from agri_gym.field import Field, check_field
from agri_gym.fleet import FleetScore, FleetSpec, score_fleet
from planners.base import Planner, PlanResult, Stopwatch, default_budget_s
from planners.fleet.moves import improve_pieces
from planners.fleet.quick_split import (
    pieces_estimate_s,
    quick_mission,
    quick_split,
    split_estimate_s,
)
from planners.fleet.reserve import reserve_plan
from planners.fleet.schedule import ScoringClock, stagger_plan
from planners.fleet.split import FleetSplit, check_drones, minmax_split, piece_mission

__all__ = [
    "GIANT_SHARE",
    "GIANT_SHARE_WITHOUT_MOVES",
    "FleetPlan",
    "FleetPlanner",
    "beats",
    "check_fleet",
    "fleet_plan_from_order",
    "giant_order",
    "open_field",
    "plan_from_pieces",
    "score_fleet_plan",
    "stagger_reserve_s",
]

#: Share of the budget the wrapped planner gets for the giant tour. 0.4 while the take-off stagger
#: needed dozens of scorings; with the launches reserved sortie by sortie (one scoring) qubo's
#: 3-drone makespan at 30 s went 5,657 -> 5,549 s (50 ha), 1,954 -> 1,940 s (20 ha), 10 ha
#: K = 2 1,376 -> 1,349 s at 0.6, and 5,600 / 2,003 / 1,373 s at 0.75 (the split, the moves
#: and the reversed giant order starved).
GIANT_SHARE = 0.6
#: The giant's share where the moves are skipped (over :data:`MOVES_MAX_TARGETS` targets, or one
#: drone): the split and the stagger took 1.4-4.9 s of 30 after it, the rest idle. Against 0.6,
#: side by side on 1,068-3,471 targets, qubo's makespan -0.7% on the mean of eleven pairs
#: (-5.9% .. +3.9%), rl's route-first -0.2% on nine (-4.5% .. +10.4%): docs/fleet.md, "The
#: giant's share".
GIANT_SHARE_WITHOUT_MOVES = 0.85
#: The least share of the budget the giant tour gets when the later steps need the rest.
MIN_GIANT_SHARE = 0.15
#: Share of what is left that the inter-route moves get (the stagger has the rest).
MOVES_SHARE = 0.5
#: Scorings of the separation check kept in reserve for the stagger by the earlier steps.
STAGGER_TRIALS = 4
#: The moves evaluate whole missions (O(n) each): over this many targets they are skipped.
MOVES_MAX_TARGETS = 800


@dataclasses.dataclass(frozen=True)
class FleetPlan:
    """K drones' missions and their take-off times.

    Attributes:
        tours: one tour per drone (the start first).
        start_s: each drone's take-off time.
        score: the plan's :class:`agri_gym.FleetScore` (conflicts listed, never raised).
        info: what each step did (the split's makespan, the moves, the stagger).
        launches_s: each drone's launch time of each sortie (empty: none, the stagger alone).
    """

    tours: tuple[tuple[int, ...], ...]
    start_s: tuple[float, ...]
    score: FleetScore
    info: dict[str, Any]
    launches_s: tuple[tuple[float, ...], ...] = ()


def score_fleet_plan(
    field: Field, result: PlanResult, fleet: FleetSpec | None = None
) -> FleetScore:
    """:func:`agri_gym.score_fleet` of a fleet planner's result: its tours, take-offs and launches.

    Args:
        field: the field it was planned for.
        result: the plan (``tours``, ``start_s``, ``launches_s``).
        fleet: the rules to judge it by (default ``FleetSpec(len(result.tours))``).
    """
    spec = fleet if fleet is not None else FleetSpec(max(len(result.tours), 1))
    return score_fleet(
        field, result.tours, fleet=spec, start_s=result.start_s, launches_s=result.launches_s
    )


def check_fleet(n_drones: object, fleet: object) -> FleetSpec:
    """The fleet's rules for ``n_drones`` drones (default: :class:`FleetSpec`'s, that many).

    Raises:
        ValueError: a bad drone count, or a ``fleet`` of another size.
        TypeError: ``fleet`` is not a :class:`FleetSpec`.
    """
    k = check_positive_int(n_drones, "n_drones")
    if fleet is None:
        return FleetSpec(n_drones=k)
    if not isinstance(fleet, FleetSpec):
        raise TypeError(f"fleet must be an agri_gym.FleetSpec, got {type(fleet).__name__}")
    if fleet.n_drones != k:
        raise ValueError(f"fleet is for {fleet.n_drones} drones, n_drones = {k}")
    return fleet


def open_field(field: Field) -> Field:
    """``field`` with the tank and the battery lifted (for the giant tour)."""
    if not field.drone.limited:
        return field
    return field.with_drone(dataclasses.replace(field.drone, tank_l=None, battery_s=None))


def giant_order(field: Field, tour: Sequence[int]) -> list[int]:
    """A tour (open, or sorties with returns to the start) as its visiting order, start first."""
    return [field.start, *(int(c) for c in tour[1:] if c != field.start)]


def _pieces(order: Sequence[int], bounds: Sequence[int]) -> list[list[int]]:
    return [list(order[a:b]) for a, b in itertools.pairwise(bounds)]


def _best_tours(
    field: Field, pieces: list[list[int]], deadline: float, notes: list[str]
) -> tuple[tuple[int, ...], ...]:
    """Each piece's best mission, or (no time for the sortie tables) its greedy one."""
    need = pieces_estimate_s(field) + stagger_reserve_s(field, len(pieces))
    if time.perf_counter() + need > deadline:
        notes.append("greedy sorties per drone (no time for the exact cut)")
        return tuple(quick_mission(field, [field.start, *p])[1] for p in pieces)
    return tuple(piece_mission(field, [field.start, *p])[1] for p in pieces)


def stagger_reserve_s(field: Field, k: int) -> float:
    """Seconds kept for the stagger: :data:`STAGGER_TRIALS` scorings of a guessed makespan."""
    if k < 2:
        return 0.0
    guess = 2.0 * field.n_targets * field.cell_width_m / field.drone.speed_mps / k
    return STAGGER_TRIALS * ScoringClock(field, FleetSpec(k)).estimate_s(k, guess)


def _split(
    field: Field, giant: list[int], k: int, deadline: float, notes: list[str], **kw: Any
) -> FleetSplit:
    """The exact min-max split, or (no time for it) :func:`quick_split` (noted)."""
    left = deadline - time.perf_counter()
    if left < split_estimate_s(field) + stagger_reserve_s(field, k):
        notes.append("greedy sorties shared out by time (no time for the exact split)")
        return quick_split(field, giant, k)
    return minmax_split(field, giant, k, **kw)


def fleet_plan_from_order(
    field: Field,
    order: Sequence[int],
    fleet: FleetSpec,
    *,
    deadline: float,
    seed: int | None = None,
) -> FleetPlan:
    """One mission per drone from one giant order (module docstring, steps 1-5).

    Every step reads ``deadline``: the exact split is estimated first and replaced by
    :func:`~planners.fleet.quick_split.quick_split` when it would not leave the stagger its
    reserve; the moves, the re-split, the reversed take-off order and the reversed giant order
    are each skipped when the time left cannot hold them. What was replaced or skipped is
    listed in ``info["fallback"]`` ("" when nothing was).

    Args:
        field: the field (its drone is every drone's).
        order: the start, then every other target once.
        fleet: the fleet's rules (``n_drones``, separation, station slots).
        deadline: a ``time.perf_counter()`` reading; every step stops by it.
        seed: the order in which the moves try targets.

    Raises:
        ValueError: a bad order, more drones than targets, or no split that fits the limits.
    """
    field = check_field(field)
    k = check_drones(field, fleet.n_drones)
    rng = np.random.default_rng(check_seed(seed))
    start = field.start
    body = [int(c) for c in order[1:]]
    best: FleetPlan | None = None
    info: dict[str, Any] = {}
    notes: list[str] = []
    for sense, giant in enumerate(([start, *body], [start, *body[::-1]])):
        need = split_estimate_s(field) + stagger_reserve_s(field, k)
        if sense and time.perf_counter() + need > deadline:
            notes.append("reversed giant order skipped")
            break
        first = _split(field, giant, k, deadline, notes)
        info.setdefault("split_makespan_s", first.makespan_s)
        pieces = _pieces(giant, first.bounds)
        tours = tuple(first.tours)
        if field.n_targets <= MOVES_MAX_TARGETS:
            now = time.perf_counter()
            left = max(0.0, deadline - now - stagger_reserve_s(field, k) - pieces_estimate_s(field))
            share = MOVES_SHARE * left / (2 - sense)
            pieces, _, stats = improve_pieces(
                field, pieces, np.zeros(k), deadline=now + share, rng=rng
            )
            info.setdefault("moves", dataclasses.asdict(stats))
            if stats.kept:
                tours = _best_tours(field, pieces, deadline, notes)
        else:
            info.setdefault("moves", f"skipped: over {MOVES_MAX_TARGETS} targets")
        for plan in _staggered(field, tours, fleet, deadline, pieces, notes):
            if best is None or beats(plan.score, best.score):
                best = FleetPlan(plan.tours, plan.start_s, plan.score, info, plan.launches_s)
                info["giant_reversed"] = bool(sense)
                info["takeoff_order"] = plan.info["takeoff_order"]
    assert best is not None
    info.update(
        makespan_s=best.score.makespan_s,
        conflicts=len(best.score.conflicts),
        start_s=list(best.start_s),
        held_s=float(sum(best.score.holds_s)),
        fallback="; ".join(dict.fromkeys(notes)),
    )
    return best


def plan_from_pieces(
    field: Field,
    pieces: Sequence[Sequence[int]],
    fleet: FleetSpec,
    *,
    deadline: float,
    resplit: bool = True,
) -> FleetPlan:
    """Each drone's targets (in visiting order) -> missions and a conflict-free stagger.

    Each piece becomes its best mission (:func:`~planners.fleet.split.piece_mission`; the
    greedy :func:`~planners.fleet.quick_split.quick_mission` when the deadline cannot hold the
    sortie tables), then it is staggered in piece order and in reverse; with ``resplit`` the
    pieces' concatenation is also re-split with the take-off offsets. The conflict-free plan
    with the least scored makespan is kept; what was replaced or skipped for the deadline is
    in its ``info["fallback"]``.

    Raises:
        ValueError: not one non-empty piece per drone, or a piece no mission can fly.
    """
    if len(pieces) != fleet.n_drones or any(len(p) == 0 for p in pieces):
        raise ValueError(f"need {fleet.n_drones} non-empty pieces, got {len(pieces)}")
    lists = [[int(c) for c in p] for p in pieces]
    notes: list[str] = []
    tours = _best_tours(field, lists, deadline, notes)
    if any(not t for t in tours):
        raise ValueError("a piece cannot be flown within the tank and the battery")
    plans = _staggered(field, tours, fleet, deadline, lists, notes, resplit=resplit)
    best = plans[0]
    for plan in plans[1:]:
        if beats(plan.score, best.score):
            best = plan
    best.info["fallback"] = "; ".join(dict.fromkeys(notes))
    return best


def beats(a: FleetScore, b: FleetScore) -> bool:
    """``a`` beats ``b``: conflict-free first, then the smaller makespan."""
    return (bool(a.conflicts), a.makespan_s) < (bool(b.conflicts), b.makespan_s)


def _staggered(
    field: Field,
    tours: tuple[tuple[int, ...], ...],
    fleet: FleetSpec,
    deadline: float,
    pieces: list[list[int]],
    notes: list[str],
    *,
    resplit: bool = True,
) -> list[FleetPlan]:
    """The tours' launch times reserved sortie by sortie (:func:`_reserved`), or staggered.

    Where no reservation is conflict-free, the tours are staggered in piece order (and
    re-split with the offsets), and in reverse. The re-split and the reversed take-off order
    run only when the time left holds them (their skips and the stagger's own fallbacks are
    added to ``notes``).
    """
    k = len(tours)
    out: list[FleetPlan] = []
    if k > 1 and fleet.separation_m > 0:
        out = _reserved(field, tours, fleet, deadline, notes)
        if out:
            return out
        notes.append("reserved launches met in the scorer's floats: the take-off stagger instead")
    first = stagger_plan(field, tours, fleet, deadline=deadline)
    starts = first.start_s
    out.append(FleetPlan(tours, starts, first.score, {"takeoff_order": "pieces"}))
    if first.fallback:
        notes.append(first.fallback)
    reserve = stagger_reserve_s(field, k)
    if resplit and first.fallback:
        # take-offs after the others land are no stagger: a re-split on them would give the
        # late drones less and the early ones more, and the reversed order may fly together
        notes.append("re-split with the take-off offsets skipped (sequential take-offs)")
    elif resplit and k > 1 and any(starts):
        if time.perf_counter() + split_estimate_s(field) + reserve <= deadline:
            merged = [field.start, *(c for p in pieces for c in p)]
            again = tuple(minmax_split(field, merged, k, offsets_s=starts).tours)
            second = stagger_plan(field, again, fleet, deadline=deadline)
            out.append(FleetPlan(again, second.start_s, second.score,
                                 {"takeoff_order": "pieces, re-split"}))  # fmt: skip
        else:
            notes.append("re-split with the take-off offsets skipped")
    if k > 1 and time.perf_counter() + reserve <= deadline:  # the farthest piece first
        third = stagger_plan(field, tours[::-1], fleet, deadline=deadline)
        back = third.start_s
        if not third.fallback and time.perf_counter() + reserve / STAGGER_TRIALS <= deadline:
            out.append(FleetPlan(tours, back[::-1],
                                 _rescore(field, tours, fleet, back[::-1], third.score),
                                 {"takeoff_order": "reversed"}))  # fmt: skip
    elif k > 1:
        notes.append("reversed take-off order skipped")
    return out


def _reserved(
    field: Field,
    tours: tuple[tuple[int, ...], ...],
    fleet: FleetSpec,
    deadline: float,
    notes: list[str],
) -> list[FleetPlan]:
    """Every sortie launched once its air is free (:func:`~planners.fleet.reserve.reserve_plan`).

    Drones in piece order and in reverse (the order breaks the ties between drones ready at
    once); only conflict-free plans are returned (the scorer's proof, in the tours' order).
    """
    k = len(tours)
    out: list[FleetPlan] = []
    for name, order in (("reserved", list(range(k))), ("reserved, reversed", list(range(k))[::-1])):
        if (
            out
            and time.perf_counter() + 2 * stagger_reserve_s(field, k) / STAGGER_TRIALS > deadline
        ):
            notes.append(f"{name} launches skipped")
            break
        got = reserve_plan(field, [tours[d] for d in order], fleet, deadline=deadline)
        where = {d: at for at, d in enumerate(order)}
        starts = tuple(got.start_s[where[d]] for d in range(k))
        launches = tuple(got.launches_s[where[d]] for d in range(k))
        score = got.score
        if order != sorted(order):
            score = _rescore(field, tours, fleet, starts, got.score, launches)
        if not score.conflicts:
            out.append(FleetPlan(tours, starts, score, {"takeoff_order": name}, launches))
    return out


def _rescore(
    field: Field,
    tours: tuple[tuple[int, ...], ...],
    fleet: FleetSpec,
    starts: tuple[float, ...],
    reversed_score: FleetScore,
    launches: tuple[tuple[float, ...], ...] | None = None,
) -> FleetScore:
    """The score of ``tours`` at ``starts`` (the reversed plan's, drones in the tours' order)."""
    if not reversed_score.valid and reversed_score.conflicts:
        return reversed_score
    spec = dataclasses.replace(fleet, n_drones=len(tours))
    return score_fleet(field, list(tours), fleet=spec, start_s=starts, launches_s=launches)


class FleetPlanner:
    """A single-drone planner made to plan ``n_drones`` missions (module docstring).

    Args:
        planner: the planner of the giant tour (any registered planner).
        n_drones: the drones, 1 or more (at most the field's targets besides the start).
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``: 10 m apart, one slot).
    """

    handles_limits = True

    def __init__(self, planner: Planner, n_drones: int, fleet: FleetSpec | None = None) -> None:
        if not isinstance(planner, Planner):
            raise TypeError(f"planner must be a planner, got {type(planner).__name__}")
        self.planner = planner
        self.fleet = check_fleet(n_drones, fleet)
        self.n_drones = self.fleet.n_drones
        self.name = str(planner.name)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan one mission per drone within ``time_limit_s`` (the whole call)."""
        field = check_field(field)
        seed = check_seed(seed)
        limit = check_time_budget(time_limit_s, default_budget_s(field.n_targets))
        check_drones(field, self.n_drones)
        watch = Stopwatch()
        deadline = watch.started + limit
        # the giant's share, less where the split and the stagger are expected to need more
        post = split_estimate_s(field) + stagger_reserve_s(field, self.n_drones)
        moves = field.n_targets <= MOVES_MAX_TARGETS and self.n_drones > 1
        share = GIANT_SHARE if moves else GIANT_SHARE_WITHOUT_MOVES
        giant_s = min(share * limit, max(MIN_GIANT_SHARE * limit, limit - post))
        giant = self.planner.plan(open_field(field), seed=seed, time_limit_s=giant_s)
        info: dict[str, Any] = {"giant": dict(giant.info), "n_drones": self.n_drones}
        with watch.solver():
            if giant.tour:
                order = giant_order(field, giant.tour)
            else:  # the planner found no tour: the targets' row-major order stands in
                order = [field.start, *(int(c) for c in field.targets if c != field.start)]
                info["giant_fallback"] = "row-major order (the planner found no tour)"
            plan = fleet_plan_from_order(field, order, self.fleet, deadline=deadline, seed=seed)
        info.update(plan.info)
        info["feasible"] = plan.score.valid
        info["fleet"] = dataclasses.asdict(self.fleet)
        return PlanResult(
            plan.tours[0],
            watch.wall_s,
            giant.solver_time_s + watch.solver_s,
            self.name,
            info,
            tours=plan.tours,
            start_s=plan.start_s,
            launches_s=plan.launches_s,
        )
