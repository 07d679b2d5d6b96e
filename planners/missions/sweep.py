"""Missions at scale: cluster first (sweep sectors), route each sector as a loop, split last.

Route first, split second cuts one open path into sorties; every cut pays a leg home from
wherever the path happens to be and a leg out to wherever it goes on, and the path was never
shaped for that. Measured on the missions suite (20x20 / 24x24, 2026-12-19): the optimal open
path of the 24x24 anchor split is +7.2% over PyVRP, while sectors swept around the station, each
flown as a loop (LKH cycles), split is +0.00% (and an open path per sector +5%: the loop is what
matters).

Here, for ``K`` sorties:

1. sectors: the targets sorted by their bearing from the station (starting after the widest
   empty bearing, so a corner or edge station sweeps its field once), cut into ``K``
   consecutive runs of equal dose;
2. loops: each sector planned by ``plan_loop(sector_field, budget_s)`` as a loop from the
   station back to it (the QUBO planner gives its decomposition with ``closed=True``, every
   step a QUBO); ``sector_field`` is the same field with the other targets made free cells
   (legs, no-fly zones and the station unchanged) and no limits;
3. the loops joined station to station in sweep order, and that visiting order split by
   :func:`planners.split` (exact under tank, battery and motion model), which may move a cut.

``K`` is the fewest sorties the tank and battery allow, then one more while the budget lasts;
the best valid mission is kept: by mission time, or with ``objective="energy"`` by the scorer's
``energy_wh`` (the loops' own fitness is the loop planner's; the split stays the time split,
cheap, and :class:`planners.missions.EnergyObjective` re-splits for energy after).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from agri_gym.bounds import fewest_sorties
from agri_gym.field import CellKind, Field
from agri_gym.tour import score_tour
from planners.base import POLISHES, PlanResult, Stopwatch
from planners.missions.route_first import route_first_split_second, swath_tour_then_split
from planners.missions.sortie_search import improve_mission
from planners.missions.splitting import split

__all__ = [
    "SWEEP_MIN_TARGETS",
    "SweepLoops",
    "plan_by_sweep",
    "plan_mission_by_sweep",
    "sector_field",
    "sweep_mission",
    "sweep_sectors",
]

#: Share of the budget the sweep's QUBO loops get when the classical search polishes after them:
#: on the missions suite 5 s of search took qubo's 30 s missions from +0.7..+2.6% to
#: -0.0..+0.5% of PyVRP.
POLISH_SWEEP_SHARE = 0.65
#: Where the classical search over sorties ends, as a share of the budget: its moves check the
#: clock one by one and what follows it (the result's assembly) takes milliseconds, so it may
#: run later than the sweep's QUBO calls, whose last call can overrun its slot.
SEARCH_END_SHARE = 0.98

#: Fields of at most this many targets plan their open path and split it instead (``sa``,
#: ``ga``): a sweep of a handful of targets has nothing to gain.
SWEEP_MIN_TARGETS = 16

#: ``plan_loop(field, budget_s) -> cells`` (start first, every target once, the return implied).
LoopPlanner = Callable[[Field, float], Sequence[int]]


def sweep_sectors(field: Field, sorties: int) -> list[np.ndarray]:
    """``sorties`` sectors of target positions (the start's excluded), each of equal dose."""
    if sorties < 1:
        raise ValueError(f"sorties must be >= 1, got {sorties}")
    start = int(field.target_position[field.start])
    others = np.array([k for k in range(field.n_targets) if k != start], dtype=np.int64)
    if others.size == 0:
        return [others]
    centres = np.array([field.centre_m(int(c)) for c in field.targets[others]], dtype=float)
    rel = centres - np.asarray(field.centre_m(field.start), dtype=float)
    bearing = np.arctan2(rel[:, 1], rel[:, 0])
    order = np.lexsort((np.hypot(rel[:, 0], rel[:, 1]), bearing))
    sorted_b = bearing[order]
    gaps = np.diff(np.concatenate([sorted_b, [sorted_b[0] + 2 * np.pi]]))
    first = (int(np.argmax(gaps)) + 1) % order.size
    seq = others[np.roll(order, -first)]
    dose = np.cumsum(field.target_dose_l[seq])
    cuts = np.searchsorted(dose, dose[-1] * np.arange(1, sorties) / sorties)
    return [s for s in np.split(seq, cuts) if s.size]


def sector_field(field: Field, positions: np.ndarray) -> Field:
    """``field`` with only the targets at ``positions`` (and the start) left to spray.

    The other targets become free cells, so every leg (and every detour around no-fly cells)
    is the same as on ``field``; the drone keeps its motion model and loses its limits.
    """
    keep = np.zeros(field.n_cells, dtype=bool)
    keep[field.targets[np.asarray(positions, dtype=np.int64)]] = True
    keep[field.start] = True
    kinds = tuple(
        CellKind.FREE if (k is CellKind.TARGET and not keep[i]) else k
        for i, k in enumerate(field.kinds)
    )
    drone = dataclasses.replace(field.drone, tank_l=None, battery_s=None, battery_wh=None)
    return dataclasses.replace(field, kinds=kinds, drone=drone)


def sweep_mission(
    field: Field, plan_loop: LoopPlanner, *, deadline: float, objective: str = "time"
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """The best mission of the sweep for ``K`` = the fewest sorties, then more while time lasts.

    ``deadline`` is a ``time.perf_counter()`` value for the whole call; ``objective``
    (``"time"`` or ``"energy"``) what picks the best ``K``. Returns the flat tour (empty if
    nothing valid came out) and ``info``.
    """
    fewest = fewest_sorties(field)
    tried: list[dict[str, Any]] = []
    best: tuple[float, tuple[int, ...]] | None = None
    # the fewest sorties first with most of the budget: on the suite it was always the best
    shares = (0.7, 1.0)
    for i, sorties in enumerate((fewest, fewest + 1)):
        t0 = time.perf_counter()
        left = deadline - t0
        if left <= 0.05 or sorties > field.n_targets - 1:
            break
        budget = left * shares[i]
        sectors = sweep_sectors(field, sorties)
        total = sum(s.size for s in sectors)
        order = [field.start]
        for sec in sectors:
            sub = sector_field(field, sec)
            share = budget * sec.size / max(total, 1) - 0.01
            loop = plan_loop(sub, max(0.02, share))
            order.extend(int(c) for c in loop if c != field.start)
        entry: dict[str, Any] = {"sorties": sorties, "sectors": [int(s.size) for s in sectors]}
        try:
            tour = split(field, order)
        except ValueError as exc:
            entry["error"] = str(exc)
            tried.append(entry)
            continue
        score = score_tour(field, tour)
        entry.update(
            valid=score.valid,
            mission_time_s=score.mission_time_s,
            split_sorties=score.sorties,
            time_s=time.perf_counter() - t0,
        )
        if score.energy_wh is not None:
            entry["energy_wh"] = score.energy_wh
        tried.append(entry)
        key = score.energy_wh if objective == "energy" else score.mission_time_s
        if score.valid and key is not None and (best is None or key < best[0]):
            best = (key, tour)
    info: dict[str, Any] = {"sweep": tried, "sweep_objective": objective}
    if best is None:
        info["feasible"] = False
        return (), info
    info.update(feasible=True)
    info["energy_wh" if objective == "energy" else "mission_time_s"] = best[0]
    return best[1], info


class SweepLoops(Protocol):
    """A loop planner with the statistics :func:`plan_by_sweep` reports."""

    seed: int
    records: list[dict[str, Any]]

    @property
    def solver_s(self) -> float:
        """Seconds the planner's own search took, over every loop."""
        ...

    def __call__(self, sub: Field, limit_s: float) -> Sequence[int]:
        """A loop of ``sub`` (start first, the return implied) within ``limit_s``."""
        ...


def plan_by_sweep(
    field: Field,
    plan_loop: SweepLoops,
    plan_open: Callable[..., PlanResult],
    *,
    name: str,
    seed: int | None,
    budget_s: float,
    watch: Stopwatch,
    info: dict[str, Any],
    polish: str | None = None,
    objective: str = "time",
) -> PlanResult:
    """A planner's mission by :func:`sweep_mission`, its own open path split if that fails.

    ``watch`` started with the ``plan()`` call; the sweep ends at 95% of ``budget_s`` from
    then. ``info`` (what the planner says of itself) is added to the sweep's. When the sweep
    gives nothing valid, ``plan_open`` (the planner on an unlimited field) routes first and
    :func:`planners.split` splits second within what is left.

    ``polish="local-search"`` (the labelled classical variant): the sweep ends at
    :data:`POLISH_SWEEP_SHARE` of the budget and
    :func:`~planners.missions.sortie_search.improve_mission` has the rest to
    :data:`SEARCH_END_SHARE`; ``info["polish"]``
    reports its gain. Its time is not solver time. ``objective``: what picks the sweep's ``K``
    (:func:`sweep_mission`).
    """
    if polish not in POLISHES:
        raise ValueError(f"polish must be one of {POLISHES}, got {polish!r}")
    searches = polish == "local-search"
    share = POLISH_SWEEP_SHARE if searches else 0.95
    with watch.solver():
        tour, sweep_info = sweep_mission(
            field, plan_loop, deadline=watch.started + share * budget_s, objective=objective
        )
    sweep_info.update(info, loop_subproblems=plan_loop.records)
    if tour and searches:
        tour, sweep_info["polish"] = improve_mission(
            field, tour, deadline=watch.started + SEARCH_END_SHARE * budget_s, seed=plan_loop.seed
        )
    if tour:
        return PlanResult(tour, watch.wall_s, plan_loop.solver_s, name, sweep_info)
    left = max(0.05, budget_s - watch.wall_s)
    result = route_first_split_second(plan_open, field, seed=seed, time_limit_s=left)
    fallback = {**result.info, "sweep": sweep_info.get("sweep"), "method": "open path, split"}
    return dataclasses.replace(result, wall_time_s=watch.wall_s, info=fallback)


def plan_mission_by_sweep(
    field: Field,
    loops: SweepLoops,
    plan_open: Callable[..., PlanResult],
    *,
    name: str,
    seed: int | None,
    budget_s: float,
    watch: Stopwatch,
    loop_kind: str,
    params: dict[str, Any],
    polish: str | None = None,
    swath_solver: str | None = None,
    objective: str = "time",
) -> PlanResult:
    """The one mission set-up of the planners that sweep (``qubo``, ``sa``, ``ga``).

    Under stop-and-turn with a ``swath_solver``: the planner's swath tour, then the split
    (:func:`~planners.missions.route_first.swath_tour_then_split`). Otherwise
    :func:`plan_by_sweep` with ``loops`` (each sector a loop by ``loop_kind``, which names it
    in ``info``), its ``info`` saying the method, the limits and ``params``; ``objective``
    picks the sweep's best ``K`` (:func:`sweep_mission`).
    """
    if swath_solver is not None and field.drone.motion == "stop-and-turn":
        return swath_tour_then_split(
            plan_open, field, seed=seed, budget_s=budget_s, watch=watch, solver=swath_solver
        )
    info = {
        "method": f"sweep sectors, each a loop by {loop_kind}, then planners.split",
        "limits": "cluster first (sweep sectors of equal dose), route each sector as a loop "
        f"({loop_kind}), split second (planners.split)",
        "params": params,
    }
    return plan_by_sweep(
        field,
        loops,
        plan_open,
        name=name,
        seed=seed,
        budget_s=budget_s,
        watch=watch,
        info=info,
        polish=polish,
        objective=objective,
    )
