"""``agri-spray bench --suite energy``: each mission planner for energy against for time (issue 21).

The options of ``agri-spray bench`` keep their meaning where they have one here:
``--instances`` takes the energy fields (``0``-``7`` or ``f0``-``f7``, default all),
``--planners`` registry names (default :data:`planners.bench.energy.DEFAULT_PLANNERS`),
``--time-limit`` every plan's budget (default 8 s), ``--run-name`` the results folder (default
``energy``). Every planner plans each field with ``objective="time"`` and ``"energy"`` at seed 0;
rows go to ``<results>/<run>/rows.csv`` and ``rows.json`` as they finish (a rerun resumes), then
``table.md`` and ``energy_planning.png``, also after Ctrl-C. ``--dry-run`` lists the cases.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import planners
from planners.bench.energy import (
    DEFAULT_PLANNERS,
    OBJECTIVES,
    energy_cases,
    energy_figure,
    energy_table,
    load_rows,
    progress_line,
    run_energy,
)
from planners.cli.errors import EXIT_INTERRUPTED, CliError, given_flags

__all__ = ["DEFAULT_LIMIT_S", "FIGURE", "run_energy_command"]

#: Every plan's budget when ``--time-limit`` is not given (the documented run's).
DEFAULT_LIMIT_S = 8.0
#: The figure's file name in the run folder.
FIGURE = "energy_planning.png"


def run_energy_command(args: argparse.Namespace) -> int:
    """Run ``agri-spray bench --suite energy`` with parsed ``args``; the exit status."""
    refused = given_flags(
        args, (("--seeds", args.seeds), ("--set", args.set), ("--quick", args.quick))
    )
    if refused:
        raise CliError(
            f"--suite energy plans one planner at a time at seed 0 with its registry settings: "
            f"drop {', '.join(refused)}"
        )
    run_dir = args.results / (args.run_name or "energy")
    out = sys.stdout
    if args.figures_only:
        rows = load_rows(run_dir)
        if not rows:
            raise CliError(f"{run_dir} has no rows.json to draw from")
        energy_figure(rows, run_dir / FIGURE)
        print(energy_table(rows), file=out)
        print(f"wrote: {run_dir / FIGURE}", file=out)
        return 0
    try:
        cases = energy_cases(args.instances)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    names = list(args.planners or DEFAULT_PLANNERS)
    known = planners.available()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise CliError(f"unknown planner {unknown[0]!r}; available: {', '.join(known)}")
    limit = args.time_limit or DEFAULT_LIMIT_S
    n = len(cases) * len(names) * len(OBJECTIVES)
    print(f"agri-spray bench --suite energy: run -> {run_dir}", file=out)
    print(
        f"{len(cases)} fields x {len(names)} planners ({', '.join(names)}) x objectives "
        f"{'/'.join(OBJECTIVES)} = {n} plans at {limit:g} s, seed 0; estimate ~"
        f"{n * limit * 1.1 / 60:.1f} min (a wall-clock budget, plus first-call compiles)",
        file=out,
        flush=True,
    )
    if args.dry_run:
        for case in cases:
            for name in names:
                for objective in OBJECTIVES:
                    print(f"  {case.name:<16} {name:<10} {objective}", file=out)
        return 0

    def progress(count: int, total: int, row: dict[str, Any]) -> None:
        print(progress_line(count, total, row), file=out, flush=True)

    result = run_energy(
        run_dir,
        cases,
        names,
        limit,
        progress=None if args.no_progress else progress,
        figure=run_dir / FIGURE,
    )
    print(f"{result.n_new} new rows, {result.n_resumed} resumed", file=out)
    print(energy_table(list(result.rows)), file=out)
    print(f"wrote: {run_dir}/rows.csv, rows.json, table.md, {FIGURE}", file=out)
    if result.interrupted:
        raise CliError("interrupted; rerun the same command to resume", EXIT_INTERRUPTED)
    return 0
