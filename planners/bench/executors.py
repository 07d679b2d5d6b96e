"""Tasks and the executors that run them: in-process, a local process pool, or Ray."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from agri_gym.field import Field
from planners.bench.instances import Instance
from planners.bench.rows import REPO_ROOT, _json_safe
from planners.bench.specs import PlannerSpec

EXECUTORS: tuple[str, ...] = ("process", "ray", "serial")


@dataclass(frozen=True)
class Task:
    """One run: a planner spec on an instance with a seed."""

    spec: PlannerSpec
    instance: Instance
    seed: int

    @property
    def key(self) -> str:
        """The resume key: planner label + requested config + instance (and its hash) + seed."""
        return "|".join(
            (
                self.spec.label,
                self.spec.config_json,
                self.instance.name,
                self.instance.fingerprint,
                str(self.seed),
            )
        )


def make_tasks(
    specs: Iterable[PlannerSpec], instances: Iterable[Instance], seeds: Iterable[int]
) -> list[Task]:
    """Every (instance, planner, seed) combination, in a fixed order."""
    seeds = tuple(seeds)
    specs = tuple(specs)
    return [Task(s, inst, seed) for inst in instances for s in specs for seed in seeds]


# Per worker process: built planners and the specs already warmed up.
_PLANNERS: dict[str, Any] = {}


def execute(task: Task) -> dict[str, Any]:
    """Run one task (in a worker); returns the raw outcome, scored later by the parent.

    Never raises for a planner failure: the error is returned in the outcome.
    """
    spec = task.spec
    out: dict[str, Any] = {
        "key": task.key,
        "tour": [],
        "feasible": False,
        "params": {},
        "info": {},
        "wall_time_s": None,
        "solver_time_s": None,
        "error": "",
    }
    try:
        planner = _PLANNERS.get(spec.config_json)
        if planner is None:
            planner = spec.build()
            # untimed warm-up (imports, JIT, weights); the timed run reports any real problem
            with contextlib.suppress(Exception):
                planner.plan(Field.rectangle(3, 3), seed=0, time_limit_s=spec.time_limit_s)
            _PLANNERS[spec.config_json] = planner
        result = planner.plan(task.instance.field, seed=task.seed, time_limit_s=spec.time_limit_s)
    except Exception as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    info = dict(result.info)
    out["tour"] = [int(c) for c in result.tour]
    out["feasible"] = bool(info.get("feasible", False)) and bool(result.tour)
    out["params"] = _json_safe(info.pop("params", {}))
    out["info"] = _json_safe(
        {k: v for k, v in info.items() if isinstance(v, (bool, int, float, str)) or v is None}
    )
    out["wall_time_s"] = float(result.wall_time_s)
    out["solver_time_s"] = float(result.solver_time_s)
    return out


def _iter_process(tasks: Sequence[Task], workers: int) -> Iterator[tuple[Task, dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: the parent may hold threads (ray, torch, numba) that fork would copy
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_ignore_sigint,
    )
    finished = False
    try:
        futures = {pool.submit(execute, t): t for t in tasks}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
        finished = True
    finally:
        if not finished:
            # Ctrl-C or an error: stop the run in flight now rather than wait for it
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
        pool.shutdown(wait=finished, cancel_futures=True)


def _ignore_sigint() -> None:
    # The parent handles Ctrl-C (it keeps the finished rows and stops the workers); workers
    # dying of their own KeyboardInterrupt would only print tracebacks.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _iter_ray(
    tasks: Sequence[Task], workers: int, address: str | None
) -> Iterator[tuple[Task, dict[str, Any]]]:
    # Ray 2.x starts workers at nice 15 by default, which starves them next to anything else.
    os.environ["RAY_worker_niceness"] = "0"  # noqa: SIM112 (Ray's own spelling)
    try:
        import ray
    except ImportError as exc:
        raise ValueError("--executor ray needs ray: pip install 'ray[default]'") from exc
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
            # a remote cluster's workers need this checkout's code, not whatever they have
            kwargs["runtime_env"] = {
                "py_modules": [str(REPO_ROOT / "agri_gym"), str(REPO_ROOT / "planners")],
                "env_vars": {"RAY_worker_niceness": "0"},
            }
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except Exception as exc:  # Ray raises several types; the user needs the one message
            where = f"the Ray cluster at {address!r}" if address else "a local Ray"
            raise ValueError(f"cannot start {where}: {type(exc).__name__}: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1)(execute)
        pending = {remote.remote(t): t for t in tasks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                yield pending.pop(ref), ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()


def _iter_serial(tasks: Sequence[Task]) -> Iterator[tuple[Task, dict[str, Any]]]:
    for t in tasks:
        yield t, execute(t)
