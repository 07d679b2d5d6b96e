"""The paper's baseline: standard CPU simulated annealing on the same QUBO.

The QUBO is exported from the same Amplify model the ``qubo`` planner sends
(:meth:`planners.qubo.QuboFormulation.penalty_qubo`, i.e. Amplify's own
``Model.to_unconstrained_poly``: objective plus ``lambda * (sum - 1) ** 2`` for every one-hot
constraint), with the same default penalty, and solved by dwave-samplers'
``SimulatedAnnealingSampler``: single-flip Metropolis, sequential reads, one CPU thread. Paper
settings by default: 1000 reads, seed 25 (1000 sweeps a read, dwave's default).

Beta schedule (the default, geometric from hot to cold):

* hot ``beta = ln 2 / (2 lambda + A T'_max)``: the costliest elementary move from a tour (adding a
  visit, which breaks a step and a cell constraint, on the longest leg) is accepted half the time,
  so the walk starts free. dwave's own default takes the largest possible local field instead,
  which on this dense QUBO (every cell coupled to every cell at the next step) is about 40x
  hotter (6x6: beta 0.002 against 0.086) and spends most sweeps in noise;
* cold ``beta = ln 100 / (0.1 e)`` with ``e = min(lambda, A c)`` (``c`` the shortest leg): a move
  costing a tenth of a side step is accepted 1% of the time, so the run ends as a greedy descent
  (about dwave's default cold end on these QUBOs).

``sampler="tabu"`` is the peer mode for the benchmark: dwave-samplers' ``TabuSampler`` on the
same QUBO, the time limit shared by its reads (its per-read ``timeout``; 100 ms a read
without one).

A time limit (``plan(time_limit_s=...)``) is a wall-clock budget for the whole call, building and
exporting the QUBO included (``sa-paper`` too: its 1000 reads are the work it does without one).
dwave cannot stop inside a read, so the budget is kept by the work started:

* the Amplify model and its export (seconds at 10x10) are built only when they and one read are
  estimated to fit (:data:`EXPORT_S_PER_TERM`, :data:`ESTIMATE_MARGIN`); otherwise the plan is a
  greedy insertion tour, ``info["fallback"]`` says why and no dwave call is made;
* a read's sweeps are cut so that one read fits what is left (:func:`budget_sweeps`,
  ``info["params"]["num_sweeps_used"]``);
* reads run in chunks, the clock checked after every read and before every chunk: SA stops
  before a read predicted to end past 90% of the budget (``info["dwave_calls"]``).

``None`` runs every read with the configured sweeps. Whatever the budget, a plan has a valid tour:
with no read decodable, the lowest-energy read is greedily repaired or a greedy insertion tour
taken, whichever is faster (``info["repaired"]``, ``info["fallback"]``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agri_gym.checks import (
    check_mapping,
    check_positive_int,
    check_seed,
    check_time_limit,
    describe,
)
from agri_gym.costs import tour_time_s
from agri_gym.field import Field
from planners.base import PlanResult, Stopwatch, check_polish, default_budget_s
from planners.decompose.loops import DecompositionLoops
from planners.decompose.plans import plan_decomposed, plan_swath_tour
from planners.decompose.settings import make_settings
from planners.decompose.solvers import DwaveSASolver
from planners.decompose.swaths import SwathSettings, plan_swaths
from planners.missions.route_first import route_first_split_second
from planners.missions.sweep import SWEEP_MIN_TARGETS, plan_mission_by_sweep
from planners.qubo.formulation import (
    FORMULATION_MAX_TARGETS,
    QuboFormulation,
    build_formulation,
    greedy_repair,
    resolve_penalty,
)

__all__ = [
    "SAMPLERS",
    "SA_PAPER_PARAMS",
    "Reads",
    "SAPlanner",
    "anneal_reads",
    "budget_sweeps",
    "default_beta_range",
    "qubo_terms",
]

SAMPLERS = ("sa", "tabu")
#: The paper's exact settings, the labelled variant ``planners.make("sa-paper")``: 1000 reads of
#: 1000 sweeps, seed 25, on the single QUBO (up to the formulation's limit).
SA_PAPER_PARAMS: dict[str, Any] = {
    "num_reads": 1000,
    "num_sweeps": 1000,
    "seed": 25,
    "direct_max_targets": FORMULATION_MAX_TARGETS,
    "polish": None,
}
#: The decomposition settings ``sa`` uses unless told otherwise.
SA_DECOMPOSE = {
    "tile": 3,
    "block_size": 9,
    "window": 8,
    "max_window": 12,
    "region": 8,
    "region_items": 12,
    # dwave SA's reads each anneal the whole batch, so batched region rounds lose nothing
    "region_batch": True,
    "schedule": "wrr",
}
#: On open paths, regions of 12 cells (16 items): measured on irregular-20x20 in 10 s, seeds
#: 0-2, 316.8 / 333.3 / 329.5 s against 322.9 / 334.6 / 337.2 s with the regions of 8 (LKH
#: 303.66 s; scripts/bench_defaults.py, a loaded machine); missions keep :data:`SA_DECOMPOSE`.
SA_OPEN_DECOMPOSE = {**SA_DECOMPOSE, "region": 12, "region_items": 16}


def default_beta_range(form: QuboFormulation) -> tuple[float, float]:
    """The documented hot/cold inverse temperatures for a formulation (module docstring)."""
    times = form.times
    n = times.shape[0]
    pen = form.penalty
    if n < 2:
        return (0.1, 10.0)
    legs = times[~np.eye(n, dtype=bool)]
    t_max = float(legs.max()) - pen.shift_s
    shortest = float(legs.min())
    hot = math.log(2.0) / (2.0 * pen.lam + pen.a * t_max)
    unit = min(pen.lam, pen.a * shortest)
    cold = math.log(100.0) / (0.1 * unit)
    return (hot, max(cold, 2.0 * hot))


@dataclass(frozen=True)
class Reads:
    """Samples of a dwave sampler, one row per read, in the order the reads ran.

    Attributes:
        samples: ``(reads, num_variables)`` 0/1, columns in variable-label order ``0 .. N-1``.
        energies: QUBO energy of each read.
        finish_s: annealing seconds (set-up excluded) from the first read's start to the end of
            each read (SA only; ``nan`` where unknown).
        calls: how many sampler calls the reads took (SA splits budgeted reads into chunks).
    """

    samples: np.ndarray
    energies: np.ndarray
    finish_s: np.ndarray
    calls: int = 1

    @classmethod
    def from_sampleset(cls, sampleset: Any, finish_s: Sequence[float] | None = None) -> Reads:
        """Unpack a dimod SampleSet with integer labels (aggregated rows are expanded)."""
        order = np.argsort(np.asarray(list(sampleset.variables), dtype=np.int64))
        record = sampleset.record
        counts = np.asarray(record.num_occurrences, dtype=np.int64)
        samples = np.repeat(np.asarray(record.sample, dtype=np.int8)[:, order], counts, axis=0)
        energies = np.repeat(np.asarray(record.energy, dtype=np.float64), counts)
        times = np.full(len(energies), np.nan) if finish_s is None else np.asarray(finish_s)
        return cls(samples, energies, times[: len(energies)])


def anneal_reads(
    bqm: Any,
    *,
    num_reads: int,
    num_sweeps: int,
    beta_range: tuple[float, float],
    seed: int | None,
    deadline: float | None = None,
    chunk: int = 16,
) -> Reads:
    """dwave-samplers SA, geometric schedule, recording when each read ends.

    Without a deadline all reads run in one call (with ``seed``, exactly the paper's run). With
    a ``time.perf_counter()`` deadline they run in chunks of ``chunk`` (dwave prepares every
    read's state up front: 1000 reads on an 8x8 field cost ~1 s before the first sweep), chunk
    ``k`` seeded from ``(seed, k)``, and stop before a read predicted to end past the deadline.
    """
    from dwave.samplers import SimulatedAnnealingSampler

    sampler = SimulatedAnnealingSampler()
    stop = _Deadline(deadline)
    parts: list[Reads] = []
    done = 0
    calls = 0
    sampling_s = 0.0  # annealing time of the earlier chunks, set-up excluded
    setup_s = 0.0
    while done < num_reads:
        # A new chunk costs dwave's set-up before its first read: start one only if the set-up
        # and one more read both fit (otherwise the limit would be overrun by a whole chunk's
        # start, not just by a read).
        if (
            deadline is not None
            and calls
            and time.perf_counter() + setup_s + stop.longest > deadline
        ):
            break
        size = num_reads if deadline is None else min(chunk, num_reads - done)
        sub_seed = seed
        if deadline is not None and seed is not None:
            sub_seed = int(np.random.SeedSequence([seed, calls]).generate_state(1)[0]) % 2**31
        marks: list[float] = []

        def interrupt(marks: list[float] = marks) -> bool:
            marks.append(time.perf_counter())
            return stop()

        call_start = time.perf_counter()
        sampleset = sampler.sample(
            bqm,
            num_reads=size,
            num_sweeps=num_sweeps,
            beta_range=beta_range,
            beta_schedule_type="geometric",
            seed=sub_seed,
            interrupt_function=interrupt,
        )
        # Read end times on the annealing clock: dwave's set-up (its "preprocessing") is not
        # search time, so it is taken out.
        setup_s = sampleset.info.get("timing", {}).get("preprocessing_ns", 0) * 1e-9
        finish = sampling_s + np.maximum(np.asarray(marks) - call_start - setup_s, 0.0)
        part = Reads.from_sampleset(sampleset, finish.tolist())
        parts.append(part)
        done += len(part.energies)
        calls += 1
        if finish.size:
            sampling_s = float(finish[-1])
        if stop.expired or len(part.energies) < size:
            break
    return Reads(
        np.concatenate([p.samples for p in parts]),
        np.concatenate([p.energies for p in parts]),
        np.concatenate([p.finish_s for p in parts]),
        calls,
    )


#: Fraction of a ``plan(time_limit_s=...)`` budget the reads may use.
SEARCH_FRACTION = 0.9
#: Seconds per QUBO term (``2 m^2 (m - 1) + m^2`` for ``m`` cells) of building the Amplify model
#: and exporting its penalty QUBO to a dimod BQM (10x10, 1.9 M terms: 0.5 s + 2.9 s on the
#: loaded 2-core box).
EXPORT_S_PER_TERM = 1.8e-6
#: Seconds per term of one dwave SA call's set-up before its first sweep (9x9: ~0.28 s).
CALL_S_PER_TERM = 3e-7
#: Seconds per term of one sweep of one read (9x9: 1000 sweeps ~0.28 s).
SWEEP_S_PER_TERM = 3e-10
#: The estimates above times this (a loaded machine runs up to ~2x slower than measured).
ESTIMATE_MARGIN = 1.5
#: Fewer sweeps than this in a budgeted read anneal nothing: the planner falls back to greedy.
MIN_SWEEPS = 10


def qubo_terms(m: int) -> int:
    """The number of terms of the path QUBO of ``m`` cells (one-hot and step couplings)."""
    return 2 * m * m * (m - 1) + m * m


def budget_sweeps(left_s: float, terms: int, num_sweeps: int) -> int:
    """The sweeps a read gets so that one dwave call of one read fits in ``left_s`` seconds.

    Capped at ``num_sweeps``; 0 when not even :data:`MIN_SWEEPS` fit (then no read is started:
    dwave cannot be interrupted inside a read).
    """
    usable = left_s / ESTIMATE_MARGIN - CALL_S_PER_TERM * terms
    fitting = int(usable / (SWEEP_S_PER_TERM * max(terms, 1))) if usable > 0 else 0
    sweeps = min(num_sweeps, fitting)
    return sweeps if sweeps >= min(MIN_SWEEPS, num_sweeps) else 0


class _Deadline:
    """Stop before a read that would end past the deadline.

    Called after every read; the next read is predicted to take as long as the longest so far
    (reads all run the same schedule), so a limit is overrun by at most the first read.
    """

    def __init__(self, deadline: float | None) -> None:
        self.deadline = deadline
        self.last = time.perf_counter()
        self.longest = 0.0
        self.expired = False

    def __call__(self) -> bool:
        now = time.perf_counter()
        self.longest = max(self.longest, now - self.last)
        self.last = now
        if self.deadline is not None and now + self.longest > self.deadline:
            self.expired = True
        return self.expired


#: Under stop-and-turn, fields of more targets than this are planned over swaths.
SWATH_MIN_TARGETS = 16
#: SA's swath windows (:class:`planners.decompose.swaths.SwathSettings` fields).
SA_SWATHS = {"window": 5, "max_window": 6, "window_step": 1}
#: Stop-and-turn on small fields: the swath candidate's share of the budget, and its seconds
#: when the planner has no budget (the paper's 1000 reads).
SWATH_SHARE = 0.2
SWATH_SMALL_S = 0.3


class SAPlanner:
    """Simulated annealing (or Tabu) on the exported penalty QUBO.

    Args:
        num_reads: independent annealing runs (the paper's 1000 samples).
        num_sweeps: sweeps per read (dwave's default 1000).
        seed: the paper's 25; ``plan(seed=...)`` overrides it.
        penalty: as for the ``qubo`` planner (default ``"shifted"``, the same QUBO).
        beta_range: ``(hot, cold)``; ``None`` uses :func:`default_beta_range`.
        sampler: ``"sa"`` or ``"tabu"`` (peer mode for the benchmark).
        time_limit_s: default budget for the whole call (``None``: run every read; for Tabu,
            0.1 s per read); with one, sweeps are cut to fit and a budget too short for the
            QUBO's export gives a greedy tour (module docstring).
        max_targets: size limit of the formulation.
        direct_max_targets: fields with more targets are planned by the decomposition of
            :mod:`planners.decompose` with dwave SA as the sub-QUBO solver (the same
            sub-problems the ``qubo`` planner gives the engine; ``num_reads`` is then per
            batched call, capped at 8).
        decompose: :class:`planners.decompose.DecomposeSettings` fields, as a dict.
        polish: the open-path decomposition's polish (``planners.base.POLISHES``; default
            ``"local-search"``: at 20x20 and 10 s it takes SA from +7-9% to +2.5-3.1% of LKH,
            docs/ga.md "Defaults"); ``sa-paper`` has none.
    """

    name = "sa"
    #: Missions: the sweep with SA loops above :data:`SWEEP_MIN_TARGETS`, split below.
    handles_limits = True

    def __init__(
        self,
        num_reads: int = 1000,
        num_sweeps: int = 1000,
        seed: int | None = 25,
        penalty: object = "shifted",
        beta_range: tuple[float, float] | None = None,
        sampler: str = "sa",
        time_limit_s: float | None = None,
        max_targets: int = FORMULATION_MAX_TARGETS,
        direct_max_targets: int = 100,
        decompose: dict[str, Any] | None = None,
        polish: str | None = "local-search",
    ) -> None:
        if not isinstance(sampler, str) or sampler not in SAMPLERS:
            raise ValueError(
                f"unknown sampler {describe(sampler)}; use one of {', '.join(SAMPLERS)}"
            )
        self.num_reads = check_positive_int(num_reads, "num_reads")
        self.num_sweeps = check_positive_int(num_sweeps, "num_sweeps")
        self.seed = check_seed(seed)
        resolve_penalty(penalty, np.array([[0.0, 1.0], [1.0, 0.0]]), 0)
        self.penalty = penalty
        if beta_range is not None:
            try:
                hot, cold = (float(b) for b in beta_range)
            except (TypeError, ValueError):
                raise ValueError(
                    f"beta_range must be two numbers (hot, cold), got {beta_range!r}"
                ) from None
            if not (0 < hot < cold and math.isfinite(cold)):
                raise ValueError(f"beta_range must satisfy 0 < hot < cold, got {beta_range!r}")
            beta_range = (hot, cold)
        self.beta_range = beta_range
        self.sampler = sampler
        self.time_limit_s = check_time_limit(time_limit_s, None)
        self.max_targets = check_positive_int(max_targets, "max_targets")
        self.direct_max_targets = check_positive_int(direct_max_targets, "direct_max_targets")
        self.decompose = check_mapping(decompose, "decompose")
        self.polish = check_polish(polish)
        make_settings(self.decompose)  # fail at construction on a bad setting
        # The sampler's first import (0.3 s quiet, seconds loaded) falls here, not in a budget;
        # without the qubo extra, plan() raises where it needs the sampler.
        with contextlib.suppress(ImportError):
            import dwave.samplers  # noqa: F401

    def _sub_solver(self) -> Any:
        """Dwave SA for batched sub-QUBOs: ``num_reads`` per call, capped at 8."""
        return DwaveSASolver(num_reads=min(self.num_reads, 8), num_sweeps=self.num_sweeps)

    def _plan_decomposed(self, field: Field, seed: int | None, limit: float | None) -> PlanResult:
        watch = Stopwatch()
        budget = limit if limit is not None else default_budget_s(field.n_targets)
        # Smaller sub-QUBOs than the engine's (3x3 tiles, windows of 8): single-flip SA on a
        # penalty QUBO rarely returns a feasible permutation of 20+ items in the time a batch
        # gets (measured at 20x20: most 5x5 tiles came back infeasible).
        settings = make_settings({**SA_OPEN_DECOMPOSE, **self.decompose}, self.polish)
        solver = self._sub_solver()
        return plan_decomposed(
            field,
            solver,
            settings,
            name=self.name,
            seed=seed,
            budget_s=budget,
            watch=watch,
            params={
                "sampler": "sa",
                "num_reads_per_call": solver.num_reads,
                "direct_max_targets": self.direct_max_targets,
            },
        )

    def _plan_mission(
        self, field: Field, seed: int | None, time_limit_s: float | None
    ) -> PlanResult:
        """A mission of sorties: the sweep with dwave SA loops above 16 targets, split below.

        The same rooms as ``qubo``'s (:mod:`planners.missions.sweep`, the decomposition with
        ``closed=True``), with SA as the sub-QUBO solver, so the two are compared on the same
        sub-problems; small fields plan the open path and split it.
        """

        def plan_open(fld: Field, **kwargs: Any) -> PlanResult:
            return SAPlanner.plan(self, fld, **kwargs)

        if field.n_targets <= SWEEP_MIN_TARGETS:
            result = route_first_split_second(
                plan_open, field, seed=seed, time_limit_s=time_limit_s
            )
            return dataclasses.replace(result, info={**result.info, "method": "open path, split"})
        watch = Stopwatch()
        seed = check_seed(seed) if seed is not None else self.seed
        budget = check_time_limit(time_limit_s, self.time_limit_s) or default_budget_s(
            field.n_targets
        )
        settings = make_settings({**SA_DECOMPOSE, **self.decompose})
        loops = DecompositionLoops(self._sub_solver(), settings, 0 if seed is None else seed)
        return plan_mission_by_sweep(
            field,
            loops,
            plan_open,
            name=self.name,
            seed=seed,
            budget_s=budget,
            watch=watch,
            loop_kind="the decomposition with dwave SA, closed",
            params={"sampler": "sa", "time_limit_s": budget, "seed": seed},
            swath_solver="dwave SA",
        )

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Export the QUBO, sample it, decode the lowest-energy feasible sample.

        ``info["objective"]`` says what was sampled: the distance QUBO, under either motion
        model (dwave-samplers takes quadratic models; the stop-and-turn terms are not given).
        """
        if isinstance(field, Field) and field.drone.limited:
            return self._plan_mission(field, seed, time_limit_s)
        turns = isinstance(field, Field) and field.drone.motion == "stop-and-turn"
        if turns and field.n_targets > SWATH_MIN_TARGETS and self.sampler == "sa":
            return self._plan_swaths(field, seed, time_limit_s)
        objective = "distance/speed proxy (travel_time_matrix QUBO)"
        if turns and self.sampler == "sa" and field.n_targets > 2:
            # the distance QUBO in most of the budget, the swath QUBO in the rest
            limit = check_time_limit(time_limit_s, self.time_limit_s)
            inner = None if limit is None else (1.0 - SWATH_SHARE) * limit
            result = self._plan(field, seed=seed, time_limit_s=inner)
            return self._with_swath_candidate(field, seed, limit, result)
        result = self._plan(field, seed=seed, time_limit_s=time_limit_s)
        if turns:
            objective += " (the field says stop-and-turn; the turn terms are not given to SA)"
        return dataclasses.replace(result, info={**result.info, "objective": objective})

    def _with_swath_candidate(
        self, field: Field, seed: int | None, limit: float | None, result: PlanResult
    ) -> PlanResult:
        """Stop-and-turn on a small field: the distance QUBO's tour or SA's swath QUBO tour.

        The swath QUBO (:mod:`planners.decompose.swaths`) is quadratic, so SA gets the
        stop-and-turn objective over swaths; the faster tour under
        :func:`agri_gym.costs.tour_time_s` is kept (``info["chosen"]``).
        """
        t0 = time.perf_counter()
        share = SWATH_SMALL_S if limit is None else max(0.01, limit - result.wall_time_s)
        solver = self._sub_solver()
        tour, sinfo = plan_swaths(
            field,
            solver,
            time_limit_s=share,
            seed=0 if seed is None else seed,
            settings=SwathSettings(**SA_SWATHS),
        )
        swath_s = tour_time_s(field, tour)
        base_s = tour_time_s(field, result.tour) if result.tour else math.inf
        info = {
            **result.info,
            "objective": "flight time under stop-and-turn: the distance QUBO's tour or the swath "
            "QUBO's (planners.decompose.swaths, quadratic: SA gets it whole), the faster kept",
            "swath_candidate": {
                "flight_time_s": swath_s,
                "swaths": sinfo["swaths"],
                "orientation": sinfo["orientation"],
                "time_limit_s": share,
            },
        }
        wall = result.wall_time_s + (time.perf_counter() - t0)
        if swath_s < base_s:
            solver_s = result.solver_time_s + float(sinfo["subproblems"]["solver_s"])
            info.update(chosen="swaths", feasible=True)
            return PlanResult(tour, wall, solver_s, self.name, info)
        info["chosen"] = "distance QUBO"
        return dataclasses.replace(result, wall_time_s=wall, info=info)

    def _plan_swaths(
        self, field: Field, seed: int | None, time_limit_s: float | None
    ) -> PlanResult:
        """Stop-and-turn: the swath QUBOs of :mod:`planners.decompose.swaths`, sampled by SA.

        The swath model is quadratic, so dwave-samplers gets the whole stop-and-turn objective
        over swaths. Windows are shorter than the engine's (5 swaths, at most 6: 10-12 items),
        because single-flip SA on a penalty QUBO rarely returns a feasible permutation of
        many more items in the time a round gets.
        """
        watch = Stopwatch()
        seed = check_seed(seed) if seed is not None else self.seed
        limit = check_time_limit(time_limit_s, self.time_limit_s)
        budget = limit if limit is not None else default_budget_s(field.n_targets)
        solver = self._sub_solver()
        return plan_swath_tour(
            field,
            solver,
            name=self.name,
            seed=seed,
            budget_s=budget,
            watch=watch,
            params={"sampler": "sa", "num_reads_per_call": solver.num_reads},
            objective=(
                "flight time under stop-and-turn over swaths (the swath QUBO is quadratic: "
                "SA gets it whole; planners.decompose.swaths)"
            ),
            settings=SwathSettings(**SA_SWATHS),
        )

    def _plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        watch = Stopwatch()
        seed = check_seed(seed) if seed is not None else self.seed
        limit = check_time_limit(time_limit_s, self.time_limit_s)
        if isinstance(field, Field) and field.n_targets > self.direct_max_targets:
            if self.sampler != "sa":
                raise ValueError(
                    f"sampler {self.sampler!r} has no decomposition; fields of more than "
                    f"{self.direct_max_targets} targets need sampler='sa'"
                )
            return self._plan_decomposed(field, seed, limit)
        # The travel times first (cheap): the Amplify model and its export cost seconds at
        # 10x10, so they are built only when they and a read fit the budget.
        form = build_formulation(
            field, self.penalty, max_targets=self.max_targets, build_model=False
        )
        params: dict[str, Any] = {
            "sampler": self.sampler,
            "num_reads": self.num_reads,
            "seed": seed,
            "penalty": form.penalty.as_dict(),
            "time_limit_s": limit,
            "max_targets": self.max_targets,
        }
        if form.size == 0:
            trivial = {"feasible": True, "repaired": False, "params": params}
            return PlanResult((field.start,), watch.wall_s, 0.0, self.name, trivial)
        terms = qubo_terms(form.size)
        if limit is not None:
            left = SEARCH_FRACTION * limit - watch.wall_s
            export_est = ESTIMATE_MARGIN * EXPORT_S_PER_TERM * terms
            if self.sampler == "sa":
                sweeps = budget_sweeps(left - export_est, terms, self.num_sweeps)
                fits = sweeps > 0
            else:
                fits = left - export_est > 0.001 * self.num_reads
            if not fits:
                why = (
                    f"the QUBO's export (~{export_est:.2f} s estimated) and one read do not fit "
                    f"the {limit:g} s budget"
                )
                return self._fallback(form, watch, params, why)
        form = build_formulation(field, self.penalty, max_targets=self.max_targets)
        t0 = time.perf_counter()
        qubo = form.penalty_qubo()
        bqm = qubo.to_bqm()
        export_s = time.perf_counter() - t0

        calls = 0
        if self.sampler == "sa":
            beta = self.beta_range or default_beta_range(form)
            params.update(num_sweeps=self.num_sweeps, beta_range=list(beta), schedule="geometric")
            # 10% of the budget stays back for decoding the reads and for a read that a loaded
            # machine stretches past the prediction.
            deadline = None if limit is None else watch.started + SEARCH_FRACTION * limit
            sweeps = self.num_sweeps
            if deadline is not None:
                # One read cannot be interrupted: its sweeps are cut so that it fits what is left.
                sweeps = budget_sweeps(deadline - time.perf_counter(), terms, self.num_sweeps)
                if sweeps == 0:
                    why = f"no read fits the {limit:g} s budget after the export ({export_s:.2f} s)"
                    return self._fallback(form, watch, params, why)
            params["num_sweeps_used"] = sweeps
            with watch.solver():
                reads = anneal_reads(
                    bqm,
                    num_reads=self.num_reads,
                    num_sweeps=sweeps,
                    beta_range=beta,
                    seed=seed,
                    deadline=deadline,
                )
            calls = reads.calls
        else:
            # dwave-samplers is the optional qubo extra
            from dwave.samplers import TabuSampler

            # The budget is shared by the reads; without one each read gets the paper's 100 ms.
            timeout_s = (
                0.1
                if limit is None
                else max(SEARCH_FRACTION * limit - watch.wall_s, 0.0) / self.num_reads
            )
            params.update(timeout_ms_per_read=timeout_s * 1000.0)
            with watch.solver():
                sampleset = TabuSampler().sample(
                    bqm,
                    num_reads=self.num_reads,
                    timeout=max(1, round(timeout_s * 1000.0)),
                    seed=seed,
                )
            reads = Reads.from_sampleset(sampleset)
            calls = 1
        samples, energies = reads.samples, reads.energies
        m = form.size
        tours = [form.decode(x.reshape(m, m)) for x in samples]
        ok = np.array([t is not None for t in tours])
        reads_done = len(tours)
        info: dict[str, Any] = {
            "params": params,
            "num_variables": form.num_variables,
            "num_couplings": len(qubo.quad),
            "build_time_s": form.build_time_s,
            "export_time_s": export_s,
            "reads_done": reads_done,
            "dwave_calls": calls,
            "feasible_fraction": float(ok.mean()) if reads_done else 0.0,
            "best_energy": float(energies.min()) if energies.size else math.inf,
            "repaired": False,
        }
        if ok.any():
            best = int(np.flatnonzero(ok)[np.argmin(energies[ok])])
            found = tours[best]
            tour: tuple[int, ...] = () if found is None else found
            info.update(feasible=True, energy=float(energies[best]))
            return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)
        # No read decodes: the lowest-energy one (penalty included) is repaired greedily, or a
        # greedy insertion tour is taken where faster, so a plan always has a tour (labelled).
        tour = greedy_repair(np.zeros((m, m)), field.start, form.cells, form.times, field)
        fallback = "greedy insertion (no read decoded)" if reads_done else "greedy insertion"
        if reads_done:
            best_read = samples[int(np.argmin(energies))].reshape(m, m)
            repaired = greedy_repair(best_read, field.start, form.cells, form.times, field)
            if tour_time_s(field, repaired) < tour_time_s(field, tour):
                tour, fallback = repaired, "greedy repair of the lowest-energy read"
        info.update(feasible=True, repaired=True, sample_feasible=False, fallback=fallback)
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _fallback(
        self, form: QuboFormulation, watch: Stopwatch, params: dict[str, Any], why: str
    ) -> PlanResult:
        """A greedy insertion tour when the budget cannot hold the QUBO's export and a read."""
        m = form.size
        field = form.field
        tour = greedy_repair(np.zeros((m, m)), field.start, form.cells, form.times, field)
        info: dict[str, Any] = {
            "params": params,
            "num_variables": form.num_variables,
            "build_time_s": form.build_time_s,
            "reads_done": 0,
            "dwave_calls": 0,
            "feasible_fraction": 0.0,
            "feasible": True,
            "repaired": True,
            "sample_feasible": False,
            "fallback": f"greedy insertion: {why}",
        }
        return PlanResult(tour, watch.wall_s, 0.0, self.name, info)
