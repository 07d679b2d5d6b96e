"""Drawing: an RGB frame (numpy only, fast), a terminal picture, a matplotlib window and PNGs.

Matplotlib is imported only by :class:`HumanWindow` and :func:`plot_tour`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agri_gym.field import CellKind, Field

__all__ = ["HumanWindow", "ansi", "plot_tour", "rgb_array"]

CELL_PX = 24
_COLOURS = {
    CellKind.TARGET: (186, 219, 140),  # crop to spray
    CellKind.FREE: (222, 206, 170),  # farm track
    CellKind.NOFLY: (90, 90, 90),  # obstacle
}
_COVERED = (92, 160, 70)
_PATH = (200, 30, 30)
_START = (30, 60, 200)


def _draw_line(img: np.ndarray, p0: tuple[float, float], p1: tuple[float, float]) -> None:
    n = int(max(abs(p1[0] - p0[0]), abs(p1[1] - p0[1]))) + 1
    xs = np.linspace(p0[0], p1[0], n).round().astype(int)
    ys = np.linspace(p0[1], p1[1], n).round().astype(int)
    h, w = img.shape[:2]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            xx, yy = np.clip(xs + dx, 0, w - 1), np.clip(ys + dy, 0, h - 1)
            img[yy, xx] = _PATH


def rgb_array(field: Field, tour: Sequence[int], cell_px: int = CELL_PX) -> np.ndarray:
    """The field, its obstacles and the path flown so far as an ``(H, W, 3)`` uint8 image."""
    grid = np.asarray(field.kind_grid)
    colours = np.zeros((field.rows, field.cols, 3), dtype=np.uint8)
    for kind, colour in _COLOURS.items():
        colours[grid == kind] = colour
    for cell in tour:
        if 0 <= cell < field.n_cells and field.kinds[cell] is CellKind.TARGET:
            colours[divmod(cell, field.cols)] = _COVERED
    img = np.repeat(np.repeat(colours, cell_px, axis=0), cell_px, axis=1)
    img[::cell_px, :] = 255  # grid lines
    img[:, ::cell_px] = 255
    scale = cell_px / field.cell_width_m
    targets = [c for c in tour if 0 <= c < field.n_cells and field.target_position[c] >= 0]
    for a, b in itertools.pairwise(targets):
        pts = field.leg_waypoints_m(a, b)
        for p, q in itertools.pairwise(pts):
            _draw_line(img, (p[0] * scale, p[1] * scale), (q[0] * scale, q[1] * scale))
    start_r, start_c = divmod(field.start, field.cols)
    inset = cell_px // 4
    img[
        start_r * cell_px + inset : (start_r + 1) * cell_px - inset,
        start_c * cell_px + inset : (start_c + 1) * cell_px - inset,
    ] = _START
    return img


def ansi(field: Field, tour: Sequence[int]) -> str:
    """A terminal picture: ``S`` start, ``@`` the UAV, ``*`` covered, ``.`` to spray."""
    chars = list(field.to_ascii().replace("\n", ""))
    for cell in tour:
        if 0 <= cell < field.n_cells and field.kinds[cell] is CellKind.TARGET:
            chars[cell] = "*"
    chars[field.start] = "S"
    if tour and 0 <= tour[-1] < field.n_cells:
        chars[tour[-1]] = "@"
    rows = ["".join(chars[r * field.cols : (r + 1) * field.cols]) for r in range(field.rows)]
    return "\n".join(rows) + "\n"


class HumanWindow:
    """A matplotlib window showing frames (render_mode="human")."""

    def __init__(self) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        self._fig, self._ax = plt.subplots()
        self._ax.set_axis_off()
        self._image: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Draw a frame and let the GUI event loop run briefly."""
        if self._image is None:
            self._image = self._ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._plt.pause(0.001)

    def close(self) -> None:
        """Close the window."""
        self._plt.close(self._fig)


def plot_tour(
    field: Field, tour: Sequence[int], path: str | Path, title: str = "", dpi: int = 120
) -> Path:
    """Save a PNG of the field and a tour's flown path (obstacle detours drawn as flown)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    w = field.cell_width_m
    fig, ax = plt.subplots(figsize=(max(3.0, field.cols * 0.6), max(3.0, field.rows * 0.6)))
    grid = np.asarray(field.kind_grid)
    colours = np.zeros((field.rows, field.cols, 3))
    for kind, colour in _COLOURS.items():
        colours[grid == kind] = np.array(colour) / 255.0
    ax.imshow(colours, extent=(0, field.cols * w, field.rows * w, 0))
    targets = [c for c in tour if 0 <= c < field.n_cells and field.target_position[c] >= 0]
    for a, b in itertools.pairwise(targets):
        pts = np.array(field.leg_waypoints_m(a, b))
        ax.plot(pts[:, 0], pts[:, 1], color="tab:red", lw=1.5)
    sx, sy = field.centre_m(field.start)
    ax.plot([sx], [sy], "o", color="tab:blue", ms=8, label="start")
    if targets:
        ex, ey = field.centre_m(targets[-1])
        ax.plot([ex], [ey], "s", color="black", ms=6, label="end")
    ax.set_xticks(np.arange(0, field.cols * w + 1e-9, w))
    ax.set_yticks(np.arange(0, field.rows * w + 1e-9, w))
    ax.grid(True, color="white", lw=0.5)
    ax.tick_params(labelbottom=False, labelleft=False)
    ax.set_title(title or field.name)
    ax.legend(loc="upper right", fontsize="small")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return out
