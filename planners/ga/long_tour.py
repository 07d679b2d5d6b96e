"""The GA on long tours: pygad driving greedy edge crossover and candidate-list moves.

Used by :class:`planners.ga.GAPlanner` with ``operators="gx"`` (see ``docs/ga.md``). pygad runs
the generational loop as in the paper's mode (its population, steady-state selection over
distinct chromosomes, elitism, ``on_generation`` stop); the operators are ours:

* **seeding**: one nearest-neighbour tour on the candidate lists and ``population - 1``
  perturbed ones (each step takes the second-nearest unvisited candidate with probability
  ``seed_noise``), not random permutations, which start hundreds of percent off at 20x20;
* **crossover**: greedy edge crossover (:func:`planners.ga.crossover_kernels.gx_crossover`): a
  child keeps the edges its parents share, then the cheaper of their other edges, and is
  repaired on the candidate lists where both parents' edges lead to covered targets;
* **mutation**: with ``mutation_probability`` one random 2-opt move towards a candidate (a kick,
  worsening or not), then ``local_passes`` sweeps of improving 2-opt / or-opt moves restricted
  to the candidate lists (:mod:`planners.search.moves_kernels`). ``local_passes=0`` leaves the
  GA with its seeding, crossover and kick only (the GA's own contribution without any local
  search).
* **polish** (off by default, a labelled variant): after the GA, 2-opt / or-opt on the
  candidate lists to convergence on the best tour (:func:`planners.search.descend`); ``info``
  reports its gain separately.

The fitness is a pluggable :class:`~planners.search.tour_costs.TourCost`
(:func:`~planners.search.tour_costs.make_tour_cost`): the sum of leg times under the paper's
model, the exact flight time under stop-and-turn; the operators only use leg costs to steer.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agri_gym.field import Field
from planners.base import DENSE_BUDGET_SHARE, OutOfTime, dense_estimate_s
from planners.ga import crossover_kernels as _crossover_kernels
from planners.ga.deadline import Deadline
from planners.ga.operators import distinct_parents
from planners.search import moves_kernels as _moves_kernels
from planners.search.legs import leg_costs
from planners.search.local_search import descend
from planners.search.tour_costs import LoopEnergyCost, MotionCost, TourCost, make_tour_cost

__all__ = ["GALoops", "run_long"]

# numba dispatchers: their call signatures are invisible to mypy.
crossover_kernels: Any = _crossover_kernels
moves_kernels: Any = _moves_kernels


def _fitness_name(cost: TourCost, legs: Any) -> str:
    """What the fitness is, for ``info["fitness"]``."""
    if isinstance(cost, LoopEnergyCost):
        return "sortie energy (J, agri_gym.energy_costs.sorties_energy_j)"
    if isinstance(cost, MotionCost):
        return "motion.tour_time_s (stop-and-turn)"
    return f"leg-sum ({cost.unit}, {'dense' if legs.dense.shape[0] else 'sparse'})"


class _Best:
    def __init__(self) -> None:
        self.cost = np.inf
        self.tour: np.ndarray | None = None
        self.generation = 0
        self.best_generation = 0
        self.moves = 0


def run_long(
    params: Any,
    field: Field,
    rng: np.random.Generator,
    pygad_seed: int,
    deadline: float | None,
    select: Callable[[np.ndarray, np.ndarray, int], tuple[np.ndarray, np.ndarray]],
    closed: bool = False,
    objective: str = "time",
) -> tuple[np.ndarray, dict[str, Any]]:
    """Run the long-tour GA; returns the best tour (target positions, start first) and info.

    ``closed``: plan a loop that flies back to the start (a sortie): the fitness counts the leg
    home and the local moves see it (``local_moves(..., closed=True)``). ``objective="energy"``
    (closed loops only): the fitness is the loop's exact sortie energy
    (:class:`~planners.search.tour_costs.LoopEnergyCost`), the operators still steer by legs.
    """
    # pygad is the optional ga extra
    import pygad

    t_setup = time.perf_counter()
    # polish runs after the GA: keep 5% of the budget for it (it takes ~0.05 s at 50x50 here)
    ga_deadline = deadline
    if deadline is not None and params.polish:
        ga_deadline = deadline - 0.05 * max(deadline - t_setup, 0.0)
    dense_max = params.dense_max_targets
    if deadline is not None and dense_estimate_s(field) > DENSE_BUDGET_SHARE * (deadline - t_setup):
        dense_max = 0  # the dense matrix would eat the budget: candidate lists only
    legs = leg_costs(field, params.candidates, dense_max)
    cost = make_tour_cost(field, legs, closed, objective)
    n = field.n_targets
    start_pos = int(field.target_position[field.start])
    pop = params.population
    draws = rng.random((pop, n))
    draws[0] = 1.0  # row 0: the plain nearest-neighbour tour
    seeds, seed_costs = _seeding_tours(legs, cost, start_pos, draws, params.seed_noise, ga_deadline)
    best = _Best()
    k0 = int(np.argmin(seed_costs))
    best.cost, best.tour = float(seed_costs[k0]), seeds[k0].copy()
    info: dict[str, Any] = {
        "seeding": (
            f"nearest-neighbour on {legs.cand.shape[1]} candidates: 1 plain, "
            f"{seeds.shape[0] - 1} perturbed (second-nearest with p={params.seed_noise})"
        ),
        "fitness": _fitness_name(cost, legs),
        "field_motion": str(field.drone.motion),
        "nn_cost": float(seed_costs[0]),
        "seed_best_cost": best.cost,
        "setup_s": time.perf_counter() - t_setup,
    }
    if seeds.shape[0] < pop:
        # the budget left room for these only: the population repeats them (distinct parents)
        info["seeding"] += f", repeated to fill the population of {pop} (the time limit)"
        seeds = seeds[np.arange(pop) % seeds.shape[0]]
    # Genes are target positions without the start, so pygad sees permutations as in the
    # paper's mode; kernels see whole tours.
    others = np.array([k for k in range(n) if k != start_pos], dtype=np.int64)
    gene_of = np.full(n, -1, dtype=np.int64)
    gene_of[others] = np.arange(others.size)

    def tours_of(genes: np.ndarray) -> np.ndarray:
        g = np.asarray(genes, dtype=np.int64)
        return np.concatenate([np.full((g.shape[0], 1), start_pos), others[g]], axis=1)

    def genes_of(tours: np.ndarray) -> np.ndarray:
        out: np.ndarray = gene_of[tours[:, 1:]]
        return out

    power = params.fitness_power

    clock = Deadline(ga_deadline)
    chunk = max(1, pop // 8)

    def fitness(_ga: Any, solutions: np.ndarray, _idx: Any) -> np.ndarray:
        tours = tours_of(solutions)
        # in chunks, the clock read between them: under stop-and-turn one tour of 15,000
        # targets costs 25 ms, a population of 32 most of a second
        parts: list[np.ndarray] = []
        for lo in range(0, tours.shape[0], chunk):
            if parts and clock.passed():
                break
            parts.append(np.asarray(cost(tours[lo : lo + chunk]), dtype=float))
        c = np.concatenate(parts)
        k = int(np.argmin(c))
        if c[k] < best.cost - 1e-12:
            best.cost, best.tour = float(c[k]), tours[k].copy()
            best.best_generation = best.generation
        if c.size < tours.shape[0]:
            raise OutOfTime  # the best tour so far is in ``best``
        return np.asarray((1.0 / c) ** power, dtype=float)

    def crossover(parents: np.ndarray, size: tuple[int, int], _ga: Any) -> np.ndarray:
        par = tours_of(parents)
        k = par.shape[0]
        a = rng.integers(0, k, size=size[0])
        b = (a + rng.integers(1, max(k, 2), size=size[0])) % k if k > 1 else a
        return genes_of(crossover_kernels.gx_crossover(*legs.args(), par, par, a, b))

    def mutate(offspring: np.ndarray, _ga: Any) -> np.ndarray:
        tours = tours_of(offspring)
        rows = np.arange(tours.shape[0])
        kicks = np.full((rows.size, 2), -1, dtype=np.int64)
        hit = rng.random(rows.size) < params.mutation_probability
        kicks[hit, 0] = rng.integers(0, legs.cand.shape[1], size=int(hit.sum()))
        kicks[hit, 1] = rng.integers(0, n, size=int(hit.sum()))
        order = rng.permuted(np.tile(np.arange(n, dtype=np.int64), (rows.size, 1)), axis=1)
        # In chunks, so that a generation of long tours cannot run far past the deadline: the
        # children left when it comes keep their crossover form (and the run stops).
        chunk = max(1, rows.size // 8)
        for lo in range(0, rows.size, chunk):
            t0 = time.perf_counter()
            sel = rows[lo : lo + chunk]
            made = moves_kernels.local_moves(
                *legs.args(), tours, sel, order[sel], kicks[sel], params.local_passes, closed
            )
            best.moves += int(made.sum())
            now = time.perf_counter()
            if ga_deadline is not None and now + (now - t0) >= ga_deadline:
                break
        return genes_of(tours)

    last = [time.perf_counter()]

    def on_generation(_ga: Any) -> str | None:
        best.generation += 1
        now = time.perf_counter()
        step, last[0] = now - last[0], now
        if ga_deadline is not None and now + step >= ga_deadline:
            return "stop"
        return None

    generations_run = 0
    # The set-up (candidate lists, dense matrix, seeding) may already have used the budget.
    if ga_deadline is None or time.perf_counter() + 2 * info["setup_s"] / 3 < ga_deadline:
        ga = pygad.GA(
            num_generations=params.generations,
            num_parents_mating=params.parents,
            fitness_func=fitness,
            fitness_batch_size=pop,
            initial_population=genes_of(seeds),
            gene_type=int,
            parent_selection_type=lambda fit, k, g: select(fit, np.asarray(g.population), k),
            keep_elitism=params.keep_elitism,
            crossover_type=crossover,
            mutation_type=mutate,
            on_generation=on_generation,
            random_seed=pygad_seed,
            suppress_warnings=True,
        )
        last[0] = time.perf_counter()
        # the deadline may pass inside a generation's fitness: the best so far is kept
        with contextlib.suppress(OutOfTime):
            ga.run()
        generations_run = int(ga.generations_completed)
    info.update(
        generations_run=generations_run,
        best_generation=best.best_generation,
        improving_moves=best.moves,
        stopped_by_time_limit=generations_run < params.generations,
        stopped_inside_generation=clock.hit,
        ga_cost=best.cost,
        pygad_version=str(pygad.__version__),
    )
    tour = np.array(best.tour, dtype=np.int64)
    if params.polish:
        t0 = time.perf_counter()
        tour = descend(legs, tour, rng, deadline, closed)
        polished = float(cost(tour[None, :])[0])
        info.update(polish_s=time.perf_counter() - t0, polished_cost=polished)
    return tour, info


def _seeding_tours(
    legs: Any,
    cost: Any,
    start_pos: int,
    draws: np.ndarray,
    noise: float,
    deadline: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The seeding tours (one per row of ``draws``) and their costs, as many as time allows.

    Row 0, the plain nearest-neighbour tour, always; the perturbed ones after it only as far
    as half the time left allows, judged by what row 0 took (60 ms a tour plus 25 ms for its
    stop-and-turn cost at 15,000 targets: a population of 32 took 2.7 s). Without a deadline,
    or with time for all, every row, the same tours as in one call.
    """
    t0 = time.perf_counter()
    first = crossover_kernels.nn_tours(*legs.args(), start_pos, draws[:1], noise)
    first_cost = np.asarray(cost(first), dtype=float)
    rows = draws.shape[0]
    if deadline is not None and rows > 1:
        now = time.perf_counter()
        per_tour = max(now - t0, 1e-9)
        rows = int(min(rows, 1 + max(0.0, 0.5 * (deadline - now)) // per_tour))
    if rows <= 1:
        return first, first_cost
    rest = crossover_kernels.nn_tours(*legs.args(), start_pos, draws[1:rows], noise)
    tours = np.concatenate([first, rest])
    return tours, np.concatenate([first_cost, np.asarray(cost(rest), dtype=float)])


class GALoops:
    """A sweep's loop planner (:class:`~planners.missions.sweep.SweepLoops`): the GA, closed.

    Each sector is evolved as a loop home (:func:`run_long` with ``closed=True``) with the
    planner's own settings, seeded from ``seed`` and the loop's index; ``records`` keeps each
    loop's size, generations, cost and fitness. ``objective="energy"``: each loop's fitness is
    its exact energy as one sortie (:class:`~planners.search.tour_costs.LoopEnergyCost`).
    """

    def __init__(self, params: Any, seed: int = 0, objective: str = "time") -> None:
        self.params = params
        self.seed = seed
        self.objective = objective
        self.records: list[dict[str, Any]] = []

    @property
    def solver_s(self) -> float:
        """Seconds the GA ran, over every loop."""
        return float(sum(r["time_s"] for r in self.records))

    def __call__(self, sub: Field, limit_s: float) -> tuple[int, ...]:
        """The GA's best loop of ``sub`` (start first, the return implied) in ``limit_s``."""
        start_pos = int(sub.target_position[sub.start])
        if sub.n_targets <= 3:
            loop = np.roll(np.arange(sub.n_targets), -start_pos)
            if self.objective == "energy" and sub.n_targets == 3:
                # the payload makes the two directions differ: the cheaper one
                both = np.stack([loop, np.concatenate([loop[:1], loop[:0:-1]])])
                loop = both[int(np.argmin(LoopEnergyCost(sub)(both)))]
            # for time every order of a loop of at most 2 targets costs the same
            return tuple(int(c) for c in sub.targets[loop])
        t0 = time.perf_counter()
        seq = np.random.SeedSequence([self.seed, len(self.records)])
        best, info = run_long(
            self.params,
            sub,
            np.random.default_rng(seq),
            int(seq.generate_state(1)[0]),
            t0 + limit_s,
            distinct_parents,
            closed=True,
            objective=self.objective,
        )
        self.records.append(
            {
                "targets": int(sub.n_targets),
                "generations_run": int(info["generations_run"]),
                "loop_cost": float(info.get("polished_cost", info["ga_cost"])),
                "fitness": info["fitness"],
                "time_s": time.perf_counter() - t0,
            }
        )
        return tuple(int(c) for c in sub.targets[best])
