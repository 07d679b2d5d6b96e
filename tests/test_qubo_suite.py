"""The general-QUBO suite's quick subset: known optima found on work budgets (not timings).

Each run has a ``num_sweeps`` budget, so it is the same on every run, machine and thread
count: the asserts are on what the engine finds, never on how long it took. The instances'
known bests are checked independently (brute force on small ones, the stated QAPLIB
permutation), and the reproducibility promise is checked in fresh processes.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_data
from hypothesis import given, settings
from hypothesis import strategies as st

from agri_gym.public_data import find_dataset
from planners.bench.qubo_instances import (
    QuboInstance,
    maxcut_from_edges,
    planted_loops,
    planted_maxcut,
    qap_penalty_qubo,
    qaplib_instance,
    random_graph,
    read_gset,
    toroidal_grid,
    wishart_planted,
)
from planners.bench.qubo_suite import run_engine, run_qubo_suite
from planners.cli import main
from planners.engine import first_distinct, warmup
from planners.engine.tempering import GENERAL_MAX_RATIO, ladder_from_deltas

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _kernels_loaded() -> None:
    warmup()


def brute_force(inst: QuboInstance) -> float:
    xs = np.array(list(itertools.product([0, 1], repeat=inst.n)), dtype=np.int8)
    return float(inst.energies(xs).min())


# --- the instances' known bests, checked without the engine ----------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_planted_loops_are_ground_states_by_brute_force(seed: int) -> None:
    n = 16
    edges, w, t, e_t = planted_loops(n, toroidal_grid(4, 4), 0.5, seed)
    best_cut = (int(w.sum()) - e_t) // 2
    inst = maxcut_from_edges("tiny", n, edges, w, best_cut, "planted", ((t + 1) // 2))
    assert inst.energies(inst.planted)[0] == inst.known_best
    assert brute_force(inst) == inst.known_best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wishart_planted_state_is_optimal_by_brute_force(seed: int) -> None:
    inst = wishart_planted(14, 0.5, seed)
    assert inst.energies(inst.planted)[0] == pytest.approx(0.0, abs=1e-9)
    assert brute_force(inst) >= -inst.tolerance()
    # the complement is the other ground state (no linear term in the Ising form)
    assert inst.energies(1 - inst.planted)[0] == pytest.approx(0.0, abs=1e-9)


def test_graph_generators_match_rudy_counts() -> None:
    edges = random_graph(800, 6.0, seed=1)
    assert edges.shape == (19176, 2)  # G1's edge count: 6% of 800 * 799 / 2
    assert len({(int(a), int(b)) for a, b in edges}) == 19176
    assert toroidal_grid(20, 40).shape == (1600, 2)  # G11's: a 2-D torus of 800 nodes
    with pytest.raises(ValueError, match="density"):
        random_graph(10, 120.0, seed=0)
    with pytest.raises(ValueError, match="rows"):
        planted_maxcut("torus", 100, 0.5, 0, rows=7)


def test_read_gset_file(tmp_path: Path) -> None:
    (tmp_path / "G99").write_text("4 4\n1 2 1\n2 3 1\n3 4 1\n4 1 1\n")
    inst = read_gset(tmp_path / "G99")
    assert inst.family == "gset" and inst.n == 4
    assert brute_force(inst) == -4.0  # an even cycle: every edge cut


def test_qaplib_instance_and_its_penalty_qubo() -> None:
    inst = qaplib_instance(shared_data("qaplib"), "had12")
    assert inst.energies(inst.planted)[0] == inst.known_best == 1652
    const, h, qi, qj, qv, lam = qap_penalty_qubo(*inst.qap)
    x = inst.planted.astype(float)
    assert const + h @ x + (x[qi] * x[qj]) @ qv == pytest.approx(1652)
    # the empty assignment costs 0 in the objective, 24 lam in penalties
    assert const == pytest.approx(24 * lam) and lam > 0


# --- the engine finds them on work budgets ------------------------------------------------------


def test_engine_finds_had12_optimum_through_amplify() -> None:
    pytest.importorskip("amplify")
    inst = qaplib_instance(shared_data("qaplib"), "had12")
    row = run_engine(inst, time_limit_s=None, seed=0, num_sweeps=300)
    assert row["feasible"] and row["found"] and row["best_energy"] == 1652
    assert row["best_energy"] == pytest.approx(row["amplify_objective"])
    assert row["stopped_by"] == "num_sweeps" and row["sweeps_per_replica"] >= 300


def test_engine_finds_planted_maxcut_on_a_torus() -> None:
    inst = planted_maxcut("torus", 400, 0.5, 8, rows=20)
    row = run_engine(inst, time_limit_s=None, seed=0, num_sweeps=2000)
    assert row["found"], row["gap"]
    assert row["best_energy"] == inst.known_best


def test_engine_finds_planted_dense_qubo() -> None:
    inst = wishart_planted(150, 1.0, 7)
    row = run_engine(inst, time_limit_s=None, seed=0, num_sweeps=500)
    assert row["found"], row["gap"]
    assert inst.qv.size == 150 * 149 // 2  # every coupling non-zero


# --- reproducibility: fresh processes, one and two threads --------------------------------------

REPRO = """
import hashlib, json, sys
import numpy as np
from planners.bench.qubo_instances import planted_maxcut, qaplib_instance
from planners.bench.qubo_suite import engine_problem
from planners.engine import EngineClient, anneal
out = {}
inst = planted_maxcut("torus", 400, 0.5, 8, rows=20)
r = anneal(engine_problem(inst), time_limit_s=None, num_sweeps=400, seed=5, device="cpu")
out["maxcut"] = hashlib.sha1(r.states.tobytes() + r.energies.tobytes()).hexdigest()
out["work"] = [r.params["rounds"], r.params["replica_sweeps"], r.params["stopped_by"]]
if sys.argv[1]:
    import amplify
    from planners.bench.qubo_instances import qap_model
    q = qaplib_instance(sys.argv[1], "had12")
    model, x = qap_model(*q.qap)
    client = EngineClient(time_limit_s=None, num_sweeps=200, seed=3, num_reads=2, device="cpu")
    res = amplify.solve(model, client, filter_solution=False)
    eng = res.client_result.engine
    out["qap"] = hashlib.sha1(eng.states.tobytes() + eng.energies.tobytes()).hexdigest()
    out["qap_best"] = res.best.objective
print(json.dumps(out))
"""


def test_num_sweeps_runs_repeat_exactly_in_fresh_processes_and_thread_counts() -> None:
    data = find_dataset("qaplib")
    qaplib = str(data) if data is not None and importlib.util.find_spec("amplify") else ""
    outs = []
    for threads in ("1", "2"):
        env = {**os.environ, "NUMBA_NUM_THREADS": threads, "PYTHONPATH": str(ROOT)}
        done = subprocess.run(
            [sys.executable, "-c", REPRO, qaplib],
            env=env,
            capture_output=True,
            text=True,
            check=True,
            cwd=ROOT,
        )
        outs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    assert outs[0] == outs[1]
    assert outs[0]["work"][2] == "num_sweeps"
    if qaplib:
        assert outs[0]["qap_best"] == 1652


# --- the suite runner: files, resuming, the comparison samplers ----------------------------------


def test_run_qubo_suite_writes_rows_and_resumes(tmp_path: Path) -> None:
    pytest.importorskip("amplify")
    qaplib = shared_data("qaplib")
    seen: list[str] = []
    kw = {
        "families": ("qaplib",),
        "seeds": (0,),
        "time_limit_s": 0.2,
        "num_sweeps": 200,
        "solvers": ("engine", "dwave-sa"),
        "qaplib_dir": qaplib,
        "instance_names": ("had12",),
    }
    res = run_qubo_suite(tmp_path, progress=lambda r: seen.append(r["solver"]), **kw)
    assert seen == ["engine", "dwave-sa"] and not res.interrupted
    assert (tmp_path / "rows.csv").read_text().count("\n") == 3
    summary = json.loads((tmp_path / "summary.json").read_text())["summary"]
    entry = summary["qaplib"]["instances"]["had12"]
    assert entry["engine_found"] == 1 and entry["engine_over_dwave-sa"] > 0
    again = run_qubo_suite(tmp_path, progress=lambda r: seen.append("again"), **kw)
    assert "again" not in seen and len(again.rows) == 2  # resumed from rows.jsonl
    with pytest.raises(ValueError, match="unknown family"):
        run_qubo_suite(tmp_path, families=("tsp",))
    with pytest.raises(ValueError, match="no instance"):
        run_qubo_suite(tmp_path, families=("qaplib",), qaplib_dir=qaplib, instance_names=("x",))


# --- the GPU check says so and exits cleanly where there is no GPU ---------------------------


@pytest.mark.skipif(
    Path("/proc/driver/nvidia/version").exists() or Path("/dev/nvidia0").exists(),
    reason="a GPU is present: scripts/gpu_check.sh would run the whole check",
)
def test_gpu_check_exits_cleanly_without_a_gpu() -> None:
    done = subprocess.run(
        ["bash", str(ROOT / "scripts" / "gpu_check.sh")],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert "no CUDA GPU" in done.stdout and "nothing to check" in done.stdout


# --- agri-spray bench --suite qubo ------------------------------------------------------------

SMALL = [
    "bench",
    "--suite",
    "qubo",
    "--instances",
    "loops-random-800-a1-s1",
    "--planners",
    "engine",
]


def test_cli_suite_qubo_writes_rows_table_and_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [*SMALL, "--seeds", "0,1", "--set", "engine.num_sweeps=300", "--results", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "[1/2]" in out and "[2/2]" in out and "optimum" in out
    run = tmp_path / "qubo_suite"
    for name in ("rows.jsonl", "rows.csv", "summary.json", "table.md", "qubo_suite.png"):
        assert (run / name).stat().st_size > 0, name
    summary = json.loads((run / "summary.json").read_text())["summary"]
    assert summary["maxcut"]["engine_found"] == 2 and summary["maxcut"]["engine_runs"] == 2
    assert "| loops-random-800-a1-s1 |" in (run / "table.md").read_text()
    assert (run / "rows.csv").read_text().count("\n") == 3
    # the same command resumes (nothing new runs), and --figures-only redraws from the rows
    assert main(args) == 0
    assert "[1/2]" not in capsys.readouterr().out
    (run / "qubo_suite.png").unlink()
    assert main([*args, "--figures-only"]) == 0
    assert (run / "qubo_suite.png").exists()


def test_cli_suite_qubo_ctrl_c_keeps_rows_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import planners.cli.qubo_command as qc

    def interrupt(row: dict[str, object]) -> str:
        raise KeyboardInterrupt

    args = [*SMALL, "--seeds", "0,1", "--set", "engine.num_sweeps=100", "--results", str(tmp_path)]
    monkeypatch.setattr(qc, "row_line", interrupt)
    assert main(args) == 130
    assert "interrupted; rerun the same command to resume" in capsys.readouterr().err
    run = tmp_path / "qubo_suite"
    assert (run / "rows.jsonl").read_text().count("\n") == 1  # the row finished before Ctrl-C
    assert (run / "rows.csv").read_text().count("\n") == 2 and (run / "table.md").exists()
    monkeypatch.undo()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "[2/2]" in out and "[1/2]" not in out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--motion", "stop-and-turn"], "--motion"),
        (["--planners", "engine,nope"], "unknown solver 'nope'"),
        (["--instances", "moon"], "no instance named ['moon']"),
        (["--set", "sa.num_reads=3"], "engine settings only"),
        (["--set", "engine.num_sweeps=0"], "num_sweeps"),
    ],
)
def test_cli_suite_qubo_refuses_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    args = ["bench", "--suite", "qubo", "--results", str(tmp_path), *extra]
    if "--instances" not in extra:
        args += ["--instances", "wishart-200-a1-s2"]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_cli_suite_qubo_dry_run_lists_the_suite(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--suite", "qubo", "--instances", "maxcut,dense", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "11 instances (maxcut, dense)" in out and "loops-torus-2000-a0.5-s6" in out


def test_general_ladder_is_capped_and_path_ladders_are_not() -> None:
    rng = np.random.default_rng(0)
    deltas = np.concatenate([rng.uniform(1.0, 2.0, 970), np.full(30, 1e-3)])  # a low tail
    free = ladder_from_deltas(deltas, 16, None)
    capped = ladder_from_deltas(deltas, 16, None, GENERAL_MAX_RATIO)
    assert free[-1] / free[0] > 100
    assert capped[-1] / capped[0] == pytest.approx(GENERAL_MAX_RATIO)
    assert capped[0] == free[0]  # the hot end never moves
    given = ladder_from_deltas(deltas, 4, (0.1, 100.0), GENERAL_MAX_RATIO)
    assert given[0] == pytest.approx(0.1) and given[-1] == pytest.approx(100.0)


@given(rows=st.lists(st.lists(st.integers(0, 1), min_size=7, max_size=7), min_size=1, max_size=12))
@settings(max_examples=60, deadline=None)
def test_first_distinct_keeps_each_state_once_where_it_first_occurs(rows: list[list[int]]) -> None:
    states = np.asarray(rows, dtype=np.int8)
    _, first = np.unique(states, axis=0, return_index=True)
    assert first_distinct(states) == sorted(first.tolist())
