"""The station a fleet shares: its refill slots, and each sortie's launch time.

:func:`station_schedule` times every sortie of every drone (first come, first served): the
station refills ``station_slots`` drones at a time (``turnaround_s`` each), and a drone that
lands while every slot is busy waits on the ground (``waits_s``). A plan may hold a refilled
drone on the ground until a sortie's launch time (``launches_s``: "not before", the first
sortie's also ``start_s``), so that it meets no other drone in the air; the hold is in its
time (``holds_s``).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = ["StationSchedule", "separation_step_s", "station_schedule"]


@dataclass(frozen=True)
class StationSchedule:
    """When each sortie flies, the station shared.

    Attributes:
        takeoffs_s: each drone's take-off time of each sortie.
        landings_s: each drone's landing time of each sortie (its end for an open path).
        waits_s: each drone's total wait on the ground for a free refill slot.
        holds_s: each drone's total hold on the ground for its sorties' launch times.
    """

    takeoffs_s: tuple[tuple[float, ...], ...]
    landings_s: tuple[tuple[float, ...], ...]
    waits_s: tuple[float, ...]
    holds_s: tuple[float, ...]


def separation_step_s(speed_mps: float, separation_m: float, step_s: float | None) -> float:
    """The separation check's time step: ``step_s``, or one picked from the speed.

    The pick is an eighth of the separation at twice the speed, at most 0.1 s, so that an
    approach closer than 7/8 of the separation is never missed.
    """
    if step_s is not None:
        return float(step_s)
    return min(0.1, max(separation_m, 1e-9) / (16.0 * speed_mps))


def station_schedule(
    flights: Sequence[Sequence[float]],
    start_s: Sequence[float],
    *,
    turnaround_s: float,
    slots: int,
    launches_s: Sequence[Sequence[float]] | None = None,
    choose: Callable[[int, int, float], float] | None = None,
) -> StationSchedule:
    """Take-off and landing times of every sortie (the module docstring's rules).

    Args:
        flights: each drone's sortie flight times.
        start_s: each drone's first take-off.
        turnaround_s: the station's refill time.
        slots: drones refilled at once.
        launches_s: each drone's earliest take-off of each sortie (missing entries: none).
        choose: ``choose(drone, sortie, ready)``, the take-off time (``>= ready``) of a sortie
            whose drone is ready at ``ready``, asked in the queue's order, in place of
            ``launches_s`` (a planner choosing launch times as the queue unfolds).
    """
    n = len(flights)
    takeoffs: list[list[float]] = [[] for _ in range(n)]
    landings: list[list[float]] = [[] for _ in range(n)]
    waits, holds = [0.0] * n, [0.0] * n
    free = [0.0] * slots  # when each slot is next free
    heapq.heapify(free)

    def launch(d: int, k: int, ready: float) -> None:
        go = ready
        if choose is not None:
            go = max(ready, float(choose(d, k, ready)))
        elif launches_s is not None and k < len(launches_s[d]):
            go = max(ready, float(launches_s[d][k]))
        holds[d] += go - ready
        takeoffs[d].append(go)
        heapq.heappush(events, (go + float(flights[d][k]), d, k))

    events: list[tuple[float, int, int]] = []
    for d in range(n):
        if flights[d]:
            launch(d, 0, float(start_s[d]))
    while events:
        landed, d, k = heapq.heappop(events)
        landings[d].append(landed)
        if k + 1 >= len(flights[d]):
            continue
        slot_free = heapq.heappop(free)
        begin = max(landed, slot_free)
        waits[d] += begin - landed
        done = begin + turnaround_s
        heapq.heappush(free, done)
        launch(d, k + 1, done)
    return StationSchedule(
        tuple(tuple(t) for t in takeoffs),
        tuple(tuple(t) for t in landings),
        tuple(waits),
        tuple(holds),
    )
