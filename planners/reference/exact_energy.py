"""Proven minimum-energy missions: every feasible sortie order priced, then the best partition.

A mission's energy is the sum of its sorties' energies, and each sortie's energy depends only on
its own cells and their order (it takes off with exactly its liquid and lands empty; the start's
dose is sprayed at take-off and changes no leg's mass). So the least-energy mission is, exactly:

1. for every subset ``T`` of the targets besides the start that fits the tank, the least energy
   of a sortie flying ``T`` in any order that keeps the battery (``battery_wh`` as the split fills
   it, :func:`agri_gym.energy_costs.battery_j`, and ``battery_s``): every order of ``T`` is
   priced by the scorer's own formula (:func:`agri_gym.energy_costs.sorties_energy_j`, both
   motion models), so nothing is approximated;
2. the partition of :func:`planners.reference.exact_sorties.best_partition` over those costs (the
   station costs time, not energy: no turnaround term).

Step 1 enumerates ``sum over feasible T of |T|!`` orders, which the tank keeps small on the
instances the time solver proves (a tank of 4-5 cells at 12-14 targets: 10^4-10^5 orders);
:func:`energy_order_count` gives the count before any work, and the planner
(``planners.make("exact", objective="energy")``) runs this only below its ``energy_max_orders``.
Tested against every visiting order x :func:`planners.split` ``(objective="energy")`` in
``tests/test_exact_energy.py``.
"""

from __future__ import annotations

import itertools
import math
import sys
import time

import numpy as np

from agri_gym.costs import SortieCosts
from agri_gym.energy_costs import battery_j, sorties_energy_j
from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL
from planners.reference.exact_sorties import best_partition, tank_masks

__all__ = ["MAX_TARGETS", "PRICE_CHUNK", "energy_order_count", "optimal_energy_mission"]

#: Most targets besides the start whose subsets :func:`energy_order_count` lists.
MAX_TARGETS = 20
#: Sortie orders priced per call of :func:`agri_gym.energy_costs.sorties_energy_j`.
PRICE_CHUNK = 20_000


def _others(field: Field) -> np.ndarray:
    start = int(field.target_position[field.start])
    return np.array([k for k in range(field.n_targets) if k != start], dtype=np.int64)


def _popcount(masks: np.ndarray) -> np.ndarray:
    bits = np.zeros(masks.shape, dtype=np.int64)
    rest = masks.copy()
    while rest.any():
        bits += rest & 1
        rest >>= 1
    return bits


def energy_order_count(field: Field) -> int:
    """How many sortie orders :func:`optimal_energy_mission` prices on ``field`` (its work)."""
    others = _others(field)
    if others.size > MAX_TARGETS:
        return sys.maxsize  # not enumerated: 2^m subsets would not fit in memory
    ok, _ = tank_masks(field, others)
    sizes = _popcount(np.flatnonzero(ok))
    return int(sum(math.factorial(int(k)) for k in sizes))


def _sortie_time_s(field: Field, cells: np.ndarray) -> float:
    order = np.concatenate([[field.start], cells]).astype(np.int64)
    return float(SortieCosts(field, order).times(1, np.array([cells.size]))[0])


def _best_orders(
    field: Field, others: np.ndarray, ok: np.ndarray, deadline: float | None
) -> tuple[np.ndarray, dict[int, np.ndarray]] | None:
    """The least energy (J) of each subset's feasible orders, and that order (target cells)."""
    drone = field.drone
    cap_j = battery_j(drone)
    cap_s = None if drone.battery_s is None else drone.battery_s * (1 + LIMIT_RTOL)
    best = np.full(ok.shape[0], np.inf)
    order_of: dict[int, np.ndarray] = {}
    masks = np.flatnonzero(ok)
    sizes = _popcount(masks)
    cells_of = field.targets[others]
    for k in np.unique(sizes).tolist():
        group = masks[sizes == k]
        bits = (group[:, None] >> np.arange(others.size)[None, :]) & 1
        members = np.nonzero(bits)[1].reshape(group.size, k)  # each subset's bit positions
        perms = np.array(list(itertools.permutations(range(k))), dtype=np.int64)
        seqs = cells_of[members[:, perms]]  # (subsets, k!, k) target cells
        flat = seqs.reshape(-1, k)
        energy = np.empty(flat.shape[0])
        for lo in range(0, flat.shape[0], PRICE_CHUNK):
            if deadline is not None and time.perf_counter() > deadline:
                return None
            energy[lo : lo + PRICE_CHUNK] = sorties_energy_j(field, flat[lo : lo + PRICE_CHUNK])
        energy = np.where(energy <= cap_j, energy, np.inf).reshape(group.size, -1)
        rank = np.argsort(energy, axis=1, kind="stable")
        for g, mask in enumerate(group.tolist()):
            for p in rank[g].tolist():
                if not np.isfinite(energy[g, p]):
                    break
                # the least-energy order that also keeps the battery in seconds
                if cap_s is None or _sortie_time_s(field, seqs[g, p]) <= cap_s:
                    best[mask], order_of[mask] = energy[g, p], seqs[g, p]
                    break
    return best, order_of


def optimal_energy_mission(field: Field, deadline: float | None = None) -> tuple[int, ...] | None:
    """The least-energy mission as a flat tour (start first, returns inserted, ending at it).

    Args:
        field: a field whose drone has a power model and a tank or battery, serviceable.
        deadline: a ``time.perf_counter()`` value; ``None`` is returned once it passes.

    Raises:
        ValueError: the drone has no limit or no power model, or no mission fits its limits.
    """
    drone = field.drone
    if not drone.limited or not drone.has_energy_model:
        raise ValueError(
            "optimal_energy_mission: the field's drone needs a tank or battery and a power model"
        )
    others = _others(field)
    if others.size == 0:
        return (field.start,)
    ok, ok_first = tank_masks(field, others)
    found = _best_orders(field, others, ok, deadline)
    if found is None:
        return None
    best, order_of = found
    sorties = best_partition(best, np.where(ok_first, best, np.inf), deadline)
    if sorties is None:
        return None
    tour = [field.start]
    for mask in sorties:
        tour.extend(int(c) for c in order_of[mask])
        tour.append(field.start)
    return tuple(tour)
