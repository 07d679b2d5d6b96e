"""The QUBO planner: the paper's formulation solved by an Amplify client.

The formulation is :mod:`planners.qubo.formulation`; the client is the local engine or Amplify
AE. What the planner does with a field, by its kind:

* up to ``direct_max_targets`` targets, the paper's QUBO whole (:mod:`planners.qubo.direct`);
  above, the decomposition (:mod:`planners.decompose`), every step a QUBO on the same client;
* stop-and-turn: the degree-3 turn model on small fields (:mod:`planners.qubo.turns`), QUBOs
  over swaths above (:mod:`planners.decompose.swaths`);
* missions (a finite tank or battery): the Amplify sortie model on small fields
  (:mod:`planners.qubo.sortie_model`), the sweep with loops of QUBOs above
  (:mod:`planners.missions.sweep`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from datetime import timedelta
from typing import Any

import numpy as np

from agri_gym.checks import (
    check_mapping,
    check_positive_int,
    check_seed,
    check_time_budget,
    check_time_limit,
    describe,
)
from agri_gym.field import Field
from planners.base import PlanResult, Stopwatch, check_polish, default_budget_s
from planners.decompose.loops import DecompositionLoops
from planners.decompose.plans import plan_decomposed, plan_swath_tour
from planners.decompose.settings import DecomposeSettings, make_settings
from planners.decompose.solvers import AmplifySolver, EngineSolver, SubSolver
from planners.engine import engine_client, warmup
from planners.missions.sortie_search import warm_kernels
from planners.missions.splitting import check_objective
from planners.missions.sweep import plan_mission_by_sweep
from planners.qubo import sortie_model
from planners.qubo.direct import AmplifyCloudError, plan_direct
from planners.qubo.formulation import FORMULATION_MAX_TARGETS, Penalty, resolve_penalty
from planners.qubo.turns import TURN_BUILD_SHARE, plan_turns, turn_build_estimate_s

__all__ = [
    "BACKENDS",
    "DEFAULT_TIME_LIMIT_S",
    "DIRECT_MAX_TARGETS",
    "QUBO_PAPER_PARAMS",
    "AmplifyCloudError",
    "QuboPlanner",
]

#: The paper's Amplify AE time limit L.
DEFAULT_TIME_LIMIT_S = 0.1
#: Above this many targets ``QuboPlanner`` plans by the decomposition (10x10 stays direct).
DIRECT_MAX_TARGETS = 100
#: Under stop-and-turn, fields up to this many targets get the degree-3 turn model
#: (:mod:`planners.qubo.turns`; 16 targets: 43,875 dense triples, 910 non-zero on a 4x4).
TURN_DIRECT_MAX_TARGETS = 16
#: Under stop-and-turn, fields up to this many targets also get the swath graphs of both
#: orientations (rows one side of a cut, columns the other; docs/turns.md).
MIXED_MAX_TARGETS = 150
OBJECTIVE_DISTANCE = "distance/speed proxy (travel_time_matrix)"
OBJECTIVE_SWATHS = (
    "flight time under stop-and-turn over swaths (maximal straight runs flown whole, joined "
    "by rest-to-rest legs; planners.decompose.swaths)"
)
BACKENDS = ("auto", "local", "amplify-ae")
#: The paper's settings, the labelled variant ``planners.make("qubo-paper")``: the single QUBO
#: of the paper (no decomposition up to the formulation's limit, above which no single QUBO
#: exists) and its solver time L = 100 ms; the penalty stays the project's feasible-ground-state
#: one (``penalty="paper"`` adds the paper's A = lambda = 1: the same tours, docs/paper_run.md).
QUBO_PAPER_PARAMS: dict[str, Any] = {
    "time_limit_s": DEFAULT_TIME_LIMIT_S,
    "direct_max_targets": FORMULATION_MAX_TARGETS,
    "seed": 25,
}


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
        max_targets: size limit of the formulation (see :data:`FORMULATION_MAX_TARGETS`).
        seed: default seed of the local engine (the paper's SA seed 25).
        direct_max_targets: fields with more targets are planned by the decomposition
            (:mod:`planners.decompose`); their default budget is
            :func:`planners.base.default_budget_s`.
        fast_path: with the local engine, hand it the QUBO's arrays directly
            (:meth:`QuboFormulation.engine_problem`) instead of the Amplify model; the search
            and the QUBO are the same, only Amplify's conversion (seconds at 10x10) is skipped.
        decompose: :class:`planners.decompose.DecomposeSettings` fields, as a dict.
        polish: a labelled classical variant (default off): ``"2opt"`` after the
            decomposition's open paths; ``"local-search"``: 2-opt and or-opt after them, and
            after the sweep's missions the search over sorties
            (:mod:`planners.missions.sortie_search`, a third of the budget).
        objective: ``"time"`` (the default) or ``"energy"`` (``planners.make("qubo",
            objective="energy")`` sets it, and re-splits and polishes after): the native
            mission model prices its legs in joules at each slot's expected mass
            (:mod:`planners.qubo.sortie_model`) and ranks its samples by ``energy_wh``; the
            sweep picks its ``K`` by energy (its loops stay QUBOs of distance); the swath tour
            of stop-and-turn missions above the model's size is planned as for time.
    """

    name = "qubo"
    #: Missions (a finite tank or battery): natively up to
    #: :data:`planners.qubo.sortie_model.MISSION_MAX_TARGETS` targets, route first and split above.
    handles_limits = True
    #: Objectives it plans its mission for (``planners.make`` passes ``objective`` on).
    plans_objectives = ("time", "energy")

    def __init__(
        self,
        backend: str = "auto",
        penalty: object = "shifted",
        time_limit_s: float = DEFAULT_TIME_LIMIT_S,
        num_replicas: int | None = None,
        token: str | None = None,
        device: str = "auto",
        repair: bool = False,
        max_targets: int = FORMULATION_MAX_TARGETS,
        seed: int | None = 25,
        direct_max_targets: int = DIRECT_MAX_TARGETS,
        fast_path: bool = True,
        decompose: dict[str, Any] | None = None,
        polish: str | None = None,
        objective: str = "time",
    ) -> None:
        self.objective = check_objective(objective)
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ValueError(
                f"unknown backend {describe(backend)}; use one of {', '.join(BACKENDS)}"
            )
        check_polish(polish)
        if token is not None and (not isinstance(token, str) or not token.strip()):
            raise ValueError("token must be a non-empty string (or None to read AMPLIFY_TOKEN)")
        if not isinstance(device, str):
            raise ValueError(f"device must be a string such as 'auto', got {device!r}")
        if not isinstance(repair, bool):
            raise ValueError(f"repair must be a bool, got {repair!r}")
        self.backend = backend
        self.time_limit_s = check_time_budget(time_limit_s, DEFAULT_TIME_LIMIT_S)
        self.num_replicas = (
            None if num_replicas is None else check_positive_int(num_replicas, "num_replicas")
        )
        # Validate the penalty now, so a typo fails at construction, not at the first plan().
        resolve_penalty(penalty, np.array([[0.0, 1.0], [1.0, 0.0]]), 0)
        self.penalty = penalty
        self.token = token
        self.device = device
        self.repair = repair
        self.max_targets = check_positive_int(max_targets, "max_targets")
        self.seed = check_seed(seed)
        self.direct_max_targets = check_positive_int(direct_max_targets, "direct_max_targets")
        if not isinstance(fast_path, bool):
            raise ValueError(f"fast_path must be a bool, got {fast_path!r}")
        self.fast_path = fast_path
        self.decompose = check_mapping(decompose, "decompose")
        self.polish = polish
        self.decompose_settings()  # a bad setting fails here, not at the first plan()
        if polish == "local-search":
            warm_kernels()
        self.warmup_s = 0.0
        if _resolve_backend(backend, token) == "local":
            # The engine's numba kernels load once per process (about 1 s; the first compile
            # on a machine takes tens of seconds): here, so that no plan() budget pays for it
            # (a cold first 2 s plan() took 10.5 s).
            self.warmup_s = warmup("all")

    def resolved_backend(self) -> str:
        """``"local"`` or ``"amplify-ae"``: the backend ``"auto"`` stands for here."""
        return _resolve_backend(self.backend, self.token)

    def client(
        self, backend: str, limit_s: float, seed: int | None, num_replicas: int | None = None
    ) -> Any:
        """The Amplify client of ``backend`` with a search time of ``limit_s``.

        ``num_replicas`` overrides the planner's own for the local engine (the turn model).
        """
        if backend == "local":
            return engine_client(
                time_limit_s=limit_s,
                seed=seed,
                num_replicas=self.num_replicas if num_replicas is None else num_replicas,
                device=self.device,
            )
        # amplify is the optional qubo extra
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

    def params(self, backend: str, pen: Penalty, limit_s: float, seed: int | None) -> dict:
        """What ``info["params"]`` says of a direct solve."""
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
        limit = check_time_budget(time_limit_s, self.time_limit_s)
        budgeted = time_limit_s is not None
        if isinstance(field, Field) and field.drone.limited:
            return self._plan_mission(field, seed, time_limit_s, backend, watch)
        turns = isinstance(field, Field) and field.drone.motion == "stop-and-turn"
        fallback = ""
        if turns and 1 < field.n_targets <= TURN_DIRECT_MAX_TARGETS:
            need_s = turn_build_estimate_s(field.n_targets)
            if need_s <= TURN_BUILD_SHARE * limit:
                return plan_turns(self, field, seed, limit, budgeted, backend, watch)
            fallback = (
                f"swaths alone: building the turn model (~{need_s:.2f} s for "
                f"{field.n_targets} targets) would take over {TURN_BUILD_SHARE:.0%} of the "
                f"{limit:g} s budget"
            )
        if turns and (fallback or field.n_targets > TURN_DIRECT_MAX_TARGETS):
            swaths = plan_swath_tour(
                field,
                self.decompose_solver(backend),
                name=self.name,
                seed=seed,
                budget_s=check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets),
                watch=watch,
                params={"backend": backend},
                objective=OBJECTIVE_SWATHS,
                mixed=field.n_targets <= MIXED_MAX_TARGETS,
            )
            if not fallback:
                return swaths
            return dataclasses.replace(swaths, info={**swaths.info, "fallback": fallback})
        if isinstance(field, Field) and field.n_targets > self.direct_max_targets:
            settings = self.decompose_settings()
            result = plan_decomposed(
                field,
                self.decompose_solver(backend),
                settings,
                name=self.name,
                seed=seed,
                budget_s=check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets),
                watch=watch,
                params={"backend": backend, "direct_max_targets": self.direct_max_targets},
            )
        else:
            result = plan_direct(self, field, seed, limit, budgeted, backend, watch)
        return dataclasses.replace(result, info={**result.info, "objective": OBJECTIVE_DISTANCE})

    def _plan_mission(
        self,
        field: Field,
        seed: int | None,
        time_limit_s: float | None,
        backend: str,
        watch: Stopwatch,
    ) -> PlanResult:
        """A mission of sorties: the Amplify sortie model on small fields, the sweep above.

        Up to :data:`planners.qubo.sortie_model.MISSION_MAX_TARGETS` targets the model of
        :mod:`planners.qubo.sortie_model`; above, sweep sectors, each a loop by the
        decomposition (``closed=True``: every step a QUBO solved by this planner's client),
        split by :func:`planners.split`; the open path split (route first, split second) only
        if the sweep gives nothing valid.
        """
        if field.n_targets > sortie_model.MISSION_MAX_TARGETS or field.n_targets < 3:
            budget = check_time_limit(time_limit_s, None) or default_budget_s(field.n_targets)
            settings = self.decompose_settings()
            loops = DecompositionLoops(
                self.decompose_solver(backend), settings, 0 if seed is None else seed
            )

            def plan_open(fld: Field, **kwargs: Any) -> PlanResult:
                return QuboPlanner.plan(self, fld, **kwargs)

            return plan_mission_by_sweep(
                field,
                loops,
                plan_open,
                name=self.name,
                seed=seed,
                budget_s=budget,
                watch=watch,
                loop_kind="the QUBO decomposition, closed",
                params={
                    "backend": backend,
                    "time_limit_s": budget,
                    "seed": seed,
                    "decompose": settings.as_dict(),
                },
                polish=self.polish,
                swath_solver="the engine",
                objective=self.objective,
            )
        warm_s = warmup("all") if backend == "local" else 0.0
        limit = check_time_budget(time_limit_s, self.time_limit_s)
        budget = limit if time_limit_s is None else limit - watch.wall_s
        deadline = time.perf_counter() + 0.95 * budget
        with watch.solver():
            tour, info = sortie_model.solve(
                field, lambda s: self.client(backend, s, seed), deadline, self.objective
            )
        info.update(
            method="mission model (sorties as slots, tank as less_equal)",
            limits="native: sorties and the tank in the Amplify model (less_equal, integer "
            + (
                "slack, native on Amplify AE"
                if backend == "amplify-ae"
                else "slack penalised by Amplify for the local engine"
            )
            + "); the battery checked on decoding (not in the model)",
            objective=(
                "mission energy: legs in J at each slot's expected mass (ranked exactly)"
                if self.objective == "energy"
                else "mission time: legs + turnarounds ("
                + ("exact" if field.drone.motion == "paper" else "distance proxy; ranked exactly")
                + ")"
            ),
            warmup_s=warm_s,
            params={"backend": backend, "time_limit_s": limit, "seed": seed},
        )
        if self.polish:
            info["polish"] = {"polish": self.polish, "skipped": "the native mission model"}
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def decompose_solver(self, backend: str) -> SubSolver:
        """The decomposition's sub-QUBO solver: the local engine (warmed up) or this client."""
        if backend == "local":
            warmup("dense")  # a no-op after __init__; else counted before the budget is split
            return EngineSolver(num_replicas=self.num_replicas, device=self.device)
        return AmplifySolver(lambda lim, sd: self.client(backend, lim, sd))

    def decompose_settings(self) -> DecomposeSettings:
        """The decomposition's settings from ``decompose=`` (batched regions for a cloud)."""
        params = dict(self.decompose)
        if _resolve_backend(self.backend, self.token) != "local":
            # A cloud call costs its latency: one batched call per round of region windows.
            params.setdefault("region_batch", True)
        return make_settings(params, self.polish)
