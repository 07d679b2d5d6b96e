"""What the env shows its observers and viewers: a read-only layout per field, a state per step.

As in jumanji, observers (:mod:`agri_gym.env.observe`) and viewers (:mod:`agri_gym.env.render`)
never read the env's attributes: the env hands them a :class:`FieldLayout` when the field
changes and an :class:`EnvState` after every step. Both are read-only (frozen, with read-only
arrays); the state's arrays are views of the env's own, so making one costs no copy.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple, overload

import numpy as np

from agri_gym.costs import travel_time_matrix
from agri_gym.field import Field

__all__ = [
    "MAX_TABLE_BYTES",
    "EnvState",
    "FieldLayout",
    "TourView",
    "check_table_bytes",
    "field_layout",
    "read_only",
]

#: The most bytes of one table the env builds for a field: the dense travel-time matrix
#: (``8 n^2`` for ``n`` targets) and the window observation's leg table (``8 n K^2``): 1 GiB.
MAX_TABLE_BYTES = 2**30


def check_table_bytes(n_bytes: int, what: str, advice: str) -> None:
    """``ValueError`` with the figures if a table of ``n_bytes`` is over :data:`MAX_TABLE_BYTES`."""
    if n_bytes > MAX_TABLE_BYTES:
        raise ValueError(
            f"{what} would take {n_bytes / 2**30:,.1f} GiB, over the limit of "
            f"{MAX_TABLE_BYTES / 2**30:.0f} GiB: {advice}"
        )


def read_only(array: np.ndarray) -> np.ndarray:
    """A read-only view of ``array`` (it follows the array's later changes)."""
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True)
class FieldLayout:
    """A field as the env lays it out on its canvas, built once per field.

    Attributes:
        field: the field.
        canvas: ``(H, W)``, the action space's grid (the field anchored top-left).
        targets: the field's target cells (row-major), read-only.
        target_row: the row of each target (by position), a tuple for O(1) scalar reads.
        target_col: the column of each target.
        canvas_of_cell: the canvas index of every field cell, read-only.
        target_canvas: the canvas index of every target, read-only.
        target_of_canvas: for every canvas index, the target position there or -1, read-only.
        start_position: the start's position in ``targets``.
        dense_times_s: the travel-time matrix (:func:`agri_gym.travel_time_matrix`) while the
            field has at most the env's ``dense_limit`` targets, else ``None``.
        max_leg_s: the longest leg (an upper bound of it without the dense matrix: twice the
            longest leg from the start); 1.0 when every leg is zero, so it can divide.
    """

    field: Field
    canvas: tuple[int, int]
    targets: np.ndarray
    target_row: tuple[int, ...]
    target_col: tuple[int, ...]
    canvas_of_cell: np.ndarray
    target_canvas: np.ndarray
    target_of_canvas: np.ndarray
    start_position: int
    dense_times_s: np.ndarray | None
    max_leg_s: float

    def leg_times_s(self, position: int, positions: np.ndarray) -> np.ndarray:
        """Flight times (s) of the legs from target ``position`` to each of ``positions``."""
        if self.dense_times_s is not None:
            return self.dense_times_s[position, positions]
        b = self.targets[positions]
        return geometry_leg_times_s(self.field, np.full(b.size, self.targets[position]), b)


def geometry_leg_times_s(field: Field, a_cells: np.ndarray, b_cells: np.ndarray) -> np.ndarray:
    """The scorer's leg times (``leg_distances_m / speed``) without a dense matrix."""
    speed = field.drone.speed_mps
    numba = sys.modules.get("numba")
    if numba is None or a_cells.size > 256:
        return field.leg_distances_m(a_cells, b_cells) / speed
    # A parallel numba kernel wakes its whole thread pool even for one leg: milliseconds on a
    # busy machine, against microseconds for one thread.
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return field.leg_distances_m(a_cells, b_cells) / speed
    finally:
        numba.set_num_threads(threads)


def field_layout(field: Field, canvas: tuple[int, int], dense_limit: int) -> FieldLayout:
    """Lay ``field`` out on a ``canvas`` (it must fit); see :class:`FieldLayout`."""
    canvas_h, canvas_w = canvas
    if field.rows > canvas_h or field.cols > canvas_w:
        raise ValueError(
            f"field {field.rows}x{field.cols} does not fit the {canvas_h}x{canvas_w} canvas"
        )
    targets = read_only(np.asarray(field.targets, dtype=np.int64))
    start_pos = int(field.target_position[field.start])
    dense: np.ndarray | None = None
    if field.n_targets <= dense_limit:
        n = field.n_targets
        check_table_bytes(
            8 * n * n,
            f"the dense travel-time matrix of {n:,} targets ({n:,} x {n:,} float64)",
            f"lower dense_limit below {n:,}",
        )
        dense = travel_time_matrix(field)
        max_leg = float(dense.max()) if field.n_targets > 1 else 1.0
    else:
        # Every leg a-b is at most a-start + start-b (triangle inequality): a bound on the
        # longest leg from one row of legs instead of the whole matrix.
        home = geometry_leg_times_s(field, np.full(targets.size, field.start), targets)
        max_leg = 2.0 * float(home.max())
    if max_leg <= 0:
        max_leg = 1.0
    r, c = np.divmod(np.arange(field.n_cells), field.cols)
    canvas_of_cell = (r * canvas_w + c).astype(np.int64)
    target_canvas = canvas_of_cell[targets]
    target_of_canvas = np.full(canvas_h * canvas_w, -1, dtype=np.int64)
    target_of_canvas[target_canvas] = np.arange(field.n_targets)
    rows, cols = np.divmod(targets, field.cols)
    return FieldLayout(
        field=field,
        canvas=(canvas_h, canvas_w),
        targets=targets,
        target_row=tuple(rows.tolist()),
        target_col=tuple(cols.tolist()),
        canvas_of_cell=read_only(canvas_of_cell),
        target_canvas=read_only(target_canvas),
        target_of_canvas=read_only(target_of_canvas),
        start_position=start_pos,
        dense_times_s=dense,
        max_leg_s=max_leg,
    )


class TourView(Sequence[int]):
    """An immutable snapshot of the tour so far, made in O(1) per step.

    The env's tour list is append-only within an episode (reset starts a new list), so a view
    of its first ``n`` entries never changes. Compares equal to the tuple of the same cells.
    """

    __slots__ = ("_cells", "_n")

    def __init__(self, cells: list[int], n: int) -> None:
        self._cells = cells
        self._n = n

    def __len__(self) -> int:
        return self._n

    @overload
    def __getitem__(self, index: int) -> int: ...
    @overload
    def __getitem__(self, index: slice) -> tuple[int, ...]: ...
    def __getitem__(self, index: int | slice) -> int | tuple[int, ...]:
        if isinstance(index, slice):
            return tuple(self._cells[: self._n][index])
        if not -self._n <= index < self._n:
            raise IndexError("tour index out of range")
        return self._cells[index % self._n]

    def __iter__(self) -> Iterator[int]:
        return iter(self._cells[: self._n])

    def __eq__(self, other: object) -> bool:
        if isinstance(other, TourView):
            other = tuple(other)
        if isinstance(other, (tuple, list)):
            return len(other) == self._n and tuple(self) == tuple(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return f"TourView({tuple(self)!r})"


class EnvState(NamedTuple):
    """The env after a step, read-only (a tuple; its arrays are read-only views).

    Attributes:
        layout: the field's :class:`FieldLayout`.
        position: the UAV's target position (an index into ``layout.targets``).
        uncovered: for every target position, whether it is still to be sprayed.
        n_uncovered: how many are.
        heading: the unit direction ``(dx, dy)`` of the last move (zero before the first).
        tour: the cells flown so far, start first (a :class:`TourView`).
        flight_time_s: the scored flight time so far.
        sorties: the sorties so far (1 until the first return to the station).
        steps: the steps taken this episode.
        liquid_left: the share of the tank still free in this sortie (1.0 without a tank).
        battery_soc: the battery's state of charge in this sortie (1.0 without a battery).
        at_rest: whether the UAV is at rest (on the station, no straight run open).
        marginal_s: for every target still to spray, what flying there now would add to the
            scored flight time (the physics observation's; ``None`` in the other modes); at the
            start's position, while the return is offered, the flight home and the turnaround;
            ``inf`` at the targets sprayed (the observation shows none of them).
        offered: the action mask (read-only; ``None`` in the modes that do not show it).
    """

    layout: FieldLayout
    position: int
    uncovered: np.ndarray
    n_uncovered: int
    heading: np.ndarray
    tour: TourView
    flight_time_s: float
    sorties: int
    steps: int
    liquid_left: float = 1.0
    battery_soc: float = 1.0
    at_rest: bool = True
    marginal_s: np.ndarray | None = None
    offered: np.ndarray | None = None
