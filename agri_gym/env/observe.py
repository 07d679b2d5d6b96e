"""Observation builders of :class:`agri_gym.env.AgriSprayEnv`: the full canvas and the window.

Each builder reads only what the env hands it: a :class:`~agri_gym.env.state.FieldLayout` when
the field changes and an :class:`~agri_gym.env.state.EnvState` after a step. It keeps its arrays
up to date in place as the UAV moves (O(1) per step) and builds the observation
(:meth:`observe`). The documented layout is in the env's docstring. The window builder
precomputes, once per field, the flight time from every target to every cell of the window
around it (:func:`window_legs_s`), so a step needs no geometry call for it.
"""

from __future__ import annotations

import math
import weakref
from typing import Any

import numpy as np
from gymnasium import spaces

from agri_gym.env.state import EnvState, FieldLayout, check_table_bytes
from agri_gym.field import CellKind, Field

__all__ = [
    "CHANNELS",
    "N_CHANNELS",
    "PHYSICS_CHANNELS",
    "SUMMARY_CHANNELS",
    "CanvasObserver",
    "PhysicsObserver",
    "WindowObserver",
    "window_legs_s",
]

#: Observation channels (the canvas, and the egocentric window), in order.
CHANNELS = ("uncovered", "covered", "uav", "nofly", "in_field", "leg_time")
N_CHANNELS = len(CHANNELS)
#: Channels of the window mode's coarse global summary, in order.
SUMMARY_CHANNELS = ("uncovered", "nofly", "in_field", "uav")
#: Channels of the physics observation (the canvas's first five, then the flight's state; the
#: scalars are constant planes, so a fully convolutional policy sees them on any crop).
PHYSICS_CHANNELS = (
    *CHANNELS[:5],
    "marginal_time",
    "station",
    "offered",
    "heading_x",
    "heading_y",
    "at_rest",
    "liquid_left",
    "battery_soc",
    "home_time",
)


class CanvasObserver:
    """``Box(0, 1, (6, H, W))``: the whole field on a fixed canvas (the default)."""

    def __init__(self, canvas: tuple[int, int]) -> None:
        self.canvas = canvas
        self.space = spaces.Box(0.0, 1.0, shape=(N_CHANNELS, *canvas), dtype=np.float32)

    def set_field(self, layout: FieldLayout) -> None:
        """Static channels of a new field."""
        base = np.zeros((N_CHANNELS, self.canvas[0] * self.canvas[1]), dtype=np.float32)
        kinds = np.asarray(layout.field.kind_grid).ravel()
        base[3, layout.canvas_of_cell[kinds == CellKind.NOFLY]] = 1.0
        base[4, layout.canvas_of_cell] = 1.0
        self._base = base
        self._target_canvas = layout.target_canvas

    def reset(self, state: EnvState) -> None:
        """Dynamic channels at the start of an episode."""
        obs = self._base.copy()
        tc = state.layout.target_canvas
        start = tc[state.position]
        obs[0, tc] = 1.0
        obs[0, start] = 0.0
        obs[1, start] = 1.0
        obs[2, start] = 1.0
        self._buf = obs
        self._fresh = False

    def moved(self, state: EnvState, prev: int, pos: int) -> None:
        """The UAV flew from target position ``prev`` to ``pos`` (now covered)."""
        self.covered(pos)
        obs, tc = self._buf, self._target_canvas
        obs[2, tc[prev]] = 0.0
        obs[2, tc[pos]] = 1.0

    def covered(self, pos: int) -> None:
        """Target position ``pos`` was sprayed by another drone (the UAV stays where it is)."""
        obs, tc = self._buf, self._target_canvas
        obs[0, tc[pos]] = 0.0
        obs[1, tc[pos]] = 1.0
        self._fresh = False

    def local_leg(self, prev: int, pos: int) -> float | None:
        """A leg time this builder already holds (none: the canvas keeps no table)."""
        return None

    def observe(self, state: EnvState) -> np.ndarray:
        """The observation (the leg-time row is refreshed once per move)."""
        if not self._fresh:
            layout = state.layout
            row, tc = self._buf[5], layout.target_canvas
            if layout.dense_times_s is not None:
                row[tc] = layout.dense_times_s[state.position] * state.uncovered / layout.max_leg_s
            else:
                todo = np.flatnonzero(state.uncovered)
                row[tc] = 0.0
                legs = layout.leg_times_s(state.position, todo)
                row[tc[todo]] = np.minimum(legs / layout.max_leg_s, 1.0)
            self._fresh = True
        return self._buf.reshape(self.space.shape).copy()  # type: ignore[arg-type]


class PhysicsObserver(CanvasObserver):
    """``Box(-1, 1, (14, H, W))``: the canvas with the flight's state (:data:`PHYSICS_CHANNELS`).

    Channel 5 (where the canvas has the leg time) is the *marginal* time: what flying to each
    uncovered target now adds to the scored flight time under the field's motion model
    (``EnvState.marginal_s``: a leg that carries the open straight run on costs less than one
    that turns), over the layout's ``max_leg_s``, clipped to 1; on the station, while the
    return is offered, the flight home plus the turnaround. Under the paper's model it is
    the canvas's leg time. Then the station (one-hot), the targets the mask offers now (those
    that fit the tank and the battery), the heading's ``dx`` and ``dy`` (the last move's
    chord), whether the UAV is at rest, the liquid left and the battery's state of charge (each
    a constant plane), and the time from each target home over ``max_leg_s``.
    """

    def __init__(self, canvas: tuple[int, int]) -> None:
        super().__init__(canvas)
        shape = (len(PHYSICS_CHANNELS), *canvas)
        self.space = spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)

    def set_field(self, layout: FieldLayout) -> None:
        """Static channels of a new field: the canvas's, the station and the time home."""
        super().set_field(layout)
        extra = np.zeros((len(PHYSICS_CHANNELS) - N_CHANNELS, self._base.shape[1]), np.float32)
        base = np.concatenate([self._base, extra])
        base[5] = 0.0
        start = layout.start_position
        base[6, layout.target_canvas[start]] = 1.0
        every = np.arange(layout.targets.size)
        home = layout.leg_times_s(start, every) / layout.max_leg_s
        base[13, layout.target_canvas] = np.minimum(home, 1.0)
        self._base = base

    def observe(self, state: EnvState) -> np.ndarray:
        """The observation (the flight's rows from the state)."""
        buf, layout = self._buf, state.layout
        tc = layout.target_canvas
        buf[5] = 0.0
        if state.marginal_s is not None:
            todo = np.flatnonzero(state.uncovered)
            buf[5, tc[todo]] = np.minimum(state.marginal_s[todo] / layout.max_leg_s, 1.0)
            home = tc[layout.start_position]
            if state.offered is not None and state.offered[home]:
                marginal = state.marginal_s[layout.start_position] / layout.max_leg_s
                buf[5, home] = min(marginal, 1.0)
        buf[7] = 0.0 if state.offered is None else state.offered
        buf[8] = state.heading[0]
        buf[9] = state.heading[1]
        buf[10] = float(state.at_rest)
        buf[11] = state.liquid_left
        buf[12] = state.battery_soc
        return buf.reshape(self.space.shape).copy()  # type: ignore[arg-type]


_WINDOW_LEGS: weakref.WeakKeyDictionary[Field, dict[int, np.ndarray]] = weakref.WeakKeyDictionary()


def window_legs_s(field: Field, window: int) -> np.ndarray:
    """Flight time (s) from every target to every cell of the ``window x window`` around it.

    ``(n_targets, window**2)`` float64, row-major window offsets, ``inf`` where the cell is not
    a target (or lies beyond the edge). Exact (the scorer's legs, ``leg_distances_m / speed``,
    one batched call over the half of the offsets that symmetry leaves): about 800,000 legs
    and 15 MB at 100x100 with ``window=15``. Cached per field and window. At most
    :data:`agri_gym.env.state.MAX_TABLE_BYTES` (1 GiB), checked before it is made.
    """
    cache = _WINDOW_LEGS.setdefault(field, {})
    if window in cache:
        return cache[window]
    p, k = window // 2, window
    check_table_bytes(
        8 * field.n_targets * k * k,
        f"the window observation's leg table ({field.n_targets:,} targets x {k} x {k} cells)",
        "use a smaller window or a smaller field",
    )
    rows, cols = field.rows, field.cols
    tpos = np.full((rows + 2 * p, cols + 2 * p), -1, dtype=np.int64)
    tpos[p : p + rows, p : p + cols] = np.asarray(field.target_position).reshape(rows, cols)
    targets = np.asarray(field.targets)
    tr, tc = np.divmod(targets, cols)
    table = np.full((targets.size, k * k), np.inf)
    table[:, p * k + p] = 0.0
    src, dst, off, mirror = [], [], [], []
    for dr in range(0, p + 1):
        for dc in range(-p, p + 1):
            if dr == 0 and dc <= 0:
                continue  # the other half is the same legs reversed
            other = tpos[tr + p + dr, tc + p + dc]
            ok = np.flatnonzero(other >= 0)
            src.append(ok)
            dst.append(other[ok])
            off.append(np.full(ok.size, (dr + p) * k + dc + p))
            mirror.append(np.full(ok.size, (p - dr) * k + p - dc))
    if not src:  # a 1 x 1 window: the UAV's own cell only
        table.setflags(write=False)
        cache[window] = table
        return table
    a, b = np.concatenate(src), np.concatenate(dst)
    if a.size:
        legs = field.leg_distances_m(targets[a], targets[b]) / field.drone.speed_mps
        table[a, np.concatenate(off)] = legs
        table[b, np.concatenate(mirror)] = legs
    table.setflags(write=False)
    cache[window] = table
    return table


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

    def set_field(self, layout: FieldLayout) -> None:
        """Padded static layers and the summary's blocks of a new field."""
        fld, p = layout.field, self.window // 2
        kinds = np.asarray(fld.kind_grid)
        # Padded by half a window, so every window is one slice (no bounds checks per step).
        shape = (fld.rows + 2 * p, fld.cols + 2 * p)
        self._inner = (slice(p, p + fld.rows), slice(p, p + fld.cols))
        pad = np.zeros((N_CHANNELS, *shape), dtype=np.float32)
        pad[3] = 1.0  # beyond the edge is the geofence
        pad[3][self._inner] = kinds == CellKind.NOFLY
        pad[4][self._inner] = 1.0
        self._pad_base = pad
        self._norm = self.window * fld.cell_width_m * math.sqrt(2.0) / fld.drone.speed_mps
        self._legs = window_legs_s(fld, self.window)
        # the leg-time channel's values, scaled and clipped once per field (inf, a cell that
        # is no target, becomes 1 and is then zeroed by the uncovered channel in observe)
        channel = np.minimum(self._legs * (1.0 / self._norm), 1.0).astype(np.float32)
        self._leg_channel = channel.reshape(fld.n_targets, self.window, self.window)
        self._rows, self._cols = fld.rows, fld.cols
        self._n_targets = fld.n_targets
        self._target_row, self._target_col = layout.target_row, layout.target_col
        self._half = p
        # the position and coverage vectors, each target's and each count's, made once per
        # field: the same float64 division rounded to float32 as building them per step
        rows = np.asarray(layout.target_row, dtype=np.int64)
        cols = np.asarray(layout.target_col, dtype=np.int64)
        self._position_obs = np.stack([rows / fld.rows, cols / fld.cols], axis=1).astype(np.float32)
        counts = np.arange(fld.n_targets + 1, dtype=np.int64)
        self._coverage_obs = (1.0 - counts / fld.n_targets).astype(np.float32)[:, None]
        sh, sw = self.summary
        block = (
            ((np.arange(fld.rows) * sh) // fld.rows)[:, None] * sw
            + ((np.arange(fld.cols) * sw) // fld.cols)[None, :]
        ).ravel()
        n_blocks = sh * sw
        per_block = np.bincount(block, minlength=n_blocks).astype(np.float64)
        weight = np.where(per_block > 0, 1.0 / np.maximum(per_block, 1.0), 0.0)
        self._block_of_target = block[layout.targets].tolist()
        self._block_rc = [divmod(b, sw) for b in range(n_blocks)]
        self._weight = weight.tolist()
        self._targets_per_block = np.bincount(block[layout.targets], minlength=n_blocks)
        summary = np.zeros((len(SUMMARY_CHANNELS), n_blocks), dtype=np.float32)
        summary[0] = self._targets_per_block * weight
        summary[1] = np.bincount(block, weights=kinds.ravel() == CellKind.NOFLY, minlength=n_blocks)
        summary[1] *= weight
        summary[2] = per_block > 0
        self._summary_base = summary.reshape(len(SUMMARY_CHANNELS), sh, sw)

    def reset(self, state: EnvState) -> None:
        """Dynamic layers at the start of an episode."""
        p = self.window // 2
        layout = state.layout
        pad = self._pad_base.copy()
        pad[0][self._inner] = np.asarray(layout.field.kind_grid) == CellKind.TARGET
        self._pad = pad
        # (channels, block rows, block cols), written by (row, col) of the block: a stored flat
        # view would come back from a pickle as a separate copy, and reshaping per step costs
        summ = self._summary_base.copy()
        self._summ = summ
        self._ucount = self._targets_per_block.tolist()
        start = state.position
        r, c = layout.target_row[start] + p, layout.target_col[start] + p
        pad[0, r, c] = 0.0
        pad[1, r, c] = 1.0
        pad[2, r, c] = 1.0
        block = self._block_of_target[start]
        self._cover_block(block)
        br, bc = self._block_rc[block]
        summ[3, br, bc] = 1.0

    def _cover_block(self, block: int) -> None:
        # from the integer count, so the share never drifts by rounding
        self._ucount[block] -= 1
        br, bc = self._block_rc[block]
        self._summ[0, br, bc] = self._ucount[block] * self._weight[block]

    def moved(self, state: EnvState, prev: int, pos: int) -> None:
        """The UAV flew from target position ``prev`` to ``pos`` (now covered).

        ``pos`` is where the leg ended; on a mission's last leg the UAV then flies home, so it
        need not be ``state.position``.
        """
        self.advance(prev, pos)

    def advance(self, prev: int, pos: int) -> None:
        """:meth:`moved` without the state, which the window does not read (the env's step)."""
        p, rows, cols = self._half, self._target_row, self._target_col
        r, c = rows[pos] + p, cols[pos] + p
        pad = self._pad
        pad[0, r, c] = 0.0
        pad[1, r, c] = 1.0
        pad[2, r, c] = 1.0
        pad[2, rows[prev] + p, cols[prev] + p] = 0.0
        blocks, block_rc, summ, ucount = (
            self._block_of_target,
            self._block_rc,
            self._summ,
            self._ucount,
        )
        block = blocks[pos]
        br, bc = block_rc[blocks[prev]]
        summ[3, br, bc] = 0.0
        br, bc = block_rc[block]
        summ[3, br, bc] = 1.0
        # from the integer count, so the share never drifts by rounding
        ucount[block] -= 1
        summ[0, br, bc] = ucount[block] * self._weight[block]

    def covered(self, pos: int) -> None:
        """Target position ``pos`` was sprayed by another drone (the UAV stays where it is)."""
        p = self._half
        r, c = self._target_row[pos] + p, self._target_col[pos] + p
        self._pad[0, r, c] = 0.0
        self._pad[1, r, c] = 1.0
        self._cover_block(self._block_of_target[pos])

    def local_leg(self, prev: int, pos: int) -> float | None:
        """The leg's time from the window table when ``pos`` lies in ``prev``'s window."""
        p, rows, cols = self._half, self._target_row, self._target_col
        dr = rows[pos] - rows[prev]
        dc = cols[pos] - cols[prev]
        if abs(dr) > p or abs(dc) > p:
            return None
        return float(self._legs[prev, (dr + p) * self.window + dc + p])

    def observe(self, state: EnvState) -> dict[str, Any]:
        """The observation."""
        return self.observe_at(state.position, state.n_uncovered, state.heading)

    def observe_at(self, position: int, n_uncovered: int, heading: np.ndarray) -> dict[str, Any]:
        """:meth:`observe` from the three things of the state it reads (the env's step)."""
        k = self.window
        r, c = self._target_row[position], self._target_col[position]
        win = self._pad[:, r : r + k, c : c + k].copy()
        # the uncovered channel is 1 exactly on the targets still to spray: the leg times there
        np.multiply(self._leg_channel[position], win[0], out=win[5])
        return {
            "window": win,
            "summary": self._summ.copy(),
            "heading": heading.copy(),
            "position": self._position_obs[position].copy(),
            "coverage": self._coverage_obs[n_uncovered].copy(),
        }
