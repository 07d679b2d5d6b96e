"""The local annealing engine: numpy API, numba and torch kernels, and the Amplify client."""

from __future__ import annotations

import importlib.util
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

amplify = pytest.importorskip("amplify")


from conftest import kernels_loaded_by, shared_data  # noqa: E402

from agri_gym import Field, score_tour, travel_time_matrix  # noqa: E402
from planners.engine import (  # noqa: E402
    anneal,
    build_problem,
    engine_client,
    warmup,
)
from planners.engine.client import problem_from_amplify  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _kernels_loaded() -> None:
    warmup()


# --- helpers: models built here, independently of the engine -------------------------------


def path_model(rows: int, cols: int):
    """The path QUBO (shifted T, start fixed): x[t, k], t = 1..n-1, k over non-start targets."""
    field = Field.rectangle(rows, cols)
    t_mat = travel_time_matrix(field)
    n = t_mat.shape[0]
    s = int(field.target_position[field.start])
    others = [k for k in range(n) if k != s]
    shift = float(t_mat[~np.eye(n, dtype=bool)].min())
    tp = t_mat - shift
    ts = tp[np.ix_(others, others)]
    m = n - 1
    x = amplify.VariableGenerator().array("Binary", (m, m))
    obj = ((x[:-1] @ ts) * x[1:]).sum() + (x[0] * tp[s, others]).sum() + (n - 1) * shift
    model = amplify.Model(obj, amplify.one_hot(x, axis=1) + amplify.one_hot(x, axis=0))
    return model, x, field, others


def decode_tour(values: np.ndarray, field: Field, others: list[int]) -> tuple[int, ...]:
    targets = field.targets
    order = values.argmax(axis=1)
    return (field.start, *(targets[others[k]] for k in order))


def poly_energy(poly, values: list[float]) -> float:
    """Evaluate an Amplify polynomial from its coefficient dict (no engine code involved)."""
    total = 0.0
    for key, coef in poly.as_dict().items():
        total += coef * float(np.prod([values[v] for v in key])) if key else coef
    return total


def random_qubo(n: int, density: float, seed: int):
    rng = np.random.default_rng(seed)
    ii, jj = np.triu_indices(n, k=1)
    keep = rng.random(ii.size) < density
    qi, qj = ii[keep], jj[keep]
    qv = rng.normal(size=qi.size)
    h = rng.normal(size=n)
    return h, qi, qj, qv


def brute_force_min(h, qi, qj, qv, n: int, const: float = 0.0) -> float:
    xs = np.array(list(itertools.product([0, 1], repeat=n)), dtype=float)
    e = const + xs @ h + np.sum(xs[:, qi] * xs[:, qj] * qv, axis=1)
    return float(e.min())


def load_bench_qaplib():
    spec = importlib.util.spec_from_file_location("bench_qaplib", ROOT / "scripts/bench_qaplib.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# --- numpy-level API ---------------------------------------------------------------------


def test_energies_recomputed_independently_and_no_drift() -> None:
    h, qi, qj, qv = random_qubo(14, 0.4, seed=1)
    prob = build_problem(14, const=0.5, linear=(np.arange(14), h), quadratic=(qi, qj, qv))
    res = anneal(prob, num_sweeps=200, seed=3, device="cpu")
    for state, e in zip(res.states, res.energies, strict=True):
        xs = state.astype(float)
        direct = 0.5 + xs @ h + np.sum(xs[qi] * xs[qj] * qv)
        assert e == pytest.approx(direct, abs=1e-9)
    assert res.params["energy_drift"] < 1e-9
    assert res.best_energy == pytest.approx(brute_force_min(h, qi, qj, qv, 14, 0.5), abs=1e-9)


def test_penalty_qubo_without_constraints_via_amplify() -> None:
    # A generic QUBO with an Equal-to-one penalty written into the objective by hand.
    h, qi, qj, qv = random_qubo(12, 0.5, seed=7)
    q = amplify.VariableGenerator().array("Binary", 12)
    obj = amplify.Poly(0.0)
    for i in range(12):
        obj += h[i] * q[i]
    for a, b, v in zip(qi, qj, qv, strict=True):
        obj += v * q[int(a)] * q[int(b)]
    obj += 3.0 * (q[0] + q[1] + q[2] - 1) ** 2
    result = amplify.solve(obj, engine_client(num_sweeps=300, time_limit_s=None, seed=1))
    best = result.best
    values = [float(best.values[q[i]]) for i in range(12)]
    assert best.objective == pytest.approx(poly_energy(obj, values), abs=1e-9)
    # Brute force on the same polynomial's coefficients.
    d = obj.as_dict()
    hh = np.zeros(12)
    pi, pj, pv = [], [], []
    ids = {q[i].as_variable().id: i for i in range(12)}
    for key, c in d.items():
        if len(key) == 1:
            hh[ids[key[0]]] += c
        elif len(key) == 2:
            pi.append(ids[key[0]])
            pj.append(ids[key[1]])
            pv.append(c)
    opt = brute_force_min(hh, np.array(pi), np.array(pj), np.array(pv), 12, d.get((), 0.0))
    assert best.objective == pytest.approx(opt, abs=1e-9)


def test_one_way_groups_and_free_variables_field_mode() -> None:
    # 3 one-way groups of 3 plus 3 free bits, random couplings; brute force over feasible x.
    n = 12
    h, qi, qj, qv = random_qubo(n, 0.6, seed=11)
    groups = [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    prob = build_problem(n, linear=(np.arange(n), h), quadratic=(qi, qj, qv), one_hot=groups)
    assert len(prob.groups) == 3 and prob.free.tolist() == [9, 10, 11] and not prob.blocks
    res = anneal(prob, num_sweeps=300, seed=0, device="cpu")
    assert res.params["mode"] == "field"
    xs = np.array(list(itertools.product([0, 1], repeat=n)))
    ok = np.all(np.stack([xs[:, g].sum(axis=1) == 1 for g in groups]), axis=0)
    xs = xs[ok].astype(float)
    e = xs @ h + np.sum(xs[:, qi] * xs[:, qj] * qv, axis=1)
    for state in res.states:
        assert all(state[g].sum() == 1 for g in groups)
    assert res.best_energy == pytest.approx(e.min(), abs=1e-9)
    assert res.params["energy_drift"] < 1e-9


def test_permutation_block_detected_on_partial_grid_and_kept() -> None:
    # A 4x4 permutation matrix with two forbidden cells (no variable there).
    cells = [(r, c) for r in range(4) for c in range(4) if (r, c) not in {(0, 0), (2, 3)}]
    var = {rc: k for k, rc in enumerate(cells)}
    rows = [[var[(r, c)] for c in range(4) if (r, c) in var] for r in range(4)]
    cols = [[var[(r, c)] for r in range(4) if (r, c) in var] for c in range(4)]
    rng = np.random.default_rng(2)
    n = len(cells)
    qi, qj = np.triu_indices(n, k=1)
    qv = rng.normal(size=qi.size)
    prob = build_problem(n, quadratic=(qi, qj, qv), one_hot=[*rows, *cols])
    assert len(prob.blocks) == 1 and prob.blocks[0].size == 4 and not prob.penalized_groups
    res = anneal(prob, num_sweeps=100, seed=0, device="cpu", mode="field")
    for state in res.states:
        assert prob.is_structurally_feasible(state)
    best = np.inf
    for p in itertools.permutations(range(4)):
        if all((r, p[r]) in var for r in range(4)):
            x = np.zeros(n)
            x[[var[(r, p[r])] for r in range(4)]] = 1
            best = min(best, float(np.sum(x[qi] * x[qj] * qv)))
    assert res.best_energy == pytest.approx(best, abs=1e-9)


def test_fixed_start_written_as_constraint_is_presolved() -> None:
    # The full n x n path model with the start pinned by a one-variable constraint
    # x[0, s] == 1: presolve fixes row 0 and column s, leaving an (n-1) x (n-1) block.
    field = Field.rectangle(4, 4)
    t_mat = travel_time_matrix(field)
    n = t_mat.shape[0]
    x = amplify.VariableGenerator().array("Binary", (n, n))
    obj = ((x[:-1] @ (t_mat - 1.0)) * x[1:]).sum() + (n - 1) * 1.0
    cons = amplify.one_hot(x, axis=1) + amplify.one_hot(x, axis=0)
    cons += amplify.equal_to(x[0, 0], 1)
    model = amplify.Model(obj, cons)
    result = amplify.solve(model, engine_client(num_sweeps=200, time_limit_s=None))
    info = result.client_result.info
    assert info["blocks"] == [n - 1] and info["fixed_vars"] == 2 * n - 1
    assert info["penalized_groups"] == 0 and info["free_vars"] == 0
    assert result.client_result.engine.params["mode"] == "dense"
    values = np.asarray(x.evaluate(result.best.values))
    assert result.best.feasible and values[0, 0] == 1
    assert result.best.objective == pytest.approx(15.0)
    assert result.client_result.engine.params["energy_drift"] < 1e-9


def test_presolve_fixes_forced_variables() -> None:
    g = np.arange(9).reshape(3, 3)
    prob = build_problem(9, quadratic=([1], [4], [1.0]), one_hot=[*g.tolist(), *g.T.tolist(), [0]])
    assert prob.fixed.tolist() == [0, 1, 2, 3, 6] and prob.fixed_values.tolist() == [1, 0, 0, 0, 0]
    assert [b.size for b in prob.blocks] == [2] and prob.free.size == 0
    # Two variables pinned to 1 in one group: a contradiction, left to the penalties.
    bad = build_problem(3, one_hot=[[0, 1, 2], [0], [1]])
    assert bad.fixed.size == 0 and bad.penalized_groups == (0, 1, 2)


def test_overlapping_groups_fall_back_to_penalties() -> None:
    # Variable 0 is in three groups: no move keeps all three, so they become penalties.
    prob = build_problem(5, linear={0: -1.0}, one_hot=[[0, 1], [0, 2], [0, 3, 4]])
    assert prob.penalized_groups == (0, 1, 2) and prob.free.size == 5
    res = anneal(prob, num_sweeps=50, seed=0, device="cpu")
    assert res.best.tolist() == [1, 0, 0, 0, 0]
    assert res.best_energy == pytest.approx(-1.0)


# --- the Amplify client ---------------------------------------------------------------------


def test_amplify_solve_path_6x6_optimal_and_constraints_respected() -> None:
    model, x, field, others = path_model(6, 6)
    client = engine_client(num_sweeps=400, time_limit_s=None, seed=25)
    result = amplify.solve(model, client, filter_solution=False)
    assert len(result.solutions) >= 1
    for k, sol in enumerate(result.solutions):
        values = np.asarray(x.evaluate(sol.values))
        assert sol.feasible
        assert np.all(values.sum(axis=0) == 1) and np.all(values.sum(axis=1) == 1)
        if k == 0:
            # The objective Amplify reports equals the polynomial's value, term by term...
            vals = values.ravel().astype(float).tolist()
            assert sol.objective == pytest.approx(poly_energy(model.objective, vals), abs=1e-9)
        # ...and, since the shift is the same for every tour, the scorer's flight time.
        tour = decode_tour(values, field, others)
        assert score_tour(field, tour).flight_time_s == pytest.approx(sol.objective, abs=1e-9)
    assert result.best.objective == pytest.approx(35.0)
    assert result.client_result.info["blocks"] == [35]


def test_same_seed_same_result_in_work_bounded_mode() -> None:
    model, _, _, _ = path_model(4, 4)

    def run(seed: int) -> list[tuple[list[float], float]]:
        res = amplify.solve(model, engine_client(num_sweeps=50, time_limit_s=None, seed=seed))
        return [(list(s.values.values()), s.objective) for s in res.solutions]

    assert run(5) == run(5)
    h, qi, qj, qv = random_qubo(30, 0.3, seed=4)
    prob = build_problem(30, linear=(np.arange(30), h), quadratic=(qi, qj, qv))
    a = anneal(prob, num_sweeps=20, seed=9, device="cpu", num_replicas=4)
    b = anneal(prob, num_sweeps=20, seed=9, device="cpu", num_replicas=4)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.energies, b.energies)


def test_work_bounded_result_independent_of_thread_count() -> None:
    # Per-replica random streams: the same seed and sweeps give the same states on 1 thread.
    code = (
        "import numpy as np, hashlib\n"
        "from planners.engine import anneal, build_problem\n"
        "g = np.arange(25).reshape(5, 5)\n"
        "rng = np.random.default_rng(0)\n"
        "i, j = np.triu_indices(25, k=1)\n"
        "p = build_problem(25, quadratic=(i, j, rng.normal(size=i.size)),\n"
        "                  one_hot=[*g.tolist(), *g.T.tolist()])\n"
        "r = anneal(p, time_limit_s=None, num_sweeps=300, seed=3, device='cpu')\n"
        "print(hashlib.sha1(r.states.tobytes() + r.energies.tobytes()).hexdigest())\n"
    )
    import os

    outs = []
    for threads in ("1", "2"):
        env = {**os.environ, "NUMBA_NUM_THREADS": threads}
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        outs.append(done.stdout.strip())
    assert outs[0] == outs[1] and len(outs[0]) == 40


def test_a_time_limit_still_finds_the_ground_state() -> None:
    """Short limits; their execution times against the limit: scripts/bench_time_limits.py."""
    model, _, _, _ = path_model(6, 6)
    for limit in (0.1, 0.3):
        result = amplify.solve(model, engine_client(time_limit_s=limit, seed=0))
        assert result.best.feasible
    prob = build_problem(200, quadratic=(np.arange(199), np.arange(1, 200), np.ones(199)))
    res = anneal(prob, time_limit_s=0.1, seed=0, device="cpu")
    assert res.best_energy == pytest.approx(0.0)


def test_qaplib_small_instance_reaches_optimum() -> None:
    qaplib = shared_data("qaplib")
    bq = load_bench_qaplib()
    row = bq.solve_instance("had12", qaplib, time_limit_s=0.3, seed=0, client_kw={})
    assert row["feasible"]
    assert row["gap_pct"] <= 1.0
    assert row["cost"] == pytest.approx(row["amplify_objective"])  # two independent evaluations
    assert row["cost"] >= 1652  # never below the known optimum


def test_problem_from_amplify_general_linear_equality_becomes_penalty() -> None:
    q = amplify.VariableGenerator().array("Binary", 3)
    model = amplify.Model(q[0] - q[1], amplify.equal_to(2 * q[0] + q[1] + q[2], 2))
    prob, n_vars = problem_from_amplify(model.objective, model.constraints)
    assert n_vars == 3 and not prob.blocks and not prob.groups
    for bits in itertools.product([0, 1], repeat=3):
        x = np.asarray(bits)
        expect = x[0] - x[1] + (2 * x[0] + x[1] + x[2] - 2) ** 2
        assert prob.energy(x)[0] == pytest.approx(expect)
    result = amplify.solve(model, engine_client(num_sweeps=50, time_limit_s=None))
    # Feasible: (1, 0, 0) with objective 1 and (0, 1, 1) with objective -1.
    assert result.best.feasible and result.best.objective == pytest.approx(-1.0)


# --- torch kernel (CPU torch here; CUDA when a GPU is present) ------------------------------


def test_torch_kernel_on_cpu_matches_problem() -> None:
    pytest.importorskip("torch")
    model, x, field, others = path_model(4, 4)
    result = amplify.solve(model, engine_client(num_sweeps=200, time_limit_s=None, device="torch"))
    assert result.client_result.engine.device == "torch"
    values = np.asarray(x.evaluate(result.best.values))
    assert result.best.feasible
    tour = decode_tour(values, field, others)
    assert score_tour(field, tour).flight_time_s == pytest.approx(15.0)
    h, qi, qj, qv = random_qubo(12, 0.5, seed=21)
    prob = build_problem(12, linear=(np.arange(12), h), quadratic=(qi, qj, qv), one_hot=[[0, 1]])
    res = anneal(prob, num_sweeps=300, seed=0, device="torch", num_replicas=16)
    assert res.params["energy_drift"] < 1e-6
    assert all(s[0] + s[1] == 1 for s in res.states)


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"time_limit_s": 0}, "time_limit_s"),
        ({"time_limit_s": -1.0}, "time_limit_s"),
        ({"time_limit_s": float("nan")}, "time_limit_s"),
        ({"num_replicas": 0}, "num_replicas"),
        ({"num_replicas": -3}, "num_replicas"),
        ({"num_sweeps": 0}, "num_sweeps"),
        ({"device": "tpu"}, "device"),
        ({"seed": -1}, "seed"),
        ({"time_limit_s": None}, "num_sweeps"),
        ({"colour": "red"}, "unknown engine option"),
        ({"max_solutions": 0}, "max_solutions"),
    ],
)
def test_bad_settings_raise_value_error(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        engine_client(**kwargs)


def test_bad_problem_input() -> None:
    with pytest.raises(ValueError, match="out of range"):
        build_problem(3, quadratic=([0], [5], [1.0]))
    with pytest.raises(ValueError, match="empty"):
        build_problem(3, one_hot=[[]])
    with pytest.raises(ValueError, match="repeats"):
        build_problem(3, one_hot=[[1, 1]])
    with pytest.raises(ValueError, match="finite"):
        build_problem(2, linear={0: float("inf")})
    prob = build_problem(2)
    with pytest.raises(ValueError, match="num_temps"):
        anneal(prob, num_sweeps=1, num_replicas=6, num_temps=4, device="cpu")
    with pytest.raises(ValueError, match="mode"):
        anneal(prob, num_sweeps=1, device="cpu", mode="fast")
    q = amplify.VariableGenerator().array("Binary", 3)
    with pytest.raises(ValueError, match="degree"):
        problem_from_amplify(q[0] * q[1] * q[2], None)


def test_declared_permutation_blocks_and_warm_start() -> None:
    from planners.engine import anneal, build_problem

    # Two independent 3x3 permutation blocks declared directly; linear costs pick a column.
    h = np.zeros(18)
    best_cols = ([2, 0, 1], [1, 2, 0])
    for b, cols in enumerate(best_cols):
        for r, c in enumerate(cols):
            h[9 * b + 3 * r + c] = -1.0
    grids = [np.arange(9).reshape(3, 3), 9 + np.arange(9).reshape(3, 3)]
    problem = build_problem(18, linear=(np.arange(18), h), permutation_blocks=grids)
    assert len(problem.blocks) == 2 and problem.free.size == 0
    init = np.zeros(18, dtype=np.int8)
    for g in grids:
        init[g[np.arange(3), np.arange(3)]] = 1
    res = anneal(problem, num_sweeps=50, num_replicas=2, seed=0, device="cpu", initial_state=init)
    assert res.best_energy == pytest.approx(-6.0)
    assert res.params["warm_start"] is True
    with pytest.raises(ValueError, match="one-hot"):
        anneal(problem, num_sweeps=5, device="cpu", initial_state=np.ones(18))
    with pytest.raises(ValueError, match="shares a variable"):
        build_problem(9, permutation_blocks=[np.arange(9).reshape(3, 3)], one_hot=[[0, 1]])


def test_sparse_row_pairs_match_the_dense_mask() -> None:
    from planners.engine.moves_kernels import row_pair_mask, row_pairs_sparse

    rng = np.random.default_rng(5)
    n, n_rows = 60, 12
    var_row = rng.integers(-1, n_rows, size=n)
    i = rng.integers(0, n, size=150)
    j = rng.integers(0, n, size=150)
    keep = i != j
    problem = build_problem(n, quadratic=(i[keep], j[keep], np.ones(int(keep.sum()))))
    order = np.argsort(var_row, kind="stable").astype(np.int64)
    pa, pb = row_pairs_sparse(problem.indptr, problem.indices, var_row, order, n_rows)
    got = sorted(zip(pa.tolist(), pb.tolist(), strict=True))
    ma, mb = np.nonzero(row_pair_mask(problem.indptr, problem.indices, var_row, n_rows))
    assert got == list(zip(ma.tolist(), mb.tolist(), strict=True))


def test_warmup_loads_every_kernel_a_path_qubo_plan_runs() -> None:
    """Nothing compiles (or loads) inside a plan()'s budget after the planner is built.

    In a fresh process, so that no earlier test's kernels hide a missing one: on a machine
    without numba's cache a kernel first met inside ``plan()`` compiles there (a 1 s plan of a
    path QUBO took 22 s when the one-replica descent's specialisation was not warmed).
    """
    loaded = kernels_loaded_by(
        tuple(f"planners.engine.{m}_kernels" for m in ("dense", "field", "moves")),
        "import planners\nfrom agri_gym import Field\n"
        "planner = planners.make('qubo', backend='local')",
        "for side in (4, 11):\n"
        "    planner.plan(Field.rectangle(side, side), seed=0, time_limit_s=0.3)",
    )
    assert loaded == []
