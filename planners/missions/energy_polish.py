"""Planning for energy: any planner's mission re-split for energy, its sorties polished by payload.

``planners.make(name, objective="energy")`` wraps the planner in :class:`EnergyObjective`: the
planner plans its mission as it does for time (with all but :data:`ENERGY_RESERVE` of the
budget), then :func:`polish_for_energy`

1. re-splits the mission's visiting order with :func:`planners.split` ``(objective="energy")``:
   the split of least energy under the tank and the battery (exact, the sortie energies of
   :class:`agri_gym.energy_costs.SortieEnergies`), never more than the planner's own split;
   where that would not end in the time left (its estimate sees the order's targets, its
   straight runs and its window), :func:`resplit_in_parts` re-splits runs of the mission's own
   sorties, each exactly, while the time lasts (anytime: never more energy, always valid);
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
from planners.missions.splitting import (
    check_objective,
    energy_window,
    resplit_time_s,
    split,
    split_part,
    split_report,
    split_time_s,
)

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
#: Part of the time left that one part of an anytime re-split may be expected to take (its
#: estimate's error is measured within +-30 % on a shared core).
PART_SHARE = 0.8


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


def _part_window(field: Field, order: list[int], window: int, left_s: float) -> int | None:
    """The window a re-split of ``order`` can use within ``left_s`` (``None``: none).

    ``window`` itself if it fits; else the largest smaller window whose table fits (the build
    and the pass do not shrink with it); ``None`` if not even a window of one target fits.
    """
    if resplit_time_s(field, order, window) <= left_s:
        return window
    fixed = resplit_time_s(field, order, 1)
    if fixed > left_s:
        return None
    per_entry = (resplit_time_s(field, order, 2) - fixed) or 1e-12
    return max(1, min(window - 1, 1 + int((left_s - fixed) / per_entry)))


def resplit_in_parts(
    field: Field, sorties: list[list[int]], *, deadline: float
) -> tuple[list[list[int]], str]:
    """The anytime re-split: runs of consecutive sorties re-split for energy, each on its own.

    Used where the whole order's re-split would not end by ``deadline``. From the first sortie
    on, the longest run of sorties whose re-split (:func:`planners.missions.splitting.
    split_part`, exact over the run) is expected to fit :data:`PART_SHARE` of the time left is
    re-split, and the next, until none fits; a sortie too long for the time left even alone is
    split within a smaller window (:func:`planners.missions.splitting.resplit_time_s`). A run's
    new sorties replace its old ones only where they use less energy (priced exactly), so the
    result is valid (the tank and both batteries hold per sortie) and never uses more energy.

    Args:
        field: a field whose drone has a power model.
        sorties: a mission's sorties (each a list of cells, the start not among them), in order.
        deadline: ``time.perf_counter()`` value by which to end.

    Returns:
        ``(sorties, how)``: the new sorties and what ran (``"parts: ..."``, or ``"skipped: no
        time left"`` where not even one sortie's re-split fits).
    """
    out: list[list[int]] = []
    k, parts, narrowed = 0, 0, 0
    full = energy_window(field, [field.start, *(c for s in sorties for c in s)])
    while k < len(sorties):
        left = PART_SHARE * (deadline - time.perf_counter())
        stop, run = k, [field.start]
        while stop < len(sorties):
            longer = run + sorties[stop]
            if resplit_time_s(field, longer, min(full, len(longer) - 1)) > left:
                break
            run, stop = longer, stop + 1
        window: int | None = min(full, len(run) - 1)
        if stop == k:  # not even this sortie alone at its window: a smaller one
            stop, run = k + 1, [field.start, *sorties[k]]
            window = _part_window(field, run, min(full, len(run) - 1), left)
            if window is None:
                break
            narrowed += 1
        old = sorties[k:stop]
        try:
            new = split_part(field, run[1:], first=k == 0, window=window)
        except ValueError:  # the window left no split: keep the run as it is
            new = old
        better = new is not old
        better = better and sorties_energy_j(field, new).sum() < sorties_energy_j(field, old).sum()
        out += new if better else old
        parts, k = parts + 1, stop
    covered = k
    out += sorties[k:]
    if parts == 0:
        return out, "skipped: no time left"
    how = f"parts: {covered} of {len(sorties)} sorties re-split in {parts} runs"
    return out, how + (f" ({narrowed} in a smaller window)" if narrowed else "")


def polish_for_energy(
    field: Field, tour: tuple[int, ...] | list[int], *, deadline: float
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """A mission of no more energy than ``tour``'s order split for energy (steps in the module).

    Args:
        field: a field whose drone has a power model and a tank or battery.
        tour: a mission of that field (the start first, every target once).
        deadline: ``time.perf_counter()`` value by which to stop polishing. Where the whole
            order's re-split is not expected to end by then
            (:func:`planners.missions.splitting.resplit_time_s`), :func:`resplit_in_parts`
            re-splits ``tour``'s own sorties run by run while the time lasts.

    Returns:
        ``(tour, info)``: the polished mission and what was done (``resplit``: ``"optimal"``,
        ``"parts: ..."`` (the anytime re-split), a fallback of
        :func:`planners.missions.splitting.split_report` or ``"skipped: no time left"``;
        ``energy_j`` before and after the polish, ``reversals`` accepted, ``rounds``).
    """
    check_objective("energy", field)
    order = [field.start, *(int(c) for c in list(tour)[1:] if int(c) != field.start)]
    expected = resplit_time_s(field, order)
    if time.perf_counter() + expected > deadline:
        # no time for the whole order's re-split: its sorties' runs, while the time lasts
        sorties, how = resplit_in_parts(field, tour_sorties(field, tour), deadline=deadline)
        best = _flat(field, sorties)
    else:
        # the same estimate says it fits: no second check inside the split (at the margin it
        # fell back to the time split: sa on f5 at 8 s saved 6.0 %, 12.1 % re-split in a run before)
        best, how = split_report(field, order, objective="energy")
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
        if changed == 0 or time.perf_counter() + expected >= deadline:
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
