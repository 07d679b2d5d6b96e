"""Compiled kernels of :mod:`agri_gym.geometry` (numba; imported only for fields with no-fly cells).

``blocked`` is the ``(rows + 2, cols + 2)`` padded grid (outside the field counts as blocked: the
geofence) and ``real`` the same grid with only the field's own no-fly cells. Coordinates are in
cell units: cell ``(r, c)`` spans ``x in [c, c + 1]``, ``y in [r, r + 1]``.

A segment is *visible* unless it

* runs for a positive length through the interior of a no-fly cell,
* runs along a grid edge between two blocked cells of which at least one is the field's own
  (an edge between a no-fly cell and a flyable cell, or the field's border, is fine), or
* passes through a *pinch*: a vertex where exactly two diagonal cells are blocked.
"""

from __future__ import annotations

import math
import os

# Busy-waiting OpenMP threads make every parallel launch cost milliseconds on a loaded machine;
# the policy is read once, when the runtime starts (the engine sets the same, see
# planners/engine/__init__.py), so it is set before the first kernel of either runs.
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

import numpy as np
from numba import njit, prange

_TIE = 1e-10
# the straight-line bound of _via_corners, scaled down: rounding is ~1e-16 relative
_PRUNE_SHRINK = 1.0 - 1e-9


@njit(cache=True, inline="always")
def _pinch(blocked: np.ndarray, x: int, y: int) -> bool:
    ul = blocked[y, x]
    ur = blocked[y, x + 1]
    ll = blocked[y + 1, x]
    lr = blocked[y + 1, x + 1]
    return (ul and lr and not ur and not ll) or (ur and ll and not ul and not lr)


@njit(cache=True)
def _axis_visible(
    u0: float, u1: float, w: float, blocked: np.ndarray, real: np.ndarray, horizontal: bool
) -> bool:
    lo = min(u0, u1)
    hi = max(u0, u1)
    first = math.floor(lo)
    last = math.ceil(hi) - 1
    on_line = w == math.floor(w)
    line = int(w)
    for c in range(first, last + 1):
        if on_line:
            if horizontal:
                a = blocked[line, c + 1]
                b = blocked[line + 1, c + 1]
                ra = real[line, c + 1]
                rb = real[line + 1, c + 1]
            else:
                a = blocked[c + 1, line]
                b = blocked[c + 1, line + 1]
                ra = real[c + 1, line]
                rb = real[c + 1, line + 1]
            if a and b and (ra or rb):
                return False
        else:
            cell = math.floor(w)
            if horizontal:
                if blocked[cell + 1, c + 1]:
                    return False
            elif blocked[c + 1, cell + 1]:
                return False
    if on_line:
        for v in range(first + 1, last + 1):
            if horizontal:
                if _pinch(blocked, v, line):
                    return False
            elif _pinch(blocked, line, v):
                return False
    return True


@njit(cache=True, inline="always")
def _grid_lines(u0: float, u1: float) -> tuple[int, int, int]:
    """The integer grid lines strictly between ``u0`` and ``u1``: first, count and step."""
    if u1 > u0:
        first = math.floor(u0) + 1
        return first, math.ceil(u1) - first, 1
    first = math.ceil(u0) - 1
    return first, first - math.floor(u1), -1


@njit(cache=True, inline="always")
def _cross(
    tx: float,
    ty: float,
    ix: int,
    iy: int,
    x_first: int,
    x_step: int,
    y_first: int,
    y_step: int,
    blocked: np.ndarray,
) -> tuple[bool, int, int, float]:
    """The walk over the next grid line (or vertex): ``(open, ix, iy, t)`` after it."""
    if abs(tx - ty) < _TIE:
        # through a grid vertex: squeezing between two diagonal no-fly cells is not allowed
        if _pinch(blocked, x_first + ix * x_step, y_first + iy * y_step):
            return False, ix, iy, 0.0
        return True, ix + 1, iy + 1, max(tx, ty)
    if tx < ty:
        return True, ix + 1, iy, tx
    return True, ix, iy + 1, ty


@njit(cache=True)
def visible(
    px: float, py: float, qx: float, qy: float, blocked: np.ndarray, real: np.ndarray
) -> bool:
    """Whether the straight segment ``p -> q`` may be flown (see the module docstring)."""
    dx = qx - px
    dy = qy - py
    if dx == 0.0 and dy == 0.0:
        return True
    if dy == 0.0:
        return _axis_visible(px, qx, py, blocked, real, True)
    if dx == 0.0:
        return _axis_visible(py, qy, px, blocked, real, False)
    x_first, nx, x_step = _grid_lines(px, qx)
    y_first, ny, y_step = _grid_lines(py, qy)
    ix = 0
    iy = 0
    t_prev = 0.0
    while True:
        tx = (x_first + ix * x_step - px) / dx if ix < nx else 2.0
        ty = (y_first + iy * y_step - py) / dy if iy < ny else 2.0
        last = tx >= 2.0 and ty >= 2.0
        t_next = 1.0 if last else min(tx, ty)
        tm = 0.5 * (t_prev + t_next)
        mx = px + tm * dx
        my = py + tm * dy
        if blocked[math.floor(my) + 1, math.floor(mx) + 1]:
            return False
        if last:
            return True
        ok, ix, iy, t_prev = _cross(tx, ty, ix, iy, x_first, x_step, y_first, y_step, blocked)
        if not ok:
            return False


@njit(cache=True)
def visible_clear(
    px: float,
    py: float,
    qx: float,
    qy: float,
    blocked: np.ndarray,
    real: np.ndarray,
    clear: np.ndarray,
) -> bool:
    """:func:`visible`, the same answer, leaping across open ground.

    ``clear[r, c]`` is the Chebyshev distance of padded cell ``(r, c)`` to the nearest blocked
    one (0 on a blocked cell). Where the walk stands in a cell of clearance ``k >= 4``, every
    cell within ``k - 1`` of it is open, so is every vertex of the cells within ``k - 2``: the
    segment's next ``k - 3`` cells (in either axis) hold nothing to hit, and the walk jumps
    them, then recounts the grid lines it passed. Near obstacles it walks cell by cell, as
    :func:`visible` does.
    """
    dx = qx - px
    dy = qy - py
    if dx == 0.0 or dy == 0.0:
        return visible(px, py, qx, qy, blocked, real)
    x_first, nx, x_step = _grid_lines(px, qx)
    y_first, ny, y_step = _grid_lines(py, qy)
    span = max(abs(dx), abs(dy))
    ix = 0
    iy = 0
    t_prev = 0.0
    while True:
        tx = (x_first + ix * x_step - px) / dx if ix < nx else 2.0
        ty = (y_first + iy * y_step - py) / dy if iy < ny else 2.0
        last = tx >= 2.0 and ty >= 2.0
        t_next = 1.0 if last else min(tx, ty)
        tm = 0.5 * (t_prev + t_next)
        cx = math.floor(px + tm * dx) + 1
        cy = math.floor(py + tm * dy) + 1
        if blocked[cy, cx]:
            return False
        if last:
            return True
        k = clear[cy, cx]
        if k >= 4:
            t_new = t_prev + (k - 3) / span
            if t_new >= 1.0:
                return True
            xn = px + t_new * dx
            yn = py + t_new * dy
            if x_step > 0:
                ix = min(max(math.floor(xn) - x_first + 1, 0), nx)
            else:
                ix = min(max(x_first - math.ceil(xn) + 1, 0), nx)
            if y_step > 0:
                iy = min(max(math.floor(yn) - y_first + 1, 0), ny)
            else:
                iy = min(max(y_first - math.ceil(yn) + 1, 0), ny)
            t_prev = t_new
            continue
        ok, ix, iy, t_prev = _cross(tx, ty, ix, iy, x_first, x_step, y_first, y_step, blocked)
        if not ok:
            return False


@njit(cache=True, inline="always")
def _tangent(dx: float, dy: float, sx: int, sy: int) -> bool:
    return (dx * sx) * (dy * sy) <= 0.0


@njit(cache=True, parallel=True)
def corner_visibility(
    points: np.ndarray, quadrant: np.ndarray, blocked: np.ndarray, real: np.ndarray
) -> np.ndarray:
    """``(C, C)`` bool, upper triangle: corner pairs that see each other, tangent at both ends."""
    n = len(points)
    out = np.zeros((n, n), dtype=np.bool_)
    for i in prange(n):
        px = points[i, 0]
        py = points[i, 1]
        for j in range(i + 1, n):
            dx = points[j, 0] - px
            dy = points[j, 1] - py
            if not _tangent(dx, dy, quadrant[i, 0], quadrant[i, 1]):
                continue
            if not _tangent(-dx, -dy, quadrant[j, 0], quadrant[j, 1]):
                continue
            out[i, j] = visible(px, py, points[j, 0], points[j, 1], blocked, real)
    return out


def corner_edges(
    points: np.ndarray, quadrant: np.ndarray, blocked: np.ndarray, real: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges ``(i, j, length)`` of the corner visibility graph."""
    vis = corner_visibility(points, quadrant, blocked, real)
    ii, jj = np.nonzero(vis)
    lengths = np.sqrt(((points[ii] - points[jj]) ** 2).sum(axis=1))
    return ii, jj, lengths


@njit(cache=True, parallel=True)
def _view_matrix(
    centres: np.ndarray,
    points: np.ndarray,
    quadrant: np.ndarray,
    blocked: np.ndarray,
    real: np.ndarray,
    clear: np.ndarray,
) -> np.ndarray:
    n = len(centres)
    m = len(points)
    out = np.zeros((n, m), dtype=np.bool_)
    for t in prange(n):
        px = centres[t, 0]
        py = centres[t, 1]
        for c in range(m):
            if _tangent(px - points[c, 0], py - points[c, 1], quadrant[c, 0], quadrant[c, 1]):
                cx = points[c, 0]
                cy = points[c, 1]
                out[t, c] = visible_clear(px, py, cx, cy, blocked, real, clear)
    return out


def target_views(
    centres: np.ndarray,
    points: np.ndarray,
    quadrant: np.ndarray,
    blocked: np.ndarray,
    real: np.ndarray,
    clear: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(indptr, corner, length)`` of the tangent corners each target sees.

    ``clear``: each padded cell's Chebyshev distance to the nearest blocked one
    (:func:`visible_clear`).
    """
    n = len(centres)
    if len(points) == 0:
        return np.zeros(n + 1, dtype=np.int64), np.zeros(0, np.int64), np.zeros(0)
    vis = _view_matrix(centres, points, quadrant, blocked, real, clear)
    rows, cols = np.nonzero(vis)
    del vis
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    lengths = np.sqrt(((centres[rows] - points[cols]) ** 2).sum(axis=1))
    return indptr, cols.astype(np.int64), lengths


@njit(cache=True, inline="always")
def _via_corners(
    a: int,
    b: int,
    indptr: np.ndarray,
    corner: np.ndarray,
    length: np.ndarray,
    dist: np.ndarray,
    points: np.ndarray,
    bx: float,
    by: float,
) -> float:
    lo = indptr[a]
    hi = indptr[a + 1]
    if hi == lo:
        return np.inf
    # every way on from c1 is at least the straight line to b (the triangle inequality),
    # shrunk by far more than rounding: skipping c1 never changes the minimum's last bit
    bound = np.empty(hi - lo)
    for i in range(lo, hi):
        c1 = corner[i]
        ex = points[c1, 0] - bx
        ey = points[c1, 1] - by
        bound[i - lo] = length[i] + math.sqrt(ex * ex + ey * ey) * _PRUNE_SHRINK
    # the most promising corner first: its total is a tight bar for the others' bounds
    first = lo + int(np.argmin(bound))
    best = np.inf
    for k in range(hi - lo + 1):
        i = first if k == 0 else lo + k - 1
        if (k > 0 and i == first) or bound[i - lo] >= best:
            continue
        c1 = corner[i]
        la = length[i]
        for j in range(indptr[b], indptr[b + 1]):
            total = (la + dist[c1, corner[j]]) + length[j]
            if total < best:
                best = total
    return best


@njit(cache=True)
def best_corner_pair(
    a: int,
    b: int,
    indptr: np.ndarray,
    corner: np.ndarray,
    length: np.ndarray,
    dist: np.ndarray,
) -> tuple[int, int]:
    """The corners ``(c1, c2)`` of the shortest blocked leg ``a -> b`` (``-1`` if none)."""
    best = np.inf
    best_c1 = -1
    best_c2 = -1
    for i in range(indptr[a], indptr[a + 1]):
        c1 = corner[i]
        la = length[i]
        for j in range(indptr[b], indptr[b + 1]):
            total = (la + dist[c1, corner[j]]) + length[j]
            if total < best:
                best = total
                best_c1 = c1
                best_c2 = corner[j]
    return best_c1, best_c2


@njit(cache=True)
def one_distance(
    pa: int,
    pb: int,
    centres: np.ndarray,
    blocked: np.ndarray,
    real: np.ndarray,
    indptr: np.ndarray,
    corner: np.ndarray,
    length: np.ndarray,
    dist: np.ndarray,
    points: np.ndarray,
) -> float:
    """One leg's flight distance, serially (no thread pool to wake for a single leg)."""
    a = min(pa, pb)
    b = max(pa, pb)
    if a == b:
        return 0.0
    ax = centres[a, 0]
    ay = centres[a, 1]
    bx = centres[b, 0]
    by = centres[b, 1]
    if visible(ax, ay, bx, by, blocked, real):
        return math.sqrt((ax - bx) ** 2 + (ay - by) ** 2)
    return _via_corners(a, b, indptr, corner, length, dist, points, bx, by)


@njit(cache=True, parallel=True)
def pair_distances(
    pa: np.ndarray,
    pb: np.ndarray,
    centres: np.ndarray,
    euclid: np.ndarray,
    blocked: np.ndarray,
    real: np.ndarray,
    indptr: np.ndarray,
    corner: np.ndarray,
    length: np.ndarray,
    dist: np.ndarray,
    points: np.ndarray,
) -> np.ndarray:
    """Flight distance of each leg ``pa[k] -> pb[k]`` (target positions)."""
    out = np.empty(len(pa))
    for k in prange(len(pa)):
        # always from the lower position, so a leg and its reverse agree to the last bit
        a = min(pa[k], pb[k])
        b = max(pa[k], pb[k])
        if a == b:
            out[k] = 0.0
        elif visible(centres[a, 0], centres[a, 1], centres[b, 0], centres[b, 1], blocked, real):
            out[k] = euclid[k]
        else:
            out[k] = _via_corners(
                a, b, indptr, corner, length, dist, points, centres[b, 0], centres[b, 1]
            )
    return out


@njit(cache=True, parallel=True)
def dense(
    centres: np.ndarray,
    blocked: np.ndarray,
    real: np.ndarray,
    indptr: np.ndarray,
    corner: np.ndarray,
    length: np.ndarray,
    dist: np.ndarray,
) -> np.ndarray:
    """The full symmetric distance matrix over the targets."""
    n = len(centres)
    m = dist.shape[0]
    out = np.zeros((n, n))
    for a in prange(n):
        # reach[c]: shortest a -> corner c leaving a through one of the corners it sees
        reach = np.full(m, np.inf)
        for i in range(indptr[a], indptr[a + 1]):
            c1 = corner[i]
            la = length[i]
            for c in range(m):
                v = la + dist[c1, c]
                if v < reach[c]:
                    reach[c] = v
        ax = centres[a, 0]
        ay = centres[a, 1]
        for b in range(a + 1, n):
            bx = centres[b, 0]
            by = centres[b, 1]
            if visible(ax, ay, bx, by, blocked, real):
                dx = ax - bx
                dy = ay - by
                d = math.sqrt(dx * dx + dy * dy)
            else:
                d = np.inf
                for j in range(indptr[b], indptr[b + 1]):
                    v = reach[corner[j]] + length[j]
                    if v < d:
                        d = v
            out[a, b] = d
            out[b, a] = d
    return out
