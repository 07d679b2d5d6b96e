"""Kicks out of the turn-aware descent's local optima (planners.search.TurnKicks)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field
from agri_gym.generators import random_irregular_field, realistic_field
from planners.search import TurnDescent, TurnKicks

TURNS = DroneSpec(5.0, "stop-and-turn", 2.5)


def _start_first(field: Field, rng: np.random.Generator) -> np.ndarray:
    start = int(field.target_position[field.start])
    others = rng.permutation([p for p in range(field.n_targets) if p != start])
    return np.array([start, *others], dtype=np.int64)


def _moved(path: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``path`` with a stretch moved elsewhere or two stretches swapped (the start stays)."""
    n = path.size
    a, m, b = np.sort(rng.choice(np.arange(1, n), size=3, replace=False))
    if rng.random() < 0.5:  # swap path[a:m] and path[m:b]
        return np.concatenate([path[:a], path[m:b], path[a:m], path[b:]])
    return np.concatenate([path[:a], path[a:m][::-1], path[m:]])  # a reversal


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.integers(4, 8), st.integers(4, 8))
def test_a_descent_from_a_kick_ends_at_a_local_optimum_of_every_move(
    seed: int, rows: int, cols: int
) -> None:
    # the first round prices only the moves near the kick: had it left out one that improves,
    # a descent that prices every move would find it
    field = random_irregular_field(np.random.default_rng(seed), rows, cols).with_drone(TURNS)
    if field.n_targets < 6:
        return
    descent = TurnDescent(field)
    rng = np.random.default_rng(seed)
    local = descent(_start_first(field, rng)).order
    for _ in range(3):
        kicked = _moved(local, rng)
        found = descent(kicked, since=local)
        assert found.seconds <= descent.terms.total_s(kicked) + 1e-9
        again = descent(found.order)
        assert again.moves == 0 and not again.stopped_by_deadline
        local = found.order


def test_a_kick_that_changes_nothing_is_a_local_optimum_at_once() -> None:
    field = realistic_field(np.random.default_rng(3), 10, 10).with_drone(TURNS)
    descent = TurnDescent(field)
    local = descent(_start_first(field, np.random.default_rng(0))).order
    same = descent(local, since=local)
    assert same.moves == 0 and same.rounds == 1
    np.testing.assert_array_equal(same.order, local)


def test_kicks_lower_a_local_optimum_and_keep_their_deadline() -> None:
    field = realistic_field(np.random.default_rng(7), 16, 16).with_drone(TURNS)
    descent = TurnDescent(field)
    local = descent(_start_first(field, np.random.default_rng(1))).order
    before = descent.terms.total_s(local)
    t0 = time.perf_counter()
    # seed 3's second kick is the first to lower this path: two seconds leave a wide margin
    found = TurnKicks(descent)(local, t0 + 2.0, np.random.default_rng(3))
    assert time.perf_counter() - t0 < 3.0
    assert found.kicks > 0 and 0 < found.kept <= found.kicks
    assert found.seconds < before
    assert found.seconds == pytest.approx(descent.terms.total_s(found.order), abs=1e-9)
    assert sorted(found.order.tolist()) == list(range(field.n_targets))
    assert found.order[0] == local[0]  # the start stays first
    # past its deadline it kicks nothing
    gone = TurnKicks(descent)(local, time.perf_counter() - 1.0, np.random.default_rng(0))
    assert gone.kicks == 0 and gone.seconds == before


def test_a_kick_is_judged_with_the_seconds_its_end_adds() -> None:
    field = realistic_field(np.random.default_rng(7), 12, 12).with_drone(TURNS)
    descent = TurnDescent(field)
    local = descent(_start_first(field, np.random.default_rng(2))).order
    # any other end costs an hour: no kick that moves the end is kept
    end_s = np.full(field.n_targets, 3600.0)
    end_s[local[-1]] = 0.0
    found = TurnKicks(descent)(local, time.perf_counter() + 0.5, np.random.default_rng(0), end_s)
    assert found.order[-1] == local[-1]
    assert found.seconds == pytest.approx(descent.terms.total_s(found.order), abs=1e-9)
    for bad in (np.zeros(3), np.full(field.n_targets, np.nan)):
        with pytest.raises(ValueError, match="end_s"):
            TurnKicks(descent)(local, 0.0, np.random.default_rng(0), bad)


def test_a_path_too_short_to_kick_stands() -> None:
    field = Field.rectangle(2, 4, drone=TURNS)
    descent = TurnDescent(field)
    order = np.arange(field.n_targets)
    found = TurnKicks(descent)(order, time.perf_counter() + 0.2, np.random.default_rng(0))
    assert found.kicks == 0
    np.testing.assert_array_equal(found.order, order)


def test_bad_kick_settings_are_refused() -> None:
    field = Field.rectangle(4, 4, drone=TURNS)
    descent = TurnDescent(field)
    with pytest.raises(ValueError, match="TurnDescent"):
        TurnKicks("descent")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shortest"):
        TurnKicks(descent, shortest=1)
    with pytest.raises(ValueError, match="at least shortest"):
        TurnKicks(descent, shortest=9, longest=8)
    for share in (1.5, -0.1, True, "half"):
        with pytest.raises(ValueError, match="stretch_share"):
            TurnKicks(descent, stretch_share=share)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="Generator"):
        TurnKicks(descent)(np.arange(16), 1.0, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="permutation"):
        TurnKicks(descent)(np.arange(15), 1.0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="since"):
        descent(np.arange(16), since=np.arange(15))
