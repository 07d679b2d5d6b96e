"""Motion models: the one place that turns a flown path into seconds.

The scorer (:mod:`agri_gym.tour`) asks this module how long a path takes; nothing else in the
project converts a path into time. Two models, chosen by ``field.drone.motion``:

``"paper"``
    distance / speed, no cost for turning (the paper's model, the default).
``"stop-and-turn"``
    a multirotor flying waypoints. The flown path is the polyline through the waypoints (cell
    centres plus the bend points of obstacle detours). Consecutive segments with the same
    heading (collinear, same direction, within :data:`HEADING_TOL_RAD`) form one straight
    *run*; the UAV stops at every change of heading and is at rest at the start and the end.
    Each run of length ``d`` is flown rest to rest:

    * trapezoid (``jerk_mps3=None``): ``t(d) = d/v + v/a`` if ``d >= v^2/a``, else
      ``2 sqrt(d/a)``;
    * S-curve (``jerk_mps3=j``): the time-optimal rest-to-rest profile with ``|jerk| <= j``,
      ``|accel| <= a``, ``speed <= v`` (seven phases of constant jerk; see :func:`speed_phases`).
      With ``v j >= a^2`` a long run takes ``d/v + v/a + a/j``; the cases where ``v`` or ``a``
      is not reached are in :func:`rest_to_rest_time_s`.

    Flight time = the sum over runs. A zero-length segment (a cell repeated in a row) has no
    heading: it neither ends nor extends a run.

Planners never score, and they read their costs from :mod:`agri_gym.costs` (built on this
module): :func:`tour_time_s` is the exact objective (the numbers :func:`agri_gym.score_tour`
reports), and :func:`agri_gym.costs.path_cost_terms` decomposes it into terms over two, three
and four consecutive cells for formulations that need local terms (QUBO, DP, GA,
decomposition).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from agri_gym.drone import DroneSpec

if TYPE_CHECKING:
    from agri_gym.field import Field

__all__ = [
    "HEADING_TOL_RAD",
    "PathTiming",
    "full_run_m",
    "is_detour",
    "leg_times_s",
    "out_and_back_times_s",
    "path_positions",
    "path_timing",
    "rest_to_rest_time_s",
    "run_overhead_s",
    "same_heading",
    "speed_phases",
    "speed_phases_many",
    "split_runs",
    "stop_overhead_s",
    "tour_polyline",
    "tour_time_s",
]

#: Two consecutive segments belong to one run when their headings differ by at most this.
HEADING_TOL_RAD = 1e-9
# A leg whose obstacle-aware distance exceeds the straight distance by more than this (relative)
# is looked up as a detour polyline. False alarms only cost time (a collinear polyline merges
# back into one run), so the threshold sits just above the rounding of the two distances.
_DETOUR_RTOL = 1e-13


def same_heading(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Whether directions ``u`` and ``w`` (both ``(..., 2)``) agree within the heading tolerance.

    The one test for "the run goes straight on" (the scorer's runs, the split's sorties and the
    planners' turn terms use it alike).
    """
    cross = np.abs(u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0])
    dot = u[..., 0] * w[..., 0] + u[..., 1] * w[..., 1]
    # arctan2(|cross|, dot) <= tol without the arctan (a local search asks millions of times):
    # a positive dot and |cross| / dot <= tan(tol) = tol (to far below a double's precision
    # at 1e-9), or two zero vectors (arctan2(0, 0) = 0)
    return np.asarray(np.where(dot > 0, cross <= HEADING_TOL_RAD * dot, (cross == 0) & (dot == 0)))


def is_detour(distance_m: float | np.ndarray, straight_m: float | np.ndarray) -> np.ndarray:
    """Whether a leg of flight distance ``distance_m`` bends around an obstacle (vectorised).

    The one test for it (the scorer's polyline and the env's running flight use it alike).
    """
    return np.asarray(distance_m > straight_m * (1.0 + _DETOUR_RTOL) + 1e-12)


# Bend points of detour legs already looked up, per field: a detour's path costs far more than
# its distance, and the env, the GA and the bench score the same legs again and again.
_WAYPOINTS: weakref.WeakKeyDictionary[Field, dict[tuple[int, int], list[tuple[float, float]]]] = (
    weakref.WeakKeyDictionary()
)
_WAYPOINT_CACHE_MAX = 500_000


# ------------------------------------------------------------------------- one run, rest to rest
def _accel_time(v: float, a: float, j: float | None) -> float:
    """Time to reach cruise speed from rest (and to brake from it)."""
    if j is None:
        return v / a
    return v / a + a / j if v * j >= a * a else 2.0 * math.sqrt(v / j)


def full_run_m(drone: DroneSpec) -> float:
    """Shortest run that reaches cruise speed (``v^2/a`` for the trapezoid)."""
    return drone.speed_mps * _accel_time(drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)


def stop_overhead_s(drone: DroneSpec) -> float:
    """What one stop costs on a long run: ``t(d) - d/v`` for ``d >= full_run_m`` (``v/a``)."""
    return _accel_time(drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)


def rest_to_rest_time_s(
    distance_m: float | np.ndarray, speed: float, accel: float, jerk: float | None = None
) -> np.ndarray:
    """Time-optimal rest-to-rest time of straight runs (vectorised over ``distance_m``).

    Trapezoid: ``d/v + v/a`` when ``d >= v^2/a``, else ``2 sqrt(d/a)``. S-curve with jerk
    ``j``: ``T_a`` = the time to reach ``v`` (``v/a + a/j`` if ``v j >= a^2``, else
    ``2 sqrt(v/j)``); ``d >= v T_a``: ``d/v + T_a``; else the peak speed ``v_p < v`` is
    reached with acceleration ``a`` if ``d >= 2 a^3/j^2`` (``v_p^2/a + v_p a/j = d``, time
    ``2 (v_p/a + a/j)``), otherwise with pure jerk phases (time ``4 (d / 2j)^(1/3)``).
    """
    d = np.asarray(distance_m, dtype=float)
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError("run distances must be finite and non-negative")
    v, a = float(speed), float(accel)
    ta = _accel_time(v, a, jerk)
    long = d >= v * ta
    if jerk is None:
        return np.where(long, d / v + ta, 2.0 * np.sqrt(d / a))
    j = float(jerk)
    # v_p from v_p^2/a + v_p a/j = d, written without cancellation for large j.
    root = np.sqrt((a * a / j) ** 2 + 4.0 * a * d)
    vp = 2.0 * a * d / np.where(root > 0, a * a / j + root, 1.0)
    mid = 2.0 * (vp / a + a / j)
    short = 4.0 * np.cbrt(d / (2.0 * j))
    return np.where(long, d / v + ta, np.where(d >= 2.0 * a**3 / j**2, mid, short))


def run_overhead_s(distance_m: float | np.ndarray, drone: DroneSpec) -> np.ndarray:
    """``t(d) - d/v`` under the drone's stop-and-turn profile: the price of the run's stops.

    Zero at ``d = 0``, concave on ``[0, full_run_m]`` and equal to :func:`stop_overhead_s`
    from :func:`full_run_m` on. Trapezoid: non-decreasing, so never above ``v/a``. S-curve:
    in the pure-jerk regime ``dt/dd = (2/3) / v_p``, so the overhead peaks *above* its
    long-run value for runs a little shorter than :func:`full_run_m` (``tests/test_motion.py``
    checks these on a fine grid).
    """
    d = np.asarray(distance_m, dtype=float)
    t = rest_to_rest_time_s(d, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)
    return t - d / drone.speed_mps


def speed_phases(
    distance_m: float, speed: float, accel: float, jerk: float | None = None
) -> tuple[tuple[float, float, float], ...]:
    """The profile of one rest-to-rest run as ``(duration_s, accel_at_start, jerk)`` phases.

    Trapezoid: accelerate at ``a``, cruise, brake at ``a`` (3 phases). S-curve: the seven
    constant-jerk phases ``+j, 0, -j, cruise, -j, 0, +j`` (durations may be zero). For drawing
    and for checking the closed form; the scorer uses :func:`rest_to_rest_time_s`.
    """
    d, v, a = float(distance_m), float(speed), float(accel)
    if not math.isfinite(d) or d < 0:
        raise ValueError(f"distance_m must be finite and non-negative, got {distance_m!r}")
    if jerk is None:
        vp = min(v, math.sqrt(a * d))
        if vp == 0.0:
            return ((0.0, a, 0.0), (0.0, 0.0, 0.0), (0.0, -a, 0.0))
        t1 = vp / a
        return ((t1, a, 0.0), (d / vp - t1, 0.0, 0.0), (t1, -a, 0.0))
    j = float(jerk)
    if d >= v * _accel_time(v, a, j):
        vp = v
    elif d >= 2.0 * a**3 / j**2:
        vp = 2.0 * a * d / (a * a / j + math.sqrt((a * a / j) ** 2 + 4.0 * a * d))
    else:
        vp = j * (d / (2.0 * j)) ** (2.0 / 3.0)
    ap = min(a, math.sqrt(vp * j))
    if ap == 0.0:
        return tuple((0.0, 0.0, s * j) for s in (1, 0, -1, 0, -1, 0, 1))
    t1 = ap / j
    t2 = max(0.0, vp / ap - t1)
    t4 = max(0.0, d / vp - (2.0 * t1 + t2))
    return (
        (t1, 0.0, j),
        (t2, ap, 0.0),
        (t1, ap, -j),
        (t4, 0.0, 0.0),
        (t1, 0.0, -j),
        (t2, -ap, 0.0),
        (t1, -ap, j),
    )


def speed_phases_many(
    distance_m: np.ndarray, speed: float, accel: float, jerk: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`speed_phases` of many runs at once: ``(duration, accel_at_start, jerk)``.

    Each is ``(R, 3)`` for the trapezoid and ``(R, 7)`` for the S-curve, row ``r`` the phases
    of a run of ``distance_m[r]`` metres, the same numbers as :func:`speed_phases` gives one by
    one (``tests/test_energy_planning.py`` checks it).
    """
    d = np.asarray(distance_m, dtype=float)
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError("run distances must be finite and non-negative")
    v, a = float(speed), float(accel)
    if jerk is None:
        vp = np.minimum(v, np.sqrt(a * d))
        moving = vp > 0.0
        t1 = np.where(moving, vp / a, 0.0)
        cruise = np.where(moving, d / np.where(moving, vp, 1.0) - t1, 0.0)
        duration = np.stack([t1, cruise, t1], axis=1)
        a0 = np.broadcast_to(np.array([a, 0.0, -a]), duration.shape)
        return duration, np.where(moving[:, None], a0, a0), np.zeros(duration.shape)
    j = float(jerk)
    root = np.sqrt((a * a / j) ** 2 + 4.0 * a * d)
    vp = np.where(
        d >= v * _accel_time(v, a, j),
        v,
        np.where(
            d >= 2.0 * a**3 / j**2,
            2.0 * a * d / np.where(root > 0, a * a / j + root, 1.0),
            j * (d / (2.0 * j)) ** (2.0 / 3.0),
        ),
    )
    ap = np.minimum(a, np.sqrt(vp * j))
    moving = ap > 0.0
    t1 = np.where(moving, ap / j, 0.0)
    t2 = np.where(moving, np.maximum(0.0, vp / np.where(moving, ap, 1.0) - t1), 0.0)
    t4 = np.where(moving, np.maximum(0.0, d / np.where(moving, vp, 1.0) - (2.0 * t1 + t2)), 0.0)
    duration = np.stack([t1, t2, t1, t4, t1, t2, t1], axis=1)
    zero = np.zeros(d.shape)
    a0 = np.stack([zero, ap, ap, zero, zero, -ap, -ap], axis=1)
    jerks = np.broadcast_to(np.array([j, 0.0, -j, 0.0, -j, 0.0, j]), duration.shape)
    return duration, a0, np.asarray(jerks)


# ---------------------------------------------------------------------------- a whole polyline
def split_runs(
    points: np.ndarray, stop_at: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Group the segments of a polyline into straight runs.

    Args:
        points: ``(P, 2)`` vertices in metres.
        stop_at: optional ``(P,)`` booleans: vertices where the UAV must stop even if the path
            goes on straight (a landing at the station).

    Returns:
        ``(segment_run, lengths, n_runs)``: the run index of every segment (``P - 1``), the
        segment lengths, and the number of runs (0 when every segment has zero length).
    """
    pts = np.asarray(points, dtype=float)
    seg = np.diff(pts, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    idx = np.flatnonzero(length > 0)
    if idx.size == 0:
        return np.zeros(seg.shape[0], dtype=np.int64), length, 0
    u = seg[idx]
    cross = u[1:, 0] * u[:-1, 1] - u[1:, 1] * u[:-1, 0]
    dot = (u[1:] * u[:-1]).sum(axis=1)
    new_run = np.ones(idx.size, dtype=bool)
    new_run[1:] = np.arctan2(np.abs(cross), dot) > HEADING_TOL_RAD
    if stop_at is not None:
        stops = np.concatenate([[0], np.cumsum(np.asarray(stop_at, dtype=bool))])
        # a stop at any vertex from the end of the previous moving segment to this one's start
        new_run[1:] |= stops[idx[1:] + 1] > stops[idx[:-1] + 1]
    run_nz = np.cumsum(new_run) - 1
    seg_run = np.full(seg.shape[0], -1, dtype=np.int64)
    seg_run[idx] = run_nz
    seg_run = np.maximum.accumulate(seg_run)
    seg_run[seg_run < 0] = 0
    return seg_run, length, int(run_nz[-1]) + 1


@dataclass(frozen=True)
class PathTiming:
    """How long a polyline takes under a motion model.

    Attributes:
        flight_time_s: total time, at rest at both ends.
        runs: number of straight runs (pure geometry, the same under both models).
        run_lengths_m: length of each run.
        vertex_times_s: for every vertex, the flight time of the path cut there (as if the
            UAV stopped there); the last entry is ``flight_time_s``.
    """

    flight_time_s: float
    runs: int
    run_lengths_m: np.ndarray
    vertex_times_s: np.ndarray


def path_timing(
    points: np.ndarray, drone: DroneSpec, stop_at: np.ndarray | None = None
) -> PathTiming:
    """Time a polyline (``(P, 2)`` metres) under ``drone.motion``; see :func:`split_runs`."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must be a (P, 2) array, got shape {pts.shape}")
    seg_run, length, n_runs = split_runs(pts, stop_at)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    if n_runs == 0:
        return PathTiming(0.0, 0, np.zeros(0), np.zeros(len(pts)))
    # first vertex of each run, and the cumulative length there
    first_seg = np.flatnonzero(np.diff(np.concatenate([[-1], seg_run])) > 0)
    base = cum[first_seg]
    partial = cum[1:] - base[seg_run]
    last_vertex = np.concatenate([first_seg[1:], [len(pts) - 1]])
    run_len = cum[last_vertex] - base
    if drone.motion == "paper":
        times = cum / drone.speed_mps
        return PathTiming(float(times[-1]), n_runs, run_len, times)
    v, a, j = drone.speed_mps, drone.accel_mps2, drone.jerk_mps3
    done = np.concatenate([[0.0], np.cumsum(rest_to_rest_time_s(run_len, v, a, j))])
    times = np.concatenate([[0.0], done[seg_run] + rest_to_rest_time_s(partial, v, a, j)])
    return PathTiming(float(times[-1]), n_runs, run_len, times)


def _run_distance(elapsed: np.ndarray, length: float, drone: DroneSpec) -> np.ndarray:
    """Distance flown ``elapsed`` seconds into a rest-to-rest run of ``length`` metres."""
    out = np.zeros(elapsed.shape)
    t0, v, s = 0.0, 0.0, 0.0
    for duration, a0, jerk in speed_phases(length, drone.speed_mps, drone.accel_mps2,
                                           drone.jerk_mps3):  # fmt: skip
        tau = np.clip(elapsed - t0, 0.0, duration)
        inside = elapsed >= t0
        out = np.where(inside, s + v * tau + 0.5 * a0 * tau**2 + jerk * tau**3 / 6.0, out)
        s += v * duration + 0.5 * a0 * duration**2 + jerk * duration**3 / 6.0
        v = max(v + a0 * duration + 0.5 * jerk * duration**2, 0.0)
        t0 += duration
    return np.minimum(out, length)


def path_positions(
    points: np.ndarray, drone: DroneSpec, times_s: np.ndarray, stop_at: np.ndarray | None = None
) -> np.ndarray:
    """Where the UAV is at each of ``times_s`` (seconds from the start) along a polyline.

    The same motion as :func:`path_timing`: constant speed under ``"paper"``; each straight run
    flown rest to rest under ``"stop-and-turn"``. Before the start it is at the first vertex,
    after the end at the last. Returns ``(len(times_s), 2)`` metres.
    """
    pts = np.asarray(points, dtype=float)
    t = np.asarray(times_s, dtype=float).ravel()
    if len(pts) < 2:
        return np.repeat(pts[:1], t.size, axis=0)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if drone.motion == "paper":
        along = np.clip(t, 0.0, None) * drone.speed_mps
    else:
        seg_run, length, n_runs = split_runs(pts, stop_at)
        starts = np.flatnonzero(np.diff(np.concatenate([[-1], seg_run])) > 0)
        run_len = np.add.reduceat(length, starts) if starts.size else np.zeros(0)
        run_time = rest_to_rest_time_s(run_len, drone.speed_mps, drone.accel_mps2,
                                       drone.jerk_mps3)  # fmt: skip
        run_t0 = np.concatenate([[0.0], np.cumsum(run_time)])
        run_s0 = cum[starts] if starts.size else np.zeros(0)
        which = np.clip(np.searchsorted(run_t0, t, side="right") - 1, 0, max(n_runs - 1, 0))
        along = np.zeros(t.size)
        for r in np.unique(which).tolist():
            mask = which == r
            along[mask] = run_s0[r] + _run_distance(t[mask] - run_t0[r], float(run_len[r]), drone)
        along = np.where(t >= run_t0[-1], cum[-1], np.clip(along, 0.0, cum[-1]))
    along = np.clip(along, 0.0, cum[-1])
    return np.stack([np.interp(along, cum, pts[:, 0]), np.interp(along, cum, pts[:, 1])], axis=1)


def tour_polyline(
    field: Field, cells: Sequence[int] | np.ndarray, leg_distances_m: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The flown polyline of a tour of target cells, and the vertex where each leg ends.

    Straight legs come from the cell centres; a leg longer than the straight line is looked up
    with ``field.leg_waypoints_m`` and its bend points are inserted. ``leg_distances_m``
    (``field.leg_distances_m`` of the legs) saves computing them again.

    Returns:
        ``(points, leg_end)``: ``(P, 2)`` vertices in metres and ``(len(cells) - 1,)`` vertex
        indices.
    """
    arr = np.asarray(cells, dtype=np.int64)
    w = field.cell_width_m
    r, c = np.divmod(arr, field.cols)
    centres = np.stack([(c + 0.5) * w, (r + 0.5) * w], axis=1)
    if arr.size < 2:
        return centres, np.zeros(0, dtype=np.int64)
    dist = (
        leg_distances_m if leg_distances_m is not None else field.leg_distances_m(arr[:-1], arr[1:])
    )
    d = np.diff(centres, axis=0)
    euclid = np.hypot(d[:, 0], d[:, 1])
    detour = np.flatnonzero(is_detour(dist, euclid))
    counts = np.zeros(arr.size - 1, dtype=np.int64)
    if detour.size == 0:
        return centres, np.arange(1, arr.size)
    where: list[int] = []
    bends: list[tuple[float, float]] = []
    cache = _WAYPOINTS.setdefault(field, {})
    if len(cache) > _WAYPOINT_CACHE_MAX:
        cache.clear()
    for k in detour.tolist():
        key = (int(arr[k]), int(arr[k + 1]))
        inner = cache.get(key)
        if inner is None:
            inner = cache[key] = field.leg_waypoints_m(*key)[1:-1]
        counts[k] = len(inner)
        where.extend([k + 1] * len(inner))
        bends.extend(inner)
    if not bends:
        return centres, np.arange(1, arr.size)
    points = np.insert(centres, where, np.asarray(bends, dtype=float), axis=0)
    return points, np.arange(1, arr.size) + np.cumsum(counts)


def tour_time_s(field: Field, cells: Sequence[int] | np.ndarray) -> float:
    """Flight time of a tour of *target* cells under the field's motion model.

    The planners' exact objective: the same number :func:`agri_gym.score_tour` reports for a
    tour of targets (under ``"paper"`` up to summation order). Planners optimise it; the
    reported score always comes from the scorer.
    """
    points, _ = tour_polyline(field, cells)
    return path_timing(points, field.drone).flight_time_s


def leg_times_s(field: Field, a_cells: np.ndarray, b_cells: np.ndarray) -> np.ndarray:
    """Flight time of each leg ``a -> b`` flown on its own, at rest at both ends (vectorised).

    The cost of a connection between two straight runs when the UAV stops at both of its ends
    (what :mod:`planners.decompose.swaths` needs): under ``"paper"`` the distance / speed;
    under ``"stop-and-turn"`` one rest-to-rest run for a straight leg and the runs of its
    polyline (:func:`tour_time_s`) for a detour. ``a == b`` takes no time.
    """
    a = np.asarray(a_cells, dtype=np.int64)
    b = np.asarray(b_cells, dtype=np.int64)
    a, b = np.broadcast_arrays(a, b)
    shape = a.shape
    a, b = a.ravel(), b.ravel()
    dist = np.asarray(field.leg_distances_m(a, b), dtype=float)
    drone = field.drone
    if drone.motion == "paper":
        return (dist / drone.speed_mps).reshape(shape)
    out = rest_to_rest_time_s(dist, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)
    w = field.cell_width_m
    straight = w * np.hypot(a % field.cols - b % field.cols, a // field.cols - b // field.cols)
    for k in np.flatnonzero(is_detour(dist, straight)).tolist():
        points, _ = tour_polyline(field, (int(a[k]), int(b[k])), dist[k : k + 1])
        out[k] = path_timing(points, drone).flight_time_s
    return np.asarray(out, dtype=float).reshape(shape)


def out_and_back_times_s(field: Field, cells: np.ndarray) -> np.ndarray:
    """Flight time of the sortie station -> cell -> station for each target cell (vectorised).

    The UAV turns back at the cell (a stop), so it is twice the one-way time, each way a leg
    flown rest to rest (:func:`leg_times_s`).
    """
    cells = np.asarray(cells, dtype=np.int64)
    return 2.0 * leg_times_s(field, np.full(cells.shape, field.start, dtype=np.int64), cells)
