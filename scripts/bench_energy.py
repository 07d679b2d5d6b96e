"""Planning for energy (issue 21.4): each mission planner with objective="energy" against "time".

A thin wrapper of :mod:`planners.bench.energy` (the fields, the rows, the table and the figure;
``agri-spray bench --suite energy`` runs the same): every planner plans each field for time and
for energy at the same budget and seed, every tour re-scored by ``agri_gym.score_tour``. Rows go
to ``--out`` (CSV and JSON, rewritten after each row, so Ctrl-C keeps what is done and a rerun
with the same arguments resumes); the figure (``--figure``) is drawn from the same rows.

Usage::

    python scripts/bench_energy.py [--limit-s 8] [--planners greedy,lkh,sa,ga,qubo,pyvrp]
        [--fields all|0,1,2] [--out results/energy] [--figure docs/figures/energy_planning.png]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from planners.bench.energy import (
    DEFAULT_PLANNERS,
    FIELDS,
    bench_field,
    energy_cases,
    energy_table,
    progress_line,
    run_energy,
)

__all__ = ["FIELDS", "bench_field", "main"]


def _progress(count: int, total: int, row: dict[str, Any]) -> None:
    print(progress_line(count, total, row), flush=True)


def main() -> None:
    """Run the benchmark (resumable), print the table, write rows and the figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit-s", type=float, default=8.0)
    parser.add_argument("--planners", default=",".join(DEFAULT_PLANNERS))
    parser.add_argument("--fields", default="all")
    parser.add_argument("--out", type=Path, default=Path("results/energy"))
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cases = energy_cases(args.fields.split(","))
    names = [p for p in args.planners.split(",") if p]
    run = run_energy(args.out, cases, names, args.limit_s, progress=_progress, figure=args.figure)
    if run.interrupted:
        print("interrupted: the rows so far are saved; rerun to resume", flush=True)
    print(energy_table(list(run.rows)))


if __name__ == "__main__":
    main()
