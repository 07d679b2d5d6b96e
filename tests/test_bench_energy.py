"""``agri-spray bench --suite energy`` (issue 21.4): the smallest honest case end to end.

One field (f0: 2.1 ha, 186 T40 targets), one planner (greedy) for time and for energy at 1 s:
the CSV's rows are re-scored from their tours by ``score_tour``; a rerun resumes.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from agri_gym import score_tour
from planners.bench.energy import DEFAULT_PLANNERS, FIELDS, energy_cases
from planners.cli import main

SMALL = ["bench", "--suite", "energy", "--instances", "f0", "--planners", "greedy"]


def test_cli_suite_energy_rows_rescore_and_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [*SMALL, "--time-limit", "1", "--results", str(tmp_path), "--run-name", "e"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "[1/2]" in out and "[2/2]" in out and "| f0-15x15-80L |" in out
    run = tmp_path / "e"
    for name in ("rows.csv", "rows.json", "table.md", "energy_planning.png"):
        assert (run / name).stat().st_size > 0, name
    with (run / "rows.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["planner"], r["objective"]) for r in rows] == [
        ("greedy", "time"),
        ("greedy", "energy"),
    ]
    field = energy_cases(["f0"])[0].field()
    wh = {}
    for row in rows:
        score = score_tour(field, tuple(int(c) for c in row["tour"].split()))
        assert score.valid, score.problems
        assert row["valid"] == "True"
        assert float(row["energy_wh"]) == pytest.approx(score.energy_wh, abs=1e-3)
        assert int(row["sorties"]) == score.sorties
        wh[row["objective"]] = score.energy_wh
    assert wh["energy"] <= wh["time"] * (1 + 1e-9)
    # the same command resumes: nothing new runs
    assert main(args) == 0
    assert "0 new rows, 2 resumed" in capsys.readouterr().out
    # --figures-only draws the figure again from the rows
    (run / "energy_planning.png").unlink()
    assert main([*args, "--figures-only"]) == 0
    assert (run / "energy_planning.png").stat().st_size > 0


def test_cli_suite_energy_dry_run_lists_cases_and_refuses_what_it_ignores(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["bench", "--suite", "energy", "--dry-run", "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.count(" energy\n") == len(FIELDS) * len(DEFAULT_PLANNERS)
    assert "qubo" in out and "f7-44x44-25L" in out
    assert not (tmp_path / "energy").exists()
    assert main([*SMALL, "--seeds", "1", "--results", str(tmp_path)]) == 2
    assert "drop --seeds" in capsys.readouterr().err
    assert main(["bench", "--suite", "energy", "--instances", "f9", "--dry-run"]) == 2
    assert "no energy field 'f9'" in capsys.readouterr().err
    assert main([*SMALL[:-1], "nope", "--dry-run"]) == 2
    assert "unknown planner 'nope'" in capsys.readouterr().err
