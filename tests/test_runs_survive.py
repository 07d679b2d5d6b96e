"""Runs that survive (issue 25): kills, Ctrl-C, fresh processes, pool workers and Ray tasks.

What is checked here and not in ``test_atomic.py`` / ``test_bench.py`` (which hold one SIGKILL
of a serial bench, Ctrl-C during ``plan`` with GA and QUBO and during a process-pool bench, and
serial = process pool = Ray rows for serpentine and greedy):

* one bench run killed with SIGKILL at 10 random points (drawn from a seed) and resumed each
  time: 0 rows lost, 0 duplicated, the same rows and the same table as an uninterrupted run;
* a Ray worker killed mid-row: Ray runs the row again in a new worker;
* Ctrl-C during ``plan`` with the solvers that run in a child process (LKH, OR-Tools, PyVRP)
  and fast-tsp (in C), and during a serial bench: exit 130, one clean line, nothing written;
* the same seed gives the same tour in a new process with another ``PYTHONHASHSEED``, and the
  same rows on the serial, process-pool and Ray executors;
* every registered planner and every bench label plans in a daemonic pool worker (no child
  process allowed there) and in a Ray task;
* every name on three real parcels (``../shared/parcels``) under a 1 s limit gives a valid
  tour; how long each call took against the limit is measured by
  ``scripts/bench_time_limits.py``, not asserted here (no timed asserts).

The slow ones (``-m slow``) start many processes or a Ray cluster.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import shared_data, sigint_as_from_a_terminal

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.geo import read_field
from planners import bench
from planners.bench import BenchConfig, Instance, PlannerSpec
from planners.bench.executors import Task, execute, iter_ray
from planners.bench.io import read_jsonl
from planners.bench.parcels import load_parcels
from planners.bench.table import make_table

REPO = Path(__file__).resolve().parents[1]
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p),
    "PYTHONUNBUFFERED": "1",
}
ENV.pop("AMPLIFY_TOKEN", None)
#: 4x4 with a pylon: 15 targets, one leg to fly around.
PYLON = "S...\n.#..\n....\n....\n"


def agri_spray() -> list[str]:
    """The console script beside this Python, else ``python -m planners.cli``."""
    script = Path(sys.executable).with_name("agri-spray")
    return [str(script)] if script.exists() else [sys.executable, "-m", "planners.cli"]


def cli_names() -> list[str]:
    """Every ``--planner`` name the CLI accepts: registry names and bench labels (no cloud)."""
    specs = (
        bench.default_specs(quick=False, amplify_token=False)
        + bench.default_specs(quick=True, amplify_token=False)
        + bench.optional_specs()
    )
    return sorted({s.label for s in specs} | set(planners.available()))


def without_timings(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row without what legitimately differs between two runs of the same task."""
    out = {k: v for k, v in row.items() if k not in bench.TIMING_FIELDS}
    out["info"] = {k: v for k, v in row.get("info", {}).items() if not k.endswith("_s")}
    return out


def timeless_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The run's table with every time and memory peak set to 0 (the rest as written)."""
    measured = [k for k in bench.TIMING_FIELDS if k != "timestamp"]
    fixed = [{**r, **dict.fromkeys(measured, 0.0)} for r in rows]
    return make_table(fixed)


def ray_or_skip() -> Any:
    """``ray``, started locally with 2 CPUs, or skip saying why it cannot start here."""
    ray = pytest.importorskip("ray", reason="ray is the bench extra: pip install -e '.[bench]'")
    if not ray.is_initialized():
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        except Exception as exc:  # Ray raises several types; the reason is what matters
            pytest.skip(f"a local Ray cannot start here: {type(exc).__name__}: {exc}")
    return ray


@pytest.fixture(scope="module")
def ray_cluster() -> Any:
    """One local Ray for the module's Ray tests (starting one costs seconds)."""
    ray = ray_or_skip()
    yield ray
    ray.shutdown()


# ------------------------------------------------------------------ 10 SIGKILLs, resumed
#: Deterministic rows (same seed, same tour): references, greedy and SA (bounded by reads).
KILL_BENCH = ["--planners", "serpentine,greedy,exact,sa-quick", "--instances", "3x3,3x4,4x4",
              "--seeds", "0-7", "--executor", "serial", "--no-progress"]  # fmt: skip
KILL_SEED = 2025
N_KILLS = 10


def _wait_rows(path: Path, at_least: int, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= at_least:
            return
        time.sleep(0.01)


@pytest.mark.slow
def test_bench_killed_at_ten_random_points_loses_and_repeats_nothing(tmp_path: Path) -> None:
    killed_dir, clean_dir = tmp_path / "killed", tmp_path / "clean"
    argv = [*agri_spray(), "bench", *KILL_BENCH]
    rows_path = killed_dir / "paper" / "rows.jsonl"
    rng = np.random.default_rng(KILL_SEED)
    kills: list[tuple[int, int]] = []  # (whole rows before the kill, after it)
    for _ in range(N_KILLS):
        before = read_jsonl(rows_path)[0] if rows_path.exists() else []
        proc = subprocess.Popen(
            [*argv, "--results", str(killed_dir)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=ENV,
        )
        # a kill point: 0-3 new rows (0: in start-up or the references), then a random part
        # of two rows' time (as long as the rows so far took, so a fast machine gets no
        # further through the run than a slow one)
        _wait_rows(rows_path, len(before) + int(rng.integers(0, 4)), proc)
        walls = [r["wall_time_s"] for r in read_jsonl(rows_path)[0] if r.get("wall_time_s")]
        row_s = max(0.01, float(np.mean(walls))) if walls else 0.1
        time.sleep(float(rng.uniform(0.0, 2.0 * row_s)))
        assert proc.poll() is None, "the run finished before its kill point: make it longer"
        proc.kill()
        proc.wait(timeout=60)
        assert proc.returncode == -signal.SIGKILL
        after, good = read_jsonl(rows_path) if rows_path.exists() else ([], 0)
        # at most a torn last line, dropped by the next run
        assert rows_path.exists() is False or b"\n" not in rows_path.read_bytes()[good:]
        kills.append((len(before), len(after)))
    finish = subprocess.run(
        [*argv, "--results", str(killed_dir)], capture_output=True, text=True, env=ENV, timeout=600
    )
    assert finish.returncode == 0, finish.stderr
    clean = subprocess.run(
        [*argv, "--results", str(clean_dir)], capture_output=True, text=True, env=ENV, timeout=600
    )
    assert clean.returncode == 0, clean.stderr

    n_tasks = 4 * 3 * 8
    raw, good = read_jsonl(rows_path)
    assert good == rows_path.stat().st_size  # every line whole
    counts = Counter(r["key"] for r in raw)
    assert len(counts) == n_tasks  # 0 lost
    assert max(counts.values()) == 1  # 0 duplicated: a killed row is in the file whole or not
    killed_rows = {r["key"]: without_timings(r) for r in raw}
    clean_raw = read_jsonl(clean_dir / "paper" / "rows.jsonl")[0]
    clean_rows = {r["key"]: without_timings(r) for r in clean_raw}
    assert killed_rows == clean_rows  # the same tours, times, gaps and references
    assert timeless_table(raw) == timeless_table(clean_raw)
    assert kills[-1][1] < n_tasks and sum(b < a for b, a in kills) >= 1  # kills landed mid-run
    print(f"{N_KILLS} kills (whole rows before, after each): {kills}; {n_tasks} rows at the end")


# ------------------------------------------------------------- a Ray worker killed mid-row
def _ray_worker_pids(root: int) -> list[int]:
    """Pids of this process tree's Ray workers running ``execute`` (title ``ray::execute``)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            pid = int(entry.name)
            chain = pid
            for _ in range(20):  # is it a descendant of ``root``? (never another user's Ray)
                stat = (Path("/proc") / str(chain) / "stat").read_text()
                chain = int(stat.rsplit(")", 1)[1].split()[1])
                if chain in (root, 0, 1):
                    break
        except (OSError, ValueError, IndexError):
            continue
        if chain == root and cmdline.startswith(b"ray::execute"):
            found.append(pid)
    return found


@pytest.mark.slow
def test_a_ray_worker_killed_mid_row_runs_the_row_again(tmp_path: Path, ray_cluster: Any) -> None:
    specs = (PlannerSpec.of("ga-2s", "ga", {"generations": 100_000}, time_limit_s=2.0),)
    field = Field.from_ascii(PYLON, name="pylon-4x4")
    config = BenchConfig(
        run_name="ray-kill",
        results_dir=tmp_path,
        specs=specs,
        instances=(Instance("pylon-4x4", "custom", field),),
        seeds=(0, 1, 2),
        executor="ray",
        workers=1,
        progress=False,
        exact_time_limit_s=10.0,
    )
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not killed:
            pids = _ray_worker_pids(os.getpid())
            if pids:
                time.sleep(1.0)  # past the warm-up: mid-row
                for pid in _ray_worker_pids(os.getpid()):
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    out = bench.run_bench(config, log=lambda _m: None)
    killer.join(timeout=5)
    assert killed, "no Ray worker was found running a row"
    raw = read_jsonl(tmp_path / "ray-kill" / "rows.jsonl")[0]
    assert len(raw) == 3 and len({r["key"] for r in raw}) == 3
    assert all(r["valid"] and not r["error"] for r in raw), [r["error"] for r in raw]
    assert out.n_new == 3


def _pool_worker_pids(root: int) -> list[int]:
    """Pids of ``root``'s spawned multiprocessing children (its pool's workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        parent = int(stat.rsplit(")", 1)[1].split()[1])
        if parent == root and b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


@pytest.mark.slow
def test_a_pool_worker_killed_mid_row_runs_the_row_again(tmp_path: Path) -> None:
    specs = (PlannerSpec.of("ga-2s", "ga", {"generations": 100_000}, time_limit_s=2.0),)
    field = Field.from_ascii(PYLON, name="pylon-4x4")
    config = BenchConfig(
        run_name="pool-kill",
        results_dir=tmp_path,
        specs=specs,
        instances=(Instance("pylon-4x4", "custom", field),),
        seeds=(0, 1, 2),
        executor="process",
        workers=1,
        progress=False,
        exact_time_limit_s=10.0,
    )
    refs = tmp_path / "pool-kill" / "references.jsonl"
    killed: list[int] = []

    def kill_one() -> None:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not refs.exists():  # the reference's process
            time.sleep(0.05)
        while time.monotonic() < deadline and not killed:
            if _pool_worker_pids(os.getpid()):
                time.sleep(1.5)  # past the start and the warm-up: mid-row
                for pid in _pool_worker_pids(os.getpid()):
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    out = bench.run_bench(config, log=lambda _m: None)
    killer.join(timeout=5)
    assert killed, "no pool worker was found running a row"
    raw = read_jsonl(tmp_path / "pool-kill" / "rows.jsonl")[0]
    assert len(raw) == 3 and len({r["key"] for r in raw}) == 3
    assert all(r["valid"] and not r["error"] for r in raw), [r["error"] for r in raw]
    assert out.n_new == 3


# ------------------------------------------------------------------------------ Ctrl-C
def _interrupt_plan(tmp_path: Path, planner: str) -> tuple[int | None, str]:
    out = tmp_path / "out"
    argv = [*agri_spray(), "plan", "--field", "30x30", "--planner", planner, "--time-limit",
            "60", "--no-reference", "--out", str(out / "t.json"),
            "--png", str(out / "t.png")]  # fmt: skip
    out.mkdir()
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        preexec_fn=sigint_as_from_a_terminal,
        start_new_session=True,  # its own process group: Ctrl-C reaches all of it, as in a shell
    )
    assert proc.stdout is not None and proc.stdout.readline().startswith("field: 30x30")
    time.sleep(1.5)  # planning now, in the solver (60 s of budget)
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert list(out.iterdir()) == []
    # nothing of the run is left running (a forked solver child included)
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)
    return proc.returncode, err


@pytest.mark.parametrize(
    "planner",
    ["lkh", *[pytest.param(p, marks=pytest.mark.slow) for p in ("ortools", "pyvrp", "fast-tsp")]],
)
def test_ctrl_c_during_plan_in_a_native_solver(tmp_path: Path, planner: str) -> None:
    rc, err = _interrupt_plan(tmp_path, planner)
    assert rc == 130, err
    assert err == "agri-spray plan: interrupted; nothing half-written is left\n"


def test_ctrl_c_during_a_serial_bench_keeps_whole_rows(tmp_path: Path) -> None:
    argv = [*agri_spray(), "bench", "--planners", "ga", "--time-limit", "0.5", "--instances",
            "3x3", "--seeds", "0-40", "--results", str(tmp_path), "--executor", "serial",
            "--no-progress"]  # fmt: skip
    rows_path = tmp_path / "paper" / "rows.jsonl"
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        preexec_fn=sigint_as_from_a_terminal,
        start_new_session=True,
    )
    _wait_rows(rows_path, 2, proc)
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("agri-spray bench: interrupted:")
    assert "Traceback" not in err
    rows, good = read_jsonl(rows_path)
    assert len(rows) >= 2 and good == rows_path.stat().st_size
    assert not (tmp_path / "paper" / "rows.csv").exists()  # tables only at a run's end
    assert sorted(p.name for p in (tmp_path / "paper").iterdir()) == [
        "references.jsonl",
        "rows.jsonl",
    ]


# ------------------------------------------------------------------------- determinism
#: Planners whose tour is fixed by the seed (none stops by the clock on these fields).
DETERMINISTIC = {
    "exact": {},
    "fast-tsp": {},  # <= 20 nodes: solved exactly
    "ga": {"generations": 30},
    "greedy": {},
    "lkh": {},
    "pyvrp": {"iterations": 300},
    "rl": {},
    "sa": {"num_reads": 50},
    "serpentine": {},
}

_TOURS_SCRIPT = """
import json, sys
from agri_gym import Field
import planners
art, wanted = sys.argv[1], json.loads(sys.argv[2])
out = {}
for name, params in wanted.items():
    res = planners.make(name, **params).plan(Field.from_ascii(art), seed=7, time_limit_s=30)
    out[name] = [int(c) for c in res.tour]
print(json.dumps(out))
"""


def _tours_in_a_new_process(
    hash_seed: str, wanted: Mapping[str, Mapping[str, Any]]
) -> dict[str, list[int]]:
    env = {**ENV, "PYTHONHASHSEED": hash_seed}
    done = subprocess.run(
        [sys.executable, "-c", _TOURS_SCRIPT, PYLON, json.dumps(wanted)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


#: The quick run's share of :data:`DETERMINISTIC` (no numba JIT, no torch to load).
QUICK_DETERMINISTIC = ("exact", "fast-tsp", "greedy", "lkh", "pyvrp", "serpentine")


@pytest.mark.parametrize(
    "names", [QUICK_DETERMINISTIC, pytest.param(tuple(DETERMINISTIC), marks=pytest.mark.slow)]
)
def test_the_same_seed_gives_the_same_tour_in_a_new_process(names: tuple[str, ...]) -> None:
    wanted = {n: DETERMINISTIC[n] for n in names}
    first = _tours_in_a_new_process("0", wanted)
    again = _tours_in_a_new_process("4242", wanted)
    assert first == again and sorted(first) == sorted(names)
    field = Field.from_ascii(PYLON)
    assert all(score_tour(field, t).valid for t in first.values())
    # and in this process (a third hash seed, whatever it has loaded already)
    here = {
        n: [int(c) for c in planners.make(n, **p).plan(field, seed=7, time_limit_s=30).tour]
        for n, p in wanted.items()
    }
    assert here == first


def _executor_config(tmp_path: Path, executor: str) -> BenchConfig:
    specs = tuple(
        PlannerSpec.of(n, n, p, time_limit_s=30.0)
        for n, p in DETERMINISTIC.items()
        if n in ("exact", "ga", "pyvrp", "sa", "lkh")
    )
    fields = (Field.from_ascii(PYLON, name="pylon-4x4"), Field.rectangle(3, 5, name="3x5"))
    return BenchConfig(
        run_name=executor,
        results_dir=tmp_path,
        specs=specs,
        instances=tuple(Instance(f.name, "custom", f) for f in fields),
        seeds=(3, 4),
        executor=executor,
        workers=2,
        progress=False,
        exact_time_limit_s=10.0,
    )


@pytest.mark.slow
def test_every_executor_gives_the_same_tours(tmp_path: Path, ray_cluster: Any) -> None:
    runs = {
        ex: bench.run_bench(_executor_config(tmp_path, ex), log=lambda _m: None)
        for ex in ("serial", "process", "ray")
    }
    tours = {ex: {r["key"]: r["tour"] for r in out.rows} for ex, out in runs.items()}
    assert len(tours["serial"]) == 5 * 2 * 2
    assert tours["serial"] == tours["process"] == tours["ray"]
    assert all(r["valid"] for r in runs["ray"].rows)


# -------------------------------------------------- daemonic pool workers and Ray tasks
def _tasks(names: Sequence[str]) -> list[Task]:
    field = Field.from_ascii(PYLON, name="pylon-4x4")
    inst = Instance("pylon-4x4", "custom", field)
    specs = bench.with_time_limit(bench.resolve_specs(list(names)), 1.0)
    return [Task(s, inst, 0) for s in specs]


def _check_outcomes(outcomes: Sequence[Mapping[str, Any]], names: Sequence[str]) -> None:
    field = Field.from_ascii(PYLON)
    assert len(outcomes) == len(names)
    for name, out in zip(names, outcomes, strict=True):
        assert not out["error"], f"{name}: {out['error']}"
        assert out["feasible"] and score_tour(field, out["tour"]).valid, name


#: The solvers whose time limit needs a child process where one may be made.
CHILD_SOLVERS = ("lkh", "ortools", "pyvrp")


def _in_a_daemonic_pool(names: Sequence[str]) -> list[dict[str, Any]]:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:  # a Pool's workers are daemonic processes
        return list(pool.map(execute, _tasks(names)))


def test_child_process_solvers_plan_in_a_daemonic_pool_worker() -> None:
    outcomes = _in_a_daemonic_pool(CHILD_SOLVERS)
    _check_outcomes(outcomes, CHILD_SOLVERS)
    for name, out in zip(CHILD_SOLVERS, outcomes, strict=True):
        assert out["info"]["in_child"] is False, name
        assert "daemonic" in out["info"]["in_process_reason"], name


@pytest.mark.slow
def test_every_name_plans_in_a_daemonic_pool_worker() -> None:
    names = cli_names()
    _check_outcomes(_in_a_daemonic_pool(names), names)


@pytest.mark.slow
def test_every_name_plans_in_a_ray_task(ray_cluster: Any) -> None:
    names = cli_names()
    by_label = {t.spec.label: out for t, out in iter_ray(_tasks(names), 2, None)}
    _check_outcomes([by_label[n] for n in names], names)
    for name in CHILD_SOLVERS:  # a Ray worker is no daemonic process: the child is used
        assert by_label[name]["info"]["in_child"] is True, name


# ---------------------------------------------------------------- time limits on parcels
#: Three real parcels of different sizes (targets at 5 m cells: 38, 526, 1,920).
PARCELS = ("sk-071", "nl-054", "es-100")
#: Planners with a size limit: above it a clear refusal (ValueError naming it), at once.
REFUSES_ABOVE = {"qubo": "at most", "sa": "at most", "rl": "canvas"}


@pytest.mark.slow
@pytest.mark.parametrize("name", cli_names())
def test_every_name_plans_real_parcels_within_a_small_limit(name: str) -> None:
    found = {p.name: p for p in load_parcels(shared_data("parcels"))}
    drone = DroneSpec(motion="stop-and-turn")  # as ``agri-spray plan --field FILE`` flies it
    planner = bench.resolve_specs([name])[0].build()
    for parcel in PARCELS:
        field = read_field(found[parcel].path, 5.0, drone=drone)
        t0 = time.perf_counter()
        try:
            result = planner.plan(field, seed=0, time_limit_s=1.0)
        except ValueError as exc:
            base = bench.resolve_specs([name])[0].name
            assert base in REFUSES_ABOVE and REFUSES_ABOVE[base] in str(exc), f"{name}: {exc}"
            continue
        wall = time.perf_counter() - t0
        print(f"{name} {parcel} ({field.n_targets} targets): {wall:.3f} s for 1 s")
        assert result.info["feasible"] is True, f"{name} on {parcel}"
        assert score_tour(field, result.tour).valid, f"{name} on {parcel}"
