"""``agri-spray``: the benchmark (``bench``) and single-field planning (``plan``).

Examples::

    agri-spray bench --quick                 # a small honest subset, under 3 minutes
    agri-spray bench                         # the paper's settings on every instance
    agri-spray bench --executor ray          # the same rows as Ray tasks
    agri-spray plan --field 6x6 --planner qubo --out tour.json --png tour.png

Bad input (unknown planner or instance, a malformed size, an unwritable folder) prints one
clear line on stderr and exits with status 2; nothing half-written is left behind.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["build_parser", "main"]

EXIT_BAD_INPUT = 2
EXIT_NO_TOUR = 1
EXIT_INTERRUPTED = 130


class _Fail(Exception):
    """A user-facing error: printed on stderr, exit status attached."""

    def __init__(self, message: str, status: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.status = status


def _csv_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def _seeds(text: str) -> tuple[int, ...]:
    """``25,26`` or ``25-29`` (inclusive) or a mix: ``1,5-7``."""
    out: list[int] = []
    try:
        for part in _csv_list(text):
            if "-" in part:
                lo, hi = (int(p) for p in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"malformed seeds {text!r}: expected non-negative ints like '25,26' or '25-29'"
        ) from None
    if any(s < 0 for s in out):
        raise argparse.ArgumentTypeError(f"seeds must be non-negative, got {text!r}")
    return tuple(dict.fromkeys(out))


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _param(text: str) -> tuple[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw  # a bare word such as backend=local
    return key.strip(), value


def _override(text: str) -> tuple[str, str, Any]:
    target, sep, rest = text.partition(".")
    key, value = _param(rest) if sep else ("", None)
    if not sep or not target.strip() or not key:
        raise argparse.ArgumentTypeError(f"expected PLANNER.KEY=VALUE, got {text!r}")
    return target.strip(), key, value


def build_parser() -> argparse.ArgumentParser:
    """The ``agri-spray`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="agri-spray",
        description="UAV coverage-spraying path planning: benchmark and plan.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser(
        "bench",
        help="run instances x planners x seeds, write rows, figures and the table",
        description="Run the benchmark: every row is re-scored by agri_gym.score_tour and "
        "appended to <results>/<run>/rows.jsonl as it finishes; a rerun resumes.",
    )
    bench.add_argument(
        "--quick",
        action="store_true",
        help="small honest subset (paper sizes + 2 irregular fields, 2 seeds, SA with 100 "
        "reads, GA with 100 generations; labelled as such)",
    )
    bench.add_argument(
        "--planners",
        type=_csv_list,
        default=None,
        help="comma list of planner labels or registry names (default: the full line-up)",
    )
    bench.add_argument(
        "--instances",
        type=_csv_list,
        default=None,
        help="comma list: 'paper', 'irregular', a size like 6x6, a suite field name or an "
        "ASCII field file (default: paper + irregular; --quick: paper + 2 irregular)",
    )
    bench.add_argument(
        "--seeds",
        type=_seeds,
        default=None,
        help="e.g. '25,26' or '25-29' (default 25-29; --quick 25,26)",
    )
    bench.add_argument(
        "--run-name", default=None, help="results sub-folder (default 'quick' or 'paper')"
    )
    bench.add_argument(
        "--results", type=Path, default=Path("results"), help="results folder (default ./results)"
    )
    bench.add_argument(
        "--executor",
        choices=("process", "ray", "serial"),
        default="process",
        help="local process pool (default), Ray tasks, or in-process serial",
    )
    bench.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        help="parallel runs (default 1: timings are cleanest alone)",
    )
    bench.add_argument(
        "--address",
        default=None,
        help="Ray cluster address for --executor ray (default: a local Ray)",
    )
    bench.add_argument(
        "--motion",
        type=_csv_list,
        default=None,
        help="motion model(s) the fields are flown and scored under: paper (default: distance "
        "/ speed) or stop-and-turn, or both as 'paper,stop-and-turn' (each instance under each)",
    )
    bench.add_argument(
        "--time-limit",
        type=_positive_float,
        default=None,
        help="plan(time_limit_s=...) for every planner (default: each planner's own)",
    )
    bench.add_argument(
        "--reference-time-limit",
        type=_positive_float,
        default=30.0,
        help="seconds fast-tsp and lkh each get for the reference of an instance of more than "
        "150 targets (default 30)",
    )
    bench.add_argument(
        "--exact-time-limit",
        type=_positive_float,
        default=60.0,
        help="seconds the exact reference may take per instance (default 60)",
    )
    bench.add_argument(
        "--set",
        type=_override,
        action="append",
        default=[],
        metavar="PLANNER.KEY=VALUE",
        help="override a planner parameter, e.g. sa.num_reads=300 (repeatable; the planner is "
        "relabelled and flagged custom)",
    )
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench.add_argument(
        "--dry-run", action="store_true", help="print the plan and time estimate, run nothing"
    )
    bench.add_argument(
        "--figures-only",
        action="store_true",
        help="redraw figures and table from the existing rows, run nothing",
    )
    bench.add_argument(
        "--update-readme",
        action="store_true",
        help="rewrite README's bench-table block and copy figures to docs/figures",
    )
    bench.add_argument(
        "--readme",
        type=Path,
        default=None,
        help="README to update (default: the project's README.md)",
    )

    plan = sub.add_parser("plan", help="plan one field, print flight time, validity and gap")
    plan.add_argument(
        "--field",
        required=True,
        help="an ASCII field file, a size like 6x6, an irregular suite name, or a field "
        "boundary (.geojson/.json, .kml, .gml/.xml, .wkt, .gpkg, .shp; needs the geo extra)",
    )
    plan.add_argument("--planner", required=True, help="registry name or bench label")
    plan.add_argument("--seed", type=int, default=None)
    plan.add_argument("--time-limit", type=_positive_float, default=None)
    plan.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="planner constructor parameter (repeatable)",
    )
    plan.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write the tour as JSON here (.json), or, for a boundary file, the mission: "
        ".plan (QGroundControl), .waypoints (QGC WPL 110), .kml or .geojson",
    )
    plan.add_argument("--png", type=Path, default=None, help="draw the tour to this PNG")
    plan.add_argument(
        "--no-reference", action="store_true", help="skip the reference (no gap printed)"
    )
    geo = plan.add_argument_group("boundary files (--field FILE.geojson etc.)")
    geo.add_argument(
        "--cell-width", type=_positive_float, default=5.0, help="cell side in metres (default 5)"
    )
    geo.add_argument(
        "--angle",
        type=_angle,
        default="auto",
        help="grid direction: 'auto' (along the field) or degrees counterclockwise from east",
    )
    geo.add_argument(
        "--headland", type=_metres, default=0.0, help="inward headland, metres (default 0)"
    )
    geo.add_argument(
        "--rule", default="centre", help="target rule: 'centre' (default) or 'fraction:F'"
    )
    geo.add_argument(
        "--margin", type=_metres, default=1.0, help="no-fly safety margin, metres (default 1)"
    )
    geo.add_argument(
        "--no-fly", type=Path, default=None, help="a boundary file of extra no-fly zones"
    )
    geo.add_argument(
        "--feature",
        type=_feature,
        default=None,
        help="which feature of a file with several: an index or PROPERTY=VALUE",
    )
    geo.add_argument(
        "--crs", default=None, help="the file's CRS if not lon/lat: EPSG:xxxx or 'planar'"
    )
    geo.add_argument(
        "--altitude", type=_positive_float, default=3.0, help="flight altitude, m (default 3)"
    )
    geo.add_argument(
        "--firmware",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="spray commands: DO_SPRAYER (ardupilot, default) or DO_SET_SERVO (px4)",
    )
    geo.add_argument("--servo-channel", type=_positive_int, default=9, help="px4 spray servo")
    geo.add_argument("--servo-pwm-on", type=_positive_int, default=1900, help="px4 PWM on")
    geo.add_argument("--servo-pwm-off", type=_positive_int, default=1100, help="px4 PWM off")
    return parser


def _angle(text: str) -> float | str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected 'auto' or degrees, got {text!r}")
    return value


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number of metres, got {text!r}")
    return value


def _feature(text: str) -> int | dict[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep:
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a feature index or PROPERTY=VALUE, got {text!r}"
            ) from None
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return {key.strip(): value}


# -------------------------------------------------------------------------------- bench
def _fmt_duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _estimate(specs: Sequence[Any], instances: Sequence[Any], seeds: Sequence[int]) -> float:
    from planners.bench import estimate_seconds

    per_seed = sum(estimate_seconds(s, i.field) for s in specs for i in instances)
    return per_seed * len(seeds)


def _bench(args: argparse.Namespace) -> int:
    from planners import bench, figures

    quick = bool(args.quick)
    specs = bench.override_params(bench.resolve_specs(args.planners, quick=quick), args.set)
    for spec in specs:
        if spec.setting == "custom":
            # a typo in --set should stop the run now, not fill the file with error rows
            try:
                spec.build()
            except TypeError as exc:
                raise ValueError(f"--set for {spec.label}: {exc}") from None
    specs = bench.with_time_limit(specs, args.time_limit)
    instances = bench.resolve_instances(args.instances, quick=quick)
    if args.motion:
        instances = bench.with_motion(instances, args.motion)
    seeds = args.seeds or (bench.QUICK_SEEDS if quick else bench.DEFAULT_SEEDS)
    default_name = "scale" if args.instances == ["scale"] else "paper"
    run_name = args.run_name or ("quick" if quick else default_name)
    config = bench.BenchConfig(
        run_name=run_name,
        results_dir=args.results,
        specs=tuple(specs),
        instances=tuple(instances),
        seeds=tuple(seeds),
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
        exact_time_limit_s=args.exact_time_limit,
        reference_time_limit_s=args.reference_time_limit,
    )
    out = sys.stdout
    if args.figures_only:
        written = figures.write_outputs(config.run_dir)
        _report_files(written, out)
        if args.update_readme:
            _update_readme(args, config.run_dir, out)
        return 0

    print(f"agri-spray bench: run '{run_name}' -> {config.run_dir}", file=out)
    print(
        "planners (settings flagged: paper = the paper's, quick = reduced for --quick):", file=out
    )
    for s in specs:
        print(f"  {s.label:<20} [{s.setting}] {s.note}", file=out)
    motions = list(dict.fromkeys(i.motion for i in instances))
    print(
        f"instances: {', '.join(dict.fromkeys(i.name for i in instances))} "
        f"(motion: {', '.join(motions)})",
        file=out,
    )
    print(
        f"seeds: {', '.join(map(str, seeds))}; executor {args.executor}, {args.workers} worker(s) "
        f"on {os.cpu_count()} CPU cores",
        file=out,
    )
    if args.workers > 1:
        print(
            "note: parallel runs share the cores, so solver times (Fig. 3) are noisier and "
            "time-limited planners search less than alone",
            file=out,
        )
    n_tasks = len(specs) * len(instances) * len(seeds)
    this_est = _estimate(specs, instances, seeds) / args.workers
    full_specs = bench.default_specs(quick=False)
    full_inst = bench.resolve_instances(None, quick=False)
    full_est = _estimate(full_specs, full_inst, bench.DEFAULT_SEEDS)
    print(
        f"estimate: this run {n_tasks} runs, ~{_fmt_duration(this_est)}; the full "
        f"paper-settings run ({len(full_specs)} planners x {len(full_inst)} instances x "
        f"{len(bench.DEFAULT_SEEDS)} seeds) ~{_fmt_duration(full_est)} on 1 worker "
        "(rough, plus references)",
        file=out,
        flush=True,
    )
    if args.dry_run:
        return 0

    try:
        outcome = bench.run_bench(config)
    except bench.BenchInterrupted as exc:
        raise _Fail(f"{exc}; rerun the same command to resume", EXIT_INTERRUPTED) from None
    print(
        f"{outcome.n_new} new rows, {outcome.n_skipped} resumed, in "
        f"{_fmt_duration(outcome.wall_s)}",
        file=out,
    )
    written = figures.write_outputs(config.run_dir)
    table = (config.run_dir / "table.md").read_text()
    # the summary table of each motion model only: the per-instance tables are in table.md
    summary = re.sub(r"\n\nPlanner settings.*?(?=\n\n\*\*Motion model|\Z)", "", table, flags=re.S)
    print(summary, file=out)
    _report_files(
        [
            config.run_dir / "rows.jsonl",
            config.run_dir / "rows.csv",
            config.run_dir / "summary.json",
            *written,
        ],
        out,
    )
    if args.update_readme:
        _update_readme(args, config.run_dir, out)
    return 0


def _report_files(paths: Sequence[Path], out: Any) -> None:
    print("wrote: " + ", ".join(str(p) for p in paths), file=out)


def _update_readme(args: argparse.Namespace, run_dir: Path, out: Any) -> None:
    from planners import bench, figures

    readme = args.readme or (bench.REPO_ROOT / "README.md")
    figures.update_readme(readme, run_dir)
    print(f"updated {readme} (bench-table block) and {readme.parent / 'docs/figures'}", file=out)


# --------------------------------------------------------------------------------- plan
def _atomic_png(fld: Any, tour: Sequence[int], path: Path, title: str) -> Path:
    from agri_gym.render import plot_tour

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        plot_tour(fld, tour, tmp, title=title)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


GEO_SUFFIXES = (".geojson", ".json", ".kml", ".gml", ".xml", ".wkt", ".gpkg", ".shp")
MISSION_SUFFIXES = (".plan", ".waypoints", ".kml", ".geojson")
# Above this many targets `plan` skips the exact/LKH reference by default (they are built for
# benchmark sizes and would dominate the run) and prints the MST lower bound instead.
REFERENCE_MAX_TARGETS = 400
ASCII_MAX_CELLS = 4000


def _is_geo_token(token: str) -> bool:
    return Path(token).suffix.lower() in GEO_SUFFIXES


def _geo_instance(args: argparse.Namespace) -> Any:
    from agri_gym.geo import read_field
    from planners import bench

    fld = read_field(
        args.field,
        args.cell_width,
        angle=args.angle,
        headland_m=args.headland,
        rule=args.rule,
        no_fly=args.no_fly,
        feature=args.feature,
        crs=args.crs,
        margin_m=args.margin,
    )
    return bench.Instance(fld.name, "custom", fld)


def _plan(args: argparse.Namespace) -> int:
    from agri_gym.tour import score_tour
    from planners import bench

    t_start = time.perf_counter()
    geo = _is_geo_token(args.field)
    mission_out = args.out is not None and args.out.suffix.lower() in MISSION_SUFFIXES
    if mission_out and not geo:
        raise ValueError(
            f"--out {args.out}: a mission needs a field read from a boundary file "
            f"({', '.join(GEO_SUFFIXES)}); use --out FILE.json for the tour"
        )
    instance = _geo_instance(args) if geo else bench.field_from_token(args.field)
    fld = instance.field
    t_field = time.perf_counter() - t_start
    specs = bench.resolve_specs([args.planner])
    spec = specs[0]
    if args.param:
        spec = bench.PlannerSpec.of(
            spec.label,
            spec.name,
            {**dict(spec.params), **dict(args.param)},
            setting="custom",
            note=spec.note,
        )
    # check both output paths before the (possibly long) planning run
    for target in (args.out, args.png):
        if target is not None:
            bench.check_writable(target.parent if str(target.parent) else Path("."))
    planner = spec.build()
    result = planner.plan(fld, seed=args.seed, time_limit_s=args.time_limit)
    tour = tuple(int(c) for c in result.tour)
    out = sys.stdout
    print(
        f"field: {instance.name or args.field} ({fld.rows}x{fld.cols}, {fld.n_targets} "
        f"targets, start {fld.start})",
        file=out,
    )
    if geo:
        stats = getattr(fld.georef, "stats", {})
        print(
            f"grid: {fld.cell_width_m:g} m cells at {stats['angle_deg']:.1f} deg in "
            f"{stats['crs']}; targets {stats['target_area_m2'] / 1e4:.2f} ha of "
            f"{stats['polygon_area_m2'] / 1e4:.2f} ha; read + grid {t_field:.1f} s",
            file=out,
        )
        if stats.get("unreachable_targets"):
            print(
                f"note: {stats['unreachable_targets']} target cell(s) cut off from the start "
                "(a narrow neck or a separate part) were made no-fly",
                file=out,
            )
    if fld.n_cells <= ASCII_MAX_CELLS:
        print(fld.to_ascii(), file=out)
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
        "params": bench._json_safe(result.info.get("params", {})),
        "seed": args.seed,
        "feasible": bool(result.info.get("feasible", False)) and bool(tour),
        "tour": list(tour),
        "wall_time_s": result.wall_time_s,
        "solver_time_s": result.solver_time_s,
    }
    valid = False
    if tour:
        score = score_tour(fld, tour)
        valid = score.valid
        record.update(
            valid=valid,
            flight_time_s=score.flight_time_s if valid else None,
            problems=list(score.problems),
        )
        if len(tour) <= 200:
            print(f"tour: {' '.join(map(str, tour))}", file=out)
        print(f"flight time: {score.flight_time_s:.3f} s (score_tour); valid: {valid}", file=out)
        for problem in score.problems:
            print(f"  problem: {problem}", file=out)
    else:
        record.update(valid=False, flight_time_s=None, problems=["no tour"])
        print("no feasible tour found", file=out)
    big = fld.n_targets > REFERENCE_MAX_TARGETS
    if valid and not args.no_reference and big:
        from agri_gym.tour import lower_bound_s

        bound = lower_bound_s(fld)
        record.update(lower_bound_s=bound)
        print(
            f"gap: reference skipped ({fld.n_targets} targets > {REFERENCE_MAX_TARGETS}); "
            f"{100.0 * (score.flight_time_s - bound) / bound:+.2f}% above the MST bound "
            f"{bound:.1f} s",
            file=out,
        )
    if valid and not args.no_reference and not big:
        ref = bench.compute_reference(instance, exact_time_limit_s=10.0)
        gap = 100.0 * (score.flight_time_s - ref.reference_s) / ref.reference_s
        record.update(
            reference_s=ref.reference_s,
            reference=ref.reference,
            reference_proven=ref.proven,
            gap_pct=gap,
        )
        proof = "proven optimum" if ref.proven else "best known"
        print(f"gap: {gap:+.2f}% vs {ref.reference_s:.3f} s ({ref.reference}, {proof})", file=out)
    print(f"time: wall {result.wall_time_s:.3f} s, solver {result.solver_time_s:.3f} s", file=out)
    if args.out is not None and mission_out and valid:
        from agri_gym.geo import write_mission

        write_mission(
            fld,
            tour,
            args.out,
            altitude_m=args.altitude,
            firmware=args.firmware,
            servo_channel=args.servo_channel,
            servo_pwm_on=args.servo_pwm_on,
            servo_pwm_off=args.servo_pwm_off,
        )
        print(f"wrote {args.out} ({args.firmware} mission)", file=out)
    elif args.out is not None and not mission_out:
        bench.atomic_write_text(args.out, json.dumps(record, indent=2) + "\n")
        print(f"wrote {args.out}", file=out)
    if args.png is not None and tour:
        title = f"{spec.label}: {record.get('flight_time_s') or 0:.1f} s"
        if geo:
            from agri_gym.geo.draw import plot_geo

            plot_geo(fld, tour, args.png, title=title)
        else:
            _atomic_png(fld, tour, args.png, title)
        print(f"wrote {args.png}", file=out)
    if geo:
        print(f"total: {time.perf_counter() - t_start:.1f} s (file -> mission)", file=out)
    if not valid:
        print("agri-spray plan: no valid tour", file=sys.stderr)
        return EXIT_NO_TOUR
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``agri-spray`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "bench":
            return _bench(args)
        return _plan(args)
    except _Fail as exc:
        print(f"agri-spray {args.command}: {exc}", file=sys.stderr)
        return exc.status
    except ValueError as exc:
        print(f"agri-spray {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # stdout closed early (``| head``): not an error of ours; silence the flush at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        print(f"agri-spray {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"agri-spray {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
