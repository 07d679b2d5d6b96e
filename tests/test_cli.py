"""``agri-spray bench`` and ``agri-spray plan`` end to end, bad input included."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import sigint_as_from_a_terminal

from agri_gym import Field, score_tour
from planners import bench
from planners.cli import main

RING = "S..\n.#.\n...\n"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_plan_writes_tour_json_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json, png = tmp_path / "tour.json", tmp_path / "pics" / "tour.png"
    argv = ["plan", "--field", "3x3", "--planner", "serpentine"]
    argv += ["--out", str(out_json), "--png", str(png)]
    rc, _, err = _run(argv, capsys)  # an output's folder must exist: no folder is made
    assert rc == 2 and "the folder" in err and "does not exist" in err
    assert sorted(tmp_path.iterdir()) == []
    png.parent.mkdir()
    rc, out, _ = _run(argv, capsys)
    assert rc == 0
    assert "flight time: 8.000 s" in out and "valid: True" in out and "gap: +0.00%" in out
    record = json.loads(out_json.read_text())
    fld = Field.rectangle(3, 3)
    assert score_tour(fld, record["tour"]).flight_time_s == record["flight_time_s"] == 8.0
    assert record["valid"] is True and record["reference_proven"] is True
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert not [p for p in tmp_path.rglob(".*")]  # no temp files left


def test_plan_reads_an_ascii_field_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    art = tmp_path / "ring.txt"
    art.write_text(RING)
    rc, out, _ = _run(
        ["plan", "--field", str(art), "--planner", "greedy", "--out", str(tmp_path / "t.json")],
        capsys,
    )
    assert rc == 0
    record = json.loads((tmp_path / "t.json").read_text())
    fld = Field.from_ascii(RING)
    assert record["field"] == fld.to_ascii()
    assert score_tour(fld, record["tour"]).valid
    assert f"flight time: {score_tour(fld, record['tour']).flight_time_s:.3f} s" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["plan", "--field", "6x", "--planner", "greedy"], "malformed size '6x'"),
        (["plan", "--field", "3x3", "--planner", "nope"], "unknown planner 'nope'"),
        (["plan", "--field", "no-such-field", "--planner", "greedy"], "unknown instance"),
        (["bench", "--planners", "nope", "--dry-run"], "unknown planner 'nope'"),
        (["bench", "--instances", "6x", "--dry-run"], "malformed size '6x'"),
        (["bench", "--instances", "moon", "--dry-run"], "unknown instance 'moon'"),
        (["bench", "--planners", "sa", "--set", "sa.num_reads=0", "--dry-run"], "num_reads"),
        (["bench", "--planners", "sa", "--set", "sa.bogus=1", "--dry-run"], "bogus"),
    ],
)
def test_bad_input_exits_non_zero_with_a_message(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _out, err = _run(argv, capsys)
    assert rc == 2
    assert message in err
    assert "Traceback" not in err


def test_bad_field_file_is_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    art = tmp_path / "bad.txt"
    art.write_text("S.?\n...\n")
    rc, _, err = _run(["plan", "--field", str(art), "--planner", "greedy"], capsys)
    assert rc == 2 and "unknown character '?'" in err


def test_bad_numbers_are_argparse_errors(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (
        ["bench", "--seeds", "a,b"],
        ["bench", "--workers", "0"],
        ["plan", "--field", "3x3", "--planner", "greedy", "--time-limit", "-1"],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    assert "malformed seeds" in capsys.readouterr().err


def test_unwritable_results_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = _run(
        [
            "bench",
            "--planners",
            "greedy",
            "--instances",
            "3x3",
            "--seeds",
            "0",
            "--results",
            str(blocker),
            "--executor",
            "serial",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 2 and "cannot write to the results folder" in err
    assert blocker.read_text() == "x" and sorted(tmp_path.iterdir()) == [blocker]
    rc, _, err = _run(
        ["plan", "--field", "3x3", "--planner", "greedy", "--out", str(blocker / "t.json")], capsys
    )
    assert rc == 2 and "cannot write" in err


def test_bench_end_to_end_with_readme(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    art = tmp_path / "ring.txt"
    art.write_text(RING)
    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- bench-table:start -->\n<!-- bench-table:end -->\nbottom\n")
    (tmp_path / "docs").mkdir()
    bench_doc = tmp_path / "docs" / "bench.md"
    bench_doc.write_text("# b\n<!-- bench-results:start -->\n<!-- bench-results:end -->\n")
    argv = [
        "bench",
        "--planners",
        "serpentine,greedy",
        "--instances",
        f"3x3,{art}",
        "--seeds",
        "0,1",
        "--results",
        str(tmp_path / "res"),
        "--executor",
        "serial",
        "--no-progress",
        "--update-readme",
        "--readme",
        str(readme),
    ]
    rc, out, _ = _run(argv, capsys)
    assert rc == 0
    assert "estimate:" in out and "full paper-settings run" in out
    assert "8 new rows, 0 resumed" in out
    run_dir = tmp_path / "res" / "paper"
    rows = bench.read_rows(run_dir)
    assert len(rows) == 8 and {r["instance"] for r in rows} == {"3x3", "ring"}
    for name in ("rows.csv", "summary.json", "table.md", "fig2_flight_time.png"):
        assert (run_dir / name).is_file()
    assert "| serpentine |" in readme.read_text() and readme.read_text().endswith("bottom\n")
    assert "Flight time (s) on the" in bench_doc.read_text()
    assert (tmp_path / "docs" / "figures" / "fig2_flight_time.png").is_file()
    rc, out, _ = _run(argv, capsys)
    assert rc == 0 and "0 new rows, 8 resumed" in out


def test_ctrl_c_keeps_finished_rows_and_rerun_resumes(tmp_path: Path) -> None:
    # GA runs take a fraction of a second each: SIGINT lands mid-run with rows already written
    argv = [
        sys.executable,
        "-m",
        "planners.cli",
        "bench",
        "--planners",
        "ga-quick",
        "--instances",
        "3x3",
        "--seeds",
        "0-40",
        "--results",
        str(tmp_path),
        "--executor",
        "serial",
        "--no-progress",
    ]
    rows_path = tmp_path / "paper" / "rows.jsonl"
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=sigint_as_from_a_terminal,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if rows_path.exists() and len(rows_path.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "rerun the same command to resume" in err
    kept = [json.loads(line) for line in rows_path.read_text().splitlines()]
    assert 2 <= len(kept) < 41
    # resume only the finished part's seeds: nothing is re-run
    seeds = ",".join(str(r["seed"]) for r in kept)
    again = subprocess.run(
        [*argv[:-6], seeds, *argv[-5:]], capture_output=True, text=True, timeout=120
    )
    assert again.returncode == 0, again.stderr
    assert f"0 new rows, {len(kept)} resumed" in again.stdout


def test_bench_motion_option_runs_each_instance_under_each_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = _run(["bench", "--motion", "warp", "--dry-run"], capsys)
    assert rc == 2 and "unknown motion" in err and "Traceback" not in err
    argv = [
        "bench",
        "--planners",
        "greedy",
        "--instances",
        "3x3",
        "--seeds",
        "0",
        "--motion",
        "paper,stop-and-turn",
        "--time-limit",
        "2",
        "--results",
        str(tmp_path),
        "--run-name",
        "m",
        "--executor",
        "serial",
        "--no-progress",
    ]
    rc, out, _ = _run(argv, capsys)
    assert rc == 0 and "motion: paper, stop-and-turn" in out and "2 new rows" in out
    rows = bench.read_rows(tmp_path / "m")
    assert sorted(r["motion"] for r in rows) == ["paper", "stop-and-turn"]
    assert {r["config"]["time_limit_s"] for r in rows} == {2.0}
    assert "**Motion model: stop-and-turn**" in (tmp_path / "m" / "table.md").read_text()
