"""Serpentine with ``orientation="best"``: the boustrophedon that flies fastest on the field.

The industry's coverage pattern (QGroundControl Survey, DJI routes, Fields2Cover): long swaths,
few turns. Under stop-and-turn the choice of sweep direction matters (rows vs columns changes
the number of stops), and so does the way in from the start. The candidates:

* rows or columns;
* from the start's own line, the lines on the lower side first or the higher side first;
* along the start's own line, its lower part first or its higher part first;

each line flown from the end nearer to where the UAV is (as the ``serpentine`` reference
does). Candidates are scored with :func:`agri_gym.score_tour` under the field's own motion
model and the fastest is kept (choosing, not reporting: the benchmark re-scores it). Ties keep
the first candidate, and the first ones are the ``rows`` / ``columns`` tours of the reference
(nearer edge first), so under ``"paper"`` on a rectangle from a corner it is the paper's
serpentine.

Wire it into ``planners.reference.SerpentinePlanner``: add ``"best"`` to ``ORIENTATIONS`` and,
in ``plan``, ``tour, detail = serpentine_best(field)`` when ``orientation == "best"``
(``detail`` goes into ``info["candidate"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agri_gym.field import Field
from agri_gym.tour import score_tour, travel_time_matrix

__all__ = ["serpentine_best", "serpentine_best_tour", "serpentine_candidates"]


def _sweep(field: Field, columns: bool, low_lines_first: bool, low_side_first: bool) -> list[int]:
    """One boustrophedon: cells of target positions in order, start first."""
    n_lines, n_along = (field.cols, field.rows) if columns else (field.rows, field.cols)

    def cell(line: int, k: int) -> int:
        return k * field.cols + line if columns else line * field.cols + k

    pos = field.target_position
    times = travel_time_matrix(field)
    r0, c0 = divmod(field.start, field.cols)
    if columns:
        r0, c0 = c0, r0
    if low_lines_first:
        line_order = [*range(r0, -1, -1), *range(r0 + 1, n_lines)]
    else:
        line_order = [*range(r0, n_lines), *range(r0 - 1, -1, -1)]
    order = [field.start]
    current = field.start

    def nearer_first(seq: list[int]) -> list[int]:
        if seq and times[pos[current], pos[seq[-1]]] < times[pos[current], pos[seq[0]]]:
            return seq[::-1]
        return seq

    for line in line_order:
        ks = [k for k in range(n_along) if pos[cell(line, k)] >= 0 and cell(line, k) != field.start]
        if line == r0:
            low = [cell(line, k) for k in ks if k < c0][::-1]  # away from the start
            high = [cell(line, k) for k in ks if k > c0]
            first, rest = (low, high) if low_side_first else (high, low)
            seq = list(first)
            if seq:
                current = seq[-1]
            seq += nearer_first(rest)
        else:
            seq = nearer_first([cell(line, k) for k in ks])
        order += seq
        if seq:
            current = seq[-1]
    return order


def serpentine_candidates(field: Field) -> list[tuple[dict[str, Any], tuple[int, ...]]]:
    """Every candidate sweep as ``(description, tour)``, the reference's own first."""
    if not isinstance(field, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
    out: list[tuple[dict[str, Any], tuple[int, ...]]] = []
    seen: set[tuple[int, ...]] = set()
    for columns in (False, True):
        n_lines, n_along = (field.cols, field.rows) if columns else (field.rows, field.cols)
        r0, c0 = divmod(field.start, field.cols)
        if columns:
            r0, c0 = c0, r0
        # the reference's choice: toward the nearer edge / nearer end first
        near_lines = r0 <= n_lines - 1 - r0
        near_side = c0 <= n_along - 1 - c0
        for low_lines in (near_lines, not near_lines):
            for low_side in (near_side, not near_side):
                tour = tuple(int(c) for c in _sweep(field, columns, low_lines, low_side))
                if tour in seen:
                    continue
                seen.add(tour)
                detail = {
                    "orientation": "columns" if columns else "rows",
                    "lines_first": "low" if low_lines else "high",
                    "start_line_first": "low" if low_side else "high",
                }
                out.append((detail, tour))
    return out


def serpentine_best(field: Field) -> tuple[tuple[int, ...], dict[str, Any]]:
    """The fastest candidate under the field's motion model, and which one it is."""
    best: tuple[int, ...] | None = None
    best_detail: dict[str, Any] = {}
    best_time = np.inf
    candidates = serpentine_candidates(field)
    for detail, tour in candidates:
        score = score_tour(field, tour)
        if score.valid and score.flight_time_s < best_time:
            best, best_time, best_detail = tour, score.flight_time_s, detail
    if best is None:  # every sweep covers every reachable target once: cannot happen
        raise RuntimeError("no valid serpentine candidate")
    return best, {**best_detail, "candidates": len(candidates)}


def serpentine_best_tour(field: Field) -> tuple[int, ...]:
    """Just the tour of :func:`serpentine_best`."""
    return serpentine_best(field)[0]
