"""A fleet: K drones from one station, the makespan, and no two drones in the same air.

:func:`score_fleet` scores one tour per drone (each in :mod:`agri_gym.sorties`' convention,
starting at the station) the way :func:`agri_gym.score_tour` scores one, and adds the rules of
flying together:

* every target is sprayed exactly once over the fleet (each drone sprays its own share);
* each drone is timed along its path by the field's motion model (energy too, when the drone has
  a power model); it takes off at its start time (``start_s``, a stagger the planner chooses);
* the station refills ``station_slots`` drones at a time (``turnaround_s`` each): a drone that
  lands while every slot is busy waits on the ground, and the wait is in its time;
* a plan may hold a refilled drone on the ground until its sortie's launch time (``launches_s``,
  "not before" each sortie; :mod:`agri_gym.station`), and the hold is in its time;
* airborne drones keep ``separation_m`` apart at every moment; a drone on the ground at the
  station (before its take-off, refilling, waiting, held, or done) is out of the air. The check
  samples the flight every ``step_s`` (default: an eighth of the separation at twice the
  speed, at most 0.1 s), so an approach closer than 7/8 of the separation is never missed.
  A conflict names the two drones, the time and the place (grid metres and, on a real field,
  lon/lat).

The makespan is when the last drone is done (landed for good; an unlimited drone's open path
ends at its last cell). With one drone and no stagger it is the tour's ``mission_time_s``, and
its :class:`~agri_gym.tour.TourScore` is :func:`agri_gym.score_tour`'s. A plan with a conflict
is reported, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agri_gym.checks import (
    check_non_negative_float,
    check_positive_float,
    check_positive_int,
    describe,
)
from agri_gym.field import Field, check_field
from agri_gym.motion import path_positions, tour_polyline
from agri_gym.station import separation_step_s, station_schedule
from agri_gym.tour import TourScore, as_tour, score_tour

__all__ = [
    "MAX_SEPARATION_SAMPLES",
    "Conflict",
    "FleetScore",
    "FleetSpec",
    "check_launches_s",
    "score_fleet",
    "sortie_paths",
    "sortie_tracks",
]

#: The separation check's most (drone pairs or drones) x sampled instants: a plan whose
#: check would sample more (a tiny ``step_s``, a late take-off, hundreds of drones) is refused
#: with a ``ValueError`` before any array is made (the positions take 16 bytes a drone-instant).
MAX_SEPARATION_SAMPLES = 10_000_000


@dataclass(frozen=True)
class FleetSpec:
    """How a fleet flies together.

    Attributes:
        n_drones: drones flying from the one station (the field's drone each).
        separation_m: the least distance between two airborne drones (0: not checked).
        station_slots: drones the station refills at once.
        step_s: the separation check's time step; ``None`` picks one (module docstring).
    """

    n_drones: int = 1
    separation_m: float = 10.0
    station_slots: int = 1
    step_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_drones", check_positive_int(self.n_drones, "n_drones"))
        sep = check_non_negative_float(self.separation_m, "separation_m")
        object.__setattr__(self, "separation_m", sep)
        slots = check_positive_int(self.station_slots, "station_slots")
        object.__setattr__(self, "station_slots", slots)
        if self.step_s is not None:
            object.__setattr__(self, "step_s", check_positive_float(self.step_s, "step_s"))


@dataclass(frozen=True)
class Conflict:
    """Two airborne drones closer than the separation.

    Attributes:
        drones: the two drones (0-based).
        time_s: when they are closest in the sampled stretch.
        distance_m: how close.
        where_m: the midpoint between them, grid metres.
        lonlat: the same in (lon, lat) on a field read from a boundary file, else ``None``.
        duration_s: how long they stay closer than the separation (sampled).
    """

    drones: tuple[int, int]
    time_s: float
    distance_m: float
    where_m: tuple[float, float]
    lonlat: tuple[float, float] | None
    duration_s: float


@dataclass(frozen=True)
class FleetScore:
    """What a fleet plan is worth.

    Attributes:
        valid: every rule holds (module docstring) and every drone's tour is valid.
        problems: why not, each naming the drone.
        makespan_s: when the last drone is done (``inf`` if a tour cannot be flown).
        drones: each drone's :class:`~agri_gym.tour.TourScore` (its own share of targets).
        energy_wh: the fleet's energy when modelled, else ``None``.
        conflicts: every pair of drones that came too close, at its closest.
        takeoffs_s: each drone's take-off time of each sortie.
        landings_s: each drone's landing time of each sortie (its end for an open path).
        waits_s: each drone's total wait for a free station slot.
        holds_s: each drone's total hold on the ground for its sorties' launch times.
    """

    valid: bool
    problems: tuple[str, ...]
    makespan_s: float
    drones: tuple[TourScore, ...]
    energy_wh: float | None
    conflicts: tuple[Conflict, ...]
    takeoffs_s: tuple[tuple[float, ...], ...]
    landings_s: tuple[tuple[float, ...], ...]
    waits_s: tuple[float, ...]
    holds_s: tuple[float, ...] = ()


def _sorties(field: Field, tour: tuple[int, ...]) -> list[tuple[int, ...]]:
    """The tour cut at its landings: each sortie from the station to the station (or its end)."""
    out, current = [], [tour[0]]
    for cell in tour[1:]:
        current.append(cell)
        if cell == field.start:
            out.append(tuple(current))
            current = [cell]
    if len(current) > 1:
        out.append(tuple(current))
    return out


def sortie_paths(field: Field, tour: Sequence[int] | np.ndarray) -> list[np.ndarray]:
    """The flown polyline (``(P, 2)`` metres) of each sortie of ``tour``.

    As the separation check flies it: the tour cut at its landings, each piece from the station
    to the station (or to its end).
    """
    cells = as_tour(tour)
    if not cells:
        return []
    return [tour_polyline(field, np.asarray(s, dtype=np.int64))[0] for s in _sorties(field, cells)]


def sortie_tracks(
    field: Field, tour: Sequence[int] | np.ndarray, flights_s: Sequence[float], step_s: float
) -> list[np.ndarray]:
    """Where the drone is on each sortie of ``tour``, every ``step_s`` from its take-off.

    Each sortie's ``(n, 2)`` positions (metres) at ``0, step_s, 2 step_s, ...`` after its
    take-off, by the field's motion model, one instant past its flight time ``flights_s[k]``
    (there it is at its end): what :func:`score_fleet`'s separation check samples of a sortie
    that takes off on its time grid.

    Raises:
        ValueError: not one flight time per sortie, or a step that is not positive.
    """
    step = check_positive_float(step_s, "step_s")
    paths = sortie_paths(field, tour)
    if len(paths) != len(flights_s):
        raise ValueError(f"{len(flights_s)} flight times for {len(paths)} sorties")
    drone = field.drone
    return [
        path_positions(p, drone, np.arange(math.floor(float(f) / step) + 2) * step)
        for p, f in zip(paths, flights_s, strict=True)
    ]


def score_fleet(
    field: Field,
    tours: Sequence[Sequence[int] | np.ndarray],
    *,
    fleet: FleetSpec | None = None,
    start_s: Sequence[float] | None = None,
    launches_s: Sequence[Sequence[float]] | None = None,
) -> FleetScore:
    """Score one tour per drone flying together (see the module docstring).

    Args:
        field: the field; every drone is its drone.
        tours: one tour per drone, each starting at the station.
        fleet: the fleet's rules (default: as many drones as tours, 10 m, one slot).
        start_s: each drone's take-off time in seconds (default all 0).
        launches_s: each drone's launch times, one per sortie at most: a sortie takes off
            once the drone is refilled and not before its launch time (default, or empty:
            none).

    Raises:
        ValueError: malformed input only: not one tour per drone, a tour that is not a
            sequence of ints, a bad start or launch time, more launch times than sorties. A
            bad plan is reported.
    """
    field = check_field(field)
    if (
        isinstance(tours, (str, bytes))
        or not isinstance(tours, (Sequence, np.ndarray))
        or (isinstance(tours, np.ndarray) and tours.ndim == 0)  # the deep fuzz run's finding
    ):
        raise ValueError("tours must be a sequence of tours, one per drone")
    cells = [as_tour(t) for t in tours]
    if fleet is not None and not isinstance(fleet, FleetSpec):
        raise TypeError(f"fleet must be a FleetSpec or None, got {type(fleet).__name__}")
    fleet = fleet if fleet is not None else FleetSpec(n_drones=max(len(cells), 1))
    if len(cells) != fleet.n_drones:
        raise ValueError(f"{len(cells)} tours for a fleet of {fleet.n_drones} drones")
    if start_s is not None and (
        isinstance(start_s, (str, bytes))
        or not isinstance(start_s, (Sequence, np.ndarray))
        or (isinstance(start_s, np.ndarray) and start_s.ndim == 0)
    ):
        raise ValueError(f"start_s must be a sequence of take-off times, got {describe(start_s)}")
    starts = [0.0] * len(cells) if start_s is None else list(start_s)
    if len(starts) != len(cells):
        raise ValueError(f"start_s has {len(starts)} entries for {len(cells)} drones")
    starts = [check_non_negative_float(s, f"start_s[{d}]") for d, s in enumerate(starts)]
    launches = check_launches_s(launches_s, len(cells))
    problems: list[str] = []
    pos = field.target_position
    owner = np.full(field.n_targets, -1)
    for d, tour in enumerate(cells):
        mine = [c for c in tour if 0 <= c < field.n_cells and pos[c] >= 0 and c != field.start]
        idx = pos[np.asarray(mine, dtype=np.int64)] if mine else np.zeros(0, np.int64)
        twice = idx[owner[idx] >= 0]
        if twice.size:
            problems.append(
                f"drones {int(owner[twice[0]]) + 1} and {d + 1} both spray target cell "
                f"{int(field.targets[twice[0]])}"
            )
        owner[idx[owner[idx] < 0]] = d
    owner[pos[field.start]] = 0
    missing = field.targets[owner < 0]
    if missing.size:
        shown = ", ".join(map(str, missing[:10].tolist()))
        problems.append(f"targets no drone sprays: {shown}" + (" ..." if missing.size > 10 else ""))
    scores = []
    for d, tour in enumerate(cells):
        share = field.targets[owner == d]
        score = score_tour(field, tour, cover=share) if tour else score_tour(field, tour)
        scores.append(score)
        problems += [f"drone {d + 1}: {p}" for p in score.problems if "share" not in p]
    flyable = all(s.sortie_times_s for s in scores)
    if not flyable:
        inf = math.inf
        return FleetScore(False, tuple(problems) or ("a tour cannot be flown",), inf,
                          tuple(scores), None, (), (), (), (0.0,) * len(cells),
                          (0.0,) * len(cells))  # fmt: skip
    flights = [list(s.sortie_times_s) for s in scores]
    for d, times in enumerate(launches or ()):
        if len(times) > len(flights[d]):
            raise ValueError(
                f"launches_s[{d}] has {len(times)} launch times for drone {d + 1}'s "
                f"{len(flights[d])} sorties"
            )
    plan = station_schedule(flights, starts, turnaround_s=field.drone.turnaround_s,
                            slots=fleet.station_slots, launches_s=launches)  # fmt: skip
    takeoffs, landings = plan.takeoffs_s, plan.landings_s
    makespan = max((max(land) for land in landings if land), default=0.0)
    conflicts: list[Conflict] = []
    if fleet.separation_m > 0 and len(cells) > 1:
        conflicts = _conflicts(field, cells, takeoffs, landings, fleet, makespan)
    for c in conflicts:
        problems.append(
            f"drones {c.drones[0] + 1} and {c.drones[1] + 1} come within {c.distance_m:.1f} m "
            f"(< {fleet.separation_m:g} m) at t = {c.time_s:.1f} s near "
            f"({c.where_m[0]:.1f}, {c.where_m[1]:.1f}) m"
        )
    energies = [s.energy_wh for s in scores]
    return FleetScore(
        valid=not problems,
        problems=tuple(problems),
        makespan_s=makespan,
        drones=tuple(scores),
        energy_wh=None if any(e is None for e in energies) else float(sum(energies)),  # type: ignore[arg-type]
        conflicts=tuple(conflicts),
        takeoffs_s=takeoffs,
        landings_s=landings,
        waits_s=plan.waits_s,
        holds_s=plan.holds_s,
    )


def check_launches_s(
    launches_s: Sequence[Sequence[float]] | None, n_drones: int
) -> list[list[float]] | None:
    """``launches_s`` as lists of checked times (one list per drone), or ``None``.

    Raises:
        ValueError: not one sequence per drone, or a time that is negative or not finite.
    """
    if launches_s is None:
        return None
    if isinstance(launches_s, (str, bytes)) or not isinstance(launches_s, (Sequence, np.ndarray)):
        raise ValueError(f"launches_s must be one sequence per drone, got {describe(launches_s)}")
    rows = list(launches_s)
    if not rows:  # a plan without launch times (PlanResult.launches_s's default)
        return None
    if len(rows) != n_drones:
        raise ValueError(f"launches_s has {len(rows)} entries for {n_drones} drones")
    out = []
    for d, row in enumerate(rows):
        if isinstance(row, (str, bytes)) or not isinstance(row, (Sequence, np.ndarray)):
            raise ValueError(f"launches_s[{d}] must be a sequence of times, got {describe(row)}")
        out.append([check_non_negative_float(t, f"launches_s[{d}][{k}]") for k, t in
                    enumerate(np.asarray(row, dtype=object).ravel().tolist())])  # fmt: skip
    return out


def _conflicts(
    field: Field,
    cells: list[tuple[int, ...]],
    takeoffs: tuple[tuple[float, ...], ...],
    landings: tuple[tuple[float, ...], ...],
    fleet: FleetSpec,
    makespan: float,
) -> list[Conflict]:
    drone = field.drone
    step = separation_step_s(drone.speed_mps, fleet.separation_m, fleet.step_s)
    pairs = len(cells) * (len(cells) - 1) // 2
    samples = (makespan / step + 2.0) * max(pairs, len(cells))
    if not samples <= MAX_SEPARATION_SAMPLES:
        raise ValueError(
            f"the separation check would sample {len(cells)} drones over {makespan:g} s every "
            f"{step:g} s ({samples:.3g} drone-pair instants), over the limit of "
            f"{MAX_SEPARATION_SAMPLES:,}: give a larger FleetSpec.step_s, fewer drones, "
            "earlier start_s, or separation_m=0"
        )
    times = np.arange(0.0, makespan + step, step)
    xy = np.full((len(cells), times.size, 2), np.nan)  # NaN: on the ground
    for d, tour in enumerate(cells):
        paths = sortie_paths(field, tour)
        if len(paths) != len(takeoffs[d]):
            # a malformed tour (one not from the station: the deep fuzz run's finding) whose
            # cuts do not line up with the schedule's sorties; score_tour reports it above
            continue
        for k, points in enumerate(paths):
            t0, t1 = takeoffs[d][k], landings[d][k]
            inside = (times >= t0) & (times <= t1)
            xy[d, inside] = path_positions(points, drone, times[inside] - t0)
    out = []
    ref = field.georef
    for a in range(len(cells)):
        for b in range(a + 1, len(cells)):
            dist = np.hypot(*(xy[a] - xy[b]).T)
            close = np.flatnonzero(dist < fleet.separation_m)  # NaN compares False
            if close.size == 0:
                continue
            k = int(close[np.argmin(dist[close])])
            mid = 0.5 * (xy[a, k] + xy[b, k])
            lonlat = None
            if ref is not None and not getattr(ref, "is_planar", True):
                lon, lat = ref.to_lonlat(float(mid[0]), float(mid[1]))  # type: ignore[attr-defined]
                lonlat = (float(lon), float(lat))
            out.append(Conflict((a, b), float(times[k]), float(dist[k]),
                                (float(mid[0]), float(mid[1])), lonlat,
                                float(close.size * step)))  # fmt: skip
    return out
