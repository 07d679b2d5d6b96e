"""Stage 1 of the decomposition: tiles of tiles, and the tour built from their block QUBOs.

Targets are grouped into square tiles of ``tile`` cells a side (a tile's parts that no unit
step joins apart, :func:`tile_parts`), tiles into tiles of tiles, up to one group. Going down
from the top, each level's groups are ordered by one open-path QUBO (pair cost: distance
between the groups' centroids plus :class:`GapPenalty`, what joining them costs beyond a unit
step); each group's children are then ordered
between an entry and an exit child chosen next to the neighbouring groups (of the chessboard
parity a unit-step path needs, at the cell level).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from agri_gym.field import Field
from planners.decompose.run import DecompositionRun
from planners.decompose.subqubo import SubPath

__all__ = [
    "GapPenalty",
    "centroids",
    "construct",
    "entries_exits",
    "gap_penalties",
    "isolate",
    "levels",
    "sweep_order",
    "tile_parts",
]

IntArray = NDArray[np.int64]

#: Weight of a group pair's :class:`GapPenalty` against its centroid distance. Measured on ten
#: fresh realistic 20x20 fields at 2 s (seeds from ``default_rng(2024)``, not those of any
#: benchmark): 1, 2, 3, 5 and 6 all cut the track crossings; 3 was best by a little.
GAP_WEIGHT = 3.0
#: The top level's share of the construction time per item, against one per item below: one
#: QUBO of at most ``block_size`` groups whose order every level below inherits (measured: 1 ->
#: mean gap +0.62%, 10 -> +0.51%, 30 -> +0.44% on the same ten fields).
TOP_WEIGHT = 30
#: Parts of a tile this small join a neighbouring tile's part (:func:`tile_parts`). 1 removed
#: an 11 s jump out of a one-cell pocket on a field of the fresh-field benchmark and left the
#: mean of ten more fresh 20x20 fields (``default_rng(2026)``) as it was (+0.55%); 2 and 5
#: (strips along a track joined too) were no better (2: +0.64% on the first ten; 5 with the
#: tile grid shifted to cut the fewest steps: +0.55% / +0.63% over 20 fields x 2 seeds).
SMALL_PART = 1


def levels(field: Field, tile: int, block_size: int) -> list[IntArray]:
    """``parents[j][i]``: the level-(j+1) group of level-j item ``i`` (level 0 = targets).

    A tile's targets that no unit step joins (a free track, a no-fly clump or the outline
    between them) are separate groups: flown as one, their tile's path would cross the gap
    inside, wherever the order above arrives, and a track crossed on every row of tiles costs
    a cell's time each (measured on fresh realistic 20x20 fields: three crossings where the
    best tour has one). A part of at most :data:`SMALL_PART` targets joins the part of a
    neighbouring tile it shares the most unit steps with (see :func:`tile_parts`).
    """
    cells = np.asarray(field.targets, dtype=np.int64)
    coords = np.stack([cells // field.cols, cells % field.cols], axis=1)
    parents: list[IntArray] = []
    while coords.shape[0] > block_size:
        key = (coords[:, 0] // tile) * (10**6) + coords[:, 1] // tile
        if not parents:
            part, key = tile_parts(field, cells, key, SMALL_PART)
            key = key * cells.size + part
        uniq, parent = np.unique(key, return_inverse=True)
        parents.append(parent.astype(np.int64))
        if not parents[1:]:
            uniq = uniq // cells.size  # the next level groups the parts by their tile
        coords = np.stack([uniq // 10**6, uniq % 10**6], axis=1)
        if uniq.size == parent.size:  # pragma: no cover - tile >= 2 always merges
            break
    return parents


def tile_parts(
    field: Field, cells: IntArray, key: IntArray, small: int
) -> tuple[IntArray, IntArray]:
    """The part each target is in and that part's tile key.

    A part is the targets of one tile joined by unit steps inside it. A part of at most
    ``small`` targets with a unit step into another tile's part joins the one it shares the
    most steps with: alone it is a group the order above can only enter and leave through
    that neighbour, which a path over groups cannot do (a one-cell pocket of a no-fly clump
    was left by an 11 s jump on a fresh 20x20 field); inside the neighbour's block the QUBO
    flies it as a dead end.
    """
    n = cells.size
    where = np.full(field.n_cells, -1, dtype=np.int64)
    where[cells] = np.arange(n)
    col = cells % field.cols
    right = np.where(col + 1 < field.cols, where[np.minimum(cells + 1, field.n_cells - 1)], -1)
    down = np.full(n, -1, dtype=np.int64)
    below = cells + field.cols
    inside = below < field.n_cells
    down[inside] = where[below[inside]]
    a = np.concatenate([np.arange(n)[right >= 0], np.arange(n)[down >= 0]])
    b = np.concatenate([right[right >= 0], down[down >= 0]])
    same = key[a] == key[b]
    graph = coo_matrix((np.ones(int(same.sum())), (a[same], b[same])), shape=(n, n))
    _, found = connected_components(graph, directed=False)
    part = np.asarray(found, dtype=np.int64)
    size = np.bincount(part)
    # the steps between parts, both ways round, counted per (small part, neighbour) pair
    pa, pb = part[a[~same]], part[b[~same]]
    src, dst = np.concatenate([pa, pb]), np.concatenate([pb, pa])
    keep = size[src] <= small
    src, dst = src[keep], dst[keep]
    joined = part.copy()
    part_key = np.zeros(size.size, dtype=np.int64)
    part_key[part] = key
    if src.size:
        pairs, count = np.unique(src * size.size + dst, return_counts=True)
        # per small part the neighbour of most steps (ties: the lower id, as np.unique sorts)
        order = np.lexsort((-count, pairs // size.size))
        first = np.unique((pairs // size.size)[order], return_index=True)[1]
        best = pairs[order][first]
        into = np.arange(size.size)
        into[best // size.size] = best % size.size
        # one hop: a small part joins its neighbour as it was, never a chain of small parts
        joined = into[part]
    return joined, part_key[joined]


def isolate(field: Field, parents: list[IntArray], item: int) -> list[IntArray]:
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


def centroids(field: Field, parents: list[IntArray]) -> list[NDArray[np.float64]]:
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


class GapPenalty:
    """Extra time of the cheapest leg between two groups over a unit step, by group pair.

    Centroid distances cannot see what joining two groups costs: across a free track the
    best leg is two cells long, around a no-fly clump longer. Pairs with no cached leg
    between them (groups apart by more than the candidate lists reach) get the largest.
    """

    def __init__(self, keys: IntArray, extra: NDArray[np.float64], n: int, far: float) -> None:
        self.keys = keys
        self.extra = extra
        self.n = n
        self.far = far

    def __call__(self, a: IntArray, b: IntArray) -> NDArray[np.float64]:
        """The penalty of each ``a[k] -> b[k]`` (0 where they are the same group)."""
        key = (np.asarray(a, dtype=np.int64) * self.n + np.asarray(b, dtype=np.int64)).ravel()
        out = np.full(key.size, self.far)
        if self.keys.size:
            at = np.minimum(np.searchsorted(self.keys, key), self.keys.size - 1)
            hit = self.keys[at] == key
            out[hit] = self.extra[at[hit]]
        out[np.asarray(a).ravel() == np.asarray(b).ravel()] = 0.0
        return out.reshape(np.broadcast_shapes(np.shape(a), np.shape(b)))


def gap_penalties(run: DecompositionRun, parents: list[IntArray]) -> list[GapPenalty]:
    """:class:`GapPenalty` of every level above the cells (``out[j]``: level ``j + 1``)."""
    a, b, legs = run.cost.candidate_legs()
    positive = legs[legs > 0]
    unit = float(positive.min()) if positive.size else 0.0
    far = float(positive.max()) - unit if positive.size else 0.0
    out = []
    for parent in parents:
        a, b = parent[a], parent[b]
        between = a != b
        a, b, legs = a[between], b[between], legs[between]
        n = int(parent.max()) + 1
        keys = a * n + b
        order = np.lexsort((legs, keys))
        keys, first = np.unique(keys[order], return_index=True)
        cheapest = legs[order][first]
        out.append(GapPenalty(keys, np.maximum(cheapest - unit, 0.0), n, far))
    return out


def euclid_pair(cent: NDArray[np.float64], speed: float, gap: GapPenalty | None = None) -> Any:
    def pair(a: IntArray, b: IntArray) -> NDArray[np.float64]:
        a, b = np.broadcast_arrays(np.asarray(a), np.asarray(b))
        d = np.hypot(*(cent[a] - cent[b]).transpose(a.ndim, *range(a.ndim)))
        cost = np.asarray(d / speed, dtype=np.float64)
        return cost if gap is None else cost + GAP_WEIGHT * gap(a, b)

    return pair


def construct(run: DecompositionRun, closed: bool = False) -> IntArray:
    """Stage 1: the tour (target positions) from the block QUBOs.

    ``closed``: the tour is a loop back to the start (a sortie): the top-level path ends next
    to the start's group, and every level's last group leaves by its child nearest the start's.
    """
    field = run.field
    s = run.settings
    start = int(field.target_position[field.start])
    parents = levels(field, s.tile, s.block_size)
    if closed:
        parents = isolate(field, parents, start)
    cents = centroids(field, parents)
    speed = float(field.drone.speed_mps)
    n_levels = len(parents)
    # The start's item at every level.
    start_at = [start]
    for parent in parents:
        start_at.append(int(parent[start_at[-1]]))
    share = s.construct_share * run.remaining()
    weights = [max(1, int(cents[j].shape[0])) for j in range(n_levels + 1)]
    weights[n_levels] *= TOP_WEIGHT
    top = n_levels
    gaps = gap_penalties(run, parents)
    pair_of = [
        run.cost.pairs if j == 0 else euclid_pair(cents[j], speed, gaps[j - 1])
        for j in range(n_levels + 1)
    ]

    # Top level: one open path from the start's group.
    n_top = cents[top].shape[0]
    others = np.asarray([g for g in range(n_top) if g != start_at[top]], dtype=np.int64)
    seq = np.asarray([start_at[top]], dtype=np.int64)
    if others.size:
        tail = start_at[top] if closed else -1
        subs = [
            SubPath(others, head=start_at[top], tail=tail, current=sweep_order(cents[top][others]))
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
        entries, exits = entries_exits(
            seq, members, cent, start_at[j], colour, home=start_at[j] if closed else -1
        )
        subs = []
        for i, g in enumerate(seq.tolist()):
            inner = np.asarray(
                [v for v in members[g].tolist() if v != entries[i] and v != exits[i]],
                dtype=np.int64,
            )
            subs.append(
                SubPath(inner, head=entries[i], tail=exits[i], current=sweep_order(cent[inner]))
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


def sweep_order(cent: NDArray[np.float64]) -> IntArray:
    """A boustrophedon order of points (rows by y, alternate rows reversed): a start state."""
    if cent.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    y = np.round(cent[:, 1], 6)
    band = np.searchsorted(np.unique(y), y)
    x = np.where(band % 2 == 0, cent[:, 0], -cent[:, 0])
    return np.lexsort((x, band)).astype(np.int64)


def entries_exits(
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
            d = d + wrong[:, None] * cell_width(cent)
        a, b = np.unravel_index(int(np.argmin(d)), d.shape)
        exit_ = int(cand[a]) if here.size > 1 else -1
        exits.append(exit_)
        entries.append(int(nxt[b]))
    # A one-child group has no exit of its own: its entry is also where it is left.
    return entries, exits


def cell_width(cent: NDArray[np.float64]) -> float:
    """Cell width from the cell centres (the smallest positive coordinate difference)."""
    diffs = np.diff(np.unique(cent[:, 0]))
    return float(diffs.min()) if diffs.size else 1.0
