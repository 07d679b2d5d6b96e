"""A multi-agent env: K drones spray one field together (a PettingZoo ``ParallelEnv``).

One agent per drone (``drone_0`` .. ``drone_{K-1}``), all acting at once. An agent's action is
a target position (an index into ``field.targets``) to fly to and spray next, or
``n_targets`` (:attr:`AgriSprayFleetEnv.home`): fly back to the station (ending a sortie),
or ``n_targets + 1`` (:attr:`~AgriSprayFleetEnv.wait`): stay where it is (a drone that is
done). Each agent's observation is ``{"observation", "action_mask"}``: three ``rows x cols``
planes (covered cells, its own position, the other drones' positions) and the
mask of its valid actions (the targets nobody has covered, that fit its sortie's tank; home
and wait always). Two drones choosing one target in a step: the lower-numbered gets it, the other's
action is invalid (it stays, -1). An invalid action costs -1 and leaves the drone where it is.

With ``observation="physics"`` each agent sees what one drone sees in
:class:`~agri_gym.env.AgriSprayEnv` with ``observation="physics"`` (the physics policy's view:
its own heading, liquid, battery and marginal times, every drone's sprays covered): the env
keeps one single-drone env per drone, flies it with its drone's moves and shows it the others'
sprays (:meth:`AgriSprayEnv.cover`), so one policy, its parameters shared, can fly every drone.
Its mask offers the targets that single-drone env offers (what fits the tank and the battery)
and ``home`` only where it offers the return (an action it does not offer is invalid); each
step's ``infos[agent]["time_s"]`` is the drone's clock, when it is next ready to fly: its
take-off time, its flight so far and, for each return, the wait for a station slot
(``FleetSpec.station_slots``, taken in the order the drones land) and the turnaround (a plan's
launch holds are not the env's to know). A return after which nothing is left to spray ends
with a turnaround the scorer does not count: the clock only orders the drones.
:meth:`AgriSprayFleetEnv.action_of_cell` maps a canvas cell to an action.

When every target is covered the episode ends for all; the drones' tours (each in the sortie
convention of :func:`agri_gym.score_tour`, a limited drone's ended at the station) are scored
by :func:`agri_gym.score_fleet` with the env's :class:`agri_gym.FleetSpec` and take-off times
(default: drone ``d`` at ``d`` times the time to fly one separation), so the station's waits and
the conflicts are the scorer's. The final reward of every agent is ``-makespan / scale``
(``scale``: the one-drone flight-time lower bound of the field, or 1) minus
:data:`CONFLICT_PENALTY` per conflict; ``info["fleet_score"]`` holds the
:class:`~agri_gym.FleetScore`. ``max_cycles`` steps truncate the episode. :func:`replay_fleet`
flies given tours through the env and returns its makespan, which is ``score_fleet``'s.

Needs ``pettingzoo`` (the ``rl`` extra); ``import agri_gym`` never imports this module.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agri_gym.bounds import lower_bound_s
from agri_gym.checks import (
    check_non_negative_float,
    check_positive_int,
    check_seed,
    describe,
    is_integer,
)
from agri_gym.env.env import AgriSprayEnv
from agri_gym.field import Field, check_field
from agri_gym.fleet import FleetScore, FleetSpec, check_launches_s, score_fleet
from agri_gym.sorties import LIMIT_RTOL

__all__ = ["CONFLICT_PENALTY", "FLEET_OBSERVATIONS", "AgriSprayFleetEnv", "replay_fleet"]

#: Reward lost per conflict in the final score.
CONFLICT_PENALTY = 10.0
#: The reward of an invalid action.
INVALID_REWARD = -1.0
#: ``"grid"``: the three planes; ``"physics"``: each drone's single-drone physics view.
FLEET_OBSERVATIONS = ("grid", "physics")


class AgriSprayFleetEnv(ParallelEnv):  # type: ignore[misc]
    """K drones from one station (module docstring).

    Args:
        field: the field (default: a 6x6 rectangle from the corner).
        n_drones: the drones, 1 .. the field's targets besides the start.
        fleet: the fleet's rules (default ``FleetSpec(n_drones)``).
        start_s: each drone's take-off time (default: the separation stagger).
        max_cycles: steps before truncation (default ``4 * n_targets + 8``).
        launches_s: each drone's launch time of each sortie, as :func:`agri_gym.score_fleet`
            takes them (a plan's ``PlanResult.launches_s``; default none).
        observation: one of :data:`FLEET_OBSERVATIONS` (module docstring).
        canvas: with ``"physics"``, the single-drone envs' canvas (default: the field's own).
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "agrispray_fleet_v0", "render_modes": []}

    def __init__(
        self,
        field: Field | None = None,
        n_drones: int = 2,
        fleet: FleetSpec | None = None,
        start_s: Sequence[float] | None = None,
        max_cycles: int | None = None,
        launches_s: Sequence[Sequence[float]] | None = None,
        observation: str = "grid",
        canvas: tuple[int, int] | None = None,
    ) -> None:
        self.field = check_field(field if field is not None else Field.rectangle(6, 6))
        k = check_positive_int(n_drones, "n_drones")
        if k > max(self.field.n_targets - 1, 1):
            raise ValueError(
                f"n_drones = {k} is more drones than the field's "
                f"{self.field.n_targets - 1} targets besides the start"
            )
        if fleet is not None and not isinstance(fleet, FleetSpec):
            raise TypeError(f"fleet must be an agri_gym.FleetSpec, got {type(fleet).__name__}")
        self.fleet = fleet if fleet is not None else FleetSpec(n_drones=k)
        if self.fleet.n_drones != k:
            raise ValueError(f"fleet is for {self.fleet.n_drones} drones, n_drones = {k}")
        gap = self.fleet.separation_m / self.field.drone.speed_mps
        starts = [d * gap for d in range(k)] if start_s is None else list(start_s)
        if len(starts) != k:
            raise ValueError(f"start_s has {len(starts)} entries for {k} drones")
        self.start_s = [check_non_negative_float(s, f"start_s[{d}]") for d, s in enumerate(starts)]
        self.launches_s = check_launches_s(launches_s, k)
        n = self.field.n_targets
        self.max_cycles = (
            4 * n + 8 if max_cycles is None else check_positive_int(max_cycles, "max_cycles")
        )
        self.possible_agents = [f"drone_{d}" for d in range(k)]
        self.agents: list[str] = []
        self.home = n
        self.wait = n + 1
        if not isinstance(observation, str) or observation not in FLEET_OBSERVATIONS:
            raise ValueError(
                f"observation must be one of {FLEET_OBSERVATIONS}, got {describe(observation)}"
            )
        self.observation = observation
        # one single-drone env per drone: its view (and its clock) in the physics mode
        self.views = (
            [AgriSprayEnv(self.field, canvas=canvas, observation="physics") for _ in range(k)]
            if observation == "physics"
            else []
        )
        plane = (
            self.views[0].observation_space
            if self.views
            else spaces.Box(0.0, 1.0, (3, self.field.rows, self.field.cols), dtype=np.float32)
        )
        self._obs_space = spaces.Dict(
            {
                "observation": plane,
                "action_mask": spaces.MultiBinary(n + 2),
            }
        )
        self._act_space = spaces.Discrete(n + 2)
        dose = self.field.target_dose_l
        self._dose = dose
        tank = self.field.drone.tank_l
        self._tank = np.inf if tank is None else tank * (1 + LIMIT_RTOL)
        self._start_pos = int(self.field.target_position[self.field.start])
        self._reset_state()

    @functools.cache  # noqa: B019 (one space object per agent, as the API asks)
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        """Every agent's observation space (the same object each call)."""
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space[Any]:
        """Every agent's action space: a target position, ``home`` or ``wait``."""
        return self._act_space

    def _reset_state(self) -> None:
        k = len(self.possible_agents)
        self.covered = np.zeros(self.field.n_targets, dtype=bool)
        self.covered[self._start_pos] = True
        self.tours: list[list[int]] = [[self.field.start] for _ in range(k)]
        self.at = [self._start_pos] * k  # target position of each drone
        self.load = [float(self._dose[self._start_pos])] * k  # each first sortie carries it
        self.cycles = 0
        self.score: FleetScore | None = None
        self._views_obs = [view.reset()[0] for view in self.views]
        self._views_s = [0.0] * len(self.views)  # each view's mission time so far
        self._waits_s = [0.0] * len(self.views)  # each drone's waits for a station slot
        self._slots_free_s = [0.0] * self.fleet.station_slots  # when each slot is next free

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start over: every drone at the station, only the start covered."""
        check_seed(seed)
        self.agents = list(self.possible_agents)
        self._reset_state()
        return self._observations(), {a: {} for a in self.agents}

    def _mask(self, d: int) -> np.ndarray:
        mask = np.zeros(self.field.n_targets + 2, dtype=np.int8)
        mask[: self.field.n_targets] = ~self.covered
        if np.isfinite(self._tank):
            mask[: self.field.n_targets] &= self.load[d] + self._dose <= self._tank
        mask[self.home] = mask[self.wait] = 1
        if self.views:
            offered = self.views[d].action_masks()
            layout = self.views[d].layout
            mask[: self.field.n_targets] &= offered[layout.target_canvas]
            mask[self.home] = offered[layout.target_canvas[self._start_pos]]
        return mask

    def action_of_cell(self, cell: int) -> int:
        """The action that flies to a canvas cell of the physics view (the station's: ``home``).

        ``ValueError`` for a canvas cell that is not a target of the field.
        """
        if not self.views:
            raise ValueError('action_of_cell needs observation="physics"')
        view = self.views[0]
        inside = is_integer(cell) and 0 <= int(cell) < view.canvas[0] * view.canvas[1]
        field_cell = view.action_to_cell(int(cell)) if inside else -1
        pos = int(self.field.target_position[field_cell]) if field_cell >= 0 else -1
        if pos < 0:
            raise ValueError(f"canvas cell {cell} is not a target of the field")
        return self.home if pos == self._start_pos else pos

    def time_s(self, agent: str) -> float:
        """The drone's clock, when it is next ready to fly (physics mode; module docstring)."""
        if not self.views:
            raise ValueError('time_s needs observation="physics"')
        d = self.possible_agents.index(agent)
        return self.start_s[d] + self._waits_s[d] + self._views_s[d]

    def _observations(self) -> dict[str, Any]:
        if self.views:
            return {
                agent: {"observation": self._views_obs[d], "action_mask": self._mask(d)}
                for d, agent in enumerate(self.possible_agents)
                if agent in self.agents
            }
        grid = np.zeros((3, self.field.rows * self.field.cols), dtype=np.float32)
        grid[0, self.field.targets[self.covered]] = 1.0
        cells = [int(self.field.targets[p]) for p in self.at]
        out = {}
        for d, agent in enumerate(self.possible_agents):
            if agent not in self.agents:
                continue
            g = grid.copy()
            g[1, cells[d]] = 1.0
            for e, c in enumerate(cells):
                if e != d:
                    g[2, c] = 1.0
            shaped = g.reshape(3, self.field.rows, self.field.cols)
            out[agent] = {"observation": shaped, "action_mask": self._mask(d)}
        return out

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, Any]]:
        """Every live agent acts at once (module docstring)."""
        rewards = dict.fromkeys(self.agents, 0.0)
        for d, agent in enumerate(self.possible_agents):
            if agent not in self.agents or agent not in actions:
                continue
            a = int(actions[agent])
            if a == self.wait:
                continue
            if a == self.home and (not self.views or self._mask(d)[a]):
                if self.at[d] != self._start_pos:
                    self._fly_view(d, self._start_pos)
                    self.tours[d].append(self.field.start)
                    self.at[d], self.load[d] = self._start_pos, 0.0
            elif 0 <= a < self.field.n_targets and self._mask(d)[a]:
                self._fly_view(d, a)
                self.tours[d].append(int(self.field.targets[a]))
                self.covered[a] = True
                self.at[d] = a
                self.load[d] += float(self._dose[a])
            else:
                rewards[agent] = INVALID_REWARD
        self.cycles += 1
        done = bool(self.covered.all())
        cut = not done and self.cycles >= self.max_cycles
        infos: dict[str, Any] = {a: {} for a in self.agents}
        if self.views:
            infos = {a: {"time_s": self.time_s(a)} for a in self.agents}
        if done:
            self.score = self._final_score()
            final = -self.score.makespan_s / self._scale() - CONFLICT_PENALTY * len(
                self.score.conflicts
            )
            for agent in self.agents:
                rewards[agent] += final
                infos[agent].update(fleet_score=self.score, makespan_s=self.score.makespan_s)
        obs = self._observations()
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, cut)
        if done or cut:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _fly_view(self, d: int, pos: int) -> None:
        """Drone ``d``'s single-drone env flies to ``pos`` (the others' see it sprayed)."""
        if not self.views:
            return
        view = self.views[d]
        cell = int(self.field.targets[pos])
        self._views_obs[d], _, _, _, info = view.step(view.cell_to_action(cell))
        self._views_s[d] = float(info["mission_time_s"])
        if pos == self._start_pos:  # a refill: the first slot free once it lands
            turnaround = self.field.drone.turnaround_s
            landed = self.time_s(self.possible_agents[d]) - turnaround
            slot = int(np.argmin(self._slots_free_s))
            begin = max(landed, self._slots_free_s[slot])
            self._waits_s[d] += begin - landed
            self._slots_free_s[slot] = begin + turnaround
        else:
            for e, other in enumerate(self.views):
                if e != d:
                    self._views_obs[e] = other.cover([cell])

    def fleet_tours(self) -> list[tuple[int, ...]]:
        """Each drone's tour so far (a limited drone's closed at the station)."""
        out = []
        for tour in self.tours:
            t = list(tour)
            if self.field.drone.limited and t[-1] != self.field.start:
                t.append(self.field.start)
            out.append(tuple(t))
        return out

    def _final_score(self) -> FleetScore:
        return score_fleet(
            self.field,
            self.fleet_tours(),
            fleet=self.fleet,
            start_s=self.start_s,
            launches_s=self.launches_s,
        )

    def _scale(self) -> float:
        bound = float(lower_bound_s(self.field))
        return bound if bound > 0 else 1.0


def replay_fleet(env: AgriSprayFleetEnv, tours: Sequence[Sequence[int]]) -> float:
    """Fly one tour per drone through ``env``; the episode's makespan (``score_fleet``'s).

    Each drone's next target (or ``home`` at a return to the station) is its action each step;
    a drone whose tour is done waits.

    Raises:
        ValueError: not one tour per drone, or the tours leave a target unsprayed.
    """
    if len(tours) != len(env.possible_agents):
        raise ValueError(f"{len(tours)} tours for {len(env.possible_agents)} drones")
    pos = env.field.target_position
    plans = [[env.home if c == env.field.start else int(pos[c]) for c in t[1:]] for t in tours]
    env.reset()
    step = 0
    while env.agents:
        actions = {
            a: plans[d][step] if step < len(plans[d]) else env.wait
            for d, a in enumerate(env.possible_agents)
        }
        env.step(actions)
        step += 1
    if env.score is None:
        raise ValueError("the tours leave a target unsprayed: the episode was truncated")
    return float(env.score.makespan_s)
