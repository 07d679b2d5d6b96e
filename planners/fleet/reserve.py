"""Launch times that keep a fleet apart: each sortie reserves its air before it flies.

The tours are fixed; what is left to choose is when each sortie takes off. :func:`reserve_plan`
flies the tours through the station as :func:`agri_gym.score_fleet` does (refills first come,
first served, :mod:`agri_gym.station`) and gives each sortie, when its drone is refilled, the
earliest launch time on the separation check's time grid at which its whole flight keeps
``separation_m`` (plus :data:`CLEARANCE_M`) from every sortie launched before it, sampled at
the check's own instants. Later sorties are checked against it in turn, so no two sorties
meet: the plan is conflict-free by construction, and the final :func:`agri_gym.score_fleet`
(with the launch times, ``launches_s``) proves it. A sortie waits on the ground, not in the
air: the hold is in its drone's time, and a sortie that would meet one in flight is launched
after it rather than staggering the whole drone.

The candidate launches are the ready time, then a ladder of separation gaps after it
(:data:`planners.fleet.schedule.LADDER`, the take-off stagger's), then the rungs between the
last meeting one and the first clear one are bisected for an earlier clear one; past the last
rung, the sortie waits until every sortie launched before it has landed (always clear). The
queue is the scorer's own (:func:`agri_gym.station.station_schedule`, each take-off chosen as
it comes).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np

from agri_gym.field import Field
from agri_gym.fleet import FleetScore, FleetSpec, score_fleet, sortie_tracks
from agri_gym.station import separation_step_s, station_schedule
from planners.fleet.schedule import LADDER

__all__ = ["CLEARANCE_M", "Reservation", "reserve_plan"]

#: Metres kept beyond the separation (the scorer's own sampling differs in the last bits).
CLEARANCE_M = 1e-6


@dataclasses.dataclass(frozen=True)
class Reservation:
    """A plan's launch times and its score.

    Attributes:
        start_s: each drone's first take-off.
        launches_s: each drone's launch time of each sortie.
        score: the plan's :class:`agri_gym.FleetScore` (with those launch times).
        held_s: the total of the holds on the ground the launches add.
        seconds: what the reservation took (the final scoring included).
    """

    start_s: tuple[float, ...]
    launches_s: tuple[tuple[float, ...], ...]
    score: FleetScore
    held_s: float
    seconds: float


class _Air:
    """Every drone's reserved positions on the check's time grid (NaN: on the ground)."""

    def __init__(self, n_drones: int, separation_m: float) -> None:
        self.limit = separation_m + CLEARANCE_M
        self.xy = np.full((n_drones, 1024, 2), np.nan)
        self.end = 0  # one past the last reserved instant

    def grow(self, size: int) -> None:
        if size > self.xy.shape[1]:
            more = np.full((self.xy.shape[0], max(size, 2 * self.xy.shape[1]), 2), np.nan)
            more[:, : self.xy.shape[1]] = self.xy
            self.xy = more

    def clear(self, drone: int, first: int, path: np.ndarray) -> bool:
        """``path`` (positions from instant ``first``) keeps apart from the other drones."""
        last = min(first + len(path), self.end)
        if last <= first:
            return True
        others = np.delete(self.xy[:, first:last], drone, axis=0)
        gaps = np.hypot(*(others - path[None, : last - first]).transpose(2, 0, 1))
        return not bool((gaps < self.limit).any())  # NaN (on the ground) compares False

    def reserve(self, drone: int, first: int, path: np.ndarray) -> None:
        self.grow(first + len(path))
        self.xy[drone, first : first + len(path)] = path
        self.end = max(self.end, first + len(path))


def reserve_plan(
    field: Field,
    tours: Sequence[tuple[int, ...]],
    fleet: FleetSpec,
    *,
    deadline: float | None = None,
) -> Reservation:
    """Each sortie's launch time (module docstring) and the plan's score.

    Args:
        field: the field.
        tours: one tour per drone (drone order breaks ties: drone 1 is launched first).
        fleet: the rules (separation, station slots, the check's step); ``n_drones`` is
            ``len(tours)``.
        deadline: a ``time.perf_counter()`` reading; past it the sorties left skip the ladder
            and wait for every earlier sortie to land (still conflict-free).
    """
    t0 = time.perf_counter()
    k = len(tours)
    spec = dataclasses.replace(fleet, n_drones=k)
    alone = score_fleet(field, list(tours), fleet=dataclasses.replace(spec, separation_m=0.0))
    flights = [list(s.sortie_times_s) for s in alone.drones]
    if spec.separation_m <= 0 or k == 1 or not all(flights):
        starts = (0.0,) * k
        return Reservation(starts, tuple(() for _ in tours), alone, 0.0, time.perf_counter() - t0)
    drone = field.drone
    step = separation_step_s(drone.speed_mps, spec.separation_m, spec.step_s)
    gap = max(1, math.ceil(spec.separation_m / drone.speed_mps / step))  # instants
    # one instant past each landing too: the scorer's float grid may hold it (at the station)
    paths = [sortie_tracks(field, t, f, step) for t, f in zip(tours, flights, strict=True)]
    air = _Air(k, spec.separation_m)

    def choose(d: int, s: int, ready: float) -> float:
        path = paths[d][s]
        first = math.ceil(ready / step - 1e-9)
        if first * step < ready:  # the grid instant at or after ready, in the scorer's floats
            first += 1
        chosen = _first_clear(air, d, first, path, gap, deadline)
        air.reserve(d, chosen, path)
        return chosen * step

    # the scorer's own station queue, each take-off chosen as it comes
    flown = station_schedule(flights, (0.0,) * k, turnaround_s=drone.turnaround_s,
                             slots=spec.station_slots, choose=choose)  # fmt: skip
    launches = flown.takeoffs_s
    starts = tuple(row[0] for row in launches)
    score = score_fleet(field, list(tours), fleet=spec, start_s=starts, launches_s=launches)
    return Reservation(starts, launches, score, float(sum(flown.holds_s)), time.perf_counter() - t0)


def _first_clear(
    air: _Air, drone: int, first: int, path: np.ndarray, gap: int, deadline: float | None
) -> int:
    """The grid instant ``path`` is launched at (module docstring)."""
    if air.clear(drone, first, path):
        return first
    missed, hit = first, None
    for rung in LADDER:
        if deadline is not None and time.perf_counter() > deadline:
            break
        at = first + rung * gap
        if air.clear(drone, at, path):
            hit = at
            break
        missed = at
    if hit is None:
        return max(first, air.end)  # after every reserved flight: nothing left in the air
    while hit - missed > 1:  # bisect for an earlier clear instant
        mid = (missed + hit) // 2
        if air.clear(drone, mid, path):
            hit = mid
        else:
            missed = mid
    return hit
