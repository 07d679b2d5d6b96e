"""Route first, cluster second: the optimal split of a visiting order into sorties.

``split(field, order)`` takes a visiting order (the start first, every target once) and inserts
the returns to the station that minimise the mission time (flight time plus one turnaround per
refill) under the field's tank, battery and motion model. It is Bellman's shortest path over
the order's positions (Beasley 1983; Prins 2004): ``best[j] = min_i best[i - 1] + turnaround *
[i > 1] + sortie(i, j)`` over the sorties ``o_i .. o_j`` that fit the tank and the battery.

The sortie times are exact, in O(1) each after an O(n) pass:

* paper model: ``(d(s, o_i) + P[j] - P[i] + d(o_j, s)) / v`` with ``P`` the prefix sums of the
  order's legs;
* stop-and-turn: the order's polyline is cut into straight runs once
  (:func:`agri_gym.motion.split_runs`); a sortie flies the out-leg from the station, the runs
  from ``o_i`` to ``o_j`` (whole runs from a prefix sum, the partial first and last run by
  length) and the leg home, and the out-leg's last run (or the leg home's first) merges with the
  sortie's first (last) run when their headings agree, as the scorer would merge them.

Run times come from :func:`agri_gym.motion.rest_to_rest_time_s`, the motion module's own
formula, so the split optimises exactly what :func:`agri_gym.score_tour` reports (the tests
check it against brute force over every split).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agri_gym import Field, motion
from agri_gym.mission import LIMIT_RTOL

__all__ = ["split"]


def _check_order(field: Field, order: Sequence[int]) -> np.ndarray:
    arr = np.asarray(list(order), dtype=np.int64)
    if arr.ndim != 1 or arr.size == 0 or arr[0] != field.start:
        raise ValueError(f"split: the order must start at the start cell {field.start}")
    if arr.size != field.n_targets:
        raise ValueError(
            f"split: the order has {arr.size} cells, the field {field.n_targets} targets "
            "(start first, every target once, no returns)"
        )
    pos = field.target_position
    if ((arr < 0) | (arr >= field.n_cells)).any() or (pos[arr] < 0).any():
        raise ValueError("split: the order may hold target cells only")
    if np.unique(arr).size != arr.size:
        raise ValueError("split: the order visits a target twice")
    return arr


def _same_heading(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    cross = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    dot = (u * w).sum(axis=-1)
    return np.asarray(np.arctan2(np.abs(cross), dot) <= motion.HEADING_TOL_RAD)


class _SortieTimes:
    """Exact flight time of the sortie station, o_i .. o_j, station (1-based i <= j)."""

    def __init__(self, field: Field, order: np.ndarray) -> None:
        self.field = field
        drone = field.drone
        self.paper = drone.motion == "paper"
        self.v = drone.speed_mps
        body = order[1:]
        m = body.size
        station = np.full(m, field.start, dtype=np.int64)
        self.d_home = np.concatenate([[0.0], field.leg_distances_m(station, body)])
        legs = field.leg_distances_m(body[:-1], body[1:]) if m > 1 else np.zeros(0)
        self.prefix = np.concatenate([[0.0, 0.0], np.cumsum(legs)])  # prefix[k]: o_1 .. o_k
        if self.paper:
            return
        # the order's own polyline, cut into runs once
        points, leg_end = motion.tour_polyline(field, body)
        self.vertex = np.concatenate([[0, 0], leg_end]) if m > 1 else np.zeros(2, np.int64)
        seg_run, length, _ = motion.split_runs(points)
        cum = np.concatenate([[0.0], np.cumsum(length)])
        self.cum = cum
        self.seg_run = seg_run
        seg = np.diff(points, axis=0)
        self.heading = seg / np.where(length > 0, length, 1.0)[:, None]
        if seg_run.size:
            first_seg = np.flatnonzero(np.diff(np.concatenate([[-1], seg_run])) > 0)
            last_vertex = np.concatenate([first_seg[1:], [len(points) - 1]])
            self.run_start = cum[first_seg]
            self.run_end = cum[last_vertex]
            run_len = self.run_end - self.run_start
            self.full = np.concatenate([[0.0], np.cumsum(self._rt(run_len))])
        # each out-leg station -> o_k: its last run (length, heading) and the time before it
        self.last_len = np.zeros(m + 1)
        self.last_dir = np.zeros((m + 1, 2))
        self.rest = np.zeros(m + 1)
        self.one_way = np.zeros(m + 1)
        for k in range(1, m + 1):
            leg, _ = motion.tour_polyline(field, [field.start, int(body[k - 1])])
            leg_run, leg_len, _ = motion.split_runs(leg)
            runs = np.bincount(leg_run, weights=leg_len)
            times = self._rt(runs)
            last_seg = leg[-1] - leg[-2]
            self.last_len[k] = runs[-1]
            self.last_dir[k] = last_seg / np.hypot(*last_seg)
            self.one_way[k] = times.sum()
            self.rest[k] = self.one_way[k] - times[-1]

    def _rt(self, d: np.ndarray) -> np.ndarray:
        drone = self.field.drone
        return motion.rest_to_rest_time_s(d, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)

    def distance_lower_bound(self, i: int, j: np.ndarray) -> np.ndarray:
        """Sortie length / v: never more than its time, and non-decreasing in ``j``."""
        return (self.d_home[i] + self.prefix[j] - self.prefix[i] + self.d_home[j]) / self.v

    def times(self, i: int, j: np.ndarray) -> np.ndarray:
        if self.paper:
            return self.distance_lower_bound(i, j)
        out = np.empty(j.size)
        alone = j == i
        out[alone] = 2.0 * self.one_way[i]
        jj = j[~alone]
        if jj.size == 0:
            return out
        vi = int(self.vertex[i])
        vj = self.vertex[jj]
        li, lj = self.last_len[i], self.last_len[jj]
        merge_front = bool(_same_heading(self.last_dir[i], self.heading[vi]))
        merge_back = _same_heading(self.heading[vj - 1], -self.last_dir[jj])
        r1 = int(self.seg_run[vi])
        r2 = self.seg_run[vj - 1]
        one = r2 == r1
        first = np.where(one, self.cum[vj] - self.cum[vi], self.run_end[r1] - self.cum[vi])
        last = np.where(one, 0.0, self.cum[vj] - self.run_start[r2])
        middle = np.where(one, 0.0, self.full[r2] - self.full[np.minimum(r1 + 1, r2)])
        # the front: the out-leg's last run joins the sortie's first run when straight on
        if merge_front:
            front = np.zeros(jj.size)
            first = first + li
        else:
            front = self._rt(np.full(jj.size, li))
        # the back: the leg home's first run joins the sortie's last run (or its only run)
        back_joins_first = one & merge_back
        first = np.where(back_joins_first, first + lj, first)
        last = np.where(~one & merge_back, last + lj, last)
        home = np.where(merge_back, 0.0, self._rt(lj))
        last_t = np.where(one, 0.0, self._rt(last))
        out[~alone] = (
            self.rest[i] + self.rest[jj] + front + self._rt(first) + middle + last_t + home
        )
        return out


def split(field: Field, order: Sequence[int]) -> tuple[int, ...]:
    """The optimal split of ``order`` into sorties, as a flat tour ending at the start.

    Args:
        field: the field, its drone's ``tank_l``, ``battery_s``, ``turnaround_s`` and motion.
        order: the start first, then every other target once, no returns.

    Returns:
        ``order`` itself when nothing is limited; otherwise the tour with the returns to the
        start inserted, ending at the start, of least mission time among all splits of
        ``order``.

    Raises:
        ValueError: a malformed order, or one no split can fly (its first target can't share
            a sortie with the start's own dose, say).
    """
    arr = _check_order(field, order)
    drone = field.drone
    if not drone.limited or arr.size == 1:
        return tuple(int(c) for c in arr) if not drone.limited else (field.start, field.start)
    m = arr.size - 1
    pos = field.target_position
    dose = field.target_dose_l[pos[arr]].copy()
    dose_prefix = np.concatenate([[0.0], np.cumsum(dose[1:])])  # o_1 .. o_k
    start_dose = float(dose[0])
    tank = np.inf if drone.tank_l is None else drone.tank_l * (1 + LIMIT_RTOL)
    battery = np.inf if drone.battery_s is None else drone.battery_s * (1 + LIMIT_RTOL)
    sortie = _SortieTimes(field, arr)
    best = np.full(m + 1, np.inf)
    best[0] = 0.0
    came_from = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, m + 1):
        if not np.isfinite(best[i - 1]):
            continue
        carried = dose_prefix[i:] - dose_prefix[i - 1] + (start_dose if i == 1 else 0.0)
        n_fit = int(np.searchsorted(carried, tank, side="right"))
        j = np.arange(i, i + n_fit)
        if j.size and np.isfinite(battery):
            j = j[: int(np.searchsorted(sortie.distance_lower_bound(i, j), battery, "right"))]
        if j.size == 0:
            continue
        t = sortie.times(i, j)
        ok = t <= battery
        cand = best[i - 1] + (drone.turnaround_s if i > 1 else 0.0) + t
        better = ok & (cand < best[j])
        best[j[better]] = cand[better]
        came_from[j[better]] = i
    if not np.isfinite(best[m]):
        raise ValueError(
            "split: no split of this order fits the tank and the battery (its first target "
            "cannot share the first sortie with the start's own dose)"
        )
    cuts: list[tuple[int, int]] = []
    end = m
    while end > 0:
        begin = int(came_from[end])
        cuts.append((begin, end))
        end = begin - 1
    tour = [field.start]
    for begin, end in reversed(cuts):
        tour.extend(int(c) for c in arr[begin : end + 1])
        tour.append(field.start)
    return tuple(tour)
