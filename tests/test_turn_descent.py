"""The motion terms read in windows and the descent priced by them (planners.search.TurnDescent)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field
from agri_gym.costs import path_cost_terms, tour_time_s
from agri_gym.generators import random_irregular_field, realistic_field
from planners.search import TurnDescent

TURNS = DroneSpec(motion="stop-and-turn")


def _field(seed: int, rows: int, cols: int, accel: float) -> Field:
    drone = DroneSpec(5.0, "stop-and-turn", accel)
    return random_irregular_field(np.random.default_rng(seed), rows, cols).with_drone(drone)


def _order(field: Field, rng: np.random.Generator) -> np.ndarray:
    start = int(field.target_position[field.start])
    others = rng.permutation([p for p in range(field.n_targets) if p != start])
    return np.array([start, *others], dtype=np.int64)


@given(st.integers(0, 2**31), st.integers(3, 7), st.integers(3, 7), st.sampled_from([2.5, 10.0]))
def test_the_near_table_changes_no_term(seed: int, rows: int, cols: int, accel: float) -> None:
    field = _field(seed, rows, cols, accel)
    plain, near = path_cost_terms(field), path_cost_terms(field, near_radius=2)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        order = _order(field, rng)
        for a, b in zip(plain.path_terms(order), near.path_terms(order), strict=True):
            np.testing.assert_array_equal(a, b)  # bit for bit: the same computation
        assert near.total_s(order) == plain.total_s(order)


@given(st.integers(0, 2**31), st.integers(3, 6), st.integers(3, 6))
def test_a_window_holds_exactly_the_terms_inside_it(seed: int, rows: int, cols: int) -> None:
    field = _field(seed, rows, cols, 2.5)
    terms = path_cost_terms(field)
    rng = np.random.default_rng(seed)
    order = _order(field, rng)
    n = order.size
    padded = np.concatenate([[-1], order, [-1]])
    # the whole padded path is one window: every term
    assert terms.windows_s(padded[None, :])[0] == pytest.approx(terms.total_s(order), abs=1e-9)
    pair, turn, hop = terms.path_terms(order)
    lo, hi = sorted(rng.integers(0, n + 2, size=2).tolist())
    hi = max(hi, lo + 1)
    window = np.full((1, n + 4), -2)
    window[0, : hi - lo + 1] = padded[lo : hi + 1]
    # by hand: pair k joins padded k+1, k+2; turn k stops at padded k+1; hop k spans k .. k+3
    inside = sum(pair[k] for k in range(n - 1) if lo <= k + 1 and k + 2 <= hi)
    inside += sum(turn[k] for k in range(n) if lo <= k and k + 2 <= hi)
    inside += sum(hop[k] for k in range(n - 1) if lo <= k and k + 3 <= hi)
    assert terms.windows_s(window)[0] == pytest.approx(inside, abs=1e-9)


def test_bad_windows_and_radius_are_refused() -> None:
    field = Field.rectangle(3, 3, drone=TURNS)
    with pytest.raises(ValueError, match="near_radius"):
        path_cost_terms(field, near_radius=-1)
    with pytest.raises(ValueError, match="windows"):
        path_cost_terms(field).windows_s(np.array([1, 2, 3]))
    with pytest.raises(ValueError, match="permutation"):
        TurnDescent(field)(np.array([0, 1, 1, 2, 3, 4, 5, 6, 7]))
    with pytest.raises(ValueError, match="candidates"):
        TurnDescent(field, candidates=0)
    with pytest.raises(ValueError, match="at most 7"):  # its two windows could overlap
        TurnDescent(field, max_segment=8)


def _all_moves(order: np.ndarray) -> list[np.ndarray]:
    """Every or-opt of 1..3 targets and every 2-opt of ``order``, the first target fixed."""
    n, out = order.size, []
    for length in (1, 2, 3):
        for s in range(1, n - length + 1):
            seg, rest = order[s : s + length], np.concatenate([order[:s], order[s + length :]])
            for at in range(1, rest.size + 1):
                for piece in (seg, seg[::-1]):
                    out.append(np.concatenate([rest[:at], piece, rest[at:]]))
    for a in range(1, n - 1):
        for b in range(a + 1, n):
            out.append(np.concatenate([order[:a], order[a : b + 1][::-1], order[b + 1 :]]))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_descent_ends_where_no_move_improves_by_brute_force(seed: int) -> None:
    # every target a candidate: a mispriced move would leave an improving one untaken
    field = _field(seed, 4, 4, 2.5 if seed % 2 else 10.0)
    descent = TurnDescent(field, candidates=field.n_targets - 1, max_segment=3)
    start = _order(field, np.random.default_rng(seed))
    before = descent.terms.total_s(start)
    found = descent(start)
    assert not found.stopped_by_deadline
    assert found.order[0] == start[0]
    assert sorted(found.order.tolist()) == list(range(field.n_targets))
    assert found.seconds == pytest.approx(descent.terms.total_s(found.order), abs=1e-9)
    assert found.seconds < before - 1.0  # a random order is far from a local optimum
    best_move = min(descent.terms.total_s(o) for o in _all_moves(found.order))
    assert best_move >= found.seconds - 1e-9
    if descent.terms.exact:
        assert found.seconds == pytest.approx(tour_time_s(field, field.targets[found.order]))


def test_the_descent_straightens_a_zigzag_into_the_serpentine() -> None:
    # a 2 x 6 strip flown column by column: 11 runs of 5 m, each 2 sqrt(2) s at 2.5 m/s^2
    # (half the run accelerating, never at 5 m/s); the serpentine along the rows: two 25 m
    # runs of 2 + 3 + 2 s and one 5 m step
    field = Field.rectangle(2, 6, drone=TURNS)
    cells = [0, 6, 7, 1, 2, 8, 9, 3, 4, 10, 11, 5]
    assert tour_time_s(field, cells) == pytest.approx(11 * 2 * np.sqrt(2))
    found = TurnDescent(field)(field.target_position[cells])
    assert found.seconds == pytest.approx(2 * 7.0 + 2 * np.sqrt(2))
    assert field.targets[found.order].tolist() == [0, 1, 2, 3, 4, 5, 11, 10, 9, 8, 7, 6]


def test_the_descent_keeps_its_deadline() -> None:
    field = realistic_field(np.random.default_rng(5), 20, 20).with_drone(TURNS)
    descent = TurnDescent(field)
    order = _order(field, np.random.default_rng(0))
    gone = descent(order, deadline=time.perf_counter() - 1.0)
    assert gone.stopped_by_deadline and gone.rounds == 0
    np.testing.assert_array_equal(gone.order, order)
    t0 = time.perf_counter()
    cut = descent(order, deadline=t0 + 0.5)
    assert cut.stopped_by_deadline and cut.seconds < descent.terms.total_s(order)


def test_the_rl_polish_runs_the_turn_descent_only_where_the_drone_stops_to_turn() -> None:
    from planners.rl.polish import PathPolish

    cells = (0, 6, 7, 1, 2, 8, 9, 3, 4, 10, 11, 5)  # the zigzag above
    turns = Field.rectangle(2, 6, drone=TURNS)
    polish = PathPolish(turns, seed=0)
    tour, seconds = polish(cells, None)
    assert tour == (0, 1, 2, 3, 4, 5, 11, 10, 9, 8, 7, 6)
    assert seconds == pytest.approx(2 * 7.0 + 2 * np.sqrt(2))
    assert polish.info(tour_time_s(turns, cells), seconds)["turn_moves"] > 0
    paper = PathPolish(Field.rectangle(2, 6), seed=0)
    tour, _ = paper(cells, None)
    assert paper.turn_moves == 0  # distance only: the shared descent alone


def test_pricing_in_chunks_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    from planners.search import turn_descent

    field = _field(7, 7, 7, 2.5)
    order = _order(field, np.random.default_rng(7))
    whole = TurnDescent(field)(order)
    monkeypatch.setattr(turn_descent, "CHUNK", 97)  # many pieces, none aligned to a family
    pieces = TurnDescent(field)(order)
    np.testing.assert_array_equal(pieces.order, whole.order)
    assert pieces.seconds == whole.seconds and pieces.rounds == whole.rounds
