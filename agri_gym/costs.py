"""What planners read: every flight time a planner optimises, computed from the motion model.

The scorer (:func:`agri_gym.score_tour`) is the one place that reports a time; this module is
the one place planners *read* times from, so that no planner re-assembles the motion model's
primitives on its own. Everything is vectorised over cells or legs:

* :func:`travel_time_matrix` (dense distance / speed between targets, a proxy under
  stop-and-turn), :func:`leg_travel_times_s` (its entries for many legs, no dense matrix),
  :func:`leg_time_s` (one leg), :func:`leg_times_s` (legs flown rest to rest),
  :func:`out_and_back_times_s` (station -> cell -> station);
* :func:`tour_time_s`, the exact flight time of an order of targets;
* :func:`run_times_s`, the rest-to-rest time of straight runs under the field's drone;
* :class:`SortieCosts`, the exact time of every sortie of one order (the split's table);
* :func:`path_cost_terms`, the flight time as local terms over 2, 3 and 4 consecutive targets
  (QUBO, DP and decomposition formulations).
"""

from __future__ import annotations

import math
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np

from agri_gym.field import Field, check_field
from agri_gym.motion import (
    full_run_m,
    is_detour,
    leg_times_s,
    out_and_back_times_s,
    rest_to_rest_time_s,
    run_overhead_s,
    same_heading,
    split_runs,
    stop_overhead_s,
    tour_polyline,
    tour_time_s,
)

__all__ = [
    "NearLegs",
    "PathCostTerms",
    "SortieCosts",
    "leg_time_s",
    "leg_times_s",
    "leg_travel_times_s",
    "out_and_back_times_s",
    "path_cost_terms",
    "run_times_s",
    "tour_time_s",
    "travel_time_matrix",
    "warm_geometry",
]

_GEOMETRY_WARM = False


def warm_geometry() -> float:
    """Load the obstacle-aware distance kernels once per process; returns the seconds it took.

    A field with no-fly cells prices its legs with compiled visibility walks that numba loads
    from its cache on first use (about 1 s here; the first compile on a machine, tens of
    seconds). ``planners.make`` calls this, so that no ``plan()`` budget pays for it: a cold
    0.5 s plan on an obstacle field took 1.24 s before.
    """
    global _GEOMETRY_WARM
    if _GEOMETRY_WARM:
        return 0.0
    _GEOMETRY_WARM = True
    t0 = time.perf_counter()
    tiny = Field.from_ascii("S..#.\n.#...\n...#.")
    targets = np.asarray(tiny.targets)
    travel_time_matrix(tiny)  # the dense walks
    # the same grid without that matrix cached: its legs take the pairwise and one-leg walks
    fresh = Field.from_ascii("S..#.\n.#...\n...#.")
    fresh.leg_distances_m(targets[:3], targets[-3:])  # the pairwise walks
    fresh.leg_distance_m(int(targets[0]), int(targets[-1]))  # the one-leg walk
    fresh.nearest_targets(3)
    fresh.leg_waypoints_m(0, 4)  # the detour's corners: the wall at (0, 3) lies between
    return time.perf_counter() - t0


_T_CACHE: weakref.WeakKeyDictionary[Field, np.ndarray] = weakref.WeakKeyDictionary()


def travel_time_matrix(field: Field) -> np.ndarray:
    """Flight time in seconds between target cells (obstacle-aware distance / drone speed).

    Indexed like ``field.targets`` (row ``k`` is target cell ``field.targets[k]``). Read-only
    and cached per field. Planners optimise against it; they never report a score from it.

    It is distance / speed under *both* motion models: under ``"stop-and-turn"`` it is a
    planner's proxy, not the cost (a leg's time there depends on the legs around it). Planners
    that optimise stop-and-turn use :func:`path_cost_terms` or :func:`tour_time_s`.
    """
    field = check_field(field)
    cached = _T_CACHE.get(field)
    if cached is None:
        cached = field.distance_matrix_m / field.drone.speed_mps
        cached.setflags(write=False)
        _T_CACHE[field] = cached
    return cached


def leg_time_s(field: Field, a: int, b: int) -> float:
    """Distance / speed of one leg between two target cells (``inf`` if either is not one).

    Needs no dense matrix (one walk along the leg, see :meth:`Field.leg_distances_m`).
    """
    pos = field.target_position
    n = field.n_cells
    if not (0 <= a < n and 0 <= b < n) or pos[a] < 0 or pos[b] < 0:
        return math.inf
    legs = field.leg_distances_m(np.array([a]), np.array([b]))
    return float(legs[0]) / field.drone.speed_mps


def leg_travel_times_s(field: Field, a_cells: np.ndarray, b_cells: np.ndarray) -> np.ndarray:
    """Distance / speed of many legs between target cells: entries of the travel-time matrix.

    Vectorised, and needs no dense matrix (see :meth:`Field.leg_distances_m`).
    """
    return field.leg_distances_m(a_cells, b_cells) / field.drone.speed_mps


def run_times_s(field: Field, distances_m: float | np.ndarray) -> np.ndarray:
    """Rest-to-rest time of straight runs of the given lengths under the field's drone.

    Stop-and-turn's run time (:func:`agri_gym.motion.rest_to_rest_time_s`); under ``"paper"``
    distance / speed.
    """
    drone = field.drone
    if drone.motion == "paper":
        return np.asarray(distances_m, dtype=float) / drone.speed_mps
    return rest_to_rest_time_s(distances_m, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)


class SortieCosts:
    """Exact flight time of every sortie ``station, o_i .. o_j, station`` of one visiting order.

    Built once per order in O(n); each query is O(1) per sortie. ``order`` is the start first,
    then every other target once; positions ``i <= j`` count from 1 (``o_1`` is the first
    target after the start). This is what :func:`planners.split` reads.

    The sortie times are exact:

    * paper model: ``(d(s, o_i) + P[j] - P[i] + d(o_j, s)) / v`` with ``P`` the prefix sums of
      the order's legs;
    * stop-and-turn: the order's polyline is cut into straight runs once
      (:func:`agri_gym.motion.split_runs`); a sortie flies the out-leg from the station, the
      runs from ``o_i`` to ``o_j`` (whole runs from a prefix sum, the partial first and last
      run by length) and the leg home, and the out-leg's last run (or the leg home's first)
      merges with the sortie's first (last) run when their headings agree, as the scorer
      would merge them.
    """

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
        points, leg_end = tour_polyline(field, body)
        self.vertex = np.concatenate([[0, 0], leg_end]) if m > 1 else np.zeros(2, np.int64)
        seg_run, length, _ = split_runs(points)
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
            leg, _ = tour_polyline(field, [field.start, int(body[k - 1])])
            leg_run, leg_len, _ = split_runs(leg)
            runs = np.bincount(leg_run, weights=leg_len)
            times = self._rt(runs)
            last_seg = leg[-1] - leg[-2]
            self.last_len[k] = runs[-1]
            self.last_dir[k] = last_seg / np.hypot(*last_seg)
            self.one_way[k] = times.sum()
            self.rest[k] = self.one_way[k] - times[-1]

    def _rt(self, d: np.ndarray) -> np.ndarray:
        return run_times_s(self.field, d)

    def distance_lower_bound(self, i: int, j: np.ndarray) -> np.ndarray:
        """Sortie length / v: never more than its time, and non-decreasing in ``j``."""
        return (self.d_home[i] + self.prefix[j] - self.prefix[i] + self.d_home[j]) / self.v

    def times(self, i: int, j: np.ndarray) -> np.ndarray:
        """Flight time of the sorties ``o_i .. o_j`` for each ``j`` (``j >= i``)."""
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
        merge_front = bool(same_heading(self.last_dir[i], self.heading[vi]))
        merge_back = same_heading(self.heading[vj - 1], -self.last_dir[jj])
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


@dataclass(frozen=True)
class _Leg:
    straight: bool  # one run (no real bend)
    first_dir: tuple[float, float]
    last_dir: tuple[float, float]
    first_len: float  # length of the leg's first run
    last_len: float  # ... and of its last run
    inner_s: float  # exact overhead of the runs strictly inside the leg


_LEGS: weakref.WeakKeyDictionary[Field, dict[tuple[int, int], _Leg]] = weakref.WeakKeyDictionary()


def _turn(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Whether the heading changes from direction ``u`` to ``v`` (both ``(..., 2)``)."""
    return ~same_heading(u, v)


@dataclass(frozen=True)
class PathCostTerms:
    """Flight time as local terms over 2, 3 and 4 consecutive targets, for planners.

    Cells are *positions* (indices into ``field.targets``, like :func:`travel_time_matrix`);
    ``-1`` stands for "at rest" before the first and after the last target. For an order
    ``o_0 .. o_{n-1}`` padded as ``p = (-1, o_0, ..., o_{n-1}, -1)``::

        T ~= sum_k pair_s(o_k, o_{k+1})                  (legs)
           + sum_k turn_s(p_k, p_{k+1}, p_{k+2})         (k = 0 .. n-1: a stop at the middle)
           + sum_k hop_s(p_k, p_{k+1}, p_{k+2}, p_{k+3}) (k = 0 .. n-2: a one-leg run)

    Accounting: every run costs its length / v plus its overhead ``o(d) = t(d) - d/v``. A run
    starting on a straight leg is charged ``stop_s`` (the long-run overhead, ``v/a``) by
    ``turn_s`` at its first cell; ``hop_s`` replaces that by the exact ``o(d)`` when the run
    is that single straight leg (stops at both ends, a degree-4 term). Runs that start or end
    at a detour's bend are known from the leg alone and are charged exactly, except the leg's
    last run, which may continue into the next leg: ``pair_s`` charges it ``stop_s`` and
    ``turn_s`` corrects it when it ends at the leg's end.

    The only approximation: a run made of two or more pieces (legs or detour end runs) is
    charged ``stop_s`` instead of ``o(d)``. It is exact (:attr:`exact`) when no such run can
    be shorter than :func:`full_run_m`: two pieces are at least ``2 w`` long without
    obstacles and ``sqrt(2) w`` with them. Under the trapezoid ``o(d) <= stop_s``, so the sum
    is also an upper bound on the flight time, with or without ``hop_s`` (without it, off by
    ``stop_s - o(d)`` per one-leg run). Under the S-curve ``o`` can exceed ``stop_s`` on
    runs a little shorter than :func:`full_run_m` (see :func:`run_overhead_s`): there the
    sum is an approximation, unless :attr:`exact`.

    Under ``"paper"``, ``pair_s`` is distance / speed and the other terms are zero.

    Attributes:
        field: the field.
        stop_s: the overhead of a long run (:func:`stop_overhead_s`); 0 under ``"paper"``.
        exact: whether the sum equals :func:`tour_time_s` for every tour.
        near: the shapes of every leg between targets at most ``radius`` cells apart on each
            axis, computed once (``path_cost_terms(..., near_radius=...)``); a local search
            asks for the same few thousand legs millions of times. ``None``: none kept.
    """

    field: Field
    stop_s: float
    exact: bool
    near: NearLegs | None = dataclass_field(default=None, compare=False, repr=False)

    def _leg(self, a: int, b: int, cache: dict[tuple[int, int], _Leg]) -> _Leg:
        leg = cache.get((a, b))
        if leg is None:
            fld = self.field
            pts = np.asarray(fld.leg_waypoints_m(int(fld.targets[a]), int(fld.targets[b])))
            seg_run, length, n_runs = split_runs(pts)
            seg = np.diff(pts, axis=0)
            moving = np.flatnonzero(length > 0)
            first, last = seg[moving[0]], seg[moving[-1]]
            run_len = np.bincount(seg_run, weights=length, minlength=n_runs)
            inner = run_overhead_s(run_len[1:-1], fld.drone).sum() if n_runs > 2 else 0.0
            leg = _Leg(
                n_runs == 1,
                (float(first[0]), float(first[1])),
                (float(last[0]), float(last[1])),
                float(run_len[0]),
                float(run_len[-1]),
                float(inner),
            )
            cache[a, b] = leg
        return leg

    def _legs(self, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
        """Per-leg shape, vectorised: from the near table where it has the leg."""
        a, b = np.broadcast_arrays(np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64))
        if self.near is None:
            return self._computed_legs(a, b)
        slot = self.near.slot(a, b)
        flat = slot.ravel()
        out = self.near.gather(np.maximum(flat, 0))
        # a leg to or from "at rest" has no shape: the values the computed path gives it
        rest_end = np.flatnonzero(((a < 0) | (b < 0)).ravel())
        for name, value in out.items():
            value[rest_end] = name == "straight"
        rest = np.flatnonzero((slot < 0).ravel() & (a >= 0).ravel() & (b >= 0).ravel())
        if rest.size:
            computed = self._computed_legs(a.ravel()[rest], b.ravel()[rest])
            for name, value in computed.items():
                out[name][rest] = value
        return {name: value.reshape(a.shape + value.shape[1:]) for name, value in out.items()}

    def _computed_legs(self, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
        """Per-leg shape, vectorised; straight legs need no lookup."""
        fld = self.field
        ok = (a >= 0) & (b >= 0)
        ca, cb = fld.targets[np.where(ok, a, 0)], fld.targets[np.where(ok, b, 0)]
        w = fld.cell_width_m
        delta = np.stack(
            [(cb % fld.cols - ca % fld.cols) * w, (cb // fld.cols - ca // fld.cols) * w], -1
        ).astype(float)
        euclid = np.hypot(delta[..., 0], delta[..., 1])
        # the distance of each distinct leg once: hop and turn grids repeat a few hundred legs
        # over up to m^4 entries
        key = (ca * fld.n_cells + cb).ravel()
        uniq, inverse = np.unique(key, return_inverse=True)
        flown = fld.leg_distances_m(uniq // fld.n_cells, uniq % fld.n_cells)[inverse]
        dist = np.where(ok, flown.reshape(a.shape), 0.0)
        out = {
            "dist": dist,
            "straight": np.ones(a.shape, dtype=bool),
            "first_dir": delta.copy(),
            "last_dir": delta.copy(),
            "first_len": euclid.copy(),
            "last_len": euclid.copy(),
            "inner_s": np.zeros(a.shape),
        }
        # hashing a big Field is not free: look its cache up once per call
        cache = _LEGS.setdefault(fld, {}) if fld.has_obstacles else {}
        detour = np.flatnonzero((ok & is_detour(dist, euclid)).ravel())
        if detour.size:
            # one lookup per distinct leg, then array writes: the turn QUBO asks for the same
            # few hundred detours hundreds of thousands of times (a 16-target field: 9 s of
            # per-element writes before)
            n = fld.n_targets
            keys = a.ravel()[detour] * n + b.ravel()[detour]
            uniq, inverse = np.unique(keys, return_inverse=True)
            legs = [self._leg(int(k) // n, int(k) % n, cache) for k in uniq.tolist()]
            out["straight"].reshape(-1)[detour] = np.array([g.straight for g in legs])[inverse]
            for name in ("first_dir", "last_dir"):
                dirs = np.array([getattr(g, name) for g in legs], dtype=float).reshape(-1, 2)
                out[name].reshape(-1, 2)[detour] = dirs[inverse]
            for name in ("first_len", "last_len", "inner_s"):
                vals = np.array([getattr(g, name) for g in legs], dtype=float)
                out[name].reshape(-1)[detour] = vals[inverse]
        return out

    def _o(self, d: np.ndarray) -> np.ndarray:
        return run_overhead_s(d, self.field.drone)

    def _pair_from(self, legs: dict[str, np.ndarray]) -> np.ndarray:
        base = legs["dist"] / self.field.drone.speed_mps
        if self.stop_s == 0.0:
            return base
        return base + np.where(legs["straight"], 0.0, legs["inner_s"] + self.stop_s)

    def _turn_from(
        self,
        into: dict[str, np.ndarray],
        out: dict[str, np.ndarray],
        i_rest: np.ndarray,
        k_rest: np.ndarray,
    ) -> np.ndarray:
        stop = i_rest | k_rest
        stop |= ~stop & _turn(into["last_dir"], out["first_dir"])
        new_run = np.where(out["straight"], self.stop_s, self._o(out["first_len"]))
        ends = np.where(into["straight"], 0.0, self._o(into["last_len"]) - self.stop_s)
        return np.where(stop & ~k_rest, new_run, 0.0) + np.where(stop & ~i_rest, ends, 0.0)

    def _hop_from(
        self,
        legs: tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]],
        h_rest: np.ndarray,
        k_rest: np.ndarray,
        inside: np.ndarray,
    ) -> np.ndarray:
        before, leg, after = legs
        stop_i = h_rest | _turn(before["last_dir"], leg["first_dir"])
        stop_j = k_rest | _turn(leg["last_dir"], after["first_dir"])
        value = self._o(leg["dist"]) - self.stop_s
        return np.where(leg["straight"] & stop_i & stop_j & inside, value, 0.0)

    def pair_s(self, i: np.ndarray | int, j: np.ndarray | int) -> np.ndarray:
        """Leg term: distance / v, plus the overheads of the runs the leg's bends create."""
        return self._pair_from(self._legs(np.asarray(i), np.asarray(j)))

    def turn_s(self, i: np.ndarray | int, j: np.ndarray | int, k: np.ndarray | int) -> np.ndarray:
        """Stop term at ``j`` between legs ``i -> j`` and ``j -> k`` (``-1``: at rest)."""
        i, j, k = np.broadcast_arrays(*(np.asarray(x, dtype=np.int64) for x in (i, j, k)))
        if self.stop_s == 0.0:
            return np.zeros(i.shape)
        return self._turn_from(self._legs(i, j), self._legs(j, k), i < 0, k < 0)

    def hop_s(
        self,
        h: np.ndarray | int,
        i: np.ndarray | int,
        j: np.ndarray | int,
        k: np.ndarray | int,
    ) -> np.ndarray:
        """One-leg-run term: ``o(d) - stop_s`` when the straight leg ``i -> j`` is a whole run."""
        h, i, j, k = np.broadcast_arrays(*(np.asarray(x, dtype=np.int64) for x in (h, i, j, k)))
        if self.stop_s == 0.0:
            return np.zeros(h.shape)
        legs = (self._legs(h, i), self._legs(i, j), self._legs(j, k))
        return self._hop_from(legs, h < 0, k < 0, (i >= 0) & (j >= 0))

    def path_terms(
        self, order: Sequence[int] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every term of one order, each leg's shape looked up once.

        Returns:
            ``(pair, turn, hop)``: ``pair[k]`` of the leg ``o_k -> o_{k+1}`` (``n - 1``),
            ``turn[k]`` of the stop at ``o_k`` (``n``), ``hop[k]`` of the quadruple
            ``p_k .. p_{k+3}`` of the padded order (``n - 1``; see the class docstring).
        """
        o = np.asarray(order, dtype=np.int64)
        n = o.size
        if n == 0:
            return np.zeros(0), np.zeros(0), np.zeros(0)
        p = np.concatenate([[-1], o, [-1]])
        legs = self._legs(p[:-1], p[1:])  # leg t: p_t -> p_{t+1}

        def part(lo: int, hi: int) -> dict[str, np.ndarray]:
            return {name: value[lo:hi] for name, value in legs.items()}

        pair = self._pair_from(part(1, n))
        if self.stop_s == 0.0:
            return pair, np.zeros(n), np.zeros(n - 1)
        turn = self._turn_from(part(0, n), part(1, n + 1), p[:-2] < 0, p[2:] < 0)
        inside = (p[1:-2] >= 0) & (p[2:-1] >= 0)
        hop = self._hop_from(
            (part(0, n - 1), part(1, n), part(2, n + 1)), p[:-3] < 0, p[3:] < 0, inside
        )
        return pair, turn, hop

    def windows_s(self, windows: np.ndarray) -> np.ndarray:
        """The sum of the terms that lie wholly inside each window of consecutive targets.

        Args:
            windows: ``(B, w)`` target positions, ``-1`` for "at rest" (a path's ends); an entry
                below ``-1`` is outside its window, and every term touching it is left out (a
                window shorter than ``w`` is padded so). A local search prices a move as the
                windows around the legs it changes, after minus before.

        Returns:
            ``(B,)`` seconds: every pair, turn and hop term whose targets are all in the window.
        """
        w = np.asarray(windows, dtype=np.int64)
        if w.ndim != 2 or w.shape[1] < 2:
            raise ValueError(f"windows must be a (B, w >= 2) array, got shape {w.shape}")
        outside = w < -1
        at = np.where(outside, -1, w)
        legs = self._legs(at[:, :-1], at[:, 1:])  # leg t: w_t -> w_{t+1}
        width = at.shape[1]

        def part(lo: int, hi: int) -> dict[str, np.ndarray]:
            return {name: value[:, lo:hi] for name, value in legs.items()}

        pair_in = (at[:, :-1] >= 0) & (at[:, 1:] >= 0)
        total = np.where(pair_in, self._pair_from(legs), 0.0).sum(axis=1)
        if self.stop_s == 0.0 or width < 3:
            return total
        turn_in = (at[:, 1:-1] >= 0) & ~outside[:, :-2] & ~outside[:, 2:]
        turn = self._turn_from(
            part(0, width - 2), part(1, width - 1), at[:, :-2] < 0, at[:, 2:] < 0
        )
        total += np.where(turn_in, turn, 0.0).sum(axis=1)
        if width < 4:
            return total
        inside = (at[:, 1:-2] >= 0) & (at[:, 2:-1] >= 0)
        hop_in = inside & ~outside[:, :-3] & ~outside[:, 3:]
        three = (part(0, width - 3), part(1, width - 2), part(2, width - 1))
        hop = self._hop_from(three, at[:, :-3] < 0, at[:, 3:] < 0, inside)
        return total + np.where(hop_in, hop, 0.0).sum(axis=1)

    def total_s(self, order: Sequence[int] | np.ndarray, *, hops: bool = True) -> float:
        """The sum of the terms for one order of positions (``hops=False``: drop ``hop_s``)."""
        pair, turn, hop = self.path_terms(order)
        total = float(pair.sum()) if pair.size else 0.0
        total += float(turn.sum())
        if hops and hop.size:
            total += float(hop.sum())
        return total


#: The rows of :attr:`NearLegs.table`: a leg's flown distance, whether it is one straight run
#: (1.0 / 0.0), its first and last headings, the lengths of its first and last runs, and the
#: overhead of the runs between them.
NEAR_ROWS: dict[str, int | slice] = {
    "dist": 0,
    "straight": 1,
    "first_dir": slice(2, 4),
    "last_dir": slice(4, 6),
    "first_len": 6,
    "last_len": 7,
    "inner_s": 8,
}


@dataclass(frozen=True, eq=False)
class NearLegs:
    """The shapes of the legs between targets at most ``radius`` cells apart on each axis.

    Row ``a`` of every table holds the legs from target position ``a`` to the cells at offsets
    ``(dy, dx)`` in ``[-radius, radius]^2``, row-major; entries whose cell is no target are
    never read. Built by :func:`path_cost_terms` from the same computation as every other
    leg, so a term read through the table is bit-identical to one computed.

    Attributes:
        radius: the largest offset kept on each axis (cells).
        table: ``(9, n_targets * (2 radius + 1)^2)`` floats, one column per leg, its
            attributes in the rows of :data:`NEAR_ROWS` (one gather a lookup, not one per
            attribute).
        rows: the row of every target; cols: its column.
    """

    radius: int
    table: np.ndarray
    rows: np.ndarray
    cols: np.ndarray

    def gather(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """The attributes of the legs at ``index`` (slots), as the computed legs give them."""
        # one gather along the legs; every attribute comes out as contiguous rows (a heading's
        # two components each a row), which the terms' array arithmetic reads fastest
        picked = self.table[:, index]
        out = {name: picked[row] for name, row in NEAR_ROWS.items()}
        out["first_dir"], out["last_dir"] = out["first_dir"].T, out["last_dir"].T
        out["straight"] = out["straight"] > 0.5
        return out

    def slot(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Each leg's column in :attr:`table`, or -1 where the table does not hold it."""
        span = 2 * self.radius + 1
        ok = (a >= 0) & (b >= 0)
        a0, b0 = np.where(ok, a, 0), np.where(ok, b, 0)
        dy = self.rows[b0] - self.rows[a0]
        dx = self.cols[b0] - self.cols[a0]
        ok &= (np.abs(dy) <= self.radius) & (np.abs(dx) <= self.radius)
        index = a0 * span * span + (dy + self.radius) * span + (dx + self.radius)
        return np.where(ok, index, -1)


def _near_legs(terms: PathCostTerms, radius: int) -> NearLegs:
    fld = terms.field
    rows, cols = fld.targets // fld.cols, fld.targets % fld.cols
    offsets = np.arange(-radius, radius + 1)
    dy, dx = (g.ravel() for g in np.meshgrid(offsets, offsets, indexing="ij"))
    r, c = rows[:, None] + dy[None, :], cols[:, None] + dx[None, :]
    inside = (r >= 0) & (r < fld.rows) & (c >= 0) & (c < fld.cols)
    cell = np.where(inside, r * fld.cols + c, 0)
    b = np.where(inside, fld.target_position[cell], -1)
    a = np.broadcast_to(np.arange(fld.n_targets)[:, None], b.shape)
    shapes = terms._computed_legs(a.ravel(), b.ravel())
    table = np.empty((9, a.size))
    for name, row in NEAR_ROWS.items():
        table[row] = shapes[name].T
    return NearLegs(radius, table, rows, cols)


def path_cost_terms(field: Field, *, near_radius: int = 0) -> PathCostTerms:
    """The local cost terms of ``field`` under its motion model (see :class:`PathCostTerms`).

    Args:
        field: the field.
        near_radius: keep the shapes of every leg between targets at most this many cells
            apart on each axis (:class:`NearLegs`; ``(2 r + 1)^2`` legs per target); 0 keeps
            none. The terms' values do not change, only how fast they are read.
    """
    check_field(field)
    if isinstance(near_radius, bool) or not isinstance(near_radius, int) or near_radius < 0:
        raise ValueError(f"near_radius must be an int >= 0, got {near_radius!r}")
    if field.drone.motion == "paper":
        return PathCostTerms(field, 0.0, True)
    piece = field.cell_width_m * (math.sqrt(2.0) if field.has_obstacles else 2.0)
    terms = PathCostTerms(field, stop_overhead_s(field.drone), piece >= full_run_m(field.drone))
    if near_radius == 0:
        return terms
    return PathCostTerms(field, terms.stop_s, terms.exact, _near_legs(terms, near_radius))
