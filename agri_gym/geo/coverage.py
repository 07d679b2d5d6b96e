"""The coverage report of a mission: what its spray-on segments wet, on the parcel's geometry.

Computed from the mission's own waypoints (lon/lat back into the field's grid metres, an
isometry of the parcel's UTM zone), not from the grid:

* **covered**: the union of the spray-on runs buffered by half the swath, intersected with the
  sprayable area; as m^2 and as a share of the sprayable area;
* **sprayed outside**: that union minus the sprayable area (over holes, zones, or outside the
  parcel), in m^2 and as a share of the sprayable area;
* **double-sprayed**: the area wetted more than once, counted with its multiplicity (the sum of
  every run's own wetted area minus the union), as a share of the sprayable area;
* **holes**: each parcel hole of at least ``HOLE_MIN_M2`` and the share of it wetted;
* the flight: time (the drone's motion model, at rest at every station visit; the mission time
  adds ``turnaround_s`` per refill), distance, spray-on and spray-off distance, sorties,
  refills, and the liquid used (spray-on length x swath x rate).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agri_gym.drone import DroneSpec
from agri_gym.field import Field
from agri_gym.geo.areas import areas_of, spray_rate_l_per_m
from agri_gym.geo.georef import georef_of
from agri_gym.geo.passes import FlightPath
from agri_gym.geo.waypoints import CMD, MissionItem
from agri_gym.motion import path_timing
from agri_gym.sorties import LIMIT_RTOL

__all__ = [
    "HOLE_MIN_M2",
    "CoverageReport",
    "fleet_coverage",
    "mission_coverage",
    "path_coverage",
    "path_flight_time_s",
    "path_of_mission",
    "wetted",
]

#: Holes at least this big are checked for wetting (smaller ones are pylon specks).
HOLE_MIN_M2 = 25.0
_STATION_M = 0.01


@dataclass(frozen=True)
class CoverageReport:
    """What a mission sprays and flies (see the module docstring).

    Attributes:
        sprayable_m2: the sprayable area.
        covered_m2: the sprayable area under the swath.
        covered_pct: ``covered_m2`` as a share of ``sprayable_m2``.
        outside_m2: area wetted outside the sprayable area.
        outside_pct: ``outside_m2`` as a share of ``sprayable_m2``.
        double_pct: area wetted more than once (with multiplicity), share of ``sprayable_m2``.
        holes: ``{"area_m2", "wetted_pct"}`` of each hole of at least ``HOLE_MIN_M2``.
        worst_hole_wetted_pct: the largest ``wetted_pct`` (0 without holes).
        flight_time_s: the time in the air.
        mission_time_s: ``flight_time_s`` plus ``turnaround_s`` per refill.
        distance_m: the flown length.
        spray_on_m: length flown with the sprayer on.
        spray_off_m: length flown with the sprayer off.
        sorties: station-to-station flights.
        refills: landings at the station for a refill (``sorties - 1``).
        liquid_l: litres sprayed.
        swath_m: the spray width the report was computed with.
        sortie_time_s: the flight time of each sortie.
        sortie_liquid_l: the litres each sortie sprays.
        problems: each sortie over the drone's tank or battery.
        left_out: parts of the field not flown and why (from gridding and the path).
    """

    sprayable_m2: float
    covered_m2: float
    covered_pct: float
    outside_m2: float
    outside_pct: float
    double_pct: float
    holes: tuple[dict[str, float], ...]
    worst_hole_wetted_pct: float
    flight_time_s: float
    mission_time_s: float
    distance_m: float
    spray_on_m: float
    spray_off_m: float
    sorties: int
    refills: int
    liquid_l: float
    swath_m: float
    sortie_time_s: tuple[float, ...] = ()
    sortie_liquid_l: tuple[float, ...] = ()
    problems: tuple[str, ...] = ()
    left_out: tuple[dict[str, Any], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The report as JSON-ready values."""
        out = asdict(self)
        out["holes"] = [dict(h) for h in self.holes]
        out["left_out"] = [dict(p) for p in self.left_out]
        return out

    def summary(self) -> str:
        """Three lines for a terminal."""
        lines = [
            f"coverage: {self.covered_pct:.2f}% of {self.sprayable_m2 / 1e4:.3f} ha sprayable; "
            f"sprayed outside {self.outside_m2:.1f} m^2 ({self.outside_pct:.2f}%); "
            f"double-sprayed {self.double_pct:.1f}%; worst hole wetted "
            f"{self.worst_hole_wetted_pct:.1f}%",
            f"flight: {self.flight_time_s:.0f} s in the air ({self.mission_time_s:.0f} s with "
            f"refills), {self.distance_m:.0f} m (spray on {self.spray_on_m:.0f} m, off "
            f"{self.spray_off_m:.0f} m), {self.sorties} sortie(s), {self.refills} refill(s), "
            f"{self.liquid_l:.1f} L",
        ]
        lines.extend(f"problem: {p}" for p in self.problems)
        for part in self.left_out:
            where = (
                f" around (lon {part['lon']:.6f}, lat {part['lat']:.6f})" if "lon" in part else ""
            )
            size = (
                f"{part['area_m2']:.0f} m^2" if "area_m2" in part else f"{part['length_m']:.0f} m"
            )
            lines.append(f"left out: {size}{where}: {part.get('reason', 'unreachable')}")
        return "\n".join(lines)


def _spray_runs(points: np.ndarray, spray: np.ndarray) -> list[np.ndarray]:
    """The maximal runs of consecutive spray-on segments, as vertex arrays."""
    on = np.concatenate([[False], spray.astype(bool), [False]])
    starts = np.flatnonzero(~on[:-1] & on[1:])
    ends = np.flatnonzero(on[:-1] & ~on[1:])
    return [points[s : e + 1] for s, e in zip(starts.tolist(), ends.tolist(), strict=True)]


def wetted(path: FlightPath, swath_m: float) -> tuple[Any, float]:
    """What a path's spray-on runs wet (a boom of ``swath_m``: flat ends, round turns).

    Returns the union, and the sum of every run's own wetted area (the union counted with
    multiplicity).
    """
    import shapely  # the geo extra: imported where a report is made

    runs = [r for r in _spray_runs(path.points, path.spray) if len(r) >= 2]
    if not runs:
        return shapely.Polygon(), 0.0
    each = shapely.buffer(
        np.asarray([shapely.LineString(r) for r in runs]),
        0.5 * swath_m,
        cap_style="flat",
        join_style="round",
    )
    return shapely.union_all(each), float(shapely.area(each).sum())


def path_flight_time_s(path: FlightPath, drone: DroneSpec) -> float:
    """The time in the air of a path under ``drone``'s motion, at rest at every landing."""
    return path_timing(path.points, drone, stop_at=path.stops).flight_time_s


def path_coverage(fld: Field, path: FlightPath) -> CoverageReport:
    """The report of a flown path in grid metres (see the module docstring)."""
    areas = areas_of(fld)
    wet, sum_each = wetted(path, areas.swath_m)
    sprayable = areas.sprayable
    total = float(sprayable.area)
    covered = float(wet.intersection(sprayable).area)
    outside = float(wet.difference(sprayable).area)
    double = max(sum_each - float(wet.area), 0.0)
    holes = tuple(
        {"area_m2": float(h.area), "wetted_pct": 100.0 * float(wet.intersection(h).area) / h.area}
        for h in areas.holes
        if h.area >= HOLE_MIN_M2
    )
    drone = fld.drone
    flight_time = path_flight_time_s(path, drone)
    sorties = path.n_sorties
    refills = max(sorties - 1, 0)
    length = path.segment_lengths_m
    on_m = float(length[path.spray].sum())
    stats_left = tuple(getattr(fld.georef, "stats", {}).get("left_out", ()))
    rate = spray_rate_l_per_m(fld, areas.swath_m)
    sortie_time, sortie_liquid = _per_sortie(path, drone, rate)
    problems = tuple(
        f"sortie {k + 1} sprays {litres:.2f} L, over the {drone.tank_l:g} L tank"
        for k, litres in enumerate(sortie_liquid)
        if drone.tank_l is not None and litres > drone.tank_l * (1 + LIMIT_RTOL)
    ) + tuple(
        f"sortie {k + 1} flies {t:.1f} s, over the {drone.battery_s:g} s battery"
        for k, t in enumerate(sortie_time)
        if drone.battery_s is not None and t > drone.battery_s * (1 + LIMIT_RTOL)
    )
    return CoverageReport(
        sprayable_m2=total,
        covered_m2=covered,
        covered_pct=100.0 * covered / total if total > 0 else 0.0,
        outside_m2=outside,
        outside_pct=100.0 * outside / total if total > 0 else 0.0,
        double_pct=100.0 * double / total if total > 0 else 0.0,
        holes=holes,
        worst_hole_wetted_pct=max((h["wetted_pct"] for h in holes), default=0.0),
        flight_time_s=flight_time,
        mission_time_s=flight_time + refills * drone.turnaround_s,
        distance_m=float(length.sum()),
        spray_on_m=on_m,
        spray_off_m=float(length.sum()) - on_m,
        sorties=sorties,
        refills=refills,
        liquid_l=on_m * rate,
        swath_m=areas.swath_m,
        sortie_time_s=sortie_time,
        sortie_liquid_l=sortie_liquid,
        problems=problems,
        left_out=(
            *({**p, "reason": "cut off from the start by no-fly zones"} for p in stats_left),
            *path.left_out,
        ),
    )


def _per_sortie(
    path: FlightPath, drone: DroneSpec, rate_l_per_m: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Each sortie's flight time (at rest at both ends) and litres sprayed."""
    times, litres = [], []
    length = path.segment_lengths_m
    for k in range(path.n_sorties):
        seg = np.flatnonzero(path.sortie == k)
        if seg.size == 0:
            continue
        pts = path.points[seg[0] : seg[-1] + 2]
        times.append(path_timing(pts, drone).flight_time_s)
        litres.append(float(length[seg][path.spray[seg]].sum()) * rate_l_per_m)
    return tuple(times), tuple(litres)


def path_of_mission(fld: Field, items: Sequence[MissionItem]) -> FlightPath:
    """The flown path a mission's items describe, in the field's grid metres.

    Spray state from the DO_SPRAYER / DO_SET_SERVO items (PWM above the midpoint of 800-2200
    is on), positions from the NAV items; with a tank or a battery, every pass through the
    station after the first is a landing.
    """
    ref = georef_of(fld)
    lat, lon, on_after = [], [], []
    state = False
    for item in items:
        if item.command == CMD["DO_SPRAYER"]:
            state = bool(item.params[0])
        elif item.command == CMD["DO_SET_SERVO"]:
            state = float(item.params[1] or 0.0) > 1500.0
        elif item.is_nav and item.command != CMD["NAV_TAKEOFF"]:
            lat.append(float(item.params[4] or 0.0))
            lon.append(float(item.params[5] or 0.0))
            on_after.append(state)
    if not lat:
        raise ValueError("the mission has no waypoints")
    x, y = ref.from_lonlat(np.asarray(lon), np.asarray(lat))
    points = np.stack([np.atleast_1d(x), np.atleast_1d(y)], axis=1).astype(float)
    # a segment sprays when the state set before its end waypoint is on
    spray = np.asarray(on_after[1:], dtype=bool)
    station = points[0]
    at_station = np.hypot(*(points - station).T) <= _STATION_M
    stops = np.zeros(len(points), dtype=bool)
    if fld.drone.limited:
        stops[1:] = at_station[1:]
    sortie = np.concatenate([[0], np.cumsum(stops[1:-1])]).astype(np.int64)
    if sortie.size != spray.size:
        sortie = np.zeros(spray.size, dtype=np.int64)
    return FlightPath(points, spray, sortie, stops)


def mission_coverage(
    fld: Field, items: Sequence[MissionItem], left_out: Sequence[dict[str, Any]] = ()
) -> CoverageReport:
    """The report of a mission (its items), computed from its own waypoints."""
    path = path_of_mission(fld, items)
    path = FlightPath(path.points, path.spray, path.sortie, path.stops, tuple(left_out))
    return path_coverage(fld, path)


def fleet_coverage(
    fld: Field, missions: Sequence[Sequence[MissionItem]], left_out: Sequence[dict[str, Any]] = ()
) -> CoverageReport:
    """The report of a fleet's missions (one item list per drone) flown as one field's cover.

    The drones' paths are joined at the station (every mission starts there) into one path:
    its coverage, double cover and holes are the fleet's; its times, distances, litres and
    sortie counts are the drones' sums (each drone's own report is :func:`mission_coverage`).

    Raises:
        ValueError: no mission, or a mission with no waypoints.
    """
    if len(missions) == 0:
        raise ValueError("fleet_coverage: no mission")
    points, spray, sortie, stops = [], [], [], []
    first = 0  # the joined path's sortie number of this drone's first sortie
    for d, items in enumerate(missions):
        path = path_of_mission(fld, items)
        points.append(path.points)
        stops.append(path.stops)
        if d == 0:
            spray.append(path.spray)
            sortie.append(path.sortie)
        else:
            # the join: from the last drone's station to this one's, no spray, in its first sortie
            spray.append(np.concatenate([[False], path.spray]))
            sortie.append(np.concatenate([[first], path.sortie + first]))
        first += int(path.sortie.max(initial=-1)) + 1
    joined = FlightPath(
        np.concatenate(points),
        np.concatenate(spray).astype(bool),
        np.concatenate(sortie).astype(np.int64),
        np.concatenate(stops).astype(bool),
        tuple(left_out),
    )
    return path_coverage(fld, joined)
