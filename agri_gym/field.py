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

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["CellKind", "DroneSpec", "Field"]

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


def _positive_finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    result = float(value)
    if not math.isfinite(result) or result <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return result


def _positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if int(value) <= 0:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


MOTION_MODELS = ("paper", "stop-and-turn")


@dataclass(frozen=True)
class DroneSpec:
    """The spraying UAV. Defaults are the paper's (5 m/s, distance / speed).

    Attributes:
        speed_mps: cruise speed in metres per second (the paper's 5.0 m/s).
        motion: how a path turns into flight time (:mod:`agri_gym.motion`): ``"paper"``
            (distance / speed, no cost for turning) or ``"stop-and-turn"`` (the UAV stops at
            every change of heading and flies each straight run rest to rest).
        accel_mps2: acceleration and braking in m/s^2 (stop-and-turn only).
        jerk_mps3: an optional jerk limit in m/s^3 (S-curve profile; stop-and-turn only).
    """

    speed_mps: float = 5.0
    motion: str = "paper"
    accel_mps2: float = 2.5
    jerk_mps3: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed_mps", _positive_finite(self.speed_mps, "speed_mps"))
        if self.motion not in MOTION_MODELS:
            raise ValueError(f"motion must be one of {MOTION_MODELS}, got {self.motion!r}")
        object.__setattr__(self, "accel_mps2", _positive_finite(self.accel_mps2, "accel_mps2"))
        if self.jerk_mps3 is not None:
            object.__setattr__(self, "jerk_mps3", _positive_finite(self.jerk_mps3, "jerk_mps3"))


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
    """

    rows: int
    cols: int
    kinds: tuple[CellKind, ...]
    start: int
    cell_width_m: float = 5.0
    drone: DroneSpec = field(default_factory=DroneSpec)
    name: str = ""
    georef: object | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        rows = _positive_int(self.rows, "rows")
        cols = _positive_int(self.cols, "cols")
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "cols", cols)
        object.__setattr__(
            self, "cell_width_m", _positive_finite(self.cell_width_m, "cell_width_m")
        )
        if not isinstance(self.drone, DroneSpec):
            raise ValueError(f"drone must be a DroneSpec, got {type(self.drone).__name__}")
        try:
            kinds = tuple(CellKind(int(k)) for k in self.kinds)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"kinds must be CellKind values (0, 1, 2): {exc}") from None
        if len(kinds) != rows * cols:
            raise ValueError(f"kinds has {len(kinds)} entries, expected rows*cols = {rows * cols}")
        object.__setattr__(self, "kinds", kinds)
        if isinstance(self.start, bool) or not isinstance(self.start, (int, np.integer)):
            raise ValueError(f"start must be a cell index (int), got {self.start!r}")
        start = int(self.start)
        if not 0 <= start < rows * cols:
            raise ValueError(f"start cell {start} is outside the {rows}x{cols} field")
        if kinds[start] is not CellKind.TARGET:
            raise ValueError(
                f"start cell {start} (row {start // cols}, col {start % cols}) is "
                f"{kinds[start].name.lower()}, it must be a target cell"
            )
        object.__setattr__(self, "start", start)
        start_row = self._dist[self._pos(start)]
        unreachable = [int(t) for t in self.targets if not np.isfinite(start_row[self._pos(t)])]
        if unreachable:
            cells = ", ".join(f"{t} (row {t // cols}, col {t % cols})" for t in unreachable[:8])
            raise ValueError(
                f"{len(unreachable)} target cell(s) cannot be reached from the start without "
                f"crossing no-fly cells: {cells}"
            )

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
        rows = _positive_int(rows, "rows")
        cols = _positive_int(cols, "cols")
        start_cell = _cell_from_rc(start, rows, cols)
        return cls(
            rows=rows,
            cols=cols,
            kinds=(CellKind.TARGET,) * (rows * cols),
            start=start_cell,
            cell_width_m=cell_width_m,
            drone=drone if drone is not None else DroneSpec(),
            name=name or f"{rows}x{cols}",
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
        """The same field flown by another drone."""
        return Field(
            self.rows,
            self.cols,
            self.kinds,
            self.start,
            self.cell_width_m,
            drone,
            self.name,
            self.georef,
        )

    # --------------------------------------------------------------------------- properties
    @property
    def n_cells(self) -> int:
        """Number of grid cells (rows * cols)."""
        return self.rows * self.cols

    @cached_property
    def kind_grid(self) -> np.ndarray:
        """The cell kinds as a ``(rows, cols)`` int8 array (a fresh read-only view)."""
        grid = np.array([int(k) for k in self.kinds], dtype=np.int8).reshape(self.rows, self.cols)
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
    def _geometry(self) -> _Geometry:
        return _Geometry.build(self)

    @property
    def _dist(self) -> np.ndarray:
        return self._geometry.target_dist

    @property
    def distance_matrix_m(self) -> np.ndarray:
        """Obstacle-aware flight distance in metres between targets, indexed like ``targets``."""
        return self._geometry.target_dist * self.cell_width_m

    def leg_distances_m(self, a_cells: np.ndarray, b_cells: np.ndarray) -> np.ndarray:
        """Obstacle-aware flight distance in metres of many legs at once.

        ``a_cells`` and ``b_cells`` are equal-length arrays of *target* cells (row-major);
        entry ``k`` is the distance of the leg ``a_cells[k] -> b_cells[k]``.
        """
        pos = self.target_position
        pa = pos[np.asarray(a_cells, dtype=np.int64)]
        pb = pos[np.asarray(b_cells, dtype=np.int64)]
        if (pa < 0).any() or (pb < 0).any():
            raise ValueError("leg_distances_m: every cell must be a target")
        return self._dist[pa, pb] * self.cell_width_m

    def leg_waypoints_m(self, a: int, b: int) -> list[tuple[float, float]]:
        """The polyline (metres) flown from target cell ``a`` to target cell ``b``."""
        pa, pb = self._pos(a), self._pos(b)
        if pa < 0 or pb < 0:
            raise ValueError(f"leg_waypoints_m: cells {a} and {b} must both be targets")
        return [
            (x * self.cell_width_m, y * self.cell_width_m) for x, y in self._geometry.path(pa, pb)
        ]

    @property
    def has_obstacles(self) -> bool:
        """Whether any cell is no-fly."""
        return CellKind.NOFLY in self.kinds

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


def _cell_from_rc(rc: Sequence[int], rows: int, cols: int) -> int:
    try:
        r, c = (int(v) for v in rc)
    except (TypeError, ValueError):
        raise ValueError(f"start must be a (row, col) pair, got {rc!r}") from None
    if not (0 <= r < rows and 0 <= c < cols):
        raise ValueError(f"start {tuple(rc)} is outside the {rows}x{cols} field")
    return r * cols + c


# ------------------------------------------------------------------------------ geometry
@dataclass(frozen=True)
class _Geometry:
    """Distances in *cell units* (multiply by the cell width for metres)."""

    points: np.ndarray  # (P, 2) x, y: the targets first, then obstacle corners
    n_targets: int
    target_dist: np.ndarray  # (n_targets, n_targets)
    predecessors: np.ndarray | None  # over all points, None when no obstacles

    @staticmethod
    def build(fld: Field) -> _Geometry:
        grid = fld.kind_grid
        targets = np.flatnonzero(grid.ravel() == CellKind.TARGET)
        centres = np.stack([targets % fld.cols + 0.5, targets // fld.cols + 0.5], axis=1)
        diff = centres[:, None, :] - centres[None, :, :]
        euclid = np.sqrt((diff**2).sum(-1))
        nofly = grid == CellKind.NOFLY
        if not nofly.any():
            euclid.setflags(write=False)
            return _Geometry(centres, len(targets), euclid, None)

        corners = _obstacle_corners(nofly)
        points = np.concatenate([centres, corners], axis=0)
        blocker = _Blockers(nofly)
        n_pts = len(points)
        ii, jj = np.triu_indices(n_pts, k=1)
        visible = blocker.visible(points[ii], points[jj])
        lengths = np.sqrt(((points[ii] - points[jj]) ** 2).sum(-1))
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import shortest_path

        graph = coo_matrix(
            (lengths[visible], (ii[visible], jj[visible])), shape=(n_pts, n_pts)
        ).tocsr()
        nt = len(targets)
        dist, pred = shortest_path(
            graph, method="D", directed=False, indices=np.arange(nt), return_predecessors=True
        )
        target_dist = np.ascontiguousarray(dist[:, :nt])
        # Dijkstra from each source gives the same value both ways up to rounding: average to
        # make the matrix exactly symmetric.
        target_dist = 0.5 * (target_dist + target_dist.T)
        target_dist.setflags(write=False)
        return _Geometry(points, nt, target_dist, pred)

    def path(self, pa: int, pb: int) -> list[tuple[float, float]]:
        if self.predecessors is None or pa == pb:
            return [tuple(self.points[pa]), tuple(self.points[pb])]  # type: ignore[list-item]
        seq = [pb]
        node = pb
        while node != pa:
            node = int(self.predecessors[pa, node])
            if node < 0:
                raise ValueError(f"no path between target positions {pa} and {pb}")
            seq.append(node)
        return [(float(self.points[k, 0]), float(self.points[k, 1])) for k in reversed(seq)]


def _obstacle_corners(nofly: np.ndarray) -> np.ndarray:
    """Grid vertices that touch both a no-fly cell and a flyable cell (inside the geofence)."""
    rows, cols = nofly.shape
    padded = np.ones((rows + 2, cols + 2), dtype=bool)  # outside the geofence counts as blocked
    padded[1:-1, 1:-1] = nofly
    # vertex (y, x) touches cells (y-1..y, x-1..x) -> padded indices (y..y+1, x..x+1)
    quad = np.stack(
        [padded[:-1, :-1], padded[:-1, 1:], padded[1:, :-1], padded[1:, 1:]], axis=0
    )  # (4, rows+1, cols+1)
    inner_nofly = np.zeros_like(padded)
    inner_nofly[1:-1, 1:-1] = nofly
    touches_nofly = np.stack(
        [inner_nofly[:-1, :-1], inner_nofly[:-1, 1:], inner_nofly[1:, :-1], inner_nofly[1:, 1:]]
    ).any(0)
    touches_free = (~quad).any(0)
    # A pinch vertex (two no-fly cells meeting diagonally) is never a turning point: turning
    # there would squeeze the UAV between the two obstacles.
    pinch = np.zeros_like(touches_free)
    pinch[1:-1, 1:-1] = _pinch_mask(nofly)
    ys, xs = np.nonzero(touches_nofly & touches_free & ~pinch)
    return np.stack([xs, ys], axis=1).astype(float)


def _pinch_mask(nofly: np.ndarray) -> np.ndarray:
    """Interior grid vertices where exactly two diagonal no-fly cells meet; (rows-1, cols-1)."""
    a, b, c, d = nofly[:-1, :-1], nofly[:-1, 1:], nofly[1:, :-1], nofly[1:, 1:]
    return (a & d & ~b & ~c) | (b & c & ~a & ~d)


class _Blockers:
    """Vectorised test of straight legs against the no-fly cells."""

    def __init__(self, nofly: np.ndarray) -> None:
        # The geofence: outside the field counts as no-fly, so a leg can't skirt an obstacle by
        # running along the field's border. Padded coordinates are shifted back by one below.
        rows, cols = nofly.shape
        padded = np.ones((rows + 2, cols + 2), dtype=bool)
        padded[1:-1, 1:-1] = nofly
        real = np.zeros_like(padded)
        real[1:-1, 1:-1] = nofly
        nofly = padded
        ys, xs = np.nonzero(real)
        boxes = [np.stack([xs, ys, xs + 1, ys + 1], axis=1)]
        # A leg running along the shared edge of two adjacent blocked cells is inside their
        # union; pairs of two outside cells can't matter (legs never leave the field).
        h = nofly[:, :-1] & nofly[:, 1:] & (real[:, :-1] | real[:, 1:])
        hy, hx = np.nonzero(h)
        boxes.append(np.stack([hx, hy, hx + 2, hy + 1], axis=1))
        v = nofly[:-1, :] & nofly[1:, :] & (real[:-1, :] | real[1:, :])
        vy, vx = np.nonzero(v)
        boxes.append(np.stack([vx, vy, vx + 1, vy + 2], axis=1))
        self.boxes = np.concatenate(boxes, axis=0).astype(float) - 1.0  # (B, 4) x0 y0 x1 y1
        # Any leg through a pinch vertex either crosses a no-fly interior or squeezes between
        # the two obstacles, so passing through one is blocked whatever the direction.
        py, px = np.nonzero(_pinch_mask(nofly))
        self.pinches = np.stack([px, py], axis=1).astype(float)

    def visible(self, p: np.ndarray, q: np.ndarray, chunk: int = 4096) -> np.ndarray:
        out = np.empty(len(p), dtype=bool)
        for s in range(0, len(p), chunk):
            out[s : s + chunk] = self._visible(p[s : s + chunk], q[s : s + chunk])
        return out

    def _visible(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        d = q - p  # (S, 2)
        x0, y0, x1, y1 = (self.boxes[:, k][None, :] for k in range(4))
        px, py = p[:, 0:1], p[:, 1:2]
        dx, dy = d[:, 0:1], d[:, 1:2]
        t_lo = np.zeros((len(p), len(self.boxes)))
        t_hi = np.ones_like(t_lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            for pc, dc, lo, hi in ((px, dx, x0, x1), (py, dy, y0, y1)):
                zero = np.abs(dc) < _EPS
                ta = (lo - pc) / np.where(zero, 1.0, dc)
                tb = (hi - pc) / np.where(zero, 1.0, dc)
                t_enter = np.where(zero, -np.inf, np.minimum(ta, tb))
                t_exit = np.where(zero, np.inf, np.maximum(ta, tb))
                # A leg parallel to this axis is inside the slab only strictly between its walls.
                inside = (pc > lo + _EPS) & (pc < hi - _EPS)
                t_enter = np.where(zero & ~inside, np.inf, t_enter)
                t_lo = np.maximum(t_lo, t_enter)
                t_hi = np.minimum(t_hi, t_exit)
        seg_len = np.sqrt((d**2).sum(1))[:, None]
        crosses = (t_hi - t_lo) * seg_len > 1e-7
        if crosses.any():
            # Long enough overlap with the closed box: blocked unless it runs along an edge.
            with np.errstate(invalid="ignore"):
                tm = 0.5 * (t_lo + t_hi)
                mx = px + tm * dx
                my = py + tm * dy
            strictly = (mx > x0 + _EPS) & (mx < x1 - _EPS) & (my > y0 + _EPS) & (my < y1 - _EPS)
            crosses &= strictly
        blocked = crosses.any(1)
        if len(self.pinches):
            blocked |= _through_points(p, d, self.pinches)
        return ~blocked


def _through_points(p: np.ndarray, d: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Legs whose interior (endpoints excluded) passes through any of ``pts``."""
    rel = pts[None, :, :] - p[:, None, :]  # (S, K, 2)
    dx, dy = d[:, 0:1], d[:, 1:2]
    cross = rel[..., 0] * dy - rel[..., 1] * dx
    len2 = dx**2 + dy**2
    t = (rel[..., 0] * dx + rel[..., 1] * dy) / np.where(len2 > 0, len2, 1.0)
    return ((np.abs(cross) < 1e-9) & (t > _EPS) & (t < 1 - _EPS)).any(1)
