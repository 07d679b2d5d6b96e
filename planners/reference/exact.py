"""``exact``: proven-optimal tours where the budget allows, the best tour found where not.

* Up to ``dp_max_targets`` targets (16 by default: 2^15 subsets x 15 ends, ~30 ms): Held-Karp
  dynamic programming, optimal by construction.
* Beyond: a good tour first (fast-tsp, a share of the budget, stopping once it converges; the
  whole budget above ``cp_sat_max_targets`` targets, where CP-SAT is not tried),
  which is proven optimal on the spot when it meets the MST lower bound (every open path is a
  spanning tree; true of every full rectangle from a corner). Otherwise OR-Tools CP-SAT with
  that tour as its hint: ``AddCircuit`` over the targets plus a dummy node that closes the open
  path (``d -> start`` costs 0, every other target ``-> d`` costs 0), integer leg costs
  ``round(t * scale)``. All ``n (n - 1)`` arcs while that is at most ``max_arcs``; beyond,
  each target's 10 nearest neighbours (both ways) plus the hint's arcs (CP-SAT can then
  prove a tour optimal only on that sparse graph, which is not reported as optimal).
* The time limit is a budget for the whole call. When it is too small for the next stage
  (Held-Karp's ``2^m m^2`` work, CP-SAT's model building, measured per arc), the tour found so
  far is returned (greedy when nothing else ran) with ``optimal=False`` and
  ``info["stopped"]`` saying why.

Under ``motion="stop-and-turn"`` the call goes to
:class:`~planners.reference.exact_motion.ExactMotionPlanner` (proven optimal up to 12 targets, the
best serpentine above, ``optimal=False``).

With a finite tank or battery (a mission of sorties) and up to ``mission_max_targets`` targets
(14: ~1 s), the optimal mission of :mod:`~planners.reference.exact_sorties` (every subset's best
sortie, then the best partition; either motion model). Above, the open path above split into sorties
by
:func:`planners.split` (``optimal=False``).

With ``objective="energy"`` (``planners.make("exact", objective="energy")``), a drone with a power
model and a tank or battery, at most ``mission_max_targets`` targets and at most
``energy_max_orders`` sortie orders to price, the least-energy mission of
:mod:`~planners.reference.exact_energy` (order and sorties jointly, proven); elsewhere (or when
its budget runs out) the time planner above wrapped by
:class:`planners.missions.EnergyObjective` (re-split and polished for energy, not proven).
``info["energy_path"]`` says which ran.

``info["optimal"]`` is True only when optimality is proven: Held-Karp, CP-SAT's OPTIMAL on the
full arc set (optimal for the rounded costs, so within ``info["rounding_bound_s"]`` of the
true optimum), or a tour that meets the MST bound.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import time
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from agri_gym.checks import check_int, check_seed, check_time_limit
from agri_gym.field import Field
from planners.base import Planner, PlanResult, Stopwatch
from planners.missions.energy_polish import EnergyObjective
from planners.missions.route_first import route_first_split_second
from planners.missions.splitting import check_objective
from planners.reference.common import (
    check_scale,
    default_limit,
    dense_budget_guard,
    greedy_order,
    mst_bound_s,
    params_of,
    path_cost,
    rounding_bound_s,
    search_setup,
    to_cells,
)
from planners.reference.exact_energy import energy_order_count, optimal_energy_mission
from planners.reference.exact_motion import ExactMotionPlanner
from planners.reference.exact_sorties import optimal_mission, optimal_mission_report
from planners.reference.fasttsp import fast_tsp_open_path
from planners.reference.held_karp import (
    held_karp,
    held_karp_estimate_s,
    meets_bound,
)

#: Held-Karp's seconds per unit of ``2^m m^2`` work (measured 3.8e-9 here; x2.5 for load).
DP_S_PER_OP = 1e-8
#: CP-SAT model building and hinting plus CP-SAT's own loading and presolve, which its time
#: limit does not cover, seconds per arc (35 + 26 us measured at 46,000 arcs on a loaded
#: machine).
CP_SAT_BUILD_S_PER_ARC = 7e-5
#: Neighbours per target in the sparse arc set (more made CP-SAT too slow to load).
SPARSE_NEIGHBOURS = 10
#: Reading the solution back, seconds per arc.
CP_SAT_READ_S_PER_ARC = 2e-6
#: Fraction of the budget the whole call aims at; the rest absorbs timer and OS jitter.
TARGET_FRACTION = 0.95


@dataclass(frozen=True)
class ExactPlanner:
    """Proven-optimal tours: Held-Karp, the MST bound, CP-SAT; the best found within the limit.

    Attributes:
        dp_max_targets: largest target count solved by Held-Karp (memory 2^(n-1) (n-1) floats).
        time_limit_s: default budget when ``plan`` gets none.
        scale: integer cost units per second for CP-SAT (10,000: 0.1 ms).
        num_workers: CP-SAT search workers; 1 keeps a seeded run reproducible.
        max_arcs: CP-SAT gets every arc up to this many, the nearest neighbours beyond.
        hint_share: fraction of the budget the fast-tsp hint may use when CP-SAT follows.
        cp_sat_max_targets: above this many targets CP-SAT is not tried (on a sparse circuit
            of 2,151 targets it never improved the hint in 10 s) and fast-tsp gets the budget.
        mission_max_targets: largest target count whose mission (finite tank or battery) is
            solved to optimality (``O(3^(n-1))`` partition; at most 16).
        objective: ``"time"`` (the mission time) or ``"energy"`` (the mission's Wh: the exact
            least-energy mission where it applies, else the time plan made to minimise energy).
        energy_max_orders: most sortie orders the exact energy mission may price (about 0.13 ms
            each on a busy core); above, ``objective="energy"`` takes the wrapper.
    """

    dp_max_targets: int = 16
    time_limit_s: float = 60.0
    scale: float = 10_000.0
    num_workers: int = 1
    max_arcs: int = 40_000
    hint_share: float = 0.25
    cp_sat_max_targets: int = 1_000
    mission_max_targets: int = 14
    objective: str = "time"
    energy_max_orders: int = 100_000
    name: str = field(default="exact", init=False)
    #: Missions (a finite tank or battery) are solved here, not by route first, split second.
    handles_limits = True
    #: Objectives planned natively (``planners.make`` passes them on instead of wrapping).
    native_objectives = ("time", "energy")

    def __post_init__(self) -> None:
        dp_max = check_int(self.dp_max_targets, "dp_max_targets", 1)
        if dp_max > 22:
            raise ValueError(
                f"dp_max_targets={dp_max} is too large for Held-Karp (2^{dp_max - 1} subsets "
                "would not fit in memory); use at most 22"
            )
        object.__setattr__(self, "dp_max_targets", dp_max)
        object.__setattr__(self, "time_limit_s", default_limit(self.time_limit_s))
        object.__setattr__(self, "scale", check_scale(self.scale))
        object.__setattr__(self, "num_workers", check_int(self.num_workers, "num_workers", 1))
        object.__setattr__(self, "max_arcs", check_int(self.max_arcs, "max_arcs", 1))
        mission_max = check_int(self.mission_max_targets, "mission_max_targets", 1)
        if mission_max > 16:
            raise ValueError(
                f"mission_max_targets={mission_max} is too large for the sortie partition "
                f"(3^{mission_max - 1} subset pairs); use at most 16"
            )
        object.__setattr__(self, "mission_max_targets", mission_max)
        object.__setattr__(self, "objective", check_objective(self.objective))
        object.__setattr__(
            self, "energy_max_orders", check_int(self.energy_max_orders, "energy_max_orders", 1)
        )
        object.__setattr__(
            self,
            "cp_sat_max_targets",
            check_int(self.cp_sat_max_targets, "cp_sat_max_targets", 1),
        )
        # CP-SAT's first import (0.4 s with pandas; seconds loaded) falls here, not in a
        # budget; without ortools, plan() raises where it needs CP-SAT.
        with contextlib.suppress(ImportError):
            import ortools.sat.python.cp_model  # noqa: F401
        share = self.hint_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 < share < 1:
            raise ValueError(f"hint_share must be a number in (0, 1), got {share!r}")

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """The optimal tour when it can be proven within the limit, else the best one found.

        With a finite tank or battery and at most ``mission_max_targets`` targets, the optimal
        mission (:func:`~planners.reference.exact_sorties.optimal_mission`); above, or when the
        budget runs out first, the open path of this planner split into sorties (not proven).
        With ``objective="energy"``, :meth:`_plan_energy`.
        """
        if self.objective == "energy":
            return self._plan_energy(field, seed=seed, time_limit_s=time_limit_s)
        if not isinstance(field, Field) or not field.drone.limited:
            return self._plan_path(field, seed=seed, time_limit_s=time_limit_s)
        limit = check_time_limit(time_limit_s, None) or self.time_limit_s
        check_seed(seed)
        watch = Stopwatch()
        reason = f"{field.n_targets} targets > mission_max_targets"
        if field.n_targets <= self.mission_max_targets:
            with watch.solver():
                found = optimal_mission_report(field, watch.started + 0.8 * limit)
            if found is not None:
                tour, proven = found
                info = {
                    "params": params_of(self),
                    "time_limit_s": limit,
                    "feasible": True,
                    "optimal": proven,
                    "method": "sortie subsets + partition DP",
                    "motion": field.drone.motion,
                    "limits": "native: every subset's best sortie, then the best partition",
                }
                return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)
            reason = "time limit reached before the mission DP finished"
        left = max(limit - watch.wall_s, 0.01)
        result = route_first_split_second(self._plan_path, field, seed=seed, time_limit_s=left)
        info = {**result.info, "optimal": False, "mission_fallback": reason}
        return PlanResult(
            result.tour, watch.wall_s, watch.solver_s + result.solver_time_s, self.name, info
        )

    def _energy_exact_blocker(self, field: Field) -> str | None:
        """Why the exact least-energy mission does not apply to ``field`` (``None``: it does)."""
        if not field.drone.limited:
            return "no tank or battery: one open path, planned for time"
        if field.n_targets > self.mission_max_targets:
            return f"{field.n_targets} targets > mission_max_targets"
        count = energy_order_count(field)
        if count > self.energy_max_orders:
            return f"{count} sortie orders > energy_max_orders"
        return None

    def _plan_energy(
        self, field: Field, *, seed: int | None, time_limit_s: float | None
    ) -> PlanResult:
        """The least-energy mission where it can be proven, else the wrapped time plan."""
        # a frozen dataclass's read-only name satisfies the protocol's at run time
        timed = cast(Planner, dataclasses.replace(self, objective="time"))
        if not isinstance(field, Field):
            return EnergyObjective(timed).plan(field, seed=seed, time_limit_s=time_limit_s)
        check_objective("energy", field)
        limit = check_time_limit(time_limit_s, None) or self.time_limit_s
        check_seed(seed)
        watch = Stopwatch()
        reason = self._energy_exact_blocker(field)
        if reason is None:
            with watch.solver():
                tour = optimal_energy_mission(field, watch.started + 0.7 * limit)
            if tour is not None:
                info: dict[str, Any] = {
                    "params": params_of(self),
                    "time_limit_s": limit,
                    "feasible": True,
                    "optimal": True,
                    "objective": "energy",
                    "energy_path": "exact: every feasible sortie order, then the best partition",
                    "sortie_orders": energy_order_count(field),
                    "motion": field.drone.motion,
                }
                # the time mission, as the wrapper reports it: its energy bounds this one's
                with watch.solver():
                    time_tour = optimal_mission(field, watch.started + 0.9 * limit)
                if time_tour is not None:
                    info["time_tour"] = time_tour
                return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)
            reason = "time limit reached before the exact energy mission finished"
        left = None if time_limit_s is None else max(limit - watch.wall_s, 0.01)
        result = EnergyObjective(timed).plan(field, seed=seed, time_limit_s=left)
        info = {**result.info, "optimal": False, "energy_path": f"wrapper ({reason})"}
        return PlanResult(
            result.tour, watch.wall_s, watch.solver_s + result.solver_time_s, self.name, info
        )

    @dense_budget_guard
    def _plan_path(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """The open path (no limits): proven optimal where the budget allows."""
        if isinstance(field, Field) and field.drone.motion != "paper":
            # A leg's cost then depends on its run: the DP over subset x last x run anchor
            # (serpentine-best above its size), never a distance tour passed off as optimal.
            motion_limit = self.time_limit_s if time_limit_s is None else time_limit_s
            inner = ExactMotionPlanner(time_limit_s=self.time_limit_s)
            result = inner.plan(field, seed=seed, time_limit_s=motion_limit)
            motion_info = {**result.info, "params": params_of(self)}
            return PlanResult(
                result.tour, result.wall_time_s, result.solver_time_s, self.name, motion_info
            )
        field, seed, limit, watch, times, start = search_setup(
            field, seed, time_limit_s, self.time_limit_s
        )
        n = times.shape[0]
        deadline = watch.started + TARGET_FRACTION * limit
        info: dict[str, Any] = {"params": params_of(self), "time_limit_s": limit}

        def done(order: list[int], **extra: Any) -> PlanResult:
            info.update(feasible=True, **extra)
            return PlanResult(to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info)

        if n <= self.dp_max_targets:
            if held_karp_estimate_s(n) <= deadline - time.perf_counter():
                with watch.solver():
                    order = held_karp(times, start)
                return done(order, optimal=True, method="held-karp")
            with watch.solver():
                order = greedy_order(times, start)
            return done(order, optimal=False, method="greedy", stopped="limit < held-karp")

        arcs = n * (n - 1) if n * (n - 1) <= self.max_arcs else None
        k = None
        if arcs is None:
            k = max(2, min(n - 1, SPARSE_NEIGHBOURS, self.max_arcs // n))
            arcs = n * (2 * k + 1)  # both directions, and the hint's arcs on top
        build_s = CP_SAT_BUILD_S_PER_ARC * arcs
        # The bound first: it costs ~0.5 s at 10,000 targets, which the hint must leave.
        bound = mst_bound_s(times)
        info["mst_bound_s"] = bound
        cp_sat_fits = n <= self.cp_sat_max_targets and build_s + 0.1 <= (1 - self.hint_share) * (
            deadline - time.perf_counter()
        )
        left = deadline - time.perf_counter()
        # fast-tsp keeps searching long after small fields converge (100,000 perturbations:
        # ~1 s at 25 targets), so its first run is capped by the field's size: enough to meet
        # the MST bound where a tour can (every full rectangle from a corner).
        first_s = min(self.hint_share * left, 0.1 + 1e-3 * n)
        with watch.solver():
            hint, hint_info = _hint(times, start, first_s)
        info["hint"] = hint_info
        hint_cost = path_cost(times, hint)
        if meets_bound(hint_cost, bound):
            return done(hint, optimal=True, method=f"{hint_info['method']} + mst-bound")
        left = deadline - time.perf_counter()
        if not cp_sat_fits:
            # No CP-SAT: the rest goes to a second, longer fast-tsp run (it takes no start
            # tour, so it searches from scratch); the better tour is kept.
            if left - 0.02 > first_s:
                with watch.solver():
                    again, again_info = _hint(times, start, left - 0.02)
                if path_cost(times, again) < hint_cost:
                    hint, hint_cost = again, path_cost(times, again)
                    info["hint"] = hint_info = again_info
                if meets_bound(hint_cost, bound):
                    return done(hint, optimal=True, method=f"{hint_info['method']} + mst-bound")
            why = (
                "n > cp_sat_max_targets" if n > self.cp_sat_max_targets else "limit < cp-sat model"
            )
            return done(hint, optimal=False, method=hint_info["method"], stopped=why)
        if build_s + 0.1 > left:
            return done(
                hint, optimal=False, method=hint_info["method"], stopped="limit < cp-sat model"
            )
        found, status = _cp_sat(
            times, start, hint, self.scale, deadline, seed, self.num_workers, k, watch
        )
        info.update(status)
        if found is not None and path_cost(times, found) < hint_cost:
            optimal = (status["cp_sat_optimal"] and k is None) or meets_bound(
                path_cost(times, found), bound
            )
            return done(found, optimal=optimal, method="cp-sat")
        # CP-SAT kept (or could not improve on) the hint: proven only if it proved the hint.
        optimal = bool(status["cp_sat_optimal"] and k is None and found is not None)
        return done(hint, optimal=optimal, method="cp-sat" if optimal else hint_info["method"])


def _hint(times: np.ndarray, start: int, budget_s: float) -> tuple[list[int], dict[str, Any]]:
    """A good first tour: fast-tsp within ``budget_s``, greedy when that is not installed."""
    try:
        order, detail = fast_tsp_open_path(
            times, start, max(budget_s, 0.001), stop_when_converged=True, threads=1
        )
        return order, {"method": "fast-tsp", "budget_s": budget_s, **detail}
    except ImportError as exc:
        return greedy_order(times, start), {"method": "greedy", "fast_tsp_missing": str(exc)}


def _arc_list(
    times: np.ndarray, start: int, hint: list[int], k: int | None
) -> list[tuple[int, int]]:
    """The arcs CP-SAT may use between targets (never into the start)."""
    n = times.shape[0]
    if k is None:
        return [(i, j) for i in range(n) for j in range(n) if i != j and j != start]
    # Sparse: each target's k nearest (both directions, since the matrix is symmetric), plus
    # the hint's own arcs so that the hint stays a solution.
    arcs: set[tuple[int, int]] = set(itertools.pairwise(hint))
    for i in range(n):
        row = times[i]
        near = np.argpartition(row, k)[: k + 1]
        for j in near.tolist():
            if j != i:
                arcs.add((i, j))
                arcs.add((j, i))
    return sorted((i, j) for i, j in arcs if j != start)


def _cp_sat(
    times: np.ndarray,
    start: int,
    hint: list[int],
    scale: float,
    deadline: float,
    seed: int | None,
    workers: int,
    k: int | None,
    watch: Stopwatch,
) -> tuple[list[int] | None, dict[str, Any]]:
    from ortools.sat.python import cp_model

    n = times.shape[0]
    dummy = n
    t0 = time.perf_counter()
    pairs = _arc_list(times, start, hint, k)
    model = cp_model.CpModel()
    lits = [model.new_bool_var("") for _ in pairs]
    ends = {j: model.new_bool_var("") for j in range(n) if j != start}
    arcs: list[tuple[int, int, Any]] = [
        (i, j, lit) for (i, j), lit in zip(pairs, lits, strict=True)
    ]
    arcs += [(j, dummy, lit) for j, lit in ends.items()]
    arcs.append((dummy, start, model.new_constant(1)))
    model.add_circuit(arcs)
    ii = np.fromiter((p[0] for p in pairs), dtype=np.int64, count=len(pairs))
    jj = np.fromiter((p[1] for p in pairs), dtype=np.int64, count=len(pairs))
    costs = np.rint(times[ii, jj] * scale).astype(np.int64).tolist()
    model.minimize(cp_model.LinearExpr.weighted_sum(lits, costs))
    hinted = set(itertools.pairwise(hint))
    for pair, lit in zip(pairs, lits, strict=True):
        model.add_hint(lit, pair in hinted)
    for j, lit in ends.items():
        model.add_hint(lit, j == hint[-1])
    build_s = time.perf_counter() - t0

    solver = cp_model.CpSolver()
    read_s = CP_SAT_READ_S_PER_ARC * len(pairs)
    solver.parameters.max_time_in_seconds = max(0.01, deadline - time.perf_counter() - read_s)
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = 0 if seed is None else seed % (2**31)
    with watch.solver():
        code = solver.solve(model)
    feasible = code in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    status: dict[str, Any] = {
        "status": solver.status_name(code),
        "cp_sat_optimal": code == cp_model.OPTIMAL,
        "arcs": len(pairs),
        "arc_set": "all" if k is None else f"{k} nearest + hint",
        "build_s": build_s,
        "bound_s": float(solver.best_objective_bound) / scale if feasible else None,
        "rounding_bound_s": rounding_bound_s(n, scale),
    }
    if not feasible:
        return None, status
    values = np.asarray(solver.response_proto.solution, dtype=np.int64)
    chosen = values[np.fromiter((lit.index for lit in lits), dtype=np.int64, count=len(lits))]
    succ = {pairs[a][0]: pairs[a][1] for a in np.flatnonzero(chosen).tolist()}
    order = [start]
    while len(order) < n:
        order.append(succ[order[-1]])
    return order, status
