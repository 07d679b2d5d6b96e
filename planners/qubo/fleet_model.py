"""A fleet natively in the Amplify model: the drone index in the variables (issue 22.2).

Variables ``y[k, p, c]``: drone ``k`` (``K`` of them) flies at its slot ``p`` (``P`` each) the
column ``c``, a target (the ``m`` targets besides the start) or one of ``K P - m`` *idle*
tokens (an idle slot: that drone's route is over): the permutation block of
:mod:`planners.qubo.slots`, the same as the sortie model's (:mod:`planners.qubo.sortie_model`)
with drones in place of sorties. ``K P`` squared binaries, nothing else (no slack bits).

Objective, in seconds on the travel-time matrix (:func:`agri_gym.costs.travel_time_matrix`,
read by the caller: index 0 the station):

* each drone's route: the out-leg ``t(station, c)`` on slot 0, the leg ``t(c, c')`` between
  slots ``p, p + 1`` and, for a ``closed`` model, the way home ``t(c, station)`` into an idle
  slot or from slot ``P - 1``; an idle drone costs nothing. The way home is priced as the
  drones' missions need it: a drone without a tank or battery limit ends its mission at its
  last target (:func:`agri_gym.score_tour` of an open path), so its route is open, the way
  home free (as the references' routes, :mod:`planners.fleet.native`); a drone that flies
  sorties ends each one, its last included, at the station, so its route is closed;
* the *balance* term ``balance_s * sum_k (L_k - m / K)^2``, ``L_k`` the drone's targets (a
  quadratic in ``y``).

The min-max makespan is not quadratic. The model balances the drones two ways: each drone has
only ``P = ceil(m / K) + slack`` slots (:data:`SLACK_SLOTS`), and the balance term (default
``balance_s``: the median over the targets of the travel time to their nearest other target,
so one target moved from the fuller drone to the emptier saves about what it costs to fly).
What minimises the sum of route times plus balance is not always the least makespan, so
:func:`solve_fleet_model` decodes every sample the engine returns, ranks them by their longest
route time (the sum, then the model's objective, breaking ties) and, given the caller's
pricing (the planner: each route cut into sorties by the optimal split, timed by the scorer's
numbers, so the motion model and the tank count), keeps the sample whose priced makespan is
least. The
tank and the battery are not in the model: the planner cuts each drone's route into sorties
afterwards (:mod:`planners.fleet.qubo_fleet`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.qubo.slots import slot_block, slot_columns, slot_legs

__all__ = [
    "FLEET_MAX_TARGETS",
    "SLACK_SLOTS",
    "FleetModel",
    "build_fleet_model",
    "default_balance_s",
    "fleet_slots",
    "solve_fleet_model",
]

#: Largest field (targets, the start included) ``make("qubo", n_drones=K)`` plans with the fleet
#: model; above, the decomposition (a giant tour, its min-max split): docs/fleet.md measures it.
FLEET_MAX_TARGETS = 16
#: Idle slots per drone beyond ``ceil(m / K)``: room for an uneven share, not for a lazy drone.
SLACK_SLOTS = 1


@dataclass(frozen=True)
class FleetModel:
    """The Amplify fleet model of one travel-time matrix and how to read its samples.

    Attributes:
        model: the ``amplify.Model``.
        variables: ``y``, the ``(K, P, K P)`` Amplify variable array.
        times_s: the travel times (index 0 the station, ``1 .. m`` the targets).
        drones: ``K``.
        slots: ``P``.
        balance_s: the balance term's weight (seconds per squared target).
        closed: whether a route's way home is priced.
    """

    model: Any
    variables: Any
    times_s: np.ndarray
    drones: int
    slots: int
    balance_s: float
    closed: bool

    @property
    def targets(self) -> int:
        """``m``: the targets besides the station."""
        return int(self.times_s.shape[0]) - 1

    @property
    def num_variables(self) -> int:
        """Binary variables: ``(K P)^2``."""
        return int(self.drones * self.slots) ** 2

    def decode(self, values: Any) -> list[list[int]] | None:
        """Each drone's route (matrix indices) of a sample; ``None`` if it breaks one-hot."""
        x = np.rint(np.asarray(self.variables.evaluate(values), dtype=np.float64))
        return self.decode_array(x)

    def decode_array(self, x: np.ndarray) -> list[list[int]] | None:
        """:meth:`decode` of the ``(K, P, K P)`` 0/1 array of the slot variables."""
        columns = slot_columns(x, self.drones, self.slots, self.targets)
        if columns is None:
            return None
        return [[c + 1 for c in cols] for cols in columns]

    def route_times_s(self, routes: Sequence[Sequence[int]]) -> list[float]:
        """Each route's travel time (station, its targets and, if closed, the station again)."""
        t = self.times_s
        if self.closed:
            return [float(t[[0, *r], [*r, 0]].sum()) if len(r) else 0.0 for r in routes]
        return [float(t[[0, *r[:-1]], r].sum()) if len(r) else 0.0 for r in routes]

    def objective_s(self, routes: Sequence[Sequence[int]]) -> float:
        """The model's objective of ``routes``: route times plus the balance term."""
        share = self.targets / self.drones
        balance = sum((len(r) - share) ** 2 for r in routes)
        return sum(self.route_times_s(routes)) + self.balance_s * balance


def fleet_slots(targets: int, drones: int, slack: int = SLACK_SLOTS) -> int:
    """``P``: ``ceil(m / K) + slack`` slots per drone, at most ``m``."""
    return max(1, min(targets, math.ceil(targets / drones) + slack))


def default_balance_s(times_s: np.ndarray) -> float:
    """The median over the targets of the travel time to their nearest other target."""
    t = np.asarray(times_s, dtype=np.float64)[1:, 1:]
    if t.shape[0] < 2:
        return 0.0
    t = t + np.diag(np.full(t.shape[0], np.inf))
    return float(np.median(t.min(axis=1)))


def build_fleet_model(
    times_s: np.ndarray,
    drones: int,
    *,
    slots: int | None = None,
    balance_s: float | None = None,
    closed: bool = True,
) -> FleetModel:
    """The Amplify fleet model (module docstring) of ``drones`` drones on ``times_s``.

    Args:
        times_s: ``(m + 1, m + 1)`` seconds, index 0 the station.
        drones: ``K``, 1 to ``m``.
        slots: ``P`` (default :func:`fleet_slots`); ``K P`` must hold the ``m`` targets.
        balance_s: the balance term's weight (default :func:`default_balance_s`; 0: none).
        closed: price each route's way home (drones that fly sorties); ``False``: open routes.

    Raises:
        ValueError: a matrix that is not square with a target, a bad ``drones``, ``slots`` or
            ``balance_s``.
    """
    # amplify is the optional qubo extra
    import amplify

    times = np.asarray(times_s, dtype=np.float64)
    if times.ndim != 2 or times.shape[0] != times.shape[1] or times.shape[0] < 2:
        raise ValueError(f"times_s must be a square matrix with a target, got {times.shape}")
    if not np.isfinite(times).all() or (times < 0).any():
        raise ValueError("times_s must hold finite, non-negative seconds")
    m = times.shape[0] - 1
    if isinstance(drones, bool) or not isinstance(drones, int) or not 1 <= drones <= m:
        raise ValueError(f"drones must be an int from 1 to the {m} targets, got {drones!r}")
    slots = fleet_slots(m, drones) if slots is None else slots
    if isinstance(slots, bool) or not isinstance(slots, int) or drones * slots < m:
        raise ValueError(f"{drones} drones of {slots!r} slots cannot hold {m} targets")
    balance = default_balance_s(times) if balance_s is None else balance_s
    if not isinstance(balance, int | float) or not math.isfinite(balance) or balance < 0:
        raise ValueError(f"balance_s must be a finite number >= 0, got {balance_s!r}")
    if not isinstance(closed, bool):
        raise TypeError(f"closed must be a bool, got {type(closed).__name__}")
    n_slots = drones * slots
    big = 2.0 * float(times.max()) + 1.0
    # open routes: the way home is free (into an idle slot and from the last slot)
    home = None if closed else np.zeros_like(times)
    legs = slot_legs(times, 0, range(1, m + 1), n_slots, big, home_times=home)
    first = np.tile(legs.out, (drones, 1))
    y, objective, constraints = slot_block(legs, first, drones, slots, big)
    if balance > 0:
        share = m / drones
        for k in range(drones):
            load = y[k, :, :m].sum()
            objective += float(balance) * (load - share) * (load - share)
    return FleetModel(
        amplify.Model(objective, constraints), y, times, drones, slots, float(balance), closed
    )


def solve_fleet_model(
    fm: FleetModel,
    client: Any,
    *,
    price: Callable[[list[list[int]]], float] | None = None,
    deadline: float | None = None,
) -> tuple[list[list[list[int]]], dict[str, Any]]:
    """The engine's distinct samples as routes, best first, and what happened.

    Args:
        fm: the model (:func:`build_fleet_model`).
        client: an Amplify client (the local engine's or Amplify AE's) with its search time.
        price: the makespan of a sample's routes as the caller flies them (the planner: each
            route's best cut into sorties, timed by the scorer's numbers); the samples are
            priced in the order of their longest route time until ``deadline``, the priced
            ones first by price. ``None``: the longest route time decides.
        deadline: a ``time.perf_counter()`` value that ends the pricing (``None``: price all).

    Returns:
        ``(ranked, info)``: each kept sample's routes, one per drone (matrix indices, the
        station left out), best first (empty when no sample keeps the one-hot block), and the
        solve's figures (of the best).
    """
    # amplify is the optional qubo extra
    import amplify

    result = amplify.solve(fm.model, client, filter_solution=False)
    ranked: dict[tuple[tuple[int, ...], ...], tuple[float, float, float]] = {}
    for sol in result.solutions:
        routes = fm.decode(sol.values) if sol.feasible else None
        if routes is None:
            continue
        times = fm.route_times_s(routes)
        ranked[tuple(tuple(r) for r in routes)] = (max(times), sum(times), fm.objective_s(routes))
    info: dict[str, Any] = {
        "drones": fm.drones,
        "slots": fm.slots,
        "num_variables": fm.num_variables,
        "balance_s": fm.balance_s,
        "closed": fm.closed,
        "num_solutions": len(result.solutions),
        "feasible_solutions": sum(1 for sol in result.solutions if sol.feasible),
        "distinct_samples": len(ranked),
    }
    if not ranked:
        return [], {**info, "fallback": "no sample kept one-hot"}
    order = sorted(ranked, key=lambda r: ranked[r])
    if price is not None:
        priced: list[tuple[float, tuple[float, float, float], tuple[tuple[int, ...], ...]]] = []
        for routes_key in order:
            if priced and deadline is not None and time.perf_counter() > deadline:
                break
            priced.append((price([list(r) for r in routes_key]), ranked[routes_key], routes_key))
        priced.sort()
        order = [key for *_, key in priced] + order[len(priced) :]
        info.update(priced_samples=len(priced), priced_makespan_s=priced[0][0])
    best = order[0]
    info.update(
        longest_route_s=ranked[best][0],
        routes_sum_s=ranked[best][1],
        objective_s=ranked[best][2],
        least_objective_s=min(v[2] for v in ranked.values()),
    )
    return [[list(r) for r in key] for key in order], info
