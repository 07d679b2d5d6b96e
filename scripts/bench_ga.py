"""GA benchmark: gap to the optimum and run time, permutation operators vs plain pygad.

Runs the GA with the paper's settings (population 512, 10 parents, mutation 0.2, 1000
generations) on the paper's 6x6 and on 8x8, both from the corner, where the optimum is the
(n - 1)-step serpentine (the MST bound, so exact). Every flight time is re-scored by
``agri_gym.score_tour``. Modes run side by side in one process, so their timings compare:

* ``ox``: the default operators (order crossover, inversion/or-opt mutation);
* ``ox-inversion`` / ``pmx``: variants, for the record;
* ``pygad``: plain pygad (single-point crossover, random mutation, duplicate repair). It is
  ~100x slower per generation, so it runs under ``--plain-time-limit`` and its 1000-generation
  time is extrapolated from the measured seconds per generation (printed as such).

Goals printed at the end: 6x6 within 1% and 8x8 within 3% of the optimum (worst seed),
1000 generations of 6x6 in under 10 s (median wall time of the ``ox`` mode).

Usage::

    python scripts/bench_ga.py                      # 3 seeds, 6x6 and 8x8, ox vs pygad
    python scripts/bench_ga.py --seeds 5 --modes ox,pmx,ox-inversion,pygad
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from typing import Any

import planners
from agri_gym import Field, lower_bound_s, score_tour
from agri_gym.generators import parse_size

MODES: dict[str, dict[str, Any]] = {
    "ox": {},
    "ox-inversion": {"mutation": "inversion"},
    "pmx": {"operators": "pmx"},
    "pygad": {"operators": "pygad"},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="6x6,8x8", help="comma-separated, e.g. 6x6,8x8")
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per size and mode")
    parser.add_argument("--modes", default="ox,pygad", help=f"from {', '.join(MODES)}")
    parser.add_argument("--generations", type=int, default=1000)
    parser.add_argument(
        "--plain-time-limit",
        type=float,
        default=60.0,
        help="seconds per plain-pygad run (it runs ~1-3 s per generation)",
    )
    args = parser.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = [m for m in modes if m not in MODES]
    if unknown or args.seeds <= 0 or args.generations <= 0:
        parser.error(f"bad --modes {unknown} / --seeds / --generations")
    sizes = [parse_size(s) for s in args.sizes.split(",")]

    print(f"# GA benchmark, pygad, {args.generations} generations, paper settings otherwise")
    print(f"# started {time.strftime('%Y-%m-%d %H:%M:%S')}, python {sys.version.split()[0]}")
    # Shared 2-core machine: wall time depends on the others' load, CPU time much less.
    print(f"# load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    header = f"{'mode':<13}{'field':<6}{'seed':>5}{'flight_s':>10}{'opt_s':>7}{'gap%':>7}"
    print(header + f"{'wall_s':>9}{'cpu_s':>8}{'gens':>6}{'ms/gen':>10}{'best_gen':>9}")
    rows: list[dict[str, Any]] = []
    for rows_, cols_ in sizes:
        field = Field.rectangle(rows_, cols_)
        optimum = lower_bound_s(field)
        serpentine = score_tour(field, planners.make("serpentine").plan(field).tour)
        if abs(serpentine.flight_time_s - optimum) > 1e-9:
            raise SystemExit(f"{field.name}: the serpentine is not the MST bound, no optimum")
        for mode in modes:
            planner = planners.make("ga", generations=args.generations, **MODES[mode])
            limit = args.plain_time_limit if mode == "pygad" else None
            for seed in range(args.seeds):
                cpu0 = time.process_time()
                result = planner.plan(field, seed=seed, time_limit_s=limit)
                cpu = time.process_time() - cpu0
                score = score_tour(field, result.tour)
                gens = int(result.info["generations_run"])
                per_gen = result.wall_time_s / max(gens, 1)
                flight = score.flight_time_s if score.valid else float("inf")
                gap = 100.0 * (flight / optimum - 1.0)
                rows.append(
                    {
                        "mode": mode,
                        "field": field.name,
                        "gap": gap,
                        "wall": result.wall_time_s,
                        "cpu": cpu,
                        "gens": gens,
                        "per_gen": per_gen,
                    }
                )
                print(
                    f"{mode:<13}{field.name:<6}{seed:>5}{flight:>10.3f}{optimum:>7.1f}{gap:>7.2f}"
                    f"{result.wall_time_s:>9.2f}{cpu:>8.2f}{gens:>6}{1000 * per_gen:>10.2f}"
                    f"{int(result.info['best_generation']):>9}",
                    flush=True,
                )

    print("\n# summary (gap over seeds; wall time: median, full runs only)")
    for mode in modes:
        for name in sorted({r["field"] for r in rows}):
            sel = [r for r in rows if r["mode"] == mode and r["field"] == name]
            if not sel:
                continue
            per_gen = statistics.median(r["per_gen"] for r in sel)
            full = [r for r in sel if r["gens"] == args.generations]
            wall = (
                f"{statistics.median(r['wall'] for r in full):.2f} s wall, "
                f"{statistics.median(r['cpu'] for r in full):.2f} s CPU"
                if full
                else f"~{per_gen * args.generations:.0f} s extrapolated"
            )
            print(
                f"{mode:<13}{name:<6} mean gap {statistics.mean(r['gap'] for r in sel):6.2f}%  "
                f"worst {max(r['gap'] for r in sel):6.2f}%  {args.generations} gens: {wall}  "
                f"({1000 * per_gen:.2f} ms/gen)"
            )

    def worst(mode: str, name: str) -> float | None:
        sel = [r["gap"] for r in rows if r["mode"] == mode and r["field"] == name]
        return max(sel) if sel else None

    def median_per_gen(mode: str, name: str) -> float | None:
        sel = [r["per_gen"] for r in rows if r["mode"] == mode and r["field"] == name]
        return statistics.median(sel) if sel else None

    print("\n# goals (ox mode, paper settings)")
    for name, goal in (("6x6", 1.0), ("8x8", 3.0)):
        w = worst("ox", name)
        if w is not None:
            print(
                f"{name} worst gap {w:.2f}% (goal <= {goal}%): {'met' if w <= goal else 'MISSED'}"
            )
    six = [r for r in rows if r["mode"] == "ox" and r["field"] == "6x6"]
    if six and args.generations == 1000:
        med = statistics.median(r["wall"] for r in six)
        cpu = statistics.median(r["cpu"] for r in six)
        verdict = "met" if med < 10 else "MISSED"
        print(
            f"6x6 1000 generations median {med:.2f} s wall, {cpu:.2f} s CPU "
            f"(goal < 10 s wall): {verdict}"
        )
    for name in sorted({r["field"] for r in rows}):
        ox, plain = median_per_gen("ox", name), median_per_gen("pygad", name)
        if ox and plain:
            print(f"{name} plain pygad / ox seconds per generation: {plain / ox:.0f}x (same run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
