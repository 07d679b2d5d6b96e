"""Reference planners: the operator's serpentine, greedy nearest neighbour, exact, and LKH.

They give every benchmark row its gap. All of them optimise (if at all) against
:func:`agri_gym.travel_time_matrix`, the one scorer's legs, and never report a flight time.

* ``serpentine``: a boustrophedon sweep, what an operator would fly. Optimal on a full
  rectangle started from a corner ((n - 1) unit legs); elsewhere rows in order, skipping
  non-targets, so it is always a valid tour.
* ``greedy``: nearest neighbour from the start (ties to the lowest target index).
* ``exact``: Held-Karp dynamic programming up to ``dp_max_targets`` targets (16 by default:
  2^15 subsets x 15 ends), OR-Tools CP-SAT beyond (``AddCircuit`` over the targets plus a
  dummy node that closes the open path, integer-scaled leg times, the greedy tour as a hint),
  with a time limit. ``info["optimal"]`` says whether optimality was proven.
* ``lkh``: LKH (via elkai) on the same dummy-node closure, OR-Tools routing (guided local
  search) as the fallback when elkai is missing or fails.

Integer scaling (CP-SAT, LKH and OR-Tools routing need integer arc costs): a leg of ``t``
seconds costs ``round(t * scale)``; ``scale`` is 10_000 (0.1 ms) for CP-SAT and 1_000 (1 ms)
for LKH (LKH multiplies costs by its PRECISION = 100 internally and works in 32-bit ints, so
1 ms keeps fields of several thousand targets in range). A tour optimal for
the rounded costs is within ``(n - 1) / scale`` seconds of the true optimum (each leg is off by
at most ``0.5 / scale``, on both tours), reported as ``info["rounding_bound_s"]``.

Open path as a closed tour: add a dummy node ``d``. CP-SAT (directed): the arc ``d -> start``
costs 0, every other target ``-> d`` costs 0, no other arc touches ``d``; each Hamiltonian
circuit is then exactly one open path from the start plus the two dummy arcs. LKH (symmetric):
``d - start`` costs 0 and ``d - j`` costs a constant ``M`` larger than some open path (the
greedy one); ``d`` has two neighbours, so an optimal tour pays ``M`` exactly once and puts the
start next to ``d``.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agri_gym.field import Field
from agri_gym.tour import travel_time_matrix
from planners.base import PlanResult, Stopwatch, check_seed, check_time_limit

__all__ = [
    "ExactPlanner",
    "GreedyPlanner",
    "LKHPlanner",
    "SerpentinePlanner",
    "greedy_order",
    "held_karp",
]

ORIENTATIONS = ("rows", "columns", "auto")
LKH_METHODS = ("elkai", "ortools")


def _check_field(field: object) -> Field:
    if not isinstance(field, Field):
        raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
    return field


def _check_int(value: object, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_scale(value: object) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value < 1
    ):
        raise ValueError(f"scale must be a finite number >= 1 (units per second), got {value!r}")
    return float(value)


def _search_setup(
    field: object, seed: object, time_limit_s: object, default_limit_s: float
) -> tuple[Field, int | None, float, Stopwatch, np.ndarray, int]:
    """Validated inputs, a started stopwatch, the travel times and the start's position."""
    checked = _check_field(field)
    limit = check_time_limit(time_limit_s, None) or default_limit_s
    watch = Stopwatch()
    start = int(checked.target_position[checked.start])
    return checked, check_seed(seed), limit, watch, travel_time_matrix(checked), start


def _default_limit(value: object) -> float:
    limit = check_time_limit(value, None)
    if limit is None:
        raise ValueError("time_limit_s (the default budget) must be a positive number of seconds")
    return limit


def _to_cells(field: Field, order: list[int] | np.ndarray) -> tuple[int, ...]:
    """Target positions (indices into ``field.targets``) -> a tour of cell indices."""
    return tuple(int(field.targets[k]) for k in order)


def _cost(times: np.ndarray, order: list[int] | np.ndarray) -> float:
    idx = np.asarray(order, dtype=np.int64)
    return float(times[idx[:-1], idx[1:]].sum()) if idx.size > 1 else 0.0


def _params(planner: Any) -> dict[str, Any]:
    out = asdict(planner)
    out.pop("name")
    return out


# ---------------------------------------------------------------------------------- serpentine
def _serpentine_order(field: Field, columns: bool) -> list[int]:
    """Target cells in boustrophedon order; ``columns`` sweeps columns instead of rows."""
    rows, cols = (field.cols, field.rows) if columns else (field.rows, field.cols)

    def cell(line: int, k: int) -> int:
        return k * field.cols + line if columns else line * field.cols + k

    pos = field.target_position
    times = travel_time_matrix(field)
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
            if tail and times[pos[current], pos[tail[-1]]] < times[pos[current], pos[tail[0]]]:
                tail.reverse()
            seq += tail
        else:
            seq = [cell(line, k) for k in ks]
            if seq and times[pos[current], pos[seq[-1]]] < times[pos[current], pos[seq[0]]]:
                seq.reverse()
        order += seq
        if seq:
            current = seq[-1]
    return [int(pos[c]) for c in order]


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
        field = _check_field(field)
        check_seed(seed)
        check_time_limit(time_limit_s, None)
        watch = Stopwatch()
        with watch.solver():
            if self.orientation == "auto":
                times = travel_time_matrix(field)
                options = [_serpentine_order(field, columns=c) for c in (False, True)]
                order = min(options, key=lambda o: _cost(times, o))
            else:
                order = _serpentine_order(field, columns=self.orientation == "columns")
        info = {"feasible": True, "params": _params(self)}
        return PlanResult(_to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info)


# -------------------------------------------------------------------------------------- greedy
def greedy_order(times: np.ndarray, start: int) -> list[int]:
    """Nearest neighbour from ``start`` over a travel-time matrix (ties: lowest index)."""
    n = times.shape[0]
    visited = np.zeros(n, dtype=bool)
    order = [start]
    visited[start] = True
    for _ in range(n - 1):
        row = np.where(visited, np.inf, times[order[-1]])
        nxt = int(np.argmin(row))
        order.append(nxt)
        visited[nxt] = True
    return order


@dataclass(frozen=True)
class GreedyPlanner:
    """Greedy nearest neighbour on the travel-time matrix."""

    name: str = field(default="greedy", init=False)

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Always fly to the nearest unvisited target; deterministic, seed and limit unused."""
        field = _check_field(field)
        check_seed(seed)
        check_time_limit(time_limit_s, None)
        watch = Stopwatch()
        times = travel_time_matrix(field)
        with watch.solver():
            order = greedy_order(times, int(field.target_position[field.start]))
        info = {"feasible": True, "params": _params(self)}
        return PlanResult(_to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info)


# --------------------------------------------------------------------------------------- exact
def held_karp(times: np.ndarray, start: int) -> list[int]:
    """The optimal open path from ``start`` through every node (Held-Karp, O(2^m m^2))."""
    n = times.shape[0]
    others = np.array([k for k in range(n) if k != start], dtype=np.int64)
    m = others.size
    if m == 0:
        return [start]
    sub = times[np.ix_(others, others)]
    full = 1 << m
    dp = np.full((full, m), np.inf)
    parent = np.full((full, m), -1, dtype=np.int8 if m < 127 else np.int16)
    singles = 1 << np.arange(m)
    dp[singles, np.arange(m)] = times[start, others]
    masks = np.arange(full)
    popcount = np.zeros(full, dtype=np.int64)
    for b in range(m):
        popcount += (masks >> b) & 1
    for size in range(2, m + 1):
        layer = masks[popcount == size]
        for j in range(m):
            sel = layer[(layer >> j) & 1 == 1]
            prev = sel ^ (1 << j)
            cand = dp[prev] + sub[:, j][None, :]
            best = np.argmin(cand, axis=1)
            dp[sel, j] = cand[np.arange(sel.size), best]
            parent[sel, j] = best
    mask = full - 1
    j = int(np.argmin(dp[mask]))
    rev = []
    while j >= 0:
        rev.append(j)
        p = int(parent[mask, j])
        mask ^= 1 << j
        j = p
    return [start, *(int(others[k]) for k in reversed(rev))]


@dataclass(frozen=True)
class ExactPlanner:
    """Proven-optimal tours: Held-Karp up to ``dp_max_targets`` targets, CP-SAT beyond.

    Attributes:
        dp_max_targets: largest target count solved by Held-Karp (memory 2^(n-1) (n-1) floats).
        time_limit_s: CP-SAT's default budget when ``plan`` gets none.
        scale: integer cost units per second for CP-SAT (see the module docstring).
        num_workers: CP-SAT search workers; 1 keeps a seeded run reproducible.
    """

    dp_max_targets: int = 16
    time_limit_s: float = 60.0
    scale: float = 10_000.0
    num_workers: int = 1
    name: str = field(default="exact", init=False)

    def __post_init__(self) -> None:
        dp_max = _check_int(self.dp_max_targets, "dp_max_targets", 1)
        if dp_max > 22:
            raise ValueError(
                f"dp_max_targets={dp_max} is too large for Held-Karp (2^{dp_max - 1} subsets "
                "would not fit in memory); use at most 22"
            )
        object.__setattr__(self, "dp_max_targets", dp_max)
        object.__setattr__(self, "time_limit_s", _default_limit(self.time_limit_s))
        object.__setattr__(self, "scale", _check_scale(self.scale))
        object.__setattr__(self, "num_workers", _check_int(self.num_workers, "num_workers", 1))

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Solve to proven optimality (or the best tour found within the CP-SAT time limit)."""
        field, seed, limit, watch, times, start = _search_setup(
            field, seed, time_limit_s, self.time_limit_s
        )
        info: dict[str, Any] = {"params": _params(self)}
        if field.n_targets <= self.dp_max_targets:
            with watch.solver():
                order = held_karp(times, start)
            info.update(feasible=True, optimal=True, method="held-karp")
            return PlanResult(
                _to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info
            )
        found, status = _cp_sat(times, start, self.scale, limit, seed, self.num_workers, watch)
        info.update(status)
        info["method"] = "cp-sat"
        tour = () if found is None else _to_cells(field, found)
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)


def _cp_sat(
    times: np.ndarray,
    start: int,
    scale: float,
    limit: float,
    seed: int | None,
    workers: int,
    watch: Stopwatch,
) -> tuple[list[int] | None, dict[str, Any]]:
    from ortools.sat.python import cp_model

    n = times.shape[0]
    cost = np.rint(times * scale).astype(np.int64)
    dummy = n
    model = cp_model.CpModel()
    arcs: list[tuple[int, int, Any]] = []
    lits: dict[tuple[int, int], Any] = {}
    for i in range(n):
        for j in range(n):
            if i != j and j != start:
                lits[i, j] = model.new_bool_var(f"x{i}_{j}")
                arcs.append((i, j, lits[i, j]))
    for j in range(n):
        if j != start:
            lits[j, dummy] = model.new_bool_var(f"end{j}")
            arcs.append((j, dummy, lits[j, dummy]))
    back = model.new_constant(1)
    arcs.append((dummy, start, back))
    model.add_circuit(arcs)
    model.minimize(sum(int(cost[i, j]) * lit for (i, j), lit in lits.items() if j != dummy))
    hint = greedy_order(times, start)
    hinted = set(itertools.pairwise(hint))
    for (i, j), lit in lits.items():
        model.add_hint(lit, (i, j) in hinted or (j == dummy and i == hint[-1]))

    solver = cp_model.CpSolver()
    # Model building counts against the budget too: the limit is on the whole plan() call.
    solver.parameters.max_time_in_seconds = max(0.01, 0.95 * limit - watch.wall_s)
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = 0 if seed is None else seed % (2**31)
    with watch.solver():
        code = solver.solve(model)
    feasible = code in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    status: dict[str, Any] = {
        "feasible": feasible,
        "optimal": code == cp_model.OPTIMAL,
        "status": solver.status_name(code),
        "bound_s": float(solver.best_objective_bound) / scale if feasible else None,
        "rounding_bound_s": (n - 1) / scale,
    }
    if not feasible:
        return None, status
    succ = {i: j for (i, j), lit in lits.items() if solver.boolean_value(lit)}
    order = [start]
    while len(order) < n:
        order.append(succ[order[-1]])
    return order, status


# ----------------------------------------------------------------------------------------- lkh
@dataclass(frozen=True)
class LKHPlanner:
    """LKH (elkai) with an open end; OR-Tools routing when elkai is missing or fails.

    Attributes:
        method: ``"elkai"`` (falls back to OR-Tools on failure) or ``"ortools"``.
        runs: at most this many LKH runs (seeds seed+1, seed+2, ...), stopping early at a
            tour that meets the MST bound (then optimal); the best is kept.
        scale: integer cost units per second (see the module docstring).
        time_limit_s: default budget; LKH's own TIME_LIMIT and OR-Tools' search limit.
    """

    method: str = "elkai"
    runs: int = 10
    scale: float = 1_000.0
    time_limit_s: float = 10.0
    name: str = field(default="lkh", init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in LKH_METHODS:
            raise ValueError(
                f"unknown method {self.method!r}; choose one of {', '.join(LKH_METHODS)}"
            )
        object.__setattr__(self, "runs", _check_int(self.runs, "runs", 1))
        object.__setattr__(self, "scale", _check_scale(self.scale))
        object.__setattr__(self, "time_limit_s", _default_limit(self.time_limit_s))

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Solve with LKH (seeded) or OR-Tools routing."""
        field, seed, limit, watch, times, start = _search_setup(
            field, seed, time_limit_s, self.time_limit_s
        )
        n = times.shape[0]
        info: dict[str, Any] = {"params": _params(self), "rounding_bound_s": (n - 1) / self.scale}
        if n <= 3:
            # LKH needs 3+ nodes with the dummy and gains nothing this small: solve exactly.
            with watch.solver():
                small = held_karp(times, start)
            info.update(feasible=True, method="held-karp")
            return PlanResult(
                _to_cells(field, small), watch.wall_s, watch.solver_s, self.name, info
            )
        order: list[int] | None = None
        if self.method == "elkai":
            try:
                with watch.solver():
                    order = _elkai_open_path(times, start, self.scale, self.runs, seed, limit)
                info["method"] = "elkai"
            except (ImportError, RuntimeError, ValueError, OSError) as exc:
                info["fallback_reason"] = f"elkai failed: {exc}"
        if order is None:
            with watch.solver():
                order = _ortools_open_path(times, start, self.scale, limit - watch.wall_s)
            info["method"] = "ortools"
        info["feasible"] = order is not None
        if order is None:
            return PlanResult((), watch.wall_s, watch.solver_s, self.name, info)
        return PlanResult(_to_cells(field, order), watch.wall_s, watch.solver_s, self.name, info)


def _elkai_open_path(
    times: np.ndarray, start: int, scale: float, runs: int, seed: int | None, limit: float
) -> list[int]:
    from elkai import _elkai

    n = times.shape[0]
    cost = np.rint(times * scale).astype(np.int64)
    # M only has to beat any open path (then a tour with the dummy away from the start pays
    # 2M > M + any path): the greedy path will do, and keeps LKH's PRECISION * cost in int32.
    greedy = greedy_order(times, start)
    big = int(cost[greedy[:-1], greedy[1:]].sum()) + 1
    dist = np.zeros((n + 1, n + 1), dtype=np.int64)
    dist[:n, :n] = cost
    dist[n, :n] = big
    dist[:n, n] = big
    dist[n, start] = dist[start, n] = 0
    problem = (
        f"TYPE : TSP\nDIMENSION : {n + 1}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
        "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"
        + "".join(" ".join(map(str, row)) + "\n" for row in dist.tolist())
    )
    from scipy.sparse.csgraph import minimum_spanning_tree

    # A tour meeting the MST bound of the rounded costs is optimal (an open path is a spanning
    # tree), so the runs stop there. LKH's own OPTIMUM parameter made it slower and worse here.
    bound = int(minimum_spanning_tree(cost).sum())
    base_seed = 1 if seed is None else seed % (2**31 - 1 - runs) + 1
    t0 = time.perf_counter()
    best: list[int] | None = None
    best_cost = math.inf
    for run in range(runs):
        elapsed = time.perf_counter() - t0
        if best is not None and elapsed * (run + 1) / run > 0.9 * limit:
            break  # another run of the average length would overrun the budget
        # One LKH run per call (the public DistanceMatrix API has no seed or time limit).
        params = (
            f"RUNS = 1\nSEED = {base_seed + run}\n"
            f"TIME_LIMIT = {max(0.01, 0.9 * limit - elapsed):.3f}\nPROBLEM_FILE = :stdin:\n"
        )
        cycle = _elkai_cycle(_elkai.solve_problem(params, problem), n, start)
        c = int(cost[cycle[:-1], cycle[1:]].sum())
        if c < best_cost:
            best, best_cost = cycle, c
        if best_cost <= bound:
            break
    if best is None:
        raise RuntimeError("LKH returned no tour")
    return best


def _elkai_cycle(raw: list[int], n: int, start: int) -> list[int]:
    """LKH's closed tour over the targets plus the dummy ``n`` -> the open path from start."""
    cycle = [k - 1 for k in raw]
    if sorted(cycle) != list(range(n + 1)):
        raise RuntimeError(f"LKH returned a malformed tour of {len(cycle)} nodes")
    d = cycle.index(n)
    cycle = cycle[d + 1 :] + cycle[:d]  # the open path, dummy removed
    if cycle[-1] == start:
        cycle.reverse()
    if cycle[0] != start:
        raise RuntimeError("LKH did not put the start next to the dummy node")
    return cycle


def _ortools_open_path(
    times: np.ndarray, start: int, scale: float, budget_s: float
) -> list[int] | None:
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = times.shape[0]
    cost = np.rint(times * scale).astype(np.int64)
    dummy = n
    manager = pywrapcp.RoutingIndexManager(n + 1, 1, [start], [dummy])
    routing = pywrapcp.RoutingModel(manager)

    def arc(i_idx: int, j_idx: int) -> int:
        i, j = manager.IndexToNode(i_idx), manager.IndexToNode(j_idx)
        return 0 if j == dummy or i == dummy else int(cost[i, j])

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(arc))
    search = pywrapcp.DefaultRoutingSearchParameters()
    search.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    search.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    search.time_limit.FromMilliseconds(max(10, int(900 * budget_s)))
    solution = routing.SolveWithParameters(search)
    if solution is None:
        return None
    order = []
    index = routing.Start(0)
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return order
