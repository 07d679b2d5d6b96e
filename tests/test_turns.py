"""Planners under stop-and-turn: the turn QUBO, the GA fitness, the objective labels."""

from __future__ import annotations

import numpy as np
import pytest

from agri_gym import Field, score_tour
from agri_gym.costs import path_cost_terms, tour_time_s
from agri_gym.drone import DroneSpec

TURNS = DroneSpec(motion="stop-and-turn")


def _fields() -> list[Field]:
    obstacle = Field.from_ascii(
        """
        ...
        .#.
        ...
        """
    )
    return [Field.rectangle(2, 3), Field.rectangle(2, 4), Field.rectangle(3, 2), obstacle]


def _evaluate(tq: object, x: np.ndarray) -> float:
    """The Amplify objective at ``x``, term by term from ``Poly.as_dict`` (ids -> 0/1)."""
    q = tq.variables  # type: ignore[attr-defined]
    m = x.shape[0]
    value = {q[r, c].as_variable().id: float(x[r, c]) for r in range(m) for c in range(m)}
    terms = tq.model.objective.as_dict()  # type: ignore[attr-defined]
    return float(sum(w * np.prod([value[i] for i in key]) for key, w in terms.items()))


@pytest.mark.parametrize("hops", [True, False])
@pytest.mark.parametrize("field", _fields(), ids=lambda f: f"{f.rows}x{f.cols}")
def test_turn_qubo_energy_is_the_motion_terms(field: Field, hops: bool) -> None:
    """Amplify's objective of a decoded tour + offset = pair + turn terms of that tour."""
    from planners.qubo.turns import build_turn_qubo

    f = field.with_drone(TURNS)
    tq = build_turn_qubo(f, hops=hops)
    terms = path_cost_terms(f)
    rng = np.random.default_rng(3)
    for _ in range(5):
        order = np.concatenate([[tq.start], rng.permutation(tq.others)])
        x = np.zeros((tq.size, tq.size))
        col = {int(p): c for c, p in enumerate(tq.others)}
        for step, p in enumerate(order[1:]):
            x[step, col[int(p)]] = 1
        amplify_energy = _evaluate(tq, x)
        want = terms.total_s(order, hops=hops)
        assert amplify_energy + tq.offset_s == pytest.approx(want, abs=1e-9)
        assert tq.energy(order) == pytest.approx(amplify_energy, abs=1e-9)
        assert np.array_equal(tq.decode(x), order)
        exact = tour_time_s(f, f.targets[order])
        # without hops an upper bound (trapezoid); with them exact when terms.exact
        assert want >= exact - 1e-9
        if hops and terms.exact:
            assert want == pytest.approx(exact, abs=1e-9)


def test_turn_qubo_keeps_only_the_triples_that_matter() -> None:
    from planners.qubo.turns import build_turn_qubo

    tq = build_turn_qubo(Field.rectangle(3, 4).with_drone(TURNS))
    # m = 11: 11^3 * 9 dense triples; straight-on triples are the only non-zero deltas here
    assert tq.n_cubic_dense == 11**3 * 9
    assert 0 < tq.n_cubic < tq.n_cubic_dense // 10


@pytest.mark.parametrize(
    "field",
    [Field.rectangle(2, 3), Field.rectangle(2, 4), Field.rectangle(3, 3)],
    ids=lambda f: f"{f.rows}x{f.cols}",
)
def test_qubo_optimal_against_exact_motion(field: Field) -> None:
    from planners.qubo import QuboPlanner
    from planners.reference.exact_motion import ExactMotionPlanner

    f = field.with_drone(TURNS)
    exact = ExactMotionPlanner().plan(f)
    res = QuboPlanner(backend="local").plan(f, seed=0, time_limit_s=2.0)
    assert res.info["feasible"]
    assert res.info["objective"].startswith("flight time under stop-and-turn")
    assert sorted(res.tour) == sorted(int(c) for c in f.targets)
    assert tour_time_s(f, res.tour) == pytest.approx(tour_time_s(f, exact.tour), abs=1e-9)


def test_qubo_says_distance_under_paper() -> None:
    from planners.qubo import QuboPlanner

    res = QuboPlanner(backend="local").plan(Field.rectangle(2, 3), seed=0, time_limit_s=1.0)
    assert res.info["objective"].startswith("distance/speed")


@pytest.mark.parametrize("operators", ["pygad", "gx"])
def test_ga_fitness_is_tour_time_under_stop_and_turn(operators: str) -> None:
    from planners.ga import GAPlanner
    from planners.search import MotionCost, make_tour_cost

    f = Field.rectangle(3, 4).with_drone(TURNS)
    cost = make_tour_cost(f, None)  # type: ignore[arg-type]
    assert isinstance(cost, MotionCost)
    rng = np.random.default_rng(0)
    tours = np.array([np.concatenate([[0], rng.permutation(np.arange(1, 12))]) for _ in range(4)])
    want = [tour_time_s(f, f.targets[t]) for t in tours]
    assert cost(tours) == pytest.approx(want, abs=1e-12)
    res = GAPlanner(operators=operators, generations=5, population=8, parents=4).plan(f, seed=1)
    assert res.info["objective"] == "flight time under stop-and-turn (motion.tour_time_s)"
    assert res.info["feasible"]


def test_sa_says_what_it_was_given() -> None:
    from planners.qubo.sa import SAPlanner

    f = Field.rectangle(2, 3).with_drone(TURNS)
    res = SAPlanner(num_reads=2, num_sweeps=50).plan(f, seed=0)
    # small stop-and-turn fields: the distance QUBO's tour or the swath QUBO's, the faster
    assert "swath QUBO" in res.info["objective"]
    assert res.info["chosen"] in ("swaths", "distance QUBO")
    got = tour_time_s(f, res.tour)
    assert got <= res.info["swath_candidate"]["flight_time_s"] + 1e-9
    # Tabu has no swath model: it says what it was given
    tabu = SAPlanner(sampler="tabu", num_reads=2, time_limit_s=0.2).plan(f, seed=0)
    assert "turn terms are not given" in tabu.info["objective"]


def test_qubo_leaves_the_turn_model_out_when_its_build_would_not_fit_the_budget() -> None:
    from planners.qubo import QuboPlanner
    from planners.qubo.turns import TURN_BUILD_SHARE, turn_build_estimate_s

    # 16 targets around two no-fly cells: the turn model's build is estimated, not run
    f = Field.from_ascii("S.....\n.#..#.\n......").with_drone(TURNS)
    limit = 0.05
    assert turn_build_estimate_s(f.n_targets) > TURN_BUILD_SHARE * limit
    res = QuboPlanner(backend="local").plan(f, seed=0, time_limit_s=limit)
    assert res.info["method"] == "swaths" and "turn model" in res.info["fallback"]
    assert score_tour(f, res.tour).valid
    roomy = QuboPlanner(backend="local").plan(f, seed=0, time_limit_s=3.0)
    assert roomy.info["method"].startswith("direct-turns") and "fallback" not in roomy.info
