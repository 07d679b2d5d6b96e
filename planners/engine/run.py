"""What every backend run shares: the result, its finishing, the deadline loop, the settings.

Reproducibility: the only randomness is the seed (one splitmix64 stream per replica and one for
the exchanges), so with ``num_sweeps`` (a work bound) the result is the same on every run and
for any thread count. With only ``time_limit_s`` the search stops at a wall-clock deadline, so
how far it gets -- and so the result -- depends on the machine's speed and load; the result
says how much work it did (``sweeps``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agri_gym.checks import check_positive_int, check_seed, check_time_limit
from planners.engine.problem import QuboProblem, energies

__all__ = [
    "DEVICES",
    "EngineResult",
    "check_engine_params",
    "deadline_loop",
    "finish",
    "first_distinct",
    "found_times",
    "resolve_device",
    "work_done",
]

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


def check_engine_params(
    *,
    time_limit_s: object,
    num_sweeps: object,
    num_replicas: object,
    seed: object,
    device: object,
) -> tuple[float | None, int | None, int | None, int, str]:
    """Validate the common engine settings; ``ValueError`` naming the bad one."""
    tl = check_time_limit(time_limit_s, None)
    ns = None if num_sweeps is None else check_positive_int(num_sweeps, "num_sweeps")
    if tl is None and ns is None:
        raise ValueError("give time_limit_s or num_sweeps (or both): the search needs a bound")
    nr = None if num_replicas is None else check_positive_int(num_replicas, "num_replicas")
    checked_seed = check_seed(seed)
    sd = 0 if checked_seed is None else checked_seed
    if not isinstance(device, str) or device not in DEVICES:
        raise ValueError(f"unknown device {device!r}; choose one of {', '.join(DEVICES)}")
    return tl, ns, nr, sd, device


def work_done(
    rounds: int, settings: dict[str, Any], moves_per_sweep: int, ex_stats: NDArray[np.int64]
) -> dict[str, Any]:
    """What a run did, for ``params``: the answer to "how far did a time limit get".

    ``rounds`` of ``sweeps_per_round`` sweeps by each of ``num_replicas`` replicas;
    ``replica_sweeps`` = sweeps x replicas (the samples-per-second numerator), ``moves`` the
    moves tried (a sweep is ``moves_per_sweep`` of them), ``stopped_by`` the bound that ended
    the search, and each ladder neighbour pair's exchange acceptance.
    """
    spr = int(settings["sweeps_per_round"])
    n_rep = int(settings["num_replicas"])
    ns = settings.get("num_sweeps")
    sweeps = rounds * spr
    if ex_stats.ndim == 3:  # one (tried, accepted) table per chain
        ex_stats = ex_stats.sum(axis=0)
    tried = np.maximum(ex_stats[0, :-1], 1)
    return {
        "rounds": int(rounds),
        "sweeps_per_replica": int(sweeps),
        "replica_sweeps": int(sweeps * n_rep),
        "moves_per_sweep": int(moves_per_sweep),
        "moves": int(sweeps * n_rep * moves_per_sweep),
        "stopped_by": "num_sweeps" if ns is not None and sweeps >= int(ns) else "time_limit_s",
        "exchange_acceptance": [round(float(v), 4) for v in ex_stats[1, :-1] / tried],
    }


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else the numba ``cpu`` kernel."""
    if device == "auto":
        # Importing torch takes seconds; only ask it when an NVIDIA driver is present at all.
        if not (os.path.exists("/proc/driver/nvidia/version") or os.path.exists("/dev/nvidia0")):
            return "cpu"
        try:
            # torch is the optional rl extra, and takes seconds to load
            import torch

            return "cuda" if torch.cuda.is_available() else "cpu"
        except ImportError:
            return "cpu"
    if device == "cuda":
        # torch is the optional rl extra, and takes seconds to load
        import torch

        if not torch.cuda.is_available():
            raise ValueError("device='cuda' but torch sees no CUDA GPU; use 'auto' or 'cpu'")
    return device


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
    found_round: NDArray[np.int64] | None = None,
) -> EngineResult:
    """Recompute energies from the coefficients and order the replicas' bests.

    ``tracked`` (the kernels' incrementally updated energies of the same states) is compared
    with the recomputed ones; the largest difference is reported as ``params["energy_drift"]``
    (a check that every move was priced right, not just rounding). States are ordered by
    energy, then by ``found_round`` (the round each was found in; default: the replica
    order), then by replica: never by a clock, so a work-bounded result lists its states in
    the same order on every run.
    """
    e = energies(problem, best_x)
    if tracked is not None:
        params = {**params, "energy_drift": float(np.max(np.abs(tracked - e), initial=0.0))}
    index = np.arange(e.shape[0])
    order = np.lexsort((index, index if found_round is None else found_round, e))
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


def found_times(
    best_round: NDArray[np.int64], init_s: float, chunk_end: list[float], chunk_rounds: list[int]
) -> NDArray[np.float64]:
    """Seconds to each replica's best: the end of the chunk holding the round it was found in.

    ``best_round`` is -1 for a replica whose start was its best (time ``init_s``).
    """
    ends = np.asarray([init_s, *chunk_end])
    if not chunk_end:
        return np.full(best_round.shape, init_s)
    # rounds [chunk_rounds[i - 1], chunk_rounds[i]) ran in chunk i, which ended at ends[i + 1]
    idx = np.searchsorted(np.asarray(chunk_rounds, dtype=np.int64), best_round, side="right")
    out: NDArray[np.float64] = np.where(
        best_round < 0, init_s, ends[np.minimum(idx, len(chunk_end) - 1) + 1]
    )
    return out


def deadline_loop(
    run_rounds: Any, tl: float | None, ns: int | None, spr: int, t0: float
) -> tuple[int, list[float], list[int]]:
    """Drive ``run_rounds(k, chunk_id, rounds_done)`` until the work bound or the deadline.

    Returns (rounds done, end time of each chunk since ``t0``, rounds done at each chunk's
    end).
    """
    total_rounds = None if ns is None else -(-ns // spr)
    done = 0
    chunk_end: list[float] = []
    chunk_rounds: list[int] = []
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
        chunk_rounds.append(done)
        # The slowest recent round sets the pace, so one fast chunk does not overcommit.
        per_round = max((c1 - c0) / k, 0.5 * per_round, 1e-7)
    return done, chunk_end, chunk_rounds


def first_distinct(states: NDArray[np.int8]) -> list[int]:
    """The index of each distinct row of ``states`` where it first occurs, ascending.

    Replicas often end in the same state. ``np.unique(axis=0)`` views each row as one structured
    value of ``n`` fields, which costs ~0.05 s for 8 rows of 9,801 variables on a quiet machine
    and over a second on a loaded one; hashing each row's bytes costs microseconds.
    """
    first: dict[bytes, int] = {}
    for index, row in enumerate(np.ascontiguousarray(states)):
        first.setdefault(row.tobytes(), index)
    return sorted(first.values())
