"""Obstacle-aware flight distances between cell centres, at the scale of real fields.

The rules (any-angle shortest paths around no-fly cells, the field edge as a geofence, no
squeezing between two no-fly cells that touch only at a corner) are stated once in
:mod:`agri_gym.field`; this module computes them fast enough for 100x100 fields and beyond.

Representation, in *cell units* (multiply by the cell width for metres):

* **Corners.** A shortest path bends only at a *convex corner* of the no-fly area: a grid
  vertex with exactly one no-fly cell among its four (a vertex with two, three or four blocked
  cells, or a pinch, is never a bend point). Only *tangent* segments can be part of a shortest
  path at a corner: with the blocked cell in quadrant ``(sx, sy)`` of the vertex, a segment in
  direction ``(dx, dy)`` is tangent iff ``(dx * sx) * (dy * sy) <= 0``.
* **Corner graph.** Visible, tangent corner pairs, and all-pairs shortest paths over them
  (``C x C`` float64 distances and int32 predecessors: ``12 C^2`` bytes; ``C`` is a few hundred
  to a few thousand on 100x100 fields).
* **Target views.** For every target, the tangent corners it sees (CSR lists: 12 bytes per
  entry, a few hundred entries per target).
* **A leg** ``a -> b`` is straight when ``b`` is visible from ``a``; otherwise it is
  ``min |a c1| + D[c1, c2] + |c2 b|`` over the corners ``c1`` seen by ``a`` and ``c2`` seen by
  ``b``. One leg costs a grid walk along the segment (``O(length)``) plus, when blocked, the
  product of the two view sizes: a 10,000-leg tour scores in milliseconds.
* **The dense matrix** (:meth:`Geometry.dense`) is ``n x n`` float64 (``8 n^2`` bytes: 0.8 GB
  at 10,000 targets) and costs ``n^2 / 2`` grid walks plus the corner minimisation of the
  blocked pairs: seconds to tens of seconds at 10,000 targets on two cores.
* **Candidate lists** (:meth:`Geometry.nearest`): the ``k`` nearest targets by flight distance,
  exact, from Euclidean candidates (flight distance is never shorter than the straight line).

Without no-fly cells every leg is straight and nothing but the target centres is stored.
Visibility is an exact walk over the grid cells a segment crosses (coordinates are integers or
half-integers, so crossings are computed to ~1e-15), compiled with numba.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

__all__ = ["Geometry", "dense_matrix_bytes"]

#: Refuse a dense matrix that would take more than this many bytes (override with the
#: environment variable AGRISPRAY_MAX_DENSE_BYTES).
MAX_DENSE_BYTES = int(os.environ.get("AGRISPRAY_MAX_DENSE_BYTES", 6 * 1024**3))


def dense_matrix_bytes(n_targets: int) -> int:
    """Bytes of a dense float64 ``n x n`` distance matrix."""
    return 8 * int(n_targets) ** 2


def _kernels() -> Any:
    # numba and its compiled walks (~1 s to load): only fields with no-fly cells need them
    from agri_gym import _geometry_kernels

    return _geometry_kernels


@dataclass(frozen=True)
class _CornerGraph:
    points: np.ndarray  # (C, 2) float64 x, y
    quadrant: np.ndarray  # (C, 2) int64 sx, sy: direction of the blocked cell
    dist: np.ndarray  # (C, C) float64 all-pairs shortest paths over corners
    pred: np.ndarray  # (C, C) int32 predecessors (-9999 none)


class Geometry:
    """Flight distances between the targets of one grid (built lazily, cached).

    Args:
        kind_grid: ``(rows, cols)`` cell kinds (0 target, 1 free, 2 no-fly).
    """

    def __init__(self, kind_grid: np.ndarray) -> None:
        grid = np.asarray(kind_grid)
        self.rows, self.cols = grid.shape
        self.nofly = grid == 2
        targets = np.flatnonzero(grid.ravel() == 0)
        self.targets = targets
        self.n = int(targets.size)
        self.centres = np.stack(
            [targets % self.cols + 0.5, targets // self.cols + 0.5], axis=1
        ).astype(np.float64)
        self.has_obstacles = bool(self.nofly.any())
        padded = np.ones((self.rows + 2, self.cols + 2), dtype=np.bool_)
        padded[1:-1, 1:-1] = self.nofly
        self.blocked = padded  # outside the field counts as blocked (the geofence)
        real = np.zeros_like(padded)
        real[1:-1, 1:-1] = self.nofly
        self.real = real

    # ------------------------------------------------------------------ structure (lazy)
    @cached_property
    def corners(self) -> _CornerGraph:
        """The convex corners and all-pairs shortest paths between them."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import shortest_path

        b = self.blocked
        # vertex (y, x) touches padded cells (y..y+1, x..x+1)
        q00, q10, q01, q11 = b[:-1, :-1], b[:-1, 1:], b[1:, :-1], b[1:, 1:]
        count = q00.astype(np.int8) + q10 + q01 + q11
        ys, xs = np.nonzero(count == 1)
        sx = np.where(q10[ys, xs] | q11[ys, xs], 1, -1)
        sy = np.where(q01[ys, xs] | q11[ys, xs], 1, -1)
        points = np.stack([xs, ys], axis=1).astype(np.float64)
        quadrant = np.stack([sx, sy], axis=1).astype(np.int64)
        n_c = len(points)
        if n_c == 0:
            empty = np.zeros((0, 0))
            return _CornerGraph(points, quadrant, empty, np.zeros((0, 0), dtype=np.int32))
        ii, jj, lengths = _kernels().corner_edges(points, quadrant, self.blocked, self.real)
        graph = coo_matrix((lengths, (ii, jj)), shape=(n_c, n_c)).tocsr()
        dist, pred = shortest_path(graph, method="D", directed=False, return_predecessors=True)
        dist = np.minimum(dist, dist.T)  # Dijkstra both ways can differ in the last bit
        return _CornerGraph(points, quadrant, dist, pred.astype(np.int32))

    @cached_property
    def views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For every target, the tangent corners it sees: CSR ``(indptr, corner, length)``."""
        cg = self.corners
        return _kernels().target_views(  # type: ignore[no-any-return]
            self.centres, cg.points, cg.quadrant, self.blocked, self.real, self.clearance
        )

    @cached_property
    def clearance(self) -> np.ndarray:
        """Each padded cell's Chebyshev distance to the nearest blocked cell (0 if blocked)."""
        from scipy.ndimage import distance_transform_cdt

        return np.asarray(
            distance_transform_cdt(~self.blocked, metric="chessboard"), dtype=np.int64
        )

    # ------------------------------------------------------------------------- queries
    def pair_distances(self, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
        """Distances (cell units) of the legs ``pa[k] -> pb[k]`` (positions into targets)."""
        pa = np.ascontiguousarray(pa, dtype=np.int64)
        pb = np.ascontiguousarray(pb, dtype=np.int64)
        diff = self.centres[pa] - self.centres[pb]
        euclid = np.sqrt((diff**2).sum(axis=1))
        if not self.has_obstacles or len(pa) == 0:
            return euclid
        indptr, corner, length = self.views
        return _kernels().pair_distances(  # type: ignore[no-any-return]
            pa,
            pb,
            self.centres,
            euclid,
            self.blocked,
            self.real,
            indptr,
            corner,
            length,
            self.corners.dist,
            self.corners.points,
        )

    @cached_property
    def _one_leg(self) -> tuple[Any, tuple[np.ndarray, ...]]:
        # the compiled one-leg kernel and its arrays, looked up once: the env flies one leg a
        # step, where a few microseconds of lookups are a third of the step
        indptr, corner, length = self.views
        arrays = (self.centres, self.blocked, self.real, indptr, corner, length)
        return _kernels().one_distance, (*arrays, self.corners.dist, self.corners.points)

    def one_distance(self, pa: int, pb: int) -> float:
        """The distance (cell units) of one leg between target positions, without batching."""
        if not self.has_obstacles:
            dx, dy = self.centres[pa] - self.centres[pb]
            return math.sqrt(dx * dx + dy * dy)
        kernel, arrays = self._one_leg
        return float(kernel(pa, pb, *arrays))

    def dense(self) -> np.ndarray:
        """The full ``n x n`` distance matrix (cell units, float64, exactly symmetric)."""
        need = dense_matrix_bytes(self.n)
        if need > MAX_DENSE_BYTES:
            raise ValueError(
                f"a dense distance matrix of {self.n} targets needs {need / 1024**3:.1f} GiB, "
                f"over the limit of {MAX_DENSE_BYTES / 1024**3:.1f} GiB "
                "(AGRISPRAY_MAX_DENSE_BYTES): use pairwise legs or nearest-target lists"
            )
        if not self.has_obstacles:
            return _euclid_dense(self.centres)
        indptr, corner, length = self.views
        out: np.ndarray = _kernels().dense(
            self.centres, self.blocked, self.real, indptr, corner, length, self.corners.dist
        )
        return out

    def nearest(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest other targets of every target by flight distance.

        Returns ``(idx, dist)``, both ``(n, k)``, sorted ascending; positions into the targets.
        Exact: Euclidean candidates are widened until the ``k``-th flight distance is no
        longer than the first Euclidean distance left out.
        """
        from scipy.spatial import cKDTree

        n = self.n
        k = int(k)
        if not 1 <= k < n:
            raise ValueError(f"k must be between 1 and n_targets - 1 = {n - 1}, got {k}")
        tree = cKDTree(self.centres)
        idx_out = np.empty((n, k), dtype=np.int64)
        dist_out = np.empty((n, k), dtype=np.float64)
        todo = np.arange(n)
        m = min(n, 2 * k + 2)
        while todo.size:
            m_eff = min(n, m)
            e_dist, e_idx = tree.query(self.centres[todo], k=m_eff)
            e_dist = np.atleast_2d(e_dist)[:, 1:]  # the first neighbour is the point itself
            e_idx = np.atleast_2d(e_idx)[:, 1:]
            src = np.repeat(todo, m_eff - 1)
            flight = self.pair_distances(src, e_idx.ravel()).reshape(len(todo), m_eff - 1)
            order = np.argsort(flight, axis=1, kind="stable")[:, :k]
            best = np.take_along_axis(flight, order, axis=1)
            if m_eff >= n:
                done = np.ones(len(todo), dtype=bool)
            else:
                # the next Euclidean neighbour (not queried) is at least as far as the last one
                done = best[:, -1] <= e_dist[:, -1] + 1e-12
            rows = todo[done]
            idx_out[rows] = np.take_along_axis(e_idx, order, axis=1)[done]
            dist_out[rows] = best[done]
            todo = todo[~done]
            m *= 2
        return idx_out, dist_out

    def mst_length(self) -> float:
        """Length (cell units) of the minimum spanning tree of the targets under flight distance.

        Without the dense matrix: the edges no longer than ``R`` (found among the Euclidean
        pairs within ``R``, since flight distance is never shorter) carry the whole tree as soon
        as they connect every target (Kruskal never needs a longer edge then). ``R`` doubles
        from 2.9 cells until they do; past 12 cells the dense matrix decides.
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
        from scipy.spatial import cKDTree

        n = self.n
        if n < 2:
            return 0.0
        tree = cKDTree(self.centres)
        for radius in (2.9, 6.0, 12.0):
            pairs = tree.query_pairs(radius, output_type="ndarray")
            if len(pairs) < n - 1:
                continue
            w = self.pair_distances(pairs[:, 0], pairs[:, 1])
            short = w <= radius
            graph = coo_matrix((w[short], (pairs[short, 0], pairs[short, 1])), shape=(n, n))
            n_comp, _ = connected_components(graph, directed=False)
            if n_comp == 1:
                return float(minimum_spanning_tree(graph.tocsr()).sum())
        return float(minimum_spanning_tree(self.dense()).sum())

    def path(self, pa: int, pb: int) -> list[tuple[float, float]]:
        """The flown polyline (cell units) from target position ``pa`` to ``pb``."""
        a = (float(self.centres[pa, 0]), float(self.centres[pa, 1]))
        b = (float(self.centres[pb, 0]), float(self.centres[pb, 1]))
        if pa == pb or not self.has_obstacles:
            return [a, b]
        kern = _kernels()
        if kern.visible(a[0], a[1], b[0], b[1], self.blocked, self.real):
            return [a, b]
        indptr, corner, length = self.views
        cg = self.corners
        c1, c2 = (int(c) for c in kern.best_corner_pair(pa, pb, indptr, corner, length, cg.dist))
        if c1 < 0:
            raise ValueError(f"no path between target positions {pa} and {pb}")
        chain = [c2]
        node = c2
        while node != c1:
            node = int(cg.pred[c1, node])
            if node < 0:
                raise ValueError(f"no corner path between target positions {pa} and {pb}")
            chain.append(node)
        bends = [(float(cg.points[c, 0]), float(cg.points[c, 1])) for c in reversed(chain)]
        return [a, *bends, b]


def _euclid_dense(centres: np.ndarray) -> np.ndarray:
    n = len(centres)
    out = np.empty((n, n), dtype=np.float64)
    step = max(1, 2_000_000 // max(n, 1))
    for s in range(0, n, step):
        diff = centres[s : s + step, None, :] - centres[None, :, :]
        out[s : s + step] = np.sqrt((diff**2).sum(-1))
    return out
