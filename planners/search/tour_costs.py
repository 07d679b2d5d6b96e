"""Costs of many tours at once: the fitness and acceptance test of the searches.

The sum of leg costs under the paper's model (exact on the dense matrix, or on the candidate
lists and geometry above it), the exact :func:`agri_gym.costs.tour_time_s` under stop-and-turn,
or (``objective="energy"``, loops home) the exact sortie energy
(:func:`agri_gym.energy_costs.sorties_energy_j`) under either model.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from agri_gym.costs import tour_time_s
from agri_gym.energy_costs import sorties_energy_j
from agri_gym.field import Field
from planners.search import moves_kernels as _moves_kernels
from planners.search.legs import LegCosts

__all__ = ["LegSumCost", "LoopEnergyCost", "MotionCost", "TourCost", "make_tour_cost"]

# numba dispatchers: their call signatures are invisible to mypy.
moves_kernels: Any = _moves_kernels


class TourCost(Protocol):
    """Cost of many tours at once: rows of target positions, start first; lower is better."""

    unit: str

    def __call__(self, tours: np.ndarray) -> np.ndarray:
        """One cost per row."""
        ...


class LegSumCost:
    """The sum of the tour's leg costs, exact: seconds (dense) or metres (above the limit).

    ``closed``: the tour is a loop, and its leg home (last target to the start) counts too.
    """

    def __init__(self, field: Field, legs: LegCosts, closed: bool = False) -> None:
        self.field = field
        self.legs = legs
        self.closed = closed
        self.unit = "s" if legs.dense.shape[0] else "m"

    def __call__(self, tours: np.ndarray) -> np.ndarray:
        """Exact leg sums; without a dense matrix, legs off the candidate lists are looked up."""
        tours = np.ascontiguousarray(tours, dtype=np.int64)
        if self.closed:
            tours = np.concatenate([tours, tours[:, :1]], axis=1)
        if self.legs.dense.shape[0]:
            out: np.ndarray = moves_kernels.proxy_costs(*self.legs.args(), tours)
            return out
        a, b = tours[:, :-1].ravel(), tours[:, 1:].ravel()
        hit = self.legs.cand[a] == b[:, None]
        in_list = hit.any(axis=1)
        leg = np.where(in_list, (self.legs.cand_t[a] * hit).sum(axis=1), 0.0)
        far = np.flatnonzero(~in_list)
        if far.size:
            targets = self.field.targets
            leg[far] = self.field.leg_distances_m(targets[a[far]], targets[b[far]])
        total: np.ndarray = leg.reshape(tours.shape[0], -1).sum(axis=1)
        return total


class MotionCost:
    """The exact flight time under the field's motion model (:func:`motion.tour_time_s`)."""

    unit = "s"

    def __init__(self, field: Field) -> None:
        self.field = field

    def __call__(self, tours: np.ndarray) -> np.ndarray:
        """One :func:`agri_gym.costs.tour_time_s` per row."""
        targets = self.field.targets
        rows = np.asarray(tours, dtype=np.int64)
        return np.array([tour_time_s(self.field, targets[row]) for row in rows])


class LoopEnergyCost:
    """The exact energy (J) of each loop flown as one sortie (:func:`sorties_energy_j`).

    Each row is a loop from the start back to it; it takes off with the litres of its cells and
    lands empty, priced as the scorer prices a sortie (both motion models), all rows in one pass.
    """

    unit = "J"

    def __init__(self, field: Field) -> None:
        self.field = field

    def __call__(self, tours: np.ndarray) -> np.ndarray:
        """One sortie energy per row (a row of the start alone costs 0)."""
        rows = np.asarray(tours, dtype=np.int64)
        targets = self.field.targets
        start = self.field.start
        out = np.zeros(rows.shape[0])
        sorties = [[int(c) for c in targets[row] if int(c) != start] for row in rows]
        some = [k for k, s in enumerate(sorties) if s]
        if some:
            out[some] = sorties_energy_j(self.field, [sorties[k] for k in some])
        return out


def make_tour_cost(
    field: Field, legs: LegCosts, closed: bool = False, objective: str = "time"
) -> TourCost:
    """The GA's fitness for ``field`` (the one place to plug another motion model's cost).

    Under stop-and-turn the exact :func:`agri_gym.costs.tour_time_s`; the operators still
    steer by leg costs, the selection and the reported best use this. ``closed`` (a loop home,
    a sortie) is the paper's model only for time; ``objective="energy"`` (closed loops only)
    is :class:`LoopEnergyCost` under either model.

    Raises:
        ValueError: ``closed`` under stop-and-turn for time, or ``"energy"`` on an open tour.
    """
    if objective == "energy":
        if not closed:
            raise ValueError("objective='energy' prices loops home (sorties): closed=True")
        return LoopEnergyCost(field)
    if field.drone.motion == "stop-and-turn":
        if closed:
            raise ValueError("closed loops are planned under the paper's motion model only")
        return MotionCost(field)
    return LegSumCost(field, legs, closed)
