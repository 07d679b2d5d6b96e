"""The energy benchmark (issue 21.4): each mission planner with objective="energy" against "time".

Fields: seeded realistic fields (:func:`agri_gym.generators.realistic_field`, 11 m cells, the
T40 preset: 40 L, 1,409.94 Wh, stop-and-turn at 7 m/s) of 2-20 ha with doses chosen so the
missions need 3-15 sorties, some bound by the tank, some by the battery. Every planner plans
each field twice at the same budget and seed, ``objective="time"`` and ``objective="energy"``;
PyVRP planned for time is the reference. Every tour is re-scored by ``agri_gym.score_tour``
(energy, sorties, flight and mission time) and kept in its row (``tour``: the cells, space
separated), so a row can be re-scored from the CSV. Rows go to ``rows.csv`` and ``rows.json``
in the run folder, rewritten after each row, so Ctrl-C keeps what is done and a rerun with the
same arguments resumes; ``table.md`` and the figure are drawn from the same rows.

Run by ``agri-spray bench --suite energy`` and ``scripts/bench_energy.py``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.files import atomic_output, atomic_write_text
from agri_gym.generators import realistic_field
from planners.ga import SCALE_PARAMS

__all__ = [
    "COLUMNS",
    "DEFAULT_PLANNERS",
    "FIELDS",
    "OBJECTIVES",
    "EnergyCase",
    "EnergyRun",
    "bench_field",
    "energy_cases",
    "energy_figure",
    "energy_row",
    "energy_table",
    "load_rows",
    "make_planner",
    "progress_line",
    "run_energy",
]

#: (rows, cols, dose L/ha, seed): 2-20 ha at 11 m cells; low doses make the battery bind.
FIELDS = (
    (15, 15, 80.0, 1),
    (20, 20, 60.0, 2),
    (28, 28, 6.0, 3),
    (28, 28, 100.0, 4),
    (32, 32, 8.0, 5),
    (36, 36, 40.0, 6),
    (40, 40, 10.0, 7),
    (44, 44, 25.0, 8),
)
#: The default line-up: the heuristics, the default planner (qubo) and the PyVRP reference.
DEFAULT_PLANNERS = ("greedy", "lkh", "sa", "ga", "qubo", "pyvrp")
#: Each planner plans each field under both.
OBJECTIVES = ("time", "energy")
#: The seed of every plan.
SEED = 0
COLUMNS = (
    "field",
    "ha",
    "targets",
    "dose_l_ha",
    "litres",
    "tank_sorties",
    "planner",
    "objective",
    "limit_s",
    "valid",
    "energy_wh",
    "sorties",
    "max_sortie_wh",
    "flight_s",
    "mission_s",
    "wall_s",
    "energy_path",
    "tour",
)
#: The field each planner plans once per objective before its first row (not recorded): the
#: first call's compiles stay out of the rows' wall times and the measured build rates.
WARM_UP = (8, 8, 40.0, 0)


@dataclass(frozen=True)
class EnergyCase:
    """One benchmark field.

    Attributes:
        index: its place in :data:`FIELDS`.
        rows: grid rows.
        cols: grid columns.
        dose_l_ha: the dose everywhere, litres per hectare.
        seed: the seed of the realistic field.
    """

    index: int
    rows: int
    cols: int
    dose_l_ha: float
    seed: int

    @property
    def name(self) -> str:
        """``f<index>-<rows>x<cols>-<dose>L``, the field column of the rows."""
        return f"f{self.index}-{self.rows}x{self.cols}-{self.dose_l_ha:g}L"

    def field(self) -> Field:
        """The field (rebuilt the same from the seed every time)."""
        return bench_field(self.rows, self.cols, self.dose_l_ha, self.seed)


def bench_field(rows: int, cols: int, dose: float, seed: int) -> Field:
    """One benchmark field: a seeded realistic field with the T40 and one dose."""
    base = realistic_field(np.random.default_rng(seed), rows, cols, cell_width_m=11.0)
    return base.with_drone(DroneSpec.preset("t40")).with_dose(dose)


def energy_cases(tokens: Sequence[str] | None = None) -> list[EnergyCase]:
    """The cases named by ``tokens`` (an index ``2`` or a name prefix ``f2``; ``None``: all).

    Raises:
        ValueError: a token that names no field (the message lists them).
    """
    every = [EnergyCase(k, *spec) for k, spec in enumerate(FIELDS)]
    if not tokens or list(tokens) == ["all"]:
        return every
    out: list[EnergyCase] = []
    for token in tokens:
        text = str(token).strip()
        key = text[1:] if text[:1] == "f" else text
        picked = [c for c in every if text == c.name or key.split("-")[0] == str(c.index)]
        if not picked:
            names = ", ".join(c.name for c in every)
            raise ValueError(f"no energy field {text!r}; the fields: {names} (or 0-7)")
        out += [c for c in picked if c not in out]
    return out


def make_planner(name: str, objective: str) -> planners.Planner:
    """The planner as the benchmark runs it (the long-tour GA settings for ``ga``)."""
    extra = SCALE_PARAMS if name == "ga" else {}
    return planners.make(name, objective=objective, **extra)


def energy_row(
    case: EnergyCase, fld: Field, planner: str, objective: str, limit_s: float
) -> dict[str, Any]:
    """Plan ``fld`` with ``planner`` for ``objective``, re-scored: a row of :data:`COLUMNS`."""
    litres = float(fld.target_dose_l.sum())
    ha = fld.n_targets * fld.cell_width_m**2 / 1e4
    t0 = time.perf_counter()
    result = make_planner(planner, objective).plan(fld, seed=SEED, time_limit_s=limit_s)
    wall = time.perf_counter() - t0
    score = score_tour(fld, result.tour) if result.tour else None
    ok = bool(score is not None and score.valid)
    energies = score.sortie_energy_wh if score is not None else ()
    return {
        "field": case.name,
        "ha": round(ha, 2),
        "targets": fld.n_targets,
        "dose_l_ha": case.dose_l_ha,
        "litres": round(litres, 2),
        "tank_sorties": math.ceil(litres / float(fld.drone.tank_l or math.inf)),
        "planner": planner,
        "objective": objective,
        "limit_s": limit_s,
        "valid": ok,
        "energy_wh": round(float(score.energy_wh or 0.0), 3) if ok and score else None,
        "sorties": len(energies) if ok else None,
        "max_sortie_wh": round(max(energies), 2) if ok and energies else None,
        "flight_s": round(score.flight_time_s, 1) if ok and score else None,
        "mission_s": round(score.mission_time_s, 1) if ok and score else None,
        "wall_s": round(wall, 2),
        "energy_path": _energy_path(result.info) if objective == "energy" else "",
        "tour": " ".join(str(int(c)) for c in result.tour),
    }


def _energy_path(info: Mapping[str, Any]) -> str:
    """What the energy objective ran: the exact solver's path, or the planner's and the wrapper's.

    The planner's own mission names its energy model where it has one (ga's energy sweep, qubo's
    energy sortie model or sweep); the wrapper's re-split follows.
    """
    if "energy_path" in info:
        return str(info["energy_path"])
    own = ""
    if "kept" in info:
        own = f"ga kept its {info['kept']}; "
    elif info.get("mission_objective") == "energy" or info.get("sweep_objective") == "energy":
        own = "energy model; "
    polish = info.get("energy_polish")
    if isinstance(polish, dict):
        resplit = f"re-split {polish.get('resplit')}, {polish.get('reversals')} reversals"
        return f"{own}wrapper: {resplit}"
    return f"{own}wrapper"


def _save(out: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "rows.csv", buf.getvalue())
    atomic_write_text(out / "rows.json", json.dumps(rows, indent=1))


def load_rows(out: Path) -> list[dict[str, Any]]:
    """The rows of a run folder so far (none when it has no ``rows.json``)."""
    path = Path(out) / "rows.json"
    if not path.exists():
        return []
    rows = json.loads(path.read_text())
    if not isinstance(rows, list):
        raise ValueError(f"{path}: not a list of rows")
    return rows


def _key(row: dict[str, Any]) -> tuple[str, str, str, float | None]:
    limit = row.get("limit_s")
    return row["field"], row["planner"], row["objective"], None if limit is None else float(limit)


def progress_line(count: int, total: int, row: dict[str, Any]) -> str:
    """One finished row as the progress line of the CLI and the script."""
    return (
        f"[{count}/{total}] {row['field']} {row['planner']:8s} {row['objective']:6s} "
        f"valid={row['valid']} Wh={row['energy_wh']} sorties={row['sorties']} "
        f"wall={row['wall_s']}s"
    )


def energy_table(rows: list[dict[str, Any]]) -> str:
    """The Markdown table: per field and planner, Wh for time and energy and the saving."""
    by = {(r["field"], r["planner"], r["objective"]): r for r in rows}
    ref = {r["field"]: r for r in rows if r["planner"] == "pyvrp" and r["objective"] == "time"}
    lines = [
        "| field | ha | L | sorties (tank) | planner | Wh time | Wh energy | saving | "
        "vs PyVRP-time | sorties t/e | flight s t/e |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (fname, planner, objective), r in by.items():
        if objective != "energy":
            continue
        t = by.get((fname, planner, "time"))
        if t is None or not r["valid"] or not t["valid"]:
            lines.append(
                f"| {fname} | {r['ha']} | {r['litres']} | | {planner} | invalid | | | | | |"
            )
            continue
        saving = 100.0 * (1.0 - r["energy_wh"] / t["energy_wh"])
        base = ref.get(fname)
        vs = (
            f"{100.0 * (1.0 - r['energy_wh'] / base['energy_wh']):+.1f}%"
            if base and base["valid"]
            else ""
        )
        lines.append(
            f"| {fname} | {r['ha']} | {r['litres']:.0f} | {r['tank_sorties']} | {planner} | "
            f"{t['energy_wh']:.0f} | {r['energy_wh']:.0f} | {saving:+.1f}% | {vs} | "
            f"{t['sorties']}/{r['sorties']} | {t['flight_s']:.0f}/{r['flight_s']:.0f} |"
        )
    return "\n".join(lines)


def energy_figure(rows: list[dict[str, Any]], path: Path) -> None:
    """Bars: the energy objective's saving against the time objective, per field and planner."""
    import matplotlib  # only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # only the figure needs it

    by = {(r["field"], r["planner"], r["objective"]): r for r in rows if r["valid"]}
    fields = sorted({r["field"] for r in rows}, key=[r["field"] for r in rows].index)
    names = sorted({r["planner"] for r in rows}, key=[r["planner"] for r in rows].index)
    fig, ax = plt.subplots(figsize=(10, 4))
    width = 0.8 / max(len(names), 1)
    for k, name in enumerate(names):
        saving = []
        for f in fields:
            t, e = by.get((f, name, "time")), by.get((f, name, "energy"))
            saving.append(100 * (1 - e["energy_wh"] / t["energy_wh"]) if t and e else np.nan)
        ax.bar(np.arange(len(fields)) + k * width, saving, width, label=name)
    ax.axhline(2.0, color="k", linestyle=":", linewidth=1, label="2 % goal")
    ax.set_xticks(np.arange(len(fields)) + 0.4 - width / 2, fields, rotation=20, fontsize=8)
    ax.set_ylabel('energy saved by objective="energy" (%)')
    ax.legend(fontsize=8, ncol=3)
    fig.tight_layout()
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


@dataclass(frozen=True)
class EnergyRun:
    """What :func:`run_energy` did.

    Attributes:
        rows: every row of the run folder (the resumed ones first).
        n_new: rows planned by this call.
        n_resumed: rows found done and skipped.
        interrupted: whether Ctrl-C stopped it (the rows so far are saved).
    """

    rows: tuple[dict[str, Any], ...]
    n_new: int
    n_resumed: int
    interrupted: bool


def run_energy(
    out: Path,
    cases: Sequence[EnergyCase],
    planner_names: Sequence[str],
    limit_s: float,
    *,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    figure: Path | None = None,
    warm_up: bool = True,
) -> EnergyRun:
    """Run cases x planners x :data:`OBJECTIVES` into ``out`` (resumable), then table and figure.

    Args:
        out: the run folder (``rows.csv``, ``rows.json``, ``table.md``; created if absent).
        cases: the fields (:func:`energy_cases`).
        planner_names: names for :func:`planners.make`.
        limit_s: every plan's ``time_limit_s``.
        progress: called after each new row with (its number, the total, the row).
        figure: where the figure goes (``None``: not drawn).
        warm_up: plan :data:`WARM_UP` with each planner before its first new row.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = load_rows(out)
    done = {_key(r) for r in rows}
    total = len(cases) * len(planner_names) * len(OBJECTIVES)
    count = new = resumed = 0
    interrupted = False
    warmed: set[str] = set()
    try:
        for case in cases:
            fld: Field | None = None
            for name in planner_names:
                for objective in OBJECTIVES:
                    count += 1
                    if (case.name, name, objective, float(limit_s)) in done:
                        resumed += 1
                        continue
                    fld = case.field() if fld is None else fld
                    if warm_up and name not in warmed:
                        warmed.add(name)
                        small = bench_field(*WARM_UP)
                        for obj in OBJECTIVES:
                            make_planner(name, obj).plan(small, seed=SEED, time_limit_s=1.0)
                    row = energy_row(case, fld, name, objective, limit_s)
                    rows.append(row)
                    new += 1
                    _save(out, rows)
                    if progress is not None:
                        progress(count, total, row)
    except KeyboardInterrupt:
        interrupted = True
    if rows:
        atomic_write_text(out / "table.md", energy_table(rows) + "\n")
        if figure is not None:
            energy_figure(rows, figure)
    return EnergyRun(tuple(rows), new, resumed, interrupted)
