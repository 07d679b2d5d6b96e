"""A descent of open paths priced by the motion model's own terms: 2-opt and or-opt that see turns.

The shared descent (:mod:`planners.search.local_search`) prices a move by its legs' travel
times, a distance proxy that is blind to the stops under stop-and-turn: on a policy's
cell-by-cell path every move it finds adds turns (docs/rl.md). This one prices each move by
:class:`agri_gym.costs.PathCostTerms`, the flight time as local terms over 2, 3 and 4
consecutive targets. A move changes the legs at two or three places of the path; every term it
changes lies within three targets of those places, so its delta is the terms inside the windows
around them after the move (:meth:`~agri_gym.costs.PathCostTerms.windows_s`) minus before (the
path's own terms, summed by prefix sums). One round prices every candidate move in a few array
calls:

* **or-opt**: a segment of 1 .. ``max_segment`` targets moved next to one of the
  ``candidates`` nearest targets of its first or last target, either way round;
* **2-opt**: a reversal whose new leg joins a target to one of its nearest, and every
  reversal of the path's tail (the path's end is free).

The improving moves whose windows share no target are applied best first, each where the
others have put its targets (the deltas add up: the terms a move changes lie in its windows),
and the path's new total is computed; a reversal's inner terms are taken as symmetric, and
where a field's detours made a prediction wrong and the total did not fall, the round falls
back to its best single move that the total confirms. The next round prices only the moves
whose windows hold a target whose neighbours changed or one of an improving move left over:
every other move prices as it did (and is not even built: only the moves that start near such
a target or join a target to one are). A descent from a kick of a local optimum (``since=``)
prices so from its first round. The start stays first. Nothing here scores a tour: the
caller ranks the result by the scorer's own objective.

Measured by an ad-hoc script (docs/rl.md): on a 316-target 20x20 field under stop-and-turn,
a policy's path of 553.2 s descends to 484.3 s in 18 rounds (~1.6 s here); on a 2,068-target
50x50 field, 2,943.2 s to 2,172.8 s in 20 rounds (~10 s).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agri_gym.costs import PathCostTerms, path_cost_terms
from agri_gym.field import Field

__all__ = ["TurnDescent", "TurnDescentResult"]

#: An entry outside a window (see :meth:`agri_gym.costs.PathCostTerms.windows_s`).
OUTSIDE = -2
#: Targets of context either side of a changed leg: a hop term spans four targets.
CONTEXT = 3
#: Or-opt and 2-opt moves whose stretches are closer than this are priced as one window.
MERGED_WIDTH = 18
#: The longest or-opt segment: a longer one's two windows could overlap although the move is
#: wider than :data:`MERGED_WIDTH`, and the two-window price would be wrong.
MAX_SEGMENT = 7
#: Moves priced per array call: the windows' leg shapes of a round over 8,000 targets would
#: otherwise take some 700 MB at once.
CHUNK = 1 << 16
#: Legs kept ready between targets at most this many cells apart on each axis.
NEAR_RADIUS = 4
#: Seconds per near leg of building the table of their shapes (measured here: 3-10 us on
#: realistic fields, 24 us on a random field of many obstacles, whose near legs bend).
BUILD_S_PER_LEG = 1.2e-5
#: Moves a round that the total refuses tries one by one before the descent stops.
FALLBACK_TRIES = 8
#: Seconds per target of a round that prices every move, before one has been timed (measured
#: here: 0.52-0.63 ms on policy paths of 316-2,068 targets; doubled for a busier machine).
FIRST_ROUND_S_PER_TARGET = 1e-3

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class TurnDescentResult:
    """One descent's path.

    Attributes:
        order: target positions, the start first.
        seconds: its flight time as the sum of the motion terms.
        rounds: rounds run; moves: moves applied.
        stopped_by_deadline: whether the deadline ended it before a local optimum.
        longest_round_s: the longest round's seconds (0.0 where none ran).
    """

    order: IntArray
    seconds: float
    rounds: int
    moves: int
    stopped_by_deadline: bool
    longest_round_s: float = 0.0


@dataclass(frozen=True)
class _Round:
    """What one round's move pricing reads of the path."""

    padded: IntArray  # the path between two rests (-1)
    where: IntArray  # each target's path index
    sums: tuple[NDArray[np.float64], ...]  # prefix sums of the path's pair, turn, hop terms
    count: IntArray | None  # prefix counts of the touched path indices; None: all touched
    # where only some are touched: the path indices whose moves may reach one (see
    # :meth:`TurnDescent._reach`); every other move is left out before it is priced
    near: NDArray[np.bool_] | None
    linked: NDArray[np.bool_] | None


@dataclass(frozen=True)
class _Moves:
    """Candidate moves of one round, each with its predicted delta and its windows."""

    delta: NDArray[np.float64]
    windows: IntArray  # (B, 4): path indices lo, hi of its first window and of its second
    kind: IntArray  # 0: or-opt (a, b, c, d) = (start, length, insert after, reversed)
    a: IntArray  # 1: 2-opt (a, b) = (first, last) of the reversal
    b: IntArray
    c: IntArray
    d: IntArray


class TurnDescent:
    """Or-opt and 2-opt over one field's open paths, priced by its motion terms.

    Args:
        field: the field (its drone's motion model prices the moves).
        candidates: how many nearest targets each target's moves join it to (>= 1).
        max_segment: the longest segment an or-opt moves (1 .. :data:`MAX_SEGMENT`).
        near_radius: legs kept ready between targets at most this many cells apart
            (:func:`agri_gym.costs.path_cost_terms`); the candidates are almost always nearer.
    """

    def __init__(
        self,
        field: Field,
        candidates: int = 8,
        max_segment: int = 3,
        near_radius: int = NEAR_RADIUS,
    ) -> None:
        for name, value in (("candidates", candidates), ("max_segment", max_segment)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if max_segment > MAX_SEGMENT:
            raise ValueError(f"max_segment must be at most {MAX_SEGMENT}, got {max_segment}")
        self.field = field
        self.max_segment = max_segment
        self.terms: PathCostTerms = path_cost_terms(field, near_radius=near_radius)
        k = min(candidates, max(field.n_targets - 1, 1))
        self.neighbours: IntArray = np.asarray(field.nearest_targets(k)[0], dtype=np.int64)

    @classmethod
    def within(cls, field: Field, deadline: float | None) -> TurnDescent | None:
        """The default descent for ``field``, or ``None`` where building it would not end first.

        The build is estimated at :data:`BUILD_S_PER_LEG` per near leg; ``deadline`` is a
        ``time.perf_counter()`` instant (``None``: none).
        """
        build_s = BUILD_S_PER_LEG * field.n_targets * (2 * NEAR_RADIUS + 1) ** 2
        if deadline is not None and time.perf_counter() + build_s >= deadline:
            return None
        return cls(field)

    def __call__(
        self,
        order: IntArray | list[int],
        deadline: float | None = None,
        *,
        since: IntArray | None = None,
        round_s: float | None = None,
    ) -> TurnDescentResult:
        """Descend ``order`` to a local optimum or to ``deadline``.

        Args:
            order: target positions, the start first.
            deadline: a ``time.perf_counter()`` instant; no round starts that would end past
                it if it took as long as the longest round so far (the first: ``round_s``).
                ``None``: none.
            since: a path at a local optimum that ``order`` was made from by a few changes
                (a kick, :class:`planners.search.TurnKicks`): the first round prices only the
                moves whose windows hold a target whose neighbours differ, as later rounds do.
                ``None``: the first round prices every move.
            round_s: the first round's expected seconds; by default
                :data:`FIRST_ROUND_S_PER_TARGET` per target (measured on policies' paths; a
                first round over many long legs that bend round obstacles, a random order on
                such a field, takes longer: each such leg's shape is computed once).
        """
        path = np.asarray(order, dtype=np.int64).copy()
        before = None if since is None else np.asarray(since, dtype=np.int64)
        n = self.field.n_targets
        for name, value in (("order", path), ("since", before)):
            if value is None:
                continue
            if value.shape != (n,) or not np.array_equal(np.sort(value), np.arange(n)):
                raise ValueError(f"{name} must be a permutation of the {n} target positions")
        total = self.terms.total_s(path)
        rounds = moves = 0
        # rounds that price only the changed windows are quicker, and the next one may not be
        estimate_s = FIRST_ROUND_S_PER_TARGET * n if round_s is None else float(round_s)
        longest_s = 0.0
        touched = None if before is None else _changed(before, path)
        while True:
            need_s = estimate_s if rounds == 0 else longest_s
            if deadline is not None and time.perf_counter() + need_s > deadline:
                return TurnDescentResult(path, total, rounds, moves, True, longest_s)
            t0 = time.perf_counter()
            rounds += 1
            step = (
                None
                if touched is not None and not touched.any()
                else self._round(path, total, touched)
            )
            longest_s = max(longest_s, time.perf_counter() - t0)
            if step is None:
                return TurnDescentResult(path, total, rounds, moves, False, longest_s)
            new, total, applied, left = step
            # a move whose windows hold no target whose neighbours changed prices as it did:
            # the next round prices only the others, and the improving moves left over
            touched = _changed(path, new)
            touched[np.isin(new, left)] = True
            path, moves = new, moves + applied

    def _round(
        self, path: IntArray, total: float, touched: NDArray[np.bool_] | None
    ) -> tuple[IntArray, float, int, IntArray] | None:
        """One round over ``path``; ``None`` where no move improves it.

        Returns the new path, its total, the moves it took and the targets of every improving
        move's windows (some of which it may have left).
        """
        if path.size < 3:
            return None
        found = self._priced_moves(path, touched)
        better = np.flatnonzero(found.delta < -1e-9)
        if better.size == 0:
            return None
        better = better[np.argsort(found.delta[better], kind="stable")]
        # best first, each move whose windows share no target with a chosen one's: the terms
        # a move changes lie in its windows, so the deltas add up whatever order they go in
        used = np.zeros(path.size, dtype=bool)
        chosen: list[int] = []
        held_by: list[IntArray] = []
        for q in better.tolist():
            held = np.concatenate([path[lo : hi + 1] for lo, hi in _windows(path.size, found, q)])
            held_by.append(held)
            if not used[held].any():
                used[held] = True
                chosen.append(q)
        new, applied = path, 0
        for q in chosen:
            moved = _apply_where_it_is(new, path, found, q)
            if moved is not None:
                new, applied = moved, applied + 1
        value = self.terms.total_s(new)
        left = np.unique(np.concatenate(held_by))
        if applied and value < total - 1e-9:
            return new, value, applied, left
        for q in better[:FALLBACK_TRIES].tolist():
            new = _apply(path, found, q)
            value = self.terms.total_s(new)
            if value < total - 1e-9:
                return new, value, 1, left
        return None

    def _priced_moves(self, path: IntArray, touched: NDArray[np.bool_] | None) -> _Moves:
        n = path.size
        # prefix counts of the touched path indices; None: every index counts as touched
        count = None if touched is None else np.concatenate([[0], np.cumsum(touched)])
        padded = np.concatenate([[-1], path, [-1]])
        pair, turn, hop = self.terms.path_terms(path)
        sums = tuple(np.concatenate([[0.0], np.cumsum(x)]) for x in (pair, turn, hop))
        where = np.empty(n, dtype=np.int64)
        where[path] = np.arange(n)
        near, linked = (None, None) if count is None else self._reach(path, count)
        view = _Round(padded, where, sums, count, near, linked)
        parts = [self._or_opt(view), self._two_opt(view)]
        return _Moves(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    def _reach(
        self, path: IntArray, count: IntArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Which path indices' moves may have a window on a touched index (``count``).

        A move's window holds a touched index ``t`` only if its segment (or reversal) starts
        within :data:`MERGED_WIDTH` of ``t``, or if its new leg reaches a target within
        :data:`CONTEXT` of ``t``: then the target the leg leaves has such a neighbour. Returns
        ``near`` (starts within reach) and ``linked`` (targets with such a neighbour), by path
        index; a superset, so the touched filter then leaves the same moves as over them all.
        """
        n = path.size
        at = np.arange(n)

        def within(radius: int) -> NDArray[np.bool_]:
            hi, lo = np.minimum(at + radius, n - 1), np.maximum(at - radius, 0)
            return np.asarray(count[hi + 1] - count[lo] > 0)

        close = np.zeros(n, dtype=bool)
        close[path[within(CONTEXT)]] = True
        linked: NDArray[np.bool_] = np.asarray(close[self.neighbours].any(axis=1))[path]
        return within(MERGED_WIDTH) | linked, linked

    def _or_opt(self, view: _Round) -> _Moves:
        padded, where, sums, count = view.padded, view.where, view.sums, view.count
        n = padded.size - 2
        path = padded[1:-1]
        k = self.neighbours.shape[1]
        starts, lengths, after, flipped = [], [], [], []
        for seg_len in range(1, min(self.max_segment, n - 1) + 1):
            first = np.arange(1, n - seg_len + 1)
            if view.near is not None and view.linked is not None:
                first = first[view.near[first] | view.linked[first + seg_len - 1]]
            last = first + seg_len - 1
            # the new leg joins the segment's end to a neighbour c of it: c then the segment
            # (after c) or the segment then c (before c), the segment turned where needed
            for end, pairs in ((first, ((0, 0), (-1, 1))), (last, ((-1, 0), (0, 1)))):
                near = where[self.neighbours[path[end]]]  # (len, k) path indices
                for shift, flip in pairs:
                    starts.append(np.repeat(first, k))
                    lengths.append(np.full(first.size * k, seg_len))
                    after.append((near + shift).ravel())
                    flipped.append(np.full(first.size * k, flip))
        s, length, j, r = (
            np.concatenate(x).astype(np.int64) for x in (starts, lengths, after, flipped)
        )
        e = s + length - 1
        # the gap the segment leaves and where it goes; one window where they are close
        windows = _windows_of(
            np.minimum(s, j + 1) - CONTEXT,
            np.maximum(e, j) + CONTEXT,
            np.stack([s - CONTEXT, e + CONTEXT, j - CONTEXT + 1, j + CONTEXT], axis=1),
        )
        ok = (j >= 0) & ((j < s - 1) | (j > e))
        if count is not None:
            ok &= _touched(count, windows)
        s, length, j, r, e, windows = (x[ok] for x in (s, length, j, r, e, windows))
        delta = np.empty(s.size)
        merged = _merged(windows)
        for m in _chunks(np.flatnonzero(merged)):
            t = windows[m, :1] + np.arange(MERGED_WIDTH)[None, :]
            source = _or_opt_source(t, s[m], e[m], j[m], r[m])
            delta[m] = self._merged_delta(padded, sums, t, windows[m, 1], source)
        for f in _chunks(np.flatnonzero(~merged)):
            delta[f] = self._far_or_opt(padded, sums, s[f], e[f], j[f], r[f], windows[f])
        kind = np.zeros(s.size, dtype=np.int64)
        return _Moves(delta, windows, kind, s, length, j, r)

    def _merged_delta(
        self,
        padded: IntArray,
        sums: tuple[NDArray[np.float64], ...],
        t: IntArray,
        hi: IntArray,
        source: IntArray,
    ) -> NDArray[np.float64]:
        """Moves priced as one window each, over old path indices ``t[:, 0] .. hi``.

        ``source`` holds the old path index at each new one (``t``).
        """
        window = np.where(t > hi[:, None], OUTSIDE, _take(padded, source))
        return self.terms.windows_s(window) - _inside(sums, padded.size - 2, t[:, 0], hi)

    def _far_or_opt(
        self,
        padded: IntArray,
        sums: tuple[NDArray[np.float64], ...],
        s: IntArray,
        e: IntArray,
        j: IntArray,
        r: IntArray,
        windows: IntArray,
    ) -> NDArray[np.float64]:
        """Or-opt moves whose gap and insertion are priced as two windows."""
        n = padded.size - 2
        # the gap a segment leaves (three targets before it, then three after it) is the same
        # wherever it goes: priced once per segment
        segments, which = np.unique(s * (n + 1) + e, return_inverse=True)
        first, last = segments // (n + 1), segments % (n + 1)
        col = np.arange(2 * CONTEXT)[None, :]
        gap = np.where(
            col < CONTEXT, first[:, None] - CONTEXT + col, last[:, None] + 1 + col - CONTEXT
        )
        gap_s = self.terms.windows_s(_take(padded, gap))[which]
        length = (e - s + 1)[:, None]
        col = np.arange(int(length.max()) + 2 * CONTEXT)[None, :]
        # the segment between j and j + 1, turned when r
        seg = np.where(r[:, None] == 1, e[:, None] - (col - CONTEXT), s[:, None] + col - CONTEXT)
        put = np.where(
            col < CONTEXT,
            j[:, None] - CONTEXT + 1 + col,
            np.where(col < CONTEXT + length, seg, j[:, None] + 1 + col - CONTEXT - length),
        )
        put_w = np.where(col >= 2 * CONTEXT + length, OUTSIDE, _take(padded, put))
        after = gap_s + self.terms.windows_s(put_w)
        return np.asarray(after - _inside_windows(sums, n, windows))

    def _two_opt(self, view: _Round) -> _Moves:
        padded, where, sums, count = view.padded, view.where, view.sums, view.count
        n = padded.size - 2
        path = padded[1:-1]
        i = np.arange(1, n)
        if view.near is not None and view.linked is not None and count is not None:
            # every reversal of the tail has a window on the path's last indices
            tail = count[n] - count[max(n - CONTEXT, 0)] > 0
            if not tail:
                i = i[view.near[i] | view.linked[i - 1]]  # near holds linked[i]
        k = self.neighbours.shape[1]
        first = [np.repeat(i, k), np.repeat(i, k), i]
        last = [
            where[self.neighbours[path[i - 1]]].ravel(),  # new leg o[i-1] -> o[last]
            where[self.neighbours[path[i]]].ravel() - 1,  # new leg o[i] -> o[last + 1]
            np.full(i.size, n - 1),  # the tail turned: o[i] ends the path
        ]
        a, b = np.concatenate(first), np.concatenate(last)
        # the reversal's two ends; one window where they are close
        windows = _windows_of(
            a - CONTEXT,
            b + CONTEXT,
            np.stack([a - CONTEXT, a + CONTEXT - 1, b - CONTEXT + 1, b + CONTEXT], axis=1),
        )
        ok = b > a
        if count is not None:
            ok &= _touched(count, windows)
        a, b, windows = a[ok], b[ok], windows[ok]
        delta = np.empty(a.size)
        merged = _merged(windows)
        for m in _chunks(np.flatnonzero(merged)):
            t = windows[m, :1] + np.arange(MERGED_WIDTH)[None, :]
            inner = (t >= a[m, None]) & (t <= b[m, None])
            source = np.where(inner, a[m, None] + b[m, None] - t, t)
            delta[m] = self._merged_delta(padded, sums, t, windows[m, 1], source)
        for f in _chunks(np.flatnonzero(~merged)):
            af, bf = a[f, None], b[f, None]
            col = np.arange(2 * CONTEXT)[None, :]
            # o[i-3..i-1] then o[last], o[last-1], o[last-2]; o[i+2], o[i+1], o[i] then
            # o[last+1..last+3]: the reversal's inside is the same both ways round
            head = np.where(col < CONTEXT, af - CONTEXT + col, bf - (col - CONTEXT))
            tail = np.where(col < CONTEXT, af + CONTEXT - 1 - col, bf + 1 + col - CONTEXT)
            after = self.terms.windows_s(_take(padded, head)) + self.terms.windows_s(
                _take(padded, tail)
            )
            delta[f] = after - _inside_windows(sums, n, windows[f])
        zero = np.zeros(a.size, dtype=np.int64)
        return _Moves(delta, windows, np.ones(a.size, dtype=np.int64), a, b, zero, zero)


_FIELDS = ("delta", "windows", "kind", "a", "b", "c", "d")


def _chunks(index: IntArray) -> list[IntArray]:
    """``index`` in pieces of at most :data:`CHUNK`."""
    return [index[k : k + CHUNK] for k in range(0, index.size, CHUNK)]


def _windows_of(lo: IntArray, hi: IntArray, apart: IntArray) -> IntArray:
    """Each move's two windows (``(B, 4)``).

    ``apart``'s two, or, where the move's whole stretch ``lo .. hi`` is at most
    :data:`MERGED_WIDTH` wide, that stretch and an empty second one.
    """
    merged = hi - lo + 1 <= MERGED_WIDTH
    one = np.stack([lo, hi, hi + 1, hi], axis=1)
    return np.where(merged[:, None], one, apart)


def _merged(windows: IntArray) -> NDArray[np.bool_]:
    """Whether each move is priced as one window (its second is empty)."""
    return np.asarray(windows[:, 2] > windows[:, 3])


def _touched(count: IntArray, windows: IntArray) -> NDArray[np.bool_]:
    """Whether a window of each move holds a touched path index (``count``: prefix counts)."""
    last = count.size - 2
    out = np.zeros(windows.shape[0], dtype=bool)
    for lo, hi in (windows[:, :2].T, windows[:, 2:].T):
        a, b = np.clip(lo, 0, last), np.clip(hi, 0, last)
        out |= (lo <= hi) & (count[b + 1] - count[a] > 0)
    return out


def _changed(old: IntArray, new: IntArray) -> NDArray[np.bool_]:
    """For each index of ``new``, whether its target's neighbours differ from those in ``old``."""
    n = old.size
    links = []
    for path in (old, new):
        after, before = np.full(n, -1), np.full(n, -1)
        after[path[:-1]], before[path[1:]] = path[1:], path[:-1]
        links.append((after, before))
    (a0, b0), (a1, b1) = links
    return np.asarray(((a0 != a1) | (b0 != b1))[new])


def _take(padded: IntArray, index: IntArray) -> IntArray:
    """Path entries at path indices ``index`` (-1: at rest just beyond an end; else outside)."""
    q = index + 1
    inside = (q >= 0) & (q < padded.size)
    return np.where(inside, padded[np.clip(q, 0, padded.size - 1)], OUTSIDE)


def _inside_windows(
    sums: tuple[NDArray[np.float64], ...], n: int, windows: IntArray
) -> NDArray[np.float64]:
    """The path's own terms inside each move's two windows (``(B, 4)``, the second not empty)."""
    return _inside(sums, n, windows[:, 0], windows[:, 1]) + _inside(
        sums, n, windows[:, 2], windows[:, 3]
    )


def _inside(
    sums: tuple[NDArray[np.float64], ...], n: int, lo: IntArray, hi: IntArray
) -> NDArray[np.float64]:
    """The path's own terms wholly inside path indices ``lo .. hi`` (the rests included)."""
    pair, turn, hop = sums
    first, last = lo + 1, hi + 1  # in the padded path, whose 0 and n + 1 are the rests

    def between(cum: NDArray[np.float64], a: IntArray, b: IntArray) -> NDArray[np.float64]:
        b = np.minimum(b, cum.size - 2)
        a = np.maximum(a, 0)
        return np.where(b >= a, cum[np.maximum(b + 1, 0)] - cum[np.minimum(a, cum.size - 1)], 0.0)

    # pair k joins padded k+1 and k+2; turn k stops at padded k+1; hop k spans padded k..k+3
    pairs = between(pair, np.maximum(first, 1) - 1, np.minimum(last - 1, n - 1) - 1)
    turns = between(turn, np.maximum(first + 1, 1) - 1, np.minimum(last - 1, n) - 1)
    hops = between(hop, np.maximum(first, 0), np.minimum(last - 3, n - 2))
    return pairs + turns + hops


def _or_opt_source(t: IntArray, s: IntArray, e: IntArray, j: IntArray, r: IntArray) -> IntArray:
    """For an or-opt, the old path index at each new path index ``t`` (``(B, w)``)."""
    s, e, j, r = s[:, None], e[:, None], j[:, None], r[:, None]
    length = e - s + 1
    seg_fwd = np.where(r == 1, e, s)
    step = np.where(r == 1, -1, 1)
    # forward (j > e): o[:s] o[e+1 : j+1] segment o[j+1:]
    fwd = np.where(
        t < s,
        t,
        np.where(
            t <= j - length,
            t + length,
            np.where(t <= j, seg_fwd + step * (t - (j - length + 1)), t),
        ),
    )
    # backward (j < s - 1): o[:j+1] segment o[j+1 : s] o[e+1:]
    back = np.where(
        t <= j,
        t,
        np.where(t <= j + length, seg_fwd + step * (t - j - 1), np.where(t <= e, t - length, t)),
    )
    return np.where(j > e, fwd, back)


def _windows(n: int, moves: _Moves, q: int) -> list[tuple[int, int]]:
    """The stretches of path indices (clipped to the path) whose terms move ``q`` changes."""
    lo1, hi1, lo2, hi2 = (int(x) for x in moves.windows[q])
    spans = [(lo1, hi1)] if lo2 > hi2 else [(lo1, hi1), (lo2, hi2)]
    return [(max(x, 0), min(y, n - 1)) for x, y in spans]


def _apply_where_it_is(path: IntArray, base: IntArray, moves: _Moves, q: int) -> IntArray | None:
    """``path`` after move ``q`` (priced on ``base``), wherever other moves have put it.

    Other moves may have shifted its targets or turned its stretch round (a reversal); ``None``
    where it no longer fits.
    """
    n = base.size
    where = np.empty(n, dtype=np.int64)
    where[path] = np.arange(n)
    lo, hi, lo2, hi2 = (int(x) for x in moves.windows[q])
    if lo2 > hi2:  # one stretch rearranged in place
        x, y = max(lo, 0), min(hi, n - 1)
        old, new = base[x : y + 1], _apply(base, moves, q)[x : y + 1]
        at, size = int(where[old[0]]), old.size
        if at + size <= n and np.array_equal(path[at : at + size], old):
            return np.concatenate([path[:at], new, path[at + size :]])
        if at - size + 1 >= 0 and np.array_equal(path[at - size + 1 : at + 1], old[::-1]):
            return np.concatenate([path[: at - size + 1], new[::-1], path[at + 1 :]])
        return None
    if moves.kind[q] == 1:
        a, b = int(moves.a[q]), int(moves.b[q])
        pu, pv = int(where[base[a]]), int(where[base[b]])
        first, last = min(pu, pv), max(pu, pv)
        outer = [base[a - 1], base[b + 1] if b + 1 < n else -1]
        here = [path[first - 1], path[last + 1] if last + 1 < n else -1]
        if here != (outer if pu < pv else outer[::-1]):
            return None
        return np.concatenate([path[:first], path[first : last + 1][::-1], path[last + 1 :]])
    s, length, j, flip = (int(x[q]) for x in (moves.a, moves.b, moves.c, moves.d))
    segment = base[s : s + length]
    oriented = segment[::-1] if flip else segment  # x, oriented ..., y as priced
    ps, pe = sorted((int(where[segment[0]]), int(where[segment[-1]])))
    if pe - ps != length - 1:
        return None
    rest = np.concatenate([path[:ps], path[pe + 1 :]])

    def in_rest(cell: int) -> int:
        at = int(where[cell])
        return at - length if at > pe else at

    px = in_rest(int(base[j]))
    if j + 1 >= n:  # x ended the path
        return np.concatenate([rest, oriented]) if px == rest.size - 1 else None
    py = in_rest(int(base[j + 1]))
    if py == px + 1:
        return np.concatenate([rest[: px + 1], oriented, rest[px + 1 :]])
    if py == px - 1:
        return np.concatenate([rest[:px], oriented[::-1], rest[px:]])
    return None


def _apply(path: IntArray, moves: _Moves, q: int) -> IntArray:
    """``path`` after move ``q``."""
    if moves.kind[q] == 1:
        a, b = int(moves.a[q]), int(moves.b[q])
        return np.concatenate([path[:a], path[a : b + 1][::-1], path[b + 1 :]])
    s, length, j, flip = (int(x[q]) for x in (moves.a, moves.b, moves.c, moves.d))
    e = s + length - 1
    segment = path[s : e + 1][::-1] if flip else path[s : e + 1]
    rest = np.concatenate([path[:s], path[e + 1 :]])
    at = j if j < s else j - length
    return np.concatenate([rest[: at + 1], segment, rest[at + 1 :]])
