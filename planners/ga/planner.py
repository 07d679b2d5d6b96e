"""The paper's genetic-algorithm baseline, on pygad, with permutation-aware operators.

Encoding: a chromosome is a permutation of the ``n - 1`` non-start targets (gene ``g`` stands
for the ``g``-th non-start entry of ``field.targets``); the start is fixed in front and never
moves. Fitness is ``(1 / T) ** fitness_power`` with ``T`` the open tour's flight time summed
from :func:`agri_gym.travel_time_matrix` legs, evaluated for the whole population in one numpy
call (pygad's ``fitness_batch_size``).

The defaults are the project's best configuration at every field size (the long-tour operators
``gx``, population 32, 16 parents; measured in docs/ga.md, "Defaults"). The paper's settings are
:data:`PAPER_PARAMS`, the labelled variant ``planners.make("ga-paper")``: population 512
(``sol_per_pop``), 10 parents mating (``num_parents_mating``), mutation probability 0.2, 1000
generations, order crossover, and pygad's own defaults for what the paper does not say
(elitism 1). The paper also lists an "adjusted power
coefficient" of 1.0, which has no pygad counterpart. We read it as the exponent applied to the
fitness, ``fitness = (1 / T) ** p``: with steady-state selection only the fitness *order*
matters, so ``p = 1.0`` is exactly plain ``1 / T``; the parameter is kept (``fitness_power``)
because it does change roulette/stochastic-universal selection pressure.

Parent selection (``parent_selection=``): ``"distinct"`` (default) is pygad's steady-state
selection (the ``num_parents_mating`` fittest) taken over *distinct* chromosomes. With plain
``"sss"`` the population fills with clones of the best tour within a few dozen generations,
the 10 "parents" are copies of one another and crossover becomes a no-op (measured: 6x6
+1.2..3.6%, 8x8 +1.3..2.6% with sss vs optimal / +0..2% with distinct, 3 seeds each). Any
pygad selection name (``"sss"``, ``"rws"``, ``"tournament"``, ...) can be asked for instead.

Two operator families (``operators=``):

* ``"ox"`` (the paper's) / ``"pmx"``: order crossover or partially-mapped crossover, and a
  mutation (``mutation=``): ``"mixed"`` (default: half inversions, i.e. 2-opt moves, half
  or-opt moves of a 1-3 gene segment), ``"inversion"``, ``"insertion"`` or ``"swap"``; passed
  to pygad as callables (``crossover_type=``/``mutation_type=``) and vectorised over the whole
  offspring batch. Every child is a permutation by construction, so pygad's (slow) duplicate
  repair never runs. ``mutation_probability`` is read per *child*: each child gets one move
  with that probability (a per-gene reading would apply ~7 moves to a 6x6 child and destroy
  what the crossover kept).
* ``"pygad"``: the paper-faithful plain pygad run for the reproduction table: pygad's own
  single-point crossover, random mutation (per-gene probability 0.2, by replacement) over
  ``gene_space = range(n - 1)``, ``allow_duplicate_genes=False`` so that pygad's repair makes
  children permutations again, and pygad's ``"sss"`` selection unless asked otherwise. It runs
  ~1-3 s per generation on 6x6 here (pygad's duplicate repair, ~100x the ``ox`` mode), so use
  it with a time limit. A chromosome that pygad's repair leaves with a duplicate is penalised
  (it is not a tour) and can never be returned.

* ``"gx"`` (default): the GA for long tours (real field sizes), in
  :mod:`planners.ga.long_tour` with its kernels in :mod:`planners.ga.crossover_kernels` and
  :mod:`planners.search`: nearest-neighbour seeding, greedy edge crossover repaired on the
  candidate lists, a candidate-list kick plus improving 2-opt / or-opt moves as the mutation,
  and an optional ``polish`` (a labelled classical variant). :data:`SCALE_PARAMS` are its
  measured settings; see docs/ga.md.

Randomness: pygad gets ``random_seed`` (its parent selection and built-in operators draw from
its own generators) and our operators draw from a numpy Generator made from the same seed, so
the same seed gives the same tour unless a ``time_limit_s`` stops the run early (then the number
of generations depends on the clock).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from agri_gym.checks import check_choice, check_int, check_seed, check_time_limit, describe
from agri_gym.costs import tour_time_s, travel_time_matrix
from agri_gym.field import Field
from agri_gym.tour import score_tour
from planners.base import (
    DENSE_BUDGET_SHARE,
    OutOfTime,
    PlanResult,
    Stopwatch,
    default_budget_s,
    dense_estimate_s,
)
from planners.ga import crossover_kernels as _crossover_kernels
from planners.ga.deadline import Deadline, deadline_ga
from planners.ga.long_tour import GALoops, run_long
from planners.ga.operators import (
    MUTATION_OPS,
    MUTATIONS,
    OPERATORS,
    PARENT_SELECTIONS,
    distinct_parents,
    order_crossover,
    pmx_crossover,
)
from planners.missions.route_first import route_first_split_second
from planners.missions.splitting import check_objective
from planners.missions.sweep import SWEEP_MIN_TARGETS, plan_mission_by_sweep
from planners.search.legs import leg_costs

__all__ = ["OBJECTIVE_PAPER", "OBJECTIVE_TURNS", "PAPER_PARAMS", "SCALE_PARAMS", "GAPlanner"]

# numba dispatchers: their call signatures are invisible to mypy.
crossover_kernels: Any = _crossover_kernels


#: The long-tour settings measured in scripts/bench_ga.py (the paper's 512/10 run too few
#: generations at 50x50 in 60 s): the defaults, ``planners.make("ga")`` (docs/ga.md, "Defaults").
SCALE_PARAMS: dict[str, Any] = {"operators": "gx", "population": 32, "parents": 16}
#: The paper's exact settings (population 512, 10 parents, mutation 0.2, 1000 generations, order
#: crossover): the labelled variant ``planners.make("ga-paper")`` the paper-reproduction bench runs.
PAPER_PARAMS: dict[str, Any] = {
    "operators": "ox",
    "population": 512,
    "parents": 10,
    "mutation_probability": 0.2,
    "generations": 1000,
}
#: population and parents when not given: the long-tour GA's, else the paper's.
_POPULATION = {"gx": (32, 16)}
_PAPER_POPULATION = (512, 10)


_KERNELS_WARM = False


def _warm_kernels() -> None:
    """Compile (or load from numba's cache) the long-tour kernels, once per process.

    Done when a ``gx`` planner is made, not in ``plan()``: a first compile takes ~5 s here,
    which would overrun a short budget (a 5 s ``plan()`` on 20x20 took 10.5 s on a cold
    cache); with it out of the way the first call honours its budget like every other.
    """
    global _KERNELS_WARM
    if _KERNELS_WARM:
        return
    _KERNELS_WARM = True
    tiny = Field.rectangle(3, 4)
    GAPlanner(operators="gx", population=4, parents=2, generations=2).plan(tiny, seed=0)


class _Tracker:
    """Mutable run state shared by the pygad callbacks of one plan() call."""

    def __init__(self) -> None:
        self.cost = math.inf
        self.genes: np.ndarray | None = None
        self.generation = 0
        self.best_generation = 0
        self.last_t = time.perf_counter()


@dataclass(frozen=True)
class GAPlanner:
    """Genetic algorithm (pygad) over permutations of the non-start targets.

    The defaults are the project's best configuration (measured, docs/ga.md "Defaults"): the
    long-tour operators ``gx`` with :data:`SCALE_PARAMS`; the paper's exact settings are
    :data:`PAPER_PARAMS` (``planners.make("ga-paper")``).

    Attributes:
        population: solutions per population (pygad ``sol_per_pop``); ``None``: 32 for ``gx``,
            the paper's 512 for the other operators.
        parents: parents mating per generation (pygad ``num_parents_mating``); ``None``: 16 for
            ``gx``, the paper's 10 for the other operators.
        mutation_probability: per child for ``ox``/``pmx``, per gene for ``pygad`` (0.2).
        generations: generations to run (pygad ``num_generations``; the paper's 1000).
        operators: ``"gx"`` (the default: long tours, :mod:`planners.ga.long_tour`), ``"ox"``
            (the paper's), ``"pmx"`` or ``"pygad"`` (see the module docstring).
        mutation: ``"mixed"``, ``"inversion"``, ``"insertion"`` or ``"swap"`` (``ox``/``pmx``
            only; ``None``: ``"mixed"``, and pygad's ``"random"`` in the ``pygad`` mode).
        fitness_power: the paper's "adjusted power coefficient": fitness = (1/T) ** power.
        keep_elitism: best solutions copied unchanged to the next generation (pygad's 1).
        parent_selection: ``"distinct"`` or a pygad ``parent_selection_type``; ``None``:
            ``"distinct"``, and pygad's default ``"sss"`` in the ``pygad`` mode.
        candidates: ``gx``: nearest targets per target in the candidate lists.
        local_passes: ``gx``: sweeps of improving candidate-list moves per child (0: none).
        seed_noise: ``gx``: probability of the second-nearest step in the seeding tours.
        polish: ``gx``: 2-opt / or-opt to convergence after the GA (a labelled variant).
        dense_max_targets: ``gx``: largest field that gets the dense travel-time matrix.
        objective: ``"time"`` (the default) or ``"energy"`` (``planners.make("ga",
            objective="energy")`` sets it, and re-splits and polishes after): a mission of
            sorties is then also planned by the sweep, each sector's loop evolved with its exact
            sortie energy as the fitness (:class:`~planners.search.tour_costs.LoopEnergyCost`)
            and the sweep's ``K`` picked by energy, beside the time mission, the lower in energy
            kept (the paper's model above 3 targets; stop-and-turn up to
            :data:`ENERGY_SWEEP_TURNS_MAX_TARGETS` targets or untimed); ``info["fitness"]``
            says which fitness ran.
    """

    population: int | None = None
    parents: int | None = None
    mutation_probability: float = 0.2
    generations: int = 1000
    operators: str = "gx"
    mutation: str | None = None
    fitness_power: float = 1.0
    keep_elitism: int = 1
    parent_selection: str | None = None
    candidates: int = 10
    local_passes: int = 1
    seed_noise: float = 0.1
    polish: bool = False
    dense_max_targets: int = 2500
    objective: str = "time"
    name: str = field(default="ga", init=False)
    #: Missions: the sweep with closed GA loops (``gx``, paper motion), split otherwise.
    handles_limits: ClassVar[bool] = True
    #: Objectives it plans its mission for (``planners.make`` passes ``objective`` on).
    plans_objectives: ClassVar[tuple[str, ...]] = ("time", "energy")

    def __post_init__(self) -> None:
        check_choice(self.operators, "operators", OPERATORS)
        check_objective(self.objective)
        pop_default, parents_default = _POPULATION.get(self.operators, _PAPER_POPULATION)
        given_pop = pop_default if self.population is None else self.population
        given_parents = parents_default if self.parents is None else self.parents
        population = check_int(given_pop, "population", 2)
        parents = check_int(given_parents, "parents", 1)
        if parents > population:
            raise ValueError(f"parents ({parents}) must not exceed population ({population})")
        generations = check_int(self.generations, "generations", 1)
        elitism = check_int(self.keep_elitism, "keep_elitism", 0)
        if elitism >= population:
            raise ValueError(
                f"keep_elitism ({elitism}) must be below population ({population}) so that "
                "offspring are made"
            )
        p = self.mutation_probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise ValueError(f"mutation_probability must be a number in [0, 1], got {p!r}")
        power = self.fitness_power
        if (
            isinstance(power, bool)
            or not isinstance(power, (int, float))
            or not math.isfinite(power)
            or power <= 0
        ):
            raise ValueError(f"fitness_power must be a positive number, got {power!r}")
        check_int(self.candidates, "candidates", 1)
        check_int(self.local_passes, "local_passes", 0)
        check_int(self.dense_max_targets, "dense_max_targets", 0)
        noise = self.seed_noise
        if isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise <= 1:
            raise ValueError(f"seed_noise must be a number in [0, 1], got {noise!r}")
        if not isinstance(self.polish, bool):
            raise ValueError(f"polish must be True or False, got {self.polish!r}")
        if self.polish and self.operators != "gx":
            raise ValueError("polish=True needs operators='gx'")
        if self.mutation is not None and not isinstance(self.mutation, str):
            raise ValueError(f"mutation must be a name or None, got {describe(self.mutation)}")
        plain = self.operators == "pygad"
        if plain and self.mutation not in (None, "random"):
            raise ValueError(
                f"mutation={self.mutation!r} needs operators='ox' or 'pmx'; the plain pygad mode "
                "uses pygad's own 'random' mutation"
            )
        mutation = "random" if plain else self.mutation or "mixed"
        if self.operators == "gx" and self.mutation not in (None, "kick"):
            raise ValueError(
                f"mutation={self.mutation!r}: operators='gx' has its own mutation, 'kick' "
                "(a random candidate 2-opt move, then the improving local passes)"
            )
        if self.operators == "gx":
            mutation = "kick"
        elif not plain:
            check_choice(mutation, "mutation", MUTATIONS)
        if self.parent_selection is not None and not isinstance(self.parent_selection, str):
            raise ValueError(
                f"parent_selection must be a name or None, got {describe(self.parent_selection)}"
            )
        selection = self.parent_selection or ("sss" if plain else "distinct")
        check_choice(selection, "parent_selection", PARENT_SELECTIONS)
        object.__setattr__(self, "mutation", mutation)
        object.__setattr__(self, "parent_selection", selection)
        for key, value in (
            ("population", population),
            ("parents", parents),
            ("generations", generations),
            ("keep_elitism", elitism),
            ("mutation_probability", float(p)),
            ("fitness_power", float(power)),
            ("candidates", int(self.candidates)),
            ("local_passes", int(self.local_passes)),
            ("dense_max_targets", int(self.dense_max_targets)),
            ("seed_noise", float(noise)),
        ):
            object.__setattr__(self, key, value)
        if self.operators == "gx":
            _warm_kernels()

    @property
    def params(self) -> dict[str, Any]:
        """The effective settings, JSON-serialisable."""
        out = asdict(self)
        out.pop("name")
        return out

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Evolve a tour of ``field``; ``time_limit_s`` stops between generations."""
        if not isinstance(field, Field):
            raise ValueError(f"expected an agri_gym.Field, got {type(field).__name__}")
        seed = check_seed(seed)
        limit = check_time_limit(time_limit_s, None)
        if field.drone.limited:
            check_objective(self.objective, field)
            return self._plan_mission(field, seed, limit)
        watch = Stopwatch()
        if self.operators == "gx" and field.n_targets > 3:
            return self._plan_long(field, seed, limit, watch)
        if limit is not None and dense_estimate_s(field) > DENSE_BUDGET_SHARE * limit:
            return self._plan_without_matrix(field, seed, limit, watch)
        times = travel_time_matrix(field)
        start_pos = int(field.target_position[field.start])
        others = np.array([k for k in range(field.n_targets) if k != start_pos], dtype=np.int64)
        m = others.size
        seed_seq = np.random.SeedSequence(seed)
        rng = np.random.default_rng(seed_seq)
        turns = field.drone.motion == "stop-and-turn"
        info: dict[str, Any] = {
            "params": self.params,
            "seed": seed,
            "objective": OBJECTIVE_TURNS if turns else OBJECTIVE_PAPER,
        }

        if m <= 2:
            # Fewer than 3 genes leave nothing for crossover to mix: enumerate instead.
            with watch.solver():
                order = min(
                    (list(range(m)), list(range(m))[::-1]),
                    key=lambda genes: _path_cost(times, start_pos, others, genes),
                )
            tour = (int(field.start), *(int(field.targets[others[g]]) for g in order))
            info.update(feasible=True, generations_run=0, enumerated=True)
            return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

        import pygad

        t_start = np.ascontiguousarray(times[start_pos, others])
        # Genes index ``others``; no (m x m) copy of the matrix (0.8 GB at 10,000 targets).
        t_others = times
        # Worse than any permutation: a duplicate-carrying chromosome is not a tour.
        dup_penalty = float(times.max()) * (m + 1) + 1.0
        power = self.fitness_power
        track = _Tracker()

        # The budget is for the whole call: the matrix and the set-up above count too.
        deadline = None if limit is None else watch.started + 0.97 * limit
        clock = Deadline(deadline)

        def costs(genes: np.ndarray) -> np.ndarray:
            """The tours' costs; fewer than asked for when the clock ran out (one at least)."""
            g = genes.astype(np.int64, copy=False)
            pos = others[g]
            if turns:
                # the exact objective under the model, one tour at a time: a long loop at
                # real field sizes, so the clock is read between tours
                targets = field.targets
                done: list[float] = []
                for p in pos:
                    if done and clock.passed():
                        break
                    done.append(tour_time_s(field, targets[np.concatenate([[start_pos], p])]))
                total = np.array(done)
                g = g[: total.size]
            else:
                total = t_start[g[:, 0]] + t_others[pos[:, :-1], pos[:, 1:]].sum(axis=1)
            if self.operators == "pygad":
                srt = np.sort(g, axis=1)
                dups = (srt[:, 1:] == srt[:, :-1]).sum(axis=1)
                total = total + dup_penalty * dups
            return total

        def fitness(_ga: Any, solutions: np.ndarray, _idx: Any) -> np.ndarray:
            c = costs(np.asarray(solutions))
            k = int(np.argmin(c))
            if c[k] < track.cost and c[k] < dup_penalty:
                track.cost = float(c[k])
                track.genes = np.array(solutions[k], dtype=np.int64)
                track.best_generation = track.generation
            if c.size < len(solutions):
                raise OutOfTime  # the best tour seen so far is kept in ``track``
            return np.asarray((1.0 / c) ** power, dtype=float)

        def crossover(parents: np.ndarray, size: tuple[int, int], _ga: Any) -> np.ndarray:
            par = np.asarray(parents, dtype=np.int64)
            i = rng.integers(0, par.shape[0], size=size[0])
            j = rng.integers(0, par.shape[0], size=size[0])
            op = order_crossover if self.operators == "ox" else pmx_crossover
            return op(par[i], par[j], rng)

        def mutate(offspring: np.ndarray, _ga: Any) -> np.ndarray:
            children = np.array(offspring, dtype=np.int64)
            rows = np.flatnonzero(rng.random(children.shape[0]) < self.mutation_probability)
            if rows.size:
                MUTATION_OPS[str(self.mutation)](children, rows, rng)
            return children

        def select(fit: np.ndarray, k: int, ga: Any) -> tuple[np.ndarray, np.ndarray]:
            return distinct_parents(fit, np.asarray(ga.population), k)

        def on_generation(_ga: Any) -> str | None:
            track.generation += 1
            now = time.perf_counter()
            step, track.last_t = now - track.last_t, now
            # Stop when one more generation would overrun the deadline; 1.5x because a loaded
            # machine stretches one generation more than the average.
            if deadline is not None and now + 1.5 * step >= deadline:
                return "stop"
            return None

        initial = rng.permuted(
            np.tile(np.arange(m, dtype=np.int64), (int(self.population or 0), 1)), axis=1
        )
        pygad_seed = int(seed_seq.generate_state(1)[0])
        common: dict[str, Any] = {
            "num_generations": self.generations,
            "num_parents_mating": self.parents,
            "fitness_func": fitness,
            "fitness_batch_size": self.population,
            "initial_population": initial,
            "gene_type": int,
            "parent_selection_type": (
                select if self.parent_selection == "distinct" else self.parent_selection
            ),
            "keep_elitism": self.keep_elitism,
            "on_generation": on_generation,
            "random_seed": pygad_seed,
            "suppress_warnings": True,
        }
        if self.operators == "pygad":
            common.update(
                crossover_type="single_point",
                mutation_type="random",
                mutation_probability=self.mutation_probability,
                mutation_by_replacement=True,
                # A range, not a list: pygad's by-space duplicate search is ~6x slower on a list.
                gene_space={"low": 0, "high": m, "step": 1},
                allow_duplicate_genes=False,
            )
        else:
            common.update(crossover_type=crossover, mutation_type=mutate)

        ga: Any = None
        with watch.solver():
            try:
                # pygad, with the clock read inside its long loops (planners.ga.deadline)
                ga = deadline_ga(pygad.GA, clock)(**common)
                ga.run()
            except OutOfTime:
                pass  # the deadline passed inside a generation: the best tour seen is kept
        completed = track.generation if ga is None else int(ga.generations_completed)
        info.update(
            generations_run=completed,
            best_generation=track.best_generation,
            pygad_version=str(pygad.__version__),
            pygad_seed=pygad_seed,
            stopped_by_time_limit=completed < self.generations,
            stopped_inside_generation=clock.hit,
        )
        if track.genes is None:
            # stopped before pygad evaluated a tour (its set-up checks every initial chromosome
            # for duplicates: 1.5 s at 525 targets): the best initial one the clock allows
            first = costs(initial)
            track.genes = np.array(initial[int(np.argmin(first))], dtype=np.int64)
            info["fallback"] = (
                f"the deadline passed before pygad's first generation: the best of "
                f"{first.size} initial chromosome(s)"
            )
        genes = track.genes
        if genes is None or len(set(genes.tolist())) != m:
            info["feasible"] = False
            return PlanResult((), watch.wall_s, watch.solver_s, self.name, info)
        tour = (int(field.start), *(int(field.targets[others[g]]) for g in genes))
        info["feasible"] = True
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _plan_mission(self, field: Field, seed: int | None, limit: float | None) -> PlanResult:
        """A mission of sorties: the sweep with closed GA loops, or the open path split.

        With ``operators="gx"`` under the paper's motion model and above
        :data:`~planners.missions.sweep.SWEEP_MIN_TARGETS` targets:
        :func:`~planners.missions.sweep.plan_by_sweep`, each sector a loop home evolved by the
        long-tour GA (:class:`~planners.ga.long_tour.GALoops`)
        in the budget (``limit``, or :func:`planners.base.default_budget_s` without one).
        Otherwise route first, split second
        (:func:`planners.missions.route_first.route_first_split_second`).
        ``objective="energy"``: :meth:`_plan_energy_mission` under the paper's motion model, and
        under stop-and-turn up to :data:`ENERGY_SWEEP_TURNS_MAX_TARGETS` targets or without a
        time limit; above, the time mission with the whole budget (``info["fitness"]`` says so).
        """
        if self.objective == "energy" and self.operators == "gx" and field.n_targets > 3:
            small = field.n_targets <= ENERGY_SWEEP_TURNS_MAX_TARGETS or limit is None
            if field.drone.motion == "paper" or small:
                return self._plan_energy_mission(field, seed, limit)
            result = self._plan_mission_for(field, seed, limit, sweep_energy=False)
            why = (
                f"flight time of the open path (split after): no energy sweep under stop-and-turn "
                f"above {ENERGY_SWEEP_TURNS_MAX_TARGETS} targets with a time limit"
            )
            return replace(result, info={**result.info, "fitness": why})
        return self._plan_mission_for(field, seed, limit, sweep_energy=False)

    def _plan_mission_for(
        self, field: Field, seed: int | None, limit: float | None, *, sweep_energy: bool
    ) -> PlanResult:
        """The sweep (``sweep_energy``: its loops evolved for energy) or the open path split."""
        time_self = replace(self, objective="time")

        def plan_open(fld: Field, **kwargs: Any) -> PlanResult:
            return GAPlanner.plan(time_self, fld, **kwargs)

        sweeps = self.operators == "gx" and (
            (field.drone.motion == "paper" and field.n_targets > SWEEP_MIN_TARGETS) or sweep_energy
        )
        if not sweeps:
            result = route_first_split_second(plan_open, field, seed=seed, time_limit_s=limit)
            fitness = "flight time of the open path (split after)"
            return replace(result, info={**result.info, "fitness": fitness})
        watch = Stopwatch()
        budget = limit if limit is not None else default_budget_s(field.n_targets)
        result = plan_mission_by_sweep(
            field,
            GALoops(
                self, 0 if seed is None else seed, objective="energy" if sweep_energy else "time"
            ),
            plan_open,
            name=self.name,
            seed=seed,
            budget_s=budget,
            watch=watch,
            loop_kind="the long-tour GA, closed",
            params={**self.params, "time_limit_s": budget, "seed": seed},
            objective="energy" if sweep_energy else "time",
        )
        loops = "sortie energy (J)" if sweep_energy else "flight time of each loop"
        swept = result.info.get("method") != "open path, split"
        fitness = f"sweep loops: {loops}" if swept else "flight time of the open path (split after)"
        return replace(result, info={**result.info, "fitness": fitness})

    def _plan_energy_mission(
        self, field: Field, seed: int | None, limit: float | None
    ) -> PlanResult:
        """The mission of least energy of two: the GA's time mission and its energy sweep.

        The time mission (the planner with ``objective="time"``, half the budget) and the sweep
        whose loops are evolved for their exact sortie energy (the rest); the one the scorer
        prices lower in energy is kept (valid first), so it never uses more energy than the time
        mission the same budget would give. ``info["fitness"]`` names the one kept and
        ``info["energy_candidates"]`` the two energies (Wh).
        """
        t0 = time.perf_counter()
        first = None if limit is None else 0.5 * limit
        timed = replace(self, objective="time")._plan_mission(field, seed, first)
        left = None if limit is None else max(0.05, limit - (time.perf_counter() - t0))
        energy = self._plan_mission_for(field, seed, left, sweep_energy=True)
        picks: list[tuple[bool, float, PlanResult]] = []
        for result in (timed, energy):
            score = score_tour(field, result.tour) if result.tour else None
            valid = score is not None and score.valid
            wh = float(score.energy_wh) if valid and score and score.energy_wh else math.inf
            picks.append((valid, wh, result))
        best = min(picks, key=lambda p: (not p[0], p[1]))[2]
        info = {
            **best.info,
            "energy_candidates": {
                f"time mission ({timed.info.get('fitness')})": picks[0][1],
                f"energy sweep ({energy.info.get('fitness')})": picks[1][1],
            },
            "fitness": best.info.get("fitness"),
            "kept": "time mission" if best is timed else "energy sweep",
        }
        solver = timed.solver_time_s + energy.solver_time_s
        return PlanResult(best.tour, time.perf_counter() - t0, solver, self.name, info)

    def _plan_without_matrix(
        self, field: Field, seed: int | None, limit: float, watch: Stopwatch
    ) -> PlanResult:
        """The plain nearest-neighbour tour on candidate lists, labelled: no GA fits ``limit``.

        The ``ox``, ``pmx`` and ``pygad`` modes need the dense travel-time matrix, which at
        real parcel sizes takes longer to build than a short budget (95 s at 15,434 targets).
        """
        with watch.solver():
            legs = leg_costs(field, self.candidates, 0)
            start_pos = int(field.target_position[field.start])
            draws = np.ones((1, field.n_targets))  # the plain nearest neighbour, no noise
            order = crossover_kernels.nn_tours(*legs.args(), start_pos, draws, 0.0)[0]
        info: dict[str, Any] = {
            "params": self.params,
            "seed": seed,
            "feasible": True,
            "generations_run": 0,
            "stopped_by_time_limit": True,
            "fallback": (
                f"nearest neighbour on {legs.cand.shape[1]} candidates, no GA: the dense matrix "
                f"of {field.n_targets} targets would take ~{dense_estimate_s(field):.0f} s of "
                f"the {limit:g} s budget"
            ),
        }
        tour = tuple(int(c) for c in field.targets[order])
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)

    def _plan_long(
        self, field: Field, seed: int | None, limit: float | None, watch: Stopwatch
    ) -> PlanResult:
        deadline = None if limit is None else time.perf_counter() - watch.wall_s + limit
        seed_seq = np.random.SeedSequence(seed)
        rng = np.random.default_rng(seed_seq)
        pygad_seed = int(seed_seq.generate_state(1)[0])
        with watch.solver():
            best, extra = run_long(self, field, rng, pygad_seed, deadline, distinct_parents)
        info: dict[str, Any] = {"params": self.params, "seed": seed, "pygad_seed": pygad_seed}
        info.update(extra)
        info["objective"] = (
            OBJECTIVE_TURNS if field.drone.motion == "stop-and-turn" else OBJECTIVE_PAPER
        )
        valid = best.size == field.n_targets and np.unique(best).size == best.size
        info["feasible"] = bool(valid)
        tour = tuple(int(c) for c in field.targets[best]) if valid else ()
        return PlanResult(tour, watch.wall_s, watch.solver_s, self.name, info)


#: Stop-and-turn fields up to this many targets get the energy sweep beside the time mission
#: under a time limit (``objective="energy"``). Above, the sectors cut the rows and the halved
#: budget costs more than the sweep gains: on the energy benchmark's T40 fields (129-1,700
#: targets, 8 s, scripts/bench_energy.py) the final energy plans were 5-18 % above the time
#: mission re-split and polished with the whole budget on 7 of 8 fields.
ENERGY_SWEEP_TURNS_MAX_TARGETS = 64

#: ``info["objective"]``: what the fitness is.
OBJECTIVE_TURNS = "flight time under stop-and-turn (motion.tour_time_s)"


OBJECTIVE_PAPER = "flight time under paper (distance/speed)"


def _path_cost(times: np.ndarray, start_pos: int, others: np.ndarray, genes: list[int]) -> float:
    seq = [start_pos, *(int(others[g]) for g in genes)]
    return float(sum(times[a, b] for a, b in itertools.pairwise(seq)))
