"""qubo against serpentine-best and a re-scored lkh tour under stop-and-turn (issue 10).

Irregular fields (``agri_gym.generators.realistic_field``) under
``DroneSpec(motion="stop-and-turn")``; every tour is scored by ``agri_gym.score_tour``. Prints
one row per field and the mean percent by which qubo beats the best of the two references
(positive: qubo faster). Timings are noisy on a shared machine.

    python scripts/bench_turns.py --sizes 8 12 16 20 --seeds 0 1 --qubo-limit 2
    python scripts/bench_turns.py --sizes 50 --seeds 0 --qubo-limit 10
    python scripts/bench_turns.py --optimality      # qubo vs exact-motion on 20 small fields
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

# this checkout's packages, not an installed copy (a script's own folder is first on the path)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    """Run the comparison and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 12, 16, 20])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--qubo-limit", type=float, default=2.0, help="qubo time_limit_s")
    parser.add_argument("--lkh-limit", type=float, default=1.0, help="lkh time_limit_s")
    parser.add_argument("--optimality", action="store_true", help="20 small fields vs exact")
    args = parser.parse_args()
    if args.optimality:
        optimality(args.qubo_limit)
        return

    import planners
    from agri_gym import score_tour
    from agri_gym.field import DroneSpec
    from agri_gym.generators import realistic_field
    from planners.serpentine_best import serpentine_best

    qubo = planners.make("qubo", backend="local")
    lkh = planners.make("lkh")
    drone = DroneSpec(motion="stop-and-turn")
    print(f"qubo time_limit_s={args.qubo_limit}, lkh time_limit_s={args.lkh_limit}")
    print(
        f"{'field':>12} {'n':>5} {'qubo s':>9} {'serp s':>9} {'lkh s':>9} {'gain %':>7}  objective"
    )
    gains = []
    for size in args.sizes:
        for seed in args.seeds:
            field = realistic_field(np.random.default_rng(seed), size, size).with_drone(drone)
            q = qubo.plan(field, seed=seed, time_limit_s=args.qubo_limit)
            s_tour, _ = serpentine_best(field)
            k = lkh.plan(field, seed=seed, time_limit_s=args.lkh_limit)
            tq = score_tour(field, q.tour).flight_time_s
            ts = score_tour(field, s_tour).flight_time_s
            tk = score_tour(field, k.tour).flight_time_s
            ref = min(ts, tk)
            gain = 100.0 * (ref - tq) / ref
            gains.append(gain)
            name = f"{size}x{size}/s{seed}"
            print(
                f"{name:>12} {field.n_targets:>5} {tq:>9.1f} {ts:>9.1f} {tk:>9.1f} {gain:>7.1f}"
                f"  {q.info.get('objective', '?')}",
                flush=True,
            )
    better = sum(g > 0 for g in gains)
    print(f"qubo better on {better}/{len(gains)}; mean gain {np.mean(gains):.1f}%")


def optimality(limit_s: float) -> None:
    """Qubo against ``ExactMotionPlanner`` on 8 rectangles and 12 small irregular fields."""
    from agri_gym import Field, score_tour
    from agri_gym.field import DroneSpec
    from agri_gym.generators import realistic_field
    from planners.exact_motion import ExactMotionPlanner
    from planners.qubo import QuboPlanner

    drone = DroneSpec(motion="stop-and-turn")
    sizes = [(2, 3), (3, 3), (2, 4), (3, 4), (2, 5), (2, 6), (4, 3), (6, 2)]
    fields = [Field.rectangle(r, c) for r, c in sizes]
    rng = np.random.default_rng(7)
    k = 0
    while len(fields) < 20 and k < 200:
        k += 1
        rows, cols = int(rng.integers(3, 6)), int(rng.integers(3, 6))
        f = realistic_field(np.random.default_rng(k), rows, cols)
        if 3 <= f.n_targets <= 12:
            fields.append(f)
    hits = 0
    print(f"qubo time_limit_s={limit_s}: field, targets, exact s, qubo s, optimal")
    for f in fields:
        f = f.with_drone(drone)
        te = score_tour(f, ExactMotionPlanner().plan(f).tour).flight_time_s
        tq = score_tour(f, QuboPlanner(backend="local").plan(f, seed=0, time_limit_s=limit_s).tour)
        ok = tq.flight_time_s <= te + 1e-9
        hits += ok
        print(
            f"{f.rows}x{f.cols} {f.n_targets:>3} {te:8.3f} {tq.flight_time_s:8.3f} {ok}", flush=True
        )
    print(f"optimal on {hits}/{len(fields)}")


if __name__ == "__main__":
    main()
