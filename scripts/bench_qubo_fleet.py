"""The fleet QUBO against fleet-mtsp and the decomposition path on small fields (issue 22.2).

Per field, K and seed, three plans of the same budget, each re-scored by
:func:`agri_gym.score_fleet` with ``FleetSpec(K)``:

* ``native``: ``planners.make("qubo", n_drones=K)`` (the fleet QUBO up to
  :data:`planners.qubo.fleet_model.FLEET_MAX_TARGETS` targets, or ``--max-targets``);
* ``decomp``: the same planner forced onto the decomposition path (a giant QUBO path, its
  min-max split, moves and the stagger: what ``make`` built before the fleet QUBO);
* ``fleet-mtsp``: the project's min-max mTSP search as a fleet.

Prints one row per plan (makespan, wall time, validity, conflicts, the QUBO's size) and per
field and K the mean makespan over the seeds; ``--out FILE`` also writes the rows as JSON.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 nice -n 10 python scripts/bench_qubo_fleet.py
    python scripts/bench_qubo_fleet.py --fields 5x5,5x6 --max-targets 36 --seeds 0
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import planners
from agri_gym import DroneSpec, Field, FleetSpec
from agri_gym.files import atomic_write_text
from agri_gym.generators import random_irregular_field
from planners.fleet import score_fleet_plan
from planners.fleet.qubo_fleet import QuboFleetPlanner

#: A stop-and-turn drone whose tank holds about a third of a 4x4 field's dose.
TANK_DRONE = DroneSpec(motion="stop-and-turn", tank_l=0.35, turnaround_s=30.0)
METHODS = ("native", "decomp", "fleet-mtsp")


def irregular(rows: int, cols: int, seed: int) -> Field:
    """A seeded irregular field (obstacles, a free track) with at least 8 targets."""
    rng = np.random.default_rng(seed)
    while True:
        field = random_irregular_field(rng, rows, cols, name=f"irr{rows}x{cols}")
        if field.n_targets >= 8:
            return field


def make_field(name: str) -> Field:
    """``RxC`` (a rectangle, paper motion), ``RxC-tank`` (stop-and-turn, a tank) or ``irrRxC``."""
    if name.startswith("irr"):
        rows, cols = (int(v) for v in name[3:].split("x"))
        return irregular(rows, cols, seed=rows * 100 + cols)
    size, _, kind = name.partition("-")
    rows, cols = (int(v) for v in size.split("x"))
    field = Field.rectangle(rows, cols, name=name)
    if kind == "tank":
        return field.with_drone(TANK_DRONE)
    if kind:
        raise ValueError(f"unknown field kind {kind!r} in {name!r}")
    return field


def planner_for(method: str, k: int, max_targets: int | None) -> Any:
    """The planner of one method (module docstring)."""
    if method == "fleet-mtsp":
        return planners.make("fleet-mtsp", n_drones=k)
    planner = planners.make("qubo", n_drones=k, backend="local")
    assert isinstance(planner, QuboFleetPlanner)
    if method == "decomp":
        planner.max_targets = 1
    elif max_targets is not None:
        planner.max_targets = max_targets
    return planner


def run_one(field: Field, method: str, k: int, seed: int, budget: float, cap: int | None) -> dict:
    """One plan, re-scored."""
    planner = planner_for(method, k, cap)
    t0 = time.perf_counter()
    result = planner.plan(field, seed=seed, time_limit_s=budget)
    wall = time.perf_counter() - t0
    score = score_fleet_plan(field, result, FleetSpec(k))
    qubo = result.info.get("fleet_qubo", {})
    return {
        "field": field.name,
        "targets": field.n_targets,
        "method": method,
        "k": k,
        "seed": seed,
        "makespan_s": score.makespan_s,
        "wall_s": wall,
        "valid": score.valid,
        "conflicts": len(score.conflicts),
        "path": str(result.info.get("fleet_path", method)).split(" (")[0],
        "num_variables": qubo.get("num_variables", ""),
        "samples": qubo.get("feasible_solutions", ""),
        "flown": qubo.get("flown_candidates", ""),
        "fallback": result.info.get("fallback", ""),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fields", default="3x4,4x4,irr4x5,4x4-tank")
    parser.add_argument("--ks", default="2,3")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--budget", type=float, default=2.0)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--max-targets", type=int, default=None, help="the native threshold")
    parser.add_argument("--out", type=Path, default=None, help="rows as JSON")
    args = parser.parse_args(argv)
    fields = [make_field(n) for n in args.fields.split(",")]
    ks = [int(k) for k in args.ks.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    methods = args.methods.split(",")
    for method in methods:  # numba's first compiles (the mTSP kernels: ~20 s) out of the timing
        for k in ks:
            planner_for(method, k, args.max_targets).plan(make_field("2x4"), time_limit_s=0.5)
    rows = []
    header = "field targets k method seed makespan_s wall_s valid conflicts path vars samples flown"
    print(header, flush=True)
    for field in fields:
        for k in ks:
            for method in methods:
                for seed in seeds:
                    row = run_one(field, method, k, seed, args.budget, args.max_targets)
                    rows.append(row)
                    print(
                        f"{row['field']} {row['targets']} {k} {method} {seed} "
                        f"{row['makespan_s']:.1f} {row['wall_s']:.2f} {row['valid']} "
                        f"{row['conflicts']} {row['path']!r} {row['num_variables']} "
                        f"{row['samples']} {row['flown']} {row['fallback'][:60]!r}",
                        flush=True,
                    )
    print(f"\n| field | targets | K | {' | '.join(methods)} | wall max {methods[0]} |")
    print(f"|---|---:|---:|{'---:|' * len(methods)}---:|")
    for field in fields:
        for k in ks:
            cells = []
            for method in methods:
                mine = [r for r in rows if r["field"] == field.name and r["k"] == k]
                spans = [r["makespan_s"] for r in mine if r["method"] == method]
                cells.append(f"{statistics.mean(spans):.1f}")
            walls = [
                r["wall_s"]
                for r in rows
                if r["field"] == field.name and r["k"] == k and r["method"] == methods[0]
            ]
            print(
                f"| {field.name} | {field.n_targets} | {k} | {' | '.join(cells)} "
                f"| {max(walls):.2f} |"
            )
    bad = [r for r in rows if not r["valid"] or r["conflicts"]]
    over = [r for r in rows if r["wall_s"] > 1.1 * args.budget]
    print(f"\n{len(rows)} plans: {len(bad)} invalid or conflicting, {len(over)} over 1.1 x budget")
    if args.out is not None:
        atomic_write_text(args.out, json.dumps(rows, indent=1))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
