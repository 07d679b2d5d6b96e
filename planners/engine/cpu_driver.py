"""Runs the numba CPU kernels (field and dense modes) for :func:`planners.engine.anneal`."""

from __future__ import annotations

import time
from typing import Any

import numba
import numpy as np

from planners.engine import dense_kernels, field_kernels
from planners.engine.packed import Packed, dense_tables, pack, start_states
from planners.engine.problem import QuboProblem, build_problem
from planners.engine.run import EngineResult, deadline_loop, finish, found_times, work_done
from planners.engine.tempering import GENERAL_MAX_RATIO, ladder_from_deltas

__all__ = ["padded", "run_cpu", "warmup"]

_WARM: set[str] = set()
#: Moves sampled to set the temperature ladder (at least, at most) and how many replicas
#: descend to the local minima they are sampled around: for sequence-like problems (path
#: QUBOs) one descent and 200-4,000 moves, as the path planners were tuned with (pooling four
#: minima there took 1,391 instead of 991 median sweeps to the 10x10 optimum over 40 seeds);
#: for every other problem four descents and 2,000-8,000 moves (see :func:`calibrate`).
CALIBRATION = {True: (200, 4000, 1), False: (2000, 8000, 4)}


def warmup(mode: str = "all") -> float:
    """Load (or compile, the first time on a machine) the numba kernels; returns seconds.

    ``mode``: ``"dense"`` (permutation-only problems), ``"field"`` (everything else) or
    ``"all"``. A first compile takes tens of seconds (35-70 s measured on the shared 2-core dev
    box); numba caches the machine code next to the module, so later processes only load it
    (about 1 s).
    """
    t0 = time.perf_counter()
    want = {"dense", "field"} if mode == "all" else {mode}
    todo = want - _WARM
    if todo:
        _WARM.update(todo)
        grid = np.arange(9).reshape(3, 3)
        perm_groups = [*grid.tolist(), *grid.T.tolist()]
        if "dense" in todo:
            dense = build_problem(9, quadratic=([0, 4], [4, 8], [1.0, 2.0]), one_hot=perm_groups)
            _tiny_run(dense)
        if "field" in todo:
            mixed = build_problem(
                12,
                linear={11: 1.0},
                quadratic=([0, 4, 9], [4, 8, 11], [1.0, 2.0, -1.0]),
                one_hot=[*perm_groups, [9, 10]],
            )
            _tiny_run(mixed)
    return time.perf_counter() - t0


def _tiny_run(problem: QuboProblem) -> None:
    """Two sweeps of two replicas: every kernel the problem's mode uses gets loaded.

    Once as a general problem and once as a sequence-like one: its calibration descends one
    replica, whose one-element slices numba types as contiguous arrays, a specialisation of
    its own (without it a path QUBO's first plan() compiled for 20 s inside its budget).
    """
    packed = pack(problem)
    for sequence_like in (False, True):
        settings = {
            "time_limit_s": None,
            "num_sweeps": 2,
            "num_replicas": 2,
            "num_temps": 2,
            "seed": 0,
            "device": "cpu",
            "sweeps_per_round": max(1, 256 // packed.moves_per_sweep),
            "move_mix": [0.1, 0.6],
            "max_segment": packed.max_m,
            "mode": "auto",
            "sequence_like": sequence_like,
        }
        run_cpu(problem, packed, settings, None)


#: Per-replica scalars (energy, random stream, best energy) one cache line apart: written on
#: every move, eight of them in one line would bounce it between the threads' caches.
CACHE_LINE_VALUES = 8


def padded(values: np.ndarray) -> np.ndarray:
    """A copy of the 1-D ``values`` as a strided view, one value per 64-byte cache line."""
    store = np.zeros((values.shape[0], CACHE_LINE_VALUES), dtype=values.dtype)
    store[:, 0] = values
    return store[:, 0]


def run_cpu(
    problem: QuboProblem,
    packed: Packed,
    settings: dict[str, Any],
    beta_range: tuple[float, float] | None,
    init: np.ndarray | None = None,
) -> EngineResult:
    """Parallel tempering on the numba kernels (dense row-pair mode when it applies)."""
    setup_s = float(settings.pop("setup_s", 0.0))
    p0 = time.perf_counter()
    tables = dense_tables(problem, packed) if settings.get("mode", "auto") != "field" else None
    prep_s = time.perf_counter() - p0
    if tables is None:
        setup_s += warmup("field")  # a dense-looking problem whose tables were too big

    t0 = time.perf_counter()
    n_rep = int(settings["num_replicas"])
    nt = int(settings["num_temps"])
    rng = np.random.default_rng(int(settings["seed"]))
    x, perm, hot = start_states(problem, packed, n_rep, rng, init)
    n_chains = n_rep // nt
    seeds = rng.integers(0, 2**63 - 1, size=n_rep + n_chains + 1, dtype=np.int64)
    seeds = seeds.astype(np.uint64)
    rep_rng = padded(seeds[:n_rep])
    ex_rng = seeds[n_rep : n_rep + n_chains].copy()  # one exchange stream per chain
    cal_rng = seeds[n_rep + n_chains :].copy()
    f, e0 = field_kernels.compute_fields(
        x, problem.h, problem.indptr, problem.indices, problem.data, problem.const
    )
    e = padded(e0)
    m_buf = max(packed.max_m, 2)
    mark = np.full((n_rep, max(packed.n_rows, 1)), -1, dtype=np.int64)
    bufs = [np.zeros((n_rep, m_buf), dtype=np.int64) for _ in range(4)]
    p_swap, p_rev = (float(v) for v in settings["move_mix"])
    max_seg = int(settings["max_segment"])
    mode = "dense" if tables is not None else "field"
    # the kernels take their arrays as tuples (see the kernels' docstrings)
    blocks = (packed.bm, packed.boff, packed.bgoff, packed.grid, packed.rcptr, packed.rcind)
    moves = (p_swap, p_rev, max_seg)
    csr = (problem.indptr, problem.indices, problem.data)
    groups = (packed.free, packed.gptr, packed.gvars)
    dense = None
    if tables is not None:
        t = tables
        dense = (t.hg, t.rgoff, t.rm, t.dd, t.doff, t.ds, t.soff, t.has_self)

    def scratch(rep: slice) -> tuple[np.ndarray, ...]:
        """The per-replica buffers of the replicas ``rep``: the dense mode needs three."""
        return (mark[rep], *(b[rep] for b in (bufs[:3] if dense is not None else bufs)))

    spr = int(settings["sweeps_per_round"])

    def run_rounds_on(
        rep: slice,
        ladder_: np.ndarray,
        order_: np.ndarray,
        beta_: np.ndarray,
        best: tuple[np.ndarray, np.ndarray, np.ndarray],
        k: int,
        round0: int = 0,
        stats: np.ndarray | None = None,
    ) -> None:
        if stats is None:  # a descent: one temperature, nothing to exchange
            stats = np.zeros((order_.shape[0], 2, order_.shape[1]), dtype=np.int64)
        ex_ = ex_rng if ex_rng.size >= order_.shape[0] else np.zeros(order_.shape[0], np.uint64)
        ladder_state = (ex_, beta_, ladder_, order_, stats)
        # Chains on threads when there are enough of them (no barrier between rounds).
        by_chain = order_.shape[0] >= numba.get_num_threads()
        if dense is not None:
            state: tuple[np.ndarray, ...] = (x[rep], e[rep], perm[rep], rep_rng[rep])
            dense_kernels.run_chunk_dense(
                (k, round0, spr, by_chain),
                state,
                ladder_state,
                best,
                scratch(rep),
                blocks,
                dense,
                moves,
            )
        else:
            state = (x[rep], f[rep], e[rep], perm[rep], hot[rep], rep_rng[rep])
            field_kernels.run_chunk(
                (k, round0, spr, by_chain),
                state,
                ladder_state,
                best,
                scratch(rep),
                csr,
                groups,
                blocks,
                moves,
            )

    def sample(walk: bool, n_samples: int, q: int = 0) -> np.ndarray:
        """Energy changes of random moves from replica ``q``'s state (on copies)."""
        one = slice(q, q + 1)
        x1, e1, perm1 = x[one].copy(), e[one].copy(), perm[one].copy()
        if dense is not None:
            return np.asarray(
                dense_kernels.sample_deltas_dense(
                    n_samples, walk, x1, e1, perm1, cal_rng, scratch(one), blocks, dense, moves
                )
            )
        f1, hot1 = f[one].copy(), hot[one].copy()
        return np.asarray(
            field_kernels.sample_deltas(
                n_samples,
                walk,
                x1,
                f1,
                perm1,
                hot1,
                cal_rng,
                scratch(one),
                csr,
                groups,
                blocks,
                moves,
            )
        )

    if beta_range is None:
        lo, hi, descents = CALIBRATION[bool(settings.get("sequence_like", False))]
        n_samples = int(min(hi, max(lo, 20 * packed.moves_per_sweep)))
        n_desc = min(n_rep, descents)

        def descend(beta: float) -> int:
            # The first replicas descend (nearly greedily) to local minima; they start there.
            some = slice(0, n_desc)
            best = (e[some].copy(), x[some].copy(), np.zeros(n_desc, dtype=np.int64))
            n_rounds = max(1, -(-max(10, min(50, 20_000 // packed.moves_per_sweep)) // spr))
            run_rounds_on(
                some,
                np.asarray([beta]),
                np.arange(n_desc, dtype=np.int64).reshape(n_desc, 1),
                np.full(n_desc, beta),
                best,
                n_rounds,
            )
            return n_desc

        # Only replica 0 starts the search from its descent (as a lone descent always did);
        # the others start from their random states, keeping the chains diverse.
        arrays: tuple[np.ndarray, ...] = (x, f, e, perm, hot, rep_rng)
        kept = [a[1:n_desc].copy() for a in arrays]
        deltas = calibrate(sample, descend, n_samples)
        for a, saved in zip(arrays, kept, strict=True):
            a[1:n_desc] = saved
    else:
        deltas = np.zeros(0)
    cap = None if settings.get("sequence_like", False) else GENERAL_MAX_RATIO
    ladder = ladder_from_deltas(deltas, nt, beta_range, cap)
    order = np.arange(n_rep, dtype=np.int64).reshape(n_rep // nt, nt)
    beta_of = np.empty(n_rep, dtype=np.float64)
    beta_of[order] = ladder[None, :]
    best_e = padded(e)
    best_x = x.copy()
    best_round = np.full(n_rep, -1, dtype=np.int64)
    ex_stats = np.zeros((n_chains, 2, nt), dtype=np.int64)

    def run_rounds(k: int, chunk_id: int, round0: int) -> None:
        run_rounds_on(
            slice(0, n_rep),
            ladder,
            order,
            beta_of,
            (best_e, best_x, best_round),
            k,
            round0,
            ex_stats,
        )

    init_s = time.perf_counter() - t0
    rounds, chunk_end, chunk_rounds = deadline_loop(
        run_rounds, settings["time_limit_s"], settings["num_sweeps"], spr, t0
    )
    search_s = time.perf_counter() - t0
    found_s = found_times(best_round, init_s, chunk_end, chunk_rounds)
    params = {
        **settings,
        "mode": mode,
        "beta_range": [float(ladder[0]), float(ladder[-1])],
        "tables_s": prep_s,
        **work_done(rounds, settings, packed.moves_per_sweep, ex_stats),
    }
    return finish(
        problem,
        best_x,
        found_s,
        rounds * spr,
        search_s,
        setup_s,
        "cpu",
        params,
        tracked=best_e,
        found_round=best_round,
    )


def calibrate(sample: Any, descend: Any, n_samples: int) -> np.ndarray:
    """Energy changes that set the temperature ladder: uphill moves out of local minima.

    Random states have far larger energy changes than the states the search cares about, so
    the scale of random moves only sets a (very cold) descent temperature; the ladder is then
    fitted to the uphill moves around the local minima that several replicas' descents reach.
    Pooling several minima and a few thousand moves keeps the ladder's ends (low quantiles of a
    heavy-tailed distribution) steady from seed to seed: from one minimum and 300 moves the hot
    end of chr15a's ladder varied 13-fold between seeds, and a too-cold ladder froze the search
    13% above the optimum.
    """
    rand = np.abs(sample(True, n_samples))
    rand = rand[np.isfinite(rand)]
    scale = float(np.median(rand[rand > 0])) if np.any(rand > 0) else 1.0
    k = int(descend(50.0 * np.log(2.0) / scale))
    per = -(-n_samples // k)
    local = np.concatenate([sample(False, per, q) for q in range(k)])
    local = local[np.isfinite(local)]
    up = local[local > 1e-9 * scale]
    return up if up.size >= 10 else rand
