"""The operator's serpentine and greedy nearest neighbour: instant, deterministic references.

Neither searches, so neither needs its time limit: the serpentine is one pass over the rows
(milliseconds at 100x100; it asks for single legs, never the whole travel-time matrix),
greedy one pass over exact candidate lists of the 16 nearest targets, with a row of legs when
they are all visited (about a second at 10,000 targets; no dense matrix).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from agri_gym.field import Field
from agri_gym.tour import leg_time_s
from planners.base import PlanResult, Stopwatch, check_seed, check_time_limit
from planners.reference._common import check_field, greedy_order_sparse, params_of, to_cells

ORIENTATIONS = ("rows", "columns", "auto")


def _serpentine_cells(field: Field, columns: bool) -> list[int]:
    """Target cells in boustrophedon order; ``columns`` sweeps columns instead of rows."""
    rows, cols = (field.cols, field.rows) if columns else (field.rows, field.cols)

    def cell(line: int, k: int) -> int:
        return k * field.cols + line if columns else line * field.cols + k

    def t(a: int, b: int) -> float:
        return leg_time_s(field, a, b)

    pos = field.target_position
    r0, c0 = divmod(field.start, field.cols)
    if columns:
        r0, c0 = c0, r0
    # Toward the nearer edge first, then the other side: one long jump back instead of
    # sweeping the far side and crossing the whole field to come back.
    if r0 <= rows - 1 - r0:
        line_order = [*range(r0, -1, -1), *range(r0 + 1, rows)]
    else:
        line_order = [*range(r0, rows), *range(r0 - 1, -1, -1)]
    order = [field.start]
    current = field.start
    for line in line_order:
        ks = [k for k in range(cols) if pos[cell(line, k)] >= 0 and cell(line, k) != field.start]
        if line == r0:
            # The start's own line: out to its nearer end, then the rest from the near side.
            if c0 <= cols - 1 - c0:
                first = [k for k in ks if k < c0][::-1]
                rest = [k for k in ks if k > c0]
            else:
                first = [k for k in ks if k > c0]
                rest = [k for k in ks if k < c0][::-1]
            seq = [cell(line, k) for k in first]
            tail = [cell(line, k) for k in rest]
            if seq:
                current = seq[-1]
            if tail and t(current, tail[-1]) < t(current, tail[0]):
                tail.reverse()
            seq += tail
        else:
            seq = [cell(line, k) for k in ks]
            if seq and t(current, seq[-1]) < t(current, seq[0]):
                seq.reverse()
        order += seq
        if seq:
            current = seq[-1]
    return order


@dataclass(frozen=True)
class SerpentinePlanner:
    """The operator's boustrophedon sweep (``orientation``: rows, columns or the better one)."""

    orientation: str = "rows"
    name: str = field(default="serpentine", init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.orientation, str) or self.orientation not in ORIENTATIONS:
            raise ValueError(
                f"unknown orientation {self.orientation!r}; choose one of {', '.join(ORIENTATIONS)}"
            )

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Sweep the field; deterministic and instant, so seed and time limit are unused."""
        field = check_field(field)
        check_seed(seed)
        check_time_limit(time_limit_s, None)
        watch = Stopwatch()
        with watch.solver():
            if self.orientation == "auto":
                options = [_serpentine_cells(field, columns=c) for c in (False, True)]
                tour = min(
                    options,
                    key=lambda o: sum(leg_time_s(field, a, b) for a, b in itertools.pairwise(o)),
                )
            else:
                tour = _serpentine_cells(field, columns=self.orientation == "columns")
        info = {"feasible": True, "params": params_of(self)}
        return PlanResult(tuple(tour), watch.wall_s, watch.solver_s, self.name, info)


@dataclass(frozen=True)
class GreedyPlanner:
    """Greedy nearest neighbour (candidate lists; no dense matrix at any size)."""

    name: str = field(default="greedy", init=False)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Always fly to the nearest unvisited target; deterministic, seed and limit unused."""
        field = check_field(field)
        check_seed(seed)
        check_time_limit(time_limit_s, None)
        watch = Stopwatch()
        with watch.solver():
            order = greedy_order_sparse(field, int(field.target_position[field.start]))
        info = {"feasible": True, "params": params_of(self)}
        return PlanResult(to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info)
