"""Time a real field from file to mission: read_field + plan + write_mission.

Default: the largest Fields2Cover parcel (tests/data/fields/test_2_cell.json, "field2",
24 ha) in 5 m cells (~9,400 targets), the serpentine planner, a QGroundControl .plan. The goal
(issue 12) is <= 60 s for a 20 ha field with ``agri-spray plan`` defaults.

    python scripts/bench_geo.py [--planner greedy] [--cell-width 5] [--file F --feature K]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILE = ROOT / "tests" / "data" / "fields" / "test_2_cell.json"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout's code, not another editable install


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=DEFAULT_FILE)
    parser.add_argument("--feature", default='{"Name": "field2"}', help="index or JSON dict")
    parser.add_argument("--cell-width", type=float, default=5.0)
    parser.add_argument("--planner", default="serpentine")
    parser.add_argument("--time-limit", type=float, default=None)
    parser.add_argument("--out", default=".plan", help="mission suffix (.plan, .waypoints, ...)")
    args = parser.parse_args()
    feature = json.loads(args.feature) if args.feature.strip()[:1] in "{[" else int(args.feature)

    import planners
    from agri_gym.geo import read_field, write_mission
    from agri_gym.tour import score_tour

    t0 = time.perf_counter()
    fld = read_field(args.file, args.cell_width, feature=feature)
    t_read = time.perf_counter() - t0
    stats = fld.georef.stats  # type: ignore[union-attr]
    t1 = time.perf_counter()
    result = planners.make(args.planner).plan(fld, seed=0, time_limit_s=args.time_limit)
    t_plan = time.perf_counter() - t1
    t2 = time.perf_counter()
    score = score_tour(fld, result.tour)
    t_score = time.perf_counter() - t2
    t3 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = write_mission(fld, result.tour, Path(tmp) / f"mission{args.out}")
        size = path.stat().st_size
        n_lines = len(path.read_text().splitlines())
    t_write = time.perf_counter() - t3
    total = time.perf_counter() - t0
    print(f"field: {args.file.name} feature {feature}: {stats['polygon_area_m2'] / 1e4:.2f} ha")
    print(
        f"grid: {fld.rows} x {fld.cols} cells of {args.cell_width:g} m, {fld.n_targets} targets "
        f"({stats['target_area_m2'] / 1e4:.2f} ha), angle {stats['angle_deg']:.1f} deg, "
        f"{stats['crs']}"
    )
    print(f"read_field (read + grid + Field): {t_read:8.2f} s")
    print(f"plan ({args.planner}):{' ' * max(1, 21 - len(args.planner))}{t_plan:8.2f} s")
    print(f"score_tour:                      {t_score:8.2f} s  valid {score.valid}, "
          f"{score.flight_time_s:.1f} s flight")  # fmt: skip
    print(f"write_mission ({args.out}):{' ' * max(1, 16 - len(args.out))}{t_write:8.2f} s  "
          f"{size / 1e6:.2f} MB, {n_lines} lines")  # fmt: skip
    print(f"total file -> mission:           {total:8.2f} s  (goal: <= 60 s for 20 ha)")


if __name__ == "__main__":
    main()
