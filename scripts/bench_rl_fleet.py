"""The shared policy flying a fleet (issue 24.5): makespan against the fleet planners.

Fields: ``--fields`` unseen realistic NxN fields of :mod:`bench_rl_physics` (seeded
``--first-seed`` (500), 501, ...; stop-and-turn at 5-7 m/s, a tank for 2-4 sorties of one
drone, 90 s turnarounds), ``--drones`` K drones from the one station (``FleetSpec(K)``: 10 m
apart, one slot). Every planner gets the same ``--time-limit`` through
``planners.make(name, n_drones=K)``; every plan is re-scored by :func:`agri_gym.score_fleet`
(makespan, validity, conflicts). ``rl-fleet`` is the physics policy acting for each drone in
the fleet env; ``rl-fleet-policy`` the same with its pieces as the policy flew them (no
descent, no re-split: only the launches made conflict-free). Rows are appended to ``--out``
(JSON lines; a rerun with the same ``--out`` skips the rows it has, so Ctrl-C loses at most
the plan in progress). The summary: per planner, the mean and worst gap of the makespan to the
best other planner on each field (the rl-fleet rows never count as "other")::

    python scripts/bench_rl_fleet.py --fields 6 --time-limit 30 --out docs/data/rl_fleet_20.jsonl
        --figure docs/figures/rl_fleet_gaps.png

(one command line; with ``--planners`` none, it only summarises and draws the rows it has).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

# this checkout's packages, not an installed copy (a script's own folder is first on the path)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_rl_physics import fields

import planners
from agri_gym.files import append_line, atomic_output
from agri_gym.fleet import FleetSpec
from planners.fleet import FleetPlanner, score_fleet_plan

PLANNERS = ("rl-fleet", "rl-fleet-policy", "rl-route-first", "qubo", "fleet-mtsp", "fleet-pyvrp",
            "fleet-ortools", "serpentine")  # fmt: skip
#: Labels that name a planner's configuration rather than a registered name.
VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "rl-fleet-policy": ("rl-fleet", {"polish": None}),
}
#: rl's route-first fleet plan (the "rl" rows before 2026-12-25's default, see run_one).
ROUTE_FIRST = "rl-route-first"


def run_one(fld: Any, label: str, k: int, budget: float) -> dict[str, Any]:
    """Plan ``fld`` with ``label`` for ``k`` drones, re-score it and report one row."""
    name, params = VARIANTS.get(label, (label, {}))
    if label == ROUTE_FIRST:
        # rl's giant tour split for the fleet: what make("rl", n_drones=K) was before it flew
        # the shared policy (and still is above its size)
        planner: Any = FleetPlanner(planners.make("rl"), k, FleetSpec(k))
    else:
        planner = planners.make(name, n_drones=k, **params)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a policy's physics warning: the row says the policy
        result = planner.plan(fld, seed=0, time_limit_s=budget)
    wall = time.perf_counter() - t0
    score = score_fleet_plan(fld, result, FleetSpec(k))
    return {
        "field": fld.name,
        "targets": fld.n_targets,
        "planner": label,
        "k": k,
        "time_limit_s": budget,
        "makespan_s": round(score.makespan_s, 2) if score.valid else None,
        "valid": score.valid,
        "conflicts": len(score.conflicts),
        "wait_s": round(sum(score.waits_s), 1),
        "hold_s": round(sum(score.holds_s), 1),
        "wall_s": round(wall, 2),
        "policy_makespan_s": result.info.get("policy_makespan_s"),
        "policy_conflicts": result.info.get("policy_conflicts"),
        "rollouts": result.info.get("rollouts"),
        "best": result.info.get("best"),
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def read_rows(path: Path | None) -> list[dict[str, Any]]:
    """The rows already in ``path`` (none when it is absent)."""
    if path is None or not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def gaps_by_planner(rows: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per planner (in row order), its makespan gap (%) to the best other planner of each field.

    An invalid or conflicting plan counts as infinitely long; rl-fleet's rows are never "other".
    """
    by_field: dict[str, dict[str, float]] = {}
    for row in rows:
        value = row["makespan_s"] if row["valid"] and not row["conflicts"] else float("inf")
        by_field.setdefault(row["field"], {})[row["planner"]] = value
    out: dict[str, list[float]] = {}
    for label in dict.fromkeys(row["planner"] for row in rows):
        gaps = out.setdefault(label, [])
        for values in by_field.values():
            rivals = [v for k, v in values.items() if k != label and not k.startswith("rl-fleet")]
            if label in values and rivals:
                gaps.append(100.0 * (values[label] / min(rivals) - 1.0))
    return out


def summary(rows: list[dict[str, Any]]) -> list[str]:
    """Per planner: the mean and worst makespan gap to the best other planner of each field."""
    return [
        f"{label:>16}: mean gap to the best other {np.mean(gaps):+.2f}%, worst "
        f"{np.max(gaps):+.2f}%, best on {sum(g <= 0 for g in gaps)} of {len(gaps)} fields"
        for label, gaps in gaps_by_planner(rows).items()
        if gaps
    ]


def gap_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Each planner's makespan gap to the best other planner, per field (a dot per field)."""
    import matplotlib  # only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # only the figure needs it

    by_planner = gaps_by_planner(rows)
    labels = list(by_planner)
    fig, ax = plt.subplots(figsize=(7.2, 4.0))
    for x, (label, gaps) in enumerate(by_planner.items()):
        ax.scatter([x] * len(gaps), gaps, color="C0" if label.startswith("rl") else "C7", s=18)
        if gaps:
            ax.plot([x - 0.3, x + 0.3], [np.mean(gaps)] * 2, color="k", lw=1.5)
    ax.axhline(0.0, color="0.6", lw=1)
    ax.axhline(10.0, color="C3", lw=1, ls="--", label="issue 24.5's goal (+10%)")
    ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("makespan gap to the best other planner (%)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main() -> None:
    """Run the comparison, append the rows and print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=20)
    parser.add_argument("--fields", type=int, default=6)
    parser.add_argument("--first-seed", type=int, default=500)
    parser.add_argument("--drones", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=30.0, help="every planner's budget")
    parser.add_argument("--planners", default=",".join(PLANNERS), help="comma-separated")
    parser.add_argument("--out", type=Path, default=None, help="append one JSON row per plan")
    parser.add_argument("--figure", type=Path, default=None, help="draw the gaps here (PNG)")
    args = parser.parse_args()
    rows = read_rows(args.out)
    done = {(r["field"], r["planner"], r["k"], r["time_limit_s"]) for r in rows}
    labels = [p for p in args.planners.split(",") if p]
    try:
        for fld in fields(args.size, args.fields, args.first_seed):
            for label in labels:
                if (fld.name, label, args.drones, args.time_limit) in done:
                    continue
                row = run_one(fld, label, args.drones, args.time_limit)
                print(json.dumps(row), flush=True)
                rows.append(row)
                if args.out is not None:
                    append_line(args.out, json.dumps(row))
    except KeyboardInterrupt:
        print("interrupted: the rows so far are kept", file=sys.stderr)
    same = [r for r in rows if r["k"] == args.drones and r["time_limit_s"] == args.time_limit]
    for line in summary(same):
        print(line)
    if args.figure is not None and same:
        gap_figure(same, args.figure)


if __name__ == "__main__":
    main()
