"""The AgriSpray Gymnasium environment (drawing lives in :mod:`agri_gym.env.render`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agri_gym.checks import (
    check_grid,
    check_int,
    check_non_negative_float,
    check_positive_int,
    check_seed,
    describe,
    is_integer,
)
from agri_gym.drone import DroneSpec
from agri_gym.env import render
from agri_gym.env.flight import FlightState
from agri_gym.env.observe import CanvasObserver, PhysicsObserver, WindowObserver
from agri_gym.env.state import EnvState, FieldLayout, TourView, field_layout, read_only
from agri_gym.field import Field
from agri_gym.tour import as_tour

__all__ = [
    "DENSE_LIMIT",
    "MAX_CANVAS_CELLS",
    "OBSERVATION_MODES",
    "REWARDS",
    "AgriSprayEnv",
    "replay",
]

OBSERVATION_MODES = ("canvas", "window", "physics")
#: What a step's reward is minus the increase of: the scored mission time (s) or energy (Wh).
REWARDS = ("time", "energy")
#: Up to this many targets the env keeps the dense travel-time matrix (8 MB at 1,024 targets);
#: beyond, leg times come from ``field.leg_distances_m`` when needed.
DENSE_LIMIT = 1024
#: The most cells of a canvas, of a window (``K * K``) and of a summary (``S * S``): 1,000 x 1,000.
#: The canvas observation takes about 170 bytes a canvas cell (the observation, its space's
#: bounds, the static channels, the action tables): 170 MB at the limit. Checked first.
MAX_CANVAS_CELLS = 1_000_000

FieldGenerator = Callable[[np.random.Generator], Field]


def _as_action(action: Any) -> int | None:
    """The integer in ``action``, or None when it is not an integer (an invalid action)."""
    if is_integer(action):
        return int(action)
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        return int(action)
    return None


class AgriSprayEnv(gym.Env[Any, np.int64]):
    """Cover every target cell of a grid-mapped field with a spraying UAV, in the least time.

    ## Description
    The field is a grid of square cells (targets to spray, free cells that may be flown over,
    no-fly obstacles) with a start cell, after Hirahara & Li's UAV spraying problem. The UAV
    starts on the start cell (already sprayed) and at each step chooses the next target to fly
    to; it flies the shortest obstacle-avoiding path there. Leg times are the scorer's
    (obstacle-aware distance / speed, as :func:`agri_gym.score_tour` sums them), so an
    episode's return is minus the tour's flight time. Fields from 3x3 to 100x100 cells and
    beyond: no per-step work grows with the field in Python (see *Cost at scale*).

    ## Action Space
    ``Discrete(H * W)`` where ``(H, W)`` is the canvas (by default the field's own
    ``rows x cols``, so the action is the row-major cell index). Action ``a`` means canvas cell
    ``divmod(a, W)``; the field is anchored at the canvas's top-left corner. Valid actions are
    the targets not yet covered: :meth:`action_masks` (sb3-contrib's convention) and
    ``info["action_mask"]`` give them. An invalid action leaves the UAV where it is, costs
    ``invalid_action_penalty_s`` and is counted in ``info["invalid_actions"]``: a covered,
    free, no-fly or padding cell, an integer outside the space, and anything that is not an
    integer (``1.5``, ``None``, ``"3"``, ``True``, an array of shape ``(2,)``): never a silent
    cast, never an exception. A Python int, a numpy integer scalar or a 0-d integer array is an
    integer action.

    ## Observation Space
    ``observation="canvas"`` (default): ``Box(0, 1, (6, H, W), float32)``, channels first.
    Channels (:data:`CHANNELS`): 0 uncovered targets, 1 covered targets, 2 the UAV's cell,
    3 no-fly cells, 4 cells inside the field (zero on the canvas padding), 5 the flight time
    from the UAV to each uncovered target divided by the longest leg (an upper bound of it
    above :data:`DENSE_LIMIT` targets: twice the longest leg from the start). A field smaller
    than the canvas is zero-padded.

    ``observation="window"`` (for big fields): a ``Dict`` of

    * ``"window"``: ``Box(0, 1, (6, K, K), float32)``, the same six channels on the ``K x K``
      cells centred on the UAV (``window=K``, odd, default 15). Beyond the field edge
      ``nofly`` is 1 and ``in_field`` 0 (the geofence). ``leg_time`` is divided by the time to
      fly the window's diagonal (``K * w * sqrt(2) / v``) and clipped to 1.
    * ``"summary"``: ``Box(0, 1, (4, S, S), float32)``, the whole field pooled into
      ``summary=(S, S)`` blocks (default 8 x 8): per block the share of its cells that are
      uncovered targets, no-fly, inside the field, and a one-hot of the UAV's block
      (:data:`SUMMARY_CHANNELS`).
    * ``"heading"``: ``Box(-1, 1, (2,), float32)``, the unit direction ``(dx, dy)`` (x along
      the columns, y along the rows) of the last move, from the previous cell's centre to the
      current one (for a leg that bends around an obstacle, its chord; the flown polyline is
      ``field.leg_waypoints_m``). Zero before the first move. With the previous heading a
      stop-and-turn model can tell a straight continuation from a turn.
    * ``"position"``: ``Box(0, 1, (2,), float32)``, the UAV's (row, col) over (rows, cols).
    * ``"coverage"``: ``Box(0, 1, (1,), float32)``, the share of targets covered.

    ``observation="physics"`` (the motion model and sorties): ``Box(-1, 1, (14, H, W),
    float32)``, the canvas's first five channels, then (:data:`~agri_gym.env.observe.
    PHYSICS_CHANNELS`) the *marginal* time to each uncovered target (what flying there now adds
    to the scored time: under stop-and-turn a leg that carries the straight run on costs less
    than a turn; under the paper model it is the canvas's leg time), the station, the targets
    the mask offers, the heading (``dx``, ``dy``), whether the UAV is at rest, the liquid left
    and the battery's state of charge (constant planes) and the time home from each target.
    A fully convolutional policy sees the scalars on any crop
    (:class:`agri_gym.env.observe.PhysicsObserver`).

    ## Cost at scale
    On a 100x100 field (``scripts/bench_env.py``; docs/env.md has the measured table): the
    canvas observation is 240,000 bytes and its ``leg_time`` channel needs the flight time to
    every uncovered target after every move (a row of up to 10,000 legs from the geometry above
    :data:`DENSE_LIMIT` targets, or from a dense matrix with ``dense_limit`` raised: 0.8 GB at
    10,000 targets): for evaluation, not training. The window observation is 6,444 bytes
    (window 5,400, summary 1,024, vectors 20) and reads its ``leg_time`` channel from a table
    built once per field (:func:`agri_gym.env.observe.window_legs_s`: ~800,000 legs, 15 MB at
    100x100 with ``K = 15``, a few seconds, shared by every env on the same field). A step's
    reward reads that table when the target is within the window; any other leg is one
    geometry call (``field.leg_distances_m``), the dominant per-step cost of a random policy on
    a field with obstacles. Per step, the rest is O(1) array updates and a copy of the mask.

    ## Rewards
    ``reward="time"`` (default): minus the increase of the scored time of the tour so far
    (scored as if it ended there, :mod:`agri_gym.env.flight`), so the undiscounted return of a
    complete episode is minus :func:`agri_gym.score_tour`'s ``mission_time_s``
    (``flight_time_s`` when nothing is limited) under the field's motion model. Under
    ``"paper"`` that is each leg's distance / speed; under ``"stop-and-turn"`` a leg that
    carries a straight run on costs less than one that turns. With a tank or battery,
    returning to the station also costs the turnaround.
    An invalid action gives ``-invalid_action_penalty_s`` (by default the longest leg, or its
    upper bound above :data:`DENSE_LIMIT` targets, so it is never cheaper than a valid move).

    ``reward="energy"`` (a drone with a power model, ``DroneSpec.preset("t40")``): minus the
    increase of the scored energy in Wh (the open sortie as if it landed where it is; its mass
    depends on every dose it sprays, so a step re-times the open sortie, O(its legs)), so the
    return is minus ``score_tour``'s ``energy_wh``; an invalid action costs the penalty's
    seconds of hovering at the full take-off mass.

    ## Sorties (``DroneSpec(tank_l=..., battery_s=...)``)
    The action on the start cell flies back to the station, lands, refills and swaps
    (offered once the sortie has sprayed a target). A target is offered only if its dose fits
    what is left in the tank and the UAV can still get home on the battery (exact under the
    paper model; under stop-and-turn each remaining leg is timed rest to rest, never less
    than the truth); when none fits, only the return is. The step that covers the last target
    also flies home and lands. On limited fields the mask is recomputed every step (one row of
    legs from the UAV: O(targets)).

    ## Starting State
    The UAV at the start cell, which counts as covered. With ``field_generator`` set, every
    ``reset`` draws a new field from ``self.np_random`` (seeded by ``reset(seed=...)``).

    ## Episode End
    Terminated when every target is covered (with sorties: and the UAV is back at the
    station); truncated after ``max_episode_steps`` steps (default ``4 * H * W``).

    ## Arguments
    ``field`` (a :class:`Field`) or ``rows``, ``cols``, ``cell_width_m``, ``speed``, ``start``
    (a rectangle; the default is the paper's 6x6 from (0, 0)); ``canvas=(H, W)`` to fix the
    action (and canvas observation) size across fields; ``field_generator`` (``rng -> Field``)
    to draw a new field at every reset; ``observation`` (``"canvas"``, ``"window"`` or
    ``"physics"``), ``reward`` (``"time"`` or ``"energy"``),
    ``window`` (odd K), ``summary`` ((S, S)); ``max_episode_steps``;
    ``invalid_action_penalty_s``; ``dense_limit`` (keep the dense travel-time matrix up to this
    many targets, default :data:`DENSE_LIMIT`); ``render_mode`` in ``"rgb_array"``,
    ``"human"``, ``"ansi"``.

    ## Limits (checked before anything is allocated; a ``ValueError`` gives the figures)
    The canvas, the window (``K * K``) and the summary (``S * S``) have at most
    :data:`MAX_CANVAS_CELLS` cells (1,000 x 1,000); the dense travel-time matrix
    (``8 n^2`` bytes for ``n`` targets, raised ``dense_limit``) and the window's leg table
    (``8 n K^2`` bytes, :func:`agri_gym.env.observe.window_legs_s`) at most
    :data:`agri_gym.env.state.MAX_TABLE_BYTES` (1 GiB) each. ``reset(seed=...)`` takes None
    or a non-negative integer (Python or numpy); a ``field_generator`` must return a
    :class:`Field`.

    ## Info
    ``action_mask``, ``flight_time_s`` (so far), ``coverage``, ``tour`` (so far, a
    :class:`TourView`: equal to the tuple of cells, O(1) per step), ``invalid_actions``,
    ``invalid_action`` (this step's), ``heading`` (as in the window observation), ``field``,
    ``mission_time_s`` and ``sorties`` (so far), ``battery_soc`` and ``liquid_left`` (this
    sortie's; 1.0 when unlimited), ``energy_wh`` (so far, the open sortie as if it landed; only
    with ``reward="energy"`` or a ``battery_wh``, else ``None``).

    ## Version History
    * v0: initial version; the ``window`` observation, non-integer actions as invalid actions
      and fields of any size were added without changing the default observation.
    """

    metadata = {"render_modes": ["rgb_array", "human", "ansi"], "render_fps": 4}  # noqa: RUF012

    def __init__(
        self,
        field: Field | None = None,
        *,
        rows: int = 6,
        cols: int = 6,
        cell_width_m: float = 5.0,
        speed: float = 5.0,
        start: tuple[int, int] = (0, 0),
        canvas: tuple[int, int] | None = None,
        field_generator: FieldGenerator | None = None,
        observation: str = "canvas",
        reward: str = "time",
        window: int = 15,
        summary: tuple[int, int] = (8, 8),
        dense_limit: int | None = None,
        max_episode_steps: int | None = None,
        invalid_action_penalty_s: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        if field is not None and not isinstance(field, Field):
            raise ValueError(f"field must be an agri_gym.Field, got {type(field).__name__}")
        if field is None:
            field = Field.rectangle(
                rows, cols, cell_width_m=cell_width_m, start=start, drone=DroneSpec(speed)
            )
        if field_generator is not None and not callable(field_generator):
            raise ValueError("field_generator must be a callable taking a numpy Generator")
        if canvas is None:
            if field_generator is not None:
                raise ValueError("a field_generator needs a fixed canvas=(H, W)")
            canvas = (field.rows, field.cols)
        canvas_h, canvas_w = check_grid(canvas, "canvas", MAX_CANVAS_CELLS)
        if not isinstance(observation, str) or observation not in OBSERVATION_MODES:
            raise ValueError(
                f"observation must be one of {OBSERVATION_MODES}, got {describe(observation)}"
            )
        if not isinstance(reward, str) or reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {describe(reward)}")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ValueError(f"window must be a positive odd int, got {describe(window)}")
        check_grid((window, window), "window", MAX_CANVAS_CELLS)
        summary_h, summary_w = check_grid(summary, "summary", MAX_CANVAS_CELLS)
        self._dense_limit = (
            None if dense_limit is None else check_int(dense_limit, "dense_limit", 0)
        )
        if render_mode is not None and (
            not isinstance(render_mode, str) or render_mode not in self.metadata["render_modes"]
        ):
            raise ValueError(
                f"render_mode {describe(render_mode)} is not one of {self.metadata['render_modes']}"
            )
        if max_episode_steps is None:
            max_episode_steps = 4 * canvas_h * canvas_w
        max_episode_steps = check_positive_int(max_episode_steps, "max_episode_steps")
        if invalid_action_penalty_s is not None:
            invalid_action_penalty_s = check_non_negative_float(
                invalid_action_penalty_s, "invalid_action_penalty_s"
            )
        self.canvas = (canvas_h, canvas_w)
        self.observation_mode = observation
        self.reward_kind = reward
        self.window = window
        self.summary = (summary_h, summary_w)
        self.field_generator = field_generator
        self.max_episode_steps = max_episode_steps
        self._penalty_arg = invalid_action_penalty_s
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(canvas_h * canvas_w)
        self._observer: CanvasObserver | WindowObserver = (
            WindowObserver(window, self.summary)
            if observation == "window"
            else PhysicsObserver(self.canvas)
            if observation == "physics"
            else CanvasObserver(self.canvas)
        )
        self.observation_space: spaces.Space[Any] = self._observer.space
        self._window_observer = (
            self._observer if isinstance(self._observer, WindowObserver) else None
        )
        self._renderer: Any = None
        self._set_field(field)
        self._reset_state()

    # ------------------------------------------------------------------------- field setup
    def _set_field(self, field: Field) -> None:
        limit = DENSE_LIMIT if self._dense_limit is None else self._dense_limit
        layout = field_layout(field, self.canvas, limit)
        drone = field.drone
        energy = self.reward_kind == "energy"
        if energy and not drone.has_energy_model:
            raise ValueError(
                "reward='energy' needs a drone with a power model (rotor and empty_mass_kg, "
                "e.g. DroneSpec.preset('t40')); this field's drone has none"
            )
        # stop-and-turn time, sorties and energy need the running flight; the paper's open
        # path timed in seconds does not
        track = energy or drone.battery_wh is not None
        needed = drone.motion != "paper" or drone.limited or track
        self._flight = FlightState(field, track_energy=track) if needed else None
        self.field = field
        self._layout = layout
        self._speed = drone.speed_mps
        self._t_cells = layout.targets.tolist()
        self.invalid_action_penalty_s = (
            layout.max_leg_s if self._penalty_arg is None else float(self._penalty_arg)
        )
        self._penalty = self.invalid_action_penalty_s
        if energy:
            full = drone.empty_mass_kg + (drone.tank_l or 0.0) * drone.liquid_density_kg_l  # type: ignore[operator]
            self._penalty *= float(drone.power_w(0.0, full)) / 3600.0
        # per-field constants of the step, read as Python scalars (a numpy scalar read and an
        # attribute chain each cost more than the arithmetic they feed)
        self._target_of_canvas = layout.target_of_canvas.tolist()
        self._dense = layout.dense_times_s
        self._position_leg_m = field.position_leg_distance_m
        self._turnaround_s = drone.turnaround_s
        self._limited = drone.limited
        self._n_targets = field.n_targets
        self._cell_of_canvas = np.full(self.canvas[0] * self.canvas[1], -1, dtype=np.int64)
        self._cell_of_canvas[layout.canvas_of_cell] = np.arange(field.n_cells)
        self._station_action = int(layout.canvas_of_cell[field.start])
        self._n_actions = len(self._target_of_canvas)
        self._t_row, self._t_col = layout.target_row, layout.target_col
        self._observer.set_field(layout)
        self._local_leg = self._observer.local_leg

    def _reset_state(self) -> None:
        fld, layout = self.field, self._layout
        start_pos = layout.start_position
        self._uncovered = np.ones(fld.n_targets, dtype=bool)
        self._uncovered[start_pos] = False
        self._n_uncovered = fld.n_targets - 1
        self._current_pos = start_pos
        self._row_at = -1  # the position of the leg row held (none yet)
        self._positions = np.arange(fld.n_targets)
        self._tour = [fld.start]
        self._flight_time = 0.0
        self._steps = self._invalid = 0
        self._last_invalid = False
        self._heading = np.zeros(2, dtype=np.float32)
        self._heading_info = (0.0, 0.0)
        # read-only views for the state handed out: they follow the arrays above
        self._uncovered_view = read_only(self._uncovered)
        self._heading_view = read_only(self._heading)
        self._mask = np.zeros(layout.target_of_canvas.size, dtype=np.bool_)
        self._mask[layout.target_canvas] = True
        self._mask[layout.target_canvas[start_pos]] = False
        self._sorties = 1
        if self._flight is not None:
            self._flight.reset()
        self._observer.reset(self.state)

    @property
    def state(self) -> EnvState:
        """The env now, read-only (what observers and viewers are given)."""
        flight = self._flight
        marginal: np.ndarray | None = None
        offered: np.ndarray | None = None
        if self.observation_mode == "physics":
            layout, shown = self._layout, self._shown()
            legs = self._legs_from_here(shown)
            marginal = np.full(self._n_targets, np.inf)
            pos = self._current_pos
            marginal[shown] = legs if flight is None else flight.marginal_s(pos, shown, legs)
            offered = read_only(self._mask)
            if flight is not None and self._mask[self._station_action]:
                # the return: the flight home and the turnaround
                marginal[layout.start_position] += self.field.drone.turnaround_s
            marginal = read_only(marginal)
        return EnvState(
            self._layout,
            self._current_pos,
            self._uncovered_view,
            self._n_uncovered,
            self._heading_view,
            TourView(self._tour, len(self._tour)),
            self._flight_time,
            self._sorties,
            self._steps,
            1.0 if flight is None else flight.liquid_left,
            1.0 if flight is None else flight.battery_soc,
            self._steps == 0 if flight is None else flight.at_rest,
            marginal,
            offered,
        )

    @property
    def layout(self) -> FieldLayout:
        """The field as laid out on the canvas (read-only)."""
        return self._layout

    # ------------------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start a new episode (drawing a new field when a generator is set).

        Args:
            seed: None, or a non-negative integer (Python or numpy) that seeds ``np_random``.
            options: accepted for the Gymnasium API; unused.
        """
        super().reset(seed=check_seed(seed))
        if self.field_generator is not None:
            drawn = self.field_generator(self.np_random)
            if not isinstance(drawn, Field):
                raise ValueError(
                    f"field_generator must return an agri_gym.Field, got {type(drawn).__name__}"
                )
            if drawn.rows > self.canvas[0] or drawn.cols > self.canvas[1]:
                raise ValueError(
                    f"field_generator drew a {drawn.rows}x{drawn.cols} field, which does not fit "
                    f"the {self.canvas[0]}x{self.canvas[1]} canvas"
                )
            self._set_field(drawn)
        self._reset_state()
        state = self.state
        if self.render_mode == "human":
            self._render(state)
        return self._observer.observe(state), self._info()

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Fly to the canvas cell ``action`` (see the class docstring)."""
        a = action if type(action) is int else _as_action(action)  # a plain int: the common case
        pos = self._target_of_canvas[a] if a is not None and 0 <= a < self._n_actions else -1
        flight = self._flight
        moved_from = -1
        if flight is not None:
            moved_from, reward = self._flight_step(flight, a, pos)
        elif pos >= 0 and self._uncovered[pos]:
            moved_from, reward = self._current_pos, -self._fly(pos, a)  # type: ignore[arg-type]
            self._last_invalid = False
        else:
            reward = self._refuse()
        self._steps += 1
        terminated = self._n_uncovered == 0
        truncated = not terminated and self._steps >= self.max_episode_steps
        window = self._window_observer
        if window is not None and self.render_mode != "human":
            # the window reads three scalars of the state: building the whole state (a tuple
            # of 14 and a tour view) would cost a tenth of the step
            if moved_from >= 0:
                window.advance(moved_from, pos)
            obs = window.observe_at(self._current_pos, self._n_uncovered, self._heading)
            return obs, reward, terminated, truncated, self._info()
        state = self.state
        if moved_from >= 0:
            self._observer.moved(state, moved_from, pos)
        if self.render_mode == "human":
            self._render(state)
        return self._observer.observe(state), reward, terminated, truncated, self._info()

    def _flight_step(self, flight: FlightState, a: int | None, pos: int) -> tuple[int, float]:
        """A step with a running flight (sorties, stop-and-turn or energy): (moved from, reward).

        ``moved from`` is the target position the UAV left on a move to a target, else -1.
        """
        limited = flight.limited
        energy_before = flight.energy_j
        moved_from = -1
        if limited and a is not None and a == self._station_action and self._mask[a]:
            reward = -self._return_to_station()
            self._last_invalid = False
        elif pos >= 0 and self._uncovered[pos] and (not limited or self._mask[a]):
            moved_from, reward = self._current_pos, -self._fly(pos, a)  # type: ignore[arg-type]
            self._last_invalid = False
        else:
            reward = self._refuse()
        if self.reward_kind == "energy" and not self._last_invalid:
            reward = -(flight.energy_j - energy_before) / 3600.0
        return moved_from, reward

    def _refuse(self) -> float:
        """An action that flies nowhere: counted, and its reward (minus the penalty)."""
        self._invalid += 1
        self._last_invalid = True
        return -self._penalty

    def _fly(self, pos: int, action: int) -> float:
        prev = self._current_pos
        dense = self._dense
        if dense is not None:
            leg = float(dense[prev, pos])
        else:
            local = self._local_leg(prev, pos)
            # else one leg: the serial scalar path (no arrays, no thread pool, no cell checks)
            leg = self._position_leg_m(prev, pos) / self._speed if local is None else local
        self._uncovered[pos] = False
        self._n_uncovered -= 1
        self._mask[action] = False
        self._current_pos = pos
        cells = self._t_cells
        self._tour.append(cells[pos])
        self._set_heading(prev, pos)
        flight = self._flight
        if flight is None:
            self._flight_time += leg
            return leg
        a_cell, b_cell = cells[prev], cells[pos]
        added = flight.fly(a_cell, b_cell, leg * self._speed)
        flight.visit(pos)
        if flight.limited and self._n_uncovered == 0:
            added += self._land_for_good(flight)
        self._flight_time = flight.time_s
        if flight.limited:
            self._update_sortie_mask()
        return added

    def _land_for_good(self, flight: FlightState) -> float:
        """The last target is sprayed: fly home and land (the mission ends at the station)."""
        here = self._t_cells[self._current_pos]
        added = flight.fly(
            here, self.field.start, self.field.leg_distance_m(here, self.field.start)
        )
        flight.land()
        self._tour.append(self.field.start)
        self._current_pos = self._layout.start_position
        self._flight_time = flight.time_s
        return added

    def _return_to_station(self) -> float:
        """Fly home, land, refill and swap: the time it adds, the turnaround included."""
        flight = self._flight
        if flight is None:  # only reachable on limited fields
            raise RuntimeError("no sorties on a field without tank or battery")
        here = int(self._layout.targets[self._current_pos])
        start_pos = self._layout.start_position
        added = flight.fly(
            here, self.field.start, self.field.leg_distance_m(here, self.field.start)
        )
        flight.land()
        flight.new_sortie()
        self._set_heading(self._current_pos, start_pos)
        self._current_pos = start_pos
        self._tour.append(self.field.start)
        self._sorties += 1
        self._flight_time = flight.time_s
        self._update_sortie_mask()
        return added + self.field.drone.turnaround_s

    def _update_sortie_mask(self) -> None:
        """Targets that fit the tank and the battery from here, plus the return home."""
        flight = self._flight
        if flight is None:
            raise RuntimeError("no sorties on a field without tank or battery")
        self._mask[:] = False
        candidates = np.flatnonzero(self._uncovered)
        if candidates.size:
            legs = self._legs_from_here(candidates)
            fit = flight.fits(self._current_pos, candidates, legs)
            self._mask[self._layout.target_canvas[candidates[fit]]] = True
            if flight.sortie_targets > 0:
                self._mask[self._station_action] = True

    def _legs_from_here(self, positions: np.ndarray) -> np.ndarray:
        """Leg times from the UAV to ``positions`` (physics: the row once a position)."""
        if self.observation_mode != "physics":
            return self._layout.leg_times_s(self._current_pos, positions)
        if self._row_at != self._current_pos:
            shown, self._row = self._shown(), np.full(self._n_targets, np.nan)
            self._row[shown] = self._layout.leg_times_s(self._current_pos, shown)
            self._row_at = self._current_pos
        return self._row[positions]

    def _shown(self) -> np.ndarray:
        # the targets left and the station: the view, the mask and a fleet ask for no other leg
        return np.flatnonzero(self._uncovered | (self._positions == self._layout.start_position))

    def _set_heading(self, prev: int, pos: int) -> None:
        # The chord, not the last segment of an obstacle detour: that needs the leg's polyline
        # (field.leg_waypoints_m), a search over obstacle corners far too slow for every step.
        rows, cols = self._t_row, self._t_col
        dx, dy = cols[pos] - cols[prev], rows[pos] - rows[prev]
        norm = math.hypot(dx, dy)
        heading = self._heading
        heading[0], heading[1] = dx / norm, dy / norm
        # the info's floats, read back from the float32 array once per move, not per step
        hx, hy = heading.tolist()
        self._heading_info = (hx, hy)

    def cover(self, cells: Any) -> Any:
        """Targets another drone sprayed leave the mask and the observation; the observation now.

        The UAV does not fly unless they were the last (then it flies home and lands, as after
        its own last target). ``ValueError`` (nothing covered) for a cell not a target to spray.
        """
        positions, todo = self.field.target_position, np.atleast_1d(np.asarray(cells)).tolist()
        for cell in todo:  # every cell checked before any is covered
            inside = is_integer(cell) and 0 <= cell < self.field.n_cells
            if not inside or positions[cell] < 0 or not self._uncovered[positions[cell]]:
                raise ValueError(f"cell {describe(cell)} is not a target still to spray")
        if len(set(todo)) < len(todo):
            raise ValueError("a cell to cover is given twice")
        for pos in positions[np.asarray(todo, dtype=np.int64)].tolist():
            self._uncovered[pos] = False
            self._n_uncovered -= 1
            self._mask[self._layout.target_canvas[pos]] = False
            self._observer.covered(pos)
        if self._flight is not None and self._flight.limited:
            if self._n_uncovered == 0 and self._current_pos != self._layout.start_position:
                self._land_for_good(self._flight)
            self._update_sortie_mask()
        return self._observer.observe(self.state)

    def action_masks(self) -> np.ndarray:
        """Boolean mask over the action space: the targets not yet covered."""
        return self._mask.copy()

    def _info(self) -> dict[str, Any]:
        flight = self._flight
        flight_time, sorties, tour = self._flight_time, self._sorties, self._tour
        return {
            "action_mask": self._mask.copy(),
            "flight_time_s": flight_time,
            "mission_time_s": flight_time + self._turnaround_s * (sorties - 1) * self._limited,
            "sorties": sorties,
            "coverage": 1.0 - self._n_uncovered / self._n_targets,
            "tour": TourView(tour, len(tour)),
            "invalid_actions": self._invalid,
            "invalid_action": self._last_invalid,
            "heading": self._heading_info,
            "field": self.field,
            "battery_soc": 1.0 if flight is None else flight.battery_soc,
            "liquid_left": 1.0 if flight is None else flight.liquid_left,
            "energy_wh": flight.energy_j / 3600.0 if flight and flight.track_energy else None,
        }

    @property
    def tour(self) -> tuple[int, ...]:
        """The cells visited so far, start first."""
        return tuple(self._tour)

    def cell_to_action(self, cell: int) -> int:
        """The action that flies to a field cell (row-major index)."""
        if not 0 <= int(cell) < self.field.n_cells:
            raise ValueError(
                f"cell {cell} is outside the {self.field.rows}x{self.field.cols} field"
            )
        return int(self._layout.canvas_of_cell[int(cell)])

    def action_to_cell(self, action: int) -> int:
        """The field cell an action points at, or -1 for canvas padding."""
        return int(self._cell_of_canvas[int(action)])

    # ---------------------------------------------------------------------------- rendering
    def render(self) -> Any:
        """Render per ``render_mode`` (drawing lives in :mod:`agri_gym.env.render`)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        return self._render(self.state)

    def _render(self, state: EnvState) -> Any:
        if self.render_mode == "ansi":
            return render.text(state)
        frame = render.frame(state)
        if self.render_mode == "rgb_array":
            return frame
        if self._renderer is None:
            self._renderer = render.HumanWindow()
        self._renderer.show(frame)
        return None

    def close(self) -> None:
        """Close the human window, if one was opened."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def replay(env: gym.Env[Any, Any], tour: Any, *, seed: int | None = None) -> float:
    """Step a tour through an AgriSpray env and return the episode's (undiscounted) return.

    The tour must start at the env's start cell; each later cell is turned into the action that
    flies there (a later start cell: the return to the station). For a valid tour the result
    equals minus ``score_tour(field, tour)``'s ``mission_time_s`` (``energy_wh`` with
    ``reward="energy"``).
    """
    cells = as_tour(tour)
    base = env.unwrapped
    if not isinstance(base, AgriSprayEnv):
        raise ValueError(f"replay needs an AgriSpray env, got {type(base).__name__}")
    if base.field_generator is not None:
        raise ValueError("replay needs an env with a fixed field, not a field generator")
    env.reset(seed=seed)
    if not cells or cells[0] != base.field.start:
        raise ValueError(f"the tour must start at the start cell {base.field.start}")
    total = 0.0
    for cell in cells[1:]:
        if not 0 <= cell < base.field.n_cells:
            raise ValueError(f"tour cell {cell} is outside the field")
        _, reward, terminated, truncated, _ = env.step(base.cell_to_action(cell))
        total += float(reward)
        if terminated or truncated:
            break
    return total
