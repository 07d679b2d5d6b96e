"""Kicks out of the turn-aware descent's local optima: an iterated descent for a budget left over.

:class:`~planners.search.TurnDescent` stops where no 2-opt or or-opt of up to seven targets
makes the path faster. :class:`TurnKicks` then changes the path where the descent cannot, and
descends again from there; each round prices only the moves near the change
(``TurnDescent(..., since=path)``), so a kick and its descent cost milliseconds to a few tenths
of a second where the first descent of a 2,068-target path took ten seconds. The result is kept
where it is faster, else the path stays as it was (an iterated local search that accepts only
improvements). A kick is one of two, drawn evenly:

* **a stretch moved whole**: :data:`SHORTEST_STRETCH` .. :data:`LONGEST_STRETCH` consecutive
  targets, longer than the descent's or-opt moves, taken out and put in after one of the nearest
  targets of their first, either way round;
* **a double bridge between neighbours**: ``A B C D -> A C B D``, cut after a target, after
  one of its nearest targets and anywhere between: a 3-opt move without a reversal, which no
  sequence of improving 2-opt moves has to reach.

Measured by an ad-hoc script from the descended greedy paths of the physics policy (the
realistic stop-and-turn fields of ``scripts/bench_rl_physics.py``, seeds 500 and 501, one
process, quiet machine): ten seconds of one kind or the other took 20x20 paths 2.9-5.4% and a
50x50 path 1.9-2.7% lower in flight time (docs/rl.md). Nothing here scores a tour.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planners.search.turn_descent import IntArray, TurnDescent

__all__ = [
    "FIRST_KICK_ROUND_S",
    "LONGEST_STRETCH",
    "SHORTEST_STRETCH",
    "TurnKicks",
    "TurnKicksResult",
    "fewest_targets",
]

#: The shortest stretch a kick moves whole: one more than the descent's longest or-opt segment.
SHORTEST_STRETCH = 8
#: The longest stretch a kick moves whole.
LONGEST_STRETCH = 20
#: Seconds expected of a round after the first kick, until one has been timed (measured here:
#: 20-40 ms on a 2,068-target path; doubled for a busier machine).
FIRST_KICK_ROUND_S = 0.08


def fewest_targets(shortest: int = SHORTEST_STRETCH) -> int:
    """The fewest targets a path needs for kicks whose stretches are ``shortest`` or longer."""
    return shortest + 3


@dataclass(frozen=True)
class TurnKicksResult:
    """The kicked descent's path.

    Attributes:
        order: target positions, the start first.
        seconds: its flight time as the sum of the motion terms, plus the ``end_s`` of its end.
        kicks: kicks descended; kept: those that made the path faster.
    """

    order: IntArray
    seconds: float
    kicks: int
    kept: int


class TurnKicks:
    """An iterated turn-aware descent: kick, descend near the change, keep it where faster.

    Args:
        descent: the descent of the field's paths (its motion terms price every move).
        shortest: the shortest stretch a kick moves whole (>= 2).
        longest: the longest (>= ``shortest``).
        stretch_share: the chance that a kick moves a stretch (else it is a double bridge).
    """

    def __init__(
        self,
        descent: TurnDescent,
        shortest: int = SHORTEST_STRETCH,
        longest: int = LONGEST_STRETCH,
        stretch_share: float = 0.5,
    ) -> None:
        if not isinstance(descent, TurnDescent):
            raise ValueError(f"descent must be a TurnDescent, got {type(descent).__name__}")
        for name, value in (("shortest", shortest), ("longest", longest)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 2:
                raise ValueError(f"{name} must be an int >= 2, got {value!r}")
        if longest < shortest:
            raise ValueError(f"longest ({longest}) must be at least shortest ({shortest})")
        share = float(stretch_share) if isinstance(stretch_share, numbers.Real) else -1.0
        if isinstance(stretch_share, bool) or not 0.0 <= share <= 1.0:
            raise ValueError(f"stretch_share must be a number in [0, 1], got {stretch_share!r}")
        self.stretch_share = share
        self.descent = descent
        self.shortest = shortest
        self.longest = longest

    def __call__(
        self,
        order: IntArray | list[int],
        deadline: float,
        rng: np.random.Generator,
        end_s: NDArray[np.float64] | None = None,
    ) -> TurnKicksResult:
        """Kick and descend ``order`` until ``deadline``; the fastest path seen.

        Args:
            order: target positions, the start first (best at a local optimum of the descent).
            deadline: a ``time.perf_counter()`` instant; no kick starts whose descent's round
                would end past it if it took as long as the longest so far.
            rng: the source of the kicks.
            end_s: seconds added where the path ends at each target (by position), such as a
                mission's flight home, which the descent does not see (it takes the path's end
                as free); ``None``: nothing. A kick is kept where the path's flight time plus
                this is lower.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        path = np.asarray(order, dtype=np.int64).copy()
        n = self.descent.field.n_targets
        if path.shape != (n,) or not np.array_equal(np.sort(path), np.arange(n)):
            raise ValueError(f"order must be a permutation of the {n} target positions")
        ends = np.zeros(n) if end_s is None else np.asarray(end_s, dtype=np.float64)
        if ends.shape != (n,) or not np.isfinite(ends).all():
            raise ValueError(f"end_s must hold {n} finite seconds, one per target position")
        total = self.descent.terms.total_s(path) + float(ends[path[-1]])
        kicks = kept = 0
        if n < fewest_targets(self.shortest):
            return TurnKicksResult(path, total, 0, 0)
        round_s = FIRST_KICK_ROUND_S
        while time.perf_counter() + round_s <= deadline:
            kicked = self._kick(path, rng)
            if kicked is None:
                continue
            found = self.descent(kicked, deadline, since=path, round_s=round_s)
            # the first estimate stands only until a kick's rounds have been timed
            timed = found.longest_round_s > 0
            round_s = max(round_s if kicks else 0.0, found.longest_round_s) if timed else round_s
            kicks += 1
            value = found.seconds + float(ends[found.order[-1]])
            if value < total - 1e-9:
                path, total, kept = found.order, value, kept + 1
        return TurnKicksResult(path, total, kicks, kept)

    def _kick(self, path: IntArray, rng: np.random.Generator) -> IntArray | None:
        """``path`` kicked once, or ``None`` where the draw changes nothing."""
        n = path.size
        neighbours = self.descent.neighbours
        where = np.empty(n, dtype=np.int64)
        where[path] = np.arange(n)
        if rng.random() < self.stretch_share:
            size = int(rng.integers(self.shortest, min(self.longest, n - 2) + 1))
            first = int(rng.integers(1, n - size + 1))
            after = int(where[neighbours[path[first], int(rng.integers(neighbours.shape[1]))]])
            if first - 1 <= after < first + size:
                return None  # inside the stretch, or where it already is
            stretch = path[first : first + size]
            if rng.random() < 0.5:
                stretch = stretch[::-1]
            rest = np.concatenate([path[:first], path[first + size :]])
            at = after if after < first else after - size
            return np.concatenate([rest[: at + 1], stretch, rest[at + 1 :]])
        p = int(rng.integers(n))
        q = int(where[neighbours[path[p], int(rng.integers(neighbours.shape[1]))]])
        a, b = min(p, q), max(p, q)
        if b - a < 3:
            return None
        m = int(rng.integers(a + 1, b))
        return np.concatenate(
            [path[: a + 1], path[m + 1 : b + 1], path[a + 1 : m + 1], path[b + 1 :]]
        )
