"""The AgriSpray Gymnasium environment (no drawing code here: see :mod:`agri_gym.render`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agri_gym.field import CellKind, DroneSpec, Field
from agri_gym.tour import travel_time_matrix

__all__ = ["N_CHANNELS", "AgriSprayEnv", "replay"]

#: Observation channels, in order.
CHANNELS = ("uncovered", "covered", "uav", "nofly", "in_field", "leg_time")
N_CHANNELS = len(CHANNELS)

FieldGenerator = Callable[[np.random.Generator], Field]


class AgriSprayEnv(gym.Env[np.ndarray, np.int64]):
    """Cover every target cell of a grid-mapped field with a spraying UAV, in the least time.

    ## Description
    The field is a grid of square cells (targets to spray, free cells that may be flown over,
    no-fly obstacles) with a start cell, after Hirahara & Li's UAV spraying problem. The UAV
    starts on the start cell (already sprayed) and at each step chooses the next target to fly
    to; it flies the shortest obstacle-avoiding path there. Flight times come from the one
    scorer, :func:`agri_gym.score_tour`, so an episode's return is exactly minus the tour's
    flight time.

    ## Action Space
    ``Discrete(H * W)`` where ``(H, W)`` is the canvas (by default the field's own
    ``rows x cols``, so the action is the row-major cell index). Action ``a`` means canvas cell
    ``divmod(a, W)``; the field is anchored at the canvas's top-left corner. Valid actions are
    the targets not yet covered: :meth:`action_masks` (sb3-contrib's convention) and
    ``info["action_mask"]`` give them. An invalid action (covered, free, no-fly, outside the
    field) leaves the UAV where it is, costs ``invalid_action_penalty_s`` and is counted in
    ``info["invalid_actions"]``. The env never raises on an action in the space.

    ## Observation Space
    ``Box(0, 1, (6, H, W), float32)``, channels first, so it feeds a CNN directly and an MLP
    after flattening. Channels: 0 uncovered targets, 1 covered targets, 2 the UAV's cell,
    3 no-fly cells, 4 cells inside the field (zero on the canvas padding), 5 the flight time
    from the UAV to each uncovered target divided by the field's longest leg. A field smaller
    than the canvas is zero-padded (``in_field`` tells the padding apart).

    ## Rewards
    Minus the flight time of each leg in seconds (the scorer's leg time), so the undiscounted
    return of a complete episode is ``-score_tour(field, tour).flight_time_s``. An invalid
    action gives ``-invalid_action_penalty_s`` (by default the field's longest leg, so it is
    never cheaper than a valid move).

    ## Starting State
    The UAV at the start cell, which counts as covered. With ``field_generator`` set, every
    ``reset`` draws a new field from ``self.np_random`` (seeded by ``reset(seed=...)``).

    ## Episode End
    Terminated when every target is covered; truncated after ``max_episode_steps`` steps
    (default ``4 * H * W``).

    ## Arguments
    ``field`` (a :class:`Field`) or ``rows``, ``cols``, ``cell_width_m``, ``speed``, ``start``
    (a rectangle; the default is the paper's 6x6 from (0, 0)); ``canvas=(H, W)`` to fix the
    observation and action size across fields; ``field_generator`` (``rng -> Field``) to draw a
    new field at every reset; ``max_episode_steps``; ``invalid_action_penalty_s``;
    ``render_mode`` in ``"rgb_array"``, ``"human"``, ``"ansi"``.

    ## Info
    ``action_mask``, ``flight_time_s`` (so far), ``coverage``, ``tour`` (so far, a tuple),
    ``invalid_actions``, ``field`` (the current :class:`Field`).

    ## Version History
    * v0: initial version.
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
        try:
            canvas_h, canvas_w = (int(v) for v in canvas)
        except (TypeError, ValueError):
            raise ValueError(f"canvas must be a (rows, cols) pair, got {canvas!r}") from None
        if canvas_h <= 0 or canvas_w <= 0:
            raise ValueError(f"canvas sizes must be positive, got {canvas!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        if max_episode_steps is None:
            max_episode_steps = 4 * canvas_h * canvas_w
        if (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int)
            or (max_episode_steps <= 0)
        ):
            raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
        if invalid_action_penalty_s is not None:
            penalty = float(invalid_action_penalty_s)
            if not np.isfinite(penalty) or penalty < 0:
                raise ValueError(
                    "invalid_action_penalty_s must be a finite number >= 0, "
                    f"got {invalid_action_penalty_s!r}"
                )
        self.canvas = (canvas_h, canvas_w)
        self.field_generator = field_generator
        self.max_episode_steps = max_episode_steps
        self._penalty_arg = invalid_action_penalty_s
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(canvas_h * canvas_w)
        self.observation_space = spaces.Box(
            0.0, 1.0, shape=(N_CHANNELS, canvas_h, canvas_w), dtype=np.float32
        )
        self._renderer: Any = None
        self._set_field(field)
        self._reset_state()

    # ------------------------------------------------------------------------- field setup
    def _set_field(self, field: Field) -> None:
        canvas_h, canvas_w = self.canvas
        if field.rows > canvas_h or field.cols > canvas_w:
            raise ValueError(
                f"field {field.rows}x{field.cols} does not fit the {canvas_h}x{canvas_w} canvas"
            )
        self.field = field
        self._times = travel_time_matrix(field)
        self._max_leg = float(self._times.max()) if field.n_targets > 1 else 1.0
        if self._max_leg <= 0:
            self._max_leg = 1.0
        self.invalid_action_penalty_s = (
            self._max_leg if self._penalty_arg is None else float(self._penalty_arg)
        )
        # canvas index of every field cell and of every target, and the reverse map
        r, c = np.divmod(np.arange(field.n_cells), field.cols)
        self._canvas_of_cell = (r * canvas_w + c).astype(np.int64)
        self._cell_of_canvas = np.full(canvas_h * canvas_w, -1, dtype=np.int64)
        self._cell_of_canvas[self._canvas_of_cell] = np.arange(field.n_cells)
        self._target_canvas = self._canvas_of_cell[field.targets]
        self._target_pos_of_canvas = np.full(canvas_h * canvas_w, -1, dtype=np.int64)
        self._target_pos_of_canvas[self._target_canvas] = np.arange(field.n_targets)
        base = np.zeros((N_CHANNELS, canvas_h * canvas_w), dtype=np.float32)
        kinds = np.asarray(field.kind_grid).ravel()
        base[3, self._canvas_of_cell[kinds == CellKind.NOFLY]] = 1.0
        base[4, self._canvas_of_cell] = 1.0
        self._base_obs = base

    def _reset_state(self) -> None:
        fld = self.field
        start_pos = int(fld.target_position[fld.start])
        self._uncovered = np.ones(fld.n_targets, dtype=bool)
        self._uncovered[start_pos] = False
        self._n_uncovered = fld.n_targets - 1
        self._current_pos = start_pos
        self._tour = [fld.start]
        self._flight_time = 0.0
        self._steps = 0
        self._invalid = 0
        # The observation is kept up to date in place (cheaper than rebuilding it every step).
        obs = self._base_obs.copy()
        obs[0, self._target_canvas] = 1.0
        obs[0, self._target_canvas[start_pos]] = 0.0
        obs[1, self._target_canvas[start_pos]] = 1.0
        obs[2, self._target_canvas[start_pos]] = 1.0
        self._obs_buf = obs
        self._update_leg_channel()

    def _update_leg_channel(self) -> None:
        self._obs_buf[5, self._target_canvas] = (
            self._times[self._current_pos] * self._uncovered / self._max_leg
        )

    # ------------------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode (drawing a new field when a generator is set)."""
        super().reset(seed=seed)
        if self.field_generator is not None:
            self._set_field(self.field_generator(self.np_random))
        self._reset_state()
        if self.render_mode == "human":
            self.render()
        return self._obs(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Fly to the canvas cell ``action`` (see the class docstring)."""
        a = int(action)
        pos = int(self._target_pos_of_canvas[a]) if 0 <= a < self._target_pos_of_canvas.size else -1
        if pos >= 0 and self._uncovered[pos]:
            reward = -float(self._times[self._current_pos, pos])
            self._flight_time -= reward
            self._uncovered[pos] = False
            self._n_uncovered -= 1
            obs = self._obs_buf
            obs[2, self._target_canvas[self._current_pos]] = 0.0
            obs[0, a] = 0.0
            obs[1, a] = 1.0
            obs[2, a] = 1.0
            self._current_pos = pos
            self._update_leg_channel()
            self._tour.append(int(self.field.targets[pos]))
        else:
            reward = -self.invalid_action_penalty_s
            self._invalid += 1
        self._steps += 1
        terminated = self._n_uncovered == 0
        truncated = not terminated and self._steps >= self.max_episode_steps
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, terminated, truncated, self._info()

    def action_masks(self) -> np.ndarray:
        """Boolean mask over the action space: the targets not yet covered."""
        mask = np.zeros(self._target_pos_of_canvas.size, dtype=np.bool_)
        mask[self._target_canvas[self._uncovered]] = True
        return mask

    def _obs(self) -> np.ndarray:
        return self._obs_buf.reshape(self.observation_space.shape).copy()

    def _info(self) -> dict[str, Any]:
        return {
            "action_mask": self.action_masks(),
            "flight_time_s": self._flight_time,
            "coverage": 1.0 - self._n_uncovered / self.field.n_targets,
            "tour": tuple(self._tour),
            "invalid_actions": self._invalid,
            "field": self.field,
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
        return int(self._canvas_of_cell[int(cell)])

    def action_to_cell(self, action: int) -> int:
        """The field cell an action points at, or -1 for canvas padding."""
        return int(self._cell_of_canvas[int(action)])

    # ---------------------------------------------------------------------------- rendering
    def render(self) -> Any:
        """Render per ``render_mode`` (drawing lives in :mod:`agri_gym.render`)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        from agri_gym import render as _render

        if self.render_mode == "ansi":
            return _render.ansi(self.field, self._tour)
        frame = _render.rgb_array(self.field, self._tour)
        if self.render_mode == "rgb_array":
            return frame
        if self._renderer is None:
            self._renderer = _render.HumanWindow()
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
    flies there. For a valid tour the result equals ``-score_tour(field, tour).flight_time_s``.
    """
    from agri_gym.tour import as_tour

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
