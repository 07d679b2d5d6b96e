"""``agri-spray plan --drones K``: one mission per drone, judged by score_fleet, written whole."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("shapely")
pytest.importorskip("xstatic.pkg.leaflet")

from browser import Browser, why_no_browser
from conftest import shared_data
from pymavlink import mavwp

from agri_gym import DroneSpec, Field, FleetSpec, score_fleet
from agri_gym.geo import read_field
from planners.cli import main

ART = "S.......\n.##.....\n........\n........\n"
PARCEL = ("nl-fi", "nl-081.geojson")  # 0.55 ha, 183 targets on 5 m cells


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        rc = int(exc.code or 0)
    out, err = capsys.readouterr()
    return rc, out, err


def _page_data(page: str) -> dict[str, Any]:
    block = re.search(
        r'<script type="application/geo\+json" id="mission-data">(.*?)</script>', page, re.S
    )
    assert block is not None
    return json.loads(block.group(1))  # type: ignore[no-any-return]


@pytest.fixture
def art(tmp_path: Path) -> Path:
    path = tmp_path / "field.txt"
    path.write_text(ART)
    return path


def test_two_drones_on_a_drawn_field(
    art: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan, page = tmp_path / "fleet.json", tmp_path / "fleet.html"
    rc, out, err = _run(["plan", "--field", str(art), "--planner", "greedy", "--seed", "0",
                         "--drones", "2", "--motion", "stop-and-turn", "--separation", "6",
                         "--out", str(plan), "--out", str(page)], capsys)  # fmt: skip
    assert rc == 0, err
    record = json.loads(plan.read_text())
    assert record["drones"] == 2 and len(record["tours"]) == 2
    fld = Field.from_ascii(ART, drone=DroneSpec(motion="stop-and-turn"))
    score = score_fleet(
        fld,
        record["tours"],
        fleet=FleetSpec(2, separation_m=6.0),
        start_s=record["start_s"],
        launches_s=record["launches_s"],
    )
    # the file holds what the scorer accepts, and the printed makespan is the scorer's
    assert score.valid and score.conflicts == (), score.problems
    assert f"makespan: {score.makespan_s:.1f} s (score_fleet)" in out
    assert record["makespan_s"] == pytest.approx(score.makespan_s, rel=1e-12)
    # every target once over the fleet
    flown = [c for tour in record["tours"] for c in tour[1:] if c != fld.start]
    assert sorted(flown) == sorted(int(t) for t in fld.targets if t != fld.start)
    data = _page_data(page.read_text())
    assert data["agrispray"]["drones"] == 2
    assert {f["properties"]["drone"] for f in data["features"] if "drone" in f["properties"]} == {
        0,
        1,
    }


@pytest.mark.parametrize("planner", ["fleet-mtsp", "rl-fleet"])
def test_a_fleet_planner_plans_from_the_command_line(
    planner: str, art: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if planner == "rl-fleet":
        pytest.importorskip("sb3_contrib")
    plan = tmp_path / "fleet.json"
    rc, _, err = _run(["plan", "--field", str(art), "--planner", planner, "--seed", "0",
                         "--drones", "2", "--motion", "stop-and-turn", "--time-limit", "3",
                         "--out", str(plan)], capsys)  # fmt: skip
    assert rc == 0, err
    record = json.loads(plan.read_text())
    assert record["planner"] == planner and len(record["tours"]) == 2
    fld = Field.from_ascii(ART, drone=DroneSpec(motion="stop-and-turn"))
    score = score_fleet(fld, record["tours"], fleet=FleetSpec(2), start_s=record["start_s"],
                        launches_s=record["launches_s"])  # fmt: skip
    assert score.valid and score.conflicts == (), score.problems
    assert record["makespan_s"] == pytest.approx(score.makespan_s, rel=1e-12)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--planner", "fleet-mtsp"], "--planner fleet-mtsp plans fleets: give --drones K"),
        (["--drones", "0"], "--drones"),
        (["--drones", "two"], "--drones"),
        (["--separation", "5"], "--separation needs --drones"),
        (["--drones", "2", "--png", "x.png"], "a fleet plan is written by --out"),
    ],
)
def test_bad_fleet_options_are_refused_before_planning(
    art: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    out_path = tmp_path / "fleet.json"
    planner = [] if "--planner" in extra else ["--planner", "greedy"]
    rc, _, err = _run(["plan", "--field", str(art), *planner,
                       "--out", str(out_path), *extra], capsys)  # fmt: skip
    assert rc == 2
    assert message in err and "Traceback" not in err
    assert not out_path.exists()


def test_a_parcel_flown_by_two_drones_gives_one_mission_each(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder, name = PARCEL
    parcel = shared_data("parcels") / folder / name
    base = tmp_path / "mission.waypoints"
    rc, out, err = _run(["plan", "--field", str(parcel), "--planner", "greedy", "--seed", "0",
                         "--time-limit", "3", "--drones", "2", "--out", str(base),
                         "--out", str(tmp_path / "fleet.json"),
                         "--report", str(tmp_path / "report.json")], capsys)  # fmt: skip
    assert rc == 0, err
    assert not base.exists()
    record = json.loads((tmp_path / "fleet.json").read_text())
    # the --report JSON: the fleet's summary, the union's coverage and each drone's
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["fleet"]["makespan_s"] == pytest.approx(record["makespan_s"])
    assert report["fleet"]["conflicts"] == 0 and len(report["fleet"]["per_drone"]) == 2
    assert [d["takeoffs_s"] for d in report["fleet"]["per_drone"]] == record["launches_s"]
    each = [d["covered_pct"] for d in report["drones_coverage"]]
    assert report["coverage"]["covered_pct"] > max(each) and max(each) < 90.0
    # the drones' swaths overlap at their borders: the union is less than the sum
    assert 95.0 <= report["coverage"]["covered_pct"] <= sum(each)
    assert report["coverage"]["sorties"] == sum(d["sorties"] for d in report["drones_coverage"])
    assert "fleet coverage:" in out
    fld = read_field(parcel, 5.0, drone=DroneSpec(motion="stop-and-turn"))
    score = score_fleet(
        fld,
        record["tours"],
        fleet=FleetSpec(2),
        start_s=record["start_s"],
        launches_s=record["launches_s"],
    )
    assert score.valid and not score.conflicts, score.problems
    for d in (1, 2):
        path = tmp_path / f"mission-{d}.waypoints"
        assert f"wrote {path} (drone {d}" in out
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(path)) > 10  # a real loader reads every drone's mission
    assert not [p for p in tmp_path.rglob(".*")]  # no temporary file left


@pytest.mark.browser
def test_the_fleet_page_opens_in_a_browser(
    art: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    reason = why_no_browser()
    if reason is not None:
        pytest.skip(f"no headless browser: {reason}")
    page_path = tmp_path / "fleet.html"
    rc, _, err = _run(["plan", "--field", str(art), "--planner", "greedy", "--seed", "0",
                       "--drones", "3", "--out", str(page_path)], capsys)  # fmt: skip
    assert rc == 0, err
    page = page_path.read_text()
    with Browser() as browser:
        load = browser.open(page_path, ids=("mission-stats",))
    assert load.ready, load.console
    assert all(u.startswith(("file:", "data:", "blob:")) for u in load.requests), load.requests
    assert load.overlay_paths == len(_page_data(page)["features"])
    stats = load.texts["mission-stats"] or ""
    assert "makespan" in stats and "drone 3" in stats and "covered" in stats
