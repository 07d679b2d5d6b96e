"""Planning for energy: any planner's mission re-split for energy, its sorties polished by payload.

``planners.make(name, objective="energy")`` wraps the planner in :class:`EnergyObjective`: the
planner plans its mission as it does for time (with all but :data:`ENERGY_RESERVE` of the
budget), then :func:`polish_for_energy`

1. re-splits the mission's visiting order with :func:`planners.split` ``(objective="energy")``:
   the split of least energy under the tank and the battery (exact, the sortie energies of
   :class:`agri_gym.energy_costs.SortieEnergies`), never more than the planner's own split;
2. polishes every sortie by its payload: 2-opt reversals inside the sortie, screened by the
   cruise proxy (each leg's distance at the mass on board) and accepted only on the exact
   energy (:func:`agri_gym.energy_costs.sorties_energy_j`); spraying the heavy cells near the
   station first lightens the drone for the transit, and the reversals find that;
3. re-splits the polished order for energy (while the budget lasts).

Each step keeps the tank and never raises a sortie's energy, so the result is valid and uses no
more energy than the planner's own mission re-split for energy.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agri_gym.checks import check_time_limit
from agri_gym.energy_costs import cruise_energy_j_per_m, sorties_energy_j
from agri_gym.field import Field
from agri_gym.tour import score_tour
from planners.base import Planner, PlanResult
from planners.missions.splitting import check_objective, split, split_report, split_time_s

__all__ = ["ENERGY_RESERVE", "EnergyObjective", "polish_for_energy", "tour_sorties"]

#: Part of the budget kept for the energy polish (the planner gets the rest).
ENERGY_RESERVE = 0.2
#: Seconds the polish may take when the call has no time limit.
UNTIMED_POLISH_S = 5.0
#: The least part of the budget the planner gets, however long the sortie energies take.
MIN_INNER = 0.3
#: Seconds one reversal pass over a sortie takes per cell cubed (about 6e-8 on a busy core).
POLISH_S_PER_CELL3 = 1e-7
#: Candidate reversals per sortie priced exactly after the proxy's screening.
EXACT_CANDIDATES = 16


def tour_sorties(field: Field, tour: tuple[int, ...] | list[int]) -> list[list[int]]:
    """The sorties of a tour (each the cells between two visits to the station, in order)."""
    out: list[list[int]] = []
    current: list[int] = []
    for cell in list(tour)[1:]:
        if int(cell) == field.start:
            if current:
                out.append(current)
            current = []
        else:
            current.append(int(cell))
    if current:
        out.append(current)
    return out


def _flat(field: Field, sorties: list[list[int]]) -> tuple[int, ...]:
    tour = [field.start]
    for sortie in sorties:
        tour += [*sortie, field.start]
    return tuple(tour)


def _polish_fits(cells: int, deadline: float) -> bool:
    """Whether one reversal pass over a sortie of ``cells`` is expected to end by ``deadline``."""
    return time.perf_counter() + POLISH_S_PER_CELL3 * cells**3 < deadline


def _improve_sortie(field: Field, cells: list[int], energy_j: float) -> tuple[list[int], float]:
    """The best 2-opt reversal of one sortie by exact energy (``cells`` itself if none helps)."""
    k = len(cells)
    if k < 2:
        return cells, energy_j
    a, b = np.triu_indices(k, 1)  # reverse cells a .. b
    seq = np.tile(np.asarray(cells, dtype=np.int64), (a.size, 1))
    idx = np.arange(k)[None, :]
    inside = (idx >= a[:, None]) & (idx <= b[:, None])
    mirror = np.where(inside, a[:, None] + b[:, None] - idx, idx)
    seq = np.take_along_axis(seq, mirror, axis=1)
    pos = field.target_position
    station = np.full((a.size, 1), pos[field.start])
    p = np.concatenate([station, pos[seq], station], axis=1)
    dist = field.distance_matrix_m[p[:, :-1], p[:, 1:]]
    dose = field.target_dose_l[pos[seq]]
    on_board = np.concatenate([np.cumsum(dose[:, ::-1], axis=1)[:, ::-1], np.zeros((a.size, 1))], 1)
    rho = field.drone.liquid_density_kg_l
    mass = float(field.drone.empty_mass_kg) + rho * on_board  # type: ignore[arg-type]
    proxy = (dist * cruise_energy_j_per_m(field, mass)).sum(axis=1)
    pick = np.argsort(proxy, kind="stable")[:EXACT_CANDIDATES]
    exact = sorties_energy_j(field, [seq[c].tolist() for c in pick])
    best = int(np.argmin(exact))
    if exact[best] < energy_j * (1.0 - 1e-9):
        return [int(c) for c in seq[pick[best]]], float(exact[best])
    return cells, energy_j


def polish_for_energy(
    field: Field, tour: tuple[int, ...] | list[int], *, deadline: float
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """A mission of no more energy than ``tour``'s order split for energy (steps in the module).

    Args:
        field: a field whose drone has a power model and a tank or battery.
        tour: a mission of that field (the start first, every target once).
        deadline: ``time.perf_counter()`` value by which to stop polishing. The re-split is
            skipped where it is not expected to end by then
            (:func:`planners.missions.splitting.split_time_s`): ``tour``'s own sorties are
            polished instead; and it falls back to the time split where its sortie energies
            would not be built in time (:func:`planners.missions.splitting.split_report`).

    Returns:
        ``(tour, info)``: the polished mission and what was done (``resplit``: ``"optimal"``, a
        fallback or ``"skipped: no time left"``; ``energy_j`` before and after the polish,
        ``reversals`` accepted, ``rounds``).
    """
    check_objective("energy", field)
    order = [field.start, *(int(c) for c in list(tour)[1:] if int(c) != field.start)]
    if time.perf_counter() + split_time_s(field) > deadline:
        # no time for a re-split: the planner's own mission, as it is
        best, how = tuple(int(c) for c in tour), "skipped: no time left"
    else:
        best, how = split_report(field, order, objective="energy", deadline=deadline)
    sorties = tour_sorties(field, best)
    energies = sorties_energy_j(field, sorties)
    info: dict[str, Any] = {
        "resplit_energy_j": float(energies.sum()),
        "resplit": how,
        "reversals": 0,
        "rounds": 0,
    }
    battery_bound = field.drone.battery_s is not None  # a reversal may lengthen a sortie's time
    while time.perf_counter() < deadline and not battery_bound:
        info["rounds"] += 1
        changed = 0
        for r in range(len(sorties)):
            if time.perf_counter() >= deadline:
                break
            while _polish_fits(len(sorties[r]), deadline):
                new, e = _improve_sortie(field, sorties[r], float(energies[r]))
                if new is sorties[r]:
                    break
                sorties[r], energies[r] = new, e
                changed += 1
        info["reversals"] += changed
        # the re-split's pass and its sortie energies: neither stops at the deadline once begun
        if changed == 0 or time.perf_counter() + split_time_s(field) >= deadline:
            break
        order = [field.start, *(c for s in sorties for c in s)]
        resplit = split(field, order, objective="energy", deadline=deadline)
        again = tour_sorties(field, resplit)
        again_e = sorties_energy_j(field, again)
        if again_e.sum() < energies.sum():
            sorties, energies = again, again_e
    info["energy_j"] = float(energies.sum())
    return _flat(field, sorties), info


def _no_worse_than(
    field: Field, tour: tuple[int, ...], own: tuple[int, ...], info: dict[str, Any]
) -> tuple[int, ...]:
    """``tour``, or the planner's own mission ``own`` where that uses less energy.

    The re-split of a deadline's fallback (the order's time split) can use more energy than a
    planner that plans its own sorties; the guarantee is never more than ``own``.
    """
    if not tour or not own:
        return tour
    mine = float(sorties_energy_j(field, tour_sorties(field, tour)).sum())
    theirs = float(sorties_energy_j(field, tour_sorties(field, own)).sum())
    if theirs < mine and score_tour(field, own).valid:
        info["energy_polish"] = {**info.get("energy_polish", {}), "kept": "the planner's own"}
        return tuple(own)
    return tour


class EnergyObjective:
    """A mission planner made to minimise energy: its own mission, re-split and polished.

    Args:
        planner: the planner (already made to fly sorties, :func:`planners.with_limits`).
        reserve: the part of the budget kept for :func:`polish_for_energy`.
    """

    handles_limits = True

    def __init__(self, planner: Planner, reserve: float = ENERGY_RESERVE) -> None:
        if not 0.0 < float(reserve) < 1.0:
            raise ValueError(f"reserve must be in (0, 1), got {reserve!r}")
        self.planner = planner
        self.reserve = float(reserve)
        self.name = planner.name

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan ``field`` for the least energy within ``time_limit_s`` (the whole call)."""
        t0 = time.perf_counter()
        limit = check_time_limit(time_limit_s, None)
        if isinstance(field, Field):
            check_objective("energy", field)
        inner = None
        if limit is not None:
            # the re-split for energy needs its sortie energies built: keep room for it
            room = split_time_s(field) if isinstance(field, Field) else 0.0
            inner = max(MIN_INNER * limit, min(limit * (1.0 - self.reserve), 0.95 * limit - room))
        result = self.planner.plan(field, seed=seed, time_limit_s=inner)
        # the planner's own mission, kept so that the gain of the re-split can be checked
        info: dict[str, Any] = {**result.info, "objective": "energy", "time_tour": result.tour}
        # where the budget went (scripts/bench_energy_budget.py prints it)
        inner_s = time.perf_counter() - t0
        timing: dict[str, float | None] = {"inner_limit_s": inner, "inner_s": inner_s}
        info["energy_timing"] = timing
        tour = result.tour
        if tour and field.drone.limited:
            end = (time.perf_counter() + UNTIMED_POLISH_S) if limit is None else t0 + limit * 0.95
            try:
                tour, info["energy_polish"] = polish_for_energy(field, tour, deadline=end)
                info["feasible"] = True
            except ValueError as exc:  # no split of the order fits the battery
                info["feasible"] = False
                info["energy_error"] = str(exc)
                tour = ()
            timing["polish_s"] = time.perf_counter() - t0 - inner_s
            tour = _no_worse_than(field, tour, result.tour, info)
        timing["wall_s"] = time.perf_counter() - t0
        return PlanResult(tour, time.perf_counter() - t0, result.solver_time_s, self.name, info)
