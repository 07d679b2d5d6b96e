"""The decomposition: its sub-QUBOs, its solvers, the never-worse windows, info, limits."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import planners
from agri_gym import Field, score_tour
from planners.decompose import (
    AmplifySolver,
    DecomposeSettings,
    DwaveSASolver,
    EngineSolver,
    PathCost,
    SubPath,
    decompose,
)
from planners.decompose.solvers import SolveCall, order_costs
from planners.decompose.subqubo import block_costs, engine_problem


def _brute(sub: SubPath, pair, turn=None) -> float:  # type: ignore[no-untyped-def]
    best = np.inf
    for perm in itertools.permutations(range(sub.size)):
        seq = [v for v in (sub.head,) if v >= 0] + sub.items[list(perm)].tolist()
        seq += [v for v in (sub.tail,) if v >= 0]
        s = np.asarray(seq)
        c = float(pair(s[:-1], s[1:]).sum())
        if turn is not None:
            c += float(np.sum(turn(s[:-2], s[1:-1], s[2:])))
        best = min(best, c)
    return best


def test_engine_problem_energy_is_the_path_cost() -> None:
    field = Field.rectangle(3, 4)
    cost = PathCost(field)
    sub = SubPath(np.array([1, 2, 5, 6, 9]), head=0, tail=10)
    bc = block_costs(sub, cost.pairs)
    problem, offsets = engine_problem([bc])
    k = sub.size
    rng = np.random.default_rng(3)
    for _ in range(5):
        order = rng.permutation(k)
        x = np.zeros(problem.n)
        x[offsets[0] + np.arange(k) * k + order] = 1
        seq = [0, *sub.items[order].tolist(), 10]
        assert problem.energy(x)[0] == pytest.approx(cost.path(seq))
        assert order_costs(bc, order[None, :])[0] == pytest.approx(cost.path(seq))


def test_batched_engine_call_solves_every_block_optimally() -> None:
    field = Field.from_ascii("......\n..#...\n......\n......")
    cost = PathCost(field)
    subs = [
        SubPath(np.array([1, 2, 3, 4]), head=0, tail=5),
        SubPath(np.array([13, 14, 15]), head=12),
    ]
    costs = [block_costs(s, cost.pairs) for s in subs]
    res = EngineSolver(num_replicas=4).solve(subs, costs, SolveCall(0.2, 1))
    assert res.num_variables == 16 + 9
    for sub, c in zip(subs, res.costs, strict=True):
        assert c == pytest.approx(_brute(sub, cost.pairs))


def test_amplify_solver_takes_degree_3_turn_terms() -> None:
    field = Field.rectangle(3, 3)
    cost = PathCost(field)
    cells = np.asarray(field.targets)

    def turn(a, b, c):  # type: ignore[no-untyped-def]
        # 2 s for every change of heading (a made-up turn model).
        ra, ca = np.divmod(cells[a], 3)
        rb, cb = np.divmod(cells[b], 3)
        rc, cc = np.divmod(cells[c], 3)
        cross = (rb - ra) * (cc - cb) - (cb - ca) * (rc - rb)
        return np.where(cross != 0, 2.0, 0.0)

    sub = SubPath(np.array([1, 2, 3, 4]), head=0)
    costs = [block_costs(sub, cost.pairs)]

    solver = AmplifySolver(lambda lim, sd: planners.engine_client(time_limit_s=lim, seed=sd))
    cost_t = PathCost(field, turn)

    def full(s, orders):  # type: ignore[no-untyped-def]
        return np.array([cost_t.path([0, *s.items[o].tolist()]) for o in orders])

    res = solver.solve([sub], costs, SolveCall(0.3, 0, turn=turn, path_cost=full))
    assert res.orders[0] is not None
    assert res.costs[0] == pytest.approx(_brute(sub, cost.pairs, turn))


def test_quadratic_solvers_refuse_turn_terms() -> None:
    field = Field.rectangle(2, 3)
    sub = SubPath(np.array([1, 2]), head=0)
    costs = [block_costs(sub, PathCost(field).pairs)]
    for solver in (EngineSolver(), DwaveSASolver()):
        with pytest.raises(ValueError, match=r"quadratic|turn"):
            solver.solve([sub], costs, SolveCall(0.1, 0, turn=lambda a, b, c: a * 0.0))


@pytest.mark.parametrize("solver", [EngineSolver(num_replicas=4), DwaveSASolver(num_reads=2)])
def test_decompose_tour_is_valid_and_windows_never_worsen(solver) -> None:  # type: ignore[no-untyped-def]
    field = Field.from_ascii(
        "\n".join(
            "".join("#" if (r * 7 + c * 3) % 23 == 0 else "." for c in range(14)) for r in range(12)
        )
    )
    tour, info = decompose(field, solver, time_limit_s=1.5, seed=2)
    score = score_tour(field, tour)
    assert score.valid
    assert info["final_cost_s"] <= info["construct_cost_s"] + 1e-9
    assert info["final_cost_s"] == pytest.approx(score.flight_time_s)
    for key in ("calls", "subproblems", "vars_per_qubo_max", "solver_s", "rest_s", "stages"):
        assert key in info["subproblems"]
    settings = DecomposeSettings()
    most = max(settings.block_size, settings.max_window, settings.region_items)
    assert info["subproblems"]["vars_per_qubo_max"] <= most**2
    assert info["subproblems"]["subproblems"] >= 2
    for r in info["rounds"]:
        assert r["gain_s"] >= 0.0


def test_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="polish"):
        DecomposeSettings(polish="3opt")
    with pytest.raises(ValueError, match="unknown decompose"):
        planners.make("qubo", decompose={"tiles": 3})
    with pytest.raises(ValueError, match="window"):
        DecomposeSettings(window=1)
    with pytest.raises(ValueError, match="schedule"):
        DecomposeSettings(schedule="wx")
    with pytest.raises(ValueError, match="schedule"):
        DecomposeSettings(schedule="")
    with pytest.raises(ValueError, match="region_s"):
        DecomposeSettings(region_s=0.0)
    with pytest.raises(ValueError, match="region_items"):
        DecomposeSettings(region_items=1)


def test_qubo_planner_decomposes_above_its_direct_limit() -> None:
    field = Field.rectangle(12, 12)
    result = planners.make("qubo", backend="local").plan(field, seed=0, time_limit_s=1.5)
    assert result.info["method"] == "decomposition"
    assert score_tour(field, result.tour).valid
    assert result.info["feasible"]


def test_polish_variant_is_labelled() -> None:
    field = Field.rectangle(11, 11)
    r = planners.make("qubo", backend="local", polish="2opt").plan(field, seed=0, time_limit_s=1.0)
    assert r.info["settings"]["polish"] == "2opt"
    assert r.info["polish_gain_s"] >= 0.0
    assert score_tour(field, r.tour).valid


def _irregular(n: int) -> Field:
    from agri_gym.generators import scale_suite

    return next(f for f in scale_suite((n,)) if f.name == f"irregular-{n}x{n}")


@pytest.mark.parametrize("n, limit", [(20, 2.0), pytest.param(50, 8.0, marks=pytest.mark.slow)])
def test_the_decomposition_under_a_limit_gives_valid_tours(n: int, limit: float) -> None:
    """qubo and sa above the direct size; their wall time against the limit is measured by
    ``scripts/bench_time_limits.py`` (never a timed assert)."""
    field = _irregular(n)
    for name in ("qubo", "sa"):
        r = planners.make(name).plan(field, seed=0, time_limit_s=limit)
        assert score_tour(field, r.tour).valid


def test_a_loop_leaves_through_half_the_start_tile_and_comes_home_through_the_rest() -> None:
    """A closed 10x10 from the corner: the start alone, its tile-mates in two halves.

    With the start's tile flown first and whole, the loop ended a tile away from home (one
    25 m leg back: 104.0 s); with it split, the loop comes home from the start's own tile.
    """
    from planners.decompose import EngineSolver, decompose
    from planners.decompose.tiles import isolate, levels

    field = Field.rectangle(10, 10)
    parents = isolate(field, levels(field, 5, 25), 0)
    # level 0: the start alone; its 24 tile-mates in two groups of 12
    sizes = np.bincount(parents[0])
    assert sizes[parents[0][0]] == 1
    mates = np.flatnonzero(np.isin(parents[0], np.unique(parents[0][[1, 10, 11]])))
    assert sorted(np.bincount(parents[0][mates]).tolist())[-2:] == [12, 12]
    for seed in (0, 1):
        cells, info = decompose(field, EngineSolver(), time_limit_s=0.5, seed=seed, closed=True)
        last = cells[-1]
        assert abs(last // 10) + abs(last % 10) <= 2  # home is a cell or two away, not five
        assert info["final_cost_s"] < 102.0
        # the windows never lengthen the loop (a pair window once moved its last cell away)
        assert info["final_cost_s"] <= info["construct_cost_s"] + 1e-9


def test_the_start_is_alone_at_every_level_of_a_loop() -> None:
    from planners.decompose.tiles import isolate, levels

    field = Field.rectangle(20, 20, start=(0, 7))
    levels = levels(field, 3, 9)
    assert len(levels) >= 2  # the split must carry to the levels above
    parents = isolate(field, levels, int(field.target_position[field.start]))
    item, size = int(field.target_position[field.start]), field.n_targets
    for parent in parents:
        assert parent.size == size  # every item of this level has a parent
        assert np.sum(parent == parent[item]) == 1  # the start's item alone
        item, size = int(parent[item]), int(parent.max()) + 1


def _track_field() -> Field:
    """20x20 with a free track down column 12 and the start right of it."""
    rows = []
    for r in range(20):
        row = ["."] * 20
        row[12] = "-"
        if r == 14:
            row[17] = "S"
        rows.append("".join(row))
    return Field.from_ascii("\n".join(rows))


def test_a_tile_cut_by_a_track_is_two_groups_and_joining_them_costs_a_cell() -> None:
    from planners.decompose.run import DecompositionRun
    from planners.decompose.tiles import gap_penalties, levels

    field = _track_field()
    parents = levels(field, 5, 25)
    cells = np.asarray(field.targets)
    rc = np.stack([cells // 20, cells % 20], axis=1)
    groups = parents[0]
    # 16 tiles; the four of columns 10-14 hold targets on both sides of the track: 20 groups
    assert int(groups.max()) + 1 == 20
    for g in range(20):
        members = rc[groups == g]
        assert len({tuple(t) for t in (members // 5).tolist()}) == 1  # one tile
        assert len(set((members[:, 1] < 12).tolist())) == 1  # one side of the track
    run = DecompositionRun(field, EngineSolver(), 1.0, 0, None, DecomposeSettings())
    gap = gap_penalties(run, parents)[0]

    def group_of(r: int, c: int) -> int:
        return int(groups[int(field.target_position[r * 20 + c])])

    # 5 m cells at 5 m/s: the best leg across the track is 10 m, 2 s, one cell over a step
    assert gap(np.array([group_of(0, 11)]), np.array([group_of(0, 13)]))[0] == pytest.approx(1.0)
    assert gap(np.array([group_of(0, 11)]), np.array([group_of(5, 11)]))[0] == 0.0
    assert gap(np.array([group_of(0, 13)]), np.array([group_of(0, 15)]))[0] == 0.0
    assert gap(np.array([group_of(0, 13)]), np.array([group_of(0, 13)]))[0] == 0.0


def test_the_tour_crosses_a_track_twice_at_most_not_on_every_row_of_tiles() -> None:
    """Before tiles were cut at the track the construction crossed it 3-4 times (to 394.4 s)."""
    field = _track_field()
    for seed in (0, 1):
        cells, _ = decompose(field, EngineSolver(), time_limit_s=1.0, seed=seed)
        col = np.asarray(cells) % 20
        assert int(np.sum((col[:-1] < 12) != (col[1:] < 12))) <= 2
        assert score_tour(field, cells).flight_time_s < 390.0


def test_a_one_cell_pocket_joins_the_tile_it_opens_into() -> None:
    """(5, 4) opens only upwards, into the tile above: alone it would be a dead-end group."""
    from planners.decompose.tiles import levels

    rows = ["." * 10 for _ in range(10)]
    grid = [list(r) for r in rows]
    for r, c in ((5, 3), (6, 4), (5, 5)):
        grid[r][c] = "#"
    field = Field.from_ascii("\n".join("".join(r) for r in grid))
    group = levels(field, 5, 25)[0]

    def of(r: int, c: int) -> int:
        return int(group[int(field.target_position[r * 10 + c])])

    assert of(5, 4) == of(4, 4) == of(0, 0)
    assert of(5, 4) != of(6, 3)  # its own tile's part stays apart
    assert int(group.max()) + 1 == 4  # no group of its own: the four tiles
