"""The classical end of ``rl``'s default: each policy rollout polished by the shared descent.

Issue 24 asks the planner to use its budget with more rollouts "or a policy-guided local
search"; issue 20 asks every registered default to come within 5% of the best planner. Every
complete rollout of the policy is the start of :func:`planners.search.descend` (2-opt and
or-opt on candidate lists, the kernels the GA and the decomposition use), run to a local
optimum or the deadline, and the rollouts are ranked after it, so the policy chooses where the
descent starts. Its leg costs are the travel times (a distance proxy under stop-and-turn), so a
descended path is kept only where the field's own objective, :func:`agri_gym.costs.tour_time_s`
under its motion model, says it is faster: a polish never returns a slower tour than its
rollout. Under a motion model with stops (stop-and-turn), the faster path then starts the
turn-aware descent (:class:`planners.search.TurnDescent`, moves priced by the motion terms),
kept on the same test. The leg lists are built once per field and plan.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agri_gym.costs import tour_time_s
from agri_gym.field import Field
from planners.search.legs import DENSE_MAX_TARGETS, LegCosts, leg_costs
from planners.search.local_search import descend
from planners.search.turn_descent import TurnDescent

__all__ = [
    "CANDIDATES",
    "POLISH_SHARE",
    "POLISH_S_PER_TARGET",
    "PathPolish",
    "polish_reserve_s",
    "warm_polish",
]

#: Candidate list size of the descent.
CANDIDATES = 10
#: Most of a budget kept for the first polish (the rollouts have the rest).
POLISH_SHARE = 0.25
#: Seconds per target the first polish is expected to take, leg lists included (measured here
#: from a greedy start: 0.05 s at 302 targets, 0.7 s at 1,948, 2.1 s at 8,394; a policy's path
#: starts closer to its local optimum).
POLISH_S_PER_TARGET = 3e-4

_WARM = False


def polish_reserve_s(field: Field, limit_s: float) -> float:
    """Seconds of a ``limit_s`` budget to keep from the rollouts for the polish."""
    return min(POLISH_SHARE * limit_s, 0.02 + POLISH_S_PER_TARGET * field.n_targets)


class PathPolish:
    """The descent of open paths over one field, its leg lists built on first use.

    Args:
        field: the field the paths cover (its motion model prices the results).
        seed: the descents' move order (one generator for every call).

    Attributes:
        calls: paths given; kept: how many of them the descent made faster.
    """

    def __init__(self, field: Field, seed: int) -> None:
        self.field = field
        self.rng = np.random.default_rng(seed)
        self.calls = 0
        self.kept = 0
        self.turn_moves = 0
        self._legs: LegCosts | None = None
        self._turns: TurnDescent | None = None

    def __call__(
        self, tour: tuple[int, ...], deadline: float | None, before_s: float | None = None
    ) -> tuple[tuple[int, ...], float]:
        """``tour`` (every target once, the start first) after the descent, and its flight time.

        Never slower than ``tour``; ``before_s``: ``tour``'s flight time when the caller has it.
        """
        self.calls += 1
        field, n = self.field, self.field.n_targets
        before = tour_time_s(field, tour) if before_s is None else before_s
        if n < 4 or len(tour) != n or (deadline is not None and time.perf_counter() >= deadline):
            return tour, before
        if self._legs is None:
            self._legs = leg_costs(field, min(CANDIDATES, n - 1), DENSE_MAX_TARGETS)
        positions = np.asarray(field.target_position)[np.asarray(tour, dtype=np.int64)]
        out = descend(self._legs, positions.astype(np.int64), self.rng, deadline)
        best, best_s = tour, before
        polished = tuple(int(c) for c in np.asarray(field.targets)[out])
        if polished[0] == tour[0]:
            after = tour_time_s(field, polished)
            if after < best_s:
                best, best_s = polished, after
        if field.drone.motion != "paper" and self._turns is None:
            self._turns = TurnDescent.within(field, deadline)
        if self._turns is not None and (deadline is None or time.perf_counter() < deadline):
            start = np.asarray(field.target_position)[np.asarray(best, dtype=np.int64)]
            found = self._turns(start, deadline)
            turned = tuple(int(c) for c in np.asarray(field.targets)[found.order])
            after = tour_time_s(field, turned)
            if after < best_s:
                best, best_s = turned, after
                self.turn_moves += found.moves
        if best_s < before:
            self.kept += 1
        return best, best_s

    def info(self, before_s: float, after_s: float) -> dict[str, Any]:
        """What the polish did, for ``PlanResult.info["polish"]``."""
        return {
            "polish": "local-search",
            "rollouts_polished": self.calls,
            "faster": self.kept,
            "turn_moves": self.turn_moves,
            "best_rollout_s": before_s,
            "after_s": after_s,
        }


def warm_polish() -> None:
    """Load (or compile, the first time on a machine) the descent's kernels, once a process."""
    global _WARM
    if _WARM:
        return
    _WARM = True
    tiny = Field.rectangle(3, 4)
    PathPolish(tiny, 0)(tuple(int(c) for c in tiny.targets), None)
