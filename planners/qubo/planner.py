"""The QUBO planner: the paper's formulation solved by an Amplify client.

The formulation is :mod:`planners.qubo.formulation`; the client is the local engine or Amplify
AE. Fields up to ``direct_max_targets`` targets are solved directly, larger ones by the
decomposition; the stop-and-turn model and missions sit on top.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from datetime import timedelta
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from agri_gym import Field
from planners.base import PlanResult, Stopwatch, check_seed, check_time_limit
from planners.qubo.formulation import (
    MAX_TARGETS,
    Penalty,
    QuboFormulation,
    _check_positive_int,
    build_formulation,
    resolve_penalty,
    select_tour,
)

if TYPE_CHECKING:
    import amplify


__all__ = [
    "BACKENDS",
    "DEFAULT_TIME_LIMIT_S",
    "DIRECT_MAX_TARGETS",
    "AmplifyCloudError",
    "QuboPlanner",
]

#: The paper's Amplify AE time limit L.
DEFAULT_TIME_LIMIT_S = 0.1
#: Above this many targets ``QuboPlanner`` plans by the decomposition (10x10 stays direct).
DIRECT_MAX_TARGETS = 100
#: Under stop-and-turn, fields up to this many targets get the degree-3 turn model
#: (:mod:`planners.decompose.turns`; 16 targets: 43,875 dense triples, 910 non-zero on a 4x4).
TURN_DIRECT_MAX_TARGETS = 16
TURN_REPLICAS = 32
#: Under stop-and-turn, fields up to this many targets also get the swath graphs of both
#: orientations (rows one side of a cut, columns the other; docs/turns.md).
MIXED_MAX_TARGETS = 150
#: Under stop-and-turn on small fields, the share of the budget the swath QUBO gets beside the
#: turn model (a direct QUBO of at most ``(2 S) ** 2`` variables; its rounds take ~0.01 s).
SWATH_SHARE = 0.2
QUADRATIZATION: Literal["IshikawaKZFD", "Substitute"] = "IshikawaKZFD"
OBJECTIVE_TURNS = (
    "flight time under stop-and-turn (pair + turn + hop terms; samples ranked exactly)"
)
OBJECTIVE_DISTANCE = "distance/speed proxy (travel_time_matrix)"
OBJECTIVE_SWATHS = (
    "flight time under stop-and-turn over swaths (maximal straight runs flown whole, joined "
    "by rest-to-rest legs; planners.decompose.swaths)"
)
BACKENDS = ("auto", "local", "amplify-ae")


class AmplifyCloudError(RuntimeError):
    """The Amplify cloud (AE) could not be reached or refused the request."""


# --------------------------------------------------------------------------- planner
def _limit(value: object, default: float) -> float:
    limit = check_time_limit(value, default)
    return default if limit is None else limit


def _resolve_backend(backend: str, token: str | None) -> str:
    if backend == "auto":
        return "amplify-ae" if (token or os.environ.get("AMPLIFY_TOKEN")) else "local"
    return backend


class QuboPlanner:
    """The paper's method: the QUBO above, solved by an Amplify client.

    Args:
        backend: ``"local"`` (our engine, :func:`planners.engine_client`), ``"amplify-ae"``
            (Fixstars Amplify AE in the cloud) or ``"auto"`` (AE when a token is given or
            ``AMPLIFY_TOKEN`` is set, else local).
        penalty: see the module docstring (default ``"shifted"``).
        time_limit_s: the solver's time limit L (the paper's 100 ms) when ``plan()`` is called
            without one. ``plan(time_limit_s=X)`` is instead a wall-clock budget for the whole
            call (the planner contract): the solver gets ``X`` less the build time and an
            estimate of the model conversion (:data:`CONVERSION_S_PER_TERM`).
        num_replicas: parallel replicas for the local engine (``None``: its default).
        token: Amplify token (default: ``AMPLIFY_TOKEN``).
        device: the local engine's device (``"auto"``, ``"cpu"``, ``"cuda"``).
        repair: when no returned sample is feasible, greedily repair the best one into a tour
            (labelled ``info["repaired"]``) instead of reporting no tour.
        max_targets: size limit of the formulation (see :data:`MAX_TARGETS`).
        seed: default seed of the local engine (the paper's SA seed 25).
        direct_max_targets: fields with more targets are planned by the decomposition
            (:mod:`planners.decompose`); their default budget is
            :func:`planners.decompose.default_budget_s`.
        fast_path: with the local engine, hand it the QUBO's arrays directly
            (:meth:`QuboFormulation.engine_problem`) instead of the Amplify model; the search
            and the QUBO are the same, only Amplify's conversion (seconds at 10x10) is skipped.
        decompose: :class:`planners.decompose.DecomposeSettings` fields, as a dict.
        polish: a labelled classical variant (default off): ``"2opt"`` after the
            decomposition's open paths; ``"local-search"``: 2-opt and or-opt after them, and
            after the sweep's missions the search over sorties
            (:mod:`planners.sortie_search`, a third of the budget).
    """

    name = "qubo"
    #: Missions (a finite tank or battery): natively up to
    #: :data:`planners.qubo_mission.MISSION_MAX_TARGETS` targets, route first and split above.
    handles_limits = True

    def __init__(
        self,
        backend: str = "auto",
        penalty: object = "shifted",
        time_limit_s: float = DEFAULT_TIME_LIMIT_S,
        num_replicas: int | None = None,
        token: str | None = None,
        device: str = "auto",
        repair: bool = False,
        max_targets: int = MAX_TARGETS,
        seed: int | None = 25,
        direct_max_targets: int = DIRECT_MAX_TARGETS,
        fast_path: bool = True,
        decompose: dict[str, Any] | None = None,
        polish: str | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; use one of {', '.join(BACKENDS)}")
        if token is not None and (not isinstance(token, str) or not token.strip()):
            raise ValueError("token must be a non-empty string (or None to read AMPLIFY_TOKEN)")
        if not isinstance(device, str):
            raise ValueError(f"device must be a string such as 'auto', got {device!r}")
        if not isinstance(repair, bool):
            raise ValueError(f"repair must be a bool, got {repair!r}")
        self.backend = backend
        self.time_limit_s = _limit(time_limit_s, DEFAULT_TIME_LIMIT_S)
        self.num_replicas = (
            None if num_replicas is None else _check_positive_int(num_replicas, "num_replicas")
        )
        # Validate the penalty now, so a typo fails at construction, not at the first plan().
        resolve_penalty(penalty, np.array([[0.0, 1.0], [1.0, 0.0]]), 0)
        self.penalty = penalty
        self.token = token
        self.device = device
        self.repair = repair
        self.max_targets = _check_positive_int(max_targets, "max_targets")
        self.seed = check_seed(seed)
        self.direct_max_targets = _check_positive_int(direct_max_targets, "direct_max_targets")
        if not isinstance(fast_path, bool):
            raise ValueError(f"fast_path must be a bool, got {fast_path!r}")
        self.fast_path = fast_path
        self.decompose = dict(decompose or {})
        self.polish = polish
        self._decompose_settings()  # a bad setting fails here, not at the first plan()
        if polish == "local-search":
            from planners.sortie_search import warm_kernels

            warm_kernels()
        self.warmup_s = 0.0
        if _resolve_backend(backend, token) == "local":
            from planners.engine import warmup

            # The engine's numba kernels load once per process (about 1 s; the first compile
            # on a machine takes tens of seconds): here, so that no plan() budget pays for it
            # (a cold first 2 s plan() took 10.5 s).
            self.warmup_s = warmup("all")

    def _client(self, backend: str, limit_s: float, seed: int | None) -> Any:
        if backend == "local":
            try:
                from planners.engine import engine_client
            except ImportError as exc:
                raise RuntimeError(
                    "the local annealing engine (planners.engine) is not available "
                    f"({exc}); use backend='amplify-ae' with an Amplify token meanwhile"
                ) from exc
            return engine_client(
                time_limit_s=limit_s,
                seed=seed,
                num_replicas=self.num_replicas,
                device=self.device,
            )
        from amplify import AmplifyAEClient

        token = self.token or os.environ.get("AMPLIFY_TOKEN")
        if not token:
            raise ValueError(
                "backend 'amplify-ae' needs an Amplify token: pass token=... or set AMPLIFY_TOKEN "
                "(or use backend='local' for the offline engine)"
            )
        client = AmplifyAEClient()
        client.token = token
        client.parameters.time_limit_ms = timedelta(seconds=limit_s)
        return client

    def _params(self, backend: str, pen: Penalty, limit_s: float, seed: int | None) -> dict:
        return {
            "backend": backend,
            "penalty": pen.as_dict(),
            "time_limit_s": limit_s,
            "num_replicas": self.num_replicas,
            "device": self.device,
            "repair": self.repair,
            "seed": seed,
            "max_targets": self.max_targets,
        }

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Build the QUBO, solve it with the backend, decode the best feasible sample.

        Fields with more than ``direct_max_targets`` targets go to the decomposition
        (:mod:`planners.decompose`), every step of which is a QUBO solved by the same client.
        """
        watch = Stopwatch()
        seed = check_seed(seed) if seed is not None else self.seed
        backend = _resolve_backend(self.backend, self.token)
        if isinstance(field, Field) and field.drone.limited:
            return self._plan_mission(field, seed, time_limit_s, backend, watch)
        turns = isinstance(field, Field) and field.drone.motion == "stop-and-turn"
        if turns and 1 < field.n_targets <= TURN_DIRECT_MAX_TARGETS:
            return self._plan_turns(field, seed, time_limit_s, backend, watch)
        if turns and field.n_targets > TURN_DIRECT_MAX_TARGETS:
            return self._plan_swaths(field, seed, time_limit_s, backend, watch)
        result = self._plan_distance(field, seed, time_limit_s, backend, watch)
        return dataclasses.replace(result, info={**result.info, "objective": OBJECTIVE_DISTANCE})

    def _plan_swaths(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """Stop-and-turn above the turn model's size: QUBOs over swath ends.

        :mod:`planners.decompose.swaths`: the turn terms factor into pairs over the ends of
        maximal straight swaths, so every window is the paper's quadratic permutation QUBO,
        solved by the same client as the distance decomposition.
        """
        from planners.decompose import default_budget_s
        from planners.decompose.swaths import plan_swaths

        budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
        solver = self._decompose_solver(backend)
        # 5% stays back, as in the decomposition, for a round a loaded machine stretches
        tour, info = plan_swaths(
            field,
            solver,
            time_limit_s=max(1e-3, 0.95 * budget - watch.wall_s),
            seed=0 if seed is None else seed,
            mixed=field.n_targets <= MIXED_MAX_TARGETS,
        )
        info.update(
            objective=OBJECTIVE_SWATHS,
            feasible=True,
            repaired=False,
            params={"backend": backend, "time_limit_s": budget, "seed": seed},
        )
        solver_s = float(info["subproblems"]["solver_s"])
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _plan_mission(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """A mission of sorties: the Amplify mission model on small fields, split above.

        Up to :data:`planners.qubo_mission.MISSION_MAX_TARGETS` targets the model of
        :mod:`planners.qubo_mission`; above, this planner's open path split by
        :func:`planners.split`.
        """
        from planners.qubo_mission import MISSION_MAX_TARGETS, solve

        if field.n_targets > MISSION_MAX_TARGETS or field.n_targets < 3:
            return self._plan_mission_split(field, seed, time_limit_s, backend, watch)
        warm_s = 0.0
        if backend == "local":
            from planners.engine import warmup

            warm_s = warmup("all")
        limit = _limit(time_limit_s, self.time_limit_s)
        budget = limit if time_limit_s is None else limit - watch.wall_s
        deadline = time.perf_counter() + 0.95 * budget
        with watch.solver():
            tour, info = solve(field, lambda s: self._client(backend, s, seed), deadline)
        info.update(
            method="mission model (sorties as slots, tank as less_equal)",
            limits="native: sorties and the tank in the Amplify model (less_equal, integer "
            + (
                "slack, native on Amplify AE"
                if backend == "amplify-ae"
                else "slack penalised by Amplify for the local engine"
            )
            + "); the battery checked on decoding (not in the model)",
            objective="mission time: legs + turnarounds ("
            + ("exact" if field.drone.motion == "paper" else "distance proxy; ranked exactly")
            + ")",
            warmup_s=warm_s,
            params={"backend": backend, "time_limit_s": limit, "seed": seed},
        )
        if self.polish:
            info["polish"] = {"polish": self.polish, "skipped": "the native mission model"}
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _plan_mission_split(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """Above the mission model: sweep sectors, each a loop by the decomposition, split.

        :func:`planners.sweep.sweep_mission` with loops from
        :func:`planners.decompose.decompose` (``closed=True``: every step a QUBO solved by this
        planner's client); the open path split (route first, split second) only if the sweep
        gives nothing valid.
        """
        from planners.decompose import default_budget_s
        from planners.sweep import DecompositionLoops, plan_by_sweep

        budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
        settings = self._decompose_settings()
        plan_loop = DecompositionLoops(
            self._decompose_solver(backend), settings, 0 if seed is None else seed
        )

        def plan_open(fld: Field, **kwargs: Any) -> PlanResult:
            return QuboPlanner.plan(self, fld, **kwargs)

        if field.drone.motion == "stop-and-turn":
            from planners.limits import swath_tour_then_split

            return swath_tour_then_split(
                plan_open, field, seed=seed, budget_s=budget, watch=watch, solver="the engine"
            )
        info = {
            "method": "sweep sectors, each a loop by the QUBO decomposition, then planners.split",
            "limits": "cluster first (sweep sectors of equal dose), route each sector as a loop "
            "(the decomposition, closed), split second (planners.split)",
            "params": {
                "backend": backend,
                "time_limit_s": budget,
                "seed": seed,
                "decompose": settings.as_dict(),
            },
        }
        return plan_by_sweep(
            field,
            plan_loop,
            plan_open,
            name=self.name,
            seed=seed,
            budget_s=budget,
            watch=watch,
            info=info,
            polish=self.polish,
        )

    def _plan_turns(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """The degree-3 stop-and-turn model through ``amplify.solve`` (any Amplify client).

        A quadratic client (the local engine) gets Amplify's ``IshikawaKZFD`` quadratisation
        (one auxiliary binary per degree-3/4 term; exact as a minimum over the auxiliary, so no
        penalty weight). Amplify's default, ``Substitute`` (an auxiliary per product of two
        variables, held by a penalty), found the optimum far less often here (docs/turns.md).
        """
        import amplify

        from agri_gym.motion import tour_time_s
        from planners.decompose.turns import build_turn_qubo

        warm_s = 0.0
        if backend == "local":
            from planners.engine import warmup

            # a no-op after __init__ (which loads the kernels); only if the backend resolved
            # otherwise then does it load here, inside the budget (the call's wall time is
            # the contract)
            warm_s = warmup("all")
        limit = _limit(time_limit_s, self.time_limit_s)
        tq = build_turn_qubo(field)
        # Amplify's conversion and quadratisation, and the decoding, around the search
        reserve = 0.05 + 4e-6 * (tq.n_cubic + tq.size**3)
        spent = watch.wall_s
        # a share for the swath QUBO, the second candidate (:meth:`_swath_candidate`)
        swath_s = SWATH_SHARE * limit
        solver_limit = (
            limit if time_limit_s is None else max(0.1 * limit, limit - spent - reserve - swath_s)
        )
        replicas = self.num_replicas
        if backend == "local" and replicas is None:
            # measured on small obstacle fields: 8 replicas miss optima that 32 find in 2 s
            self.num_replicas = TURN_REPLICAS
        try:
            client = self._client(backend, solver_limit, seed)
        finally:
            self.num_replicas = replicas
        t0 = time.perf_counter()
        result = amplify.solve(
            tq.model, client, filter_solution=False, quadratization_method=QUADRATIZATION
        )
        call_s = time.perf_counter() - t0
        best: tuple[float, float, np.ndarray] | None = None
        for sol in result.solutions:
            x = np.rint(np.asarray(tq.variables.evaluate(sol.values), dtype=np.float64))
            order = tq.decode(x)
            if order is None:
                continue
            exact = tour_time_s(field, field.targets[order])
            if best is None or exact < best[0]:
                best = (exact, float(sol.objective), order)
        info: dict[str, Any] = {
            "objective": OBJECTIVE_TURNS,
            "method": "direct-turns",
            "num_variables": tq.size**2,
            "num_cubic_terms": tq.n_cubic,
            "num_cubic_terms_dense": tq.n_cubic_dense,
            "quadratized_variables": len(result.intermediate.model.objective.variables),
            "quadratization": QUADRATIZATION if backend == "local" else "none (degree 4 native)",
            "num_quartic_terms": tq.n_quartic,
            "build_time_s": tq.build_time_s,
            "warmup_s": warm_s,
            "solve_call_s": call_s,
            "num_solutions": len(result.solutions),
            "params": {
                "backend": backend,
                "lambda": tq.lam,
                "time_limit_s": limit,
                "solver_time_limit_s": solver_limit,
                "seed": seed,
            },
            "repaired": False,
        }
        solver_s = _execution_time_s(result, call_s)
        swath = self._swath_candidate(field, seed, backend, limit, watch)
        info["swath_candidate"] = {k: v for k, v in swath.items() if k != "tour"}
        if best is None and swath["tour"] is None:
            info["feasible"] = False
            return PlanResult((), watch.wall_s, call_s, self.name, info)
        if best is None or (swath["tour"] is not None and swath["flight_time_s"] < best[0]):
            info.update(feasible=True, method="direct-turns+swaths", chosen="swaths")
            return PlanResult(swath["tour"], watch.wall_s, solver_s, self.name, info)
        info.update(feasible=True, energy=best[1], energy_offset_s=tq.offset_s, chosen="turns")
        tour = tuple(int(c) for c in field.targets[best[2]])
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _swath_candidate(
        self, field: Field, seed: int | None, backend: str, limit: float, watch: Stopwatch
    ) -> dict[str, Any]:
        """The swath QUBO on a small field, beside the turn model, in what is left of it.

        The turn model covers every order but its quadratisation hides long serpentines
        (2x6 and 6x2 strips, docs/turns.md); the swath QUBO holds exactly those tours.
        """
        from agri_gym.motion import tour_time_s
        from planners.decompose.swaths import plan_swaths

        left = 0.97 * limit - watch.wall_s
        if left < 0.01:
            return {"tour": None, "skipped": "no time left"}
        tour, sinfo = plan_swaths(
            field, self._decompose_solver(backend), time_limit_s=left, seed=seed or 0, mixed=True
        )
        return {
            "tour": tour,
            "flight_time_s": tour_time_s(field, tour),
            "time_limit_s": left,
            "swaths": sinfo["swaths"],
            "orientation": sinfo["orientation"],
        }

    def _plan_distance(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """The paper's distance QUBO, direct or by the decomposition."""
        if isinstance(field, Field) and field.n_targets > self.direct_max_targets:
            return self._plan_decomposed(field, seed, time_limit_s, backend, watch)
        limit = _limit(time_limit_s, self.time_limit_s)
        direct = backend == "local" and self.fast_path
        form = build_formulation(
            field, self.penalty, max_targets=self.max_targets, build_model=not direct
        )
        params = self._params(backend, form.penalty, limit, seed)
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
                self.name,
                {**base_info, "feasible": True, "repaired": False},
            )
        if direct:
            return self._solve_direct(form, watch, limit, time_limit_s, seed, params, base_info)
        import amplify

        solver_limit = limit if time_limit_s is None else _solver_share(limit, watch.wall_s, form)
        params["solver_time_limit_s"] = solver_limit
        client = self._client(backend, solver_limit, seed)
        t0 = time.perf_counter()
        try:
            result = amplify.solve(form._amplify()[0], client, filter_solution=False)
        except RuntimeError as exc:
            if backend != "amplify-ae":
                raise
            raise AmplifyCloudError(
                f"Amplify AE failed: {exc}. Check network access to the Amplify cloud and that the "
                "token (token=... or AMPLIFY_TOKEN) is valid (get one at amplify.fixstars.com); "
                "or plan offline with backend='local'"
            ) from exc
        call_s = time.perf_counter() - t0
        solver_s = _execution_time_s(result, call_s)
        assignments = [form.decode_values(sol.values) for sol in result.solutions]
        objectives = [float(sol.objective) for sol in result.solutions]
        found = [_seconds(getattr(sol, "time", None)) for sol in result.solutions]
        tour, info = select_tour(form, assignments, objectives, repair=self.repair, found_s=found)
        info.update(base_info, solve_call_s=call_s)
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _solve_direct(
        self,
        form: QuboFormulation,
        watch: Stopwatch,
        limit: float,
        time_limit_s: float | None,
        seed: int | None,
        params: dict[str, Any],
        base_info: dict[str, Any],
    ) -> PlanResult:
        """The local engine on the formulation's arrays (no Amplify model conversion)."""
        t0 = time.perf_counter()
        problem = form.engine_problem()
        convert_s = time.perf_counter() - t0
        if time_limit_s is None:
            solver_limit = limit
        else:
            # What is left after building, less the engine's own set-up outside its search
            # (packing, dense tables, final energies: ~0.15 s for the 1.9 M couplings of 10x10
            # on the loaded 2-core box, i.e. ~8e-8 s a coupling) and the decoding.
            reserve = 0.003 + 8e-8 * problem.nnz
            solver_limit = max(0.1 * limit, limit - watch.wall_s - reserve)
        params["solver_time_limit_s"] = solver_limit
        client = self._client("local", solver_limit, seed)
        t1 = time.perf_counter()
        res = client.solve_problem(problem)
        call_s = time.perf_counter() - t1
        m = form.size
        _, first = np.unique(res.states, axis=0, return_index=True)
        keep = sorted(first.tolist())
        assignments = [res.states[i, : m * m].reshape(m, m) for i in keep]
        objectives = [float(res.energies[i]) for i in keep]
        found = [float(res.found_s[i]) for i in keep]
        tour, info = select_tour(form, assignments, objectives, repair=self.repair, found_s=found)
        info.update(base_info, solve_call_s=call_s, convert_s=convert_s)
        return PlanResult(tour, watch.wall_s, res.search_s, self.name, info)

    def _plan_decomposed(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        from planners.decompose import decompose, default_budget_s

        budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
        solver = self._decompose_solver(backend)
        settings = self._decompose_settings()
        # The budget is the whole call's; what was spent before the decomposition started is
        # taken off it, and 5% stays back for a round that a loaded machine stretches (1.23 s
        # for a 1 s budget at 20x20 was measured under load without it).
        tour, info = decompose(
            field,
            solver,
            time_limit_s=max(1e-3, 0.95 * budget - watch.wall_s),
            seed=0 if seed is None else seed,
            settings=settings,
        )
        info.update(
            feasible=True,
            repaired=False,
            method="decomposition",
            params={
                "backend": backend,
                "time_limit_s": budget,
                "seed": seed,
                "direct_max_targets": self.direct_max_targets,
                "decompose": settings.as_dict(),
            },
        )
        solver_s = float(info["subproblems"]["solver_s"])
        return PlanResult(tour, watch.wall_s, solver_s, self.name, info)

    def _decompose_solver(self, backend: str) -> Any:
        """The decomposition's sub-QUBO solver: the local engine (warmed up) or this client."""
        from planners.decompose import AmplifySolver, EngineSolver

        if backend == "local":
            from planners.engine import warmup

            warmup("dense")  # a no-op after __init__; else counted before the budget is split
            return EngineSolver(num_replicas=self.num_replicas, device=self.device)
        return AmplifySolver(lambda lim, sd: self._client(backend, lim, sd))

    def _decompose_settings(self) -> Any:
        from planners.decompose import make_settings

        params = dict(self.decompose)
        if _resolve_backend(self.backend, self.token) != "local":
            # A cloud call costs its latency: one batched call per round of region windows.
            params.setdefault("region_batch", True)
        return make_settings(params, self.polish)


#: Seconds per QUBO term that Amplify's model conversion and the client's own conversion take
#: around the search (measured here with the local engine: 6x6 ~0.1 s, irregular 8x8 ~0.5 s).
CONVERSION_S_PER_TERM = 2.5e-6


def _solver_share(budget_s: float, spent_s: float, form: QuboFormulation) -> float:
    """The solver's time limit inside a wall-clock budget for the whole ``plan()``."""
    m = form.size
    reserve = 0.005 + CONVERSION_S_PER_TERM * (2 * m * m * (m - 1) + m * m)
    # Never below a tenth of the budget: a search of zero length returns nothing useful.
    return max(0.1 * budget_s, budget_s - spent_s - reserve)


def _seconds(value: object) -> float:
    return value.total_seconds() if isinstance(value, timedelta) else math.nan


def _execution_time_s(result: amplify.Result, fallback_s: float) -> float:
    """The solver's own execution time, or the solve call's duration if it reports none."""
    value = getattr(result, "execution_time", None)
    if isinstance(value, timedelta):
        seconds = value.total_seconds()
        if seconds > 0:
            return seconds
    return fallback_s
