"""``agri-spray plan``: one field (drawn, generated or a boundary file) -> a tour or a mission."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import planners
from agri_gym.bounds import lower_bound_s
from agri_gym.env.render import plot_tour
from agri_gym.field import Field
from agri_gym.geo import plot_geo, write_mission
from agri_gym.geo.coverage import CoverageReport
from agri_gym.tour import score_tour
from agri_gym.viz import mission_view
from planners import bench
from planners.cli.errors import EXIT_NO_TOUR
from planners.cli.fleet_command import run_fleet_plan
from planners.cli.outputs import (
    MISSION_SUFFIXES,
    PAGE_SUFFIX,
    PLAN_FORMATS,
    OutputJob,
    check_formats,
    check_paths,
    json_writer,
    text_writer,
    write_outputs,
)
from planners.cli.params import build_planner
from planners.cli.planning import (
    is_geo_token,
    load_instance,
    plan_field,
    print_field,
    refuse_left_out,
)

__all__ = ["run_plan_command"]

# Above this many targets `plan` skips the exact/LKH reference (they are built for benchmark
# sizes and would dominate the run) and prints the MST lower bound instead.
REFERENCE_MAX_TARGETS = 400


def input_paths(args: argparse.Namespace) -> list[tuple[str, Path | None]]:
    """The input files of a run (``--field``, the zone files): no output may overwrite one."""
    return [("--field", Path(args.field)), ("--no-fly", args.no_fly), ("--no-spray", args.no_spray)]


def run_plan_command(args: argparse.Namespace) -> int:
    """Run ``agri-spray plan`` with parsed ``args``; the exit status.

    Every output (``--out``, ``--report``, ``--png``) is checked before the field is read (its
    path, then its format by the suffix) and written only for a valid tour, all of them
    together (:func:`agri_gym.files.atomic_outputs`): a run that fails leaves none of them, and
    a file that was there keeps its bytes.
    """
    t_start = time.perf_counter()
    geo = is_geo_token(args.field)
    # every output, before the field is read and the (possibly long) planning run
    outputs = [("--out", p) for p in args.out] + [("--png", args.png), ("--report", args.report)]
    check_paths(outputs, input_paths(args))
    check_formats(args.out, PLAN_FORMATS, geo=geo, tiles=args.tiles)
    if args.report is not None and not geo:
        raise ValueError("--report: the coverage report needs a field read from a boundary file")
    if args.drones > 1 and args.png is not None:
        raise ValueError("--drones: a fleet plan is written by --out (.json, .html, missions)")
    if args.drones == 1 and args.separation is not None:
        raise ValueError("--separation needs --drones K with K >= 2")
    native = args.planner in planners.FLEET_PLANNERS  # fleet-mtsp, rl-fleet ...: fleets only
    if native and args.drones == 1:
        raise ValueError(f"--planner {args.planner} plans fleets: give --drones K with K >= 2")
    instance = load_instance(args)
    fld = instance.field
    t_field = time.perf_counter() - t_start
    spec = (
        bench.PlannerSpec.of(args.planner, args.planner)
        if native
        else bench.resolve_specs([args.planner])[0]
    )
    if args.param:
        spec = bench.PlannerSpec.of(
            spec.label,
            spec.name,
            {**dict(spec.params), **dict(args.param)},
            setting="custom",
            note=spec.note,
        )
    if args.drones > 1:
        return run_fleet_plan(args, instance, spec, t_field)
    planner = build_planner(spec, "--param")
    out = sys.stdout
    print_field(instance, args, t_field, out)
    result, mission, report = plan_field(planner, fld, args)
    tour = tuple(int(c) for c in result.tour)
    print(
        f"planner: {spec.label} params {json.dumps(result.info.get('params', {}), default=str)}",
        file=out,
    )
    record: dict[str, Any] = {
        "field": fld.to_ascii(),
        "name": instance.name,
        "rows": fld.rows,
        "cols": fld.cols,
        "start": fld.start,
        "planner": spec.label,
        "planner_name": spec.name,
        "params": bench.json_safe(result.info.get("params", {})),
        "seed": args.seed,
        "feasible": bool(result.info.get("feasible", False)) and bool(tour),
        "tour": list(tour),
        "wall_time_s": result.wall_time_s,
        "solver_time_s": result.solver_time_s,
    }
    score = score_tour(fld, tour)
    valid = score.valid
    record.update(
        valid=valid,
        flight_time_s=score.flight_time_s if valid else None,
        problems=list(score.problems),
    )
    if tour and len(tour) <= 200:
        print(f"tour: {' '.join(map(str, tour))}", file=out)
    if tour or valid:
        print(f"flight time: {score.flight_time_s:.3f} s (score_tour); valid: {valid}", file=out)
    else:
        print("no feasible tour found", file=out)
    for problem in score.problems:
        print(f"  problem: {problem}", file=out)
    if valid and (args.reference if geo else not args.no_reference):
        record.update(_reference(instance, score.flight_time_s, out))
    elif valid and geo:
        print("gap: no reference (pass --reference to solve one)", file=out)
    print(f"time: wall {result.wall_time_s:.3f} s, solver {result.solver_time_s:.3f} s", file=out)
    if report is not None:
        print(report.summary(), file=out)
        record["coverage"] = report.to_dict()
        refuse_left_out(report, args)
    if geo:
        print(f"total: {time.perf_counter() - t_start:.1f} s (file -> mission)", file=out)
    if not valid:
        print("agri-spray plan: no valid tour; nothing written", file=sys.stderr)
        return EXIT_NO_TOUR
    _write_outputs(args, fld, tour, mission, report, record, geo, out)
    return 0


def _write_outputs(
    args: argparse.Namespace,
    fld: Field,
    tour: tuple[int, ...],
    mission: tuple[Any, ...] | None,
    report: CoverageReport | None,
    record: dict[str, Any],
    geo: bool,
    out: Any,
) -> None:
    """Write every ``--out``, ``--report`` and ``--png`` of a valid tour, all or none of them."""

    def write_mission_to(tmp: Path) -> None:
        write_mission(
            fld, tour, tmp, altitude_m=args.altitude, firmware=args.firmware, mission=mission
        )

    def draw_to(tmp: Path) -> None:
        title = f"{record['planner']}: {record.get('flight_time_s') or 0:.1f} s"
        (plot_geo if geo else plot_tour)(fld, tour, tmp, title=title)

    jobs: list[OutputJob] = []
    for path in args.out:
        suffix = path.suffix.lower()
        if suffix in MISSION_SUFFIXES:
            what = f" ({args.firmware} mission)"
            jobs.append(OutputJob(path, path.suffix, write_mission_to, what))
        elif suffix == PAGE_SUFFIX:
            title = f"{record['name'] or fld.name or args.field}: {record['planner']}"
            view = mission_view(fld, tour, title=title, tiles=args.tiles, report=report)
            jobs.append(OutputJob(path, path.suffix, text_writer(view.html), " (mission view)"))
        else:
            jobs.append(OutputJob(path, path.suffix, json_writer(record)))
    if args.report is not None and report is not None:
        doc = {"field": record["name"], "planner": record["planner"], "seed": args.seed,
               "tour_flight_time_s": record.get("flight_time_s"), **report.to_dict()}  # fmt: skip
        jobs.append(OutputJob(args.report, args.report.suffix, json_writer(doc)))
    if args.png is not None:
        jobs.append(OutputJob(args.png, ".png", draw_to))
    write_outputs(jobs, out)


def _reference(instance: Any, flight_time_s: float, out: Any) -> dict[str, Any]:
    """The gap to a reference tour (or to the MST bound above ``REFERENCE_MAX_TARGETS``)."""
    fld = instance.field
    if fld.n_targets > REFERENCE_MAX_TARGETS:
        bound = lower_bound_s(fld)
        above = _gap_pct(flight_time_s, bound)
        print(
            f"gap: reference skipped ({fld.n_targets} targets > {REFERENCE_MAX_TARGETS}); "
            + ("n/a" if above is None else f"{above:+.2f}%")
            + f" above the MST bound {bound:.1f} s",
            file=out,
        )
        return {"lower_bound_s": bound}
    ref = bench.compute_reference(instance, exact_time_limit_s=10.0)
    gap = _gap_pct(flight_time_s, ref.reference_s)
    proof = "proven optimum" if ref.proven else "best known"
    shown = "n/a" if gap is None else f"{gap:+.2f}%"
    print(f"gap: {shown} vs {ref.reference_s:.3f} s ({ref.reference}, {proof})", file=out)
    return {
        "reference_s": ref.reference_s,
        "reference": ref.reference,
        "reference_proven": ref.proven,
        "gap_pct": gap,
    }


def _gap_pct(flight_time_s: float, reference_s: float) -> float | None:
    """The gap in percent; 0 for a field with nothing to fly, None where it has no meaning."""
    if reference_s > 0:
        return 100.0 * (flight_time_s - reference_s) / reference_s
    return 0.0 if flight_time_s == reference_s else None
