"""``agri-spray bench --suite qubo``: the general-QUBO suite that guards the engine.

The options of ``agri-spray bench`` keep their meaning where they have one here:
``--instances`` takes families (``qaplib``, ``maxcut``, ``dense``) and/or instance names,
``--planners`` the solvers (``engine``, ``dwave-sa``, ``openjij``), ``--seeds`` the engine's
seeds (the comparison samplers run once, with the first), ``--time-limit`` the engine's budget
per run (the others' sweeps are sized to fill the same time), ``--set engine.KEY=VALUE`` an
engine setting (``engine.num_sweeps=N``: a work budget, the same answer on every machine).
Rows go to ``<results>/<run>/rows.jsonl`` as they finish (a rerun resumes), then ``rows.csv``,
``summary.json``, ``table.md`` and ``qubo_suite.png``, also after Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from typing import Any

from planners.bench.qubo_report import row_line, suite_table
from planners.bench.qubo_suite import (
    FAMILIES,
    SOLVERS,
    resolve_instances,
    rewrite_outputs,
    run_qubo_suite,
)
from planners.cli.errors import EXIT_INTERRUPTED, CliError, given_flags

__all__ = ["QUICK_INSTANCES", "run_qubo_command"]

#: ``--quick``: one instance of each family, small enough for a minute with seed 0 at 1 s.
QUICK_INSTANCES = ("had12", "loops-torus-800-a0.3-s3", "wishart-200-a1-s2")
#: The extra each solver needs (the QAPLIB family goes through Amplify).
_NEEDS = {"dwave-sa": ("dwave.samplers", "qubo"), "openjij": ("openjij", "bench")}


def _engine_settings(overrides: list[tuple[str, str, Any]]) -> tuple[int | None, dict[str, Any]]:
    """``--set engine.KEY=VALUE`` as (num_sweeps, the other engine settings)."""
    kw: dict[str, Any] = {}
    for target, key, value in overrides:
        if target != "engine":
            raise CliError(f"--set {target}.{key}: --suite qubo takes engine settings only")
        kw[key] = value
    sweeps = kw.pop("num_sweeps", None)
    return sweeps, kw


def _check_extras(qaplib: bool, solvers: list[str]) -> None:
    for solver in solvers:
        if solver not in SOLVERS:
            raise CliError(f"unknown solver {solver!r}; choose from {', '.join(SOLVERS)}")
        module, extra = _NEEDS.get(solver, ("", ""))
        if module and importlib.util.find_spec(module.split(".")[0]) is None:
            raise CliError(f"{solver} needs the {extra} extra (pip install 'agrispray[{extra}]')")
    if qaplib and "engine" in solvers and importlib.util.find_spec("amplify") is None:
        raise CliError("the qaplib family needs amplify (pip install 'agrispray[qubo]')")


def run_qubo_command(args: argparse.Namespace) -> int:
    """Run ``agri-spray bench --suite qubo`` with parsed ``args``; the exit status."""
    refused = given_flags(args)
    if refused:
        raise CliError(f"--suite qubo runs one solver at a time in this process: drop {refused}")
    quick = bool(args.quick)
    run_dir = args.results / (args.run_name or ("qubo_quick" if quick else "qubo_suite"))
    out = sys.stdout
    if args.figures_only:
        redrawn = rewrite_outputs(run_dir)
        print(suite_table(redrawn.summary), file=out)
        print(f"wrote: {run_dir}/rows.csv, summary.json, table.md, qubo_suite.png", file=out)
        return 0
    tokens = list(args.instances or [])
    families = [t for t in tokens if t in FAMILIES] or list(FAMILIES)
    names = [t for t in tokens if t not in FAMILIES] or None
    solvers = list(args.planners or SOLVERS)
    seeds = list(args.seeds or ((0,) if quick else (0, 1, 2)))
    limit = args.time_limit or (1.0 if quick else 2.0)
    num_sweeps, engine_kw = _engine_settings(args.set)
    instances = resolve_instances(families, instance_names=names)
    if quick and names is None:
        instances = [i for i in instances if i.name in QUICK_INSTANCES]
        names = [i.name for i in instances]
    _check_extras(any(i.family == "qaplib" for i in instances), solvers)
    if "qaplib" in families and not any(i.family == "qaplib" for i in instances) and not names:
        print("note: the shared QAPLIB data set is absent: qaplib left out", file=out)
    budget = f"{num_sweeps} sweeps" if num_sweeps is not None else f"{limit:g} s"
    n_engine = len(seeds) if "engine" in solvers else 0
    n_other = len([s for s in solvers if s != "engine"])
    est = len(instances) * (n_engine * (limit + 0.3) + n_other * (limit * 1.2 + 0.5))
    print(f"agri-spray bench --suite qubo: run -> {run_dir}", file=out)
    print(
        f"{len(instances)} instances ({', '.join(dict.fromkeys(i.family for i in instances))}); "
        f"solvers {', '.join(solvers)}; engine seeds {', '.join(map(str, seeds))} at {budget}; "
        f"{os.cpu_count()} CPU cores; estimate ~{est / 60:.1f} min (a wall-clock budget)",
        file=out,
        flush=True,
    )
    if args.dry_run:
        for inst in instances:
            print(f"  {inst.family:>7} {inst.name:<26} n={inst.n}  {inst.how_known}", file=out)
        return 0

    def progress(row: dict[str, Any]) -> None:
        print(row_line(row), file=out, flush=True)

    result = run_qubo_suite(
        run_dir,
        families,
        seeds,
        None if num_sweeps is not None else limit,
        num_sweeps=num_sweeps,
        solvers=solvers,
        instance_names=names,
        progress=None if args.no_progress else progress,
        engine_kw=engine_kw,
    )
    print("\n" + suite_table(result.summary), file=out)
    print(
        f"wrote: {run_dir}/rows.jsonl, rows.csv, summary.json, table.md, qubo_suite.png", file=out
    )
    if result.interrupted:
        raise CliError("interrupted; rerun the same command to resume", EXIT_INTERRUPTED)
    return 0
