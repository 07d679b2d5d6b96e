"""``agri-spray bench``: instances x planners x seeds -> rows, tables and figures."""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from planners import bench
from planners.bench import figures
from planners.cli.energy_command import run_energy_command
from planners.cli.errors import EXIT_INTERRUPTED, CliError
from planners.cli.params import build_planner
from planners.cli.qubo_command import run_qubo_command

__all__ = ["run_bench_command"]


# -------------------------------------------------------------------------------- bench
def _fmt_duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def _estimate(specs: Sequence[Any], instances: Sequence[Any], seeds: Sequence[int]) -> float:

    per_seed = sum(bench.estimate_seconds(s, i.field) for s in specs for i in instances)
    return per_seed * len(seeds)


def run_bench_command(args: argparse.Namespace) -> int:
    """Run ``agri-spray bench`` with parsed ``args``; the exit status."""
    if getattr(args, "suite", "fields") == "qubo":
        return run_qubo_command(args)
    if getattr(args, "suite", "fields") == "energy":
        return run_energy_command(args)
    quick = bool(args.quick)
    specs = bench.override_params(bench.resolve_specs(args.planners, quick=quick), args.set)
    for spec in specs:
        if spec.setting == "custom":
            # a typo in --set should stop the run now, not fill the file with error rows
            build_planner(spec, "--set", qualified=True)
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
        raise CliError(f"{exc}; rerun the same command to resume", EXIT_INTERRUPTED) from None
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

    readme = args.readme or (bench.REPO_ROOT / "README.md")
    figures.update_readme(readme, run_dir)
    print(
        f"updated {readme} (the summary table), {readme.parent / 'docs/bench.md'} (every table) "
        f"and {readme.parent / 'docs/figures'}",
        file=out,
    )
