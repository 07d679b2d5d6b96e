"""The one planner test suite: every registered planner, held to the same contract.

Parametrised over :func:`planners.available`; no planner is skipped (a missing dependency or
weights file is a failure, not a skip).

Which planners take a time limit: ``ga`` (stops between generations), ``exact`` (each stage
sized to what is left: Held-Karp, the fast-tsp hint, CP-SAT's model and budget), ``lkh`` and
``ortools`` (a child process killed at the deadline; LKH's trials sized from measured runs),
``fast-tsp`` (its own wall-clock budget), ``qubo`` (the solver's L) and ``sa`` (stops between
reads). ``serpentine``, ``greedy`` and ``rl`` ignore it (one pass). The limit tests here check
that a limited call gives a valid tour at 8x8, 20x20 and (slow) 50x50, and that a planner with a
size limit refuses with a ValueError naming it; how long each call takes against its limit is
measured by ``scripts/bench_time_limits.py`` (never a timed assert: a loaded CI machine is not
the contract's judge).
"""

from __future__ import annotations

import inspect
import itertools
import json
import math
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest
from conftest import kernels_loaded_by
from hypothesis import given
from hypothesis import strategies as st

import planners
from agri_gym import Field, lower_bound_s, score_tour, travel_time_matrix
from agri_gym.generators import random_irregular_field

ALL = sorted(planners.REGISTRY)  # the registry's planners (variants: tests/test_defaults.py)

#: Settings that keep each planner fast on the tiny fields below.
FAST: dict[str, dict[str, Any]] = {
    "ga": {"population": 64, "parents": 8, "generations": 60},
    "qubo": {"backend": "local", "time_limit_s": 0.2},
    "sa": {"num_reads": 50, "num_sweeps": 500},
    "rl": {},
    "serpentine": {},
    "greedy": {},
    "exact": {},
    "lkh": {},
    "fast-tsp": {},
    "ortools": {"time_limit_s": 0.3},
    "pyvrp": {"time_limit_s": 0.3},
}

#: Constructor arguments each planner must refuse with a ValueError.
BAD: dict[str, list[dict[str, Any]]] = {
    "ga": [
        {"generations": 0},
        {"generations": -5},
        {"population": 0},
        {"parents": 0},
        {"population": 10, "parents": 11},
        {"operators": "cycle"},
        {"mutation": "scramble"},
        {"mutation_probability": 1.5},
        {"fitness_power": 0.0},
        {"parent_selection": "best"},
        {"keep_elitism": 512},
    ],
    "qubo": [{"backend": "quantum"}, {"time_limit_s": 0}, {"num_replicas": 0}],
    "sa": [{"num_reads": 0}, {"num_sweeps": -1}, {"sampler": "quantum"}],
    "rl": [{"device": "tpu"}, {"weights": 42}],
    "serpentine": [{"orientation": "diagonal"}],
    "greedy": [],
    "exact": [
        *({"dp_max_targets": 0}, {"dp_max_targets": 40}, {"time_limit_s": -1.0}, {"scale": 0}),
        *({"max_arcs": 0}, {"hint_share": 1.5}, {"cp_sat_max_targets": 0}),
    ],
    "lkh": [{"method": "concorde"}, {"runs": 0}, {"scale": float("nan")}, {"time_limit_s": 0}],
    "fast-tsp": [{"time_limit_s": -1}, {"threads": 0}, {"stop_when_converged": "yes"}],
    "ortools": [{"time_limit_s": 0}, {"scale": 0.5}, {"solution_limit": 0}],
    "pyvrp": [{"time_limit_s": 0}, {"reserve_s": -1.0}, {"reserve_s": float("nan")}],
}

#: Planners that must find the optimum on the tiny obstacle field (8 targets, 7! orders).
#: serpentine is optimal only on full rectangles from a corner (tested separately); greedy
#: and rl promise no optimum.
OPTIMAL_ON_TINY = {"ga", "qubo", "sa", "exact", "lkh", "fast-tsp", "ortools", "pyvrp"}

#: The budget of the time-limit test (the 8x8 field takes GA/SA/CP-SAT far longer unlimited).
TIME_LIMIT_S = 1.0

RING = Field.from_ascii("S..\n.#.\n...", name="ring-3x3")
OBSTACLE_4X5 = Field.from_ascii("S...-\n.#...\n..#..\n.....", name="obstacle-4x5")


def make(name: str, *, fast: bool = True, **overrides: Any) -> planners.Planner:
    """Build a planner with the fast settings (unless ``fast=False``) plus ``overrides``."""
    return planners.make(name, **{**(FAST[name] if fast else {}), **overrides})


def brute_force_optimum(field: Field) -> float:
    """The optimal open tour's flight time, by enumerating every order (tiny fields only)."""
    times = travel_time_matrix(field)
    start = int(field.target_position[field.start])
    others = [k for k in range(field.n_targets) if k != start]
    perms = np.array(list(itertools.permutations(others)), dtype=np.int64)
    if perms.size == 0:
        return 0.0
    paths = np.concatenate([np.full((len(perms), 1), start), perms], axis=1)
    return float(times[paths[:, :-1], paths[:, 1:]].sum(axis=1).min())


def check_result(field: Field, result: planners.PlanResult, name: str) -> None:
    assert isinstance(result, planners.PlanResult)
    assert result.planner == name
    assert result.info["feasible"] is True
    assert isinstance(result.tour, tuple)
    assert all(type(c) is int for c in result.tour)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert math.isfinite(score.flight_time_s)
    assert result.wall_time_s >= result.solver_time_s >= 0.0
    json.dumps(result.info["params"])  # JSON-serialisable effective settings
    # Planners never report a flight time: only score_tour does.
    assert not any("flight" in str(key) for key in result.info)


# ------------------------------------------------------------------------ the common contract
@pytest.mark.parametrize("name", ALL)
def test_valid_tour_on_tiny_field_with_obstacle(name: str) -> None:
    planner = make(name)
    assert planner.name == name
    result = planner.plan(RING, seed=1)
    check_result(RING, result, name)
    assert result.tour[0] == RING.start
    assert 4 not in result.tour  # the no-fly centre


@pytest.mark.parametrize("name", ALL)
def test_valid_tour_on_irregular_field(name: str) -> None:
    result = make(name).plan(OBSTACLE_4X5, seed=2)
    check_result(OBSTACLE_4X5, result, name)


#: Planners whose search stops by the clock: a work bound makes the same seed repeat the tour on
#: a loaded machine too (docs/reliability.md, determinism).
#: The budget is then generous so that the work bound, not the clock, ends the search.
WORK_BOUNDS: dict[str, dict[str, Any]] = {"pyvrp": {"iterations": 300, "time_limit_s": 60.0}}


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_tour(name: str) -> None:
    planner = make(name, **WORK_BOUNDS.get(name, {}))
    first = planner.plan(OBSTACLE_4X5, seed=7)
    second = planner.plan(OBSTACLE_4X5, seed=7)
    assert first.tour == second.tour
    if name in WORK_BOUNDS:
        assert first.info["stopped_by"] == second.info["stopped_by"] == "iterations"


@pytest.mark.parametrize("name", sorted(OPTIMAL_ON_TINY))
def test_optimal_on_tiny_field(name: str) -> None:
    optimum = brute_force_optimum(RING)
    assert optimum == pytest.approx(7.0)  # hand count: 7 unit legs around the ring
    result = make(name).plan(RING, seed=3)
    assert score_tour(RING, result.tour).flight_time_s == pytest.approx(optimum, abs=1e-9)


@pytest.mark.parametrize("name", ALL)
def test_a_time_limit_gives_a_valid_tour(name: str) -> None:
    """A small limit on a medium field, with each planner's default (paper) settings.

    How long the call takes is measured by ``scripts/bench_time_limits.py``, not asserted here.
    """
    field = random_irregular_field(np.random.default_rng(5), 8, 8)
    planner = make(name, fast=False, **({"backend": "local"} if name == "qubo" else {}))
    t0 = time.perf_counter()
    result = planner.plan(field, seed=0, time_limit_s=TIME_LIMIT_S)
    assert result.wall_time_s <= time.perf_counter() - t0
    if result.info["feasible"]:
        assert score_tour(field, result.tour).valid


#: Planners that may have a size limit: above it they refuse at once with a ValueError naming
#: the limit (where they plan instead, e.g. by decomposition, the time limit holds).
REFUSES_ABOVE = {"qubo": "at most 144", "sa": "at most 144", "rl": "canvas"}

_SCALE_FIELDS: dict[str, Field] = {}


def scale_field(size: str) -> Field:
    """One shared field per size, so the travel times are built once for all planners."""
    if size not in _SCALE_FIELDS:
        if size == "20x20":
            field = random_irregular_field(np.random.default_rng(20), 20, 20, name="irr-20x20")
        else:
            from agri_gym.generators import realistic_field

            rng = np.random.default_rng(50)
            field = realistic_field(rng, 50, 50, outline=("cut", "notch"), name="irr-50x50")
        travel_time_matrix(field)
        _SCALE_FIELDS[size] = field
    return _SCALE_FIELDS[size]


def check_limit_at_scale(name: str, size: str, limit: float) -> None:
    field = scale_field(size)
    planner = make(name, fast=False, **({"backend": "local"} if name == "qubo" else {}))
    t0 = time.perf_counter()
    try:
        result = planner.plan(field, seed=0, time_limit_s=limit)
    except ValueError as exc:
        assert name in REFUSES_ABOVE, f"{name} refused {size}: {exc}"
        assert REFUSES_ABOVE[name] in str(exc)
        return
    assert result.wall_time_s <= time.perf_counter() - t0
    assert result.info["feasible"] is True
    assert score_tour(field, result.tour).valid


@pytest.mark.parametrize("name", ALL)
def test_a_time_limit_at_20x20_gives_a_valid_tour(name: str) -> None:
    """334 targets with obstacles, each planner's default settings, a 1 s budget."""
    check_limit_at_scale(name, "20x20", 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL)
def test_a_time_limit_at_50x50_gives_a_valid_tour(name: str) -> None:
    """~2,000 targets with obstacles, each planner's default settings, a 5 s budget."""
    check_limit_at_scale(name, "50x50", 5.0)


@pytest.mark.parametrize("name", ALL)
def test_bad_parameters_raise_value_error(name: str) -> None:
    make(name)
    for params in BAD[name]:
        with pytest.raises(ValueError):
            planners.make(name, **params)


@pytest.mark.parametrize("name", ALL)
def test_bad_plan_arguments_raise_value_error(name: str) -> None:
    planner = make(name)
    with pytest.raises(ValueError, match="seed"):
        planner.plan(RING, seed=-1)
    with pytest.raises(ValueError, match="time_limit_s"):
        planner.plan(RING, seed=0, time_limit_s=0)
    with pytest.raises(ValueError, match="time_limit_s"):
        planner.plan(RING, seed=0, time_limit_s=float("nan"))
    with pytest.raises(ValueError):
        planner.plan("6x6", seed=0)  # type: ignore[arg-type]


def test_unknown_planner_name() -> None:
    with pytest.raises(ValueError, match="unknown planner"):
        planners.make("dijkstra")


def test_registry_covers_eleven_planners() -> None:
    assert set(ALL) == {
        *("qubo", "sa", "ga", "rl", "serpentine", "greedy"),
        *("exact", "lkh", "fast-tsp", "ortools", "pyvrp"),
    }
    assert set(planners.available()) == {*ALL, "ga-paper", "sa-paper", "qubo-paper", "rl-policy"}


# --------------------------------------------------------------------------------- references
@pytest.mark.parametrize(("rows", "cols"), [(3, 3), (3, 4), (4, 3), (5, 6), (6, 6), (1, 5), (7, 2)])
@pytest.mark.parametrize("corner", ["tl", "tr", "bl", "br"])
def test_serpentine_optimal_on_rectangle_from_a_corner(rows: int, cols: int, corner: str) -> None:
    start = (0 if corner[0] == "t" else rows - 1, 0 if corner[1] == "l" else cols - 1)
    field = Field.rectangle(rows, cols, start=start)
    result = planners.make("serpentine").plan(field)
    check_result(field, result, "serpentine")
    # (n - 1) side steps of 5 m at 5 m/s: the MST bound, so nothing can beat it.
    assert score_tour(field, result.tour).flight_time_s == pytest.approx(rows * cols - 1)


def test_serpentine_hand_traced_order() -> None:
    field = Field.rectangle(3, 3)
    assert planners.make("serpentine").plan(field).tour == (0, 1, 2, 5, 4, 3, 6, 7, 8)
    cols = planners.make("serpentine", orientation="columns").plan(field).tour
    assert cols == (0, 3, 6, 7, 4, 1, 2, 5, 8)


def test_serpentine_from_the_middle_covers_the_near_side_first() -> None:
    # start (1, 1) of 4x3: row 1 out to col 0 then cols 2; then row 0 (nearer edge); then 2, 3.
    field = Field.rectangle(4, 3, start=(1, 1))
    tour = planners.make("serpentine").plan(field).tour
    assert tour[:3] == (4, 3, 5)
    assert set(tour[3:6]) == {0, 1, 2}
    assert score_tour(field, tour).valid


@pytest.mark.parametrize("seed", range(6))
def test_serpentine_always_valid_on_random_irregular_fields(seed: int) -> None:
    rng = np.random.default_rng(seed)
    field = random_irregular_field(rng, int(rng.integers(3, 9)), int(rng.integers(3, 9)))
    for orientation in ("rows", "columns", "auto"):
        result = planners.make("serpentine", orientation=orientation).plan(field)
        check_result(field, result, "serpentine")


def test_greedy_hand_computed() -> None:
    # 1x5 strip from the middle: nearest is 1 (tie with 3 goes to the lower index), then 0,
    # then the 3-cell jump to 3, then 4: 1 + 1 + 3 + 1 = 6 s.
    field = Field.rectangle(1, 5, start=(0, 2))
    result = planners.make("greedy").plan(field)
    assert result.tour == (2, 1, 0, 3, 4)
    assert score_tour(field, result.tour).flight_time_s == pytest.approx(6.0)


@given(st.integers(0, 10_000), st.integers(2, 3), st.integers(2, 3))
def test_held_karp_matches_brute_force(seed: int, rows: int, cols: int) -> None:
    field = random_irregular_field(np.random.default_rng(seed), rows, cols, nofly_fraction=0.2)
    result = planners.make("exact").plan(field)
    assert result.info["method"] == "held-karp" and result.info["optimal"] is True
    flight = score_tour(field, result.tour).flight_time_s
    assert flight == pytest.approx(brute_force_optimum(field), abs=1e-9)


@pytest.mark.parametrize("art", ["S..\n.#.\n...", "S.#.\n....\n.#..", "..S\n-#.\n...\n#.."])
def test_cp_sat_matches_brute_force_and_proves_it(art: str) -> None:
    field = Field.from_ascii(art)
    result = planners.make("exact", dp_max_targets=2).plan(field, seed=0)
    optimum = brute_force_optimum(field)
    # A hint that meets the MST bound needs no CP-SAT; the other two need its proof.
    bound_met = optimum <= lower_bound_s(field) + 1e-9
    assert result.info["method"] == ("fast-tsp + mst-bound" if bound_met else "cp-sat")
    assert result.info["optimal"] is True
    flight = score_tour(field, result.tour).flight_time_s
    # Integer scaling: optimal for the rounded costs, so within the reported bound.
    assert flight <= optimum + result.info.get("rounding_bound_s", 0.0) + 1e-9


def test_exact_proves_6x6() -> None:
    field = Field.rectangle(6, 6)
    result = planners.make("exact").plan(field, seed=0)
    # 35 unit legs: the MST bound, so the fast-tsp tour is proven without CP-SAT.
    assert result.info["method"] == "fast-tsp + mst-bound" and result.info["optimal"] is True
    assert score_tour(field, result.tour).flight_time_s == pytest.approx(35.0)


@pytest.mark.parametrize("method", ["elkai", "ortools"])
def test_lkh_open_end_on_rectangles(method: str) -> None:
    for field in (Field.rectangle(5, 5, start=(0, 4)), Field.rectangle(4, 6)):
        # OR-Tools' guided local search runs to its limit; LKH stops when done. The limit leaves
        # room for a fresh venv's first import of OR-Tools (bytecode compiled on first use).
        result = planners.make("lkh", method=method, time_limit_s=2.0).plan(field, seed=0)
        check_result(field, result, "lkh")
        assert result.info["method"] == method
        assert score_tour(field, result.tour).flight_time_s == pytest.approx(field.n_targets - 1)


def test_lkh_matches_exact_off_the_corner() -> None:
    field = Field.rectangle(5, 5, start=(2, 1))  # the optimum needs diagonal legs here
    exact = score_tour(field, planners.make("exact").plan(field, seed=0).tour).flight_time_s
    lkh = score_tour(field, planners.make("lkh").plan(field, seed=0).tour).flight_time_s
    assert lkh == pytest.approx(exact, abs=1e-9)
    assert exact < field.n_targets + 2  # and it is not a trivial serpentine


# ------------------------------------------------------------------------------------------ GA
def test_order_crossover_textbook_example() -> None:
    from planners.ga.operators import order_crossover

    p1 = np.array([[0, 1, 2, 3, 4, 5, 6, 7, 8]])
    p2 = np.array([[3, 4, 1, 0, 7, 6, 5, 8, 2]])
    child = order_crossover(p1, p2, np.random.default_rng(0), cuts=(np.array([3]), np.array([7])))
    # 1 2 3 | 4 5 6 7 | 8 9 x 4 5 2 | 1 8 7 6 | 9 3 -> 2 1 8 | 4 5 6 7 | 9 3 (1-based)
    assert (child + 1).tolist() == [[2, 1, 8, 4, 5, 6, 7, 9, 3]]


def test_pmx_textbook_example() -> None:
    from planners.ga.operators import pmx_crossover

    p1 = np.array([[0, 1, 2, 3, 4, 5, 6, 7, 8]])
    p2 = np.array([[3, 4, 1, 0, 7, 6, 5, 8, 2]])
    child = pmx_crossover(p1, p2, np.random.default_rng(0), cuts=(np.array([3]), np.array([7])))
    assert (child + 1).tolist() == [[1, 8, 2, 4, 5, 6, 7, 9, 3]]


@given(st.integers(0, 2**31), st.integers(2, 40))
def test_crossovers_and_mutations_keep_permutations(seed: int, m: int) -> None:
    from planners.ga import operators

    rng = np.random.default_rng(seed)
    p1 = rng.permuted(np.tile(np.arange(m), (16, 1)), axis=1)
    p2 = rng.permuted(np.tile(np.arange(m), (16, 1)), axis=1)
    for op in (operators.order_crossover, operators.pmx_crossover):
        child = op(p1, p2, rng)
        assert (np.sort(child, axis=1) == np.arange(m)).all()
    for mutate in operators.MUTATION_OPS.values():
        children = p1.copy()
        mutate(children, np.arange(0, 16, 2), rng)
        assert (np.sort(children, axis=1) == np.arange(m)).all()
        assert (children[1::2] == p1[1::2]).all()  # only the chosen rows change


def test_ga_paper_variant_has_the_papers_settings() -> None:
    params = planners.make("ga-paper").params  # type: ignore[attr-defined]
    assert params["population"] == 512
    assert params["parents"] == 10
    assert params["mutation_probability"] == 0.2
    assert params["generations"] == 1000
    assert params["fitness_power"] == 1.0


def test_ga_plain_pygad_mode_gives_a_valid_tour() -> None:
    planner = planners.make("ga", operators="pygad", population=32, parents=6, generations=5)
    result = planner.plan(OBSTACLE_4X5, seed=0)
    check_result(OBSTACLE_4X5, result, "ga")
    assert result.info["generations_run"] == 5


def test_ga_seed_changes_the_search() -> None:
    planner = planners.make("ga", population=16, parents=4, generations=2)
    field = Field.rectangle(5, 5)
    tours = {planner.plan(field, seed=s).tour for s in range(4)}
    assert len(tours) > 1


def test_ga_tiny_fields_enumerate() -> None:
    for field in (
        Field.rectangle(1, 1),
        Field.rectangle(1, 2),
        Field.rectangle(1, 3, start=(0, 1)),
    ):
        result = planners.make("ga").plan(field, seed=0)
        check_result(field, result, "ga")
        assert score_tour(field, result.tour).flight_time_s == pytest.approx(
            brute_force_optimum(field)
        )


def test_module_imports_stay_light() -> None:
    # The heavy solvers load only inside plan(): importing the modules must not pull them in.
    import subprocess
    import sys

    code = (
        "import sys, planners.ga, planners.reference; "
        "print([m for m in ('pygad', 'ortools', 'elkai', 'fast_tsp', 'torch') "
        "if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------------- slow (-m slow)
@pytest.mark.slow
def test_ga_paper_settings_solve_6x6() -> None:
    field = Field.rectangle(6, 6)
    result = planners.make("ga").plan(field, seed=0)
    assert score_tour(field, result.tour).flight_time_s == pytest.approx(35.0)


@pytest.mark.slow
def test_lkh_solves_20x20_optimally() -> None:
    field = Field.rectangle(20, 20)
    result = planners.make("lkh").plan(field, seed=0)
    assert result.info["method"] == "elkai"
    assert score_tour(field, result.tour).flight_time_s == pytest.approx(399.0)


@pytest.mark.slow
def test_exact_matches_lkh_on_the_irregular_suite() -> None:
    from agri_gym.generators import irregular_suite

    for field in irregular_suite()[:5]:
        exact = planners.make("exact").plan(field, seed=0)
        assert exact.info["optimal"] is True, field.name
        lkh = planners.make("lkh").plan(field, seed=0)
        flights = [score_tour(field, r.tour).flight_time_s for r in (exact, lkh)]
        assert flights[1] == pytest.approx(flights[0], abs=exact.info.get("rounding_bound_s", 0))


ODD_SETTINGS = [np.array([False, False]), {"a": 1}, [1, 2], object(), 10**5000, b"x"]


@pytest.mark.parametrize("name", sorted({*planners.REGISTRY, *planners.FLEET_PLANNERS}))
def test_every_setting_refuses_odd_values_by_naming_it(name: str) -> None:
    # the deep fuzz run's findings: arrays asked for their truth value (sa's sampler, the GA's
    # mutation and parent selection), a fleet that was no FleetSpec, a 5,000-digit objective
    cls = {**planners.REGISTRY, **planners.FLEET_PLANNERS}[name]
    params = [
        p.name
        for p in inspect.signature(cls).parameters.values()
        if p.kind == p.KEYWORD_ONLY or p.kind == p.POSITIONAL_OR_KEYWORD
    ]
    for setting in [*params, "fleet", "objective"]:
        for odd in ODD_SETTINGS:
            try:
                planners.make(name, **{setting: odd})
            except (ValueError, TypeError) as exc:
                assert setting in str(exc) or "planner" in str(exc), (setting, str(exc))


def test_make_loads_the_distance_kernels_before_any_plan() -> None:
    # a fresh process: the first obstacle-aware leg costs about 1 s of kernel loading, which
    # make() pays so that a short plan() budget does not
    code = (
        "import planners; from agri_gym.costs import warm_geometry; "
        "planners.make('greedy'); print(warm_geometry())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert float(out.stdout.strip()) == 0.0


def test_make_loads_every_geometry_kernel_a_field_uses() -> None:
    loaded = kernels_loaded_by(
        ("agri_gym._geometry_kernels",),
        "import numpy as np\nimport planners\nfrom agri_gym import DroneSpec, score_tour\n"
        "from agri_gym.generators import realistic_field\n"
        "planner = planners.make('greedy')\n"
        "field = realistic_field(np.random.default_rng(3), 12, 12)\n"
        "field = field.with_drone(DroneSpec(motion='stop-and-turn'))  # its detours' corners",
        "plan = planner.plan(field, seed=0, time_limit_s=1.0)\n"
        "assert score_tour(field, plan.tour).valid",
    )
    assert loaded == []
