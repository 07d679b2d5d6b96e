"""Planners: every solver behind one interface, ``planners.make(name, **params)``.

Each planner is a class with ``plan(field, *, seed=None, time_limit_s=None) -> PlanResult``
(:class:`Planner`). The registry maps a name to its class; :func:`make` builds it with the
given settings and extends it to fly sorties when the field's tank or battery binds
(:func:`planners.missions.with_limits`). A registry name gives the project's best configuration
of that planner (``tests/test_defaults.py``); :data:`VARIANTS` are labelled configurations, the
paper's exact settings among them (``ga-paper``, ``sa-paper``, ``qubo-paper``), which the
paper-reproduction bench runs. Heavy optional dependencies (amplify, torch,
stable-baselines3, pygad, ortools, elkai, fast_tsp, pyvrp, dwave-samplers) are imported by the
functions that use them, so ``import planners`` works with only the core installed.

Rooms, lowest first: :mod:`~planners.base` (the interface), :mod:`~planners.engine` (the
annealer; imports nothing else of ``planners``), :mod:`~planners.search` (the shared local
search), :mod:`~planners.missions` (sorties), :mod:`~planners.reference` (proven optima and
peers), :mod:`~planners.decompose` (the QUBO decomposition), :mod:`~planners.qubo`,
:mod:`~planners.ga`, :mod:`~planners.rl`; on top :mod:`~planners.bench` and
:mod:`~planners.cli`, which nothing imports.
"""

from __future__ import annotations

from typing import Any, cast

from agri_gym.checks import describe
from agri_gym.costs import warm_geometry
from agri_gym.field import Field
from agri_gym.fleet import FleetSpec
from planners import mtsp
from planners.base import Planner, PlanResult, Stopwatch, check_settings, default_budget_s
from planners.engine import engine_client
from planners.fleet import FleetPlanner, check_fleet
from planners.fleet.mtsp_fleet import FleetMTSPPlanner
from planners.fleet.qubo_fleet import QuboFleetPlanner
from planners.ga import PAPER_PARAMS as GA_PAPER_PARAMS
from planners.ga import GAPlanner
from planners.missions import (
    EnergyObjective,
    improve_mission,
    route_first_split_second,
    split,
    with_limits,
)
from planners.missions.splitting import check_objective
from planners.qubo import QUBO_PAPER_PARAMS, SA_PAPER_PARAMS, QuboPlanner, SAPlanner
from planners.reference import (
    ExactPlanner,
    FastTSPPlanner,
    GreedyPlanner,
    LKHPlanner,
    ORToolsPlanner,
    PyVRPPlanner,
    SerpentinePlanner,
)
from planners.reference.ortools_span import ORToolsSpanPlanner
from planners.reference.pyvrp_fleet import PyVRPFleetPlanner
from planners.rl import RLPlanner
from planners.rl.fleet import DEFAULT_ROUTE_FIRST_ABOVE, SharedPolicyFleetPlanner

__all__ = [
    "FLEET_PLANNERS",
    "REGISTRY",
    "VARIANTS",
    "ExactPlanner",
    "FastTSPPlanner",
    "FleetMTSPPlanner",
    "FleetPlanner",
    "GAPlanner",
    "GreedyPlanner",
    "LKHPlanner",
    "ORToolsPlanner",
    "PlanResult",
    "Planner",
    "PyVRPPlanner",
    "QuboPlanner",
    "RLPlanner",
    "SAPlanner",
    "SerpentinePlanner",
    "Stopwatch",
    "available",
    "default_budget_s",
    "engine_client",
    "improve_mission",
    "make",
    "mtsp",
    "plan_fleet",
    "resolve",
    "route_first_split_second",
    "split",
    "with_limits",
]

#: name -> planner class; ``make(name, **params)`` calls it with the params.
REGISTRY: dict[str, type] = {
    "qubo": QuboPlanner,
    "sa": SAPlanner,
    "ga": GAPlanner,
    "rl": RLPlanner,
    "serpentine": SerpentinePlanner,
    "greedy": GreedyPlanner,
    "exact": ExactPlanner,
    "lkh": LKHPlanner,
    "fast-tsp": FastTSPPlanner,
    "ortools": ORToolsPlanner,
    "pyvrp": PyVRPPlanner,
}


#: Planners that route K drones natively (the min-max mTSP search and the two references of
#: issue 22.3), built with ``make(name, n_drones=K)``.
FLEET_PLANNERS: dict[str, type] = {
    "fleet-mtsp": FleetMTSPPlanner,
    "fleet-ortools": ORToolsSpanPlanner,
    "fleet-pyvrp": PyVRPFleetPlanner,
    # the physics policy flying each drone in the fleet env (issue 24.5)
    "rl-fleet": SharedPolicyFleetPlanner,
}


#: Labelled variants: name -> (registry name, the settings it fixes). ``make(variant, **params)``
#: builds the registry planner with those settings, ``params`` on top.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "ga-paper": ("ga", GA_PAPER_PARAMS),
    "sa-paper": ("sa", SA_PAPER_PARAMS),
    "qubo-paper": ("qubo", QUBO_PAPER_PARAMS),
    # the learned policy alone: its tour as rolled out, without the default's polish
    "rl-policy": ("rl", {"polish": None}),
}


def available() -> list[str]:
    """Names accepted by :func:`make`: the registry's and the labelled variants."""
    return sorted([*REGISTRY, *VARIANTS])


def resolve(name: str) -> tuple[str, dict[str, Any]]:
    """The registry name and fixed settings behind ``name`` (a registry name: no settings).

    Raises:
        ValueError: ``name`` is neither a registry name nor a variant (the message lists them).
    """
    if isinstance(name, str) and name in VARIANTS:
        base, fixed = VARIANTS[name]
        return base, dict(fixed)
    if not isinstance(name, str) or name not in REGISTRY:
        names = ", ".join([*available(), *FLEET_PLANNERS])
        raise ValueError(f"unknown planner {describe(name)}; available: {names}")
    return name, {}


def make(
    name: str, *, n_drones: int | None = None, fleet: FleetSpec | None = None, **params: Any
) -> Planner:
    """Build a planner by registry name or variant, e.g. ``make("qubo", backend="local")``.

    A registry name gives the project's best configuration of that planner; a variant of
    :data:`VARIANTS` (``"ga-paper"``) its fixed settings, which ``params`` may override.
    Every planner that does not model sorties itself gets route-first, split-second for tank
    and battery limits (:func:`planners.missions.with_limits`). ``objective="energy"`` (the
    default is ``"time"``) makes any planner minimise the mission's energy: its mission re-split
    for energy and its sorties polished by payload (:class:`planners.missions.EnergyObjective`).
    With ``n_drones=K`` (or a ``fleet``) it plans one mission per drone
    (:class:`planners.fleet.FleetPlanner`: a giant tour, its min-max split, moves, a conflict-free
    stagger; for ``"qubo"`` on small fields :class:`planners.fleet.qubo_fleet.QuboFleetPlanner`,
    the fleet QUBO; for the default ``"rl"`` (no settings but ``threads``)
    :class:`planners.rl.fleet.SharedPolicyFleetPlanner`, the physics policy flying every drone
    up to :data:`planners.rl.fleet.DEFAULT_ROUTE_FIRST_ABOVE` targets); its result's ``tours``
    holds one tour per drone and ``start_s`` their take-off times. ``n_drones=1`` is the planner
    itself.
    """
    if fleet is not None and not isinstance(fleet, FleetSpec):
        raise TypeError(f"fleet must be a FleetSpec or None, got {type(fleet).__name__}")
    warm_geometry()  # the fields' distance kernels load here, not in a plan()'s budget
    if isinstance(name, str) and name in FLEET_PLANNERS:
        check_settings(name, FLEET_PLANNERS[name], params)
        k = n_drones if n_drones is not None else (fleet.n_drones if fleet else 1)
        reference: Planner = FLEET_PLANNERS[name](n_drones=k, fleet=fleet, **params)
        return reference
    base, fixed = resolve(name)
    objective = check_objective(params.pop("objective", "time"))
    settings = {**fixed, **params}
    check_settings(name, REGISTRY[base], settings)
    spec = None
    if n_drones is not None or fleet is not None:
        spec = check_fleet(n_drones if n_drones is not None else fleet.n_drones, fleet)  # type: ignore[union-attr]
    default_rl = base == "rl" and objective == "time" and set(settings) <= {"threads"}
    if default_rl and spec is not None and spec.n_drones > 1:
        # the default rl's fleet: the shared physics policy where it was measured ahead of the
        # route-first plan (docs/rl.md), that plan on big fields and the canvas's fields
        shared = SharedPolicyFleetPlanner(
            spec.n_drones,
            spec,
            route_first_above=DEFAULT_ROUTE_FIRST_ABOVE,
            route_first_canvas=True,
            **settings,
        )
        return cast(Planner, shared)  # its name is a ClassVar, as the other fleet planners'
    # a planner that plans the objective itself (exact) gets it; the others are wrapped, and
    # those that plan their mission for it (``plans_objectives``: ga, qubo) get it too
    native = objective in getattr(REGISTRY[base], "native_objectives", ()) and objective != "time"
    plans = objective in getattr(REGISTRY[base], "plans_objectives", ()) and objective != "time"
    if native or plans:
        settings["objective"] = objective
    inner = REGISTRY[base](**settings)
    planner: Planner = with_limits(inner)
    if objective == "energy" and not native:
        planner = EnergyObjective(planner)
    if spec is None:
        return planner
    if spec.n_drones == 1 and fleet is None:
        return planner
    if isinstance(inner, QuboPlanner) and objective == "time":
        # the fleet QUBO on small fields, this FleetPlanner (the decomposition) above
        decomposition = FleetPlanner(planner, spec.n_drones, spec)
        qubo_fleet = QuboFleetPlanner(spec.n_drones, spec, qubo=inner, decomposition=decomposition)
        return cast(Planner, qubo_fleet)  # its name is a ClassVar, as the other fleet planners'
    return FleetPlanner(planner, spec.n_drones, spec)


def plan_fleet(
    field: Field,
    planner_name: str,
    n_drones: int,
    *,
    seed: int | None = None,
    time_limit_s: float | None = None,
    fleet: FleetSpec | None = None,
    **params: Any,
) -> PlanResult:
    """Plan ``n_drones`` missions of ``field`` with the registered ``planner_name`` (the CLI's).

    Args:
        field: the field.
        planner_name: a name of :func:`available` (``fleet-ortools``/``fleet-pyvrp`` included).
        n_drones: the drones (1 .. the field's targets besides the start).
        seed: the plan's seed.
        time_limit_s: the whole call's wall-clock budget.
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``).
        params: the planner's own settings.

    Returns:
        A :class:`PlanResult` whose ``tours`` holds one tour per drone, ``start_s`` their
        take-offs; ``agri_gym.score_fleet`` scores it.
    """
    planner = make(planner_name, n_drones=n_drones, fleet=fleet, **params)
    return planner.plan(field, seed=seed, time_limit_s=time_limit_s)
