"""The GA's clock inside pygad: a deadline checked in the loops pygad runs for us.

pygad checks nothing between two ``on_generation`` calls, and one generation of the paper's
plain mode (``operators="pygad"``) can take minutes: pygad's duplicate repair builds every
gene's whole candidate space for every child (``O(n^2)`` Python steps a child: 108 s for one
generation of 512 at 183 targets). The pygad subclass made by :func:`deadline_ga` checks the
clock each time pygad repairs a child or builds a gene's candidates, and the planner's
fitness checks it between tours, so a ``time_limit_s`` holds inside a generation too.

Running out of time raises :class:`planners.base.OutOfTime`, a ``BaseException`` so that pygad's
``except Exception`` blocks (which log a traceback and re-raise) let it through untouched;
the planner catches it around ``pygad.GA(...)`` and ``run()`` and keeps the best tour that its
fitness has seen.
"""

from __future__ import annotations

import time
from typing import Any

from planners.base import OutOfTime

__all__ = ["Deadline", "deadline_ga"]


class Deadline:
    """A ``time.perf_counter()`` deadline, or none.

    Args:
        at: the ``time.perf_counter()`` reading to stop at; ``None`` never stops.
    """

    def __init__(self, at: float | None) -> None:
        self.at = at
        self.hit = False

    def passed(self) -> bool:
        """Whether the deadline has passed (remembered in :attr:`hit`)."""
        if self.at is not None and time.perf_counter() >= self.at:
            self.hit = True
        return self.hit

    def check(self) -> None:
        """Raise :class:`OutOfTime` once the deadline has passed."""
        if self.passed():
            raise OutOfTime


def deadline_ga(pygad_ga: type, clock: Deadline) -> type:
    """A subclass of ``pygad_ga`` (``pygad.GA``) that checks ``clock`` in its long loops.

    The checks only read the clock: with no deadline (or one not reached) the run is pygad's
    own, draw for draw, so the same seed gives the same tour.
    """

    class DeadlineGA(pygad_ga):  # type: ignore[misc, valid-type]
        def solve_duplicate_genes(self, solution: Any, *args: Any, **kwargs: Any) -> Any:
            clock.check()
            return super().solve_duplicate_genes(solution, *args, **kwargs)

        def get_gene_space_values(self, *args: Any, **kwargs: Any) -> Any:
            clock.check()
            return super().get_gene_space_values(*args, **kwargs)

    return DeadlineGA
