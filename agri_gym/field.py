"""The field model: a grid of square cells, what each cell is, and the drone that flies it.

Cells are indexed row-major, ``i = r * cols + c``. Each cell is a spray *target* (must be
covered), *free* (may be flown over, never sprayed: a farm track) or *no-fly* (an obstacle that
must not be entered or crossed). One target is the start (the base the UAV takes off from).

This module owns the *geometry*: cell centres and the obstacle-aware shortest flight distance
between target cells. Converting distance into flight time is the scorer's job
(:mod:`agri_gym.tour`), so that flight time lives in exactly one module.

Geometry rules (documented once, here):

* cell ``(r, c)`` has its centre at ``((c + 0.5) * w, (r + 0.5) * w)`` with ``w`` the cell width;
* flight is confined to the field's bounding rectangle (a geofence): outside it counts as
  no-fly, so a leg may run along the border next to a flyable cell but not skirt an obstacle;
* a straight leg is allowed unless it passes through the interior of a no-fly area, or squeezes
  diagonally between two no-fly cells that touch only at a corner;
* a blocked leg is flown along the shortest any-angle path around the obstacles (a visibility
  graph over target centres and obstacle corners), so the distance matrix is a metric:
  symmetric, zero on the diagonal, satisfying the triangle inequality, and equal to the
  Euclidean distance when no obstacle is in the way.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from agri_gym.checks import (
    check_int_pair,
    check_positive_float,
    check_positive_int,
    describe,
    is_integer,
)
from agri_gym.drone import DroneSpec
from agri_gym.geometry import Geometry
from agri_gym.sorties import check_serviceable

__all__ = ["DEFAULT_DOSE_L_PER_HA", "MAX_CELLS", "CellKind", "Field", "check_field"]

#: The application rate when none is given (litres per hectare).
DEFAULT_DOSE_L_PER_HA = 15.0

#: The largest grid a Field accepts (a 100 ha field in 5 m cells is 40,000 cells). Checked
#: before anything is allocated; a bigger grid would not fit the per-cell data in memory.
MAX_CELLS = 4_000_000

_EPS = 1e-9


class CellKind(enum.IntEnum):
    """What a cell is. The integer values are stable (they appear in observations)."""

    TARGET = 0
    FREE = 1
    NOFLY = 2


_ASCII_TO_KIND = {
    ".": CellKind.TARGET,
    "S": CellKind.TARGET,
    "-": CellKind.FREE,
    "#": CellKind.NOFLY,
}
_KIND_TO_ASCII = {CellKind.TARGET: ".", CellKind.FREE: "-", CellKind.NOFLY: "#"}


@dataclass(frozen=True)
class Field:
    """A grid-mapped farm field. Build it with :meth:`rectangle` or :meth:`from_ascii`.

    Attributes:
        rows: number of grid rows (M in the paper).
        cols: number of grid columns (N in the paper).
        kinds: the :class:`CellKind` of every cell, row-major, ``rows * cols`` entries.
        start: row-major index of the start cell (a target).
        cell_width_m: side of a square cell in metres (the paper's w_grid = 5 m).
        drone: the UAV flying the field.
        name: a label used in benchmark tables (optional).
        georef: where the grid lies on Earth (:class:`agri_gym.geo.GeoRef`) for fields read
            from a boundary file; ``None`` for drawn fields. Not part of equality.
        dose_l_per_ha: the application rate, one number for every target or one per cell
            (row-major; only target cells' values are kept). Build it with :meth:`with_dose`.
    """

    rows: int
    cols: int
    kinds: tuple[CellKind, ...]
    start: int
    cell_width_m: float = 5.0
    drone: DroneSpec = field(default_factory=DroneSpec)
    name: str = ""
    georef: object | None = field(default=None, compare=False, repr=False)
    dose_l_per_ha: float | tuple[float, ...] = DEFAULT_DOSE_L_PER_HA

    def __post_init__(self) -> None:
        rows = check_positive_int(self.rows, "rows")
        cols = check_positive_int(self.cols, "cols")
        _check_size(rows, cols)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "cols", cols)
        object.__setattr__(
            self, "cell_width_m", check_positive_float(self.cell_width_m, "cell_width_m")
        )
        if not isinstance(self.drone, DroneSpec):
            raise ValueError(f"drone must be a DroneSpec, got {type(self.drone).__name__}")
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {type(self.name).__name__}")
        kinds = _as_kinds(self.kinds)
        if len(kinds) != rows * cols:
            raise ValueError(f"kinds has {len(kinds)} entries, expected rows*cols = {rows * cols}")
        object.__setattr__(self, "kinds", kinds)
        if not is_integer(self.start):
            raise ValueError(f"start must be a cell index (int), got {describe(self.start)}")
        start = int(self.start)
        if not 0 <= start < rows * cols:
            raise ValueError(f"start cell {describe(start)} is outside the {rows}x{cols} field")
        if kinds[start] is not CellKind.TARGET:
            raise ValueError(
                f"start cell {start} (row {start // cols}, col {start % cols}) is "
                f"{kinds[start].name.lower()}, it must be a target cell"
            )
        object.__setattr__(self, "start", start)
        unreachable = _unreachable_targets(self.kind_grid, start)
        if unreachable.size:
            cells = ", ".join(f"{t} (row {t // cols}, col {t % cols})" for t in unreachable[:8])
            raise ValueError(
                f"{unreachable.size} target cell(s) cannot be reached from the start without "
                f"crossing no-fly cells: {cells}"
            )
        object.__setattr__(self, "dose_l_per_ha", self._checked_dose(self.dose_l_per_ha))
        if self.drone.limited:
            check_serviceable(self)

    def __getstate__(self) -> dict[str, object]:
        # the caches (geometry, dense matrix, candidate lists) are rebuilt where needed: a field
        # sent to a worker process carries its cells, not hundreds of megabytes of distances
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict[str, object]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)

    # ----------------------------------------------------------------------------- builders
    @classmethod
    def rectangle(
        cls,
        rows: int,
        cols: int,
        cell_width_m: float = 5.0,
        start: tuple[int, int] = (0, 0),
        drone: DroneSpec | None = None,
        name: str = "",
    ) -> Field:
        """A full rectangle of targets, as in the paper (``start=(row, col)``)."""
        rows = check_positive_int(rows, "rows")
        cols = check_positive_int(cols, "cols")
        _check_size(rows, cols)
        start_cell = _cell_from_rc(start, rows, cols)
        return cls(
            rows=rows,
            cols=cols,
            kinds=(CellKind.TARGET,) * (rows * cols),
            start=start_cell,
            cell_width_m=cell_width_m,
            drone=drone if drone is not None else DroneSpec(),
            name=f"{rows}x{cols}" if isinstance(name, str) and not name else name,
        )

    @classmethod
    def from_ascii(
        cls,
        text: str,
        cell_width_m: float = 5.0,
        drone: DroneSpec | None = None,
        name: str = "",
    ) -> Field:
        """Parse a field drawn one character per cell.

        ``.`` target, ``-`` free (fly over, don't spray), ``#`` no-fly, ``S`` the start (a
        target). Blank lines before and after the drawing and surrounding spaces are ignored.
        Without an ``S`` the first target in row-major order is the start.
        """
        if not isinstance(text, str):
            raise ValueError(f"from_ascii expects a str, got {type(text).__name__}")
        lines = [line.strip() for line in text.strip().splitlines()]
        if not lines or not lines[0]:
            raise ValueError("from_ascii: the drawing is empty")
        width = len(lines[0])
        kinds: list[CellKind] = []
        start: int | None = None
        for r, line in enumerate(lines):
            if len(line) != width:
                raise ValueError(
                    f"from_ascii: ragged drawing, row {r} has {len(line)} cells, row 0 has {width}"
                )
            for c, char in enumerate(line):
                if char not in _ASCII_TO_KIND:
                    raise ValueError(
                        f"from_ascii: unknown character {char!r} at row {r}, col {c} "
                        "(use '.' target, '-' free, '#' no-fly, 'S' start)"
                    )
                if char == "S":
                    if start is not None:
                        raise ValueError("from_ascii: more than one start cell 'S'")
                    start = r * width + c
                kinds.append(_ASCII_TO_KIND[char])
        if CellKind.TARGET not in kinds:
            raise ValueError("from_ascii: the field has no target cells")
        if start is None:
            start = kinds.index(CellKind.TARGET)
        return cls(
            rows=len(lines),
            cols=width,
            kinds=tuple(kinds),
            start=start,
            cell_width_m=cell_width_m,
            drone=drone if drone is not None else DroneSpec(),
            name=name,
        )

    def with_drone(self, drone: DroneSpec) -> Field:
        """The same field (dose and geo-reference kept) flown by another drone."""
        return self._derived(drone=drone)

    def with_dose(self, l_per_ha: object) -> Field:
        """The same field with another application rate in litres per hectare.

        ``l_per_ha`` is one rate for every target, or a ``rows x cols`` array or nested list
        (a prescription map; values on free and no-fly cells are ignored). Every target needs
        a positive, finite rate: a cell that needs no spray is a free cell.
        """
        if isinstance(l_per_ha, (list, tuple, np.ndarray)):
            grid = _rates(l_per_ha, "with_dose: the prescription map")
            if grid.shape != (self.rows, self.cols):
                raise ValueError(
                    f"with_dose: the prescription map has shape {grid.shape}, the field is "
                    f"{self.rows} x {self.cols}"
                )
            flat = np.where(self.kind_grid.ravel() == CellKind.TARGET, grid.ravel(), 0.0)
            self._check_rates(flat)
            return self._derived(dose_l_per_ha=tuple(flat.tolist()))
        return self._derived(dose_l_per_ha=l_per_ha)

    def _derived(self, **changes: object) -> Field:
        new = dataclasses.replace(self, **changes)  # type: ignore[arg-type]
        # the geometry depends on the cells alone: share it rather than rebuild it
        for key in ("_geometry", "_dist", "_nearest_cache", "_mst_m", "kind_grid", "targets"):
            if key in self.__dict__ and key not in new.__dict__:
                new.__dict__[key] = self.__dict__[key]
        return new

    def _check_rates(self, per_cell: np.ndarray) -> None:
        on_targets = per_cell[self.targets]
        bad = ~np.isfinite(on_targets) | (on_targets <= 0)
        if bad.any():
            cell = int(self.targets[np.flatnonzero(bad)[0]])
            r, c = self.rc(cell)
            raise ValueError(
                f"dose at target cell {cell} (row {r}, col {c}) is {per_cell[cell]!r} L/ha: "
                "every target needs a positive, finite dose (a cell that needs no spray is a "
                "free cell)"
            )

    def _checked_dose(self, value: object) -> float | tuple[float, ...]:
        if isinstance(value, tuple):
            if len(value) != self.n_cells:
                raise ValueError(
                    f"dose_l_per_ha has {len(value)} entries, expected rows*cols = {self.n_cells}"
                )
            self._check_rates(_rates(value, "dose_l_per_ha"))
            return value
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)
        ):
            raise ValueError(
                f"dose_l_per_ha must be a number or a per-cell map, got {describe(value)}"
            )
        try:
            return check_positive_float(value, "dose_l_per_ha")
        except ValueError as exc:
            raise ValueError(f"{exc} (a cell that needs no spray is a free cell)") from None

    @cached_property
    def target_dose_l(self) -> np.ndarray:
        """Litres each target needs, indexed like :attr:`targets` (rate x cell area)."""
        area_ha = self.cell_width_m**2 / 10_000.0
        if isinstance(self.dose_l_per_ha, tuple):
            rates = np.asarray(self.dose_l_per_ha, dtype=np.float64)[self.targets]
        else:
            rates = np.full(self.n_targets, float(self.dose_l_per_ha))
        out = rates * area_ha
        out.setflags(write=False)
        return out

    # --------------------------------------------------------------------------- properties
    @property
    def n_cells(self) -> int:
        """Number of grid cells (rows * cols)."""
        return self.rows * self.cols

    @cached_property
    def kind_grid(self) -> np.ndarray:
        """The cell kinds as a ``(rows, cols)`` int8 array (a fresh read-only view)."""
        grid = np.fromiter(self.kinds, dtype=np.int8, count=len(self.kinds))
        grid = grid.reshape(self.rows, self.cols)
        grid.setflags(write=False)
        return grid

    @cached_property
    def targets(self) -> np.ndarray:
        """Row-major indices of the target cells, ascending (the start is among them)."""
        out = np.flatnonzero(self.kind_grid.ravel() == CellKind.TARGET).astype(np.int64)
        out.setflags(write=False)
        return out

    @property
    def n_targets(self) -> int:
        """Number of cells that must be sprayed."""
        return int(self.targets.size)

    @cached_property
    def target_position(self) -> np.ndarray:
        """For every cell, its position in :attr:`targets`, or -1 if it is not a target."""
        pos = np.full(self.n_cells, -1, dtype=np.int64)
        pos[self.targets] = np.arange(self.targets.size)
        pos.setflags(write=False)
        return pos

    def _pos(self, cell: int) -> int:
        return int(self.target_position[cell])

    def rc(self, cell: int) -> tuple[int, int]:
        """(row, col) of a row-major cell index."""
        return divmod(int(cell), self.cols)

    def centre_m(self, cell: int) -> tuple[float, float]:
        """(x, y) of a cell's centre in metres; x grows with the column, y with the row."""
        r, c = self.rc(cell)
        return ((c + 0.5) * self.cell_width_m, (r + 0.5) * self.cell_width_m)

    @cached_property
    def _geometry(self) -> Geometry:
        return Geometry(self.kind_grid)

    @cached_property
    def _dist(self) -> np.ndarray:
        dense = self._geometry.dense()
        dense.setflags(write=False)
        return dense

    @property
    def distance_matrix_m(self) -> np.ndarray:
        """Obstacle-aware flight distance in metres between targets, indexed like ``targets``.

        Dense ``n x n`` float64: 8 n^2 bytes (0.8 GB at 10,000 targets), built on first use
        (see :mod:`agri_gym.geometry` for its cost); prefer :meth:`leg_distances_m` and
        :meth:`nearest_targets` on big fields.
        """
        return self._dist * self.cell_width_m

    def leg_distances_m(self, a_cells: np.ndarray, b_cells: np.ndarray) -> np.ndarray:
        """Obstacle-aware flight distance in metres of many legs at once.

        ``a_cells`` and ``b_cells`` are equal-length arrays of *target* cells (row-major);
        entry ``k`` is the distance of the leg ``a_cells[k] -> b_cells[k]``. Needs no dense
        matrix: each leg costs a walk along its segment, plus a search over the obstacle
        corners both ends see when the straight line is blocked.
        """
        a = np.asarray(a_cells, dtype=np.int64).ravel()
        b = np.asarray(b_cells, dtype=np.int64).ravel()
        if a.shape != b.shape:
            raise ValueError(f"leg_distances_m: {a.size} start cells but {b.size} end cells")
        n = self.n_cells
        if ((a < 0) | (a >= n) | (b < 0) | (b >= n)).any():
            raise ValueError("leg_distances_m: every cell must be a target of the field")
        pos = self.target_position
        pa, pb = pos[a], pos[b]
        if (pa < 0).any() or (pb < 0).any():
            raise ValueError("leg_distances_m: every cell must be a target of the field")
        if "_dist" in self.__dict__:
            return self._dist[pa, pb] * self.cell_width_m
        return self._geometry.pair_distances(pa, pb) * self.cell_width_m

    def leg_distance_m(self, a: int, b: int) -> float:
        """Obstacle-aware flight distance in metres of one leg between two target cells.

        The scalar form of :meth:`leg_distances_m` (the same value), for callers that fly one
        leg at a time (the env's step): no arrays, no thread pool.
        """
        pos = self.target_position
        n = self.n_cells
        if not (0 <= a < n and 0 <= b < n):
            raise ValueError(f"leg_distance_m: cells {a} and {b} must both be targets")
        pa, pb = int(pos[a]), int(pos[b])
        if pa < 0 or pb < 0:
            raise ValueError(f"leg_distance_m: cells {a} and {b} must both be targets")
        return self.position_leg_distance_m(pa, pb)

    def position_leg_distance_m(self, pa: int, pb: int) -> float:
        """:meth:`leg_distance_m` between two target *positions* (indices into :attr:`targets`).

        Unchecked (the caller holds valid positions): the env's step flies one leg at a time,
        where the two cell checks are a fifth of the leg's cost.
        """
        if "_dist" in self.__dict__:
            return float(self._dist[pa, pb]) * self.cell_width_m
        return self._geometry.one_distance(pa, pb) * self.cell_width_m

    def nearest_targets(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Candidate lists: the ``k`` nearest other targets of every target by flight distance.

        Returns ``(idx, dist_m)``, both ``(n_targets, k)`` and sorted ascending; ``idx`` holds
        positions into :attr:`targets`. Exact, and cached per ``k``.
        """
        if not is_integer(k):
            raise ValueError(f"k must be an integer, got {k!r}")
        cache = self.__dict__.setdefault("_nearest_cache", {})
        if int(k) not in cache:
            idx, dist = self._geometry.nearest(int(k))
            dist = dist * self.cell_width_m
            idx.setflags(write=False)
            dist.setflags(write=False)
            cache[int(k)] = (idx, dist)
        return cache[int(k)]  # type: ignore[no-any-return]

    def mst_length_m(self) -> float:
        """Length in metres of the minimum spanning tree of the targets (flight distance)."""
        if "_mst_m" not in self.__dict__:
            self.__dict__["_mst_m"] = self._geometry.mst_length() * self.cell_width_m
        return float(self.__dict__["_mst_m"])

    def leg_waypoints_m(self, a: int, b: int) -> list[tuple[float, float]]:
        """The polyline (metres) flown from target cell ``a`` to target cell ``b``."""
        n = self.n_cells
        if not (0 <= int(a) < n and 0 <= int(b) < n):
            raise ValueError(f"leg_waypoints_m: cells {a} and {b} must both be targets")
        pa, pb = self._pos(a), self._pos(b)
        if pa < 0 or pb < 0:
            raise ValueError(f"leg_waypoints_m: cells {a} and {b} must both be targets")
        return [
            (x * self.cell_width_m, y * self.cell_width_m) for x, y in self._geometry.path(pa, pb)
        ]

    @property
    def has_obstacles(self) -> bool:
        """Whether any cell is no-fly."""
        return bool((self.kind_grid == CellKind.NOFLY).any())

    def to_ascii(self) -> str:
        """The field drawn with the characters :meth:`from_ascii` reads."""
        chars = [_KIND_TO_ASCII[k] for k in self.kinds]
        chars[self.start] = "S"
        return "\n".join(
            "".join(chars[r * self.cols : (r + 1) * self.cols]) for r in range(self.rows)
        )

    def __repr__(self) -> str:
        label = f" {self.name!r}" if self.name else ""
        return (
            f"Field{label}({self.rows}x{self.cols}, targets={self.n_targets}, start={self.start}, "
            f"w={self.cell_width_m} m, v={self.drone.speed_mps} m/s)"
        )


def check_field(value: object) -> Field:
    """``value`` itself if it is a :class:`Field`, else a ``ValueError`` naming its type."""
    if not isinstance(value, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(value).__name__}")
    return value


def _cell_from_rc(rc: Sequence[int], rows: int, cols: int) -> int:
    r, c = check_int_pair(rc, "start (row, col)")
    if not (0 <= r < rows and 0 <= c < cols):
        raise ValueError(f"start ({describe(r)}, {describe(c)}) is outside the {rows}x{cols} field")
    return r * cols + c


def _check_size(rows: int, cols: int) -> None:
    cells = rows * cols
    if cells > MAX_CELLS:
        shown = f"{cells:,}" if cells < 10**30 else describe(cells)
        raise ValueError(
            f"a {describe(rows)} x {describe(cols)} grid has {shown} cells, over the limit of "
            f"{MAX_CELLS:,}: use larger cells or split the field"
        )


def _rates(values: object, what: str) -> np.ndarray:
    """Application rates as float64; ``ValueError`` unless they are all numbers (no bool/str)."""
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError, OverflowError):  # ragged nesting, numbers beyond int64...
        raise ValueError(f"{what} must hold numbers only, got {describe(values)}") from None
    if arr.size and arr.dtype.kind not in "iuf":
        raise ValueError(f"{what} must hold numbers only, got {describe(values)}")
    return arr.astype(np.float64)


_KIND_BY_VALUE = (CellKind.TARGET, CellKind.FREE, CellKind.NOFLY)


def _as_kinds(values: object) -> tuple[CellKind, ...]:
    if isinstance(values, np.ndarray):
        arr = values.ravel()
        if arr.size and arr.dtype.kind not in "iu":
            raise ValueError(f"kinds must be CellKind values (0, 1, 2), got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() > 2):
            raise ValueError("kinds must be CellKind values (0, 1, 2)")
        return tuple(_KIND_BY_VALUE[v] for v in arr.tolist())
    if not isinstance(values, (tuple, list, range)):
        raise ValueError(
            f"kinds must be a tuple of CellKind values (0, 1, 2), got {type(values).__name__}"
        )
    for k, value in enumerate(values):
        if not (is_integer(value) and 0 <= value <= 2):
            raise ValueError(f"kinds[{k}] is {describe(value)}, not a CellKind value (0, 1, 2)")
    return tuple(_KIND_BY_VALUE[v] for v in values)


def _unreachable_targets(grid: np.ndarray, start: int) -> np.ndarray:
    """Targets not connected to the start through flyable cells.

    Flight can pass from a cell to an edge-neighbour, and between diagonal cells only around
    a third flyable cell (squeezing between two no-fly cells is not allowed), so reachability
    is exactly 4-connectivity of the flyable (target and free) cells.
    """
    from scipy.ndimage import label

    labels, _ = label(grid != CellKind.NOFLY)
    flat = labels.ravel()
    mask = (grid.ravel() == CellKind.TARGET) & (flat != flat[start])
    return np.flatnonzero(mask)
