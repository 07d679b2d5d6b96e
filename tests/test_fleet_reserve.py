"""Launch times reserved sortie by sortie: conflict-free by construction, by hand and at random."""

from __future__ import annotations

import time

import numpy as np
import pytest

from agri_gym import DroneSpec, Field
from agri_gym.fleet import FleetSpec, score_fleet, sortie_tracks
from agri_gym.generators import realistic_field
from planners.fleet.reserve import reserve_plan
from planners.fleet.schedule import stagger_plan
from planners.fleet.split import minmax_split


def _order(field: Field) -> list[int]:
    return [field.start, *(int(c) for c in field.targets if c != field.start)]


def _corridor() -> Field:
    # one row of ten 5 m cells, the station at the west end; two cells a sortie
    return Field.rectangle(1, 10).with_drone(DroneSpec(tank_l=0.1))


def test_a_sortie_that_would_meet_one_in_flight_waits_on_the_ground() -> None:
    field = _corridor()  # paper model, 5 m/s, the check's step 0.1 s
    s = field.start
    far = (s, 9, s)  # out 45 m along the row and back: 18 s
    near = (s, 1, s, 2, 3, s, 4, 5, s, 6, 7, s, 8, s)  # the first sortie: 5 m out and back
    got = reserve_plan(field, [far, near], FleetSpec(2))
    # drone 2 flies behind drone 1 at the same speed: 10 m apart (plus the 1e-6 m clearance)
    # only once drone 1 has flown 10 m, 2.0 s, so 2.1 s on the 0.1 s grid; drone 1 is down at
    # 18 s, long before drone 2's second sortie (refilled at 2.1 + 2 + 90 s)
    assert got.start_s == pytest.approx((0.0, 2.1))
    assert got.launches_s[1][1:] == pytest.approx((94.1, 190.1, 290.1, 394.1))
    assert got.score.valid and got.score.conflicts == ()
    # the first sortie's hold is its drone's start time; the scorer holds none after it
    assert got.held_s == pytest.approx(2.1) and got.score.holds_s == pytest.approx((0.0, 0.0))
    # the proof is the scorer's own, with the launch times
    again = score_fleet(field, [far, near], fleet=FleetSpec(2), start_s=got.start_s,
                        launches_s=got.launches_s)  # fmt: skip
    assert again == got.score
    # at 2.0 s it would be exactly 10 m behind: the scorer (< 10 m) lets it pass, the reservation
    # keeps its clearance
    blind = score_fleet(field, [far, near], fleet=FleetSpec(2), start_s=[0.0, 0.0])
    assert blind.conflicts


def test_the_tracks_are_what_the_scorer_samples() -> None:
    field = Field.rectangle(3, 4).with_drone(DroneSpec(motion="stop-and-turn", tank_l=0.2))
    s = field.start
    tour = (s, 1, 2, 3, s, 7, 6, 5, 4, s, 8, 9, 10, 11, s)
    alone = score_fleet(field, [tour], fleet=FleetSpec(1))
    flights = alone.drones[0].sortie_times_s
    tracks = sortie_tracks(field, tour, flights, 0.25)
    assert [len(t) for t in tracks] == [int(f // 0.25) + 2 for f in flights]
    for track in tracks:  # from the station, back at the station one instant past the landing
        assert track[0] == pytest.approx(track[-1]) and len(track) > 2
    with pytest.raises(ValueError, match="2 flight times for 3 sorties"):
        sortie_tracks(field, tour, flights[:2], 0.25)
    with pytest.raises(ValueError, match="step_s"):
        sortie_tracks(field, tour, flights, 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("motion", ["paper", "stop-and-turn"])
def test_reserved_plans_are_conflict_free_on_random_fields(seed: int, motion: str) -> None:
    rng = np.random.default_rng(seed)
    side = int(rng.integers(6, 11))
    base = realistic_field(rng, side, side, cell_width_m=5.0)
    tank = float(base.target_dose_l.sum()) / float(rng.uniform(2.5, 6.0))
    field = base.with_drone(DroneSpec(motion=motion, tank_l=tank, turnaround_s=30.0))
    k = int(rng.integers(2, 5))
    tours = minmax_split(field, _order(field), k).tours
    got = reserve_plan(field, tours, FleetSpec(k), deadline=time.perf_counter() + 30)
    assert got.score.valid, got.score.problems[:3]
    assert got.score.conflicts == ()
    assert [len(row) for row in got.launches_s] == [len(d.sortie_times_s) for d in got.score.drones]
    # every launch is its sortie's take-off (at or after its drone is ready)
    for row, take_offs in zip(got.launches_s, got.score.takeoffs_s, strict=True):
        assert row == pytest.approx(take_offs)
    assert sum(got.score.holds_s) + sum(got.start_s) == pytest.approx(got.held_s)
    # no worse than the whole-drone stagger on the same tours, or not by much (it may hold a
    # sortie the stagger would have flown later as a whole)
    stag = stagger_plan(field, tours, FleetSpec(k), deadline=time.perf_counter() + 30)
    assert not stag.score.conflicts
    assert got.score.makespan_s <= stag.score.makespan_s * 1.05


def test_a_reservation_past_its_deadline_is_still_conflict_free() -> None:
    rng = np.random.default_rng(7)
    field = realistic_field(rng, 9, 9, cell_width_m=5.0).with_drone(DroneSpec(tank_l=0.6))
    tours = minmax_split(field, _order(field), 3).tours
    got = reserve_plan(field, tours, FleetSpec(3), deadline=time.perf_counter() - 1.0)
    assert got.score.valid and got.score.conflicts == ()
