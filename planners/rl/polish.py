"""The classical end of ``rl``'s default: the policy's open path, polished by the shared descent.

Issue 24 asks the planner to use its budget with more rollouts "or a policy-guided local
search"; issue 20 asks every registered default to come within 5% of the best planner. The
policy's best rollout is the start of :func:`planners.search.descend` (2-opt and or-opt on
candidate lists, the kernels the GA and the decomposition use), which runs to a local optimum
or the deadline. Its leg costs are the travel times (a distance proxy under stop-and-turn), so
the descended path is kept only where the field's own objective,
:func:`agri_gym.costs.tour_time_s` under its motion model, says it is faster: the polish never
returns a slower tour. Measured (irregular 12x12 at 3 s, 20x20 at 10 s, against LKH at the
same budget): the policy's path +7.4% / +1.7%, polished +1.6% / +0.5%, in 0.02 s of descent.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agri_gym.costs import tour_time_s
from agri_gym.field import Field
from planners.search.legs import DENSE_MAX_TARGETS, leg_costs
from planners.search.local_search import descend

__all__ = [
    "CANDIDATES",
    "POLISH_SHARE",
    "POLISH_S_PER_TARGET",
    "polish_path",
    "polish_reserve_s",
    "warm_polish",
]

#: Candidate list size of the descent.
CANDIDATES = 10
#: Most of a budget kept for the polish (the rollouts have the rest).
POLISH_SHARE = 0.25
#: Seconds per target the polish is expected to take, leg lists included (measured here from
#: a greedy start: 0.05 s at 302 targets, 0.7 s at 1,948, 2.1 s at 8,394; a policy's path
#: starts closer to its local optimum).
POLISH_S_PER_TARGET = 3e-4

_WARM = False


def polish_reserve_s(field: Field, limit_s: float) -> float:
    """Seconds of a ``limit_s`` budget to keep from the rollouts for the polish."""
    return min(POLISH_SHARE * limit_s, 0.02 + POLISH_S_PER_TARGET * field.n_targets)


def polish_path(
    field: Field, tour: tuple[int, ...], deadline: float | None, seed: int
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """``tour`` (an open path over every target, the start first) after the descent.

    Args:
        field: the field the path covers (its motion model prices the result).
        tour: the policy's path, as cells.
        deadline: a ``time.perf_counter()`` reading the descent stops at (``None``: none).
        seed: the descent's move order.

    Returns:
        ``(tour, info)``: the faster of the two paths, and ``info`` with the flight times before
        and after and whether the polished one was kept.
    """
    before = tour_time_s(field, tour)
    info: dict[str, Any] = {"polish": "local-search", "before_s": before, "kept": False}
    n = field.n_targets
    if n < 4 or len(tour) != n or (deadline is not None and time.perf_counter() >= deadline):
        return tour, {**info, "after_s": before}
    positions = np.asarray(field.target_position)[np.asarray(tour, dtype=np.int64)]
    legs = leg_costs(field, min(CANDIDATES, n - 1), DENSE_MAX_TARGETS)
    out = descend(legs, positions.astype(np.int64), np.random.default_rng(seed), deadline)
    targets = np.asarray(field.targets)
    polished = tuple(int(c) for c in targets[out])
    after = tour_time_s(field, polished)
    if polished[0] != tour[0] or after >= before:
        return tour, {**info, "after_s": before}
    return polished, {**info, "after_s": after, "kept": True}


def warm_polish() -> None:
    """Load (or compile, the first time on a machine) the descent's kernels, once a process."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    tiny = Field.rectangle(3, 4)
    polish_path(tiny, tuple(int(c) for c in tiny.targets), None, 0)
