"""Fleet benchmark (issue 22.7): makespan for K = 1..4 drones, per planner and reference.

Fields of 1 to 50 ha (:func:`agri_gym.generators.realistic_field`, seeded: 5 m cells up to
3 ha, 11 m cells above), a stop-and-turn drone with a tank and a battery (``DRONE``), the
fleet's default rules (``FleetSpec(K)``: 10 m apart, one station slot). Every plan is
re-scored by :func:`agri_gym.score_fleet` (makespan, validity, conflicts, waits).

Figures, from the same rows: the speed-up ``makespan(1) / makespan(K)`` per planner, and per
field and K the best project planner against the better of the two references
(``fleet-ortools``: OR-Tools' span cost; ``fleet-pyvrp``: PyVRP bisected on the longest route).
Rows in ``OUT/rows.csv`` (rewritten atomically after each plan: Ctrl-C keeps what is done, a
rerun with the same ``--out`` resumes), ``OUT/summary.json`` and ``OUT/table.md``.

    nice -n 10 python scripts/bench_fleet.py --budget 15 --out results/fleet/
    python scripts/bench_fleet.py --fields 1ha,10ha --ks 1,2 --planners serpentine --budget 5
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import planners
from agri_gym import DroneSpec, Field
from agri_gym.files import atomic_output, atomic_write_text
from agri_gym.fleet import FleetSpec
from agri_gym.generators import realistic_field
from planners.fleet import score_fleet_plan

#: name -> (grid side in cells, cell width in metres).
FIELDS = {
    "1ha": (20, 5.0),
    "3ha": (35, 5.0),
    "10ha": (29, 11.0),
    "20ha": (41, 11.0),
    "35ha": (54, 11.0),
    "50ha": (64, 11.0),
}
#: The drone of every field: stop-and-turn, 20 L, 15 min, 90 s on the ground to refill.
DRONE = DroneSpec(motion="stop-and-turn", tank_l=20.0, battery_s=900.0, turnaround_s=90.0)
PLANNERS = ("qubo", "serpentine", "lkh", "fleet-mtsp", "fleet-ortools", "fleet-pyvrp")
REFERENCES = ("fleet-ortools", "fleet-pyvrp")
COLUMNS = ("field", "ha", "targets", "planner", "k", "makespan_s", "valid", "conflicts",
           "wait_s", "hold_s", "wall_s", "cpu_s", "budget_s", "start_s", "fallback",
           "load1")  # fmt: skip


def make_field(name: str) -> Field:
    """The benchmark's field ``name`` (seeded by its side)."""
    side, width = FIELDS[name]
    fld = realistic_field(np.random.default_rng(side), side, side, cell_width_m=width, name=name)
    return fld.with_drone(DRONE)


def run_one(fld: Field, planner: str, k: int, budget: float) -> dict[str, Any]:
    """Plan, re-score and report one row."""
    t0, cpu0 = time.perf_counter(), _cpu_s()
    result = planners.plan_fleet(fld, planner, k, seed=0, time_limit_s=budget)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    score = score_fleet_plan(fld, result, FleetSpec(k))
    return {
        "field": fld.name,
        "ha": round(fld.n_targets * fld.cell_width_m**2 / 1e4, 2),
        "targets": fld.n_targets,
        "planner": planner,
        "k": k,
        "makespan_s": round(score.makespan_s, 3),
        "valid": score.valid,
        "conflicts": len(score.conflicts),
        "wait_s": round(sum(score.waits_s), 1),
        # the holds on the ground for the sorties' launch times (planners.fleet.reserve)
        "hold_s": round(sum(score.holds_s), 1),
        "wall_s": round(wall, 2),
        # CPU seconds of the call (its solver children included): far below wall_s, it waited
        "cpu_s": round(cpu, 2),
        "budget_s": budget,
        "start_s": " ".join(f"{s:.1f}" for s in result.start_s),
        "fallback": str(result.info.get("fallback") or ""),
        # the machine's load when the plan ended: a wall-clock budget buys less on a busy one
        "load1": round(os.getloadavg()[0], 2),
    }


def _cpu_s() -> float:
    """CPU seconds of this process and its ended children (a forked solver's included)."""
    own, kids = (
        resource.getrusage(resource.RUSAGE_SELF),
        resource.getrusage(resource.RUSAGE_CHILDREN),
    )
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def write_rows(out: Path, rows: list[dict[str, Any]]) -> None:
    """All rows so far, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "rows.csv", buf.getvalue())


def read_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of an earlier run with the same ``--out`` (to resume)."""
    path = out / "rows.csv"
    if not path.exists():
        return []
    rows = list(csv.DictReader(path.open()))
    for r in rows:
        r["k"], r["targets"] = int(r["k"]), int(r["targets"])
        for key in ("ha", "makespan_s", "wait_s", "wall_s", "budget_s"):
            r[key] = float(r[key])
        r["conflicts"] = int(r["conflicts"])
        r["valid"] = r["valid"] == "True"
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Speed-ups, the best planner against the references, conflicts: from the rows."""
    span = {(r["field"], r["planner"], r["k"]): r["makespan_s"] for r in rows}
    area = {r["field"]: r["ha"] for r in rows}
    fields = list(dict.fromkeys(r["field"] for r in rows))
    names = list(dict.fromkeys(r["planner"] for r in rows))
    ks = sorted({r["k"] for r in rows})
    per: list[dict[str, Any]] = []
    for f in fields:
        for k in ks:
            ours = {p: span[(f, p, k)] for p in names if p not in REFERENCES and (f, p, k) in span}
            refs = {p: span[(f, p, k)] for p in REFERENCES if (f, p, k) in span}
            entry: dict[str, Any] = {"field": f, "k": k}
            if ours:
                best = min(ours, key=ours.__getitem__)
                entry.update(best=best, best_s=ours[best])
            if refs:
                entry["ref_s"] = min(refs.values())
            if ours and refs:
                entry["ratio"] = round(entry["best_s"] / entry["ref_s"], 4)
            best_one = min(
                (span[(f, p, 1)] for p in names if p not in REFERENCES and (f, p, 1) in span),
                default=None,
            )
            if ours and best_one:
                entry["speedup_best"] = round(best_one / entry["best_s"], 3)
            for p in names:
                one = span.get((f, p, 1))
                if one and (f, p, k) in span:
                    entry[f"speedup_{p}"] = round(one / span[(f, p, k)], 3)
            per.append(entry)
    ratios = [e["ratio"] for e in per if "ratio" in e]
    big = [e for e in per if e["k"] <= 3 and e["k"] > 1 and "speedup_best" in e
           and area.get(e["field"], 0) >= 10]  # fmt: skip
    return {
        "speedup_goal_met_10ha_k3": all(e["speedup_best"] >= 0.9 * e["k"] for e in big),
        "within_3pct_everywhere": all(r <= 1.03 for r in ratios),
        "per_field_k": per,
        "mean_ratio_best_over_ref": float(np.mean(ratios)) if ratios else None,
        "worst_ratio_best_over_ref": max(ratios) if ratios else None,
        "conflicts": sum(r["conflicts"] for r in rows),
        "invalid": sum(not r["valid"] for r in rows),
        "rows": len(rows),
    }


def table(summary: dict[str, Any], names: list[str]) -> str:
    """The markdown table of docs/fleet.md."""
    head = ["field", "K", "best", "best s", "ref s", "best/ref", "speed-up best",
            *[f"x {p}" for p in names]]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in summary["per_field_k"]:
        if "best_s" not in e:
            continue
        cells = [e["field"], str(e["k"]), e.get("best", ""), f"{e.get('best_s', 0):.0f}",
                 f"{e.get('ref_s', 0):.0f}", f"{e.get('ratio', float('nan')):.3f}",
                 f"{e.get('speedup_best', float('nan')):.2f}",
                 *[f"{e.get('speedup_' + p, float('nan')):.2f}" for p in names]]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def speedup_figure(summary: dict[str, Any], path: Path) -> None:
    """Speed-up (makespan(1) / makespan(K)) of the best project planner against K, per field."""
    import matplotlib  # only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # only the figure needs it

    per = summary["per_field_k"]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ks = sorted({e["k"] for e in per})
    ax.plot(ks, ks, color="0.7", lw=1, label="ideal (K)")
    ax.plot(ks, [0.9 * k for k in ks], color="0.5", lw=1, ls="--", label="goal (0.9 K)")
    for f in dict.fromkeys(e["field"] for e in per):
        pts = [(e["k"], e["speedup_best"]) for e in per if e["field"] == f and "speedup_best" in e]
        if pts:
            ax.plot(*zip(*pts, strict=True), marker="o", label=f)
    ax.set_xlabel("drones K")
    ax.set_ylabel("makespan(1) / makespan(K), best planner")
    ax.set_xticks(ks)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", default=",".join(FIELDS))
    ap.add_argument("--ks", default="1,2,3,4")
    ap.add_argument("--planners", default=",".join(PLANNERS))
    ap.add_argument("--budget", type=float, default=15.0, help="seconds per plan")
    ap.add_argument("--out", type=Path, default=Path("results/fleet"))
    ap.add_argument("--fresh", action="store_true", help="ignore the rows of an earlier run")
    ap.add_argument("--figure", type=Path, default=None,
                    help="the speed-up figure (default: OUT/speedup.png)")  # fmt: skip
    args = ap.parse_args(argv)
    names = [p for p in args.planners.split(",") if p]
    ks = [int(k) for k in args.ks.split(",")]
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [] if args.fresh else read_rows(args.out)
    done = {(r["field"], r["planner"], r["k"]) for r in rows}
    todo = [(f, p, k) for f in args.fields.split(",") for k in ks for p in names]
    if any(t not in done for t in todo):
        if "fleet-mtsp" in names:
            planners.mtsp.warm_kernels()  # no plan's budget pays for the first compile
        warm = Field.rectangle(6, 6).with_drone(DRONE)
        for p in names:  # first-call compiles and imports stay out of the rows
            planners.plan_fleet(warm, p, 2, seed=0, time_limit_s=1.0)
    try:
        for i, (f, p, k) in enumerate(todo, 1):
            if (f, p, k) in done:
                continue
            row = run_one(make_field(f), p, k, args.budget)
            rows.append(row)
            write_rows(args.out, rows)
            print(f"[{i}/{len(todo)}] {f} {p} K={k}: makespan {row['makespan_s']:.0f} s, "
                  f"valid {row['valid']}, conflicts {row['conflicts']}, "
                  f"wall {row['wall_s']:.1f} s, cpu {row['cpu_s']:.1f} s", flush=True)  # fmt: skip
    except KeyboardInterrupt:
        print("interrupted: the rows so far are kept (rerun to resume)", file=sys.stderr)
    summary = summarise(rows)
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=1) + "\n")
    text = table(summary, names)
    atomic_write_text(args.out / "table.md", text)
    speedup_figure(summary, args.figure or args.out / "speedup.png")
    print(text)
    print(f"mean best/ref {summary['mean_ratio_best_over_ref']}, worst "
          f"{summary['worst_ratio_best_over_ref']}, conflicts {summary['conflicts']}, "
          f"invalid {summary['invalid']}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
