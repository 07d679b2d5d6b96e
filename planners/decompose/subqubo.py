"""Path costs and the batched open-path sub-QUBOs every step of the decomposition solves.

A *sub-path* asks for the best order of ``k`` items between a fixed ``head`` (the item flown
just before, or none) and a fixed ``tail`` (the item flown just after, or none). Its QUBO is
the paper's formulation restricted to those items: binary ``x[t, i]`` (item ``i`` at step
``t``), one-hot on both axes (a permutation matrix), and::

    E(x) = sum_i P[head, i] x[0, i] + sum_t sum_{i != j} P[i, j] x[t, i] x[t+1, j]
         + sum_i P[i, tail] x[k-1, i]  (+ the optional turn terms below)

so a permutation's energy is exactly the cost of ``head -> order -> tail``. ``k ** 2``
variables and ``(k - 1) k (k - 1)`` couplings; many disjoint sub-paths go into one QUBO as
independent permutation blocks, solved in one call.

Turn terms (for the stop-and-turn motion model): ``turn(a, b, c)`` is a vectorised callable
giving the extra cost of flying ``a -> b -> c`` (arrays of target positions in, seconds out).
They add the degree-3 terms ``turn(a, b, c) x[t-1, a] x[t, b] x[t+1, c]`` (and the lower-degree
ones where ``a`` or ``c`` is the fixed head, the item before the head, the tail or the item
after it). The Amplify form (:func:`amplify_model`) carries them as they are (Amplify AE takes
degree 4; the local engine gets Amplify's own quadratisation); the engine's direct arrays and
the dimod BQM are quadratic and refuse them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from agri_gym.field import Field
from planners.engine import QuboProblem, build_problem

if TYPE_CHECKING:
    import amplify
    import dimod

__all__ = [
    "PathCost",
    "SubPath",
    "TurnCost",
    "amplify_model",
    "decode_blocks",
    "dimod_bqm",
    "engine_problem",
]

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
#: ``turn(a, b, c) -> seconds`` over equal-length arrays of target positions.
TurnCost = Callable[[IntArray, IntArray, IntArray], FloatArray]


class PathCost:
    """Exact cost of open paths over target positions (indices into ``field.targets``).

    Pair costs are leg times (``field.leg_distances_m`` / speed, the planners' proxy; the one
    scorer stays :func:`agri_gym.score_tour`), looked up in the ``k`` nearest-target candidate
    lists (``field.nearest_targets``) and computed exactly for the pairs not in them, so no
    dense ``n x n`` matrix is ever built. ``turn`` adds a cost over three consecutive items.

    Args:
        field: the field.
        turn: optional turn cost (see the module docstring).
        candidates: size of the candidate lists used as a cache.
    """

    def __init__(self, field: Field, turn: TurnCost | None = None, candidates: int = 24) -> None:
        self.field = field
        self.turn = turn
        self.n = int(field.n_targets)
        self.speed = float(field.drone.speed_mps)
        k = max(0, min(int(candidates), self.n - 1))
        if k:
            idx, dist = field.nearest_targets(k)
            src = np.repeat(np.arange(self.n, dtype=np.int64), k)
            keys = src * self.n + np.asarray(idx, dtype=np.int64).ravel()
            order = np.argsort(keys, kind="stable")
            self._keys = keys[order]
            self._vals = (np.asarray(dist, dtype=np.float64).ravel() / self.speed)[order]
        else:
            self._keys = np.zeros(0, dtype=np.int64)
            self._vals = np.zeros(0, dtype=np.float64)
        self.exact_legs = 0  # legs computed outside the candidate lists (a cost counter)
        self._memo: dict[int, float] = {}
        if self.n >= 2:
            # Loads the geometry's compiled leg walk now (a one-off per process, ~0.5 s on a
            # loaded machine), before any budget is split, not inside the first timed call.
            field.leg_distances_m(field.targets[:1], field.targets[1:2])

    def candidate_legs(self) -> tuple[IntArray, IntArray, FloatArray]:
        """Every cached leg ``a -> b`` (each target to its nearest targets) and its time."""
        n = max(self.n, 1)
        return self._keys // n, self._keys % n, self._vals

    def pairs(self, a: ArrayLikeInt, b: ArrayLikeInt) -> FloatArray:
        """Leg time of each ``a[k] -> b[k]`` (0 where ``a[k] == b[k]``), any shape."""
        aa = np.asarray(a, dtype=np.int64)
        bb = np.asarray(b, dtype=np.int64)
        shape = np.broadcast_shapes(aa.shape, bb.shape)
        aa = np.broadcast_to(aa, shape).ravel()
        bb = np.broadcast_to(bb, shape).ravel()
        out = np.zeros(aa.size, dtype=np.float64)
        keys = aa * self.n + bb
        if self._keys.size:
            at = np.minimum(np.searchsorted(self._keys, keys), self._keys.size - 1)
            hit = self._keys[at] == keys
            out[hit] = self._vals[at[hit]]
        else:
            hit = np.zeros(aa.size, dtype=bool)
        miss = np.flatnonzero(~hit & (aa != bb))
        if miss.size:
            # Legs outside the candidate lists are computed once and remembered (windows of
            # later rounds ask for the same pairs again).
            memo = self._memo
            got = np.fromiter((memo.get(key, -1.0) for key in keys[miss].tolist()), np.float64)
            known = got >= 0
            out[miss[known]] = got[known]
            todo = miss[~known]
            if todo.size:
                targets = self.field.targets
                legs = self.field.leg_distances_m(targets[aa[todo]], targets[bb[todo]])
                out[todo] = legs / self.speed
                memo.update(zip(keys[todo].tolist(), out[todo].tolist(), strict=True))
                self.exact_legs += int(todo.size)
        return out.reshape(shape)

    def path(self, seq: ArrayLikeInt) -> float:
        """Cost of flying the items of ``seq`` in order."""
        s = np.asarray(seq, dtype=np.int64)
        if s.size < 2:
            return 0.0
        total = float(self.pairs(s[:-1], s[1:]).sum())
        if self.turn is not None and s.size >= 3:
            total += float(np.sum(self.turn(s[:-2], s[1:-1], s[2:])))
        return total


ArrayLikeInt = IntArray | Sequence[int] | int


@dataclass(frozen=True)
class SubPath:
    """One open-path sub-problem: order ``items`` between ``head`` and ``tail``.

    Attributes:
        items: the items to order (target positions, or group ids at the block levels).
        head: the item flown just before (-1: none, the path starts at ``items``).
        tail: the item flown just after (-1: none, an open end).
        before: the item before ``head`` (-1: none); only turn terms use it.
        after: the item after ``tail`` (-1: none); only turn terms use it.
        current: the items' current order, if any (its cost is what must be beaten).
    """

    items: IntArray
    head: int = -1
    tail: int = -1
    before: int = -1
    after: int = -1
    current: IntArray | None = field(default=None)

    @property
    def size(self) -> int:
        """``k``: the number of items (the QUBO has ``k ** 2`` variables)."""
        return int(self.items.size)


@dataclass(frozen=True)
class BlockCosts:
    """The coefficients of one sub-path's QUBO: ``E = sum h0 x[0] + sum hl x[k-1] + ...``."""

    pair: FloatArray  # (k, k) item-to-item costs, zero diagonal
    first: FloatArray  # (k,) cost of head -> item (zeros without a head)
    last: FloatArray  # (k,) cost of item -> tail (zeros without a tail)


PairFn = Callable[[IntArray, IntArray], FloatArray]


def block_costs(sub: SubPath, pair: PairFn) -> BlockCosts:
    """Pair, first-step and last-step costs of a sub-path under ``pair``."""
    it = sub.items
    mat = pair(it[:, None], it[None, :])
    np.fill_diagonal(mat, 0.0)
    first = pair(np.full(it.size, sub.head), it) if sub.head >= 0 else np.zeros(it.size)
    last = pair(it, np.full(it.size, sub.tail)) if sub.tail >= 0 else np.zeros(it.size)
    return BlockCosts(np.asarray(mat, dtype=np.float64), first, last)


def block_costs_many(subs: Sequence[SubPath], pair: PairFn) -> list[BlockCosts]:
    """:func:`block_costs` of many sub-paths with one vectorised ``pair`` call."""
    a_parts: list[IntArray] = []
    b_parts: list[IntArray] = []
    for sub in subs:
        it = sub.items
        k = it.size
        a_parts += [np.repeat(it, k), np.full(k, max(sub.head, 0)), it]
        b_parts += [np.tile(it, k), it, np.full(k, max(sub.tail, 0))]
    if not subs:
        return []
    vals = pair(np.concatenate(a_parts), np.concatenate(b_parts))
    out: list[BlockCosts] = []
    at = 0
    for sub in subs:
        k = sub.items.size
        mat = vals[at : at + k * k].reshape(k, k).copy()
        np.fill_diagonal(mat, 0.0)
        at += k * k
        first = vals[at : at + k] if sub.head >= 0 else np.zeros(k)
        at += k
        last = vals[at : at + k] if sub.tail >= 0 else np.zeros(k)
        at += k
        out.append(BlockCosts(mat, np.asarray(first, dtype=np.float64), np.asarray(last)))
    return out


def order_cost(costs: BlockCosts, order: IntArray) -> float:
    """Energy of the permutation ``order`` (local item indices, step by step)."""
    o = np.asarray(order, dtype=np.int64)
    return float(costs.first[o[0]] + costs.last[o[-1]] + costs.pair[o[:-1], o[1:]].sum())


@functools.lru_cache(maxsize=64)
def _others(k: int) -> IntArray:
    out = np.nonzero(~np.eye(k, dtype=bool))[1].reshape(k, k - 1)
    out.setflags(write=False)
    return out


def engine_problem(costs: Sequence[BlockCosts]) -> tuple[QuboProblem, IntArray]:
    """One engine :class:`~planners.engine.QuboProblem` holding every sub-path as a block.

    Built straight from arrays: declared permutation blocks and the symmetric CSR couplings
    laid out directly (variable ``(t, i)`` couples to ``(t - 1, j)`` with ``P[j, i]`` and to
    ``(t + 1, j)`` with ``P[i, j]``, already in column order), so no Amplify model, no dict
    export and no sort of the ``~k ** 3`` terms. Returns the problem and each block's first
    variable index.
    """
    sizes = np.asarray([c.first.size for c in costs], dtype=np.int64)
    offsets = np.zeros(sizes.size, dtype=np.int64)
    if sizes.size:
        offsets[1:] = np.cumsum(sizes * sizes)[:-1]
    n = int((sizes * sizes).sum())
    h = np.zeros(n, dtype=np.float64)
    counts: list[IntArray] = []
    cols: list[IntArray] = []
    vals: list[FloatArray] = []
    grids: list[IntArray] = []
    for c, k, off in zip(costs, sizes.tolist(), offsets.tolist(), strict=True):
        grids.append(off + np.arange(k * k, dtype=np.int64).reshape(k, k))
        h[off : off + k] += c.first
        h[off + (k - 1) * k : off + k * k] += c.last
        deg = np.zeros((k, k), dtype=np.int64)
        if k < 2:
            counts.append(deg.ravel())
            continue
        others = _others(k)  # (k, k-1): j != i, by i
        rows = np.arange(k)[:, None]
        prev_v = c.pair.T[rows, others]  # (k, k-1): P[j, i]
        next_v = c.pair[rows, others]  # (k, k-1): P[i, j]
        t = np.arange(k)[:, None, None]
        prev_c = off + (t - 1) * k + others[None, :, :]  # (k, k, k-1)
        next_c = off + (t + 1) * k + others[None, :, :]
        both_c = np.concatenate([prev_c, next_c], axis=2)
        both_v = np.broadcast_to(np.concatenate([prev_v, next_v], axis=1), both_c.shape)
        parts_c = [next_c[0].ravel(), both_c[1 : k - 1].ravel(), prev_c[k - 1].ravel()]
        parts_v = [next_v.ravel(), both_v[1 : k - 1].ravel(), prev_v.ravel()]
        cols.extend(parts_c)
        vals.extend(parts_v)
        deg[0] = k - 1
        deg[1 : k - 1] = 2 * (k - 1)
        deg[k - 1] = k - 1
        counts.append(deg.ravel())
    indptr = np.zeros(n + 1, dtype=np.int64)
    if counts:
        np.cumsum(np.concatenate(counts), out=indptr[1:])
    indices = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    data = np.concatenate(vals) if vals else np.zeros(0, dtype=np.float64)
    problem = build_problem(
        n,
        linear=(np.arange(n, dtype=np.int64), h),
        permutation_blocks=grids,
        symmetric_csr=(indptr, indices, data),
    )
    return problem, offsets


def decode_blocks(states: NDArray[Any], sizes: Sequence[int], offsets: IntArray) -> list[Any]:
    """For each block, a ``(samples, k)`` array of orders (-1 rows where not a permutation)."""
    x = np.atleast_2d(np.asarray(states))
    out: list[Any] = []
    for k, off in zip(sizes, offsets.tolist(), strict=True):
        blk = x[:, off : off + k * k].reshape(-1, k, k)
        ok = np.all(blk.sum(axis=1) == 1, axis=1) & np.all(blk.sum(axis=2) == 1, axis=1)
        orders = np.argmax(blk, axis=2).astype(np.int64)
        orders[~ok] = -1
        out.append(orders)
    return out


def dimod_bqm(
    costs: Sequence[BlockCosts], upper: Sequence[float]
) -> tuple[dimod.BinaryQuadraticModel, IntArray, list[float]]:
    """The penalty BQM of the same sub-paths, for samplers without one-hot constraints (SA).

    Each block's legs are shifted by its shortest leg ``c`` (the order of its permutations is
    unchanged) and its one-hot rows and columns weighted ``lambda = max(c, 1.01 * bound)`` with
    ``bound = min(T'_max, U - (k + 1) c)``, ``U`` an upper bound on its optimum (the current
    order's cost): the rule of :func:`planners.qubo.resolve_penalty`, which makes every ground
    state a feasible optimal order. Returns the BQM, block offsets and each block's lambda.
    """
    import dimod

    sizes = np.asarray([c.first.size for c in costs], dtype=np.int64)
    offsets = np.zeros(sizes.size, dtype=np.int64)
    if sizes.size:
        offsets[1:] = np.cumsum(sizes * sizes)[:-1]
    lin: list[FloatArray] = []
    qi: list[IntArray] = []
    qj: list[IntArray] = []
    qv: list[FloatArray] = []
    lams: list[float] = []
    offset = 0.0
    for c, k, off, ub in zip(costs, sizes.tolist(), offsets.tolist(), upper, strict=True):
        grid = off + np.arange(k * k, dtype=np.int64).reshape(k, k)
        legs = [c.pair[~np.eye(k, dtype=bool)], c.first[c.first > 0], c.last[c.last > 0]]
        all_legs = np.concatenate(legs)
        shift = float(all_legs.min()) if all_legs.size else 0.0
        n_legs = (k - 1) + (c.first.any()) + (c.last.any())
        t_max = float(all_legs.max()) - shift if all_legs.size else 0.0
        bound = max(0.0, min(t_max, float(ub) - n_legs * shift))
        lam = max(shift, 1.01 * bound, 1e-6)
        lams.append(lam)
        h = np.zeros((k, k))
        h[0] += np.where(c.first > 0, c.first - shift, 0.0)
        h[k - 1] += np.where(c.last > 0, c.last - shift, 0.0)
        # lambda * (sum - 1)^2 for every row and column: -lambda per variable and each, and
        # 2 lambda per pair in a row or a column.
        h -= 2.0 * lam
        offset += 2.0 * k * lam + n_legs * shift
        lin.append(h.ravel())
        if k >= 2:
            ii, jj = np.nonzero(~np.eye(k, dtype=bool))
            steps = np.arange(k - 1, dtype=np.int64)[:, None]
            qi.append(grid[steps, ii[None, :]].ravel())
            qj.append(grid[steps + 1, jj[None, :]].ravel())
            qv.append(np.tile(c.pair[ii, jj] - shift, k - 1))
            a, b = np.triu_indices(k, k=1)
            for g in (grid, grid.T):
                qi.append(g[:, a].ravel())
                qj.append(g[:, b].ravel())
                qv.append(np.full(k * a.size, 2.0 * lam))
    bqm = dimod.BinaryQuadraticModel.from_numpy_vectors(
        np.concatenate(lin) if lin else np.zeros(0),
        (
            np.concatenate(qi) if qi else np.zeros(0, dtype=np.int64),
            np.concatenate(qj) if qj else np.zeros(0, dtype=np.int64),
            np.concatenate(qv) if qv else np.zeros(0),
        ),
        offset,
        dimod.BINARY,
    )
    return bqm, offsets, lams


def amplify_model(
    subs: Sequence[SubPath], costs: Sequence[BlockCosts], turn: TurnCost | None = None
) -> tuple[amplify.Model, list[amplify.PolyArray]]:
    """The same sub-paths as one Amplify model (any Amplify client: AE, the engine, ...).

    With ``turn`` the objective gets the degree-3 turn terms (module docstring).
    """
    from amplify import Model, VariableGenerator, einsum, one_hot

    gen = VariableGenerator()
    arrays: list[amplify.PolyArray] = []
    objective: Any = 0.0
    constraints: Any = None
    for sub, c in zip(subs, costs, strict=True):
        k = sub.size
        q = gen.array("Binary", shape=(k, k))
        arrays.append(q)
        objective = objective + (q[0] * c.first).sum() + (q[k - 1] * c.last).sum()
        if k >= 2:
            objective = objective + einsum("ij,ti,tj->", c.pair, q[:-1], q[1:])
        if turn is not None:
            objective = objective + _turn_terms(sub, q, turn)
        cons = one_hot(q, axis=1) + one_hot(q, axis=0)
        constraints = cons if constraints is None else constraints + cons
    model = Model(objective) if constraints is None else Model(objective, constraints)
    return model, arrays


def _turn_terms(sub: SubPath, q: Any, turn: TurnCost) -> Any:
    """Turn terms of one sub-path: every triple of consecutive steps that moves."""
    from amplify import einsum

    it = sub.items
    k = it.size
    a, b, c = np.meshgrid(it, it, it, indexing="ij")
    cube = np.asarray(turn(a.ravel(), b.ravel(), c.ravel()), dtype=np.float64).reshape(k, k, k)
    out: Any = 0.0
    if k >= 3:
        out = out + einsum("ijl,ti,tj,tl->", cube, q[:-2], q[1:-1], q[2:])
    if sub.head >= 0 and k >= 2:
        h = np.full(k * k, sub.head)
        mat = np.asarray(turn(h, np.repeat(it, k), np.tile(it, k))).reshape(k, k)
        out = out + einsum("jl,j,l->", mat, q[0], q[1])
    if sub.head >= 0 and sub.before >= 0:
        vec = np.asarray(turn(np.full(k, sub.before), np.full(k, sub.head), it))
        out = out + (q[0] * vec).sum()
    if sub.tail >= 0 and k >= 2:
        t = np.full(k * k, sub.tail)
        mat = np.asarray(turn(np.repeat(it, k), np.tile(it, k), t)).reshape(k, k)
        out = out + einsum("ij,i,j->", mat, q[k - 2], q[k - 1])
    if sub.tail >= 0 and sub.after >= 0:
        vec = np.asarray(turn(it, np.full(k, sub.tail), np.full(k, sub.after)))
        out = out + (q[k - 1] * vec).sum()
    if sub.head >= 0 and sub.tail >= 0 and k == 1:
        vec = np.asarray(turn(np.full(k, sub.head), it, np.full(k, sub.tail)))
        out = out + (q[0] * vec).sum()
    return out
