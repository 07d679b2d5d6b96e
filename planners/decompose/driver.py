"""The decomposition: blocks ordered by QUBOs, then windows revised by QUBOs.

Stage 1, blocks (construction). The targets are grouped into square tiles of ``tile`` x
``tile`` cells (a tile's targets that no unit step joins in separate groups), tiles into tiles
of tiles, and so on until one level has at most ``block_size`` groups. The top level is ordered
by one open-path QUBO from the start's group (pair cost: distance between the groups' centroids
and what joining them costs beyond a unit step; :mod:`planners.decompose.tiles`). Going down, each
ordered group gets an entry (the child nearest the previous group's exit) and an exit (its
child nearest the next group, not its entry), and all groups of a level are solved together in
one batched QUBO, each as an open path from its entry to its exit (the last one open-ended).
At the cell level the pair cost is the exact leg time.

Stage 2, windows (revision). Rounds of three kinds, in the order of ``schedule`` (default
``"r"``, region rounds only); a sub-path's new order is kept only if strictly cheaper, so the
tour never gets worse:

* ``w``, consecutive windows: the tour cut into windows of ``k`` consecutive positions
  separated by one fixed position, so every window has a fixed head and tail that no other
  window moves; all of a round in one batched call. The cut points shift by ``k // 3 + 1``
  every round; after a full cycle of shifts with no improvement ``k`` grows by
  ``window_step`` (up to ``max_window``).
* ``r``, region windows (:mod:`planners.decompose.regions`): the ``region`` cells nearest a
  defect (a leg longer than a unit step), wherever the tour flies them, with the stretches
  between them contracted to their two bonded ends, so that a stretch can be flown reversed:
  2-opt and deeper moves restricted to a region, as one open-path QUBO; on the local engine
  one call per window, batched with ``region_batch``.
* ``p``, two-segment windows (:mod:`planners.decompose.pairs`): two stretches that are
  neighbours in the field but far apart on the tour, the stretch between them contracted into
  one virtual item (flown as it is).

Why this design: every step is a small permutation QUBO of the paper's form (``k ** 2``
variables, at most ``region_items ** 2`` = 1,024 by default, far under Amplify AE's 8,192 free
limit), so the paper's solver does all the optimisation, and many sub-problems share one call
where that loses nothing (the construction's levels, consecutive windows: per-call overhead is
paid once per level or round; region windows are one call each on the local engine, whose
tempering loses improvements of windows batched together, see
:mod:`planners.decompose.regions`). Tiles follow the
grid, so the construction is already close (consecutive cells of a tile are neighbours); what
it loses is at the joins between tiles (parity defects: diagonal steps, jumps around
obstacles). Consecutive windows fix the defects that one stretch of the tour can fix alone;
region windows fix those that need the rows flown before and after, far apart on the tour
(measured numbers in docs/qubo_scale.md). ``polish="2opt"`` (or ``"local-search"``: 2-opt and
or-opt, and for missions the search over sorties of :mod:`planners.missions.sortie_search`) is the
labelled classical variant for comparison.

The path cost is generic: pair costs from :class:`~planners.decompose.subqubo.PathCost` and an
optional ``turn(a, b, c)`` over three consecutive cells; turn terms go to the QUBOs as degree-3
terms (:class:`~planners.decompose.solvers.AmplifySolver`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agri_gym.field import Field
from planners.decompose.pairs import pair_round
from planners.decompose.regions import region_round
from planners.decompose.run import DecompositionRun, IntArray
from planners.decompose.settings import (
    LOCAL_SEARCH_SHARE,
    POLISHES,
    DecomposeSettings,
    round_kind,
)
from planners.decompose.solvers import SubSolver, order_costs
from planners.decompose.subqubo import SubPath, TurnCost
from planners.decompose.tiles import construct
from planners.search.local_search import local_search, two_opt

__all__ = ["decompose", "window_rounds"]


def window_rounds(
    run: DecompositionRun, tour: IntArray, closed: bool = False
) -> tuple[IntArray, list[dict[str, Any]]]:
    """Stage 2: window rounds until the budget is spent; only improvements are kept.

    ``closed``: the tour's last position is its return to the start, which no window moves
    (it stays the tail of the window before it).
    """
    s = run.settings
    n = tour.size
    tour = tour.copy()
    rounds: list[dict[str, Any]] = []
    k = min(s.window, max(n - 1, 1))
    shift = 0
    idle = 0  # rounds in a row without an improvement
    while n >= 4:
        left = run.remaining()
        # A round's search adapts to what is left; its set-up and decoding do not, so stop
        # when they (as the last round measured them) would not fit with a minimal search.
        if left < 0.03 + 1.3 * run.overhead_s:
            break
        r0 = time.perf_counter()
        limit = min(s.round_s, max(0.03, left / 12))
        kind = round_kind(s, len(rounds), run.turn is None)
        if kind == "regions":
            tour, record = region_round(
                run,
                tour,
                s.region,
                s.region_items,
                limit,
                closed,
                batched=s.region_batch,
                window_s=s.region_s,
            )
            rounds.append({**record, "round_s": time.perf_counter() - r0})
            continue
        if kind == "pairs":
            if closed:
                # the pair round works on the open part, which holds every target once
                head, record = pair_round(run, tour[:-1], s.pair_segment, limit, fixed_end=True)
                tour = np.append(head, tour[-1])
            else:
                tour, record = pair_round(run, tour, s.pair_segment, limit)
            last_round_s = time.perf_counter() - r0
            rounds.append({**record, "round_s": last_round_s})
            continue
        # consecutive windows: built only for their own rounds
        stride = k + 1
        subs = []
        starts = []
        for p in range(1 + shift % stride, n, stride):
            items = tour[p : p + k]
            if items.size < 2 or (closed and p + k >= n):
                continue
            starts.append(p)
            subs.append(
                SubPath(
                    items.copy(),
                    head=int(tour[p - 1]),
                    tail=int(tour[p + k]) if p + k < n else -1,
                    before=int(tour[p - 2]) if p >= 2 else -1,
                    after=int(tour[p + k + 1]) if p + k + 1 < n else -1,
                    current=np.arange(items.size),
                )
            )
        if not subs:
            shift += k // 3 + 1
            idle += 1
            if idle > 3 * stride:
                break
            continue
        res = run.call(f"windows-k{k}", subs, run.cost.pairs, limit)
        gained = 0.0
        improved = 0
        for p, sp, o, c_new, bc in zip(
            starts, subs, res.orders, res.costs, res.extra["costs"], strict=True
        ):
            if o is None:
                continue
            if run.turn is None:
                c_old = float(order_costs(bc, np.arange(sp.size)[None, :])[0])
            else:
                c_old = float(run.path_cost(sp, np.arange(sp.size)[None, :])[0])
            if c_new < c_old - 1e-9:
                tour[p : p + sp.size] = sp.items[o]
                gained += c_old - c_new
                improved += 1
        last_round_s = time.perf_counter() - r0
        rounds.append(
            {
                "k": k,
                "windows": len(subs),
                "improved": improved,
                "gain_s": gained,
                "round_s": last_round_s,
            }
        )
        idle = 0 if improved else idle + 1
        shift += k // 3 + 1
        if idle >= 3 and k < min(s.max_window, n - 1):
            k = min(k + s.window_step, s.max_window, n - 1)
            idle = 0
    return tour, rounds


def decompose(
    field: Field,
    solver: SubSolver,
    *,
    time_limit_s: float,
    seed: int = 0,
    turn: TurnCost | None = None,
    settings: DecomposeSettings | None = None,
    closed: bool = False,
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """Plan a tour of ``field`` by the decomposition; returns (tour of cells, info).

    ``time_limit_s`` is the wall-clock budget of the whole call. ``closed``: plan a loop that
    flies back to the start (a sortie); the tour returned leaves the return out, and its costs
    in ``info`` include it.
    """
    s = settings or DecomposeSettings()
    if s.polish not in POLISHES:
        raise ValueError(f"polish must be one of {POLISHES}, got {s.polish!r}")
    run = DecompositionRun(field, solver, float(time_limit_s), int(seed), turn, s)
    t_c = time.perf_counter()
    tour = construct(run, closed)
    returns = closed and tour.size > 1
    if returns:
        # the return is the tour's last position, never moved: the windows next to it
        # optimise the leg home as a tail
        tour = np.append(tour, tour[0])
    construct_s = time.perf_counter() - t_c
    built = run.cost.path(tour)
    searches = s.polish == "local-search" and not closed and turn is None
    if searches:
        # the windows stop early so that the search has its share inside the budget
        end = run.deadline
        run.deadline = time.perf_counter() + (1.0 - LOCAL_SEARCH_SHARE) * run.remaining()
    tour, rounds = window_rounds(run, tour, returns)
    if searches:
        run.deadline = end
    polish_gain = 0.0
    if (s.polish == "2opt" and not closed) or searches:
        before = run.cost.path(tour)
        if searches:
            tour = local_search(run.cost, tour, run.deadline, seed=run.seed())
        else:
            tour = two_opt(run.cost, tour, run.deadline)
        polish_gain = before - run.cost.path(tour)
    wall = time.perf_counter() - run.t0
    final_cost = run.cost.path(tour)
    if returns:
        tour = tour[:-1]
    cells = tuple(int(c) for c in np.asarray(field.targets)[tour])
    info = {
        "solver": solver.name,
        "subproblems": run.stats.as_dict(wall),
        "construct_s": construct_s,
        "construct_cost_s": built,
        "final_cost_s": final_cost,
        "closed": closed,
        "window_rounds": len(rounds),
        "window_improved": int(sum(r["improved"] for r in rounds)),
        "window_gain_s": float(sum(r["gain_s"] for r in rounds)),
        "rounds": rounds[-20:],
        "exact_legs": run.cost.exact_legs,
        "settings": s.as_dict(),
    }
    if s.polish:
        info["polish_gain_s"] = polish_gain
    return cells, info
