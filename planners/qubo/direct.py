"""The paper's QUBO solved whole: build it, call the client, decode the best feasible sample.

Two ways to the same QUBO: the Amplify model through ``amplify.solve`` (any Amplify client,
Fixstars AE included), or, with the local engine, the formulation's own arrays handed to the
engine straight (``fast_path``: the search and the QUBO are the same, only Amplify's model
conversion, seconds at 10x10, is skipped). ``plan(time_limit_s=X)`` is a budget for the whole
call: the solver gets what is left after the build, less an estimate of the conversion.
"""

from __future__ import annotations

import math
import time
from datetime import timedelta
from typing import TYPE_CHECKING, Any

from agri_gym.field import Field
from planners.base import PlanResult, Stopwatch
from planners.engine import first_distinct
from planners.qubo.formulation import QuboFormulation, build_formulation, select_tour

if TYPE_CHECKING:
    import amplify

    from planners.qubo.planner import QuboPlanner

__all__ = [
    "CONVERSION_S_PER_TERM",
    "AmplifyCloudError",
    "execution_time_s",
    "plan_direct",
    "solver_share",
]

#: Seconds per QUBO term that Amplify's model conversion and the client's own conversion take
#: around the search (measured here with the local engine: 6x6 ~0.1 s, irregular 8x8 ~0.5 s).
CONVERSION_S_PER_TERM = 2.5e-6


class AmplifyCloudError(RuntimeError):
    """The Amplify cloud (AE) could not be reached or refused the request."""


def solver_share(budget_s: float, spent_s: float, form: QuboFormulation) -> float:
    """The solver's time limit inside a wall-clock budget for the whole ``plan()``."""
    m = form.size
    reserve = 0.005 + CONVERSION_S_PER_TERM * (2 * m * m * (m - 1) + m * m)
    # Never below a tenth of the budget: a search of zero length returns nothing useful.
    return max(0.1 * budget_s, budget_s - spent_s - reserve)


def _seconds(value: object) -> float:
    return value.total_seconds() if isinstance(value, timedelta) else math.nan


def execution_time_s(result: amplify.Result, fallback_s: float) -> float:
    """The solver's own execution time, or the solve call's duration if it reports none."""
    value = getattr(result, "execution_time", None)
    if isinstance(value, timedelta):
        seconds = value.total_seconds()
        if seconds > 0:
            return seconds
    return fallback_s


def plan_direct(
    planner: QuboPlanner,
    field: Field,
    seed: int | None,
    limit: float,
    budgeted: bool,
    backend: str,
    watch: Stopwatch,
) -> PlanResult:
    """The paper's distance QUBO of ``field``, solved whole by ``planner``'s client.

    ``limit`` is the solver's time limit L, or the whole call's budget when ``budgeted``.
    """
    direct = backend == "local" and planner.fast_path
    form = build_formulation(
        field, planner.penalty, max_targets=planner.max_targets, build_model=not direct
    )
    params = planner.params(backend, form.penalty, limit, seed)
    params["fast_path"] = direct
    base_info: dict[str, Any] = {
        "params": params,
        "num_variables": form.num_variables,
        "build_time_s": form.build_time_s,
        "method": "direct",
    }
    if form.size == 0:
        return PlanResult(
            (field.start,),
            watch.wall_s,
            0.0,
            planner.name,
            {**base_info, "feasible": True, "repaired": False},
        )
    if direct:
        return _solve_on_engine(planner, form, watch, limit, budgeted, seed, params, base_info)
    # amplify is the optional qubo extra
    import amplify

    solver_limit = solver_share(limit, watch.wall_s, form) if budgeted else limit
    params["solver_time_limit_s"] = solver_limit
    client = planner.client(backend, solver_limit, seed)
    t0 = time.perf_counter()
    try:
        result = amplify.solve(form.amplify_model()[0], client, filter_solution=False)
    except RuntimeError as exc:
        if backend != "amplify-ae":
            raise
        raise AmplifyCloudError(
            f"Amplify AE failed: {exc}. Check network access to the Amplify cloud and that the "
            "token (token=... or AMPLIFY_TOKEN) is valid (get one at amplify.fixstars.com); "
            "or plan offline with backend='local'"
        ) from exc
    call_s = time.perf_counter() - t0
    solver_s = execution_time_s(result, call_s)
    assignments = [form.decode_values(sol.values) for sol in result.solutions]
    objectives = [float(sol.objective) for sol in result.solutions]
    found = [_seconds(getattr(sol, "time", None)) for sol in result.solutions]
    tour, info = select_tour(form, assignments, objectives, repair=planner.repair, found_s=found)
    info.update(base_info, solve_call_s=call_s)
    return PlanResult(tour, watch.wall_s, solver_s, planner.name, info)


def _solve_on_engine(
    planner: QuboPlanner,
    form: QuboFormulation,
    watch: Stopwatch,
    limit: float,
    budgeted: bool,
    seed: int | None,
    params: dict[str, Any],
    base_info: dict[str, Any],
) -> PlanResult:
    """The local engine on the formulation's arrays (no Amplify model conversion)."""
    t0 = time.perf_counter()
    problem = form.engine_problem()
    convert_s = time.perf_counter() - t0
    if not budgeted:
        solver_limit = limit
    else:
        # What is left after building, less the engine's own set-up outside its search
        # (packing, dense tables, final energies: ~0.15 s for the 1.9 M couplings of 10x10
        # on the loaded 2-core box, i.e. ~8e-8 s a coupling) and the decoding.
        reserve = 0.003 + 8e-8 * problem.nnz
        solver_limit = max(0.1 * limit, limit - watch.wall_s - reserve)
    params["solver_time_limit_s"] = solver_limit
    client = planner.client("local", solver_limit, seed)
    t1 = time.perf_counter()
    res = client.solve_problem(problem)
    call_s = time.perf_counter() - t1
    m = form.size
    keep = first_distinct(res.states)
    assignments = [res.states[i, : m * m].reshape(m, m) for i in keep]
    objectives = [float(res.energies[i]) for i in keep]
    found = [float(res.found_s[i]) for i in keep]
    tour, info = select_tour(form, assignments, objectives, repair=planner.repair, found_s=found)
    info.update(base_info, solve_call_s=call_s, convert_s=convert_s)
    return PlanResult(tour, watch.wall_s, res.search_s, planner.name, info)
