"""The fleet scorer: one tour per drone, the shared station, separation, by hand."""

from __future__ import annotations

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.fleet import FleetSpec, score_fleet
from agri_gym.motion import path_positions


def test_one_drone_is_score_tour() -> None:
    field = Field.rectangle(6, 6).with_drone(DroneSpec(motion="stop-and-turn", tank_l=0.4))
    tour = planners.make("greedy").plan(field, seed=0).tour
    alone, fleet = score_tour(field, tour), score_fleet(field, [tour])
    assert fleet.valid and alone.valid
    assert fleet.makespan_s == pytest.approx(alone.mission_time_s, rel=1e-12)
    assert fleet.drones[0].flight_time_s == alone.flight_time_s
    assert fleet.conflicts == () and fleet.waits_s == (0.0,)


def _corridor() -> Field:
    # one row of ten 5 m cells, the station at the west end: drones fly east along it
    return Field.rectangle(1, 10).with_drone(DroneSpec(tank_l=0.1))


def test_the_station_refills_one_drone_at_a_time() -> None:
    field = _corridor()  # 0.0375 L a cell, a 0.1 L tank: two cells a sortie
    s = field.start
    fleet = FleetSpec(n_drones=2, separation_m=0.0)
    one = [s, 1, s, 3, 4, s, 5, 6, s]  # 10 m out and back first: 2 s at 5 m/s
    two = [s, 2, s, 7, 8, s, 9, s]  # 20 m first: 4 s
    turnaround = field.drone.turnaround_s
    apart = score_fleet(field, [one, two], fleet=fleet)
    assert apart.valid, apart.problems
    assert apart.landings_s[0][0] == pytest.approx(2.0)
    assert apart.landings_s[1][0] == pytest.approx(4.0)
    assert apart.takeoffs_s[0][1] == pytest.approx(2.0 + turnaround)
    # drone 2 lands at 4 s while drone 1 refills until 92 s: it waits 88 s
    assert apart.takeoffs_s[1][1] == pytest.approx(2.0 + 2 * turnaround)
    # and so on: drone 1 is back at 100 s, refilled 182-272 s; drone 2 back at 198 s
    assert apart.waits_s == pytest.approx((182.0 - 100.0, 88.0 + 272.0 - 198.0))
    # two slots: nobody waits
    wide = score_fleet(field, [one, two], fleet=FleetSpec(2, 0.0, station_slots=2))
    assert wide.waits_s == (0.0, 0.0) and wide.makespan_s < apart.makespan_s
    # the same cell in both tours, and cells no drone sprays: reported, not raised
    bad = score_fleet(field, [one, [s, 1, s]], fleet=fleet)
    assert any("both spray target cell 1" in p for p in bad.problems)
    assert any("no drone sprays" in p for p in bad.problems) and not bad.valid


def test_two_drones_on_the_same_line_conflict_unless_staggered() -> None:
    field = Field.rectangle(1, 10)
    s = field.start
    fleet = FleetSpec(n_drones=2, separation_m=10.0)
    east, west = [s, 1, 2, 3, 4], [s, 9, 8, 7, 6, 5]
    together = score_fleet(field, [east, west], fleet=fleet)
    (conflict,) = together.conflicts
    assert conflict.drones == (0, 1) and conflict.time_s == pytest.approx(0.0)
    assert conflict.distance_m < 1e-9 and not together.valid
    assert any("come within" in p for p in together.problems)
    # drone 2 leaves after drone 1 is 10 m away and flies the far cells: no conflict
    apart = score_fleet(field, [east, [s, 5, 6, 7, 8, 9]], fleet=fleet, start_s=[0.0, 2.5])
    assert apart.conflicts == (), apart.problems
    # drone 2 catches drone 1 up if it leaves too soon at the same speed: still 10 m behind
    assert apart.makespan_s == pytest.approx(2.5 + 9 * 5 / 5.0)


def test_a_launch_time_holds_a_sortie_on_the_ground() -> None:
    field = _corridor()  # paper model, 5 m/s, two cells a sortie, 0.1 s sampling step
    s = field.start
    far = [s, 9, s]  # 45 m out and back: 18 s in the air
    near = [s, 1, s, 2, 3, s, 4, 5, s, 6, 7, s, 8, s]  # the first sortie sprays the start too
    fleet = FleetSpec(n_drones=2, separation_m=10.0)
    # far takes off at 80 s and lands at 98 s; near is refilled at 92 s and flies 10 + 5 + 15 m
    # (6 s) into far's way home: they meet
    blind = score_fleet(field, [far, near], fleet=fleet, start_s=[80.0, 0.0])
    assert blind.takeoffs_s[1][1] == pytest.approx(92.0)
    assert any(92.0 <= c.time_s <= 98.0 for c in blind.conflicts), blind.problems
    # launched at 98.2 s instead (far is down): held 6.2 s, and clear
    held = score_fleet(field, [far, near], fleet=fleet, start_s=[80.0, 0.0],
                       launches_s=[[], [0.0, 98.2]])  # fmt: skip
    assert held.valid, held.problems
    assert held.takeoffs_s[1][1] == pytest.approx(98.2)
    assert held.holds_s == pytest.approx((0.0, 6.2)) and held.waits_s == blind.waits_s
    assert held.makespan_s == pytest.approx(blind.makespan_s + 6.2)
    # a launch time before the drone is refilled holds nothing
    early = score_fleet(field, [far, near], fleet=fleet, start_s=[80.0, 0.0],
                        launches_s=[[50.0], [0.0, 10.0]])  # fmt: skip
    assert early.takeoffs_s == blind.takeoffs_s and early.holds_s == (0.0, 0.0)
    with pytest.raises(ValueError, match="2 launch times for drone 1's 1 sorties"):
        score_fleet(field, [far, near], fleet=fleet, launches_s=[[0.0, 1.0], []])
    with pytest.raises(ValueError, match=r"launches_s\[1\]\[0\]"):
        score_fleet(field, [far, near], fleet=fleet, launches_s=[[], [-1.0]])
    with pytest.raises(ValueError, match="launches_s has 1 entries for 2 drones"):
        score_fleet(field, [far, near], fleet=fleet, launches_s=[[]])


def test_positions_follow_the_motion_model() -> None:
    drone = DroneSpec(motion="stop-and-turn")  # 5 m/s, 2.5 m/s^2
    pts = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 30.0]])
    at = path_positions(pts, drone, np.array([0.0, 1.0, 2.0, 4.0, 6.0, 7.0, 100.0]))
    # run 1 (20 m): 2 s accelerating to 5 m, 2 s at 5 m/s, 2 s braking; then run 2 (30 m)
    assert at[:5, 0] == pytest.approx([0.0, 1.25, 5.0, 15.0, 20.0])
    assert at[5] == pytest.approx([20.0, 1.25]) and at[6] == pytest.approx([20.0, 30.0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"n_drones": 0}, "n_drones"),
        ({"separation_m": -1.0}, "separation_m"),
        ({"station_slots": 0}, "station_slots"),
        ({"n_drones": 2.5}, "n_drones"),
    ],
)
def test_bad_fleet_is_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FleetSpec(**kwargs)


def test_not_one_tour_per_drone_is_a_value_error() -> None:
    field = Field.rectangle(2, 2)
    with pytest.raises(ValueError, match="3 tours for a fleet of 2"):
        score_fleet(field, [[0], [0], [0]], fleet=FleetSpec(n_drones=2))
    with pytest.raises(ValueError, match="start_s"):
        score_fleet(field, [[0, 1, 3, 2]], start_s=[-1.0])


@pytest.mark.parametrize(
    ("tours", "start_s", "says"),
    [(np.array(False), None, "tours must be"), ([[0, 1, 2]], np.array(3.0), "start_s must be")],
)
def test_score_fleet_refuses_zero_dimensional_arrays(tours: object, start_s: object, says: str):
    # the deep fuzz run's finding: iterating a 0-d array raised numpy's own TypeError
    with pytest.raises(ValueError, match=says):
        score_fleet(Field.rectangle(3, 3), tours, start_s=start_s)  # type: ignore[arg-type]


def test_score_fleet_reports_a_tour_that_does_not_start_at_the_station() -> None:
    # the deep fuzz run's finding: the separation check indexed sorties the schedule never had
    ring = Field.from_ascii("S..\n.#.\n...")
    score = score_fleet(ring, [[1, 0, 1, 2, 3, 5, 6, 7, 8], [0, 1, 2, 3, 5, 6, 7, 8]])
    assert not score.valid
    assert any("starts at cell 1" in p for p in score.problems)
