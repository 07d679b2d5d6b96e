"""Swaths: the stop-and-turn decomposition, permutation QUBOs over the ends of straight runs.

Under stop-and-turn a tour's time is ruled by its stops, and what real coverage tools fly is
long straight swaths. A *swath* here is a maximal stretch of targets along one grid line (a row
or a column; the start left out), with no no-fly cell between consecutive targets. Flown whole
it is one straight run, whose time ``run_s`` is known (rest to rest over its length). A *swath
tour* flies every swath once, in either direction, and joins the exit of one swath to the
entry of the next by a leg. Its flight time under stop-and-turn is::

    T = sum over swaths run_s(s) + sum over joins leg_s(exit, entry)

with ``leg_s`` the leg flown rest to rest (:func:`agri_gym.costs.leg_times_s`): the UAV stops
at both ends of a join, because a join changes heading. A swath of another line is off the
heading, and two swaths of one line are split by a no-fly cell (a detour bends) or by the
start, the one case of a join flown straight on: those joins (the swaths either side of the
start, and the start into a swath of its own line) are charged what the merged run adds
(:meth:`SwathGraph.pair_s`). So the turn terms over three consecutive cells factor into pairs:
inside a swath every triple is straight on (no stop), at its ends every triple turns (a stop),
and the model time equals the flight time of every swath tour except one that passes straight
through a one-cell swath (a join, the cell, a join on one heading: no stop there, so the model
is above the truth). That is the restriction of the triples this model makes, and the
objective is quadratic in the paper's variables:

* items: the ``2 S`` swath ends; ``x[t, e]`` = "at end ``e`` at step ``t``", one-hot on both
  axes (the paper's permutation QUBO, start fixed before step 0);
* pair cost ``P[e, f] = -M`` when ``e`` and ``f`` are the two ends of one swath (flying it:
  every whole-swath order flies every swath, so the runs are a constant), else
  ``leg_s(e, f)`` (a join);
* ``M`` (:attr:`SwathSettings.bond`) is twice the longest join of the sub-problem (and at least
  one second), so no permutation that splits a swath is cheaper than the best one that keeps
  every swath whole (:func:`window_qubo`); orders that split one are discarded when decoded.

The plan: a construction (the boustrophedon over swaths: lines from the start's line outward,
each line's swaths from the end nearer the UAV), then windows of ``k`` consecutive swaths of
the tour (``2 k`` items) with a fixed head (the exit of the swath before) and a fixed tail (the
entry of the swath after). All windows of a round are disjoint permutation blocks of one QUBO,
solved in one call by any :class:`~planners.decompose.solvers.SubSolver` (the local engine,
Amplify AE, dwave SA: the model is quadratic, so SA gets it whole); a window's new order is kept
only if it is cheaper. The cut points shift by ``k // 3 + 1`` each round and ``k`` grows by
``window_step`` after a cycle with no gain; when the tour has at most ``k`` swaths, the window
is the whole tour (one direct QUBO). Rows and columns are both built; the budget goes to the
one whose construction is cheaper (shared when they are within ``share_within``), and the
fastest tour under :func:`agri_gym.costs.tour_time_s` is kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from dataclasses import field as dataclass_field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agri_gym.costs import leg_times_s, run_times_s, tour_time_s
from agri_gym.field import CellKind, Field
from planners.base import OutOfTime
from planners.decompose.run import RoundStats
from planners.decompose.solvers import SolveCall, SubSolver, order_costs
from planners.decompose.subqubo import BlockCosts, SubPath

__all__ = [
    "SwathGraph",
    "SwathSettings",
    "iter_mixed_graphs",
    "mixed_graphs",
    "plan_swaths",
    "swath_graph",
    "window_qubo",
]

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
ORIENTATIONS = ("rows", "columns")
#: The share of ``plan_swaths``' budget that constructing the mixed graphs' first tours may
#: take (a wide parcel has hundreds of cuts, each graph's tour a nearest-first pass over its
#: swaths), estimated from the work (not the clock, so the same call builds the same graphs
#: on a busy machine): :data:`MIXED_STEP_S` per swath of each graph. The graphs past the
#: share are left out (``info["graphs_skipped"]``).
MIXED_BUILD_SHARE = 0.15
#: The share of the budget after which no more mixed graphs are built whatever the estimate
#: says (the estimate can be far off where joins detour around obstacles).
MIXED_CLOCK_SHARE = 0.4
#: CPU seconds of one nearest-first step of :func:`_construct` (measured: 1.7 s for the 196
#: mixed graphs of 74 swaths of the parcel fr-052).
MIXED_STEP_S = 1.2e-4


#: Legs computed between two looks at a deadline in :meth:`SwathGraph.join_s`.
JOIN_CHUNK = 128


@dataclass(frozen=True)
class SwathSettings:
    """Knobs of the swath decomposition (see the module docstring).

    Attributes:
        window: first window length ``k``, in swaths (a QUBO of ``(2 k) ** 2`` variables).
        max_window: longest window; a tour of at most this many swaths is one direct QUBO.
        window_step: growth of ``k`` after a cycle of shifts without gain.
        round_s: longest search of one round's QUBO.
        bond: ``M`` as a multiple of the sub-problem's longest join (at least 2, see
            :func:`window_qubo`).
        share_within: both orientations get budget when their constructions are within this
            fraction of each other (otherwise only the cheaper one is searched).
    """

    window: int = 12
    max_window: int = 40
    window_step: int = 4
    round_s: float = 0.3
    bond: float = 2.0
    share_within: float = 0.3

    def __post_init__(self) -> None:
        for name in ("window", "max_window", "window_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.window < 2 or self.max_window < self.window:
            raise ValueError(
                f"need 2 <= window <= max_window, got window={self.window}, "
                f"max_window={self.max_window}"
            )
        for name in ("round_s", "bond", "share_within"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.bond < 2.0:
            raise ValueError(f"bond must be >= 2 (a split swath must never pay), got {self.bond}")


@dataclass(frozen=True)
class SwathGraph:
    """The swaths of a field in one orientation, and the costs between their ends.

    End ``2 s`` is swath ``s``'s first cell (lowest column or row), end ``2 s + 1`` its last;
    end ``2 S`` is the start. Flying swath ``s`` *from* end ``e`` means entering at ``e``.

    Attributes:
        field: the field.
        orientation: ``"rows"``, ``"columns"`` or a mixed one's label (``"rows|columns@c4"``:
            rows left of column 4, columns from it on).
        swaths: each swath's target cells, in line order.
        axis: each swath's axis (0 along a row, 1 along a column).
        length_m: each swath's length, first cell centre to last.
        run_s: each swath flown whole as one run, rest to rest.
        end_cell: the cell of every end (``2 S + 1`` entries, the start last).
    """

    field: Field
    orientation: str
    swaths: tuple[tuple[int, ...], ...]
    run_s: FloatArray
    end_cell: IntArray
    axis: IntArray
    length_m: FloatArray
    _legs: dict[tuple[int, int], float] = dataclass_field(
        default_factory=dict, repr=False, compare=False
    )

    @property
    def n_swaths(self) -> int:
        """``S``."""
        return len(self.swaths)

    @property
    def start_end(self) -> int:
        """The end id of the start (``2 S``)."""
        return 2 * self.n_swaths

    def join_s(self, a: IntArray, b: IntArray, until: float = math.inf) -> FloatArray:
        """Leg time from end ``a`` to end ``b`` flown rest to rest (vectorised, cached).

        Raises :class:`planners.base.OutOfTime` once ``until`` (a ``time.perf_counter()``
        instant) has passed with legs still to compute; those computed stay cached.
        """
        a = np.asarray(a, dtype=np.int64).ravel()
        b = np.asarray(b, dtype=np.int64).ravel()
        ca, cb = self.end_cell[a], self.end_cell[b]
        key = ca * self.field.n_cells + cb
        out = np.empty(a.size)
        uniq, inverse = np.unique(key, return_inverse=True)
        vals = np.empty(uniq.size)
        missing: list[int] = []
        for u, k in enumerate(uniq.tolist()):
            v = self._legs.get(divmod(k, self.field.n_cells))
            if v is None:
                missing.append(u)
            else:
                vals[u] = v
        # in chunks, so that a deadline is looked at between them: a stop-and-turn leg around
        # obstacles costs a fraction of a millisecond, a window thousands of them
        chunk = JOIN_CHUNK if math.isfinite(until) else max(len(missing), 1)
        for lo in range(0, len(missing), chunk):
            if time.perf_counter() > until:
                raise OutOfTime("the deadline passed while the joins were computed")
            m = np.asarray(missing[lo : lo + chunk], dtype=np.int64)
            fa, fb = np.divmod(uniq[m], self.field.n_cells)
            got = leg_times_s(self.field, fa, fb)
            vals[m] = got
            pairs = zip(fa.tolist(), fb.tolist(), strict=True)
            self._legs.update(zip(pairs, got.tolist(), strict=True))
        out[:] = vals[inverse]
        return out

    def pair_s(self, a: IntArray, b: IntArray, until: float = math.inf) -> FloatArray:
        """The model's pair cost: a join, or a swath's ``run_s`` between its two ends.

        (:func:`window_qubo` puts the bond in place of the runs: every whole-swath order pays
        every run, so they are a constant.) ``until``: as in :meth:`join_s`.
        """
        a = np.asarray(a, dtype=np.int64).ravel()
        b = np.asarray(b, dtype=np.int64).ravel()
        out = self.join_s(a, b, until)
        s = self.start_end
        same = (a // 2 == b // 2) & (a != b) & (a < s) & (b < s)
        out[same] = self.run_s[a[same] // 2]
        self._straight_on(a, b, out, ~same & (a != b))
        return out

    def _straight_on(self, a: IntArray, b: IntArray, out: FloatArray, joins: NDArray[Any]) -> None:
        """Joins that continue a swath's heading: the runs merge, and the join pays the rest.

        A join along a grid line can (the two swaths either side of the start, the start and
        a swath of its own line; with swaths of both orientations, a swath that a join
        continues into another's line): when the UAV flies straight on from swath ``A``
        through the join into swath ``B``, one run ``t(L_A + d + L_B)`` replaces ``t(L_A)``,
        the join and ``t(L_B)``, and as ``run_s`` already pays ``A`` and ``B``, the join costs
        ``t(L_A + d + L_B) - t(L_A) - t(L_B)`` (``L = 0`` for a side that does not merge).
        """
        f = self.field
        if f.drone.motion == "paper":
            return
        cols = f.cols
        ca, cb = self.end_cell[a], self.end_cell[b]
        dr = cb // cols - ca // cols
        dc = cb % cols - ca % cols
        cand = np.flatnonzero(joins & ((dr == 0) != (dc == 0)))
        if cand.size == 0:
            return
        a, b, dr, dc = a[cand], b[cand], dr[cand], dc[cand]
        gap = (np.abs(dr) + np.abs(dc)) * f.cell_width_m
        flown = f.leg_distances_m(ca[cand], cb[cand])
        straight = flown <= gap * (1.0 + 1e-12) + 1e-12
        s = self.start_end
        # a swath's heading: along its axis (0 rows: +columns, 1 columns: +rows) toward its
        # last cell when flown first-to-last; end 2 t + 1 is the last cell, so leaving there
        # (or entering at 2 t) it is flown toward higher cells
        axis = np.append(self.axis, -1)
        ax_a, ax_b = axis[np.minimum(a, s) // 2], axis[np.minimum(b, s) // 2]
        sign_a = np.where(a % 2 == 1, 1, -1)
        sign_b = np.where(b % 2 == 0, 1, -1)

        def along(ax: IntArray, sign: IntArray) -> NDArray[Any]:
            return ((ax == 0) & (dr == 0) & (np.sign(dc) == sign)) | (
                (ax == 1) & (dc == 0) & (np.sign(dr) == sign)
            )

        merge_a = (a < s) & along(ax_a, sign_a)
        merge_b = (b < s) & along(ax_b, sign_b)
        length = self.length_m
        la = np.where(merge_a, length[np.minimum(a, s - 1) // 2], 0.0)
        lb = np.where(merge_b, length[np.minimum(b, s - 1) // 2], 0.0)
        use = straight & ((la > 0) | (lb > 0))
        if not use.any():
            return

        def t(x: FloatArray) -> FloatArray:
            return np.asarray(run_times_s(f, x))

        la, lb, g = la[use], lb[use], gap[use]
        out[cand[use]] = t(la + g + lb) - t(la) - t(lb)

    def cost_s(self, ends: IntArray) -> float:
        """Model time of a sequence of ends (pairs flown as swaths, the rest as joins)."""
        e = np.asarray(ends, dtype=np.int64)
        return float(self.pair_s(e[:-1], e[1:]).sum()) if e.size > 1 else 0.0

    def tour(self, ends: IntArray) -> tuple[int, ...]:
        """The cells of a swath tour given as the start end then entry, exit, entry, ..."""
        cells = [self.field.start]
        for entry in np.asarray(ends, dtype=np.int64)[1::2].tolist():
            sw = self.swaths[entry // 2]
            cells.extend(sw if entry % 2 == 0 else sw[::-1])
        return tuple(int(c) for c in cells)


def swath_graph(
    field: Field,
    orientation: str = "rows",
    legs: dict[tuple[int, int], float] | None = None,
    *,
    axis_grid: NDArray[Any] | None = None,
) -> SwathGraph:
    """The swaths of ``field`` along rows or columns (see the module docstring).

    ``legs``: a cache of leg times by (cell, cell) to share with other graphs of the field.
    ``axis_grid``: a ``(rows, cols)`` array of 0 (the cell is flown along its row) and 1
    (along its column) for swaths of both orientations (:func:`mixed_graphs`);
    ``orientation`` is then only the graph's label. A swath ends where the axis changes.
    """
    if not isinstance(field, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
    if axis_grid is None:
        if orientation not in ORIENTATIONS:
            raise ValueError(f"orientation must be one of {ORIENTATIONS}, got {orientation!r}")
        axis_grid = np.full((field.rows, field.cols), ORIENTATIONS.index(orientation))
    axis_grid = np.asarray(axis_grid)
    if axis_grid.shape != (field.rows, field.cols) or not np.isin(axis_grid, (0, 1)).all():
        raise ValueError(f"axis_grid must be a {field.rows}x{field.cols} array of 0 and 1")
    kinds = np.asarray(field.kind_grid)
    cols = field.cols
    swaths: list[tuple[int, ...]] = []
    axes: list[int] = []
    is_start = np.zeros(kinds.shape, dtype=bool)
    is_start[divmod(field.start, cols)] = True
    target, nofly = kinds == CellKind.TARGET, kinds == CellKind.NOFLY
    for ax in (0, 1):
        mine = axis_grid == ax
        # along each line (a row, or a column read as a row): a run of this axis's targets
        # ends at a no-fly cell, the start or a target of the other axis; free cells between
        # targets do not end it (vectorised: a python loop over cells took 3.7 s at 15k)
        keep, stop = target & mine & ~is_start, nofly | is_start | (target & ~mine)
        if ax == 1:
            keep, stop = keep.T, stop.T
        lines, ats = np.nonzero(keep)  # line by line, in order along each
        run = np.cumsum(stop, axis=1)[lines, ats] + lines * (keep.shape[1] + 1)
        cells = lines * cols + ats if ax == 0 else ats * cols + lines
        for part in np.split(cells, np.flatnonzero(np.diff(run)) + 1) if cells.size else ():
            swaths.append(tuple(part.tolist()))
            axes.append(ax)
    w = field.cell_width_m
    lengths = np.asarray(
        [
            (abs(sw[-1] % cols - sw[0] % cols) if ax == 0 else abs(sw[-1] // cols - sw[0] // cols))
            * w
            for sw, ax in zip(swaths, axes, strict=True)
        ],
        dtype=float,
    )
    run = run_times_s(field, lengths)
    ends = [c for sw in swaths for c in (sw[0], sw[-1])] + [field.start]
    return SwathGraph(
        field,
        orientation,
        tuple(swaths),
        np.asarray(run, dtype=float),
        np.asarray(ends, dtype=np.int64),
        np.asarray(axes, dtype=np.int64),
        lengths,
        {} if legs is None else legs,
    )


def mixed_graphs(
    field: Field, legs: dict[tuple[int, int], float] | None = None
) -> list[SwathGraph]:
    """Swath graphs of both orientations: the field cut once, rows one side, columns the other.

    Every vertical cut (between columns ``c - 1`` and ``c``) and horizontal cut, each both
    ways round: ``2 (rows - 1 + cols - 1)`` graphs. On small fields broken by obstacles the
    best tour often flies one part along rows and another along columns (docs/turns.md).
    """
    return list(iter_mixed_graphs(field, legs))


def iter_mixed_graphs(
    field: Field, legs: dict[tuple[int, int], float] | None = None
) -> Iterator[SwathGraph]:
    """The graphs of :func:`mixed_graphs`, one at a time (each built when it is asked for)."""
    r_idx, c_idx = np.indices((field.rows, field.cols))
    for name, idx, n in (("c", c_idx, field.cols), ("r", r_idx, field.rows)):
        for cut in range(1, n):
            for low in (0, 1):
                grid = np.where(idx < cut, low, 1 - low)
                label = f"{ORIENTATIONS[low]}|{ORIENTATIONS[1 - low]}@{name}{cut}"
                yield swath_graph(field, label, legs, axis_grid=grid)


def _construct(g: SwathGraph) -> IntArray:
    """Boustrophedon over swaths: lines from the start's outward, the nearer side first.

    A graph of both orientations gets the nearest swath end next, from the start on.
    """
    if g.orientation not in ORIENTATIONS:
        nearest = _nearest_first(g)
        if nearest is None:  # only with a deadline
            raise RuntimeError("the nearest-first pass stopped without a deadline")
        return nearest
    cols = g.field.cols
    line_of = [(s[0] % cols if g.orientation == "columns" else s[0] // cols) for s in g.swaths]
    r0 = g.field.start % cols if g.orientation == "columns" else g.field.start // cols
    by_line: dict[int, list[int]] = {}
    for s, line in enumerate(line_of):
        by_line.setdefault(line, []).append(s)
    best: IntArray | None = None
    best_cost = math.inf
    for low_first in (True, False):
        low = sorted((ln for ln in by_line if ln <= r0), reverse=True)
        high = sorted(ln for ln in by_line if ln > r0)
        lines = low + high if low_first else high + low
        ends = [g.start_end]
        for line in lines:
            group = by_line[line]
            here = np.asarray([ends[-1], ends[-1]])
            d = g.join_s(here, np.asarray([2 * group[0], 2 * group[-1] + 1]))
            seq = group if d[0] <= d[1] else group[::-1]
            for s in seq:
                ends += [2 * s, 2 * s + 1] if seq is group else [2 * s + 1, 2 * s]
        arr = np.asarray(ends, dtype=np.int64)
        cost = g.cost_s(arr)
        if cost < best_cost:
            best, best_cost = arr, cost
    assert best is not None
    return best


def _nearest_first(g: SwathGraph, cpu_until: float = math.inf) -> IntArray | None:
    """From the start, fly the swath whose end is nearest, from that end; repeat.

    None once the process's CPU time (``time.process_time()``) is past ``cpu_until`` (the
    joins computed stay in the shared cache for the next graph).
    """
    ends = [g.start_end]
    todo = np.arange(2 * g.n_swaths, dtype=np.int64)
    while todo.size:
        if time.process_time() > cpu_until:
            return None
        d = g.join_s(np.full(todo.size, ends[-1]), todo)
        entry = int(todo[int(np.argmin(d))])
        ends += [entry, entry ^ 1]
        todo = todo[todo // 2 != entry // 2]
    return np.asarray(ends, dtype=np.int64)


def window_qubo(
    g: SwathGraph, items: IntArray, head: int, tail: int, bond: float, until: float = math.inf
) -> tuple[BlockCosts, float]:
    """The permutation QUBO of one window: its coefficients and the bond ``M`` in seconds.

    ``items`` are whole swaths' ends (entry, exit, ...), ``head`` the end flown just before
    and ``tail`` the one flown just after (-1: an open end). For an order that keeps every
    swath whole, the energy plus ``M`` and ``run_s`` per swath is the model time of
    ``head .. tail``. ``M = bond x`` the longest join of the window (head and tail included):
    moving a split swath's end next to its partner changes the energy by at most
    ``2 J - M`` (one join out, one join cut in two, the bond gained), so with ``bond >= 2``
    no order that splits a swath is below the best whole one (joins are non-negative; a
    straight-on join through the start is, whenever the gap is at least ``v^2 / a``).
    ``until``: raises :class:`OutOfTime` past it (see :meth:`SwathGraph.join_s`).
    """
    items = np.asarray(items, dtype=np.int64)
    m = items.size
    # one pass over the pairs: the model's costs, then the bond in place of each swath's run
    mat = g.pair_s(np.repeat(items, m), np.tile(items, m), until).reshape(m, m)
    first = g.pair_s(np.full(m, head), items, until) if head >= 0 else np.zeros(m)
    last = g.pair_s(items, np.full(m, tail), until) if tail >= 0 else np.zeros(m)
    same = items[:, None] // 2 == items[None, :] // 2
    joins = mat[~same]
    longest = max(float(joins.max(initial=0.0)), float(first.max()), float(last.max()))
    bond_s = max(bond * longest, 1.0)
    mat[same] = -bond_s
    np.fill_diagonal(mat, 0.0)
    return BlockCosts(mat, first, last), bond_s


@dataclass
class _Search:
    graph: SwathGraph
    solver: SubSolver
    settings: SwathSettings
    seed: int
    stats: RoundStats
    rounds: int = 0
    improved: int = 0
    gain_s: float = 0.0


def _window_round(run: _Search, ends: IntArray, k: int, shift: int, limit_s: float) -> float:
    """One batched round of windows of ``k`` swaths; returns the gain (model seconds).

    ``limit_s`` bounds the round: building the windows' costs (each a stop-and-turn leg
    between swath ends, up to a tenth of a second a window on a parcel with obstacles) and
    solving them.
    """
    until = time.perf_counter() + limit_s
    g = run.graph
    n_sw = (ends.size - 1) // 2
    if n_sw <= k:
        starts = [0]
        k = n_sw
    else:
        q = shift % (k + 1)
        starts = list(range(q - (k + 1) if q else 0, n_sw, k + 1))
    subs: list[SubPath] = []
    costs: list[BlockCosts] = []
    spans: list[tuple[int, int, int, int, float]] = []
    for a in starts:
        lo, hi = max(a, 0), min(a + k, n_sw)
        if hi - lo < 2:
            continue
        items = ends[1 + 2 * lo : 1 + 2 * hi].copy()
        head = int(ends[2 * lo])
        tail = int(ends[1 + 2 * hi]) if hi < n_sw else -1
        try:
            block, bond_s = window_qubo(g, items, head, tail, run.settings.bond, until)
        except OutOfTime:
            break  # the joins computed so far stay cached for the next round
        subs.append(SubPath(items=items, head=head, tail=tail, current=np.arange(items.size)))
        costs.append(block)
        spans.append((lo, hi, head, tail, bond_s))
    if not subs:
        return 0.0

    block_of = {id(sub): b for b, sub in enumerate(subs)}

    def whole_swaths(sub: SubPath, orders: IntArray) -> FloatArray:
        # energy + the bonds + the runs = model time, for orders that keep every swath whole
        b = block_of[id(sub)]
        c, bond_s = costs[b], spans[b][4]
        runs = float(g.run_s[sub.items[0::2] // 2].sum())
        e = sub.items[orders]
        whole = np.all(e[:, 0::2] // 2 == e[:, 1::2] // 2, axis=1)
        out = order_costs(c, orders) + bond_s * (sub.size // 2) + runs
        out[~whole] = np.inf
        return np.asarray(out, dtype=np.float64)

    call = SolveCall(
        max(until - time.perf_counter(), 1e-3), run.seed + run.rounds, path_cost=whole_swaths
    )
    res = run.solver.solve(subs, costs, call)
    run.stats.add("windows", subs, res)
    run.rounds += 1
    gain = 0.0
    for sub, (lo, hi, head, tail, _), order, value in zip(
        subs, spans, res.orders, res.costs, strict=True
    ):
        if order is None or not math.isfinite(float(value)):
            continue
        old = np.concatenate([[head], sub.items, [tail] if tail >= 0 else []]).astype(np.int64)
        new_items = sub.items[order]
        new = np.concatenate([[head], new_items, [tail] if tail >= 0 else []]).astype(np.int64)
        delta = g.cost_s(old) - g.cost_s(new)
        if delta > 1e-9:
            ends[1 + 2 * lo : 1 + 2 * hi] = new_items
            gain += delta
            run.improved += 1
    run.gain_s += gain
    return gain


def _search(run: _Search, ends: IntArray, deadline: float) -> IntArray:
    s = run.settings
    n_sw = (ends.size - 1) // 2
    if n_sw < 2:
        return ends
    k = min(s.window, n_sw) if n_sw > s.max_window else n_sw
    shift = 0
    idle_shifts = 0
    while True:
        left = deadline - time.perf_counter()
        if left <= 0.02:
            break
        gain = _window_round(run, ends, k, shift, min(s.round_s, left))
        if gain > 1e-9:
            idle_shifts = 0
        else:
            idle_shifts += 1
        shift += k // 3 + 1
        if idle_shifts >= 3 and k < n_sw:
            k = min(k + s.window_step, s.max_window, n_sw)
            idle_shifts = 0
    return ends


def plan_swaths(
    field: Field,
    solver: SubSolver,
    *,
    time_limit_s: float,
    seed: int = 0,
    settings: SwathSettings | None = None,
    mixed: bool = False,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Plan an open tour of ``field`` from its start by swath QUBOs; returns (cells, info).

    ``time_limit_s`` is the wall-clock budget of the whole call. ``mixed``: also the graphs of
    both orientations (:func:`mixed_graphs`): every graph gets an equal share of half the
    budget, then the one of least model time the rest.
    """
    s = settings or SwathSettings()
    t0 = time.perf_counter()
    deadline = t0 + float(time_limit_s)
    legs: dict[tuple[int, int], float] = {}
    graphs = [swath_graph(field, o, legs) for o in ORIENTATIONS]
    built = [_construct(g) for g in graphs]
    skipped = 0
    if mixed:
        allowed = MIXED_BUILD_SHARE * float(time_limit_s)
        # the CPU clock as well, a safety net: with obstacles and stop-and-turn joins a step
        # costs up to ten times the estimate (fr-052: 68 ms a graph), and the budget is the
        # contract; CPU time, so that a busy machine does not change which graphs are built
        cpu_until = time.process_time() + MIXED_CLOCK_SHARE * float(time_limit_s)
        n_mixed = 2 * (field.rows - 1 + field.cols - 1)
        for g in iter_mixed_graphs(field, legs):
            if time.process_time() > cpu_until:
                break
            allowed -= MIXED_STEP_S * g.n_swaths
            if allowed < 0:  # it only shrinks: no later graph fits either, none is built
                break
            ends = _nearest_first(g, cpu_until)
            if ends is not None:
                graphs.append(g)
                built.append(ends)
        skipped = n_mixed - (len(graphs) - len(ORIENTATIONS))
    built_s = [g.cost_s(e) for g, e in zip(graphs, built, strict=True)]
    stats = RoundStats()
    results: list[dict[str, Any]] = []

    def search(idx: int, ends: IntArray, until: float) -> dict[str, Any]:
        g = graphs[idx]
        run = _Search(g, solver, s, int(seed), stats)
        ends = _search(run, ends.copy(), until)
        cells = g.tour(ends)
        return {
            "orientation": g.orientation,
            "swaths": g.n_swaths,
            "construct_cost_s": built_s[idx],
            "final_cost_s": g.cost_s(ends),
            "flight_time_s": tour_time_s(field, cells),
            "rounds": run.rounds,
            "improved": run.improved,
            "gain_s": run.gain_s,
            "cells": cells,
            "ends": ends,
            "graph": idx,
        }

    if mixed:
        first = (deadline - time.perf_counter()) * 0.5 / len(graphs)
        for idx in range(len(graphs)):
            results.append(search(idx, built[idx], time.perf_counter() + first))
        lead = min(results, key=lambda r: r["final_cost_s"])
        more = search(lead["graph"], lead["ends"], deadline)
        more.update(
            rounds=more["rounds"] + lead["rounds"],
            improved=more["improved"] + lead["improved"],
            gain_s=more["gain_s"] + lead["gain_s"],
            construct_cost_s=lead["construct_cost_s"],
        )
        results.append(more)
    else:
        order = np.argsort(built_s, kind="stable").tolist()
        close = built_s[order[1]] <= (1.0 + s.share_within) * built_s[order[0]]
        searched = order if close else order[:1]
        for rank, idx in enumerate(searched):
            left = deadline - time.perf_counter()
            share = left if rank == len(searched) - 1 else left * 0.6
            results.append(search(idx, built[idx], time.perf_counter() + share))
    best = min(results, key=lambda r: r["flight_time_s"])
    wall = time.perf_counter() - t0
    hidden = ("cells", "ends", "graph")
    info: dict[str, Any] = {
        "method": "swaths",
        "solver": solver.name,
        "orientation": best["orientation"],
        "swaths": best["swaths"],
        "construct_cost_s": best["construct_cost_s"],
        "final_cost_s": best["final_cost_s"],
        "window_rounds": best["rounds"],
        "window_improved": best["improved"],
        "window_gain_s": best["gain_s"],
        "orientations": [{k: v for k, v in r.items() if k not in hidden} for r in results],
        "graphs": len(graphs),
        "graphs_skipped": skipped,
        "constructions_s": dict(zip(ORIENTATIONS, built_s[:2], strict=True)),
        "subproblems": stats.as_dict(wall),
        "settings": asdict(s),
    }
    return best["cells"], info
