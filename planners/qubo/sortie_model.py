"""Missions natively in the Amplify model: sorties as slots, the tank as inequality constraints.

Variables ``y[k, p, c]``: sortie ``k`` (``K`` of them) flies at its slot ``p`` (``P`` each) the
column ``c``, a target (the ``m`` targets besides the start) or one of ``K P - m`` *idle* tokens
(an idle slot: the sortie is over). The ``K P`` slots and the ``K P`` columns are one-hot both
ways (Amplify ``one_hot``), a permutation block that the local engine keeps feasible by its moves
(swaps, reversals, shifts) and Amplify AE takes natively. Objective, in seconds:

* out-leg ``t(station, c)`` on slot 0, leg ``t(c, c')`` between slots ``p, p + 1``, the leg home
  ``t(c, station)`` into an idle slot or from slot ``P - 1``; idle -> target costs ``big`` (a
  sortie is its first slots, then idle), idle -> idle nothing;
* ``turnaround_s`` per sortie that flies (a target on slot 0) less one, and ``big`` for an idle
  first sortie (it carries the start's dose).

So a feasible state's objective is exactly the mission time under ``motion="paper"`` (under
``"stop-and-turn"`` the legs are the same distance proxy as the path QUBO, and every sample is
scored exactly). The tank is ``K`` Amplify ``less_equal`` constraints on each sortie's dose
(integers: each dose rounded up, the tank down, to :data:`DOSE_UNITS` per smallest dose, so an
integer fit is a real fit), formulated with integer slack variables
(``penalty_formulation="IntegerVariable"``): Amplify AE takes them natively, and for the local
engine (quadratic, equality-only) Amplify turns them into penalty terms over binary slacks. The
battery (a quadratic inequality in these variables) is not in the model: a decoded mission with
a sortie over it is invalid, and the mission of the same visiting order split by
:func:`planners.split` is offered instead, labelled.

``K`` is the fewest sorties the tank and the battery allow (the count of
:func:`agri_gym.bounds.mission_lower_bound_s`) and one more (idle sorties merge away), each
solved with half the budget; ``P`` is the most targets one tank can hold (and at most ``m``).

``objective="energy"``: the same variables and constraints, every leg priced in joules at the
mass the drone is expected to carry at its slot (:func:`slot_masses_kg`, the proxy: a sortie is
expected to take off with ``L`` = the field's dose over ``K`` (at most the tank) and to spray
the mean dose ``d`` at each slot, so the leg out of slot ``p`` flies ``L - (p + 1) d`` litres
(never below 0), the out-leg all of ``L``, and every leg home lands empty, exactly), one
:func:`agri_gym.energy_costs.travel_energy_matrix` per slot mass; no turnaround term (the
station costs no energy). The time models are solved too; every decoded
sample of all four (and its visiting order split for energy by :func:`planners.split`) is
scored exactly by :func:`agri_gym.score_tour` and the least ``energy_wh`` kept.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from agri_gym.bounds import fewest_sorties
from agri_gym.costs import travel_time_matrix
from agri_gym.energy_costs import travel_energy_matrix
from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL
from agri_gym.tour import score_tour
from planners.missions.splitting import check_objective, split
from planners.qubo.slots import slot_block, slot_columns, slot_legs

__all__ = [
    "DOSE_UNITS",
    "MISSION_MAX_TARGETS",
    "MissionModel",
    "build_mission_model",
    "slot_masses_kg",
    "solve",
]

#: Integer dose units per smallest dose in the tank constraints (rounding loses < 1% per cell).
DOSE_UNITS = 100
#: Largest field (targets) planned by the native mission model; above, route first, split second.
MISSION_MAX_TARGETS = 16


@dataclass(frozen=True)
class MissionModel:
    """The Amplify mission model of one field and how to read its samples."""

    model: Any
    variables: Any
    others: tuple[int, ...]
    sorties: int
    slots: int

    @property
    def num_variables(self) -> int:
        """Binary slot variables (Amplify adds the tank's slack bits)."""
        return int(self.sorties * self.slots) ** 2

    def decode(self, field: Field, values: Any) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
        """``(tour, visiting order)`` of a sample; ``None`` if a slot or column breaks one-hot."""
        x = np.rint(np.asarray(self.variables.evaluate(values), dtype=np.float64)).astype(np.int8)
        return self.decode_array(field, x)

    def decode_array(
        self, field: Field, x: np.ndarray
    ) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
        """:meth:`decode` of the ``(K, P, K P)`` 0/1 array of the slot variables."""
        columns = slot_columns(x, self.sorties, self.slots, len(self.others))
        if columns is None:
            return None
        targets = field.targets
        tour = [field.start]
        order = [field.start]
        for k in range(self.sorties):
            cells = [int(targets[self.others[c]]) for c in columns[k]]
            if cells:
                tour += [*cells, field.start]
                order += cells
        return tuple(tour), tuple(order)


def _slots(field: Field, sorties: int, m: int) -> int:
    drone = field.drone
    if drone.tank_l is None:
        return min(m, 2 * math.ceil(m / sorties))
    dose = np.sort(field.target_dose_l)
    fits = int(np.searchsorted(np.cumsum(dose), drone.tank_l * (1 + LIMIT_RTOL), side="right"))
    return max(1, min(m, fits))


def slot_masses_kg(field: Field, sorties: int, slots: int) -> np.ndarray:
    """The energy model's mass proxy: ``[out-leg, leg out of slot 0, .., slot P - 2]`` (kg).

    A sortie is expected to take off with ``L`` = the field's dose over ``sorties`` (at most the
    tank) and to spray the mean dose at each slot (the module docstring).
    """
    drone = field.drone
    if drone.empty_mass_kg is None:
        raise ValueError("the energy model needs a drone with empty_mass_kg (a power model)")
    dose = field.target_dose_l
    load = float(dose.sum()) / sorties
    if drone.tank_l is not None:
        load = min(load, drone.tank_l)
    left = np.maximum(load - float(dose.mean()) * np.arange(slots), 0.0)
    return np.asarray(drone.empty_mass_kg + drone.liquid_density_kg_l * left, dtype=float)


def build_mission_model(
    field: Field, sorties: int, slots: int, objective: str = "time"
) -> MissionModel:
    """The Amplify model of ``field``'s mission with ``sorties`` sorties of ``slots`` slots.

    ``objective``: ``"time"`` (seconds, turnarounds included) or ``"energy"`` (joules at the
    slots' masses, :func:`slot_masses_kg`; no turnaround term).
    """
    import amplify

    check_objective(objective, field)
    if sorties < 1 or slots < 1:
        raise ValueError(f"sorties and slots must be >= 1, got {sorties}, {slots}")
    energy = objective == "energy"
    start = int(field.target_position[field.start])
    others = tuple(k for k in range(field.n_targets) if k != start)
    m = len(others)
    n_slots = sorties * slots
    if n_slots < m:
        raise ValueError(f"{sorties} sorties of {slots} slots cannot hold {m} targets")
    idx = np.asarray(others, dtype=np.int64)
    between: list[np.ndarray] | None = None
    if energy:
        masses = slot_masses_kg(field, sorties, slots)
        per_slot = [travel_energy_matrix(field, float(mass)) for mass in masses]
        empty = travel_energy_matrix(field, float(field.drone.empty_mass_kg))  # type: ignore[arg-type]
        turnaround = 0.0
        big = 2.0 * float(max(mat.max() for mat in per_slot))
        # the out-leg at the take-off mass, each leg at its slot's mass, every way home empty
        legs = slot_legs(per_slot[0], start, others, n_slots, big, home_times=empty)
        between = [
            slot_legs(mat, start, others, n_slots, big, home_times=empty).leg
            for mat in per_slot[1:]
        ]
    else:
        times = travel_time_matrix(field)
        turnaround = field.drone.turnaround_s
        big = 2.0 * float(times.max()) + turnaround
        legs = slot_legs(times, start, others, n_slots, big)
    # a sortie that flies costs a turnaround; an idle first one carries the start's dose
    idle_first = [big if k == 0 else 0.0 for k in range(sorties)]
    first = np.stack([legs.out + np.where(legs.flies, turnaround, e) for e in idle_first])
    y, total, constraints = slot_block(legs, first, sorties, slots, big, between=between)
    total = total - turnaround
    drone = field.drone
    if drone.tank_l is not None:
        dose = field.target_dose_l
        scale = DOSE_UNITS / float(dose.min())
        units = np.ceil(dose * scale - 1e-9).astype(np.int64)
        cap = math.floor(drone.tank_l * scale * (1 + LIMIT_RTOL))
        per_col = np.zeros(n_slots, dtype=np.int64)
        per_col[:m] = units[idx]
        # a slack unit is worth a dose unit's share of a leg: enough to keep the tank, not so
        # much that it flattens the tour's own costs
        weight = 4.0 * big / DOSE_UNITS**2
        for k in range(sorties):
            load = (y[k] * per_col[None, :]).sum()
            right = cap - (int(units[start]) if k == 0 else 0)
            constraints += weight * amplify.less_equal(
                load, right, label=f"tank sortie {k + 1}", penalty_formulation="IntegerVariable"
            )
    return MissionModel(amplify.Model(total, constraints), y, others, sorties, slots)


def solve(
    field: Field, client_for: Any, deadline: float, objective: str = "time"
) -> tuple[tuple[int, ...], dict[str, Any]]:
    """The best valid mission the model's samples give, and what happened (``info``).

    ``client_for(limit_s)`` makes the Amplify client with that search time. ``deadline`` is a
    ``time.perf_counter()`` value for the whole call. ``objective``: the model's legs and what
    ranks the scored samples (``mission_time_s`` or ``energy_wh``); with ``"energy"`` the time
    models are solved too (half the budget) and their samples ranked by energy with the
    others.
    """
    check_objective(objective, field)
    energy = objective == "energy"
    # amplify is the optional qubo extra
    import amplify

    m = field.n_targets - 1
    fewest = fewest_sorties(field)
    tried: list[dict[str, Any]] = []
    best: tuple[float, tuple[int, ...], str] | None = None
    counts = [k for k in (fewest, fewest + 1) if k <= m] or [1]
    models = [(k, objective) for k in counts]
    if energy:
        # the time models' samples too, ranked by energy: the energy proxy's masses can miss
        models += [(k, "time") for k in counts]
    for i, (sorties, model_objective) in enumerate(models):
        slots = _slots(field, sorties, m)
        if sorties * slots < m:
            slots = math.ceil(m / sorties)
        t0 = time.perf_counter()
        mm = build_mission_model(field, sorties, slots, model_objective)
        left = deadline - time.perf_counter()
        share = left / (len(models) - i)
        # Amplify's conversion and the decoding around the search (measured ~0.05 s at 16)
        limit = max(0.02, share - 0.05 - (time.perf_counter() - t0))
        result = amplify.solve(mm.model, client_for(limit), filter_solution=False)
        feasible = [sol for sol in result.solutions if sol.feasible]
        entry: dict[str, Any] = {
            "sorties": sorties,
            "objective": model_objective,
            "slots": slots,
            "num_variables": mm.num_variables,
            "intermediate_variables": len(result.intermediate.model.objective.variables),
            "num_solutions": len(result.solutions),
            "feasible_solutions": len(feasible),
            "solver_limit_s": limit,
        }
        for sol in feasible:
            decoded = mm.decode(field, sol.values)
            if decoded is None:
                continue
            tour, order = decoded
            candidates = [(tour, "native")]
            score = score_tour(field, tour)
            if not score.valid:
                candidates = []
            # an order no split can fly (its first target can't join the start's dose) has none
            with contextlib.suppress(ValueError):
                cut = split(field, order, objective=objective)
                candidates.append((cut, "split of the QUBO's order"))
            for cand, how in candidates:
                cand_score = score_tour(field, cand)
                key = _key(cand_score, energy)
                if cand_score.valid and (best is None or key < best[0]):
                    best = (key, cand, how)
            if score.valid:
                name = "best_native_wh" if energy else "best_native_s"
                entry[name] = min(entry.get(name, math.inf), _key(score, energy))
        tried.append(entry)
    info: dict[str, Any] = {"mission_models": tried, "mission_objective": objective}
    if best is None:
        info["feasible"] = False
        return (), info
    info.update(feasible=True, mission_from=best[2])
    info["energy_wh" if energy else "mission_time_s"] = best[0]
    return best[1], info


def _key(score: Any, energy: bool) -> float:
    """What ranks a scored mission: its ``energy_wh`` or its ``mission_time_s``."""
    if energy:
        return math.inf if score.energy_wh is None else float(score.energy_wh)
    return float(score.mission_time_s)
