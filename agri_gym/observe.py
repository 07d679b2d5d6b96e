"""Observation builders of :class:`agri_gym.env.AgriSprayEnv`: the full canvas and the window.

Each builder keeps its arrays up to date in place as the UAV moves (O(1) per step), asks the
env for the leg times it needs from the UAV's cell (:meth:`needed`: target positions, so the
env can fetch them with the step's own leg in one geometry call) and builds the observation
from them (:meth:`observe`). The documented layout is in the env's docstring.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces

from agri_gym.field import CellKind

if TYPE_CHECKING:
    from agri_gym.env import AgriSprayEnv

__all__ = ["CHANNELS", "N_CHANNELS", "SUMMARY_CHANNELS", "CanvasObserver", "WindowObserver"]

#: Observation channels (the canvas, and the egocentric window), in order.
CHANNELS = ("uncovered", "covered", "uav", "nofly", "in_field", "leg_time")
N_CHANNELS = len(CHANNELS)
#: Channels of the window mode's coarse global summary, in order.
SUMMARY_CHANNELS = ("uncovered", "nofly", "in_field", "uav")


class CanvasObserver:
    """``Box(0, 1, (6, H, W))``: the whole field on a fixed canvas (the default)."""

    def __init__(self, canvas: tuple[int, int]) -> None:
        self.canvas = canvas
        self.space = spaces.Box(0.0, 1.0, shape=(N_CHANNELS, *canvas), dtype=np.float32)

    def set_field(self, env: AgriSprayEnv) -> None:
        """Static channels of a new field."""
        base = np.zeros((N_CHANNELS, self.canvas[0] * self.canvas[1]), dtype=np.float32)
        kinds = np.asarray(env.field.kind_grid).ravel()
        base[3, env._canvas_of_cell[kinds == CellKind.NOFLY]] = 1.0
        base[4, env._canvas_of_cell] = 1.0
        self._base = base
        self._all = np.arange(env.field.n_targets)

    def reset(self, env: AgriSprayEnv) -> None:
        """Dynamic channels at the start of an episode."""
        obs = self._base.copy()
        tc = env._target_canvas
        start = tc[env._current_pos]
        obs[0, tc] = 1.0
        obs[0, start] = 0.0
        obs[1, start] = 1.0
        obs[2, start] = 1.0
        self._buf = obs

    def moved(self, env: AgriSprayEnv, prev: int, pos: int) -> None:
        """The UAV flew from target position ``prev`` to ``pos`` (now covered)."""
        obs, tc = self._buf, env._target_canvas
        obs[2, tc[prev]] = 0.0
        obs[0, tc[pos]] = 0.0
        obs[1, tc[pos]] = 1.0
        obs[2, tc[pos]] = 1.0

    def needed(self, env: AgriSprayEnv) -> np.ndarray:
        """Target positions whose leg time from the UAV the observation shows."""
        # The dense matrix gives a whole row as cheaply as a part of it.
        return self._all if env._times is not None else np.flatnonzero(env._uncovered)

    def observe(self, env: AgriSprayEnv, legs_s: np.ndarray) -> np.ndarray:
        """The observation, given the leg times to :meth:`needed`."""
        row = self._buf[5]
        if env._times is not None:
            row[env._target_canvas] = legs_s * env._uncovered / env._max_leg
        else:
            row[env._target_canvas] = 0.0
            row[env._target_canvas[self.needed(env)]] = np.minimum(legs_s / env._max_leg, 1.0)
        return self._buf.reshape(self.space.shape).copy()  # type: ignore[arg-type]


class WindowObserver:
    """A ``Dict``: the ``K x K`` window around the UAV, a pooled summary, heading, position."""

    def __init__(self, window: int, summary: tuple[int, int]) -> None:
        self.window = window
        self.summary = summary
        box = spaces.Box
        self.space = spaces.Dict(
            {
                "window": box(0.0, 1.0, (N_CHANNELS, window, window), np.float32),
                "summary": box(0.0, 1.0, (len(SUMMARY_CHANNELS), *summary), np.float32),
                "heading": box(-1.0, 1.0, (2,), np.float32),
                "position": box(0.0, 1.0, (2,), np.float32),
                "coverage": box(0.0, 1.0, (1,), np.float32),
            }
        )

    def set_field(self, env: AgriSprayEnv) -> None:
        """Padded static layers and the summary's blocks of a new field."""
        fld, p = env.field, self.window // 2
        kinds = np.asarray(fld.kind_grid)
        # Padded by half a window, so every window is one slice (no bounds checks per step).
        shape = (fld.rows + 2 * p, fld.cols + 2 * p)
        self._inner = (slice(p, p + fld.rows), slice(p, p + fld.cols))
        pad = np.zeros((N_CHANNELS, *shape), dtype=np.float32)
        pad[3] = 1.0  # beyond the edge is the geofence
        pad[3][self._inner] = kinds == CellKind.NOFLY
        pad[4][self._inner] = 1.0
        self._pad_base = pad
        upos = np.full(shape, -1, dtype=np.int64)
        upos[self._inner] = np.asarray(fld.target_position).reshape(fld.rows, fld.cols)
        self._upos_base = upos
        self._norm = self.window * fld.cell_width_m * math.sqrt(2.0) / fld.drone.speed_mps
        self._rows, self._cols = fld.rows, fld.cols
        sh, sw = self.summary
        block = (
            ((np.arange(fld.rows) * sh) // fld.rows)[:, None] * sw
            + ((np.arange(fld.cols) * sw) // fld.cols)[None, :]
        ).ravel()
        n_blocks = sh * sw
        per_block = np.bincount(block, minlength=n_blocks).astype(np.float64)
        weight = np.where(per_block > 0, 1.0 / np.maximum(per_block, 1.0), 0.0)
        self._block_of_target = block[env._targets].tolist()
        self._weight = weight.tolist()
        self._targets_per_block = np.bincount(block[env._targets], minlength=n_blocks)
        summary = np.zeros((len(SUMMARY_CHANNELS), n_blocks), dtype=np.float32)
        summary[0] = self._targets_per_block * weight
        summary[1] = np.bincount(block, weights=kinds.ravel() == CellKind.NOFLY, minlength=n_blocks)
        summary[1] *= weight
        summary[2] = per_block > 0
        self._summary_base = summary

    def reset(self, env: AgriSprayEnv) -> None:
        """Dynamic layers at the start of an episode."""
        p = self.window // 2
        pad = self._pad_base.copy()
        pad[0][self._inner] = np.asarray(env.field.kind_grid) == CellKind.TARGET
        self._pad = pad
        self._upos = self._upos_base.copy()
        summ = self._summary_base.copy()
        self._summ = summ.reshape(len(SUMMARY_CHANNELS), *self.summary)
        self._summ_flat = summ  # a view: blocks are updated in place, one scalar per move
        self._ucount = self._targets_per_block.tolist()
        start = env._current_pos
        r, c = env._t_row[start] + p, env._t_col[start] + p
        pad[0, r, c] = 0.0
        pad[1, r, c] = 1.0
        pad[2, r, c] = 1.0
        self._upos[r, c] = -1
        self._cover_block(self._block_of_target[start])
        summ[3, self._block_of_target[start]] = 1.0

    def _cover_block(self, block: int) -> None:
        # from the integer count, so the share never drifts by rounding
        self._ucount[block] -= 1
        self._summ_flat[0, block] = self._ucount[block] * self._weight[block]

    def moved(self, env: AgriSprayEnv, prev: int, pos: int) -> None:
        """The UAV flew from target position ``prev`` to ``pos`` (now covered)."""
        p = self.window // 2
        r, c = env._t_row[pos] + p, env._t_col[pos] + p
        pad = self._pad
        pad[0, r, c] = 0.0
        pad[1, r, c] = 1.0
        pad[2, r, c] = 1.0
        pad[2, env._t_row[prev] + p, env._t_col[prev] + p] = 0.0
        self._upos[r, c] = -1
        block = self._block_of_target[pos]
        self._cover_block(block)
        self._summ_flat[3, self._block_of_target[prev]] = 0.0
        self._summ_flat[3, block] = 1.0

    def needed(self, env: AgriSprayEnv) -> np.ndarray:
        """Uncovered target positions in the window, row-major."""
        pos, k = env._current_pos, self.window
        r, c = env._t_row[pos], env._t_col[pos]
        win = self._upos[r : r + k, c : c + k]
        self._sel = win >= 0  # kept for observe(): the state does not change in between
        return win[self._sel]

    def observe(self, env: AgriSprayEnv, legs_s: np.ndarray) -> dict[str, Any]:
        """The observation, given the leg times to :meth:`needed`."""
        pos, k = env._current_pos, self.window
        r, c = env._t_row[pos], env._t_col[pos]
        win = self._pad[:, r : r + k, c : c + k].copy()
        if legs_s.size:
            win[5][self._sel] = np.minimum(legs_s * (1.0 / self._norm), 1.0)
        return {
            "window": win,
            "summary": self._summ.copy(),
            "heading": env._heading.copy(),
            "position": np.array((r / self._rows, c / self._cols), dtype=np.float32),
            "coverage": np.array((1.0 - env._n_uncovered / env.field.n_targets,), np.float32),
        }
