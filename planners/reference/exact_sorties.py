"""Proven-optimal missions (tank, dose, battery): every subset's best sortie, then a partition.

A mission is a partition of the targets into sorties, each flown station -> its targets ->
station in its own best order, the first also carrying the start's dose; its time is the sum of
the sorties' flight times plus ``turnaround_s`` per refill. Two exact DPs, both ``O(3^m)`` or
``O(2^m ...)`` in the ``m = n - 1`` targets besides the start:

1. the least flight time of a sortie over *every* subset ``T`` at once, from one DP from the
   station that fills every subset: Held-Karp (``dp[T, last] + t(last, station)``) under
   ``"paper"``, the subset x last x run-anchor DP of :mod:`planners.reference.exact_motion` (the leg
   home and the landing close the open run) under ``"stop-and-turn"``; a subset is a sortie when its
   dose fits the tank and its least time fits the battery (the least time is the sortie's best
   order, so no other order fits where it does not);
2. the partition: ``h[R] = min over sorties T of R holding R's lowest target of
   time[T] + turnaround + h[R minus T]``, and the mission ``min over first sorties T1 (the start's
   dose added) of time[T1] + h[rest]``.

Both are exact, so the mission is optimal under the scorer's own rules (tests check it against
the best split of every visiting order). Measured here (paper / stop-and-turn): 0.01-0.04 s at
12 targets, 0.2 / 0.7 s at 15, 0.7 / 1.6 s at 16.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from agri_gym.costs import travel_time_matrix
from agri_gym.energy_costs import battery_j, most_power_w, sorties_energy_j
from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL
from planners.reference.exact_motion import anchor_dp, walk_back
from planners.reference.held_karp import held_karp_table, held_karp_walk

__all__ = ["best_partition", "optimal_mission", "optimal_mission_report", "tank_masks"]


def _sortie_times(
    field: Field, others: np.ndarray, deadline: float | None
) -> tuple[np.ndarray, Callable[[int], list[int]]] | None:
    """The least sortie time of every subset of ``others``, and the order that flies it.

    ``others`` are the target positions but the start's; bit ``k`` of a subset is ``others[k]``.
    """
    start = int(field.target_position[field.start])
    m = others.size
    if field.drone.motion == "paper":
        times = travel_time_matrix(field)
        dp, parent, hk_others = held_karp_table(times, start)
        closing = dp + times[hk_others, start][None, :]
        closing[0] = np.inf
        last = np.argmin(closing, axis=1)
        best = closing[np.arange(1 << m), last]
        best[0] = 0.0

        def order_of(mask: int) -> list[int]:
            return held_karp_walk(parent, hk_others, mask, int(last[mask]))

        return best, order_of
    found = anchor_dp(field, deadline)
    if found is None:
        return None
    dp, tab = found
    add, new_anchor, close = tab["add"], tab["new_anchor"], tab["close"]
    # fly home from (last, anchor), then land: the open run closes at the station
    home = add[:, :, start] + close[start][new_anchor[:, :, start]]  # (n, P)
    # full-mask index of a subset of the others: spread its bits around the start's bit
    sub = np.arange(1 << m)
    full_mask = np.full(sub.shape, 1 << start, dtype=np.int64)
    for k, pos in enumerate(others.tolist()):
        full_mask |= ((sub >> k) & 1) << pos
    total = dp[full_mask] + home[None, :, :]  # (2^m, n, P)
    flat = total.reshape(total.shape[0], -1)
    arg = np.argmin(flat, axis=1)
    best = flat[np.arange(flat.shape[0]), arg]
    best[0] = 0.0

    def anchor_order_of(mask: int) -> list[int]:
        last, anchor = np.unravel_index(int(arg[mask]), total.shape[1:])
        path = walk_back(dp, tab, int(full_mask[mask]), int(last), int(anchor), start)
        return path[1:]

    return best, anchor_order_of


def optimal_mission(field: Field, deadline: float | None = None) -> tuple[int, ...] | None:
    """The optimal mission as a flat tour (start first, returns inserted, ending at the start).

    ``None`` when ``deadline`` (a ``time.perf_counter()`` value) passes first. The field must be
    limited (a finite tank or battery) and serviceable
    (:func:`agri_gym.sorties.check_serviceable`). :func:`optimal_mission_report` also says
    whether the mission is proven optimal.
    """
    found = optimal_mission_report(field, deadline)
    return None if found is None else found[0]


def _fits_battery_wh(field: Field, ok: np.ndarray, best: np.ndarray, order_of: Callable) -> int:
    """Drop from ``ok`` (in place) the subsets whose least-time order is over ``battery_wh``.

    Only the subsets whose least time could bind (at the drone's most power) are priced.
    Returns how many were dropped.
    """
    cap_j = battery_j(field.drone)
    maybe = np.flatnonzero(ok & (best * most_power_w(field) > cap_j))
    if maybe.size == 0:
        return 0
    targets = field.targets
    orders = [[int(targets[pos]) for pos in order_of(int(mask))] for mask in maybe.tolist()]
    over = maybe[sorties_energy_j(field, orders) > cap_j]
    ok[over] = False
    return int(over.size)


def optimal_mission_report(
    field: Field, deadline: float | None = None
) -> tuple[tuple[int, ...], bool] | None:
    """:func:`optimal_mission` and whether it is proven optimal.

    With ``battery_wh`` (a drone with a power model), a subset whose least-time order is over the
    battery is not flown as a sortie (its other orders are not searched), so the mission is
    valid; it is proven optimal only when no subset was dropped so.
    """
    drone = field.drone
    if not drone.limited:
        raise ValueError("optimal_mission: the field's drone has no tank or battery limit")
    start = int(field.target_position[field.start])
    n = field.n_targets
    others = np.array([k for k in range(n) if k != start], dtype=np.int64)
    m = others.size
    if m == 0:
        return (field.start,), True
    found = _sortie_times(field, others, deadline)
    if found is None:
        return None
    best, order_of = found
    ok, ok_first = tank_masks(field, others)
    if drone.battery_s is not None:
        fits = best <= drone.battery_s * (1 + LIMIT_RTOL)
        ok &= fits
        ok_first &= fits
    ok[0] = ok_first[0] = False
    dropped = 0
    if drone.battery_wh is not None and drone.has_energy_model:
        dropped = _fits_battery_wh(field, ok, best, order_of)
        ok_first &= ok
    turnaround = drone.turnaround_s
    cost = np.where(ok, best + turnaround, np.inf)
    sorties = best_partition(cost, np.where(ok_first, best, np.inf), deadline)
    if sorties is None:
        return None
    targets = field.targets
    tour = [field.start]
    for mask in sorties:
        tour.extend(int(targets[pos]) for pos in order_of(mask))
        tour.append(field.start)
    return tuple(tour), dropped == 0


def tank_masks(field: Field, others: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which subsets of ``others`` (bitmasks) fit the tank as a later / as the first sortie.

    The first sortie also carries the start's dose; the empty subset fits neither.
    """
    m = others.size
    start = int(field.target_position[field.start])
    sub = np.arange(1 << m)
    dose = field.target_dose_l
    dose_of = np.zeros(1 << m)
    for k, pos in enumerate(others.tolist()):
        dose_of += ((sub >> k) & 1) * dose[pos]
    ok = np.ones(1 << m, dtype=bool)
    ok_first = np.ones(1 << m, dtype=bool)
    tank = field.drone.tank_l
    if tank is not None:
        cap = tank * (1 + LIMIT_RTOL)
        ok &= dose_of <= cap
        ok_first &= dose_of + dose[start] <= cap
    ok[0] = ok_first[0] = False
    return ok, ok_first


def best_partition(
    cost: np.ndarray, first_cost: np.ndarray, deadline: float | None = None
) -> list[int] | None:
    """The partition of every target into sorties of least total cost (exact, ``O(3^m)``).

    Args:
        cost: ``cost[T]`` for each subset ``T`` of the ``m`` targets besides the start (a
            bitmask), the cost of ``T`` flown as a later sortie (``inf`` where it cannot be one).
        first_cost: the same for ``T`` flown as the first sortie (which also carries the
            start's dose).
        deadline: a ``time.perf_counter()`` value; ``None`` is returned once it passes.

    Returns:
        The sorties' subsets, the first sortie first.

    Raises:
        ValueError: no partition has a finite cost.
    """
    size = cost.shape[0]
    full = size - 1
    costs = cost.tolist()
    # h[R]: least cost of the sorties after the first that serve R
    h = [0.0] * size
    choice = [0] * size
    for rest in range(1, size):
        if deadline is not None and rest & 0xFFF == 0 and time.perf_counter() > deadline:
            return None
        low = rest & -rest
        others_bits = rest ^ low
        best_value, best_t = float("inf"), 0
        sub_t = others_bits
        while True:
            t = sub_t | low
            value = costs[t] + h[rest ^ t]
            if value < best_value:
                best_value, best_t = value, t
            if sub_t == 0:
                break
            sub_t = (sub_t - 1) & others_bits
        h[rest], choice[rest] = best_value, best_t
    rest_cost = np.asarray(h)[full ^ np.arange(size)]
    first = int(np.argmin(first_cost + rest_cost))
    if not np.isfinite(first_cost[first] + rest_cost[first]):
        raise ValueError("optimal_mission: no mission fits the limits (check_serviceable first)")
    sorties = [first]
    rest = full ^ first
    while rest:
        sorties.append(choice[rest])
        rest ^= choice[rest]
    return sorties
