"""rl on real parcels under the physics, at several ``kick_share`` values side by side.

Each parcel of ``--only`` (``../shared/parcels``, by its index's name) is read by
``agri_gym.geo.read_field`` at the first cell width of ``--widths`` that gives at most
``--max-targets`` targets, flown stop-and-turn at 6 m/s with a tank that holds a third of its
dose and 90 s turnarounds, and planned by ``planners.make("rl", kick_share=S)`` for every
``--kick-share`` S at ``--time-limit``, seed 0, re-scored by ``score_tour``. A parcel no drone
of that tank can fly (one target needs more than the tank) gets a row that says so. Rows are
appended to ``--out`` as JSON lines; the summary prints each share's mean change of mission
time against the first share::

    python scripts/bench_rl_parcels.py --only at-046,cz-014,debb-058,dk-047,fr-063,ie-027,sk-071
        --kick-share 0 --kick-share 0.5 --time-limit 20 --out rows.jsonl

(one command line).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

# this checkout's packages, not an installed copy (a script's own folder is first on the path)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import planners
from agri_gym import DroneSpec, score_tour
from agri_gym.geo import read_field
from agri_gym.public_data import find_dataset
from planners.bench.io import emit_row, search_fields
from planners.bench.parcels import load_parcels


def main() -> int:
    """Run the parcels and print the rows and the summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", required=True, help="comma-separated parcel names")
    parser.add_argument("--kick-share", type=float, action="append", default=[])
    parser.add_argument("--time-limit", type=float, default=20.0)
    parser.add_argument("--max-targets", type=int, default=600)
    parser.add_argument("--widths", default="5,8,10,12,15,20,25,30,40", help="cell widths (m)")
    parser.add_argument("--out", default=None, help="append one JSON row per run here")
    args = parser.parse_args()
    root = find_dataset("parcels")
    if root is None:
        print("no ../shared/parcels here: nothing to run")
        return 0
    files = {p.name: p.path for p in load_parcels(root)}
    shares = args.kick_share or [0.0, 0.5]
    results: dict[str, dict[float, float]] = {}
    for name in args.only.split(","):
        if name not in files:
            raise SystemExit(f"no parcel {name!r} under {root}")
        for width in (float(w) for w in args.widths.split(",")):
            field = read_field(files[name], width, drone=DroneSpec(6.0, motion="stop-and-turn"))
            if field.n_targets <= args.max_targets:
                break
        base = {"parcel": name, "cell_width_m": width, "targets": field.n_targets}
        try:
            tank = float(field.target_dose_l.sum()) / 3.0
            field = field.with_drone(
                DroneSpec(6.0, motion="stop-and-turn", tank_l=tank, turnaround_s=90.0)
            )
        except ValueError as exc:  # a tank a third of the dose can be smaller than one target's
            emit_row({**base, "skipped": str(exc)}, args.out)
            continue
        for share in shares:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a physics the policy was not trained for
                result = planners.make("rl", kick_share=share).plan(
                    field, seed=0, time_limit_s=args.time_limit
                )
            score = score_tour(field, result.tour)
            row = {
                **base,
                "kick_share": share,
                "time_limit_s": args.time_limit,
                "valid": score.valid,
                "mission_time_s": round(score.mission_time_s, 2) if score.valid else None,
                "flight_time_s": round(score.flight_time_s, 2) if score.valid else None,
                "sorties": score.sorties,
                **search_fields(result),
            }
            emit_row(row, args.out)
            if score.valid:
                results.setdefault(name, {})[share] = score.mission_time_s
    first = shares[0]
    for share in shares[1:]:
        changes = [
            100.0 * (v[share] / v[first] - 1.0)
            for v in results.values()
            if share in v and first in v
        ]
        if changes:
            ahead = sum(c < 0 for c in changes)
            print(
                f"kick_share={share} against {first}: mean {sum(changes) / len(changes):+.2f}%, "
                f"range {min(changes):+.2f} .. {max(changes):+.2f}%, faster on {ahead} of "
                f"{len(changes)}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
