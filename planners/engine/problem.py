"""The engine's problem representation: a binary quadratic model plus one-hot structure.

Energy of a binary vector ``x`` (the QUBO's own coefficients, nothing path-specific)::

    E(x) = const + sum_i h[i] x[i] + sum_{i<j} J[i, j] x[i] x[j]

``J`` is stored symmetric in CSR form (both ``(i, j)`` and ``(j, i)``, sorted column indices,
no diagonal) so a kernel can keep the *local field* ``f[i] = h[i] + sum_j J[i, j] x[j]`` of every
variable and price any set of flips from the coefficients: flipping the variables ``S`` with
signs ``s`` (+1 for 0 -> 1, -1 for 1 -> 0) changes the energy by
``sum_{i in S} s_i f_i + sum_{i<j in S} s_i s_j J[i, j]``.

Equal-to-one ("one-hot") groups are not turned into penalties when their structure allows moves
that keep them satisfied:

* a *one-way* group (its variables are in no other group) is kept one-hot by exchange moves;
* groups that tile a grid as the rows and the columns of a (possibly partial) permutation matrix
  form a *permutation block*: every variable is in exactly one row group and one column group, and
  moves that permute the rows' assignments (swaps, segment reversals, segment shifts) keep both
  axes one-hot;
* anything else (a variable in three groups, an odd overlap) falls back to the penalty
  ``weight * (sum x - 1) ** 2`` added to the QUBO, as Amplify itself does for a solver without
  native constraints.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PermBlock", "QuboProblem", "build_problem", "energies"]

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PermBlock:
    """A permutation structure found among the one-hot groups.

    Attributes:
        grid: ``(m, m)`` variable index of row ``r``, column ``c``; -1 where the model has no
            variable (that assignment is forbidden).
        row_groups: index (in the input group list) of the group that is row ``r``; -1 for a
            block declared directly (``build_problem(permutation_blocks=...)``).
        col_groups: index of the group that is column ``c`` (-1 likewise).
    """

    grid: IntArray
    row_groups: IntArray
    col_groups: IntArray

    @property
    def size(self) -> int:
        """Number of rows (= columns)."""
        return int(self.grid.shape[0])


@dataclass(frozen=True)
class QuboProblem:
    """A QUBO with its one-hot structure, ready for the kernels.

    Attributes:
        n: number of binary variables.
        const: constant term.
        h: linear coefficients, shape ``(n,)``.
        indptr, indices, data: symmetric CSR couplings (no diagonal, sorted columns).
        blocks: permutation blocks (two-way one-hot structures).
        groups: one-way one-hot groups (arrays of variable indices).
        free: variables in no native group (single-flip moves).
        penalized_groups: indices of input groups that were turned into penalties.
        fixed: variables the one-hot groups force (a one-variable group, and the rest of any
            group holding such a variable); never moved.
        fixed_values: their values.
    """

    n: int
    const: float
    h: FloatArray
    indptr: IntArray
    indices: IntArray
    data: FloatArray
    blocks: tuple[PermBlock, ...] = ()
    groups: tuple[IntArray, ...] = ()
    free: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    penalized_groups: tuple[int, ...] = ()
    fixed: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    fixed_values: NDArray[np.int8] = field(default_factory=lambda: np.zeros(0, dtype=np.int8))

    @property
    def nnz(self) -> int:
        """Number of stored couplings (each pair counted twice)."""
        return int(self.indices.shape[0])

    def energy(self, x: NDArray[np.generic]) -> NDArray[np.float64]:
        """Energies of one state ``(n,)`` or a batch ``(k, n)``, from the coefficients."""
        return energies(self, x)

    def is_structurally_feasible(self, x: NDArray[np.generic]) -> bool:
        """Whether ``x`` satisfies every native one-hot group (row, column and one-way)."""
        x = np.asarray(x)
        for blk in self.blocks:
            g = blk.grid
            vals = np.where(g >= 0, x[np.maximum(g, 0)], 0)
            if not (np.all(vals.sum(axis=0) == 1) and np.all(vals.sum(axis=1) == 1)):
                return False
        if not np.array_equal(x[self.fixed], self.fixed_values):
            return False
        return all(int(x[grp].sum()) == 1 for grp in self.groups)


def energies(problem: QuboProblem, x: NDArray[np.generic]) -> NDArray[np.float64]:
    """``E(x)`` for a state or a batch of states (numpy/scipy, independent of the kernels)."""
    from scipy.sparse import csr_matrix

    xs = np.atleast_2d(np.asarray(x, dtype=np.float64))
    if xs.shape[1] != problem.n:
        raise ValueError(f"state has {xs.shape[1]} variables, the problem has {problem.n}")
    j = csr_matrix((problem.data, problem.indices, problem.indptr), shape=(problem.n, problem.n))
    # Each pair is stored twice, hence the half.
    pair = 0.5 * np.einsum("kn,kn->k", xs, np.asarray((j @ xs.T).T))
    out: NDArray[np.float64] = problem.const + xs @ problem.h + pair
    return out if np.ndim(x) > 1 else out[:1]


def _as_index_array(values: object, what: str) -> IntArray:
    arr = np.asarray(values)
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{what} must be a 1-D array of integer variable indices")
    return arr.astype(np.int64)


def build_problem(
    n: int,
    *,
    const: float = 0.0,
    linear: Mapping[int, float] | tuple[ArrayLike, ArrayLike] | None = None,
    quadratic: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    one_hot: Sequence[ArrayLike] = (),
    one_hot_weights: Sequence[float] | None = None,
    permutation_blocks: Sequence[ArrayLike] = (),
    symmetric_csr: tuple[IntArray, IntArray, FloatArray] | None = None,
) -> QuboProblem:
    """Build a :class:`QuboProblem` from coefficient arrays and one-hot groups.

    Args:
        n: number of binary variables (indices ``0 .. n-1``).
        const: constant term.
        linear: ``{i: h_i}`` or ``(indices, values)``; repeated indices add up.
        quadratic: ``(i, j, values)`` for the terms ``v x_i x_j``; repeated pairs add up, either
            order, ``i == j`` is a linear term (``x * x == x`` for binaries).
        one_hot: groups of variable indices that must hold exactly one 1.
        one_hot_weights: penalty weight of each group, used only for a group whose overlap
            structure cannot be kept by moves (default 1, like Amplify's own default).
        permutation_blocks: ``(m, m)`` grids of variable indices declared to be permutation
            matrices (every row and every column one-hot), taken as blocks as they are: the
            structure search over ``one_hot`` groups costs Python work per group, which a
            caller that builds hundreds of small path QUBOs at once already knows the answer
            to. Their variables may not appear in ``one_hot``.
        symmetric_csr: the couplings already as the kernels keep them, ``(indptr, indices,
            data)``: each pair ``v x_i x_j`` stored both ways with its full coefficient ``v``,
            sorted columns, no diagonal.
            Replaces ``quadratic``; skips the sort of millions of terms that path QUBOs, whose
            layout is known, do not need. Not checked beyond shapes and ranges.

    Raises:
        ValueError: bad sizes, out-of-range indices, empty or repeated-variable groups.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be a non-negative int, got {n!r}")
    n = int(n)
    h = np.zeros(n, dtype=np.float64)
    if linear is not None:
        if isinstance(linear, Mapping):
            li = _as_index_array(list(linear.keys()), "linear indices")
            lv = np.asarray(list(linear.values()), dtype=np.float64)
        else:
            li = _as_index_array(linear[0], "linear indices")
            lv = np.asarray(linear[1], dtype=np.float64)
        if li.shape != lv.shape:
            raise ValueError("linear indices and values differ in length")
        _check_range(li, n, "linear")
        np.add.at(h, li, lv)
    qi = np.zeros(0, dtype=np.int64)
    qj = np.zeros(0, dtype=np.int64)
    qv = np.zeros(0, dtype=np.float64)
    if quadratic is not None:
        qi = _as_index_array(quadratic[0], "quadratic row indices")
        qj = _as_index_array(quadratic[1], "quadratic column indices")
        qv = np.asarray(quadratic[2], dtype=np.float64)
        if not (qi.shape == qj.shape == qv.shape):
            raise ValueError("quadratic i, j and values differ in length")
        _check_range(qi, n, "quadratic")
        _check_range(qj, n, "quadratic")
    if not np.all(np.isfinite(h)) or not np.all(np.isfinite(qv)) or not np.isfinite(const):
        raise ValueError("coefficients must be finite")

    groups = [_as_index_array(g, f"one-hot group {k}") for k, g in enumerate(one_hot)]
    for k, g in enumerate(groups):
        if g.size == 0:
            raise ValueError(f"one-hot group {k} is empty (it can never hold exactly one 1)")
        _check_range(g, n, f"one-hot group {k}")
        if np.unique(g).size != g.size:
            raise ValueError(f"one-hot group {k} repeats a variable")
    weights = [1.0] * len(groups) if one_hot_weights is None else list(one_hot_weights)
    if len(weights) != len(groups):
        raise ValueError("one_hot_weights must have one weight per group")

    declared = _declared_blocks(permutation_blocks, groups, n)
    fixed_vals = np.full(n, -1, dtype=np.int8)
    reduced, orig = _presolve_groups(groups, fixed_vals)
    blocks, one_way, pen_reduced = _classify_groups(n, reduced)
    blocks = declared + blocks
    penalized = [orig[k] for k in pen_reduced]
    # Groups that cannot be kept by moves become weight * (sum x - 1)^2
    #   = weight * (2 sum_{a<b} x_a x_b - sum x_a + 1), over their full variable list.
    pen_i: list[IntArray] = [qi]
    pen_j: list[IntArray] = [qj]
    pen_v: list[FloatArray] = [qv]
    for k in penalized:
        g, w = groups[k], float(weights[k])
        np.add.at(h, g, -w)
        const += w
        a, b = np.triu_indices(g.size, k=1)
        pen_i.append(g[a])
        pen_j.append(g[b])
        pen_v.append(np.full(a.size, 2.0 * w))
    qi, qj, qv = np.concatenate(pen_i), np.concatenate(pen_j), np.concatenate(pen_v)

    diag = qi == qj
    np.add.at(h, qi[diag], qv[diag])
    qi, qj, qv = qi[~diag], qj[~diag], qv[~diag]
    if symmetric_csr is None:
        indptr, indices, data = _symmetric_csr(n, qi, qj, qv)
    else:
        if qi.size:
            raise ValueError("give either quadratic terms or symmetric_csr, not both")
        indptr = np.asarray(symmetric_csr[0], dtype=np.int64)
        indices = np.asarray(symmetric_csr[1], dtype=np.int64)
        data = np.asarray(symmetric_csr[2], dtype=np.float64)
        if indptr.shape != (n + 1,) or indices.shape != data.shape or indptr[-1] != data.size:
            raise ValueError("symmetric_csr has inconsistent shapes")
        _check_range(indices, n, "symmetric_csr")

    in_group = np.zeros(n, dtype=bool)
    for blk in blocks:
        in_group[blk.grid[blk.grid >= 0]] = True
    for g in one_way:
        in_group[g] = True
    fixed = np.flatnonzero(fixed_vals >= 0).astype(np.int64)
    in_group[fixed] = True
    free = np.flatnonzero(~in_group).astype(np.int64)
    return QuboProblem(
        n=n,
        const=float(const),
        h=h,
        indptr=indptr,
        indices=indices,
        data=data,
        blocks=tuple(blocks),
        groups=tuple(one_way),
        free=free,
        penalized_groups=tuple(sorted(penalized)),
        fixed=fixed,
        fixed_values=fixed_vals[fixed].astype(np.int8),
    )


def _declared_blocks(grids: Sequence[ArrayLike], groups: list[IntArray], n: int) -> list[PermBlock]:
    """Validate caller-declared permutation blocks (full square grids, disjoint variables)."""
    out: list[PermBlock] = []
    seen = np.zeros(n, dtype=bool)
    for g in groups:
        seen[g] = True
    for k, raw in enumerate(grids):
        grid = np.asarray(raw)
        if grid.ndim != 2 or grid.shape[0] != grid.shape[1] or grid.shape[0] == 0:
            raise ValueError(f"permutation block {k} must be a non-empty square grid")
        if not np.issubdtype(grid.dtype, np.integer):
            raise ValueError(f"permutation block {k} must hold integer variable indices")
        grid = grid.astype(np.int64)
        flat = grid.ravel()
        _check_range(flat, n, f"permutation block {k}")
        if np.any(seen[flat]) or np.unique(flat).size != flat.size:
            raise ValueError(
                f"permutation block {k} shares a variable with another block or one-hot group"
            )
        seen[flat] = True
        none = np.full(grid.shape[0], -1, dtype=np.int64)
        out.append(PermBlock(grid=grid, row_groups=none, col_groups=none.copy()))
    return out


def _presolve_groups(
    groups: list[IntArray], fixed_vals: NDArray[np.int8]
) -> tuple[list[IntArray], list[int]]:
    """Fix what one-hot groups force, and drop the groups that are then satisfied.

    A one-variable group fixes its variable to 1 (``x == 1``, e.g. a fixed start); the other
    variables of any group that holds a variable fixed to 1 are fixed to 0 and that group is
    satisfied; fixed-0 variables leave the remaining groups, which may leave a one-variable
    group, and so on. ``fixed_vals`` (-1 = not fixed) is filled in. Returns the remaining
    groups (fixed variables removed) and each one's index in ``groups``. Contradictions (two
    variables fixed to 1 in one group, a group left empty) are left to the penalty fallback,
    so Amplify reports the result infeasible.
    """
    live = [(k, g) for k, g in enumerate(groups)]
    changed = True
    conflict: set[int] = set()
    while changed:
        changed = False
        nxt: list[tuple[int, IntArray]] = []
        for k, g in live:
            if k in conflict:
                nxt.append((k, g))
                continue
            vals = fixed_vals[g]
            ones = g[vals == 1]
            if ones.size > 1 or (ones.size == 0 and np.all(vals == 0)):
                conflict.add(k)
                nxt.append((k, groups[k]))
                continue
            if ones.size == 1:
                rest = g[vals != 1]
                if np.any(fixed_vals[rest] == 1):
                    conflict.add(k)
                    nxt.append((k, groups[k]))
                    continue
                fixed_vals[rest] = 0
                changed = changed or bool(rest.size)
                continue  # satisfied
            g2 = g[vals < 0]
            if g2.size == 1:
                fixed_vals[g2[0]] = 1
                changed = True
                continue
            if g2.size != g.size:
                changed = True
            nxt.append((k, g2))
        live = nxt
    if conflict:
        # A contradiction: keep every group as given, fix nothing; penalties decide.
        fixed_vals[:] = -1
        return list(groups), list(range(len(groups)))
    return [g for _, g in live], [k for k, _ in live]


def _check_range(idx: IntArray, n: int, what: str) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{what} variable index out of range 0..{n - 1}")


def _symmetric_csr(
    n: int, qi: IntArray, qj: IntArray, qv: FloatArray
) -> tuple[IntArray, IntArray, FloatArray]:
    from scipy.sparse import coo_matrix

    rows = np.concatenate([qi, qj])
    cols = np.concatenate([qj, qi])
    vals = np.concatenate([qv, qv])
    # scipy sums duplicates (x_i x_j and x_j x_i are one term) and sorts columns, in C++.
    mat = coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
    mat.sum_duplicates()
    mat.eliminate_zeros()
    mat.sort_indices()
    return (
        mat.indptr.astype(np.int64),
        mat.indices.astype(np.int64),
        mat.data.astype(np.float64),
    )


def _classify_groups(
    n: int, groups: list[IntArray]
) -> tuple[list[PermBlock], list[IntArray], list[int]]:
    """Split groups into permutation blocks, one-way groups and groups to penalise."""
    n_groups = len(groups)
    if n_groups == 0:
        return [], [], []
    memb_var = np.concatenate(groups)
    memb_grp = np.concatenate([np.full(g.size, k, dtype=np.int64) for k, g in enumerate(groups)])
    count = np.bincount(memb_var, minlength=n)

    # Union-find over groups: two groups sharing a variable are in one component.
    parent = np.arange(n_groups)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    first_group = np.full(n, -1, dtype=np.int64)
    for v, k in zip(memb_var.tolist(), memb_grp.tolist(), strict=True):
        if first_group[v] < 0:
            first_group[v] = k
        else:
            ra, rb = find(k), find(int(first_group[v]))
            if ra != rb:
                parent[ra] = rb
    comps: dict[int, list[int]] = {}
    for k in range(n_groups):
        comps.setdefault(find(k), []).append(k)

    blocks: list[PermBlock] = []
    one_way: list[IntArray] = []
    penalized: list[int] = []
    for members in comps.values():
        if len(members) == 1:
            one_way.append(groups[members[0]])
            continue
        blk = _as_perm_block(members, groups, count)
        if blk is None:
            penalized.extend(members)
        else:
            blocks.append(blk)
    return blocks, one_way, sorted(penalized)


def _as_perm_block(members: list[int], groups: list[IntArray], count: IntArray) -> PermBlock | None:
    """The permutation block these groups form, or None if they do not form one."""
    mv = np.concatenate([groups[k] for k in members])
    if np.any(count[mv] != 2):
        return None
    mg = np.concatenate([np.full(groups[k].size, k, dtype=np.int64) for k in members])
    order = np.argsort(mv, kind="stable")
    mv, mg = mv[order], mg[order]
    # Every variable is in exactly two groups (checked above): entries pair up after sorting.
    var, ga, gb = mv[0::2], mg[0::2], mg[1::2]
    # 2-colour the group graph (edge = shared variable): rows and columns.
    edges = np.unique(np.stack([np.concatenate([ga, gb]), np.concatenate([gb, ga])]), axis=1)
    adj: dict[int, list[int]] = {k: [] for k in members}
    for a, b in edges.T.tolist():
        adj[a].append(b)
    color: dict[int, int] = {members[0]: 0}
    stack = [members[0]]
    while stack:
        k = stack.pop()
        for o in adj[k]:
            if o not in color:
                color[o] = 1 - color[k]
                stack.append(o)
    if len(color) != len(members):
        return None
    col_arr = np.zeros(max(members) + 1, dtype=np.int64)
    col_arr[list(color)] = list(color.values())
    if np.any(col_arr[ga] == col_arr[gb]):
        return None  # odd cycle: not bipartite
    rows = [k for k in members if color[k] == 0]
    cols = [k for k in members if color[k] == 1]
    if len(rows) != len(cols):
        return None
    m = len(rows)
    index = np.zeros(max(members) + 1, dtype=np.int64)
    index[rows] = np.arange(m)
    index[cols] = np.arange(m)
    row_g = np.where(col_arr[ga] == 0, ga, gb)
    col_g = np.where(col_arr[ga] == 0, gb, ga)
    r, c = index[row_g], index[col_g]
    if np.unique(r * m + c).size != r.size:
        return None  # two variables for one (row, column): not a permutation matrix
    grid = np.full((m, m), -1, dtype=np.int64)
    grid[r, c] = var
    if not _has_perfect_matching(grid):
        return None
    return PermBlock(
        grid=grid,
        row_groups=np.asarray(rows, dtype=np.int64),
        col_groups=np.asarray(cols, dtype=np.int64),
    )


def _has_perfect_matching(grid: IntArray) -> bool:
    if np.all(grid >= 0):
        return True
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import maximum_bipartite_matching

    match = maximum_bipartite_matching(csr_matrix((grid >= 0).astype(np.int8)), perm_type="column")
    return bool(np.all(match >= 0))
