"""What the fleet's post-processing is expected to cost, and its cheap fallbacks.

The exact min-max split (:func:`~planners.fleet.split.minmax_split`) and each piece's best cut
into sorties (:func:`~planners.fleet.split.piece_mission`) build the order's sortie table,
which takes seconds at 3,000+ targets under stop-and-turn. A fleet planner estimates that
(:func:`split_estimate_s`) before it starts it and, when the budget cannot hold it, uses the
labelled fallbacks here instead:

* :func:`quick_mission`: one drone's targets in their order, cut into sorties greedily (each
  sortie takes targets while the tank holds their dose; a sortie over the battery is halved
  until every sortie fits), scored by :func:`agri_gym.score_tour` (a few scorings);
* :func:`quick_split`: the order's greedy sorties shared out into ``K`` consecutive groups of
  balanced time (a linear partition), each group's targets flown by :func:`quick_mission`;
* :func:`sweep_order`: the targets row by row, every other row reversed (a giant order that
  needs no travel-time matrix).

Both fallbacks are valid whenever each target alone fits the tank and the battery (the field's
own condition); the plan is re-scored by :func:`agri_gym.score_fleet` as any other.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence

import numpy as np

from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL
from agri_gym.tour import TourScore, score_tour
from planners.fleet.split import FleetSplit

__all__ = [
    "PIECES_S_PER_TARGET",
    "SPLIT_S_PER_TARGET",
    "UNLIMITED_S_PER_TARGET",
    "load_factor",
    "pieces_estimate_s",
    "quick_mission",
    "quick_split",
    "split_estimate_s",
    "sweep_order",
]

#: Seconds per target of one exact split (the sortie table and the bisection), per motion
#: model (CPU seconds measured on the 2-core machine: 0.75-1.1 ms under stop-and-turn at
#: 1,364-3,471 targets).
SPLIT_S_PER_TARGET = {"stop-and-turn": 0.9e-3, "paper": 0.3e-3}
#: Seconds per target of one exact split without a tank or a battery (open paths: a bisection
#: on whole-path times; 0.22 ms of CPU at 3,471 targets under either motion model).
UNLIMITED_S_PER_TARGET = 0.3e-3
#: Seconds per target of the pieces' sortie tables (:func:`~planners.fleet.split.piece_mission`
#: over every piece: ~0.65 ms of CPU under stop-and-turn, 0.04 ms under the paper model).
PIECES_S_PER_TARGET = {"stop-and-turn": 0.6e-3, "paper": 0.05e-3}
#: Halvings of an over-long sortie before :func:`quick_mission` gives up.
MAX_HALVINGS = 64


def load_factor() -> float:
    """How much slower than alone this machine runs now: the load average per CPU, at least 1.

    The per-target costs are CPU seconds; on a shared machine a stage's wall time is that
    much longer, and the budget is wall-clock.
    """
    try:
        load = os.getloadavg()[0]
    except OSError:  # no load average on this platform
        return 1.0
    return max(1.0, load / (os.cpu_count() or 1))


def split_estimate_s(field: Field) -> float:
    """Expected seconds of one :func:`~planners.fleet.split.minmax_split` of ``field``."""
    if not field.drone.limited:
        return UNLIMITED_S_PER_TARGET * field.n_targets * load_factor()
    return SPLIT_S_PER_TARGET[field.drone.motion] * field.n_targets * load_factor()


def pieces_estimate_s(field: Field) -> float:
    """Expected seconds of :func:`~planners.fleet.split.piece_mission` over all the pieces."""
    if not field.drone.limited:
        return 0.0
    return PIECES_S_PER_TARGET[field.drone.motion] * field.n_targets * load_factor()


def sweep_order(field: Field) -> list[int]:
    """The start, then the other targets row by row, every other row right to left."""
    cols = field.cols
    rest = [int(c) for c in field.targets if c != field.start]
    rest.sort(key=lambda c: (c // cols, c % cols if (c // cols) % 2 == 0 else -(c % cols)))
    return [field.start, *rest]


def _tank_cuts(field: Field, arr: np.ndarray) -> list[tuple[int, int]] | None:
    """Sorties ``(first, last)`` (positions in ``arr``, 1-based) filling the tank greedily."""
    dose = field.target_dose_l[field.target_position[arr]]
    tank = field.drone.tank_l
    limit = np.inf if tank is None else tank * (1 + LIMIT_RTOL)
    cuts: list[tuple[int, int]] = []
    a, carried = 1, float(dose[0])  # the first sortie carries the start's dose
    for i in range(1, arr.size):
        if carried + dose[i] > limit and i > a:
            cuts.append((a, i - 1))
            a, carried = i, 0.0
        carried += float(dose[i])
        if carried > limit:
            return None  # one target alone overflows the tank
    cuts.append((a, arr.size - 1))
    return cuts


def _tour(arr: np.ndarray, cuts: list[tuple[int, int]], start: int) -> tuple[int, ...]:
    out = [start]
    for a, b in cuts:
        out.extend(int(c) for c in arr[a : b + 1])
        out.append(start)
    return tuple(out)


def _greedy_sorties(
    field: Field, arr: np.ndarray
) -> tuple[list[tuple[int, int]], tuple[int, ...], TourScore] | None:
    """The greedy cut of ``arr`` (the start, then targets): its sorties, tour and score."""
    cover = [int(c) for c in arr]
    cuts = _tank_cuts(field, arr)
    if cuts is None:
        return None
    battery = field.drone.battery_s
    limit = np.inf if battery is None else battery * (1 + LIMIT_RTOL)
    for _ in range(MAX_HALVINGS):
        tour = _tour(arr, cuts, field.start)
        score = score_tour(field, tour, cover=cover)
        times = score.sortie_times_s
        if len(times) != len(cuts):
            return None
        over = [s for s, t in enumerate(times) if t > limit]
        if not over:
            return (cuts, tour, score) if score.valid else None
        new: list[tuple[int, int]] = []
        for s, (a, b) in enumerate(cuts):
            if s in over:
                if a == b:
                    return None  # one target alone is over the battery
                mid = (a + b) // 2
                new += [(a, mid), (mid + 1, b)]
            else:
                new.append((a, b))
        cuts = new
    return None


def quick_mission(field: Field, piece: Sequence[int]) -> tuple[float, tuple[int, ...]]:
    """One drone's mission over ``piece`` (the start, then its targets), cut greedily.

    Returns ``(mission time, tour)`` like :func:`~planners.fleet.split.piece_mission`
    (``(inf, ())`` when no greedy cut fits the tank and the battery).
    """
    arr = np.asarray(list(piece), dtype=np.int64)
    if arr.size < 2:
        return 0.0, (field.start,)
    if not field.drone.limited:
        tour = tuple(int(c) for c in arr)
        return float(score_tour(field, tour, cover=list(tour)).mission_time_s), tour
    got = _greedy_sorties(field, arr)
    if got is None:
        return float("inf"), ()
    _, tour, score = got
    return float(score.mission_time_s), tour


def _partition(weights: np.ndarray, k: int) -> list[int]:
    """Cut points of ``weights`` into ``k`` consecutive non-empty groups, least max sum."""
    n = weights.size
    lo, hi = float(weights.max()), float(weights.sum())
    best: list[int] | None = None
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        cuts, total, left = [0], 0.0, k - 1
        for i, w in enumerate(weights):
            if (total + w > mid or n - i <= left) and i > cuts[-1] and left > 0:
                cuts.append(i)
                total, left = 0.0, left - 1
            total += float(w)
        if total <= mid and len(cuts) == k:
            hi, best = mid, cuts
        else:
            lo = mid
        if hi - lo <= 1e-9 * max(hi, 1.0):
            break
    if best is None:  # hi = the whole sum always fits; rounding only
        best = [int(c) for c in np.linspace(0, n, k + 1)[:-1].round()]
    return [*best, n]


def _equal_bounds(m: int, k: int) -> list[int]:
    return [int(b) for b in np.linspace(1, m + 1, k + 1).round()]


def quick_split(field: Field, order: Sequence[int], n_drones: int) -> FleetSplit:
    """``order`` cut into ``n_drones`` consecutive pieces of balanced time, flown greedily.

    The whole order is cut into sorties greedily once (:func:`quick_mission`); the sorties
    (each with its turnaround) are shared out into ``n_drones`` consecutive groups with the
    least longest group; each group's targets are then cut again for its own drone (its first
    sortie carries the start's dose). With fewer sorties than drones (or no limits), the
    pieces have equal target counts.

    Raises:
        ValueError: a piece no greedy cut can fly within the tank and the battery.
    """
    arr = np.asarray([int(c) for c in order], dtype=np.int64)
    m, k = arr.size - 1, n_drones
    bounds = _equal_bounds(m, k)
    got = _greedy_sorties(field, arr) if field.drone.limited else None
    if got is not None and len(got[0]) >= k:
        cuts, _, score = got
        weights = np.asarray(score.sortie_times_s) + field.drone.turnaround_s
        groups = _partition(weights, k)
        bounds = [cuts[g][0] for g in groups[:-1]] + [m + 1]
    tours, times = [], []
    for a, b in itertools.pairwise(bounds):
        t, tour = quick_mission(field, [field.start, *(int(c) for c in arr[a:b])])
        if not tour:
            raise ValueError("quick_split: a piece cannot be flown within the tank and battery")
        tours.append(tour)
        times.append(t)
    return FleetSplit(tuple(tours), tuple(bounds), tuple(times), float(max(times)))
