"""The planner contract's clock: every ``plan(time_limit_s=X)`` call's wall time against ``X``.

The tests check what a time limit does (a valid tour, the stop recorded in ``info``); how long
a call takes is measured here, never asserted in the default test run (a loaded CI machine is
not this contract's judge). Each case is made, warmed once on a tiny field (imports, numba's
first loads: one-time costs of a process, not of a plan), then timed; ``ratio`` = wall / limit,
and the contract is ``ratio <= 1.1`` (a refusal: at most 0.1 of the limit).

    python scripts/bench_time_limits.py                 # 8x8 and 20x20, every planner
    python scripts/bench_time_limits.py --sizes 8 20 50 # and 50x50 (about 10 min)
    python scripts/bench_time_limits.py --only qubo,sa  # a subset

The real parcels (``../shared/parcels``, :mod:`agri_gym.public_data`), flown the way
``agri-spray plan --field FILE --planner NAME --time-limit X`` flies them (stop-and-turn, the
geometry built inside ``plan()``), by every name the CLI accepts (registry names and bench
labels such as ``ga-pygad``, ``sa-paper``'s ``sa``), each name in a process of its own that is
killed when a case runs past ``10 X + 60 s`` (the row says so, the rest go on in a new one):

    python scripts/bench_time_limits.py --sizes --parcels all --parcel-limit 2
    python scripts/bench_time_limits.py --sizes --parcels nl-081,debb-092 --daemonic

``--cold`` leaves the warm-up out: each name's first ``plan()`` in a fresh process is timed
(what it loads on its first call included, and the field's geometry, built inside ``plan()``),
on each size's field and on each parcel, as the one plan of ``agri-spray plan`` is; the special
cases still warm up:

    python scripts/bench_time_limits.py --cold --sizes 20 --no-special

``--fleet K`` (K >= 2) times the fleet planners instead: ``planners.make(name, n_drones=K)``
for every name above (a bench label's planner wrapped in :class:`planners.fleet.FleetPlanner`,
as ``make`` wraps a registry name) plus the native ``fleet-mtsp``, ``fleet-ortools`` and
``fleet-pyvrp``, on the same sizes and parcels (no special cases), each plan re-scored by
:func:`agri_gym.score_fleet` (``valid``), its ``info["fallback"]`` in the row:

    python scripts/bench_time_limits.py --fleet 2 --sizes --parcels nl-081,debb-092 \
        --parcel-limit 1

``--daemonic`` runs those processes as daemonic ones (as a ``multiprocessing.Pool`` worker
is), where the reference solvers cannot fork the child their time limits use
(:mod:`planners.reference.child`).

Writes ``results/time_limits/rows.jsonl`` (appended as cases finish) and ``summary.json``;
prints a table (and, for parcels, one line per name: median and worst ratio) and exits 1 when
some case broke the contract.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import resource
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

import planners
from agri_gym import DroneSpec, Field, score_tour, travel_time_matrix
from agri_gym.files import atomic_write_text
from agri_gym.fleet import FleetSpec
from agri_gym.generators import random_irregular_field, realistic_field
from agri_gym.geo import read_field
from agri_gym.public_data import dataset_path
from planners import bench
from planners.bench.instances import fresh_field
from planners.bench.io import JsonlLog
from planners.bench.parcels import load_parcels
from planners.fleet import FleetPlanner, score_fleet_plan

RING = Field.from_ascii("S..\n.#.\n...", name="ring-3x3")
TOLERANCE = 1.1
#: Each size's field and budget, as the planner suite had them.
LIMITS = {8: 1.0, 20: 1.0, 50: 5.0}


def _field(size: int) -> Field:
    if size == 50:
        field = realistic_field(
            np.random.default_rng(50), 50, 50, outline=("cut", "notch"), name="irr-50x50"
        )
    else:
        seed = 5 if size == 8 else size
        field = random_irregular_field(np.random.default_rng(seed), size, size, name=f"irr-{size}")
    travel_time_matrix(field)  # the field's geometry is built before the clock starts
    field.nearest_targets(24)
    return field


def _mission(rows: int, cols: int, tank_share: float) -> Field:
    base = Field.rectangle(rows, cols).with_dose(15.0)
    tank = float(base.target_dose_l.sum()) * tank_share
    return base.with_drone(DroneSpec(tank_l=tank, turnaround_s=30.0))


def _timed(run: Callable[[], Any]) -> tuple[float, Any, str]:
    t0 = time.perf_counter()
    try:
        out = run()
    except ValueError as exc:
        return time.perf_counter() - t0, None, str(exc)
    return time.perf_counter() - t0, out, ""


def build(label: str, fleet: int = 0) -> Any:
    """``label``'s planner (a registry name or a bench label); with ``fleet`` K, K drones'."""
    if fleet and label in planners.FLEET_PLANNERS:
        return planners.make(label, n_drones=fleet)
    kw = {"backend": "local"} if label == "qubo" else {}
    if label in planners.available():
        return planners.make(label, n_drones=fleet or None, **kw)
    planner = bench.resolve_specs([label])[0].build()
    return FleetPlanner(planner, fleet) if fleet else planner


def is_valid(field: Field, result: Any, fleet: int = 0) -> bool:
    """The result re-scored: :func:`score_tour`, or with ``fleet`` K :func:`score_fleet`."""
    if not fleet:
        return bool(score_tour(field, result.tour).valid)
    spec = FleetSpec(fleet)
    return bool(score_fleet_plan(field, result, spec).valid)


def fleet_names(names: list[str]) -> list[str]:
    """``names`` and the native fleet planners (``planners.FLEET_PLANNERS``)."""
    return [*names, *(n for n in planners.FLEET_PLANNERS if n not in names)]


def planner_cases(
    sizes: list[int], only: set[str] | None, fleet: int = 0
) -> Iterator[dict[str, Any]]:
    """Every registered planner, its default (paper) settings, on each size's field.

    With ``fleet`` K: each made for K drones, and the native fleet planners too.
    """
    names = list(planners.available())
    if fleet:
        names = fleet_names(names)
    for size in sizes:
        field = _field(size)
        limit = LIMITS.get(size, 5.0)
        for name in names:
            if only and name not in only:
                continue
            planner = build(name, fleet)
            with contextlib.suppress(ValueError):
                planner.plan(RING, seed=0, time_limit_s=0.5)
            cpu0 = _cpu_s()
            wall, result, refused = _timed(
                lambda p=planner, f=field, lim=limit: p.plan(f, seed=0, time_limit_s=lim)
            )
            cpu = _cpu_s() - cpu0
            row: dict[str, Any] = {
                "case": f"{name}{f' K={fleet}' if fleet else ''} {size}x{size}",
                "limit_s": limit,
                "wall_s": wall,
            }
            if refused:
                row.update(refused=refused, ratio=wall / limit, ok=wall <= 0.1 * limit)
            else:
                row.update(
                    ratio=wall / limit,
                    ok=wall <= TOLERANCE * limit,
                    valid=is_valid(field, result, fleet),
                )
                if fleet:  # and the CPU seconds the call got (far below wall_s: it waited)
                    row.update(fallback=str(result.info.get("fallback") or ""), cpu_s=cpu)
            yield row


def special_cases(only: set[str] | None) -> Iterator[dict[str, Any]]:
    """The paths with their own clocks: missions, the engine, LKH's refusal, SA's reads."""

    def want(name: str) -> bool:
        return not only or name in only

    if want("exact"):
        field = _mission(6, 6, 0.34)
        planner = planners.make("exact")
        planner.plan(RING, seed=0, time_limit_s=0.5)
        wall, _, _ = _timed(lambda: planner.plan(field, seed=0, time_limit_s=2.0))
        yield {"case": "exact mission fallback 6x6", "limit_s": 2.0, "wall_s": wall}
    if want("qubo"):
        planner = planners.make("qubo", backend="local")
        for label, field in (
            ("qubo mission model 3x4", _mission(3, 4, 0.45)),
            ("qubo mission sweep 6x6", _mission(6, 6, 0.34)),
        ):
            planner.plan(_mission(3, 4, 0.45), seed=0, time_limit_s=0.5)
            wall, _, _ = _timed(lambda f=field: planner.plan(f, seed=1, time_limit_s=2.0))
            yield {"case": label, "limit_s": 2.0, "wall_s": wall}
        ls = planners.make("qubo", backend="local", polish="local-search")
        field = _mission(10, 10, 0.3)
        wall, _, _ = _timed(lambda: ls.plan(field, seed=1, time_limit_s=3.0))
        yield {"case": "qubo-ls mission 10x10", "limit_s": 3.0, "wall_s": wall}
        import amplify

        from planners.engine import anneal, build_problem, engine_client
        from planners.qubo import build_formulation

        model = build_formulation(Field.rectangle(6, 6)).model
        for limit in (0.1, 0.3):
            result = amplify.solve(model, engine_client(time_limit_s=limit, seed=0))
            yield {
                "case": f"engine via amplify.solve 6x6 (execution time) L={limit}",
                "limit_s": limit,
                "wall_s": result.execution_time.total_seconds(),
            }
        prob = build_problem(200, quadratic=(np.arange(199), np.arange(1, 200), np.ones(199)))
        res = anneal(prob, time_limit_s=0.1, seed=0, device="cpu")
        yield {"case": "engine anneal search_s n=200", "limit_s": 0.1, "wall_s": res.search_s}
    if want("lkh"):
        field = Field.rectangle(40, 40)
        travel_time_matrix(field)
        planner = planners.make("lkh")
        wall, result, _ = _timed(lambda: planner.plan(field, seed=0, time_limit_s=0.1))
        yield {"case": "lkh not started (40x40, 0.1 s)", "limit_s": 0.1, "wall_s": wall}
    if want("sa"):
        from planners.qubo.sa import SAPlanner

        sa = SAPlanner(num_reads=1000)
        sa.plan(RING, time_limit_s=0.2)
        field = Field.rectangle(5, 5)
        wall, _, _ = _timed(lambda: sa.plan(field, seed=0, time_limit_s=0.5))
        # SA stops between reads: one read may run past the budget
        yield {"case": "sa stops between reads 5x5", "limit_s": 0.5, "wall_s": wall, "slack": 0.1}
    if want("ga"):
        from planners.ga import SCALE_PARAMS

        for size, limit in ((20, 2.0),):
            field = _field(size)
            ga = planners.make("ga", **SCALE_PARAMS, generations=100_000)
            wall, _, _ = _timed(
                lambda g=ga, f=field, lim=limit: g.plan(f, seed=0, time_limit_s=lim)
            )
            yield {"case": f"ga-scale {size}x{size}", "limit_s": limit, "wall_s": wall}


# ------------------------------------------------------------------------------- parcels
#: The motion a boundary file is flown under by ``agri-spray plan`` (its default).
PARCEL_MOTION = "stop-and-turn"
#: A case running past ``HARD_FACTOR x limit + HARD_EXTRA_S`` is killed (and reported).
HARD_FACTOR, HARD_EXTRA_S = 10.0, 60.0
#: The first case of a process also pays for building the planner and its warm-up.
FIRST_CASE_EXTRA_S = 240.0


def cli_names() -> list[str]:
    """Every ``--planner`` name ``agri-spray plan`` accepts: registry names and bench labels.

    ``qubo-ae`` (Amplify AE in the cloud) only with ``AMPLIFY_TOKEN`` set.
    """
    specs = (
        bench.default_specs(quick=False, amplify_token=True)
        + bench.default_specs(quick=True, amplify_token=True)
        + bench.optional_specs()
    )
    names = {s.label for s in specs} | set(planners.available())
    if not os.environ.get("AMPLIFY_TOKEN"):
        names.discard("qubo-ae")
    return sorted(names)


def load_parcel_fields(which: str) -> list[tuple[str, Field]]:
    """The parcels named in ``which`` (``all``, or a comma list), gridded as the CLI does.

    Smallest first. Raises FileNotFoundError where the data set is absent.
    """
    parcels = load_parcels(dataset_path("parcels"))
    if which != "all":
        wanted = {w.strip() for w in which.split(",") if w.strip()}
        unknown = wanted - {p.name for p in parcels}
        if unknown:
            raise ValueError(f"unknown parcel(s) {sorted(unknown)}")
        parcels = [p for p in parcels if p.name in wanted]
    drone = DroneSpec(motion=PARCEL_MOTION)
    return [(p.name, read_field(p.path, 5.0, drone=drone)) for p in parcels]


def _cpu_s() -> float:
    """CPU seconds of this process and its ended children (a forked solver's included)."""
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _load() -> float:
    """The 1-minute load average (0 where the platform has none)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return 0.0


def _parcel_worker(
    label: str,
    fields: list[tuple[str, Field]],
    limit: float,
    conn: Any,
    fleet: int = 0,
    warm: bool = True,
) -> None:
    """In a process of its own: build ``label``'s planner, warm it, time it on each field.

    Without ``warm`` the first field's plan is the process's first, as ``agri-spray plan``'s
    one plan is: what the planner loads on its first call falls in that row (``cold``).
    """
    planner = build(label, fleet) if fleet else bench.resolve_specs([label])[0].build()
    for ring in (RING, RING.with_drone(DroneSpec(motion=PARCEL_MOTION))) if warm else ():
        with contextlib.suppress(ValueError):
            planner.plan(ring, seed=0, time_limit_s=min(limit, 0.5))
    cold = not warm
    for name, fld in fields:
        field = fresh_field(fld)  # its geometry is built inside plan(), as in the CLI
        cpu0 = _cpu_s()
        t0 = time.perf_counter()
        try:
            result = planner.plan(field, seed=0, time_limit_s=limit)
        except ValueError as exc:
            wall = time.perf_counter() - t0
            conn.send({"parcel": name, "wall_s": wall, "refused": str(exc), "cold": cold})
            cold = False
            continue
        wall = time.perf_counter() - t0
        cpu = _cpu_s() - cpu0
        info = result.info
        conn.send(
            {
                "parcel": name,
                "targets": field.n_targets,
                "wall_s": wall,
                # CPU seconds the call got: far below wall_s, the machine was shared
                "cpu_s": cpu,
                "load_1min": _load(),
                "reported_s": float(result.wall_time_s),
                "valid": is_valid(field, result, fleet),
                "fallback": str(info.get("fallback") or info.get("fallback_reason") or ""),
                "in_child": info.get("in_child"),
                "daemonic": multiprocessing.current_process().daemon,
                "cold": cold,
            }
        )
        cold = False
    conn.send(None)


def parcel_cases(
    names: list[str],
    fields: list[tuple[str, Field]],
    limit: float,
    daemonic: bool,
    fleet: int = 0,
    warm: bool = True,
) -> Iterator[dict[str, Any]]:
    """Each name on each parcel, one process per name (a new one after a killed case).

    With ``fleet`` K each name's planner is made for K drones (:func:`build`). Without
    ``warm`` each process's first plan is timed cold (:func:`_parcel_worker`).
    """
    ctx = multiprocessing.get_context("spawn")
    for label in names:
        todo = list(fields)
        while todo:
            recv, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(
                target=_parcel_worker,
                args=(label, todo, limit, send, fleet, warm),
                daemon=daemonic,
            )
            proc.start()
            send.close()
            first = True
            try:
                while todo:
                    hard = HARD_FACTOR * limit + HARD_EXTRA_S + (FIRST_CASE_EXTRA_S if first else 0)
                    t0 = time.perf_counter()
                    got = recv.recv() if recv.poll(hard) else "timeout"
                    if got is None:
                        break
                    if got == "timeout":
                        name = todo.pop(0)[0]
                        yield {"case": f"{label} {name}", "limit_s": limit, "wall_s": hard,
                               "killed": f"no result in {hard:.0f} s"}  # fmt: skip
                        break  # the process is killed below; the rest go on in a new one
                    todo.pop(0)
                    first = False
                    got.update(case=f"{label} {got['parcel']}", planner=label, limit_s=limit)
                    got.setdefault("wait_s", time.perf_counter() - t0)
                    yield got
            except EOFError:  # the worker died: report the case it was on, go on
                name = todo.pop(0)[0]
                yield {"case": f"{label} {name}", "limit_s": limit, "wall_s": float("nan"),
                       "killed": f"worker died (exit code {proc.exitcode})"}  # fmt: skip
            finally:
                if proc.is_alive():
                    proc.kill()
                proc.join(timeout=10)
                recv.close()


def parcel_summary(rows: list[dict[str, Any]]) -> list[str]:
    """One markdown line per planner: cases, median and worst ratio, the worst parcel.

    ``cpu/wall`` at the worst case: near 1 the overrun is the planner's own; far below 1 the
    call waited for a shared CPU (the load average is in the rows and the summary).
    """
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if "parcel" in r or "killed" in r:
            by.setdefault(r["case"].split(" ")[0], []).append(r)
    lines = [
        "| planner | parcels | median wall/limit | worst wall/limit (parcel) | cpu/wall there "
        "| broken |",
        "|---|---:|---:|---|---:|---:|",
    ]
    for label, rs in by.items():
        ratios = [r["ratio"] for r in rs if np.isfinite(r["ratio"])]
        worst = max(rs, key=lambda r: r["ratio"] if np.isfinite(r["ratio"]) else np.inf)
        broken = sum(not r["ok"] for r in rs)
        med = statistics.median(ratios) if ratios else float("nan")
        cpu = worst.get("cpu_s")
        share = f"{cpu / worst['wall_s']:.2f}" if cpu is not None and worst["wall_s"] > 0 else "-"
        lines.append(
            f"| {label} | {len(rs)} | {med:.3f} | {worst['ratio']:.3f} "
            f"({worst['case'].split(' ', 1)[1]}) | {share} | {broken} |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the cases, write the rows, print the table; 1 if any case broke the contract."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[8, 20])
    ap.add_argument("--only", default="", help="comma-separated planner names or labels")
    ap.add_argument("--no-special", action="store_true", help="skip the special cases")
    ap.add_argument(
        "--parcels", default="none", help="'all', a comma list of parcels, or 'none' (default)"
    )
    ap.add_argument("--parcel-limit", type=float, default=2.0, help="seconds (default 2)")
    ap.add_argument("--daemonic", action="store_true", help="parcel cases in daemonic processes")
    ap.add_argument(
        "--cold",
        action="store_true",
        help="no warm-up: each process's first parcel is its first plan, as the CLI's is",
    )
    ap.add_argument(
        "--fleet",
        type=int,
        default=0,
        metavar="K",
        help="time K drones' plans (K >= 2): every name made with n_drones=K, and fleet-*",
    )
    ap.add_argument("--out", type=Path, default=Path("results/time_limits"))
    args = ap.parse_args(argv)
    if args.fleet and args.fleet < 2:
        ap.error(f"--fleet needs K >= 2 drones, got {args.fleet}")
    only = {s.strip() for s in args.only.split(",") if s.strip()} or None
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    gens: list[Iterator[dict[str, Any]]] = []
    if args.cold:  # each name's first plan in a process of its own, on each size's field
        every = list(planners.available())
        names = [n for n in (fleet_names(every) if args.fleet else every) if not only or n in only]
        for size in args.sizes:
            fields = [(f"irr-{size}x{size}", _field(size))]
            limit = LIMITS.get(size, 5.0)
            gens.append(parcel_cases(names, fields, limit, args.daemonic, args.fleet, warm=False))
    else:
        gens.append(planner_cases(args.sizes, only, args.fleet))
    if not args.no_special and not args.fleet:
        gens.append(special_cases(only))
    if args.parcels != "none":
        every = fleet_names(cli_names()) if args.fleet else cli_names()
        names = [n for n in every if not only or n in only]
        fields = load_parcel_fields(args.parcels)
        print(
            f"parcels: {len(fields)} ({fields[0][1].n_targets}..{fields[-1][1].n_targets} "
            f"targets), {len(names)} names, limit {args.parcel_limit:g} s, motion "
            f"{PARCEL_MOTION}{', daemonic processes' if args.daemonic else ''}"
            f"{f', {args.fleet} drones' if args.fleet else ''}",
            flush=True,
        )
        gens.append(
            parcel_cases(
                names, fields, args.parcel_limit, args.daemonic, args.fleet, warm=not args.cold
            )
        )
    print(f"{'case':58s} {'limit s':>8s} {'wall s':>8s} {'ratio':>6s}  ok")
    log = JsonlLog(args.out / "rows.jsonl")
    load_start = _load()
    try:
        for row in (c for gen in gens for c in gen):
            row.setdefault("ratio", row["wall_s"] / row["limit_s"])
            if "ok" not in row:
                allowed = TOLERANCE * row["limit_s"] + row.get("slack", 0.0)
                row["ok"] = bool(row["wall_s"] <= allowed) and not row.get("killed")
            rows.append(row)
            log.append({k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                        for k, v in row.items()})  # fmt: skip
            note = " refused" if row.get("refused") else ""
            note += f" KILLED: {row['killed']}" if row.get("killed") else ""
            note += " invalid tour" if row.get("valid") is False else ""
            note += f" cpu {row['cpu_s']:.2f} s" if "cpu_s" in row and "parcel" not in row else ""
            note += f" (fallback: {row['fallback'][:60]})" if row.get("fallback") else ""
            print(
                f"{row['case']:58s} {row['limit_s']:8.2f} {row['wall_s']:8.3f} "
                f"{row['ratio']:6.3f}  {'yes' if row['ok'] else 'NO'}{note}",
                flush=True,
            )
    except KeyboardInterrupt:
        print("interrupted: the rows so far are kept", file=sys.stderr)
    bad = [r["case"] for r in rows if not r["ok"]]
    finite = [r["ratio"] for r in rows if not r.get("refused") and np.isfinite(r["ratio"])]
    summary: dict[str, Any] = {
        "cases": len(rows),
        "broken": bad,
        "max_ratio": max(finite, default=0.0),
        "load_1min": {"start": load_start, "end": _load(), "cpus": os.cpu_count()},
    }
    if args.fleet:
        summary["fleet_drones"] = args.fleet
    if any("parcel" in r for r in rows):
        table = parcel_summary(rows)
        summary["parcel_table"] = table
        print("\n".join(table))
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    print(
        f"{len(rows)} cases, max ratio {summary['max_ratio']:.3f}, load average "
        f"{load_start:.1f} -> {_load():.1f} on {os.cpu_count()} CPUs, broken: {bad or 'none'}"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
