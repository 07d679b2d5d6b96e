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
    "battery_reach_m",
    "check_objective",
    "energy_window",
    "field_window",
    "resplit_time_s",
    "split",
    "split_part",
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


#: Seconds per target of the split's own pass (its sortie times and Bellman), on a busy core,
#: before one is measured (0.44-0.73 ms measured on the energy benchmark's fields, 664-1,671
#: targets, a shared core).
SPLIT_S_PER_TARGET = 6e-4
#: Seconds per entry of the sortie energy table (targets x window) before one is measured
#: (about 4e-7 on the same fields: 0.08-0.17 s for windows of 132-550 targets).
TABLE_S_PER_ENTRY = 6e-7
#: Orders shorter than this are too quick to measure a rate from.
_MEASURE_FROM = 200
#: The last measured rates of the pass (per target: the sortie times' build and Bellman) and of
#: the table (per entry).
_rates = {"pass": SPLIT_S_PER_TARGET, "table": TABLE_S_PER_ENTRY, "costs": 0.0}


def split_time_s(field: Field, objective: str = "energy") -> float:
    """Seconds a split of ``field`` is expected to take: its pass and its sortie energies.

    The pass (per target, the last measured rate x 1.25), plus the sortie energies' build and
    table (:func:`resplit_time_s` at :func:`field_window`) for ``objective="energy"``, and for
    ``"time"`` where the battery in Wh may bind (a full tank sprayed cell to cell at cruise
    would use over half of ``battery_wh``); planners keep this much of their budget for the split.
    """
    check_field(field)
    drone = field.drone
    pass_s = 1.25 * _rates["pass"] * field.n_targets
    if not drone.has_energy_model or (objective == "time" and not battery_may_bind(field)):
        return pass_s
    spread = 1.25 * (_rates["pass"] + _rates["table"] * field_window(field)) * field.n_targets
    return spread + estimated_build_s(field)


def field_window(field: Field) -> int:
    """A bound on :func:`energy_window` of any order of ``field`` (no order needed).

    The tank holds at most ``tank / least dose`` targets, and consecutive targets are at least a
    cell width apart, so the battery's reach bounds a sortie too.
    """
    drone = field.drone
    n = max(field.n_targets - 1, 1)
    dose = field.target_dose_l
    least = float(dose.min()) if dose.size else 0.0
    window = float(n)
    if drone.tank_l is not None and least > 0.0:
        window = min(window, drone.tank_l * (1 + LIMIT_RTOL) / least)
    if drone.battery_wh is not None and drone.has_energy_model:
        window = min(window, battery_reach_m(field) / field.cell_width_m + 1.0)
    return max(1, min(n, int(window)))


def resplit_time_s(
    field: Field, order: Sequence[int] | np.ndarray, window: int | None = None
) -> float:
    """Seconds an energy split of ``order`` (the start first) is expected to take.

    Its three parts, each at the rate last measured in this process (x 1.25): the sortie
    energies' build (:func:`agri_gym.energy_costs.estimated_build_s` of the order: its targets
    and its straight runs), their table (per target x ``window``) and the Bellman pass (per
    target). :func:`split_time_s` is the whole field's before any order is known.

    Args:
        field: the field (its drone's motion model).
        order: the start, then the targets to split, in order (a whole mission's or a part's).
        window: the most targets one sortie may hold; ``None``: :func:`energy_window`.
    """
    arr = np.asarray(order, dtype=np.int64)
    n = int(arr.size)
    reach = energy_window(field, arr) if window is None else max(int(window), 1)
    spread = 1.25 * (_rates["pass"] * n + _rates["table"] * n * reach)
    return spread + estimated_build_s(field, n, order=arr)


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


def battery_reach_m(field: Field) -> float:
    """The most metres one sortie can fly on ``battery_wh``: each costs at least its least power."""
    drone = field.drone
    return float(battery_j(drone) * drone.speed_mps / least_power_w(field))


def energy_window(field: Field, order: Sequence[int] | np.ndarray) -> int:
    """The most targets one sortie of ``order`` (the start first) can hold: tank and battery.

    By the tank (the most consecutive doses that fit it) and by the battery's reach: every metre
    costs at least ``least_power_w / V`` joules, so no sortie's legs between its targets are
    longer than ``battery * V / least_power_w``. O(n), no sortie energies needed.
    """
    drone = field.drone
    body = np.asarray(order, dtype=np.int64)[1:]
    m = body.size
    if m == 0:
        return 1
    tank = np.inf if drone.tank_l is None else drone.tank_l * (1 + LIMIT_RTOL)
    dose = np.concatenate([[0.0], np.cumsum(field.target_dose_l[field.target_position[body]])])
    reach = np.searchsorted(dose, dose + tank, side="right") - 1
    window = int((reach - np.arange(m + 1)).max(initial=1))
    if drone.battery_wh is not None and drone.has_energy_model and m > 1:
        most_m = battery_reach_m(field)
        prefix = np.concatenate([[0.0, 0.0], np.cumsum(field.leg_distances_m(body[:-1], body[1:]))])
        i = np.arange(1, m + 1)
        # prefix[j] - prefix[i]: the legs o_i .. o_j
        far = np.searchsorted(prefix, prefix[i] + most_m, side="right")
        window = min(window, int((far - i).max(initial=1)))
    return max(1, min(window, m))


def _energy_table(field: Field, arr: np.ndarray, window: int) -> np.ndarray:
    """``E[i, d]``: the energy of sortie ``o_i .. o_{i+d}`` for every ``d < window``."""
    priced = SortieEnergies(field, arr)
    t0 = time.perf_counter()
    out = priced.table(window)
    if arr.size >= _MEASURE_FROM:
        _rates["table"] = (time.perf_counter() - t0) / (arr.size * window)
    return out


def _bellman(
    field: Field,
    arr: np.ndarray,
    sortie: SortieCosts,
    *,
    energies: np.ndarray | None,
    by_energy: bool,
    most_w: float,
    window: int | None = None,
    first: bool = True,
) -> np.ndarray | None:
    """``came_from`` of the best split (``None`` if none fits), Bellman over the positions.

    ``energies`` (the sortie energy table) prices and limits the sorties by ``battery_wh``;
    without it, a positive ``most_w`` keeps only sorties whose time at that power fits the
    battery (a sufficient check), and ``most_w = 0`` ignores the battery in Wh (the relaxation).
    ``window`` caps the targets of a sortie; ``first=False``: the order's first sortie is not the
    mission's, so it does not carry the start's own dose.
    """
    t0 = time.perf_counter()
    drone = field.drone
    m = arr.size - 1
    pos = field.target_position
    dose = field.target_dose_l[pos[arr]]
    dose_prefix = np.concatenate([[0.0], np.cumsum(dose[1:])])  # o_1 .. o_k
    start_dose = float(dose[0]) if first else 0.0
    cap = m if window is None else max(1, int(window))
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
        j = j[:cap] if energies is None else j[: min(cap, energies.shape[1])]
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
    if m >= _MEASURE_FROM:
        _rates["pass"] = (time.perf_counter() - t0) / m + _rates["costs"]
    return came_from if np.isfinite(best[m]) else None


def _sortie_costs(field: Field, arr: np.ndarray) -> SortieCosts:
    """:class:`agri_gym.costs.SortieCosts` of ``arr``, its build's rate kept for the estimates."""
    t0 = time.perf_counter()
    out = SortieCosts(field, arr)
    if arr.size >= _MEASURE_FROM:
        _rates["costs"] = (time.perf_counter() - t0) / arr.size
    return out


def _sorties(arr: np.ndarray, came_from: np.ndarray) -> list[list[int]]:
    """The sorties of the split ``came_from`` of ``arr``, in order."""
    cuts: list[tuple[int, int]] = []
    end = arr.size - 1
    while end > 0:
        begin = int(came_from[end])
        cuts.append((begin, end))
        end = begin - 1
    return [[int(c) for c in arr[begin : end + 1]] for begin, end in reversed(cuts)]


def _flat_tour(field: Field, arr: np.ndarray, came_from: np.ndarray) -> tuple[int, ...]:
    tour = [field.start]
    for sortie in _sorties(arr, came_from):
        tour += [*sortie, field.start]
    return tuple(tour)


def split(
    field: Field,
    order: Sequence[int],
    *,
    objective: str = "time",
    deadline: float | None = None,
    window: int | None = None,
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
        window: ``None``, or the most targets a sortie may hold (a positive int): the split of
            a limited drone is then the least among the splits whose sorties hold at most
            ``window`` targets (its table and pass cost ~ targets x window).

    Returns:
        ``order`` itself when nothing is limited; otherwise the tour with the returns to the
        start inserted, ending at the start, of least mission time (or energy) among all
        splits of ``order`` that fit the tank, ``battery_s`` and ``battery_wh`` (without a
        deadline; with one, a valid split that may not be the least, see :func:`split_report`).

    Raises:
        ValueError: a malformed order or objective, or one no split can fly (its first target
            can't share a sortie with the start's own dose, say).
    """
    return split_report(field, order, objective=objective, deadline=deadline, window=window)[0]


def split_report(
    field: Field,
    order: Sequence[int],
    *,
    objective: str = "time",
    deadline: float | None = None,
    window: int | None = None,
) -> tuple[tuple[int, ...], str]:
    """:func:`split` and how it was found: ``(tour, how)``.

    ``how`` is ``"optimal"`` (the least mission time or energy), or, where the sortie energy
    table (:class:`agri_gym.energy_costs.SortieEnergies`, seconds at 1,000 targets) would not
    be built and passed by ``deadline`` (:func:`resplit_time_s` of the order), a fallback that
    is still valid: ``"fallback: time split"`` for ``objective="energy"`` (the split of least
    mission time, its energy as flown), ``"fallback: N sorties over battery_wh re-split (K
    exactly, C cut at the battery)"`` for ``objective="time"`` (the split without
    ``battery_wh``, its sorties over the battery re-split one by one: exactly, each by its own
    sortie energies, while the time lasts; else cut where the battery runs out, each piece
    priced exactly, or with ``battery_s`` keeping only sorties whose time at
    :func:`agri_gym.energy_costs.most_power_w` fits ``battery_wh``). Under
    ``objective="time"`` the split first ignores ``battery_wh`` and is optimal as it is when
    its sorties are within it (priced exactly), so the table is built only where the battery
    in Wh changes the split.

    Args:
        field: as :func:`split`.
        order: as :func:`split`.
        objective: as :func:`split`.
        deadline: as :func:`split`.
        window: as :func:`split`.

    Raises:
        ValueError: as :func:`split`, or a ``window`` that is not a positive int.
    """
    arr = _check_order(field, order)
    check_objective(objective, field)
    cap = _check_window(window)
    drone = field.drone
    if not drone.limited or arr.size == 1:
        plain = tuple(int(c) for c in arr) if not drone.limited else (field.start, field.start)
        return plain, "optimal"
    by_wh = drone.has_energy_model and drone.battery_wh is not None
    sortie = _sortie_costs(field, arr)

    def late() -> bool:
        # the table's build, the table and a pass over it: none stops at the deadline once begun
        return deadline is not None and time.perf_counter() + resplit_time_s(field, arr) > deadline

    def table() -> np.ndarray:
        reach = energy_window(field, arr)
        return _energy_table(field, arr, reach if cap is None else min(reach, cap))

    came: np.ndarray | None
    how = "optimal"
    if objective == "energy":
        if late():
            tour, _ = split_report(field, order, objective="time", deadline=deadline, window=window)
            return tour, "fallback: time split"
        came = _bellman(
            field, arr, sortie, energies=table(), by_energy=True, most_w=0.0, window=cap
        )
    else:
        came = _bellman(field, arr, sortie, energies=None, by_energy=False, most_w=0.0, window=cap)
        relaxed = [] if came is None else _sorties(arr, came)
        energies = sorties_energy_j(field, relaxed) if by_wh and relaxed else np.zeros(0)
        if by_wh and came is not None and (energies > battery_j(drone)).any():
            came = None
            if late() and deadline is not None:
                # anytime: the relaxed split's sorties kept where within battery_wh, the others
                # re-split one by one (exactly while the time lasts)
                repaired, exact, cut = _repair_by_sortie(field, relaxed, energies, deadline, cap)
                over = int((energies > battery_j(drone)).sum())
                tour = (field.start, *(c for s in repaired for c in [*s, field.start]))
                how = f"fallback: {over} sorties over battery_wh re-split ({exact} exactly"
                return tour, how + (f", {cut} cut at the battery)" if cut else ")")
            if came is None:
                how = "optimal"
                came = _bellman(
                    field, arr, sortie, energies=table(), by_energy=False, most_w=0.0, window=cap
                )
    if came is None:
        raise ValueError(
            "split: no split of this order fits the tank and the battery (its first target "
            "cannot share the first sortie with the start's own dose)"
        )
    return _flat_tour(field, arr, came), how


def _check_window(window: object) -> int | None:
    if window is None:
        return None
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ValueError(f"split: window must be None or a positive int, got {describe(window)}")
    return int(window)


def split_part(
    field: Field,
    cells: Sequence[int],
    *,
    first: bool,
    objective: str = "energy",
    window: int | None = None,
) -> list[list[int]]:
    """The optimal split of part of a mission: ``cells`` (in order) cut into sorties.

    A mission's energy is the sum of its sorties' (its time too, with a turnaround between two)
    and each sortie's depends only on its own cells, so the cells of some of a mission's sorties
    can be re-split on their own, the others kept: an anytime re-split when the whole order's
    would not end in time.

    Args:
        field: a field whose drone has a power model.
        cells: distinct targets (not the start), in the order they are flown.
        first: whether these cells begin the mission (their first sortie then also carries the
            start's own dose).
        objective: ``"energy"`` or ``"time"`` (every sortie within ``battery_wh`` either way).
        window: as :func:`split`.

    Returns:
        The sorties, each a list of cells, in order (every cell once).

    Raises:
        ValueError: repeated cells or the start among them, a bad ``objective`` or ``window``,
            or no split fits.
    """
    check_objective("energy", field)
    check_objective(objective)
    cap = _check_window(window)
    arr = np.concatenate([[field.start], cell_array(as_tour(list(cells)), field.n_cells)])
    pos = field.target_position
    if (arr < 0).any() or (pos[arr] < 0).any() or np.unique(arr).size != arr.size:
        raise ValueError("split_part: cells must be distinct targets other than the start")
    if arr.size == 1:
        return []
    came = _split_cells(field, arr, objective=objective, first=first, window=cap, most_w=0.0)
    if came is None:
        raise ValueError("split_part: no split of these cells fits the tank and the battery")
    return _sorties(arr, came)


def _split_cells(
    field: Field, arr: np.ndarray, *, objective: str, first: bool, window: int | None, most_w: float
) -> np.ndarray | None:
    """``came_from`` of the split of ``arr`` (the start first): by its table, or by ``most_w``.

    ``most_w = 0``: the sortie energy table prices and limits the sorties; else no table, and
    the battery in Wh is kept by the time at that power (the sufficient check).
    """
    reach = energy_window(field, arr)
    reach = reach if window is None else min(reach, window)
    energies = _energy_table(field, arr, reach) if most_w == 0.0 else None
    return _bellman(
        field,
        arr,
        _sortie_costs(field, arr),
        energies=energies,
        by_energy=objective == "energy",
        most_w=most_w,
        window=reach,
        first=first,
    )


def _repair_by_sortie(
    field: Field,
    sorties: list[list[int]],
    energies: np.ndarray,
    deadline: float,
    window: int | None,
) -> tuple[list[list[int]], int, int]:
    """The time split's sorties over ``battery_wh`` re-split one by one (an anytime repair).

    Each sortie over the battery has its cells split for time on their own: exactly (its own
    sortie energies) while that is expected to end by ``deadline``; else, without ``battery_s``,
    cut where the battery runs out (:func:`_cut_at_battery`, each piece priced exactly), and with
    it by the time at the most power (:func:`agri_gym.energy_costs.most_power_w`, no table).
    Returns the sorties and how many were re-split exactly and cut; each part is a valid split of
    its cells, so the mission is.
    """
    cap = battery_j(field.drone)
    most_w = most_power_w(field)
    out: list[list[int]] = []
    exact = cut = 0
    for k, (sortie, energy) in enumerate(zip(sorties, energies, strict=True)):
        if energy <= cap:
            out.append(sortie)
            continue
        arr = np.asarray([field.start, *sortie], dtype=np.int64)
        fits = time.perf_counter() + resplit_time_s(field, arr) <= deadline
        if not fits and field.drone.battery_s is None:
            out += _cut_at_battery(field, sortie, window)
            cut += 1
            continue
        came = _split_cells(
            field,
            arr,
            objective="time",
            first=k == 0,
            window=window,
            most_w=0.0 if fits else most_w,
        )
        if came is None and not fits:  # the sufficient check left no split: price it after all
            came = _split_cells(
                field, arr, objective="time", first=k == 0, window=window, most_w=0.0
            )
        if came is None:
            raise ValueError("split: a sortie of the time split has no split within the battery")
        exact += int(fits)
        out += _sorties(arr, came)
    return out, exact, cut


#: Prefixes of a sortie priced in one pass by :func:`_cut_at_battery`'s search.
CUT_CANDIDATES = 16


def _cut_at_battery(field: Field, sortie: list[int], window: int | None) -> list[list[int]]:
    """``sortie`` cut into consecutive pieces, each the longest prefix left within ``battery_wh``.

    The fewest cuts a greedy pass finds (fuller sorties: fewer turnarounds, as the time split
    wants), each piece priced by the scorer's own formula (:func:`agri_gym.energy_costs.
    sorties_energy_j`, :data:`CUT_CANDIDATES` prefixes a pass), so each is within the battery; the
    pieces of a sortie within the tank are too. A target alone always fits (a field where one
    does not is refused when it is built).
    """
    cap = battery_j(field.drone)
    most = len(sortie) if window is None else window
    out: list[list[int]] = []
    rest = list(sortie)
    while rest:
        lo, hi = 1, min(len(rest), most)  # rest[:lo] fits; no prefix longer than hi does
        while lo < hi:
            cand = np.unique(np.linspace(lo + 1, hi, min(CUT_CANDIDATES, hi - lo)).astype(np.int64))
            fit = sorties_energy_j(field, [rest[: int(c)] for c in cand]) <= cap
            lo = int(cand[fit].max()) if fit.any() else lo
            over = cand[~fit & (cand > lo)]
            hi = int(over.min()) - 1 if over.size else hi
            if not fit.any() and not over.size:
                break
        out.append(rest[:lo])
        rest = rest[lo:]
    return out
