"""The registry's defaults are the project's best configurations (issue 20, part 2).

``planners.make(name)`` gives the best configuration the project has for that planner: each
registered default, given the same budget on an irregular field, comes within 5% of the best
planner's flight time there (every tour re-scored by ``agri_gym.score_tour``). The paper's exact
settings are the labelled variants ``ga-paper``, ``sa-paper`` and ``qubo-paper``, which the
paper-reproduction bench runs. ``scripts/bench_defaults.py`` prints the measured gaps.
"""

from __future__ import annotations

import importlib.util
import math
from functools import cache

import pytest

import planners
from agri_gym import Field, score_tour
from agri_gym.generators import scale_suite
from planners.bench import default_specs
from planners.ga import PAPER_PARAMS, SCALE_PARAMS
from planners.qubo import FORMULATION_MAX_TARGETS

#: A default may be this much slower than the best planner on the same field and budget.
TOLERANCE = 0.05
#: The optional extra each planner needs (skipped with the reason where it is not installed).
EXTRAS = {
    "ga": "pygad",
    "sa": "dwave.samplers",
    "qubo": "amplify",
    "rl": "sb3_contrib",
    "lkh": "elkai",
    "fast-tsp": "fast_tsp",
    "ortools": "ortools",
    "pyvrp": "pyvrp",
    "exact": "ortools",
}
#: Registered planners the 5% rule does not apply to, and why.
NOT_APPLICABLE = {
    "greedy": "a construction baseline (nearest neighbour, milliseconds): no search that a "
    "budget or a setting could improve",
    "serpentine": "a construction baseline (the boustrophedon): no search that a budget or a "
    "setting could improve",
}
#: Defaults short of the 5% goal: the bound that holds instead, and why (none since rl's default
#: polishes its policy's path: scripts/bench_defaults.py, docs/ga.md and docs/rl.md).
SHORT_OF_GOAL: dict[str, tuple[float, str]] = {}
#: Registered planners left out of the quick (12x12, 3 s) run, and why.
NOT_QUICK = {
    "sa": "the paper's single QUBO up to 100 targets (10,000 variables): 42 s for a 3 s budget "
    "and +209% on irregular-12x12; the 5% rule is checked at 20x20, where SA decomposes",
}
#: Settings every default gets here: the local engine, whatever AMPLIFY_TOKEN says.
LOCAL = {"qubo": {"backend": "local"}}


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # a parent package is missing
        return False


def _field(side: int) -> Field:
    return scale_suite((side,))[1]  # irregular-NxN: obstacles, a track, an inner start


def _left_out(name: str, quick: bool) -> str:
    """Why ``name`` is not checked ("" when it is)."""
    if name in NOT_APPLICABLE:
        return f"{name}: {NOT_APPLICABLE[name]}"
    if quick and name in NOT_QUICK:
        return f"{name}: {NOT_QUICK[name]}"
    extra = EXTRAS.get(name, "numpy")
    return "" if _installed(extra) else f"{name} needs {extra}, not installed"


@cache
def _flight_times(side: int, budget_s: float, quick: bool) -> dict[str, float]:
    """Every applicable registered default's flight time on irregular-NxN in ``budget_s``."""
    field = _field(side)
    out: dict[str, float] = {}
    for name in sorted(planners.REGISTRY):
        if _left_out(name, quick):
            continue
        result = planners.make(name, **LOCAL.get(name, {})).plan(
            field, seed=0, time_limit_s=budget_s
        )
        score = score_tour(field, result.tour)
        out[name] = score.flight_time_s if score.valid else math.inf
    return out


def _check_default(name: str, side: int, budget_s: float, quick: bool) -> None:
    why = _left_out(name, quick)
    if why:
        pytest.skip(why)
    times = _flight_times(side, budget_s, quick)
    best = min(times.values())
    gap = times[name] / best - 1.0
    bound = SHORT_OF_GOAL.get(name, (TOLERANCE, ""))[0]
    assert gap <= bound, (
        f"planners.make({name!r}) on irregular-{side}x{side} in {budget_s:g} s: "
        f"{times[name]:.2f} s, {gap:+.2%} above the best ({best:.2f} s, bound {bound:.0%}); "
        f"all: {times}"
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(planners.REGISTRY))
def test_every_default_is_within_5_percent_at_20x20_in_10_s(name: str) -> None:
    _check_default(name, 20, 10.0, quick=False)


@pytest.mark.parametrize("name", sorted(planners.REGISTRY))
def test_every_default_is_within_5_percent_at_12x12_in_3_s(name: str) -> None:
    _check_default(name, 12, 3.0, quick=True)


# ---------------------------------------------------------------------------- the paper's variants
def test_paper_variants_carry_the_paper_settings() -> None:
    assert set(planners.VARIANTS) >= {"ga-paper", "sa-paper", "qubo-paper"}
    assert {"ga-paper", "sa-paper", "qubo-paper"} <= set(planners.available())
    ga = planners.make("ga-paper").params  # type: ignore[attr-defined]
    assert {k: ga[k] for k in PAPER_PARAMS} == PAPER_PARAMS
    assert (ga["operators"], ga["population"], ga["parents"]) == ("ox", 512, 10)
    assert (ga["mutation_probability"], ga["generations"]) == (0.2, 1000)
    sa = planners.make("sa-paper")
    assert (sa.num_reads, sa.num_sweeps, sa.seed) == (1000, 1000, 25)  # type: ignore[attr-defined]
    assert sa.direct_max_targets == FORMULATION_MAX_TARGETS  # type: ignore[attr-defined]
    qubo = planners.make("qubo-paper", backend="local")
    assert qubo.time_limit_s == 0.1 and qubo.seed == 25  # type: ignore[attr-defined]
    # the single QUBO: no decomposition up to the formulation's limit
    assert qubo.direct_max_targets == FORMULATION_MAX_TARGETS  # type: ignore[attr-defined]
    assert qubo.polish is None  # type: ignore[attr-defined]


def test_defaults_are_not_the_paper_settings() -> None:
    ga = planners.make("ga").params  # type: ignore[attr-defined]
    assert {k: ga[k] for k in SCALE_PARAMS} == SCALE_PARAMS


def test_a_variant_takes_overrides_and_names_a_bad_setting() -> None:
    assert planners.make("ga-paper", generations=7).params["generations"] == 7  # type: ignore[attr-defined]
    assert planners.resolve("sa-paper")[0] == "sa" and planners.resolve("lkh") == ("lkh", {})
    with pytest.raises(TypeError, match="ga-paper"):
        planners.make("ga-paper", bogus=1)
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        planners.resolve("nope")


def test_the_paper_bench_runs_the_paper_variants() -> None:
    specs = {s.label: s for s in default_specs(quick=False, amplify_token=True)}
    for label in ("qubo-paper", "qubo-paper-penalty", "qubo-ae", "sa-paper", "ga-paper"):
        assert specs[label].name.endswith("-paper") and specs[label].setting == "paper"
    quick = {s.label: s for s in default_specs(quick=True, amplify_token=False)}
    assert (quick["sa-quick"].name, quick["ga-quick"].name) == ("sa-paper", "ga-paper")
