"""The Markdown tables of a benchmark run (mean and spread over seeds), from its rows only.

Nothing here runs a planner or scores a tour: every number comes from the rows the benchmark
wrote (themselves scored by :func:`agri_gym.score_tour`). A run folder holding rows of both
motion models (``--motion``) gets one set of tables per model.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "SUITES",
    "Cell",
    "aggregate",
    "instances_of",
    "make_table",
    "motion_of",
    "motions",
    "nums",
    "planner_order",
    "tour_times",
]

#: The suites the tables and figures know, with their headings, in table order.
SUITES: tuple[tuple[str, str], ...] = (
    ("paper", "paper rectangles"),
    ("irregular", "irregular fields"),
    ("scale", "scale suite (20x20 .. 100x100)"),
    ("missions", "missions (prescription maps; tank, battery, both; 90 s turnaround)"),
)

# Table and legend order; labels not listed follow alphabetically.
_ORDER = (
    "qubo",
    "qubo-paper",
    "qubo-ae",
    "qubo-paper-penalty",
    "sa",
    "sa-paper",
    "sa-quick",
    "ga",
    "ga-paper",
    "ga-quick",
    "ga-pygad",
    "rl",
    "rl-policy",
    "serpentine",
    "greedy",
    "exact",
    "lkh",
    "fast-tsp",
)


@dataclass(frozen=True)
class Cell:
    """One (instance, planner) over its seeds: counts, means and spreads of valid runs."""

    n_runs: int
    n_valid: int
    n_optimal: int
    n_errors: int
    flight_mean: float | None
    flight_std: float | None
    gap_mean: float | None
    gap_max: float | None
    solver_mean: float | None
    wall_mean: float | None
    peak_mb_mean: float | None = None
    added_mb_mean: float | None = None
    sorties_mean: float | None = None


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    std = statistics.stdev(values) if len(values) > 1 else 0.0
    return statistics.fmean(values), std


def nums(rows: Iterable[Mapping[str, Any]], key: str) -> list[float]:
    """The finite numbers under ``key`` (missing, None, NaN and booleans left out)."""
    out = []
    for r in rows:
        v = r.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def tour_times(rows: Iterable[Mapping[str, Any]]) -> list[float]:
    """The time each row is ranked by: its mission time (its flight time in older rows)."""
    return [t for r in rows for t in nums([r], "mission_time_s") or nums([r], "flight_time_s")]


def _cell(rows: Sequence[Mapping[str, Any]]) -> Cell:
    valid = [r for r in rows if r.get("valid")]
    flight_mean, flight_std = _mean_std(tour_times(valid))
    sorties = nums(valid, "sorties")
    gaps = nums(valid, "gap_pct")
    solver = nums(rows, "solver_time_s")
    wall = nums(rows, "wall_time_s")
    peak = nums(rows, "peak_rss_mb")
    added = [
        float(r["peak_rss_mb"]) - float(r["rss_before_mb"])
        for r in rows
        if nums([r], "peak_rss_mb") and nums([r], "rss_before_mb")
    ]
    return Cell(
        n_runs=len(rows),
        n_valid=len(valid),
        n_optimal=sum(1 for g in gaps if g <= 1e-6),
        n_errors=sum(1 for r in rows if r.get("error")),
        flight_mean=flight_mean,
        flight_std=flight_std,
        gap_mean=statistics.fmean(gaps) if gaps else None,
        gap_max=max(gaps) if gaps else None,
        solver_mean=statistics.fmean(solver) if solver else None,
        wall_mean=statistics.fmean(wall) if wall else None,
        peak_mb_mean=statistics.fmean(peak) if peak else None,
        added_mb_mean=statistics.fmean(added) if added else None,
        sorties_mean=statistics.fmean(sorties) if sorties else None,
    )


def planner_order(labels: Iterable[str]) -> list[str]:
    """Planner labels in the table's order (known ones first, then alphabetical)."""
    labels = set(labels)
    known = [p for p in _ORDER if p in labels]
    return known + sorted(labels - set(known))


def instances_of(rows: Sequence[Mapping[str, Any]], suite: str) -> list[Mapping[str, Any]]:
    """One representative row per instance of a suite, smallest field first."""
    seen: dict[str, Mapping[str, Any]] = {}
    for r in rows:
        if r.get("suite") == suite and r["instance"] not in seen:
            seen[r["instance"]] = r
    return sorted(
        seen.values(), key=lambda r: (r["n_targets"], r["rows"], r["cols"], r["instance"])
    )


def motion_of(row: Mapping[str, Any]) -> str:
    """A row's motion model (rows written before ``--motion`` existed flew the paper's)."""
    return str(row.get("motion") or "paper")


def motions(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """The motion models in the rows, ``paper`` first."""
    found = {motion_of(r) for r in rows}
    return sorted(found, key=lambda m: (m != "paper", m))


def aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], Cell]:
    """``(instance, planner) -> Cell`` over every row given (one motion model's rows)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["instance"], r["planner"]), []).append(r)
    return {k: _cell(v) for k, v in groups.items()}


# -------------------------------------------------------------------------------- table
def _f(value: float | None, fmt: str = ".1f") -> str:
    return "—" if value is None else format(value, fmt)


def _flight_cell(cell: Cell | None) -> str:
    if cell is None:
        return ""
    if cell.n_errors == cell.n_runs:
        return f"planner error ({cell.n_runs}/{cell.n_runs}, see below)"
    if cell.n_valid == 0:
        return f"no valid tour (0/{cell.n_runs})"
    text = f"{_f(cell.flight_mean)} ± {_f(cell.flight_std)}"
    if cell.gap_mean is not None:
        text += f" ({cell.gap_mean:+.1f}%)"
    if cell.sorties_mean is not None and cell.sorties_mean > 1:
        text += f", {cell.sorties_mean:.3g} sorties"
    if cell.n_valid < cell.n_runs:
        text += f" [{cell.n_valid}/{cell.n_runs} valid]"
    return text


def _time_cell(cell: Cell | None) -> str:
    if cell is None or cell.solver_mean is None:
        return ""
    return f"{cell.solver_mean:.3g}"


def _escape(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def make_table(
    rows: Sequence[Mapping[str, Any]],
    *,
    figure_prefix: str = "",
    figures: Sequence[tuple[str, str]] = (),
    summary_only: bool = False,
) -> str:
    """The Markdown tables of a run (mean ± std over seeds), with links to its figures.

    ``figures`` are ``(file name, title)`` pairs linked at the end, each prefixed with
    ``figure_prefix`` (``figures/`` in docs/bench.md). Rows of several motion models get one
    set of tables per model. ``summary_only``: the one summary table per model (the README's
    block), without the settings, the per-instance tables and the figures.
    """
    if not rows:
        return "_No benchmark rows yet._\n"
    seeds = sorted({int(r["seed"]) for r in rows})
    revs = sorted({str(r.get("git_rev", "")) for r in rows})
    runs = sorted({str(r.get("run", "")) for r in rows})
    found = motions(rows)
    lines = [
        "<!-- generated by `agri-spray bench` from rows.jsonl: do not edit by hand -->",
        f"Run `{', '.join(runs)}`: {len(rows)} rows, seeds {', '.join(map(str, seeds))}, "
        f"git {', '.join(revs)}, motion {', '.join(found)}. Flight times are re-scored by "
        "`agri_gym.score_tour`; gaps are against the reference named per instance "
        "(`exact`/`rectangle` are proven optima; `lkh`/`fast-tsp` best known unless they meet "
        "the MST lower bound, then proven). Settings marked `paper` are the paper's; `quick` "
        "rows are reduced to fit `--quick` (see notes).",
    ]
    for motion in found:
        mine = [r for r in rows if motion_of(r) == motion]
        if len(found) > 1:
            lines += ["", f"**Motion model: {motion}**"]
        lines += _motion_tables(mine, summary_only=summary_only)
    if figures and not summary_only:
        lines.append("")
        lines += [f"![{title}]({figure_prefix}{name})" for name, title in figures]
    return "\n".join(lines) + "\n"


def _motion_tables(rows: Sequence[Mapping[str, Any]], *, summary_only: bool = False) -> list[str]:
    """The summary, settings and per-suite tables of one motion model's rows."""
    cells = aggregate(rows)
    labels = planner_order({r["planner"] for r in rows})
    first = {label: next(r for r in rows if r["planner"] == label) for label in labels}
    suites = [s for s, _h in SUITES if instances_of(rows, s)] or ["paper", "irregular"]
    has_peak = bool(nums(rows, "peak_rss_mb"))
    lines = [
        "",
        "| planner | setting | valid runs | optimal runs | "
        + " | ".join(f"mean gap, {s}" for s in suites)
        + " | worst gap | mean solver s | mean wall s |"
        + (" max peak RSS MB |" if has_peak else ""),
        "|---|---|---|---|" + "---|" * len(suites) + "---|---|---|" + ("---|" if has_peak else ""),
    ]
    for label in labels:
        mine = [r for r in rows if r["planner"] == label]
        valid = [r for r in mine if r.get("valid")]
        gaps = {s: nums([r for r in valid if r.get("suite") == s], "gap_pct") for s in suites}
        all_gaps = nums(valid, "gap_pct")
        n_opt = sum(1 for g in all_gaps if g <= 1e-6)
        solver = nums(mine, "solver_time_s")
        wall = nums(mine, "wall_time_s")
        peak = nums(mine, "peak_rss_mb")

        def pct(values: list[float]) -> str:
            return f"{statistics.fmean(values):+.2f}%" if values else "—"

        lines.append(
            f"| {label} | {first[label].get('setting', '')} | {len(valid)}/{len(mine)} "
            f"| {n_opt}/{len(mine)} | "
            + " | ".join(pct(gaps[s]) for s in suites)
            + f" | {f'{max(all_gaps):+.2f}%' if all_gaps else '—'} "
            f"| {f'{statistics.fmean(solver):.3g}' if solver else '—'} "
            f"| {f'{statistics.fmean(wall):.3g}' if wall else '—'} |"
            + (f" {f'{max(peak):.0f}' if peak else '—'} |" if has_peak else "")
        )
    if summary_only:
        return lines
    lines += ["", "Planner settings (effective params as the planner reported them):", ""]
    for label in labels:
        row = first[label]
        params = row.get("params") or row.get("config", {}).get("params", {})
        # the share of a sampler's samples that were tours (SA, the QUBO engine) tells how
        # hard the penalty landscape was for it, which the best-of-run flight time hides
        fractions = [
            float(r["info"]["feasible_fraction"])
            for r in rows
            if r["planner"] == label
            and isinstance(r.get("info"), dict)
            and isinstance(r["info"].get("feasible_fraction"), (int, float))
        ]
        extra = (
            f"; mean feasible fraction of samples {statistics.fmean(fractions):.3f}"
            if fractions
            else ""
        )
        lines.append(
            f"- `{label}` ({row.get('setting', '')}): {_escape(str(row.get('note', '')))}; "
            f"params `{_escape(_compact(params))}`{extra}"
        )
    for suite, heading in SUITES:
        insts = instances_of(rows, suite)
        if not insts:
            continue
        suite_labels = [p for p in labels if any((i["instance"], p) in cells for i in insts)]
        head = "| field | targets | reference | " + " | ".join(suite_labels) + " |"
        rule = "|---|---|---|" + "---|" * len(suite_labels)
        lines += [
            "",
            f"{'Mission' if suite == 'missions' else 'Flight'} time (s) on the {heading}: "
            "mean ± std over seeds (mean gap to the reference)",
            "",
            head,
            rule,
        ]
        for inst in insts:
            proof = ", proven" if inst.get("reference_proven") else ""
            ref = f"{float(inst['reference_s']):.2f} ({inst['reference']}{proof})"
            vals = [_flight_cell(cells.get((inst["instance"], p))) for p in suite_labels]
            lines.append(
                f"| {inst['instance']} | {inst['n_targets']} | {ref} | " + " | ".join(vals) + " |"
            )
        lines += [
            "",
            f"Solver time (s) on the {heading}: mean over seeds",
            "",
            "| field | targets | " + " | ".join(suite_labels) + " |",
            "|---|---|" + "---|" * len(suite_labels),
        ]
        for inst in insts:
            vals = [_time_cell(cells.get((inst["instance"], p))) for p in suite_labels]
            lines.append(f"| {inst['instance']} | {inst['n_targets']} | " + " | ".join(vals) + " |")
        if suite == "scale" and has_peak:
            lines += [
                "",
                f"Peak RSS (MB) of the worker during plan() on the {heading} (in brackets: "
                "what the call added to the worker's resident size): mean over seeds",
                "",
                "| field | targets | " + " | ".join(suite_labels) + " |",
                "|---|---|" + "---|" * len(suite_labels),
            ]
            for inst in insts:
                vals = [_peak_cell(cells.get((inst["instance"], p))) for p in suite_labels]
                lines.append(
                    f"| {inst['instance']} | {inst['n_targets']} | " + " | ".join(vals) + " |"
                )
    errors: dict[tuple[str, str], int] = {}
    for r in rows:
        if r.get("error"):
            errors[(r["planner"], str(r["error"]))] = (
                errors.get((r["planner"], str(r["error"])), 0) + 1
            )
    if errors:
        lines += ["", "Planner errors (these rows have no tour; a rerun retries them):", ""]
        lines += [
            f"- `{label}`, {n} row(s): {_escape(msg)}" for (label, msg), n in sorted(errors.items())
        ]
    return lines


def _peak_cell(cell: Cell | None) -> str:
    if cell is None or cell.peak_mb_mean is None:
        return ""
    if cell.added_mb_mean is None:
        return f"{cell.peak_mb_mean:.0f}"
    return f"{cell.peak_mb_mean:.0f} (+{cell.added_mb_mean:.0f})"


def _compact(params: Any) -> str:
    return json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
