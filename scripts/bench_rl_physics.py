"""RL under the real physics (issue 24): policies against the other planners at one budget.

Fields: ``--fields`` unseen realistic NxN fields (``realistic_field`` seeded ``--first-seed``
(500), 501, ...; training used other seeds), flown stop-and-turn at 5-7 m/s with a tank that
needs 2-4 sorties (the training physics, ``scripts/train_rl.py``). Every planner gets the same
``--time-limit`` and every tour is re-scored by ``score_tour``. Prints one JSON row per field
and planner (appended to ``--out``) and, per planner, the mean and worst gap to the best other
planner on each field, on mission time (flight plus turnarounds) and on flight time. The rl rows
never count as the "other" (``rl-policy`` is the policy alone)::

    python scripts/bench_rl_physics.py --size 20 --fields 3 --time-limit 10
        --weights planners/rl/weights/agrispray_maskppo.zip --weights runs/rl/agrispray_maskppo.zip

(one command line).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

# this checkout's packages, not an installed copy (a script's own folder is first on the path)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agri_gym import DroneSpec, Field, score_tour
from agri_gym.generators import realistic_field
from planners.bench.io import emit_row, search_fields

OTHERS = ("greedy", "serpentine-best", "lkh", "ga", "sa", "qubo")
#: Labels that name a planner's configuration rather than a registered name.
VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "serpentine-best": ("serpentine", {"orientation": "best"}),
}


def fields(size: int, n: int, first_seed: int = 500) -> list[Field]:
    """``n`` realistic ``size x size`` fields under stop-and-turn with 2-4 sorties' tanks."""
    out = []
    for seed in range(first_seed, first_seed + n):
        rng = np.random.default_rng(seed)
        base = realistic_field(rng, size, size, name=f"physics-{size}x{size}-{seed}")
        tank = float(base.target_dose_l.sum()) / float(rng.uniform(2.0, 4.0))
        drone = DroneSpec(float(rng.uniform(5.0, 7.0)), motion="stop-and-turn", tank_l=tank)
        out.append(base.with_drone(drone))
    return out


def main() -> None:
    """Run the comparison and print the rows."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=20)
    parser.add_argument("--fields", type=int, default=3)
    parser.add_argument(
        "--first-seed", type=int, default=500, help="fields seeded first-seed, first-seed + 1, ..."
    )
    parser.add_argument("--time-limit", type=float, default=10.0, help="every planner's budget")
    parser.add_argument("--weights", action="append", default=[], help="an RL policy (repeat)")
    parser.add_argument(
        "--alone-weights",
        action="append",
        default=[],
        help="an RL policy alone, as rl-policy flies it (repeat)",
    )
    parser.add_argument(
        "--kick-share",
        type=float,
        action="append",
        default=[],
        help="run rl with this kick_share (repeat; default: rl's own)",
    )
    parser.add_argument("--others", default=",".join(OTHERS), help="comma-separated planners")
    parser.add_argument("--out", default=None, help="append one JSON row per run here")
    args = parser.parse_args()

    import planners

    runs: list[tuple[str, dict[str, object]]] = [
        (f"rl:{w}", {"weights": w}) for w in args.weights or [None]
    ]
    if args.kick_share:
        runs = [
            (f"{label}:kick_share={share}", {**params, "kick_share": share})
            for label, params in runs
            for share in args.kick_share
        ]
    runs += [(f"rl-policy:{w}", {"weights": w}) for w in args.alone_weights]
    runs += [(name, {}) for name in args.others.split(",") if name]
    # rl-policy (the policy alone) is an "other" by name but never a rival: it is rl too
    table: dict[str, dict[str, float]] = {}
    flights: dict[str, dict[str, float]] = {}
    for fld in fields(args.size, args.fields, args.first_seed):
        for label, params in runs:
            name = label.split(":")[0]
            if label in VARIANTS:
                name, params = VARIANTS[label]
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the old policy's physics warning
                result = planners.make(name, **params).plan(
                    fld, seed=0, time_limit_s=args.time_limit
                )
            wall = time.perf_counter() - t0
            score = score_tour(fld, result.tour)
            value = score.mission_time_s if score.valid else float("inf")
            flight = score.flight_time_s if score.valid else float("inf")
            table.setdefault(fld.name, {})[label] = value
            flights.setdefault(fld.name, {})[label] = flight
            row = {
                "field": fld.name,
                "targets": fld.n_targets,
                "planner": label,
                "time_limit_s": args.time_limit,
                "mission_time_s": round(value, 2),
                "flight_time_s": round(flight, 2),
                "sorties": score.sorties,
                "wall_s": round(wall, 2),  # make() too: the first one loads the policy
                **search_fields(result),  # plan_wall_s: plan() alone, the contract's
            }
            emit_row(row, args.out)
    for what, values_by_field in (("mission", table), ("flight", flights)):
        for label, _ in runs:
            gaps = []
            for values in values_by_field.values():
                rivals = [v for k, v in values.items() if k != label and not k.startswith("rl")]
                if rivals:
                    gaps.append(100.0 * (values[label] / min(rivals) - 1.0))
            if gaps:
                print(f"{what} time, {label:>44}: mean gap to the best other "
                      f"{np.mean(gaps):+.2f}%, worst {np.max(gaps):+.2f}%")  # fmt: skip


if __name__ == "__main__":
    main()
