"""The shipped RL policy on fields larger than its canvas, against LKH (motion as the paper).

Fields: the scale suite's irregular NxN plus ``--random`` realistic fields
(``agri_gym.generators.realistic_field`` seeded 100, 101, ...), unseen in training. The policy
(trained on 3x3 .. 8x8) runs on an egocentric crop (``planners.rl.crop_rollout``); with
``--time-limit`` it rolls out on several crops and then samples, keeping the fastest. Prints one
JSON row per field (appended to ``--out``) and the mean and worst gap::

    python scripts/bench_rl_scale.py --size 20 --time-limit 10 --random 9
    python scripts/bench_rl_scale.py --size 50 --time-limit 30 --random 3
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# this checkout's packages, not an installed copy (a script's own folder is first on the path)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    """Run the comparison and print the rows."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=20)
    parser.add_argument("--time-limit", type=float, default=None, help="rl plan() budget")
    parser.add_argument("--random", type=int, default=9, help="extra realistic fields")
    parser.add_argument("--lkh-limit", type=float, default=None, help="default 2 s, 10 s > 30x30")
    parser.add_argument("--out", default=None, help="append one JSON row per field here")
    parser.add_argument(
        "--planner", default="rl", help="rl (the default, polished) or rl-policy (the policy alone)"
    )
    args = parser.parse_args()

    import planners
    from agri_gym import score_tour
    from agri_gym.files import append_line
    from agri_gym.generators import realistic_field
    from planners.bench.instances import scale_instances

    size = args.size
    rl, lkh = planners.make(args.planner), planners.make("lkh")
    lkh_limit = args.lkh_limit or (10.0 if size > 30 else 2.0)
    fields = [i.field for i in scale_instances([size]) if i.name.startswith("irregular")]
    fields += [
        realistic_field(
            np.random.default_rng(100 + s), size, size, name=f"realistic-{size}x{size}-s{100 + s}"
        )
        for s in range(args.random)
    ]
    gaps = []
    try:
        for f in fields:
            ref = score_tour(f, lkh.plan(f, seed=0, time_limit_s=lkh_limit).tour).flight_time_s
            res = rl.plan(f, seed=0, time_limit_s=args.time_limit)
            score = score_tour(f, res.tour)
            gap = 100.0 * (score.flight_time_s / ref - 1.0) if score.valid else float("inf")
            gaps.append(gap)
            row = {
                "field": f.name,
                "planner": args.planner,
                "n_targets": f.n_targets,
                "lkh_s": ref,
                "rl_s": score.flight_time_s,
                "valid": score.valid,
                "gap_pct": gap,
                "wall_s": res.wall_time_s,
                "time_limit_s": args.time_limit,
                "rollouts": res.info.get("rollouts"),
                "best": res.info.get("best"),
            }
            print(json.dumps(row), flush=True)
            if args.out:
                append_line(args.out, json.dumps(row))  # one whole line, fsynced
    except KeyboardInterrupt:
        print("interrupted: the rows so far are above (and in --out)")
    if gaps:
        print(
            f"{size}x{size}: mean gap {np.mean(gaps):.2f}%, worst {max(gaps):.2f}% over {len(gaps)}"
        )


if __name__ == "__main__":
    main()
