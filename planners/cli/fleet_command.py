"""``agri-spray plan --drones K``: one field, K drones from one station -> one mission per drone.

The planner plans the fleet (:func:`planners.plan_fleet`: a giant tour, its min-max split, moves
between drones, a conflict-free stagger of the take-offs) and :func:`agri_gym.score_fleet`
judges it: the makespan, each drone's mission, conflicts and waits at the station. Outputs as
for one drone, by suffix: ``.json`` the plan (tours, take-offs, figures), ``.html`` the fleet's
page (every drone on one map), and for a boundary file the missions, one file per drone
(``m.plan`` -> ``m-1.plan`` .. ``m-K.plan``, the names of
:func:`agri_gym.geo.fleet_missions.fleet_mission_paths`); all written together, and only for a
valid, conflict-free plan.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from agri_gym.fleet import FleetScore, FleetSpec, score_fleet
from agri_gym.geo import write_mission
from agri_gym.geo.coverage import fleet_coverage, mission_coverage
from agri_gym.geo.fleet_missions import fleet_mission_paths
from agri_gym.geo.waypoints import build_mission
from agri_gym.viz import fleet_view
from planners import bench, plan_fleet
from planners.cli.errors import EXIT_NO_TOUR
from planners.cli.outputs import (
    MISSION_SUFFIXES,
    PAGE_SUFFIX,
    OutputJob,
    json_writer,
    text_writer,
    write_outputs,
)
from planners.cli.planning import (
    is_geo_token,
    mission_options,
    planner_budget_s,
    print_field,
    refuse_left_out,
)

__all__ = ["run_fleet_plan"]


def run_fleet_plan(args: argparse.Namespace, instance: Any, spec: Any, t_field: float) -> int:
    """Plan ``args.drones`` drones on ``instance``'s field with ``spec``; the exit status.

    Args:
        args: the parsed ``plan`` arguments (``--drones``, ``--separation``, ``--out`` ...).
        instance: the loaded field (:func:`planners.cli.planning.load_instance`).
        spec: the planner's bench spec (a registry name and its settings).
        t_field: the seconds spent reading the field.
    """
    out = sys.stdout
    fld = instance.field
    fleet = FleetSpec(
        args.drones, **({} if args.separation is None else {"separation_m": args.separation})
    )
    print_field(instance, args, t_field, out)
    result = plan_fleet(
        fld,
        spec.name,
        args.drones,
        seed=args.seed,
        time_limit_s=planner_budget_s(args),
        fleet=fleet,
        **dict(spec.params),
    )
    tours = [tuple(int(c) for c in tour) for tour in (result.tours or (result.tour,))]
    start_s = list(result.start_s) if result.start_s is not None else None
    score = score_fleet(fld, tours, fleet=fleet, start_s=start_s, launches_s=result.launches_s)
    take_offs = [times[0] if times else 0.0 for times in score.takeoffs_s]
    print(f"planner: {spec.label}, {args.drones} drones", file=out)
    for d, drone in enumerate(score.drones):
        take_off = (
            f", take-off {take_offs[d]:.1f} s, waits {score.waits_s[d]:.1f} s, "
            f"holds {score.holds_s[d]:.1f} s"
        )
        print(
            f"drone {d + 1}: {len(tours[d]) - 1} cells, flight {drone.flight_time_s:.1f} s, "
            f"{drone.sorties} sorties{take_off}",
            file=out,
        )
    print(
        f"makespan: {score.makespan_s:.1f} s (score_fleet); valid: {score.valid}; "
        f"conflicts: {len(score.conflicts)}",
        file=out,
    )
    for problem in score.problems:
        print(f"  problem: {problem}", file=out)
    print(f"time: wall {result.wall_time_s:.3f} s", file=out)
    if not score.valid:
        print("agri-spray plan: no valid fleet plan; nothing written", file=sys.stderr)
        return EXIT_NO_TOUR
    record = {
        "name": instance.name,
        "planner": spec.label,
        "seed": args.seed,
        "drones": args.drones,
        "separation_m": fleet.separation_m,
        "tours": [list(t) for t in tours],
        "start_s": take_offs,
        # the crew's launch schedule: every sortie's take-off (refilled, and its air clear);
        # score_fleet(..., start_s=, launches_s=) of these gives the plan's score again
        "launches_s": [list(times) for times in score.takeoffs_s],
        "makespan_s": score.makespan_s,
        "flight_time_s": [d.flight_time_s for d in score.drones],
        "wall_time_s": result.wall_time_s,
        "params": bench.json_safe(result.info.get("params", {})),
    }
    # every drone's mission, built once for its files and the report (boundary files only)
    missions = None
    if is_geo_token(args.field):
        missions = [build_mission(fld, tour, **mission_options(args)) for tour in tours]
    jobs: list[OutputJob] = []
    if args.report is not None and missions is not None:
        report = _fleet_report(fld, missions, score, fleet)
        print(f"fleet coverage: {report['coverage_summary']}", file=out)
        refuse_left_out(report.pop("union"), args)
        jobs.append(OutputJob(args.report, ".json", json_writer(report), " (fleet report)"))
    for path in args.out:
        suffix = path.suffix.lower()
        if suffix in MISSION_SUFFIXES:
            if missions is None:  # check_formats refuses these before planning
                raise ValueError(f"{path}: a mission file needs a field read from a boundary file")
            jobs += _mission_jobs(args, fld, tours, missions, take_offs, path)
        elif suffix == PAGE_SUFFIX:
            title = f"{instance.name or fld.name or args.field}: {spec.label}, {args.drones} drones"
            view = fleet_view(
                fld,
                tours,
                makespan_s=score.makespan_s,
                start_s=take_offs,
                title=title,
                tiles=args.tiles,
            )
            jobs.append(OutputJob(path, path.suffix, text_writer(view.html), " (fleet view)"))
        else:
            jobs.append(OutputJob(path, path.suffix, json_writer(record)))
    write_outputs(jobs, out)
    return 0


def _fleet_report(
    fld: Any, missions: list[Any], score: FleetScore, fleet: FleetSpec
) -> dict[str, Any]:
    """The ``--report`` JSON of a fleet: the fleet's summary, its union's coverage, each drone's.

    A part of the field is left out of the union only where every drone's mission left it out.
    """
    each = [mission_coverage(fld, m[0], m[2].left_out) for m in missions]
    everyone = [p for p in each[0].left_out if all(p in r.left_out for r in each[1:])]
    union = fleet_coverage(fld, [m[0] for m in missions], everyone)
    drones = [
        {
            "flight_time_s": d.flight_time_s,
            "mission_time_s": d.mission_time_s,
            "sorties": d.sorties,
            "energy_wh": d.energy_wh,
            "waits_s": score.waits_s[k],
            "holds_s": score.holds_s[k],
            "takeoffs_s": list(score.takeoffs_s[k]),
            "landings_s": list(score.landings_s[k]),
        }
        for k, d in enumerate(score.drones)
    ]
    return {
        "fleet": {
            "drones": fleet.n_drones,
            "separation_m": fleet.separation_m,
            "station_slots": fleet.station_slots,
            "makespan_s": score.makespan_s,
            "energy_wh": score.energy_wh,
            "valid": score.valid,
            "conflicts": len(score.conflicts),
            "per_drone": drones,
        },
        # the union: its coverage is the fleet's; its times and counts the drones' sums
        "coverage": union.to_dict(),
        "coverage_summary": union.summary(),
        "drones_coverage": [r.to_dict() for r in each],
        "union": union,
    }


def _mission_jobs(
    args: argparse.Namespace,
    fld: Any,
    tours: list[tuple[int, ...]],
    missions: list[Any],
    start_s: list[float],
    path: Path,
) -> list[OutputJob]:
    """One job per drone's mission file (written with the others, all or none)."""
    jobs = []
    for d, target in enumerate(fleet_mission_paths(path, len(tours))):

        def write_to(tmp: Path, tour: tuple[int, ...] = tours[d], built: Any = missions[d]) -> None:
            write_mission(fld, tour, tmp, mission=built, **mission_options(args))

        what = f" (drone {d + 1}, take-off {start_s[d]:.0f} s)"
        jobs.append(OutputJob(target, path.suffix, write_to, what))
    return jobs
