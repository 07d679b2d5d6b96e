"""The one scorer: flight time of a tour (with :mod:`agri_gym.motion`, the path-to-time rules).

A *tour* is the sequence of target cells (row-major indices) the UAV flies to, starting at the
field's start cell: an open path with no return to base, as in the paper. Every planner, the
env's rewards and every benchmark row get their flight time from here, so results are
comparable apples to apples. The flight time follows the field's motion model
(``field.drone.motion``: ``"paper"`` distance / speed, or ``"stop-and-turn"``; see
:mod:`agri_gym.motion`).
"""

from __future__ import annotations

import functools
import itertools
import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from functools import cached_property

import numpy as np

from agri_gym import mission, motion
from agri_gym.field import CellKind, Field

__all__ = [
    "TourScore",
    "as_tour",
    "fewest_sorties",
    "leg_time_s",
    "lower_bound_s",
    "mission_lower_bound_s",
    "score_tour",
    "travel_time_matrix",
]

_T_CACHE: weakref.WeakKeyDictionary[Field, np.ndarray] = weakref.WeakKeyDictionary()
_LB_CACHE: weakref.WeakKeyDictionary[Field, float] = weakref.WeakKeyDictionary()


def _check_field(field: object) -> Field:
    if not isinstance(field, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
    return field


def travel_time_matrix(field: Field) -> np.ndarray:
    """Flight time in seconds between target cells (obstacle-aware distance / drone speed).

    Indexed like ``field.targets`` (row ``k`` is target cell ``field.targets[k]``). Read-only
    and cached per field. Planners optimise against it; they never report a score from it.

    It is distance / speed under *both* motion models: under ``"stop-and-turn"`` it is a
    planner's proxy, not the cost (a leg's time there depends on the legs around it). Planners
    that optimise stop-and-turn use :func:`agri_gym.motion.path_cost_terms` or
    :func:`agri_gym.motion.tour_time_s`.
    """
    field = _check_field(field)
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


def as_tour(tour: object) -> tuple[int, ...]:
    """Normalise a tour to a tuple of ints; ``ValueError`` if it is not a 1-D integer sequence."""
    if isinstance(tour, (str, bytes)) or not isinstance(tour, (Sequence, np.ndarray)):
        raise ValueError(
            f"a tour must be a sequence of cell indices (ints), got {type(tour).__name__}"
        )
    if isinstance(tour, np.ndarray):
        if tour.ndim != 1 or not (tour.size == 0 or np.issubdtype(tour.dtype, np.integer)):
            raise ValueError(
                f"a tour array must be 1-D of integers, got shape {tour.shape} dtype {tour.dtype}"
            )
        return tuple(tour.tolist())
    out = []
    for k, v in enumerate(tour):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"tour entry {k} is {v!r}; a tour must contain cell indices (ints)")
        out.append(int(v))
    return tuple(out)


@dataclass(frozen=True)
class TourScore:
    """What a tour is worth on a field.

    Attributes:
        valid: the tour starts at the start cell and covers every target exactly once,
            with no other cells.
        flight_time_s: total flight time in seconds under the field's motion model; ``inf``
            if a leg touches a cell that is not a target (it cannot be flown as a spray leg).
        distance_m: total flown distance in metres (``inf`` likewise).
        coverage: fraction of the field's targets the tour visits.
        n_targets: number of targets in the field.
        leg_times_s: what each leg adds to the flight time, in order (``len(tour) - 1``
            entries): entry ``k`` is the flight time of the tour cut after leg ``k`` (the UAV at
            rest there) minus that of the tour cut before it, so the entries add up to
            ``flight_time_s`` (to rounding). Under ``"paper"`` that is the leg's distance /
            speed. Under ``"stop-and-turn"`` a collinear leg that extends a run adds less than
            one that turns, and a turn after a leg makes the *next* entry pay for the stop; the
            env's reward is minus this increment. Legs from the first cell that is not a target
            on are ``inf``.
        problems: human-readable reasons the tour is not valid (empty when valid).
        tour: the tour that was scored, as a tuple of ints.
        motion: the motion model it was scored under.
        sorties: number of sorties as parsed (:mod:`agri_gym.mission`): 1 for an open path.
        mission_time_s: ``flight_time_s + turnaround_s * (sorties - 1)`` when the tank or the
            battery is limited; ``flight_time_s`` otherwise. Benchmarks rank by it.
        sortie_times_s: flight time of each sortie (the UAV lands at the station between them,
            so they add up to ``flight_time_s``); empty when the tour cannot be flown.
        sortie_doses_l: litres each sortie sprays (the first one includes the start's dose).
    """

    valid: bool
    flight_time_s: float
    distance_m: float
    coverage: float
    n_targets: int
    leg_times_s: tuple[float, ...]
    problems: tuple[str, ...]
    tour: tuple[int, ...]
    motion: str = "paper"
    sorties: int = 1
    mission_time_s: float = 0.0
    sortie_times_s: tuple[float, ...] = ()
    sortie_doses_l: tuple[float, ...] = ()
    _runs: int | Callable[[], int] = dataclass_field(default=0, compare=False, repr=False)

    @cached_property
    def runs(self) -> int:
        """Number of straight runs of the flown path (geometry: the same under both models).

        0 for a tour that cannot be flown or has no leg; a landing at the station ends a run.
        Under ``"paper"`` it is counted on first use: it needs the bend points of the obstacle
        detours, which the paper's flight time does not (they cost more than the distances).
        """
        return self._runs if isinstance(self._runs, int) else self._runs()


def _cells(cells: Sequence[int], limit: int = 10) -> str:
    shown = ", ".join(str(c) for c in cells[:limit])
    return shown + (f", ... ({len(cells)} in all)" if len(cells) > limit else "")


def score_tour(field: Field, tour: Sequence[int] | np.ndarray) -> TourScore:
    """Score a tour on a field. Never raises on a bad tour: it reports what is wrong.

    Raises:
        ValueError: only for malformed input (not a Field, not a sequence of ints).
    """
    field = _check_field(field)
    cells = as_tour(tour)
    n = field.n_cells
    pos = field.target_position
    try:
        arr = np.fromiter(cells, dtype=np.int64, count=len(cells))
    except OverflowError:  # entries beyond int64 are out of range whatever they are
        arr = np.fromiter((c if 0 <= c < n else -1 for c in cells), np.int64, len(cells))
    problems: list[str] = []

    in_range_mask = (arr >= 0) & (arr < n)
    in_range = arr[in_range_mask]
    kinds = np.asarray(field.kind_grid).ravel()[in_range]
    target_cells = in_range[kinds == CellKind.TARGET]
    all_targets = target_cells.size == arr.size
    if not cells:
        problems.append("empty tour")
    elif cells[0] != field.start:
        problems.append(f"tour starts at cell {cells[0]}, not at the start cell {field.start}")
    if not all_targets:
        out_of_range = [c for c in cells if not 0 <= c < n]
        nofly = in_range[kinds == CellKind.NOFLY].tolist()
        free = in_range[kinds == CellKind.FREE].tolist()
        if out_of_range:
            problems.append(
                f"cells outside the {field.rows}x{field.cols} field: {_cells(out_of_range)}"
            )
        if nofly:
            problems.append(f"no-fly cells: {_cells(nofly)}")
        if free:
            problems.append(f"free cells (not spray targets): {_cells(free)}")

    # later visits of the start are returns to the station (mission.py), not repeated targets
    is_return = np.zeros(arr.size, dtype=bool)
    if arr.size and arr[0] == field.start:
        is_return[1:] = arr[1:] == field.start
    n_returns = int(is_return.sum())
    counted = arr[~is_return & in_range_mask]
    counted = counted[kinds[~is_return[in_range_mask]] == CellKind.TARGET]
    counts = np.bincount(pos[counted], minlength=field.n_targets)
    if counted.size != field.n_targets or counts.max(initial=0) > 1 or counts.min() == 0:
        repeated = field.targets[counts > 1].tolist()
        missing = field.targets[counts == 0].tolist()
        if repeated:
            problems.append(f"targets visited more than once: {_cells(repeated)}")
        if missing:
            problems.append(f"targets never visited: {_cells(missing)}")

    runs: int | Callable[[], int] = 0
    sortie_times: tuple[float, ...] = ()
    if len(cells) >= 2:
        if all_targets:
            dist = field.leg_distances_m(arr[:-1], arr[1:])
            legs = dist / field.drone.speed_mps
        else:
            legs = np.array([leg_time_s(field, a, b) for a, b in itertools.pairwise(cells)])
        # paper: the legs as they always were (every published number depends on them)
        flight_time = float(legs.sum())
        distance = flight_time * field.drone.speed_mps
        if all_targets:
            bounds = np.concatenate([[0], np.flatnonzero(is_return), [arr.size - 1]])
            bounds = np.unique(bounds)
            if field.drone.motion == "paper":
                runs = functools.partial(_count_runs, field, arr, dist, is_return)
                cut = np.concatenate([[0.0], np.cumsum(legs)])
            else:
                timing, leg_end = _timing(field, arr, dist, is_return)
                runs = timing.runs
                flight_time = timing.flight_time_s
                cut = np.concatenate([[0.0], timing.vertex_times_s[leg_end]])
                legs = np.diff(cut)
            sortie_times = tuple(np.diff(cut[bounds]).tolist())
        elif field.drone.motion != "paper":
            legs = _unflyable_increments(field, arr, legs)
    else:
        legs = np.zeros(0)
        flight_time = distance = 0.0
        if cells and cells[0] == field.start:
            sortie_times = (0.0,)
    sortie_plan = mission.parse_sorties(field, cells)
    if all_targets and len(cells) >= 2:
        times_for_limits: Sequence[float] = sortie_times
        if len(sortie_times) != len(sortie_plan.sorties):  # a trailing empty stretch
            times_for_limits = (*sortie_times, *(0.0,) * len(sortie_plan.sorties))
            times_for_limits = times_for_limits[: len(sortie_plan.sorties)]
        problems += mission.sortie_problems(field, sortie_plan, times_for_limits, n_returns)
    elif n_returns and not field.drone.limited:
        problems += mission.sortie_problems(field, sortie_plan, (), n_returns)
    n_sorties = len(sortie_plan.sorties)
    mission_time = flight_time
    if field.drone.limited:
        mission_time = flight_time + field.drone.turnaround_s * max(0, n_sorties - 1)
    return TourScore(
        valid=not problems,
        flight_time_s=flight_time,
        distance_m=distance,
        coverage=float(np.count_nonzero(counts)) / field.n_targets,
        n_targets=field.n_targets,
        leg_times_s=tuple(legs.tolist()),
        problems=tuple(problems),
        tour=cells,
        motion=field.drone.motion,
        sorties=n_sorties,
        mission_time_s=mission_time,
        sortie_times_s=sortie_times if all_targets else (),
        sortie_doses_l=sortie_plan.dose_l,
        _runs=runs,
    )


def _timing(
    field: Field, arr: np.ndarray, dist: np.ndarray, is_return: np.ndarray
) -> tuple[motion.PathTiming, np.ndarray]:
    """The motion model's timing of a tour of targets, and the vertex where each leg ends."""
    points, leg_end = motion.tour_polyline(field, arr, dist)
    stop_at = None
    if is_return.any():
        # landing at the station is a stop: a run never continues through it
        stop_at = np.zeros(len(points), dtype=bool)
        stop_at[leg_end[is_return[1:]]] = True
    return motion.path_timing(points, field.drone, stop_at), leg_end


def _count_runs(field: Field, arr: np.ndarray, dist: np.ndarray, is_return: np.ndarray) -> int:
    return _timing(field, arr, dist, is_return)[0].runs


def _unflyable_increments(field: Field, arr: np.ndarray, legs: np.ndarray) -> np.ndarray:
    """Stop-and-turn increments up to the first cell that is not a target, ``inf`` after."""
    ok = np.flatnonzero(~np.isfinite(legs))
    flyable = int(ok[0]) if ok.size else legs.size
    out = np.full(legs.size, math.inf)
    if flyable:
        points, leg_end = motion.tour_polyline(field, arr[: flyable + 1])
        times = motion.path_timing(points, field.drone).vertex_times_s[leg_end]
        out[:flyable] = np.diff(np.concatenate([[0.0], times]))
    return out


def lower_bound_s(field: Field) -> float:
    """A lower bound on any valid tour's flight time under the field's motion model.

    Paper: the minimum spanning tree of the targets. Every open tour is a spanning path, hence
    a spanning tree, so it can't be shorter than the MST. On a full rectangle from a corner the
    bound is exact: ``(n - 1) * w / v``.

    Stop-and-turn: ``MST / v + q g(K s) + g(r s)`` with ``n - 1 = q K + r`` (``0 <= r < K``),
    ``o(d) = t(d) - d/v`` the overhead of a run (:func:`agri_gym.motion.run_overhead_s`) and
    ``g(x) = min(o(x), o_long)`` its least value over ``d >= x`` (``o_long`` the long-run
    overhead ``v/a``; under the trapezoid ``g = o``).
    Proof: a tour's time is ``sum_runs t(d_i) = D / v + sum_runs o(d_i)`` with ``D >= MST``.
    Give each target but the start to the run that flies into it (the run holding the last
    segment of the leg ending there). A run is straight, so the ``k_i`` targets it gets are
    distinct centres on one line, other than the run's first point; with ``L`` the most
    target centres on one line, ``k_i <= K`` where ``K = L - 1`` without obstacles (a run
    starts at a centre) and ``K = L`` with them (it may start at a detour's corner). Centres
    on a line are ``>= w`` apart and a corner is ``>= w / sqrt(2)`` from a centre, so
    ``d_i >= k_i s`` with ``s = w`` (``w / sqrt(2)`` with obstacles). So
    ``o(d_i) >= g(k_i s)``, where ``g`` is non-decreasing and concave with ``g(0) = 0`` (``o``
    is concave on ``[0, full_run_m]`` and constant after it), and ``sum g(k_i s)`` over
    integers ``k_i <= K`` adding up to ``n - 1`` never grows when two parts merge (or units
    move from a smaller part to a larger one): it is smallest with ``q`` parts of ``K`` and
    one of ``r``. ``L`` is bounded by the most targets in a row, in a column, and (any other
    line meets each row and column at most once) the smaller of the numbers of rows and
    columns holding targets. On the 6x6 from a corner (5 m, 5 m/s, 2.5 m/s^2) it is
    ``35 + 7 * 2 = 49 s`` against the serpentine's 56.14 s.
    """
    field = _check_field(field)
    cached = _LB_CACHE.get(field)
    if cached is None:
        cached = field.mst_length_m() / field.drone.speed_mps
        if field.drone.motion != "paper" and field.n_targets > 1:
            cached += _runs_bound_s(field)
        _LB_CACHE[field] = cached
    return cached


def fewest_sorties(field: Field) -> int:
    """The fewest sorties any valid mission has: the tank's (total dose) and the battery's.

    ``k = max(ceil(total dose / tank), ceil(flight bound / battery))`` with the limits'
    tolerance; 1 when nothing is limited.
    """
    field = _check_field(field)
    drone = field.drone
    from agri_gym.mission import LIMIT_RTOL

    sorties = 1
    if drone.tank_l is not None:
        total = float(field.target_dose_l.sum())
        sorties = max(sorties, math.ceil(total / (drone.tank_l * (1 + LIMIT_RTOL)) - 1e-12))
    if drone.battery_s is not None:
        bound = lower_bound_s(field)
        sorties = max(sorties, math.ceil(bound / (drone.battery_s * (1 + LIMIT_RTOL)) - 1e-12))
    return sorties


def mission_lower_bound_s(field: Field) -> float:
    """A lower bound on any valid tour's ``mission_time_s``: flight plus the fewest refills.

    The sorties' paths together connect every target, so their flight is at least
    :func:`lower_bound_s` (the runs argument holds sortie by sortie as well), and a mission
    has at least :func:`fewest_sorties` sorties, so that many turnarounds less one. Equal to
    :func:`lower_bound_s` when nothing is limited.
    """
    field = _check_field(field)
    return lower_bound_s(field) + (fewest_sorties(field) - 1) * field.drone.turnaround_s


def _runs_bound_s(field: Field) -> float:
    """The stop-and-turn part of :func:`lower_bound_s`: ``q g(K s) + g(r s)``."""
    grid = np.asarray(field.kind_grid) == CellKind.TARGET
    per_row, per_col = grid.sum(axis=1), grid.sum(axis=0)
    line = max(
        int(per_row.max()),
        int(per_col.max()),
        min(int(np.count_nonzero(per_row)), int(np.count_nonzero(per_col))),
    )
    obstacles = field.has_obstacles
    k_max = line if obstacles else line - 1
    spacing = field.cell_width_m / (math.sqrt(2.0) if obstacles else 1.0)
    q, r = divmod(field.n_targets - 1, k_max)
    overhead = motion.run_overhead_s(np.array([k_max * spacing, r * spacing]), field.drone)
    least = np.minimum(overhead, motion.stop_overhead_s(field.drone))
    return float(q * least[0] + least[1])


def out_and_back_times_s(field: Field, cells: np.ndarray) -> np.ndarray:
    """Flight time of the sortie station -> cell -> station for each target cell.

    The UAV turns back at the cell (a stop), so it is twice the one-way time.
    """
    cells = np.asarray(cells, dtype=np.int64)
    one_way = np.array([motion.tour_time_s(field, [field.start, int(c)]) for c in cells.tolist()])
    return 2.0 * one_way
