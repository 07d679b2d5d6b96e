"""Route first, cluster second: the optimal split of a visiting order into sorties.

``split(field, order)`` takes a visiting order (the start first, every target once) and inserts
the returns to the station that minimise the mission time (flight time plus one turnaround per
refill) under the field's tank, battery and motion model. It is Bellman's shortest path over
the order's positions (Beasley 1983; Prins 2004): ``best[j] = min_i best[i - 1] + turnaround *
[i > 1] + sortie(i, j)`` over the sorties ``o_i .. o_j`` that fit the tank and the battery.

The sortie times are exact, in O(1) each after an O(n) pass: they come from
:class:`agri_gym.costs.SortieCosts`, built on the motion model's own formulas, so the split
optimises exactly what :func:`agri_gym.score_tour` reports (the tests check it against brute
force over every split).

``split(field, order, objective="energy")`` minimises the mission's energy instead (the sum of
its sorties' energies: the payload drops as it sprays, so each sortie's energy depends on where
it is cut), from :class:`agri_gym.energy_costs.SortieEnergies` (exact to ~1e-12 relative). Under
either objective, a drone with ``battery_wh`` and a power model gets only sorties within it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from agri_gym.checks import cell_array, describe
from agri_gym.costs import SortieCosts
from agri_gym.energy_costs import (
    SortieEnergies,
    battery_j,
    cruise_energy_j_per_m,
    estimated_build_s,
    least_power_w,
    most_power_w,
    sorties_energy_j,
)
from agri_gym.field import Field, check_field
from agri_gym.sorties import LIMIT_RTOL
from agri_gym.tour import as_tour

__all__ = [
    "OBJECTIVES",
    "battery_may_bind",
    "check_objective",
    "split",
    "split_report",
    "split_time_s",
]

#: What a mission planner may minimise: the mission time or the energy of the flight.
OBJECTIVES = ("time", "energy")


def check_objective(objective: object, field: Field | None = None) -> str:
    """``objective`` if it is one of :data:`OBJECTIVES` (and ``field`` can price it), else raise.

    Raises:
        ValueError: an unknown objective, or ``"energy"`` on a drone with no power model.
    """
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(
            f"objective must be one of {', '.join(OBJECTIVES)}, got {describe(objective)}"
        )
    if objective == "energy" and field is not None and not field.drone.has_energy_model:
        raise ValueError(
            "objective='energy' needs a drone with a power model (DroneSpec.rotor and "
            "empty_mass_kg; DroneSpec.preset('t40') has both)"
        )
    return objective


#: Seconds per target of the split's own pass (its sortie times and Bellman), on a busy core.
SPLIT_S_PER_TARGET = 6e-4


def split_time_s(field: Field, objective: str = "energy") -> float:
    """Seconds a split of ``field`` is expected to take: its pass and its sortie energies.

    :data:`SPLIT_S_PER_TARGET` per target, plus :func:`agri_gym.energy_costs.estimated_build_s`
    (the sortie energy table) for ``objective="energy"``, and for ``"time"`` where the battery in
    Wh may bind (a full tank sprayed cell to cell at cruise would use over half of
    ``battery_wh``); planners keep this much of their budget for the split.
    """
    check_field(field)
    drone = field.drone
    pass_s = SPLIT_S_PER_TARGET * field.n_targets
    if not drone.has_energy_model or (objective == "time" and not battery_may_bind(field)):
        return pass_s
    return pass_s + estimated_build_s(field)


def battery_may_bind(field: Field) -> bool:
    """Whether ``battery_wh`` may cut a split for time (a heuristic: it only sizes a budget)."""
    drone = field.drone
    if drone.battery_wh is None or not drone.has_energy_model:
        return False
    dose = field.target_dose_l
    cap = float(dose.sum()) if drone.tank_l is None else min(drone.tank_l, float(dose.sum()))
    cells = cap / max(float(np.median(dose)), 1e-12)
    empty = float(drone.empty_mass_kg)  # type: ignore[arg-type]
    half = empty + 0.5 * drone.liquid_density_kg_l * cap
    rate = float(cruise_energy_j_per_m(field, half))
    return bool(cells * field.cell_width_m * rate > 0.5 * battery_j(drone))


def _check_order(field: Field, order: Sequence[int]) -> np.ndarray:
    field = check_field(field)
    arr = cell_array(as_tour(order), field.n_cells)  # out of range (any size) as -1
    if arr.size == 0 or arr[0] != field.start:
        raise ValueError(f"split: the order must start at the start cell {field.start}")
    if arr.size != field.n_targets:
        raise ValueError(
            f"split: the order has {arr.size} cells, the field {field.n_targets} targets "
            "(start first, every target once, no returns)"
        )
    pos = field.target_position
    if (arr < 0).any() or (pos[arr] < 0).any():
        raise ValueError("split: the order may hold target cells only")
    if np.unique(arr).size != arr.size:
        raise ValueError("split: the order visits a target twice")
    return arr


def _energy_window(field: Field, sortie: SortieEnergies, tank: float) -> int:
    """The most targets one sortie can hold: by the tank, and by the battery's reach.

    Every metre costs at least ``least_power_w / V`` joules, so no sortie's legs between its
    targets are longer than ``battery * V / least_power_w``.
    """
    m = sortie.m
    k = np.arange(m + 1)
    reach = np.searchsorted(sortie.D, sortie.D + tank, side="right") - 1
    window = int((reach - k).max(initial=1))
    drone = field.drone
    if drone.battery_wh is not None:
        most_m = battery_j(drone) * drone.speed_mps / least_power_w(field)
        i = np.arange(1, m + 1)
        # sortie.prefix[j] - sortie.prefix[i]: the legs o_i .. o_j
        far = np.searchsorted(sortie.prefix, sortie.prefix[i] + most_m, side="right")
        window = min(window, int((far - i).max(initial=1)))
    return max(1, min(window, m))


def _energy_table(field: Field, arr: np.ndarray, tank: float) -> np.ndarray:
    """``E[i, d]``: the energy of sortie ``o_i .. o_{i+d}`` for every ``d`` a sortie can reach."""
    priced = SortieEnergies(field, arr)
    return priced.table(_energy_window(field, priced, tank))


def _bellman(
    field: Field,
    arr: np.ndarray,
    sortie: SortieCosts,
    *,
    energies: np.ndarray | None,
    by_energy: bool,
    most_w: float,
) -> np.ndarray | None:
    """``came_from`` of the best split (``None`` if none fits), Bellman over the positions.

    ``energies`` (the sortie energy table) prices and limits the sorties by ``battery_wh``;
    without it, a positive ``most_w`` keeps only sorties whose time at that power fits the
    battery (a sufficient check), and ``most_w = 0`` ignores the battery in Wh (the relaxation).
    """
    drone = field.drone
    m = arr.size - 1
    pos = field.target_position
    dose = field.target_dose_l[pos[arr]]
    dose_prefix = np.concatenate([[0.0], np.cumsum(dose[1:])])  # o_1 .. o_k
    start_dose = float(dose[0])
    tank = np.inf if drone.tank_l is None else drone.tank_l * (1 + LIMIT_RTOL)
    battery = np.inf if drone.battery_s is None else drone.battery_s * (1 + LIMIT_RTOL)
    energy_cap = battery_j(drone) if drone.has_energy_model else np.inf
    best = np.full(m + 1, np.inf)
    best[0] = 0.0
    came_from = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, m + 1):
        if not np.isfinite(best[i - 1]):
            continue
        carried = dose_prefix[i:] - dose_prefix[i - 1] + (start_dose if i == 1 else 0.0)
        n_fit = int(np.searchsorted(carried, tank, side="right"))
        j = np.arange(i, i + n_fit)
        if j.size and np.isfinite(battery):
            j = j[: int(np.searchsorted(sortie.distance_lower_bound(i, j), battery, "right"))]
        if energies is not None:
            j = j[: energies.shape[1]]
        if j.size == 0:
            continue
        t = sortie.times(i, j)
        ok = t <= battery
        if energies is not None:
            e = energies[i, j - i]
            ok &= e <= energy_cap
        elif most_w > 0.0:
            ok &= t * most_w <= energy_cap
        if by_energy and energies is not None:
            cand = best[i - 1] + e
        else:
            cand = best[i - 1] + (drone.turnaround_s if i > 1 else 0.0) + t
        better = ok & (cand < best[j])
        best[j[better]] = cand[better]
        came_from[j[better]] = i
    return came_from if np.isfinite(best[m]) else None


def _flat_tour(field: Field, arr: np.ndarray, came_from: np.ndarray) -> tuple[int, ...]:
    cuts: list[tuple[int, int]] = []
    end = arr.size - 1
    while end > 0:
        begin = int(came_from[end])
        cuts.append((begin, end))
        end = begin - 1
    tour = [field.start]
    for begin, end in reversed(cuts):
        tour.extend(int(c) for c in arr[begin : end + 1])
        tour.append(field.start)
    return tuple(tour)


def _within_battery(field: Field, tour: tuple[int, ...]) -> bool:
    """Whether every sortie of ``tour`` is within ``battery_wh`` (priced exactly, one pass)."""
    sorties: list[list[int]] = []
    current: list[int] = []
    for cell in tour[1:]:
        if cell == field.start:
            if current:
                sorties.append(current)
            current = []
        else:
            current.append(cell)
    if current:
        sorties.append(current)
    return bool((sorties_energy_j(field, sorties) <= battery_j(field.drone)).all())


def split(
    field: Field,
    order: Sequence[int],
    *,
    objective: str = "time",
    deadline: float | None = None,
) -> tuple[int, ...]:
    """The optimal split of ``order`` into sorties, as a flat tour ending at the start.

    Args:
        field: the field, its drone's ``tank_l``, ``battery_s``, ``battery_wh``,
            ``turnaround_s`` and motion.
        order: the start first, then every other target once, no returns.
        objective: ``"time"`` (the mission time: flight plus turnarounds) or ``"energy"`` (the
            flight's energy; needs a drone with a power model).
        deadline: a ``time.perf_counter()`` value, or ``None`` (no deadline); see
            :func:`split_report` for what the split does when it cannot price the sortie
            energies by then.

    Returns:
        ``order`` itself when nothing is limited; otherwise the tour with the returns to the
        start inserted, ending at the start, of least mission time (or energy) among all
        splits of ``order`` that fit the tank, ``battery_s`` and ``battery_wh`` (without a
        deadline; with one, a valid split that may not be the least, see :func:`split_report`).

    Raises:
        ValueError: a malformed order or objective, or one no split can fly (its first target
            can't share a sortie with the start's own dose, say).
    """
    return split_report(field, order, objective=objective, deadline=deadline)[0]


def split_report(
    field: Field,
    order: Sequence[int],
    *,
    objective: str = "time",
    deadline: float | None = None,
) -> tuple[tuple[int, ...], str]:
    """:func:`split` and how it was found: ``(tour, how)``.

    ``how`` is ``"optimal"`` (the least mission time or energy), or, where the sortie energy
    table (:class:`agri_gym.energy_costs.SortieEnergies`, seconds at 1,000 targets) would not
    be built by ``deadline`` (:func:`agri_gym.energy_costs.estimated_build_s`), a fallback that
    is still valid: ``"fallback: time split"`` for ``objective="energy"`` (the split of least
    mission time, its energy as flown), ``"fallback: battery by most power"`` for
    ``objective="time"`` (only sorties whose time at :func:`agri_gym.energy_costs.most_power_w`
    fits ``battery_wh``; the table is built anyway if that leaves no split). Under
    ``objective="time"`` the split first ignores ``battery_wh`` and is optimal as it is when
    its sorties are within it (priced exactly), so the table is built only where the battery
    in Wh changes the split.

    Args:
        field: as :func:`split`.
        order: as :func:`split`.
        objective: as :func:`split`.
        deadline: as :func:`split`.

    Raises:
        ValueError: as :func:`split`.
    """
    arr = _check_order(field, order)
    check_objective(objective, field)
    drone = field.drone
    if not drone.limited or arr.size == 1:
        plain = tuple(int(c) for c in arr) if not drone.limited else (field.start, field.start)
        return plain, "optimal"
    by_wh = drone.has_energy_model and drone.battery_wh is not None
    sortie = SortieCosts(field, arr)

    def late() -> bool:
        return deadline is not None and time.perf_counter() + estimated_build_s(field) > deadline

    def table() -> np.ndarray:
        tank = np.inf if drone.tank_l is None else drone.tank_l * (1 + LIMIT_RTOL)
        return _energy_table(field, arr, tank)

    came: np.ndarray | None
    how = "optimal"
    if objective == "energy":
        if late():
            tour, _ = split_report(field, order, objective="time", deadline=deadline)
            return tour, "fallback: time split"
        came = _bellman(field, arr, sortie, energies=table(), by_energy=True, most_w=0.0)
    else:
        came = _bellman(field, arr, sortie, energies=None, by_energy=False, most_w=0.0)
        if by_wh and came is not None and not _within_battery(field, _flat_tour(field, arr, came)):
            came = None
            if late():
                how = "fallback: battery by most power"
                most_w = most_power_w(field)
                came = _bellman(field, arr, sortie, energies=None, by_energy=False, most_w=most_w)
            if came is None:
                how = "optimal"
                came = _bellman(field, arr, sortie, energies=table(), by_energy=False, most_w=0.0)
    if came is None:
        raise ValueError(
            "split: no split of this order fits the tank and the battery (its first target "
            "cannot share the first sortie with the start's own dose)"
        )
    return _flat_tour(field, arr, came), how
