"""Routes as slots: the permutation block the sortie model and the fleet model share.

``G`` routes (sorties of one drone, or drones of a fleet) of ``P`` slots each; variables
``y[g, p, c]``: route ``g`` flies at its slot ``p`` the column ``c``, one of the ``m`` targets
besides the start (columns ``0 .. m - 1``) or one of the ``G P - m`` *idle* tokens (columns
``m ..``: an idle slot, the route is over). The ``G P`` slots and the ``G P`` columns are
one-hot both ways (Amplify ``one_hot``): a permutation block that the local engine keeps
feasible by its moves and Amplify AE takes natively. The legs between slots, in seconds from
:func:`agri_gym.costs.travel_time_matrix`: target -> target its travel time, target -> idle the
way home, idle -> target ``idle_then_target_s`` (a route is its first slots, then idle),
idle -> idle nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["SlotLegs", "slot_block", "slot_columns", "slot_legs"]


@dataclass(frozen=True)
class SlotLegs:
    """The costs of the slot model, by column (targets first, then the idle tokens).

    Attributes:
        leg: ``(G P, G P)`` seconds from the column on slot ``p`` to the one on ``p + 1``.
        out: ``(G P,)`` the out-leg from the station (0 for an idle token).
        home: ``(G P,)`` the way home (0 for an idle token).
        flies: ``(G P,)`` whether the column is a target.
    """

    leg: np.ndarray
    out: np.ndarray
    home: np.ndarray
    flies: np.ndarray


def slot_legs(
    times: np.ndarray,
    start: int,
    others: Sequence[int],
    n_slots: int,
    idle_then_target_s: float,
    home_times: np.ndarray | None = None,
) -> SlotLegs:
    """The slot model's legs (module docstring) on the travel-time matrix ``times``.

    Args:
        times: seconds between targets (matrix index order); any leg cost of that shape (the
            sortie model's energy objective gives joules at a mass).
        start: the station's index in ``times``.
        others: the indices of the ``m`` targets besides the start (the target columns).
        n_slots: ``G P`` (at least ``m``).
        idle_then_target_s: the cost of a target after an idle slot (large: a route is a prefix).
        home_times: the ways home's costs, if not ``times``'s (the energy objective's: empty).
    """
    home_of = times if home_times is None else home_times
    idx = np.asarray(others, dtype=np.int64)
    m = len(idx)
    leg = np.zeros((n_slots, n_slots))
    leg[:m, :m] = times[np.ix_(idx, idx)]
    leg[:m, m:] = home_of[idx, start][:, None]
    leg[m:, :m] = idle_then_target_s
    out = np.zeros(n_slots)
    out[:m] = times[start, idx]
    home = np.zeros(n_slots)
    home[:m] = home_of[idx, start]
    return SlotLegs(leg, out, home, np.arange(n_slots) < m)


def slot_block(
    legs: SlotLegs,
    first: np.ndarray,
    routes: int,
    slots: int,
    one_hot_weight: float,
    between: Sequence[np.ndarray] | None = None,
) -> tuple[Any, Any, Any]:
    """``(y, objective, one-hot constraints)`` of ``routes`` routes of ``slots`` slots.

    Args:
        legs: the legs (:func:`slot_legs`, with ``routes * slots`` columns).
        first: ``(routes, G P)`` the cost of each column on a route's slot 0 (its out-leg and
            whatever the caller prices there).
        routes: ``G``.
        slots: ``P``.
        one_hot_weight: the weight of each one-hot constraint (Amplify's penalty scale).
        between: ``slots - 1`` leg matrices, one per pair of slots ``p, p + 1``, where the legs
            depend on the slot (the energy objective's masses); ``None``: ``legs.leg`` for all.
    """
    # amplify is the optional qubo extra
    import amplify

    n_slots = routes * slots
    gen = amplify.VariableGenerator()
    y = gen.array("Binary", shape=(routes, slots, n_slots))
    objective: Any = 0.0
    for g in range(routes):
        objective += (y[g, 0] * first[g]).sum() + (y[g, slots - 1] * legs.home).sum()
        for p in range(slots - 1):
            leg = legs.leg if between is None else between[p]
            objective += amplify.einsum("i,ij,j->", y[g, p], leg, y[g, p + 1])
    flat = y.reshape(n_slots, n_slots)
    constraints = one_hot_weight * (amplify.one_hot(flat, axis=1) + amplify.one_hot(flat, axis=0))
    return y, objective, constraints


def slot_columns(x: np.ndarray, routes: int, slots: int, m: int) -> list[list[int]] | None:
    """Each route's target columns in slot order; ``None`` if a slot or column breaks one-hot.

    Args:
        x: the ``(routes, slots, routes * slots)`` 0/1 values of ``y`` (any shape that size).
        routes: ``G``.
        slots: ``P``.
        m: the target columns (the others are idle tokens).
    """
    x = np.asarray(x, dtype=np.int8).reshape(routes, slots, -1)
    flat = x.reshape(routes * slots, -1)
    if (flat.sum(axis=1) != 1).any() or (flat.sum(axis=0) != 1).any():
        return None
    cols = np.argmax(x, axis=2)
    return [[int(c) for c in cols[g].tolist() if c < m] for g in range(routes)]
