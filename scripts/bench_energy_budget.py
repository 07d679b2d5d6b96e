"""Wall time against the budget of the energy objective and of battery-in-Wh time plans.

For each benchmark field of ``scripts/bench_energy.py`` (the T40 preset, ``battery_wh``) and
each planner, plans with ``objective="time"`` and ``objective="energy"`` at ``--limit-s`` and
prints the wall time over the limit, whether the tour is valid, its energy, and (energy
objective) the energy of the planner's own time mission it must not exceed, and where the budget
went (``info["energy_timing"]``: the planner's share and its wall time, the polish). A warm-up
plan of a small field first, so compile times of the numba kernels are not counted.

Usage::

    python scripts/bench_energy_budget.py [--limit-s 8] [--fields 2,5,7]
        [--planners greedy,lkh,sa,ga]
"""

from __future__ import annotations

import argparse
import time

from agri_gym import score_tour
from planners.bench.energy import FIELDS, bench_field, make_planner


def main() -> None:
    """Print one line per field x planner x objective, then the worst wall / limit."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit-s", type=float, default=8.0, help="the budget of every plan")
    parser.add_argument(
        "--fields", default="2,5,7", help="indices into planners.bench.energy.FIELDS"
    )
    parser.add_argument("--planners", default="greedy,lkh,sa,ga", help="comma-separated names")
    args = parser.parse_args()
    names = args.planners.split(",")
    for name in names:  # warm-up: compile what the planners compile
        for objective in ("time", "energy"):
            make_planner(name, objective).plan(bench_field(8, 8, 40.0, 0), seed=0, time_limit_s=1.0)
    worst = 0.0
    print(
        "field targets planner objective wall_s wall/limit valid Wh own_time_Wh "
        "[energy: inner limit, inner, polish, wall s; the re-split]"
    )
    for index in (int(k) for k in args.fields.split(",")):
        field = bench_field(*FIELDS[index])
        for name in names:
            for objective in ("time", "energy"):
                t0 = time.perf_counter()
                result = make_planner(name, objective).plan(
                    field, seed=0, time_limit_s=args.limit_s
                )
                wall = time.perf_counter() - t0
                score = score_tour(field, result.tour)
                own = result.info.get("time_tour")
                own_wh = score_tour(field, own).energy_wh if own else float("nan")
                ratio = wall / args.limit_s
                worst = max(worst, ratio)
                timing = result.info.get("energy_timing", {})
                parts = " ".join(
                    f"{k}={v:.2f}" for k, v in timing.items() if isinstance(v, (int, float))
                )
                resplit = result.info.get("energy_polish", {}).get("resplit", "")
                print(
                    f"f{index} {field.n_targets} {name} {objective} {wall:.2f} {ratio:.3f} "
                    f"{score.valid} {score.energy_wh:.1f} {own_wh:.1f} {parts} {resplit}",
                    flush=True,
                )
    print(f"worst wall/limit: {worst:.3f}")


if __name__ == "__main__":
    main()
