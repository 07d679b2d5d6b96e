"""The one scorer: flight time of a tour, and the only module that turns distance into time.

A *tour* is the sequence of target cells (row-major indices) the UAV flies to, starting at the
field's start cell: an open path with no return to base, as in the paper. Every planner, the
env's rewards and every benchmark row get their flight time from here, so results are
comparable apples to apples.
"""

from __future__ import annotations

import itertools
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agri_gym.field import CellKind, Field

__all__ = [
    "TourScore",
    "as_tour",
    "leg_time_s",
    "lower_bound_s",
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
    """
    field = _check_field(field)
    cached = _T_CACHE.get(field)
    if cached is None:
        cached = field.distance_matrix_m / field.drone.speed_mps
        cached.setflags(write=False)
        _T_CACHE[field] = cached
    return cached


def leg_time_s(field: Field, a: int, b: int) -> float:
    """Flight time of one leg between two target cells (``inf`` if either is not a target)."""
    pos = field.target_position
    n = field.n_cells
    if not (0 <= a < n and 0 <= b < n) or pos[a] < 0 or pos[b] < 0:
        return math.inf
    return float(travel_time_matrix(field)[pos[a], pos[b]])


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
        flight_time_s: total flight time of the legs in seconds; ``inf`` if a leg touches a
            cell that is not a target (it cannot be flown as a spray leg).
        distance_m: total flown distance in metres (``inf`` likewise).
        coverage: fraction of the field's targets the tour visits.
        n_targets: number of targets in the field.
        leg_times_s: flight time of each leg, in order (``len(tour) - 1`` entries).
        problems: human-readable reasons the tour is not valid (empty when valid).
        tour: the tour that was scored, as a tuple of ints.
    """

    valid: bool
    flight_time_s: float
    distance_m: float
    coverage: float
    n_targets: int
    leg_times_s: tuple[float, ...]
    problems: tuple[str, ...]
    tour: tuple[int, ...]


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

    counts = np.bincount(pos[target_cells], minlength=field.n_targets)
    if target_cells.size != field.n_targets or counts.max(initial=0) > 1 or counts.min() == 0:
        repeated = field.targets[counts > 1].tolist()
        missing = field.targets[counts == 0].tolist()
        if repeated:
            problems.append(f"targets visited more than once: {_cells(repeated)}")
        if missing:
            problems.append(f"targets never visited: {_cells(missing)}")

    if len(cells) >= 2:
        if all_targets:
            legs = field.leg_distances_m(arr[:-1], arr[1:]) / field.drone.speed_mps
        else:
            legs = np.array([leg_time_s(field, a, b) for a, b in itertools.pairwise(cells)])
        flight_time = float(legs.sum())
    else:
        legs = np.zeros(0)
        flight_time = 0.0
    return TourScore(
        valid=not problems,
        flight_time_s=flight_time,
        distance_m=flight_time * field.drone.speed_mps,
        coverage=float(np.count_nonzero(counts)) / field.n_targets,
        n_targets=field.n_targets,
        leg_times_s=tuple(legs.tolist()),
        problems=tuple(problems),
        tour=cells,
    )


def lower_bound_s(field: Field) -> float:
    """A lower bound on any valid tour's flight time: the minimum spanning tree of the targets.

    Every open tour is a spanning path, hence a spanning tree, so it can't be shorter than the
    MST. On a full rectangle from a corner the bound is exact: ``(n - 1) * w / v``.
    """
    field = _check_field(field)
    cached = _LB_CACHE.get(field)
    if cached is None:
        cached = field.mst_length_m() / field.drone.speed_mps
        _LB_CACHE[field] = cached
    return cached


def out_and_back_times_s(field: Field, cells: np.ndarray) -> np.ndarray:
    """Flight time of the sortie station -> cell -> station for each target cell.

    The UAV turns back at the cell (a stop), so it is twice the one-way time.
    """
    cells = np.asarray(cells, dtype=np.int64)
    station = np.full(cells.shape, field.start, dtype=np.int64)
    if field.drone.motion == "paper":
        return 2.0 * field.leg_distances_m(station, cells) / field.drone.speed_mps
    raise NotImplementedError("out-and-back times under stop-and-turn: see agri_gym.motion")
