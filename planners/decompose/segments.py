"""Segment rounds: QUBOs that reorder and reverse whole stretches of the tour.

The position windows of :mod:`planners.decompose.core` move cells between nearby positions;
they cannot reverse a long stretch (a 2-opt move) or move one far along the tour (or-opt). A
segment round cuts the tour into stretches of ``length`` consecutive positions and, in windows
of ``k`` consecutive stretches with a fixed head and tail, asks a QUBO for the best order *and
direction* of the stretches, each kept whole. The model is the swath QUBO's
(:mod:`planners.decompose.swaths`): items are the ``2 k`` stretch ends, the pair cost of two
ends of different stretches is the leg between them, and the two ends of one stretch are held
together by a bond ``-M`` (``M`` = twice the window's longest join, which keeps the window's
optimum whole). Because the legs are symmetric under the paper's motion model, a stretch costs
the same flown either way, so the energy plus the bonds plus the stretches' own costs is the
window's path cost exactly. One window of ``k`` stretches of ``length`` positions spans
``k x length`` positions: a reversal of any run of its stretches is a 2-opt move that long.

Only for symmetric costs (motion ``"paper"``, no turn terms); the cut points move every round.
"""

from __future__ import annotations

import itertools
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from planners.decompose.solvers import order_costs
from planners.decompose.subqubo import BlockCosts, SubPath

if TYPE_CHECKING:
    from planners.decompose.core import _Run

__all__ = ["segment_round"]

IntArray = NDArray[np.int64]


def _window(
    run: _Run, segs: list[IntArray], head: int, tail: int, bond: float
) -> tuple[BlockCosts, IntArray, float]:
    """The QUBO of one window of stretches; returns it, the ends' positions and ``M``."""
    ends = np.asarray([p for s in segs for p in (s[0], s[-1])], dtype=np.int64)
    m = ends.size
    a, b = np.repeat(ends, m), np.tile(ends, m)
    mat = np.asarray(run.cost.pairs(a, b), dtype=np.float64).reshape(m, m)
    first = (
        np.asarray(run.cost.pairs(np.full(m, head), ends), dtype=np.float64)
        if head >= 0
        else np.zeros(m)
    )
    last = (
        np.asarray(run.cost.pairs(ends, np.full(m, tail)), dtype=np.float64)
        if tail >= 0
        else np.zeros(m)
    )
    bond_s = max(bond * float(max(mat.max(), first.max(), last.max())), 1e-3)
    idx = np.arange(0, m, 2)
    mat[idx, idx + 1] = mat[idx + 1, idx] = -bond_s
    np.fill_diagonal(mat, 0.0)
    return BlockCosts(mat, first, last), ends, bond_s


def segment_round(
    run: _Run,
    tour: IntArray,
    closed: bool,
    *,
    length: int,
    k: int,
    offset: int,
    limit_s: float,
    bond: float = 2.0,
) -> tuple[IntArray, dict[str, Any]]:
    """One batched round of stretch windows over ``tour`` (positions, the start first).

    ``closed``: the tour's last entry is the return to the start, which stays in place.
    ``offset`` shifts the cut points. Returns the new tour (never costlier) and a record.
    """
    n = tour.size
    body_end = n - 1 if closed else n
    body = tour[1:body_end]
    record: dict[str, Any] = {"kind": "segments", "length": length, "k": k, "improved": 0}
    if body.size < 2 * length + 1:
        record.update(windows=0, gain_s=0.0)
        return tour, record
    first_len = offset % length or length
    cuts = [0, *range(first_len, body.size, length), body.size]
    segs = [body[a:b] for a, b in itertools.pairwise(cuts)]
    subs: list[SubPath] = []
    costs: list[BlockCosts] = []
    spans: list[tuple[int, int, IntArray, float]] = []
    # windows of k stretches, one fixed stretch between neighbouring windows
    for w0 in range(0, len(segs), k + 1):
        w1 = min(w0 + k, len(segs))
        if w1 - w0 < 2:
            continue
        head = int(segs[w0 - 1][-1]) if w0 > 0 else int(tour[0])
        end_tail = int(tour[-1]) if closed else -1
        tail = int(segs[w1][0]) if w1 < len(segs) else end_tail
        block, ends, bond_s = _window(run, segs[w0:w1], head, tail, bond)
        subs.append(SubPath(ends, head=head, tail=tail, current=np.arange(ends.size)))
        costs.append(block)
        spans.append((w0, w1, ends, bond_s))
    if not subs:
        record.update(windows=0, gain_s=0.0)
        return tour, record

    block_of = {id(sub): b for b, sub in enumerate(subs)}

    def whole(sub: SubPath, orders: IntArray) -> NDArray[np.float64]:
        # only orders that keep every stretch whole count; their energies compare directly
        b = block_of[id(sub)]
        ok = np.all(orders[:, 0::2] // 2 == orders[:, 1::2] // 2, axis=1)
        out = order_costs(costs[b], orders)
        out[~ok] = np.inf
        return np.asarray(out, dtype=np.float64)

    limit = max(1e-3, min(limit_s, run.remaining() - 1.5 * run.overhead_s))
    t_call = time.perf_counter()
    res = run.solver.solve(subs, costs, time_limit_s=limit, seed=run.seed(), path_cost=whole)
    run.overhead_s = max(0.0, time.perf_counter() - t_call - res.solver_s)
    run.stats.add(f"segments-{length}x{k}", subs, res)
    gain = 0.0
    new_segs = list(segs)
    for sub, (w0, w1, _ends, _), order, value in zip(
        subs, spans, res.orders, res.costs, strict=True
    ):
        if order is None or not np.isfinite(value):
            continue
        current = float(order_costs(costs[block_of[id(sub)]], np.arange(sub.size)[None, :])[0])
        if value >= current - 1e-9:
            continue
        window = segs[w0:w1]
        placed = []
        for entry in order[0::2].tolist():
            seg = window[entry // 2]
            placed.append(seg if entry % 2 == 0 else seg[::-1])
        new_segs[w0:w1] = placed
        gain += current - float(value)
        record["improved"] += 1
    out = np.concatenate([tour[:1], *new_segs, tour[body_end:]]).astype(np.int64)
    record.update(windows=len(subs), gain_s=gain)
    return out, record
