"""The numpy-level engine API: ``anneal(problem, ...)`` -> :class:`EngineResult`.

Parallel tempering: ``num_replicas`` replicas split into chains, each chain a geometric ladder of
temperatures set from the problem's own energy scale (|energy change| of random moves). Each
round every replica does ``sweeps_per_round`` sweeps at its temperature, then neighbours on each
ladder may exchange temperatures. Every replica remembers the best state it has visited.

Reproducibility: the only randomness is the seed (one splitmix64 stream per replica and one for
the exchanges), so with ``num_sweeps`` (a work bound) the result is the same on every run and
for any thread count. With only ``time_limit_s`` the search stops at a wall-clock deadline, so
how far it gets -- and so the result -- depends on the machine's speed and load.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planners.engine.problem import QuboProblem, energies

__all__ = ["DEVICES", "EngineResult", "anneal", "check_engine_params", "resolve_device"]

DEVICES = ("auto", "cpu", "torch", "cuda")


@dataclass(frozen=True)
class EngineResult:
    """What :func:`anneal` returns.

    Attributes:
        states: best state found by each replica, ``(R, n)`` int8, best first.
        energies: their energies, recomputed from the coefficients (numpy), ascending.
        found_s: seconds from the start of the search to when each state was found.
        best: the lowest-energy state (``states[0]``).
        best_energy: its energy.
        sweeps: sweeps done per replica.
        search_s: wall time of the search (initialisation included, JIT loading excluded).
        setup_s: wall time of kernel loading / JIT compilation before the search.
        device: the backend that ran (``"cpu"`` numba, ``"torch"`` CPU torch, ``"cuda"``).
        params: the effective settings (JSON-serialisable).
    """

    states: NDArray[np.int8]
    energies: NDArray[np.float64]
    found_s: NDArray[np.float64]
    sweeps: int
    search_s: float
    setup_s: float
    device: str
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def best(self) -> NDArray[np.int8]:
        """Lowest-energy state."""
        return self.states[0]

    @property
    def best_energy(self) -> float:
        """Energy of :attr:`best`."""
        return float(self.energies[0])


def _positive_int(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def check_engine_params(
    *,
    time_limit_s: object,
    num_sweeps: object,
    num_replicas: object,
    seed: object,
    device: object,
) -> tuple[float | None, int | None, int | None, int, str]:
    """Validate the common engine settings; ``ValueError`` naming the bad one."""
    tl: float | None = None
    if time_limit_s is not None:
        if isinstance(time_limit_s, bool) or not isinstance(time_limit_s, (int, float)):
            raise ValueError(f"time_limit_s must be a positive number, got {time_limit_s!r}")
        tl = float(time_limit_s)
        if not math.isfinite(tl) or tl <= 0:
            raise ValueError(f"time_limit_s must be a positive number, got {time_limit_s!r}")
    ns = None if num_sweeps is None else _positive_int(num_sweeps, "num_sweeps")
    if tl is None and ns is None:
        raise ValueError("give time_limit_s or num_sweeps (or both): the search needs a bound")
    nr = None if num_replicas is None else _positive_int(num_replicas, "num_replicas")
    if seed is None:
        sd = 0
    elif isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be None or a non-negative int, got {seed!r}")
    else:
        sd = int(seed)
    if not isinstance(device, str) or device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    return tl, ns, nr, sd, device


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else the numba ``cpu`` kernel."""
    if device == "auto":
        # Importing torch takes seconds; only ask it when an NVIDIA driver is present at all.
        if not (os.path.exists("/proc/driver/nvidia/version") or os.path.exists("/dev/nvidia0")):
            return "cpu"
        try:
            import torch

            return "cuda" if torch.cuda.is_available() else "cpu"
        except ImportError:
            return "cpu"
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError("device='cuda' but torch sees no CUDA GPU; use 'auto' or 'cpu'")
    return device


@dataclass(frozen=True)
class _Packed:
    """Flat arrays of the problem's structure, shared by both backends."""

    free: NDArray[np.int64]
    gptr: NDArray[np.int64]
    gvars: NDArray[np.int64]
    bm: NDArray[np.int64]
    boff: NDArray[np.int64]
    bgoff: NDArray[np.int64]
    grid: NDArray[np.int64]
    rcptr: NDArray[np.int64]
    rcind: NDArray[np.int64]
    n_rows: int
    max_m: int
    moves_per_sweep: int


def pack(problem: QuboProblem) -> _Packed:
    """Flatten groups and blocks, and find which block rows share couplings."""
    groups = problem.groups
    gptr = np.zeros(len(groups) + 1, dtype=np.int64)
    gptr[1:] = np.cumsum([g.size for g in groups]) if groups else []
    gvars = np.concatenate(groups) if groups else np.zeros(0, dtype=np.int64)
    bm = np.asarray([b.size for b in problem.blocks], dtype=np.int64)
    boff = np.zeros(len(bm), dtype=np.int64)
    bgoff = np.zeros(len(bm), dtype=np.int64)
    if len(bm):
        boff[1:] = np.cumsum(bm)[:-1]
        bgoff[1:] = np.cumsum(bm * bm)[:-1]
    grid = (
        np.concatenate([b.grid.ravel() for b in problem.blocks])
        if problem.blocks
        else np.zeros(0, dtype=np.int64)
    )
    n_rows = int(bm.sum())
    var_row = np.full(problem.n, -1, dtype=np.int64)
    for b, blk in enumerate(problem.blocks):
        rr, _ = np.nonzero(blk.grid >= 0)
        var_row[blk.grid[blk.grid >= 0]] = boff[b] + rr
    if n_rows <= 4096:
        from planners.engine.cpu import row_pair_mask

        pa, pb = np.nonzero(row_pair_mask(problem.indptr, problem.indices, var_row, n_rows))
    else:
        from planners.engine.cpu import row_pairs_sparse

        order = np.argsort(var_row, kind="stable").astype(np.int64)
        pa, pb = row_pairs_sparse(problem.indptr, problem.indices, var_row, order, n_rows)
        key = np.argsort(pa * n_rows + pb, kind="stable")
        pa, pb = pa[key], pb[key]
    rcptr = np.zeros(n_rows + 1, dtype=np.int64)
    np.add.at(rcptr, pa + 1, 1)
    np.cumsum(rcptr, out=rcptr)
    moves = int(problem.free.size + sum(max(g.size - 1, 0) for g in groups) + n_rows)
    return _Packed(
        free=problem.free.astype(np.int64),
        gptr=gptr,
        gvars=gvars.astype(np.int64),
        bm=bm,
        boff=boff,
        bgoff=bgoff,
        grid=grid.astype(np.int64),
        rcptr=rcptr,
        rcind=pb.astype(np.int64),
        n_rows=n_rows,
        max_m=int(bm.max()) if len(bm) else 1,
        moves_per_sweep=max(moves, 1),
    )


def random_states(
    problem: QuboProblem, packed: _Packed, n_rep: int, rng: np.random.Generator
) -> tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.int64]]:
    """Random states that satisfy every native group: (x, perm, hot)."""
    x = np.zeros((n_rep, problem.n), dtype=np.int8)
    perm = np.zeros((n_rep, max(packed.n_rows, 1)), dtype=np.int64)
    hot = np.zeros((n_rep, max(len(problem.groups), 1)), dtype=np.int64)
    if problem.free.size:
        x[:, problem.free] = rng.integers(0, 2, size=(n_rep, problem.free.size), dtype=np.int8)
    x[:, problem.fixed] = problem.fixed_values[None, :]
    for g, grp in enumerate(problem.groups):
        pick = grp[rng.integers(0, grp.size, size=n_rep)]
        hot[:, g] = pick
        x[np.arange(n_rep), pick] = 1
    for b, blk in enumerate(problem.blocks):
        m, off = blk.size, int(packed.boff[b])
        full = bool(np.all(blk.grid >= 0))
        for r in range(n_rep):
            if full:
                cols = rng.permutation(m)
            else:
                from scipy.optimize import linear_sum_assignment

                cost = np.where(blk.grid >= 0, rng.random((m, m)), 1e9)
                _, cols = linear_sum_assignment(cost)
            perm[r, off : off + m] = cols
            x[r, blk.grid[np.arange(m), cols]] = 1
    return x, perm, hot


def start_states(
    problem: QuboProblem,
    packed: _Packed,
    n_rep: int,
    rng: np.random.Generator,
    init: NDArray[np.int8] | None,
) -> tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.int64]]:
    """:func:`random_states`, or every replica at ``init`` (a structurally feasible state)."""
    x, perm, hot = random_states(problem, packed, n_rep, rng)
    if init is None:
        return x, perm, hot
    x[:] = init[None, :]
    for b, blk in enumerate(problem.blocks):
        vals = np.where(blk.grid >= 0, init[np.maximum(blk.grid, 0)], 0)
        off = int(packed.boff[b])
        perm[:, off : off + blk.size] = np.argmax(vals, axis=1)[None, :]
    for g, grp in enumerate(problem.groups):
        hot[:, g] = grp[int(np.argmax(init[grp]))]
    return x, perm, hot


def ladder_from_deltas(
    deltas: NDArray[np.float64], n_temps: int, beta_range: tuple[float, float] | None
) -> NDArray[np.float64]:
    """Geometric inverse-temperature ladder, ascending (hottest first)."""
    if beta_range is not None:
        lo, hi = beta_range
    else:
        pos = deltas[deltas > 1e-9 * max(1.0, float(np.max(deltas, initial=0.0)))]
        if pos.size == 0:
            return np.ones(n_temps)
        # ``deltas`` are uphill moves out of a local minimum. Cold end: the smallest ones (1st
        # percentile) are accepted about 0.1% of the time, so the coldest replicas polish; hot
        # end: the 5th percentile is accepted half the time, enough to hop between basins.
        lo = math.log(2.0) / float(np.quantile(pos, 0.05))
        hi = math.log(1000.0) / float(np.quantile(pos, 0.01))
        hi = max(hi, lo)
    if n_temps == 1:
        return np.asarray([hi])
    return np.geomspace(lo, hi, n_temps)


def anneal(
    problem: QuboProblem,
    *,
    time_limit_s: float | None = 1.0,
    num_sweeps: int | None = None,
    num_replicas: int | None = None,
    num_temps: int | None = None,
    seed: int | None = 0,
    device: str = "auto",
    beta_range: tuple[float, float] | None = None,
    sweeps_per_round: int | None = None,
    move_mix: tuple[float, float] = (0.1, 0.6),
    max_segment: int | None = None,
    mode: str = "auto",
    initial_state: NDArray[np.generic] | None = None,
) -> EngineResult:
    """Minimise ``problem``'s energy with parallel tempering.

    Args:
        problem: the QUBO and its one-hot structure (:func:`planners.engine.build_problem`).
        time_limit_s: wall-clock budget of the search; the best-so-far states are returned at
            the deadline. Results then depend on machine speed (see module docstring).
        num_sweeps: work bound: sweeps per replica (deterministic for a given seed). With both
            bounds the search stops at whichever comes first.
        num_replicas: replicas in all (default 8 on CPU, 1024 on CUDA).
        num_temps: temperatures per ladder (default 4 on CPU, 32 on CUDA, or the largest
            divisor of ``num_replicas`` below that); replicas are split into
            ``num_replicas // num_temps`` independent chains.
        seed: the only source of randomness.
        device: ``"auto"``, ``"cpu"`` (numba), ``"torch"`` (torch on CPU) or ``"cuda"``.
        beta_range: ``(beta_hot, beta_cold)`` to override the automatic ladder.
        sweeps_per_round: sweeps between replica exchanges (default: about 256 moves).
        move_mix: probabilities of (swap, reversal) among permutation moves; the rest are
            shifts.
        max_segment: longest run of rows a reversal or shift may change (default: no limit).
        mode: ``"auto"`` (dense row-pair tables when every variable is in a permutation block
            and the tables are small), or ``"field"`` to force maintained local fields.
        initial_state: optional ``(n,)`` 0/1 state every replica starts from (it must satisfy
            every native group); the best states returned are then never worse than it.

    Raises:
        ValueError: a bad setting (named in the message).
    """
    tl, ns, nr, sd, dev = check_engine_params(
        time_limit_s=time_limit_s,
        num_sweeps=num_sweeps,
        num_replicas=num_replicas,
        seed=seed,
        device=device,
    )
    if not isinstance(problem, QuboProblem):
        raise ValueError(f"problem must be a QuboProblem, got {type(problem).__name__}")
    dev = resolve_device(dev)
    p_swap, p_rev = (float(v) for v in move_mix)
    if not (p_swap >= 0 and p_rev >= 0 and p_swap + p_rev <= 1):
        raise ValueError(f"move_mix must be two probabilities summing to at most 1, got {move_mix}")
    n_rep = nr if nr is not None else (1024 if dev == "cuda" else 8)
    if num_temps is None:
        # Short ladders, several independent chains: on the path QUBOs 2 chains x 4
        # temperatures beat 1 x 8 (10x10 in 1 s: 8/8 optimal vs 7/8 and 5/8 for other ladders).
        nt = min(n_rep, 4) if dev != "cuda" else min(n_rep, 32)
        while n_rep % nt:
            nt -= 1
    else:
        nt = _positive_int(num_temps, "num_temps")
    if n_rep % nt:
        raise ValueError(f"num_replicas ({n_rep}) must be a multiple of num_temps ({nt})")
    init = None
    if initial_state is not None:
        init = np.asarray(initial_state).astype(np.int8).ravel()
        if init.size != problem.n:
            raise ValueError(f"initial_state has {init.size} values, the problem {problem.n}")
        if not problem.is_structurally_feasible(init):
            raise ValueError("initial_state breaks a one-hot group of the problem")
    if mode not in ("auto", "field"):
        raise ValueError(f"mode must be 'auto' or 'field', got {mode!r}")
    from planners.engine.cpu_driver import warmup

    # Kernel loading / JIT compilation is setup, not search: it must not eat the time limit.
    dense_like = bool(problem.blocks) and not problem.free.size and not problem.groups
    setup_s = warmup("dense" if dense_like and mode == "auto" else "field")
    packed = pack(problem)
    max_seg = packed.max_m if max_segment is None else _positive_int(max_segment, "max_segment")
    spr = (
        max(1, 256 // packed.moves_per_sweep)
        if sweeps_per_round is None
        else _positive_int(sweeps_per_round, "sweeps_per_round")
    )
    settings = {
        "time_limit_s": tl,
        "num_sweeps": ns,
        "num_replicas": n_rep,
        "num_temps": nt,
        "seed": sd,
        "device": dev,
        "sweeps_per_round": spr,
        "move_mix": [p_swap, p_rev],
        "max_segment": max_seg,
        "mode": mode,
        "setup_s": setup_s,
        "warm_start": init is not None,
    }
    if dev == "cpu":
        from planners.engine.cpu_driver import run_cpu

        return run_cpu(problem, packed, settings, beta_range, init)
    from planners.engine.gpu import run_torch

    return run_torch(problem, packed, settings, beta_range, init)


def finish(
    problem: QuboProblem,
    best_x: NDArray[np.int8],
    found_s: NDArray[np.float64],
    sweeps: int,
    search_s: float,
    setup_s: float,
    device: str,
    params: dict[str, Any],
    tracked: NDArray[np.float64] | None = None,
) -> EngineResult:
    """Recompute energies from the coefficients and order the replicas' bests.

    ``tracked`` (the kernels' incrementally updated energies of the same states) is compared
    with the recomputed ones; the largest difference is reported as ``params["energy_drift"]``
    (a check that every move was priced right, not just rounding).
    """
    e = energies(problem, best_x)
    if tracked is not None:
        params = {**params, "energy_drift": float(np.max(np.abs(tracked - e), initial=0.0))}
    order = np.lexsort((found_s, e))
    return EngineResult(
        states=np.ascontiguousarray(best_x[order]),
        energies=e[order],
        found_s=found_s[order],
        sweeps=sweeps,
        search_s=search_s,
        setup_s=setup_s,
        device=device,
        params=params,
    )


def deadline_loop(
    run_rounds: Any, tl: float | None, ns: int | None, spr: int, t0: float
) -> tuple[int, list[float]]:
    """Drive ``run_rounds(k, chunk_id, rounds_done)`` until the work bound or the deadline.

    Returns (rounds done, end time of each chunk since ``t0``).
    """
    total_rounds = None if ns is None else -(-ns // spr)
    done = 0
    chunk_end: list[float] = []
    per_round = 0.0
    while total_rounds is None or done < total_rounds:
        remaining = None if tl is None else tl - (time.perf_counter() - t0)
        if remaining is not None and remaining <= 0:
            break
        if per_round == 0.0:
            k = 1
        else:
            # Chunks of about 10 ms keep the deadline tight without much call overhead; near the
            # deadline a chunk takes at most half the time left, since on a shared machine a
            # chunk can run slower than the last one did.
            k = max(1, int(0.01 / per_round))
            if remaining is not None:
                if remaining < 1.5 * per_round:
                    break
                k = min(k, max(1, int(remaining / (3.0 * per_round))))
        if total_rounds is not None:
            k = min(k, total_rounds - done)
        c0 = time.perf_counter()
        run_rounds(k, len(chunk_end), done)
        c1 = time.perf_counter()
        done += k
        chunk_end.append(c1 - t0)
        # The slowest recent round sets the pace, so one fast chunk does not overcommit.
        per_round = max((c1 - c0) / k, 0.5 * per_round, 1e-7)
    return done, chunk_end


@dataclass(frozen=True)
class DenseTables:
    """Couplings of every coupled pair of block rows as dense blocks (dense row-pair mode).

    ``dd[doff[p] + c * m(g2) + c2]`` is ``J[(g, c), (g2, c2)]`` for the ``p``-th entry
    ``g -> g2`` of the row graph; ``hg[rgoff[g] + c]`` is the linear term of ``(g, c)``;
    ``ds`` holds same-row couplings when there are any (``has_self``).
    """

    hg: NDArray[np.float64]
    rgoff: NDArray[np.int64]
    rm: NDArray[np.int64]
    dd: NDArray[np.float64]
    doff: NDArray[np.int64]
    ds: NDArray[np.float64]
    soff: NDArray[np.int64]
    has_self: bool


# Dense blocks may hold at most this many entries (8 bytes each) and at most this factor more
# than the sparse couplings they replace; past that the field mode is used.
_DENSE_MAX_ENTRIES = 40_000_000
_DENSE_MAX_FILL = 4.0


def dense_tables(problem: QuboProblem, packed: _Packed) -> DenseTables | None:
    """Dense row-pair tables, or None when the problem does not suit the dense mode."""
    if not problem.blocks or problem.free.size or problem.groups:
        return None
    n_block_vars = sum(int(np.count_nonzero(b.grid >= 0)) for b in problem.blocks)
    if n_block_vars + problem.fixed.size != problem.n:
        return None
    n_rows = packed.n_rows
    rm = np.repeat(packed.bm, packed.bm)
    rgoff = np.zeros(n_rows, dtype=np.int64)
    rgoff[1:] = np.cumsum(rm)[:-1]
    src_rows = np.repeat(np.arange(n_rows), np.diff(packed.rcptr))
    sizes = rm[src_rows] * rm[packed.rcind]
    total = int(sizes.sum())
    if total > _DENSE_MAX_ENTRIES or total > _DENSE_MAX_FILL * max(problem.nnz, 1) + 10_000:
        return None
    doff = np.zeros(sizes.size, dtype=np.int64)
    doff[1:] = np.cumsum(sizes)[:-1]
    var_row = np.full(problem.n, -1, dtype=np.int64)
    var_col = np.full(problem.n, -1, dtype=np.int64)
    for b, blk in enumerate(problem.blocks):
        rr, cc = np.nonzero(blk.grid >= 0)
        v = blk.grid[rr, cc]
        var_row[v] = packed.boff[b] + rr
        var_col[v] = cc
    in_block = var_row >= 0
    h_eff = problem.h.copy()
    ones = problem.fixed[problem.fixed_values == 1]
    if ones.size:
        # Fixed variables never move: their couplings to block variables act as linear terms.
        from scipy.sparse import csr_matrix

        j = csr_matrix(
            (problem.data, problem.indices, problem.indptr), shape=(problem.n, problem.n)
        )
        x1 = np.zeros(problem.n)
        x1[ones] = 1.0
        h_eff += j @ x1
    hg = np.zeros(int(rm.sum()), dtype=np.float64)
    hg[rgoff[var_row[in_block]] + var_col[in_block]] = h_eff[in_block]
    from planners.engine.cpu import fill_dense

    dd = np.zeros(total, dtype=np.float64)
    # Couplings inside one row are skipped: a one-hot row holds a single 1, so they never
    # count in a kept-feasible state, and in a row move their terms cancel exactly.
    if problem.fixed.size:
        # Only couplings between block variables go into the tables (fixed ones are in hg).
        from scipy.sparse import csr_matrix

        idx = np.flatnonzero(in_block)
        sub = csr_matrix(
            (problem.data, problem.indices, problem.indptr), shape=(problem.n, problem.n)
        )[idx][:, idx]
        sub.sort_indices()
        fill_dense(
            sub.indptr.astype(np.int64),
            sub.indices.astype(np.int64),
            sub.data,
            var_row[idx],
            var_col[idx],
            packed.rcptr,
            packed.rcind,
            doff,
            rm,
            dd,
        )
    else:
        fill_dense(
            problem.indptr,
            problem.indices,
            problem.data,
            var_row,
            var_col,
            packed.rcptr,
            packed.rcind,
            doff,
            rm,
            dd,
        )
    dd, doff = _dedup_blocks(dd, doff, sizes)
    empty = np.zeros(1, dtype=np.float64)
    return DenseTables(hg, rgoff, rm, dd, doff, empty, np.zeros(n_rows, dtype=np.int64), False)


def _dedup_blocks(
    dd: NDArray[np.float64], doff: NDArray[np.int64], sizes: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Store identical dense blocks once.

    Many QUBOs repeat a coupling block between many row pairs (the same distance matrix links
    every pair of consecutive steps of a tour); sharing them keeps the tables cache-sized,
    which is what makes the lookups fast (random reads in 15 MB cost ~4x those in 80 kB here).
    """
    seen: dict[tuple[int, bytes], int] = {}
    new_off = np.empty_like(doff)
    chunks: list[NDArray[np.float64]] = []
    pos = 0
    for p in range(doff.size):
        blk = dd[doff[p] : doff[p] + sizes[p]]
        key = (int(sizes[p]), blk.tobytes())
        at = seen.get(key)
        if at is None:
            at = pos
            seen[key] = at
            chunks.append(blk)
            pos += int(sizes[p])
        new_off[p] = at
    out = np.concatenate(chunks) if chunks else np.zeros(1, dtype=np.float64)
    return out, new_off
