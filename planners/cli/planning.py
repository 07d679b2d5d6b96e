"""What ``agri-spray plan`` and ``agri-spray compare`` share: the field, one planner's run on it.

* :func:`load_instance`: the field a ``--field`` token names (a drawn or generated field, or a
  boundary file read with the geo options);
* :func:`plan_field`: one planner's tour, and for a boundary file its mission and coverage
  report (re-planned while a sortie runs over the battery);
* :func:`print_field`: what is being planned, printed before the planning starts.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from agri_gym.drone import DroneSpec
from agri_gym.field import Field
from agri_gym.geo import build_mission, read_field
from agri_gym.geo.coverage import CoverageReport, mission_coverage
from agri_gym.tour import score_tour
from planners import bench
from planners.cli.parser import GEO_MOTION, GEO_TIME_LIMIT_S

__all__ = [
    "ASCII_MAX_CELLS",
    "GEO_SUFFIXES",
    "MAX_REPLANS",
    "is_geo_token",
    "load_instance",
    "mission_options",
    "plan_field",
    "planner_budget_s",
    "print_field",
    "refuse_left_out",
]

#: The suffixes of a boundary file (``--field``): read with :func:`agri_gym.geo.read_field`.
GEO_SUFFIXES = (".geojson", ".json", ".kml", ".gml", ".xml", ".wkt", ".gpkg", ".shp")
#: Re-plans with a tighter battery when the mission's own path (rings, spurs) runs a sortie over.
MAX_REPLANS = 3
#: A field of at most this many cells is printed as ASCII before it is planned.
ASCII_MAX_CELLS = 4000


def is_geo_token(token: str) -> bool:
    """Whether a ``--field`` value names a boundary file (by its suffix)."""
    return Path(token).suffix.lower() in GEO_SUFFIXES


def load_instance(args: argparse.Namespace) -> bench.Instance:
    """The field of ``args.field``: a boundary file read with the geo options, or a token.

    ``--motion`` sets the drone's motion model (a boundary file's default: ``GEO_MOTION``; a
    drawn or generated field keeps its own unless it is given).

    Raises:
        ValueError: the field cannot be read or made (the message says why).
    """
    if not is_geo_token(args.field):
        instance = bench.field_from_token(args.field)
        return bench.with_motion([instance], [args.motion])[0] if args.motion else instance
    cell = args.cell_width if args.cell_width is not None else (args.swath or 5.0)
    fld = read_field(
        args.field,
        cell,
        angle=args.angle,
        swath_m=args.swath,
        holes=args.holes,
        no_spray=args.no_spray,
        no_fly=args.no_fly,
        buffer_m=args.buffer,
        margin_m=args.margin,
        headland_passes=args.headland_passes,
        start=args.start,
        allow_unreachable=args.allow_unreachable,
        feature=args.feature,
        crs=args.crs,
        drone=DroneSpec(motion=args.motion or GEO_MOTION),
    )
    return bench.Instance(fld.name, "custom", fld)


def planner_budget_s(args: argparse.Namespace) -> float | None:
    """The planner's budget: ``--time-limit``, else ``GEO_TIME_LIMIT_S`` for a boundary file."""
    if args.time_limit is None and is_geo_token(args.field):
        return GEO_TIME_LIMIT_S
    return args.time_limit  # type: ignore[no-any-return]


def mission_options(args: argparse.Namespace) -> dict[str, Any]:
    """``build_mission``'s settings from the ``plan`` arguments (altitude, firmware, servo)."""
    return {
        "altitude_m": args.altitude,
        "firmware": args.firmware,
        "servo_channel": args.servo_channel,
        "servo_pwm_on": args.servo_pwm_on,
        "servo_pwm_off": args.servo_pwm_off,
    }


def plan_field(
    planner: Any, fld: Field, args: argparse.Namespace
) -> tuple[Any, tuple[Any, ...] | None, CoverageReport | None]:
    """One planner's result on ``fld``, and for a boundary file the mission and its report.

    A drawn or generated field is planned once (no mission: ``None, None``). For a boundary
    file the mission is built and its coverage report computed; the planners time sorties on
    the grid while the mission adds the headland rings, the spurs and the hops, so a sortie
    can come out longer: each re-plan shrinks the battery the planner sees by the overshoot (at
    most ``MAX_REPLANS`` times); the mission is checked against the real one. An invalid tour
    has no mission.
    """
    time_limit = planner_budget_s(args)
    if not is_geo_token(args.field):
        return planner.plan(fld, seed=args.seed, time_limit_s=time_limit), None, None
    drone = fld.drone
    seen = fld
    attempt = 0
    while True:
        result = planner.plan(seen, seed=args.seed, time_limit_s=time_limit)
        tour = tuple(int(c) for c in result.tour)
        if not tour or not score_tour(fld, tour).valid:
            return result, None, None
        mission = build_mission(fld, tour, **mission_options(args))
        report = mission_coverage(fld, mission[0], mission[2].left_out)
        over = max(report.sortie_time_s, default=0.0)
        if drone.battery_s is None or over <= drone.battery_s or attempt >= MAX_REPLANS:
            return result, mission, report
        attempt += 1
        battery = float(seen.drone.battery_s or drone.battery_s) * drone.battery_s / over
        try:
            seen = fld.with_drone(dataclasses.replace(drone, battery_s=battery))
        except ValueError:  # so tight that some target is out of reach: keep this mission
            return result, mission, report


def refuse_left_out(report: CoverageReport | None, args: argparse.Namespace) -> None:
    """Refuse a mission that leaves parts of the field out, unless ``--allow-unreachable``.

    Raises:
        ValueError: parts cannot be flown and ``--allow-unreachable`` was not given.
    """
    if report is not None and report.left_out and not args.allow_unreachable:
        raise ValueError(
            f"{len(report.left_out)} part(s) of the field cannot be flown (see the lines "
            "above); nothing written; pass --allow-unreachable to write the mission anyway"
        )


def print_field(
    instance: bench.Instance, args: argparse.Namespace, t_field: float, out: Any
) -> None:
    """The field being planned (its grid for a boundary file, its drawing if small), flushed."""
    fld = instance.field
    print(
        f"field: {instance.name or args.field} ({fld.rows}x{fld.cols}, {fld.n_targets} "
        f"targets, start {fld.start})",
        file=out,
    )
    if is_geo_token(args.field):
        _print_grid(fld, t_field, out)
    if fld.n_cells <= ASCII_MAX_CELLS:
        print(fld.to_ascii(), file=out)
    out.flush()  # what is being planned shows before the planning starts


def _print_grid(fld: Field, t_field: float, out: Any) -> None:
    stats = getattr(fld.georef, "stats", {})
    print(
        f"grid: {fld.cell_width_m:g} m cells at {stats['angle_deg']:.1f} deg in {stats['crs']}; "
        f"sprayable {stats['sprayable_area_m2'] / 1e4:.3f} ha of "
        f"{stats['polygon_area_m2'] / 1e4:.3f} ha; swath {stats['swath_m']:g} m, "
        f"{stats['headland_passes']} headland pass(es); "
        f"read + grid {t_field:.1f} s",
        file=out,
    )
    for part in stats.get("left_out", ()):
        print(
            f"left out (--allow-unreachable): {part['area_m2']:.0f} m^2 around "
            f"(lon {part['lon']:.6f}, lat {part['lat']:.6f}): cut off by no-fly zones",
            file=out,
        )
