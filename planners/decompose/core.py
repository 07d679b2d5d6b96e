"""The decomposition: blocks ordered by QUBOs, then windows revised by QUBOs.

Stage 1, blocks (construction). The targets are grouped into square tiles of ``tile`` x
``tile`` cells (at most ``tile ** 2`` targets each), tiles into tiles of tiles, and so on until
one level has at most ``block_size`` groups. The top level is ordered by one open-path QUBO
from the start's group (pair cost: distance between the groups' centroids). Going down, each
ordered group gets an entry (the child nearest the previous group's exit) and an exit (its
child nearest the next group, not its entry), and all groups of a level are solved together in
one batched QUBO, each as an open path from its entry to its exit (the last one open-ended).
At the cell level the pair cost is the exact leg time.

Stage 2, windows (revision). Rounds of three kinds, in the order of ``schedule`` (default
``"r"``, region rounds only); a sub-path's new order is kept only if strictly cheaper, so the
tour never gets worse:

* ``w``, consecutive windows: the tour cut into windows of ``k`` consecutive positions
  separated by one fixed position, so every window has a fixed head and tail that no other
  window moves; all of a round in one batched call. The cut points shift by ``k // 3 + 1``
  every round; after a full cycle of shifts with no improvement ``k`` grows by
  ``window_step`` (up to ``max_window``).
* ``r``, region windows (:mod:`planners.decompose.regions`): the ``region`` cells nearest a
  defect (a leg longer than a unit step), wherever the tour flies them, with the stretches
  between them contracted to their two bonded ends, so that a stretch can be flown reversed:
  2-opt and deeper moves restricted to a region, as one open-path QUBO; on the local engine
  one call per window, batched with ``region_batch``.
* ``p``, two-segment windows (:mod:`planners.decompose.pairs`): two stretches that are
  neighbours in the field but far apart on the tour, the stretch between them contracted into
  one virtual item (flown as it is).

Why this design: every step is a small permutation QUBO of the paper's form (``k ** 2``
variables, at most ``region_items ** 2`` = 1,024 by default, far under Amplify AE's 8,192 free
limit), so the paper's solver does all the optimisation, and many sub-problems share one call
where that loses nothing (the construction's levels, consecutive windows: per-call overhead is
paid once per level or round; region windows are one call each on the local engine, whose
tempering loses improvements of windows batched together, see
:mod:`planners.decompose.regions`). Tiles follow the
grid, so the construction is already close (consecutive cells of a tile are neighbours); what
it loses is at the joins between tiles (parity defects: diagonal steps, jumps around
obstacles). Consecutive windows fix the defects that one stretch of the tour can fix alone;
region windows fix those that need the rows flown before and after, far apart on the tour
(measured numbers in docs/qubo_scale.md). ``polish="2opt"`` (or ``"local-search"``: 2-opt and
or-opt, and for missions the search over sorties of :mod:`planners.sortie_search`) is the
labelled classical variant for comparison.

The path cost is generic: pair costs from :class:`~planners.decompose.subqubo.PathCost` and an
optional ``turn(a, b, c)`` over three consecutive cells; turn terms go to the QUBOs as degree-3
terms (:class:`~planners.decompose.solvers.AmplifySolver`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agri_gym import Field
from planners.decompose.solvers import BatchResult, SubSolver, order_costs
from planners.decompose.subqubo import (
    BlockCosts,
    PathCost,
    SubPath,
    TurnCost,
    block_costs_many,
)

__all__ = ["DecomposeSettings", "decompose", "default_budget_s", "make_settings"]

IntArray = NDArray[np.int64]


#: The accepted ``polish`` values: none, or a labelled classical variant.
POLISHES = (None, "2opt", "local-search")
#: The letters of ``DecomposeSettings.schedule``: the kinds of window rounds.
_ROUND_KINDS = {"w": "windows", "r": "regions", "p": "pairs"}
#: Share of the time left after the construction that ``polish="local-search"`` keeps for itself.
LOCAL_SEARCH_SHARE = 0.15


@dataclass(frozen=True)
class DecomposeSettings:
    """Knobs of the decomposition (see the module docstring).

    Attributes:
        tile: side of a tile in cells (and of a tile of tiles in tiles).
        block_size: most items one construction sub-path may have.
        window: first window length ``k``.
        max_window: longest window.
        window_step: growth of ``k`` after a cycle without improvement.
        construct_share: share of the budget for the construction.
        round_s: longest search of one window round.
        parity: choose tile exits of the chessboard colour a unit-step path needs.
        pair_segment: length of each segment of a two-segment window; see
            :mod:`planners.decompose.pairs`.
        region: cells of a region window (the nearest to a defect, wherever the tour flies
            them); see :mod:`planners.decompose.regions`.
        region_items: most items of a region window's QUBO (its cells and two per contracted
            stretch between them); a region is shrunk until it fits.
        region_batch: solve a round's region windows in one batched call (for a solver whose
            per-call latency dominates, such as Amplify AE in the cloud, or dwave SA) instead
            of one call each, every window built on the tour the last one left. The local
            engine is better one at a time: its parallel tempering exchanges whole states, so
            in a batch of independent windows an improvement found by a hot replica is lost
            (measured on a converged 50x50 tour: 0 of the 14 windows LKH could improve in a
            batch of 111, 14 of 14 one at a time with 0.3 s each).
        region_s: the search time of one region window solved on its own.
        schedule: the kinds of the revision's rounds, in turn: ``w`` consecutive windows,
            ``r`` region windows, ``p`` two-segment windows (``"r"``: region rounds only;
            ``"wp"``: the rounds before region windows). Under turn terms every round is
            consecutive.
        polish: ``None``, ``"2opt"`` or ``"local-search"`` (2-opt and or-opt on candidate
            lists, distance costs only); classical, labelled, off by default.
    """

    tile: int = 5
    block_size: int = 25
    window: int = 10
    max_window: int = 18
    window_step: int = 4
    construct_share: float = 0.3
    round_s: float = 1.0
    pair_segment: int = 5
    region: int = 24
    region_items: int = 32
    region_batch: bool = False
    region_s: float = 0.03
    schedule: str = "r"
    parity: bool = True
    polish: str | None = None

    def __post_init__(self) -> None:
        for name in (
            "tile",
            "block_size",
            "window",
            "max_window",
            "window_step",
            "pair_segment",
            "region",
            "region_items",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int)
                or v < (2 if name != "window_step" else 0)
            ):
                raise ValueError(f"decompose setting {name} must be an integer >= 2, got {v!r}")
        if not 0.0 < float(self.construct_share) < 1.0:
            raise ValueError(f"construct_share must be in (0, 1), got {self.construct_share!r}")
        if not float(self.round_s) > 0.0:
            raise ValueError(f"round_s must be positive, got {self.round_s!r}")
        if not float(self.region_s) > 0.0:
            raise ValueError(f"region_s must be positive, got {self.region_s!r}")
        if self.polish not in POLISHES:
            raise ValueError(f"polish must be one of {POLISHES}, got {self.polish!r}")
        if (
            not isinstance(self.schedule, str)
            or not self.schedule
            or set(self.schedule) - set(_ROUND_KINDS)
        ):
            raise ValueError(
                f"schedule must be a non-empty string of w, r and p, got {self.schedule!r}"
            )

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return dict(self.__dict__)


def default_budget_s(n_targets: int) -> float:
    """Default wall-clock budget for a field: 5 ms a target, within 2 .. 120 s."""
    return float(min(120.0, max(2.0, 0.005 * n_targets)))


def make_settings(params: dict[str, Any], polish: str | None = None) -> DecomposeSettings:
    """:class:`DecomposeSettings` from a planner's dict, unknown keys named in a ValueError."""
    known = set(DecomposeSettings.__dataclass_fields__)
    unknown = sorted(set(params) - known)
    if unknown:
        raise ValueError(f"unknown decompose setting(s) {unknown}; known: {sorted(known)}")
    return DecomposeSettings(**{**params, "polish": polish})


class _Stats:
    """Counts of the sub-problems and of the time they took."""

    def __init__(self) -> None:
        self.calls = 0
        self.subproblems = 0
        self.vars_min = math.inf
        self.vars_max = 0
        self.vars_sum = 0
        self.call_vars_max = 0
        self.solver_s = 0.0
        self.call_s = 0.0
        self.per_stage: dict[str, dict[str, float]] = {}

    def add(self, stage: str, subs: Sequence[SubPath], res: BatchResult) -> None:
        sizes = [s.size**2 for s in subs]
        self.calls += 1
        self.subproblems += len(sizes)
        self.vars_min = min(self.vars_min, *sizes)
        self.vars_max = max(self.vars_max, *sizes)
        self.vars_sum += sum(sizes)
        self.call_vars_max = max(self.call_vars_max, res.num_variables)
        self.solver_s += res.solver_s
        self.call_s += res.call_s
        st = self.per_stage.setdefault(stage, {"calls": 0, "subproblems": 0, "solver_s": 0.0})
        st["calls"] += 1
        st["subproblems"] += len(sizes)
        st["solver_s"] += res.solver_s

    def as_dict(self, wall_s: float) -> dict[str, Any]:
        return {
            "calls": self.calls,
            "subproblems": self.subproblems,
            "vars_per_qubo_min": 0 if self.calls == 0 else int(self.vars_min),
            "vars_per_qubo_mean": self.vars_sum / max(self.subproblems, 1),
            "vars_per_qubo_max": self.vars_max,
            "vars_per_call_max": self.call_vars_max,
            "solver_s": self.solver_s,
            "subqubo_call_s": self.call_s,
            "rest_s": wall_s - self.solver_s,
            "stages": self.per_stage,
        }


def _levels(field: Field, tile: int, block_size: int) -> list[IntArray]:
    """``parents[j][i]``: the level-(j+1) group of level-j item ``i`` (level 0 = targets)."""
    cells = np.asarray(field.targets, dtype=np.int64)
    coords = np.stack([cells // field.cols, cells % field.cols], axis=1)
    parents: list[IntArray] = []
    while coords.shape[0] > block_size:
        key = (coords[:, 0] // tile) * (10**6) + coords[:, 1] // tile
        uniq, parent = np.unique(key, return_inverse=True)
        parents.append(parent.astype(np.int64))
        coords = np.stack([uniq // 10**6, uniq % 10**6], axis=1)
        if uniq.size == parent.size:  # pragma: no cover - tile >= 2 always merges
            break
    return parents


def _isolate(field: Field, parents: list[IntArray], item: int) -> list[IntArray]:
    """The levels for a loop: the start alone at every level, its group-mates in two halves.

    A loop leaves the start and must end next to it, so the start's group cannot be flown
    first and whole (the loop would end a tile away: 5 s on a 10x10 field). At every level
    the start becomes a group of its own, and the rest of its group is cut in two halves
    around it (by bearing from the start, cut where the bearings leave their widest gap, the
    side with nothing), so that the loop can leave through one half and come home through the
    other.
    """
    cells = np.asarray(field.targets, dtype=np.int64)
    cent = np.stack([cells % field.cols, cells // field.cols], axis=1).astype(np.float64)
    weight = np.ones(cells.size)
    out: list[IntArray] = []
    # the original id of every item of this level (the split adds items the next level's
    # parents do not know; they belong where the group they came from did)
    original: IntArray | None = None
    for parent0 in parents:
        parent = (parent0 if original is None else parent0[original]).copy()
        group = int(parent[item])
        mates = np.flatnonzero(parent == group)
        mates = mates[mates != item]
        top = int(parent.max())
        parent[item] = top + 1
        if mates.size >= 2:
            d = cent[mates] - cent[item]
            bearing = np.arctan2(d[:, 1], d[:, 0])
            order = np.argsort(bearing)
            gaps = np.diff(np.concatenate([bearing[order], bearing[order[:1]] + 2 * np.pi]))
            first = (int(np.argmax(gaps)) + 1) % order.size
            around = np.roll(order, -first)
            parent[mates[around[around.size // 2 :]]] = top + 2
        uniq, parent = np.unique(parent, return_inverse=True)
        parent = parent.astype(np.int64)
        original = np.where(uniq > top, group, uniq).astype(np.int64)
        out.append(parent)
        g = int(parent.max()) + 1
        sums = np.zeros((g, 2))
        np.add.at(sums, parent, cent * weight[:, None])
        wsum = np.bincount(parent, weights=weight, minlength=g).astype(np.float64)
        cent, weight = sums / wsum[:, None], wsum
        item = int(parent[item])
    return out


def _centroids(field: Field, parents: list[IntArray]) -> list[NDArray[np.float64]]:
    """Centre (metres) of every item at every level (level 0: the cell centres)."""
    cells = np.asarray(field.targets, dtype=np.int64)
    w = field.cell_width_m
    cent = np.stack([(cells % field.cols + 0.5) * w, (cells // field.cols + 0.5) * w], axis=1)
    out = [cent]
    weight: NDArray[np.float64] = np.ones(cells.size)
    for parent in parents:
        g = int(parent.max()) + 1
        sums = np.zeros((g, 2))
        np.add.at(sums, parent, cent * weight[:, None])
        wsum = np.asarray(np.bincount(parent, weights=weight, minlength=g), dtype=np.float64)
        cent = sums / wsum[:, None]
        weight = wsum
        out.append(cent)
    return out


class _Run:
    """One ``decompose`` call: the budget, the solver, the stats."""

    def __init__(
        self,
        field: Field,
        solver: SubSolver,
        budget_s: float,
        seed: int,
        turn: TurnCost | None,
        settings: DecomposeSettings,
    ) -> None:
        self.t0 = time.perf_counter()
        self.field = field
        self.solver = solver
        self.deadline = self.t0 + budget_s
        self.budget_s = budget_s
        self.rng = np.random.default_rng(seed)
        self.turn = turn
        self.settings = settings
        self.stats = _Stats()
        self.cost = PathCost(field, turn)
        self.overhead_s = 0.0  # the last call's time outside the search
        # region windows' failures per target (planners.decompose.regions picks centres by it)
        self.region_fails = np.zeros(int(field.n_targets), dtype=np.int64)

    def remaining(self) -> float:
        return self.deadline - time.perf_counter()

    def seed(self) -> int:
        return int(self.rng.integers(0, 2**31 - 1))

    def call(
        self,
        stage: str,
        subs: list[SubPath],
        pair: Any,
        limit_s: float,
        costs: list[BlockCosts] | None = None,
    ) -> BatchResult:
        t_call = time.perf_counter()
        if costs is None:
            costs = block_costs_many(subs, pair)
        path_cost = self._path_cost if (self.turn is not None and pair is self.cost.pairs) else None
        limit = max(1e-3, min(limit_s, self.remaining() - 1.5 * self.overhead_s))
        res = self.solver.solve(
            subs, costs, time_limit_s=limit, seed=self.seed(), turn=self.turn, path_cost=path_cost
        )
        self.overhead_s = max(0.0, time.perf_counter() - t_call - res.solver_s)
        self.stats.add(stage, subs, res)
        res.extra["costs"] = costs
        return res

    def _path_cost(self, sub: SubPath, orders: IntArray) -> NDArray[np.float64]:
        out = np.empty(orders.shape[0])
        for r, o in enumerate(orders):
            seq = [v for v in (sub.before, sub.head) if v >= 0]
            seq += sub.items[o].tolist() + [v for v in (sub.tail, sub.after) if v >= 0]
            out[r] = self.cost.path(seq)
        return out


def _euclid_pair(cent: NDArray[np.float64], speed: float) -> Any:
    def pair(a: IntArray, b: IntArray) -> NDArray[np.float64]:
        a, b = np.broadcast_arrays(np.asarray(a), np.asarray(b))
        d = np.hypot(*(cent[a] - cent[b]).transpose(a.ndim, *range(a.ndim)))
        return np.asarray(d / speed, dtype=np.float64)

    return pair


def _construct(run: _Run, closed: bool = False) -> IntArray:
    """Stage 1: the tour (target positions) from the block QUBOs.

    ``closed``: the tour is a loop back to the start (a sortie): the top-level path ends next
    to the start's group, and every level's last group leaves by its child nearest the start's.
    """
    field = run.field
    s = run.settings
    start = int(field.target_position[field.start])
    parents = _levels(field, s.tile, s.block_size)
    if closed:
        parents = _isolate(field, parents, start)
    cents = _centroids(field, parents)
    speed = float(field.drone.speed_mps)
    n_levels = len(parents)
    # The start's item at every level.
    start_at = [start]
    for parent in parents:
        start_at.append(int(parent[start_at[-1]]))
    share = s.construct_share * run.remaining()
    weights = [max(1, int(cents[j].shape[0])) for j in range(n_levels + 1)]
    top = n_levels
    pair_of = [
        run.cost.pairs if j == 0 else _euclid_pair(cents[j], speed) for j in range(n_levels + 1)
    ]

    # Top level: one open path from the start's group.
    n_top = cents[top].shape[0]
    others = np.asarray([g for g in range(n_top) if g != start_at[top]], dtype=np.int64)
    seq = np.asarray([start_at[top]], dtype=np.int64)
    if others.size:
        tail = start_at[top] if closed else -1
        subs = [
            SubPath(others, head=start_at[top], tail=tail, current=_sweep_order(cents[top][others]))
        ]
        res = run.call(f"blocks-L{top}", subs, pair_of[top], share * weights[top] / sum(weights))
        order = res.orders[0]
        if order is None:
            order = np.arange(others.size)
        seq = np.concatenate([seq, others[order]])

    for j in range(top - 1, -1, -1):
        parent = parents[j]
        cent = cents[j]
        members = [np.flatnonzero(parent == g) for g in range(int(parent.max()) + 1)]
        colour = None
        if j == 0 and s.parity:
            cells = np.asarray(field.targets, dtype=np.int64)
            colour = (cells // field.cols + cells % field.cols) % 2
        entries, exits = _entries_exits(
            seq, members, cent, start_at[j], colour, home=start_at[j] if closed else -1
        )
        subs = []
        for i, g in enumerate(seq.tolist()):
            inner = np.asarray(
                [v for v in members[g].tolist() if v != entries[i] and v != exits[i]],
                dtype=np.int64,
            )
            subs.append(
                SubPath(inner, head=entries[i], tail=exits[i], current=_sweep_order(cent[inner]))
            )
        live = [k for k, sp in enumerate(subs) if sp.size >= 2]
        orders: dict[int, IntArray] = {}
        if live:
            limit = share * weights[j] / sum(weights)
            res = run.call(f"blocks-L{j}", [subs[k] for k in live], pair_of[j], limit)
            for k, o in zip(live, res.orders, strict=True):
                orders[k] = np.arange(subs[k].size) if o is None else o
        parts: list[int] = []
        for k, sp in enumerate(subs):
            parts.append(sp.head)
            o = orders.get(k, np.arange(sp.size))
            parts.extend(sp.items[o].tolist())
            if sp.tail >= 0:
                parts.append(sp.tail)
        seq = np.asarray(parts, dtype=np.int64)
    return seq


def _sweep_order(cent: NDArray[np.float64]) -> IntArray:
    """A boustrophedon order of points (rows by y, alternate rows reversed): a start state."""
    if cent.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    y = np.round(cent[:, 1], 6)
    band = np.searchsorted(np.unique(y), y)
    x = np.where(band % 2 == 0, cent[:, 0], -cent[:, 0])
    return np.lexsort((x, band)).astype(np.int64)


def _entries_exits(
    seq: IntArray,
    members: list[IntArray],
    cent: NDArray[np.float64],
    first_entry: int,
    colour: IntArray | None = None,
    home: int = -1,
) -> tuple[list[int], list[int]]:
    """Entry and exit child of every group in ``seq`` (exit -1 for the last group).

    With ``home`` (a closed tour) the last group leaves by its child nearest ``home``.

    With ``colour`` (the chessboard colour of each cell, at the cell level) an exit of the
    wrong parity costs one extra cell width: on a grid a path through every cell of a tile
    with unit steps only exists if an even tile is left on the other colour than it was
    entered on, and an odd one on the majority colour (entered on it too), so the
    parity-blind nearest pair costs a diagonal step (0.41 of a cell) in most tiles.
    """
    entries = [first_entry]
    exits: list[int] = []
    for i in range(len(seq)):
        here = members[int(seq[i])]
        if i == len(seq) - 1:
            if home >= 0 and here.size > 1:
                cand = here[here != entries[i]]
                d_home = np.hypot(*(cent[cand] - cent[home]).T)
                exits.append(int(cand[int(np.argmin(d_home))]))
            else:
                exits.append(-1)
            break
        nxt = members[int(seq[i + 1])]
        cand = here[here != entries[i]] if here.size > 1 else here
        d = np.hypot(*(cent[cand][:, None, :] - cent[nxt][None, :, :]).transpose(2, 0, 1))
        if colour is not None and here.size > 1:
            n_white = int(colour[here].sum())
            if here.size % 2 == 0:
                want = 1 - colour[entries[i]]
            else:
                want = 1 if 2 * n_white > here.size else 0
            wrong = colour[cand] != want
            d = d + wrong[:, None] * _cell_width(cent)
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        exit_ = int(cand[a]) if here.size > 1 else -1
        exits.append(exit_)
        entries.append(int(nxt[b]))
    # A one-child group has no exit of its own: its entry is also where it is left.
    return entries, exits


def _cell_width(cent: NDArray[np.float64]) -> float:
    """Cell width from the cell centres (the smallest positive coordinate difference)."""
    diffs = np.diff(np.unique(cent[:, 0]))
    return float(diffs.min()) if diffs.size else 1.0


def _round_kind(s: DecomposeSettings, index: int, symmetric: bool) -> str:
    """What round ``index`` of the revision is: letter ``index`` of ``s.schedule``, cyclically.

    Region and two-segment windows fly a contracted stretch reversed or as it is, so they
    need a symmetric pair cost and no turn terms: without those every round is consecutive.
    """
    kind = _ROUND_KINDS[s.schedule[index % len(s.schedule)]]
    return kind if symmetric or kind == "windows" else "windows"


def _windows(
    run: _Run, tour: IntArray, closed: bool = False
) -> tuple[IntArray, list[dict[str, Any]]]:
    """Stage 2: window rounds until the budget is spent; only improvements are kept.

    ``closed``: the tour's last position is its return to the start, which no window moves
    (it stays the tail of the window before it).
    """
    s = run.settings
    n = tour.size
    tour = tour.copy()
    rounds: list[dict[str, Any]] = []
    k = min(s.window, max(n - 1, 1))
    shift = 0
    idle = 0  # rounds in a row without an improvement
    while n >= 4:
        left = run.remaining()
        # A round's search adapts to what is left; its set-up and decoding do not, so stop
        # when they (as the last round measured them) would not fit with a minimal search.
        if left < 0.03 + 1.3 * run.overhead_s:
            break
        r0 = time.perf_counter()
        limit = min(s.round_s, max(0.03, left / 12))
        kind = _round_kind(s, len(rounds), run.turn is None)
        if kind == "regions":
            from planners.decompose.regions import region_round

            tour, record = region_round(
                run,
                tour,
                s.region,
                s.region_items,
                limit,
                closed,
                batched=s.region_batch,
                window_s=s.region_s,
            )
            rounds.append({**record, "round_s": time.perf_counter() - r0})
            continue
        if kind == "pairs":
            from planners.decompose.pairs import pair_round

            if closed:
                # the pair round works on the open part, which holds every target once
                head, record = pair_round(run, tour[:-1], s.pair_segment, limit, fixed_end=True)
                tour = np.append(head, tour[-1])
            else:
                tour, record = pair_round(run, tour, s.pair_segment, limit)
            last_round_s = time.perf_counter() - r0
            rounds.append({**record, "round_s": last_round_s})
            continue
        # consecutive windows: built only for their own rounds
        stride = k + 1
        subs = []
        starts = []
        for p in range(1 + shift % stride, n, stride):
            items = tour[p : p + k]
            if items.size < 2 or (closed and p + k >= n):
                continue
            starts.append(p)
            subs.append(
                SubPath(
                    items.copy(),
                    head=int(tour[p - 1]),
                    tail=int(tour[p + k]) if p + k < n else -1,
                    before=int(tour[p - 2]) if p >= 2 else -1,
                    after=int(tour[p + k + 1]) if p + k + 1 < n else -1,
                    current=np.arange(items.size),
                )
            )
        if not subs:
            shift += k // 3 + 1
            idle += 1
            if idle > 3 * stride:
                break
            continue
        res = run.call(f"windows-k{k}", subs, run.cost.pairs, limit)
        gained = 0.0
        improved = 0
        for p, sp, o, c_new, bc in zip(
            starts, subs, res.orders, res.costs, res.extra["costs"], strict=True
        ):
            if o is None:
                continue
            if run.turn is None:
                c_old = float(order_costs(bc, np.arange(sp.size)[None, :])[0])
            else:
                c_old = float(run._path_cost(sp, np.arange(sp.size)[None, :])[0])
            if c_new < c_old - 1e-9:
                tour[p : p + sp.size] = sp.items[o]
                gained += c_old - c_new
                improved += 1
        last_round_s = time.perf_counter() - r0
        rounds.append(
            {
                "k": k,
                "windows": len(subs),
                "improved": improved,
                "gain_s": gained,
                "round_s": last_round_s,
            }
        )
        idle = 0 if improved else idle + 1
        shift += k // 3 + 1
        if idle >= 3 and k < min(s.max_window, n - 1):
            k = min(k + s.window_step, s.max_window, n - 1)
            idle = 0
    return tour, rounds


def decompose(
    field: Field,
    solver: SubSolver,
    *,
    time_limit_s: float,
    seed: int = 0,
    turn: TurnCost | None = None,
    settings: DecomposeSettings | None = None,
    closed: bool = False,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Plan a tour of ``field`` by the decomposition; returns (tour of cells, info).

    ``time_limit_s`` is the wall-clock budget of the whole call. ``closed``: plan a loop that
    flies back to the start (a sortie); the tour returned leaves the return out, and its costs
    in ``info`` include it.
    """
    s = settings or DecomposeSettings()
    if s.polish not in POLISHES:
        raise ValueError(f"polish must be one of {POLISHES}, got {s.polish!r}")
    run = _Run(field, solver, float(time_limit_s), int(seed), turn, s)
    t_c = time.perf_counter()
    tour = _construct(run, closed)
    returns = closed and tour.size > 1
    if returns:
        # the return is the tour's last position, never moved: the windows next to it
        # optimise the leg home as a tail
        tour = np.append(tour, tour[0])
    construct_s = time.perf_counter() - t_c
    built = run.cost.path(tour)
    searches = s.polish == "local-search" and not closed and turn is None
    if searches:
        # the windows stop early so that the search has its share inside the budget
        end = run.deadline
        run.deadline = time.perf_counter() + (1.0 - LOCAL_SEARCH_SHARE) * run.remaining()
    tour, rounds = _windows(run, tour, returns)
    if searches:
        run.deadline = end
    polish_gain = 0.0
    if (s.polish == "2opt" and not closed) or searches:
        from planners.decompose.polish import local_search, two_opt

        before = run.cost.path(tour)
        if searches:
            tour = local_search(run.cost, tour, run.deadline, seed=run.seed())
        else:
            tour = two_opt(run.cost, tour, run.deadline)
        polish_gain = before - run.cost.path(tour)
    wall = time.perf_counter() - run.t0
    final_cost = run.cost.path(tour)
    if returns:
        tour = tour[:-1]
    cells = tuple(int(c) for c in np.asarray(field.targets)[tour])
    info = {
        "solver": solver.name,
        "subproblems": run.stats.as_dict(wall),
        "construct_s": construct_s,
        "construct_cost_s": built,
        "final_cost_s": final_cost,
        "closed": closed,
        "window_rounds": len(rounds),
        "window_improved": int(sum(r["improved"] for r in rounds)),
        "window_gain_s": float(sum(r["gain_s"] for r in rounds)),
        "rounds": rounds[-20:],
        "exact_legs": run.cost.exact_legs,
        "settings": s.as_dict(),
    }
    if s.polish:
        info["polish_gain_s"] = polish_gain
    return cells, info
