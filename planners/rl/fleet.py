"""``rl-fleet``: the physics policy, its parameters shared, flies every drone of a fleet.

The fleet env (:class:`agri_gym.env.AgriSprayFleetEnv` with ``observation="physics"``) shows
each drone what the single-drone env shows the policy it was trained in: its own heading,
liquid, battery and marginal times, with every drone's sprays covered. One policy (the shipped
physics policy, or ``weights``) acts for each drone in turn (:func:`fleet_rollout`): the drone
whose clock is earliest picks its next target or the return to the station, the others wait,
so the drones share the field in time order (the clock counts the station's slot waits and
turnarounds, not a plan's launch holds: :meth:`AgriSprayFleetEnv.time_s`). The episode's tours
give each drone its targets in the policy's order.

With the default ``polish`` each drone's order starts the turn-aware descent
(:class:`planners.search.TurnDescent`) over its own targets, and the pieces are flown three
ways (:meth:`SharedPolicyFleetPlanner._polished`): as they are
(:func:`planners.fleet.plan_from_pieces`: each piece's best cut into sorties, launch times
reserved conflict-free); their concatenation re-split for the fleet
(:func:`planners.fleet.fleet_plan_from_order`: the exact min-max split, moves between the
drones, the launches); and that concatenation descended over the whole field first. Each is
re-scored by :func:`agri_gym.score_fleet`. Rollouts go on (greedy, then sampled at
:data:`~planners.rl.rollout.SAMPLE_TEMPERATURE`) while another fits the budget; the
conflict-free plan with the least makespan is kept (``info["flown_as"]`` says which way).
``info["policy_makespan_s"]`` is the first rollout's own makespan in the env (the policy
alone, launched on the env's stagger). Where a rollout does not fit the budget
(:func:`fleet_rollout_estimate_s`) the plan is ``rl``'s route-first fleet plan, said in
``info["fallback"]``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any, ClassVar, cast

import numpy as np

from agri_gym.checks import check_positive_int, check_seed, check_time_budget
from agri_gym.env.fleet_env import AgriSprayFleetEnv
from agri_gym.field import Field, check_field
from agri_gym.fleet import FleetSpec
from planners.base import PlanResult, Stopwatch, check_polish, default_budget_s
from planners.fleet.planner import (
    FleetPlan,
    FleetPlanner,
    beats,
    check_fleet,
    fleet_plan_from_order,
    plan_from_pieces,
    stagger_reserve_s,
)
from planners.fleet.quick_split import pieces_estimate_s, split_estimate_s
from planners.fleet.split import check_drones
from planners.missions.sweep import sector_field
from planners.rl.planner import RLPlanner
from planners.rl.policy import PHYSICS_WEIGHTS, model_observation, torch_threads, weights_label
from planners.rl.rollout import PHYSICS_SHARE, SAMPLE_TEMPERATURE, cell_logits, pick_index
from planners.search.turn_descent import TurnDescent

__all__ = [
    "DEFAULT_ROUTE_FIRST_ABOVE",
    "FLEET_S_PER_STEP",
    "FLEET_S_PER_STEP_TARGET",
    "RESPLIT_SHARE",
    "SharedPolicyFleetPlanner",
    "fleet_rollout",
    "fleet_rollout_estimate_s",
]

#: Seconds of a fleet rollout per step (a forward pass, the env's step) and per step, target
#: and drone (each drone's view prices every target): measured 3.0 / 3.7 ms a step on 316 /
#: 1,005-target fields with 2 drones (2.7 ms + 0.5 us per target and drone), rounded up.
FLEET_S_PER_STEP = 3e-3
FLEET_S_PER_STEP_TARGET = 1e-6


def fleet_rollout_estimate_s(field: Field, n_drones: int) -> float:
    """Expected seconds of one :func:`fleet_rollout` (a step per target)."""
    n = float(field.n_targets)
    return n * (FLEET_S_PER_STEP + FLEET_S_PER_STEP_TARGET * n_drones * n)


#: Targets above which ``make("rl", n_drones=K)`` flies rl's route-first fleet plan, not the
#: shared policy (docs/rl.md: rl-fleet ahead of it on 44-737-target fields, behind on
#: 1,883-2,068).
DEFAULT_ROUTE_FIRST_ABOVE = 800

#: The share of the budget each rollout's giant order gets to be split for the fleet (its
#: moves stop by then): on two 20x20 fields a 2 s window (1.4 s used) was within 0.6% of an
#: 8 s one's makespan on 6 of 8 rollouts (+2.5%, +4.6% on two): the budget buys rollouts.
RESPLIT_SHARE = 0.05


def fleet_rollout(
    model: Any,
    field: Field,
    fleet: FleetSpec,
    *,
    deadline: float | None = None,
    threads: int | None = None,
    rng: np.random.Generator | None = None,
    temperature: float = 1.0,
) -> tuple[list[tuple[int, ...]], dict[str, Any]]:
    """One policy flies every drone in the fleet env, the earliest clock first (module docstring).

    Each step the drone with the least ``time_s`` among those with an action besides waiting
    takes the arg-max of the policy's logits over its offered targets and the return (or a
    sample at ``temperature`` with ``rng``); the others wait. After ``deadline``
    (``time.perf_counter()``) each step takes the offered target with the least marginal time
    (``info["appended_after_deadline"]`` counts them), so the episode still ends.

    Returns:
        ``(tours, info)``: one tour per drone (``[]`` where the episode did not cover the
        field) and the steps, the fallback steps, the makespan and the conflicts the env scored.
    """
    env = AgriSprayFleetEnv(field, n_drones=fleet.n_drones, fleet=fleet, observation="physics")
    obs, _ = env.reset()
    canvas_of = np.asarray(env.views[0].layout.target_canvas)
    start = int(field.target_position[field.start])
    # the canvas cell of each action: a target's own, ``home``'s the station's
    cell_of_action = np.concatenate([canvas_of, [canvas_of[start]]])
    steps = appended = 0
    with torch_threads(threads):
        while env.agents:
            live = [a for a in env.agents if obs[a]["action_mask"][: env.wait].any()]
            if not live:
                break
            agent = min(live, key=env.time_s)
            view = obs[agent]
            cand = np.flatnonzero(view["action_mask"][: env.wait])
            cells = cell_of_action[cand]
            if deadline is not None and time.perf_counter() > deadline:
                targets = np.flatnonzero(cand != env.home)
                # the view's marginal seconds (the observation's channel is clipped at 1)
                state = env.views[env.possible_agents.index(agent)].state
                marginal = cast(np.ndarray, state.marginal_s)  # a physics view has them
                pick = int(targets[np.argmin(marginal[cand[targets]])]) if targets.size else 0
                appended += 1
            else:
                logits = cell_logits(model, view["observation"]).ravel()[cells]
                pick = pick_index(logits, rng, temperature)
            actions = dict.fromkeys(env.agents, env.wait)
            actions[agent] = int(cand[pick])
            obs, _, _, _, _ = env.step(actions)
            steps += 1
    score = env.score
    info: dict[str, Any] = {"steps": steps, "appended_after_deadline": appended}
    if score is None:
        return [], info
    info.update(makespan_s=float(score.makespan_s), conflicts=len(score.conflicts))
    return env.fleet_tours(), info


@dataclass
class SharedPolicyFleetPlanner:
    """The physics policy flies each of ``n_drones`` drones (module docstring).

    Args:
        n_drones: the drones (1 .. the field's targets besides the start).
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``).
        weights: a physics policy saved by ``scripts/train_rl.py`` (default: the shipped one).
        threads: torch CPU threads during a rollout (1: batch-1 passes gain nothing from more).
        strict_physics: raise instead of warning where the field's physics is not the
            policy's training physics (as :class:`planners.rl.RLPlanner`).
        polish: ``"local-search"`` (default): each drone's order descended by the turn-aware
            descent and re-split for the fleet (module docstring); ``None``: each drone's
            targets in the policy's order, only cut into sorties and launched conflict-free.
        route_first_above: fields with more targets than this fly ``rl``'s route-first fleet
            plan (``None``: none do). ``planners.make("rl", n_drones=K)`` sets
            :data:`DEFAULT_ROUTE_FIRST_ABOVE`, where the route-first plan was measured ahead.
        route_first_canvas: fly ``rl``'s route-first fleet plan on the fields the single-drone
            ``rl`` plans with its canvas policy (the paper's motion with no tank or battery),
            instead of the physics policy on a physics it was not trained for.
    """

    n_drones: int = 2
    fleet: FleetSpec | None = None
    weights: str | Path | None = None
    threads: int | None = 1
    strict_physics: bool = False
    polish: str | None = "local-search"
    route_first_above: int | None = None
    route_first_canvas: bool = False
    rl: RLPlanner = dc_field(init=False, repr=False)
    route_first_rl: RLPlanner = dc_field(init=False, repr=False)
    handles_limits: ClassVar[bool] = True
    #: the registry name (:data:`planners.FLEET_PLANNERS`).
    name: ClassVar[str] = "rl-fleet"

    def __post_init__(self) -> None:
        self.fleet = check_fleet(self.n_drones, self.fleet)
        self.polish = check_polish(self.polish)
        if self.polish == "2opt":
            raise ValueError("polish must be None or 'local-search' for rl-fleet, got '2opt'")
        if self.route_first_above is not None:
            self.route_first_above = check_positive_int(self.route_first_above, "route_first_above")
        weights = PHYSICS_WEIGHTS if self.weights is None else self.weights
        # the policy, its metadata and its physics check are the single-drone planner's
        self.rl = RLPlanner(weights, device="cpu", threads=self.threads, polish=None,
                            strict_physics=self.strict_physics)  # fmt: skip
        # the fallback where a fleet rollout does not fit the budget (the default rl's policies)
        self.route_first_rl = RLPlanner(device="cpu", threads=self.threads)
        if model_observation(self.rl.model) != "physics":
            raise ValueError(
                f"rl-fleet needs a physics policy (trained on observation='physics'); "
                f"{weights_label(self.rl.weights)} sees {model_observation(self.rl.model)!r}"
            )

    def plan(
        self, field: Field, *, seed: int | None = None, time_limit_s: float | None = None
    ) -> PlanResult:
        """Plan one mission per drone within ``time_limit_s`` (the whole call)."""
        watch = Stopwatch()
        field = check_field(field)
        rng = np.random.default_rng(check_seed(seed))
        limit = check_time_budget(time_limit_s, default_budget_s(field.n_targets))
        fleet = check_fleet(self.n_drones, self.fleet)
        k = check_drones(field, fleet.n_drones)
        deadline = watch.started + limit
        if self.route_first_canvas and not self.route_first_rl.flies_physics_policy(field):
            why = "the paper's motion without a tank or battery (rl's canvas policy plans it)"
            return self._route_first(field, seed, limit, watch, why, None)
        if self.route_first_above is not None and field.n_targets > self.route_first_above:
            why = f"{field.n_targets} targets, over route_first_above={self.route_first_above}"
            return self._route_first(field, seed, limit, watch, why, None)
        mismatch = self.rl.check_physics(field)
        # what the pieces' sorties, the reservation and the re-split are expected to need
        post_s = pieces_estimate_s(field) + split_estimate_s(field)
        post_s += 2 * stagger_reserve_s(field, k)
        need_s = fleet_rollout_estimate_s(field, k)
        if need_s + post_s > PHYSICS_SHARE * limit:
            why = (
                f"the fleet rollout (~{need_s:.1f} s for {field.n_targets} targets) does not "
                f"fit {PHYSICS_SHARE:.0%} of the {limit:g} s budget"
            )
            return self._route_first(field, seed, limit, watch, why, mismatch)
        best: FleetPlan | None = None
        runs: list[dict[str, Any]] = []
        whole = None if self.polish is None else TurnDescent.within(field, deadline - post_s)
        with watch.solver():
            while not runs or time.perf_counter() + need_s <= deadline:
                t0 = time.perf_counter()
                tours, info = fleet_rollout(
                    self.rl.model,
                    field,
                    fleet,
                    deadline=deadline - post_s,
                    threads=self.threads,
                    rng=rng if runs else None,
                    temperature=SAMPLE_TEMPERATURE,
                )
                if not tours:
                    runs.append(info)
                    break
                pieces = _pieces(field, tours, k)
                if self.polish is None:
                    plans = {"pieces": plan_from_pieces(field, pieces, fleet, deadline=deadline)}
                else:
                    plans = self._polished(field, pieces, fleet, deadline, post_s, limit, whole)
                runs.append(info)
                for how, plan in plans.items():
                    info[f"{how}_makespan_s"] = float(plan.score.makespan_s)
                    if best is None or beats(plan.score, best.score):
                        best, best_run, best_how = plan, len(runs), how
                need_s = time.perf_counter() - t0
        if best is None:
            why = "the policy's fleet episode did not cover the field"
            return self._route_first(field, seed, limit, watch, why, mismatch)
        info = {
            "feasible": best.score.valid,
            "makespan_s": best.score.makespan_s,
            "conflicts": len(best.score.conflicts),
            "start_s": list(best.start_s),
            "n_drones": k,
            "rollouts": len(runs),
            "best": "greedy" if best_run == 1 else f"sampled, rollout {best_run}",
            "flown_as": best_how,
            "policy_makespan_s": runs[0].get("makespan_s"),
            "policy_conflicts": runs[0].get("conflicts"),
            "appended_after_deadline": runs[0]["appended_after_deadline"],
            "policy": {
                "weights": weights_label(self.rl.weights),
                "observation": "physics",
                "trained_physics": self.rl.metadata["physics"],
                "physics_mismatch": mismatch,
                "shared_by": k,
            },
            "polish": self.polish,
            "fallback": best.info.get("fallback", ""),
        }
        return PlanResult(
            best.tours[0],
            watch.wall_s,
            watch.solver_s,
            self.name,
            info,
            tours=best.tours,
            start_s=best.start_s,
            launches_s=best.launches_s,
        )

    def _route_first(
        self,
        field: Field,
        seed: int | None,
        limit: float,
        watch: Stopwatch,
        why: str,
        mismatch: str | None,
    ) -> PlanResult:
        """``rl``'s route-first fleet plan, where the shared policy cannot plan (``why``)."""
        left = max(limit - watch.wall_s, 1e-3)
        fleet = check_fleet(self.n_drones, self.fleet)
        result = FleetPlanner(self.route_first_rl, fleet.n_drones, fleet).plan(
            field, seed=seed, time_limit_s=left
        )
        notes = [
            f"{why}: rl's giant tour split for the fleet",
            str(result.info.get("fallback") or ""),
        ]
        info = {
            **result.info,
            "fallback": "; ".join(n for n in notes if n),
            "policy": {"physics_mismatch": mismatch, "shared_by": 0},
        }
        return dataclasses.replace(result, wall_time_s=watch.wall_s, planner=self.name, info=info)

    def _polished(
        self,
        field: Field,
        pieces: list[list[int]],
        fleet: FleetSpec,
        deadline: float,
        post_s: float,
        limit_s: float,
        whole: TurnDescent | None,
    ) -> dict[str, FleetPlan]:
        """The descended pieces flown as they are, their giant order split anew, and descended.

        The giant order runs through the pieces, every other one reversed (a drone's piece
        ends where the next one's drone ends, so a moved boundary moves targets between
        neighbours); :func:`planners.fleet.fleet_plan_from_order` cuts it for the fleet in a
        window of :data:`RESPLIT_SHARE` of the budget, as it is and after the turn-aware
        descent over the whole field (``whole``; where it was built in time), which mends the
        pieces' seams (the drones' shares interleave where the policy flew them side by side).
        """
        until = deadline - post_s
        pieces = [_descend(field, p, until) for p in pieces]
        out = {"pieces": plan_from_pieces(field, pieces, fleet, deadline=deadline)}
        giant = [field.start]
        for d, piece in enumerate(pieces):
            giant += piece[::-1] if d % 2 else piece
        window = max(post_s, RESPLIT_SHARE * limit_s)
        out["giant"] = fleet_plan_from_order(
            field, giant, fleet, deadline=min(deadline, time.perf_counter() + window)
        )
        if whole is not None and time.perf_counter() + window < until:
            found = whole(field.target_position[np.asarray(giant)], deadline=until)
            order = [int(c) for c in field.targets[found.order]]
            out["giant descended"] = fleet_plan_from_order(
                field, order, fleet, deadline=min(deadline, time.perf_counter() + window)
            )
        return out


def _pieces(field: Field, tours: Sequence[Sequence[int]], k: int) -> list[list[int]]:
    """Each drone's targets in its tour's order; a drone left idle gets the longest's last."""
    pieces = [[int(c) for c in t if c != field.start] for t in tours]
    for idle in (d for d in range(k) if not pieces[d]):
        longest = max(range(k), key=lambda d: len(pieces[d]))
        pieces[idle].append(pieces[longest].pop())
    return pieces


def _descend(field: Field, piece: list[int], deadline: float) -> list[int]:
    """``piece`` (target cells) reordered by the turn-aware descent over its own targets."""
    if len(piece) < 3:
        return piece
    own = sector_field(field, field.target_position[np.asarray(piece, dtype=np.int64)])
    descent = TurnDescent.within(own, deadline)
    if descent is None:
        return piece
    order = own.target_position[np.asarray([field.start, *piece], dtype=np.int64)]
    found = descent(order, deadline=deadline)
    return [int(c) for c in own.targets[found.order[1:]]]
