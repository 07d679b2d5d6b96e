"""Instances: paper rectangles, an irregular suite, random and realistic fields of any size.

Realistic fields (:func:`realistic_field`) and the :func:`scale_suite` cover real field sizes,
20x20 to 100x100 cells and beyond.
"""

from __future__ import annotations

import numpy as np

from agri_gym.field import CellKind, Field

__all__ = [
    "OUTLINES",
    "PAPER_SIZES",
    "SCALE_SIZES",
    "irregular_suite",
    "paper_instances",
    "parse_size",
    "random_field",
    "random_irregular_field",
    "random_realistic_field",
    "realistic_field",
    "realistic_kinds",
    "scale_suite",
]

#: The grid sizes of the paper's Figs. 2 and 3 (rows, cols), start at (0, 0).
PAPER_SIZES: tuple[tuple[int, int], ...] = ((3, 3), (3, 4), (4, 4), (4, 5), (5, 5), (5, 6), (6, 6))


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``"6x6"`` (or ``"6X6"``) into ``(6, 6)``; a clear ``ValueError`` otherwise."""
    if not isinstance(text, str):
        raise ValueError(f"a size must be a string like '6x6', got {text!r}")
    parts = text.strip().lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"malformed size {text!r}: expected ROWSxCOLS, e.g. '6x6'")
    rows, cols = int(parts[0]), int(parts[1])
    if rows <= 0 or cols <= 0:
        raise ValueError(f"malformed size {text!r}: rows and cols must be positive")
    return rows, cols


def paper_instances() -> list[Field]:
    """The paper's seven full rectangles 3x3 .. 6x6, start (0, 0), 5 m cells, 5 m/s."""
    return [Field.rectangle(r, c, name=f"{r}x{c}") for r, c in PAPER_SIZES]


def random_irregular_field(
    rng: np.random.Generator,
    rows: int,
    cols: int,
    *,
    nofly_fraction: float = 0.12,
    free_fraction: float = 0.08,
    corner_start: bool = False,
    name: str = "",
) -> Field:
    """A random irregular field: obstacle blobs, a free farm track, cut-out corners.

    Re-draws until every target is reachable from the start (a few tries at most on these
    densities). Same ``rng`` state, same field.
    """
    if rows <= 0 or cols <= 0:
        raise ValueError(f"rows and cols must be positive, got {rows}x{cols}")
    for _ in range(100):
        kinds = np.full((rows, cols), CellKind.TARGET, dtype=np.int8)
        n_cells = rows * cols
        # obstacles grown as small blobs (a tree line, a pylon, a shed)
        n_nofly = round(nofly_fraction * n_cells)
        while n_nofly > 0:
            r, c = int(rng.integers(rows)), int(rng.integers(cols))
            length = int(rng.integers(1, 4))
            horizontal = bool(rng.integers(2))
            for k in range(length):
                rr, cc = (r, c + k) if horizontal else (r + k, c)
                if rr < rows and cc < cols and kinds[rr, cc] == CellKind.TARGET and n_nofly > 0:
                    kinds[rr, cc] = CellKind.NOFLY
                    n_nofly -= 1
        # a free track: part of a row or column that is flown over but not sprayed
        n_free = round(free_fraction * n_cells)
        if n_free:
            if rng.integers(2):
                r = int(rng.integers(rows))
                c0 = int(rng.integers(max(1, cols - n_free + 1)))
                cells = [(r, c) for c in range(c0, min(cols, c0 + n_free))]
            else:
                c = int(rng.integers(cols))
                r0 = int(rng.integers(max(1, rows - n_free + 1)))
                cells = [(r, c) for r in range(r0, min(rows, r0 + n_free))]
            for r, c in cells:
                if kinds[r, c] == CellKind.TARGET:
                    kinds[r, c] = CellKind.FREE
        targets = np.argwhere(kinds == CellKind.TARGET)
        if len(targets) < 2:
            continue
        if corner_start and kinds[0, 0] == CellKind.TARGET:
            start = 0
        else:
            r, c = targets[int(rng.integers(len(targets)))]
            start = int(r) * cols + int(c)
        try:
            return Field(
                rows=rows,
                cols=cols,
                kinds=tuple(CellKind(int(k)) for k in kinds.ravel()),
                start=start,
                name=f"irregular-{rows}x{cols}" if isinstance(name, str) and not name else name,
            )
        except ValueError:
            continue  # some target walled off: draw again
    raise ValueError(f"could not draw a connected irregular {rows}x{cols} field")


def random_field(
    rng: np.random.Generator,
    *,
    min_size: int = 3,
    max_rows: int = 8,
    max_cols: int = 8,
    irregular_probability: float = 0.5,
) -> Field:
    """A field for training policies that generalise: a rectangle or an irregular field.

    Sizes are drawn uniformly in ``min_size .. max_rows`` x ``min_size .. max_cols``; the start is
    the corner for rectangles half the time, anywhere otherwise.
    """
    rows = int(rng.integers(min_size, max_rows + 1))
    cols = int(rng.integers(min_size, max_cols + 1))
    if rng.random() < irregular_probability:
        return random_irregular_field(rng, rows, cols)
    start = (0, 0) if rng.random() < 0.5 else (int(rng.integers(rows)), int(rng.integers(cols)))
    return Field.rectangle(rows, cols, start=start)


#: The fixed irregular benchmark suite: where the optimum is not a serpentine.
_SUITE_ART: dict[str, str] = {
    "orchard-5x5": """
        S....
        .#.#.
        .....
        .#.#.
        .....
    """,
    "track-5x6": """
        ...S..
        ..#...
        ------
        ...#..
        ......
    """,
    "pylons-6x6": """
        ......
        .#..#.
        ..S...
        ......
        .#..#.
        ......
    """,
    "barn-7x7": """
        .......
        .###...
        .###...
        ...S...
        ----...
        .....#.
        .......
    """,
    "ring-8x8": """
        ........
        .######.
        .#....#.
        .#.S..#.
        .#....#.
        .#....-.
        .####.#.
        ........
    """,
    "lshape-8x8": """
        S...####
        ....####
        ....####
        ....####
        ........
        ...#....
        ........
        ........
    """,
    "creek-10x10": """
        ..........
        ....S.....
        .#........
        ..#....##.
        ...#......
        ....#-----
        .....#....
        .##...#...
        .......#..
        ..........
    """,
}


def irregular_suite() -> list[Field]:
    """Hand-drawn irregular fields of growing size (obstacles, free tracks, non-corner start)."""
    return [Field.from_ascii(art, name=name) for name, art in _SUITE_ART.items()]


# ----------------------------------------------------------------------- realistic fields
#: Outline shapes :func:`realistic_kinds` can cut from the bounding rectangle.
OUTLINES: tuple[str, ...] = ("rect", "L", "U", "cut", "notch")

#: The square sizes of the scale suite (:func:`scale_suite`).
SCALE_SIZES: tuple[int, ...] = (20, 50, 100)

_NOFLY = int(CellKind.NOFLY)
_FREE = int(CellKind.FREE)
_TARGET = int(CellKind.TARGET)


def _span(rng: np.random.Generator, n: int, lo: float, hi: float) -> int:
    """A random length in ``[lo * n, hi * n]``, at least 1 and leaving at least 2 of ``n``."""
    a = max(1, int(np.ceil(lo * n)))
    b = max(a, min(n - 2, int(np.floor(hi * n))))
    return int(rng.integers(a, b + 1))


def _cut_outline(rng: np.random.Generator, inside: np.ndarray, shape: str) -> None:
    """Remove one outline feature from ``inside`` (in place); fields under 4x4 keep theirs."""
    rows, cols = inside.shape
    if shape == "rect" or rows < 4 or cols < 4:
        return
    bottom, right = bool(rng.integers(2)), bool(rng.integers(2))
    if shape == "L":  # a rectangle missing at one corner
        h, w = _span(rng, rows, 0.25, 0.45), _span(rng, cols, 0.25, 0.45)
        rs = slice(rows - h, rows) if bottom else slice(0, h)
        cs = slice(cols - w, cols) if right else slice(0, w)
        inside[rs, cs] = False
    elif shape == "cut":  # a corner cut off along a slanted line (a road, a stream)
        a, b = _span(rng, rows, 0.2, 0.45), _span(rng, cols, 0.2, 0.45)
        dr = np.arange(rows)[:, None] if not bottom else (rows - 1 - np.arange(rows))[:, None]
        dc = np.arange(cols)[None, :] if not right else (cols - 1 - np.arange(cols))[None, :]
        inside[(dr + 0.5) / a + (dc + 0.5) / b < 1.0] = False
    elif shape in ("U", "notch"):  # a bay cut into one side: deep and wide, or small
        lo, hi = (0.2, 0.4) if shape == "U" else (0.1, 0.2)
        dlo, dhi = (0.25, 0.45) if shape == "U" else (0.1, 0.2)
        horizontal_side = bool(rng.integers(2))  # the bay opens on the top or bottom side
        along, across = (cols, rows) if horizontal_side else (rows, cols)
        width, depth = _span(rng, along, lo, hi), _span(rng, across, dlo, dhi)
        offset = int(rng.integers(1, max(2, along - width)))
        a_sl = slice(offset, min(along - 1, offset + width))
        d_sl = slice(across - depth, across) if bottom else slice(0, depth)
        if horizontal_side:
            inside[d_sl, a_sl] = False
        else:
            inside[a_sl, d_sl] = False
    else:
        raise ValueError(f"unknown outline {shape!r}: expected one of {OUTLINES}")


def _reachable(flyable: np.ndarray, start: int) -> np.ndarray:
    """Flyable cells 4-connected to ``start`` (the geometry's reachability rule)."""
    from scipy import ndimage

    labels, _ = ndimage.label(flyable)  # the default structure is 4-connectivity
    r, c = divmod(start, flyable.shape[1])
    if labels[r, c] == 0:
        return np.zeros_like(flyable)
    return labels == labels[r, c]


def _grow_clump(
    rng: np.random.Generator, allowed: np.ndarray, seed: tuple[int, int], size: int
) -> list[tuple[int, int]]:
    """A blob of up to ``size`` allowed cells grown from ``seed`` (Eden growth: compact)."""
    rows, cols = allowed.shape
    clump = [seed]
    taken = {seed}
    frontier: list[tuple[int, int]] = []

    def push(r: int, c: int) -> None:
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < rows and 0 <= cc < cols and allowed[rr, cc] and (rr, cc) not in taken:
                taken.add((rr, cc))
                frontier.append((rr, cc))

    def hold(r: int, c: int) -> int:  # clump cells beside (r, c)
        return sum(
            (rr, cc) in members for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1))
        )

    members = {seed}
    push(*seed)
    while len(clump) < size and frontier:
        # the better held of two random frontier cells: rounder blobs than plain Eden growth
        i, j = (int(v) for v in rng.integers(len(frontier), size=2))
        k = i if hold(*frontier[i]) >= hold(*frontier[j]) else j
        frontier[k], frontier[-1] = frontier[-1], frontier[k]
        cell = frontier.pop()
        clump.append(cell)
        members.add(cell)
        push(*cell)
    return clump


def realistic_kinds(
    rng: np.random.Generator,
    rows: int,
    cols: int,
    *,
    nofly_fraction: float = 0.1,
    pylon_share: float = 0.1,
    outline: str | tuple[str, ...] = "random",
    tracks: int | None = None,
    start: str = "inner",
) -> tuple[np.ndarray, int]:
    """The cell kinds and start of a realistic field, without building the :class:`Field`.

    See :func:`realistic_field` for the arguments. Returns a ``(rows, cols)`` int8 array of
    :class:`CellKind` values and the row-major start cell; every target is 4-connected to the
    start through flyable cells (checked with :func:`scipy.ndimage.label`, O(cells)).
    """
    for name, value in (("rows", rows), ("cols", cols)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    rows, cols = int(rows), int(cols)
    if not 0.0 <= float(nofly_fraction) <= 0.5:
        raise ValueError(f"nofly_fraction must be in [0, 0.5], got {nofly_fraction!r}")
    if not 0.0 <= float(pylon_share) <= 1.0:
        raise ValueError(f"pylon_share must be in [0, 1], got {pylon_share!r}")
    if start not in ("inner", "corner", "random"):
        raise ValueError(f"start must be 'inner', 'corner' or 'random', got {start!r}")
    if tracks is not None and (isinstance(tracks, bool) or int(tracks) != tracks or tracks < 0):
        raise ValueError(f"tracks must be a non-negative integer or None, got {tracks!r}")
    shapes: tuple[str, ...]
    if outline == "random":
        pick = int(rng.integers(len(OUTLINES) + 1))
        shapes = ("cut", "notch") if pick == len(OUTLINES) else (OUTLINES[pick],)
    else:
        shapes = (outline,) if isinstance(outline, str) else tuple(outline)
    for shape in shapes:
        if shape not in OUTLINES:
            raise ValueError(f"unknown outline {shape!r}: expected one of {OUTLINES}")

    inside = np.ones((rows, cols), dtype=bool)
    for shape in shapes:
        _cut_outline(rng, inside, shape)
    kinds = np.where(inside, _TARGET, _NOFLY).astype(np.int8)

    # free tracks: a whole row or column of the field, flown over, never sprayed
    n_tracks = (1 if min(rows, cols) >= 8 else 0) if tracks is None else int(tracks)
    for _ in range(n_tracks):
        if rng.integers(2):
            r = int(rng.integers(rows // 5, rows - rows // 5))
            kinds[r, inside[r]] = _FREE
        else:
            c = int(rng.integers(cols // 5, cols - cols // 5))
            kinds[inside[:, c], c] = _FREE

    target = kinds == _TARGET
    if not target.any():  # a track ate the only row: give one cell back
        kinds[np.unravel_index(int(np.flatnonzero(inside)[0]), kinds.shape)] = _TARGET
        target = kinds == _TARGET
    start_cell = _pick_start(rng, kinds, start)
    # Obstacles keep off the start and its neighbours, so the base is never walled in.
    keep_off = np.zeros_like(target)
    sr, sc = divmod(start_cell, cols)
    keep_off[max(0, sr - 1) : sr + 2, max(0, sc - 1) : sc + 2] = True
    budget = round(float(nofly_fraction) * int(inside.sum()))
    n_pylons = min(budget, round(float(pylon_share) * budget))
    placed = _place_clumps(rng, kinds, keep_off, start_cell, budget - n_pylons)
    _place_pylons(rng, kinds, keep_off, budget - placed)

    # Belt and braces: anything the start cannot reach becomes no-fly (never happens with the
    # checks above, but the field must always be valid).
    reach = _reachable(kinds != _NOFLY, start_cell)
    kinds[(kinds != _NOFLY) & ~reach] = _NOFLY
    return kinds, start_cell


def _pick_start(rng: np.random.Generator, kinds: np.ndarray, how: str) -> int:
    target = kinds == _TARGET
    if how == "corner":
        return int(np.flatnonzero(target)[0])
    if how == "inner":
        padded = np.pad(target, 1, constant_values=False)
        inner = target & padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
        if inner.any():
            target = inner
    cells = np.flatnonzero(target)
    return int(cells[int(rng.integers(cells.size))])


def _place_clumps(
    rng: np.random.Generator, kinds: np.ndarray, keep_off: np.ndarray, start: int, budget: int
) -> int:
    """Grow clumps of no-fly cells (trees, ponds) on targets; returns how many were placed."""
    placed = 0
    mean = max(3.0, 0.8 * float(np.sqrt(kinds.size)))
    for _ in range(40 + 4 * max(1, budget)):
        if placed >= budget:
            break
        allowed = (kinds == _TARGET) & ~keep_off
        cells = np.flatnonzero(allowed)
        if cells.size == 0:
            break
        seed = divmod(int(cells[int(rng.integers(cells.size))]), kinds.shape[1])
        size = min(budget - placed, max(2, round(float(rng.exponential(mean)))))
        clump = _grow_clump(rng, allowed, seed, size)
        rs, cs = np.array(clump).T
        kinds[rs, cs] = _NOFLY
        reach = _reachable(kinds != _NOFLY, start)
        pocket = (kinds == _TARGET) & ~reach
        n_pocket = int(pocket.sum())
        if n_pocket and placed + len(clump) + n_pocket <= budget + max(1, len(clump) // 2):
            # a small enclosed pocket (a pond's island) is part of the obstacle
            kinds[(kinds != _NOFLY) & ~reach] = _NOFLY
            placed += len(clump) + n_pocket
        elif n_pocket:
            kinds[rs, cs] = _TARGET  # it walled off a real part of the field: undo
        else:
            placed += len(clump)
    return placed


def _place_pylons(
    rng: np.random.Generator, kinds: np.ndarray, keep_off: np.ndarray, count: int
) -> None:
    """Single no-fly cells whose 8 neighbours are all flyable (they can never disconnect)."""
    if count <= 0:
        return
    cols = kinds.shape[1]
    blocked = np.pad(kinds == _NOFLY, 1, constant_values=False)
    for _ in range(20 * count):
        if count == 0:
            break
        cells = np.flatnonzero((kinds == _TARGET) & ~keep_off)
        if cells.size == 0:
            break
        r, c = divmod(int(cells[int(rng.integers(cells.size))]), cols)
        # outside the grid is the geofence (fine to stand beside); outside the outline is not
        if blocked[r : r + 3, c : c + 3].any():
            continue
        kinds[r, c] = _NOFLY
        blocked[r + 1, c + 1] = True
        count -= 1


def realistic_field(
    rng: np.random.Generator,
    rows: int,
    cols: int,
    *,
    nofly_fraction: float = 0.1,
    pylon_share: float = 0.1,
    outline: str | tuple[str, ...] = "random",
    tracks: int | None = None,
    start: str = "inner",
    cell_width_m: float = 5.0,
    name: str = "",
) -> Field:
    """A seeded realistic field of any size; always valid (every target reachable).

    Args:
        rng: the only source of randomness (same state, same field).
        rows: grid rows.
        cols: grid columns.
        nofly_fraction: share of the cells inside the outline that are obstacles (clumps and
            pylons; a clump's enclosed pocket counts too). Met to within half a clump; a
            crowded field may fall short rather than wall off targets.
        pylon_share: share of the obstacle cells placed as single isolated pylons.
        outline: ``"random"``, one of :data:`OUTLINES` (``"rect"``, ``"L"`` a corner missing,
            ``"U"`` a deep bay, ``"cut"`` a slanted corner cut, ``"notch"`` a small bay) or a
            tuple of them. Cells outside the outline are no-fly (they are not the field).
        tracks: free tracks across the field (whole rows or columns of free cells); default one
            when both sides are at least 8 cells.
        start: ``"inner"`` (a target whose four neighbours are targets, when there is one),
            ``"corner"`` (the first target in row-major order) or ``"random"``.
        cell_width_m: cell side in metres.
        name: label (default ``"realistic-RxC"``).
    """
    kinds, start_cell = realistic_kinds(
        rng,
        rows,
        cols,
        nofly_fraction=nofly_fraction,
        pylon_share=pylon_share,
        outline=outline,
        tracks=tracks,
        start=start,
    )
    return Field(
        rows=int(rows),
        cols=int(cols),
        kinds=tuple(CellKind(int(k)) for k in kinds.ravel()),
        start=start_cell,
        cell_width_m=cell_width_m,
        name=f"realistic-{rows}x{cols}" if isinstance(name, str) and not name else name,
    )


def random_realistic_field(
    rng: np.random.Generator,
    *,
    rows: tuple[int, int] = (3, 8),
    cols: tuple[int, int] = (3, 8),
    irregular_probability: float = 0.5,
    nofly_fraction: float = 0.1,
) -> Field:
    """A training field with sides drawn uniformly from the inclusive ``rows``/``cols`` ranges.

    A realistic irregular field with probability ``irregular_probability``, else a rectangle
    (started from the corner half the time).
    """
    n_rows = int(rng.integers(rows[0], rows[1] + 1))
    n_cols = int(rng.integers(cols[0], cols[1] + 1))
    if rng.random() < irregular_probability:
        return realistic_field(rng, n_rows, n_cols, nofly_fraction=nofly_fraction)
    if rng.random() < 0.5:
        return Field.rectangle(n_rows, n_cols)
    return Field.rectangle(
        n_rows, n_cols, start=(int(rng.integers(n_rows)), int(rng.integers(n_cols)))
    )


#: The seed and outline of each irregular scale field (fixed: the suite never changes).
_SCALE_IRREGULAR: dict[int, tuple[int, tuple[str, ...]]] = {
    20: (20, ("L",)),
    50: (50, ("cut", "notch")),
    100: (100, ("cut", "notch")),
}


def scale_suite(sizes: tuple[int, ...] = SCALE_SIZES) -> list[Field]:
    """Real field sizes: for each ``n`` a rectangle ``rect-nxn`` and ``irregular-nxn``.

    ``rect-nxn`` is full, started from the corner (the paper's convention). ``irregular-nxn``
    is :func:`realistic_field` with 10% of its cells no-fly (clumps of trees and ponds plus
    single pylons), one free track, an inner start and a non-convex outline; ``irregular-100x100``
    is the canonical benchmark field. Other sizes in ``sizes`` use the seed ``n``.
    """
    out: list[Field] = []
    for n in sizes:
        seed, shapes = _SCALE_IRREGULAR.get(n, (n, ("cut", "notch")))
        out.append(Field.rectangle(n, n, name=f"rect-{n}x{n}"))
        rng = np.random.default_rng(seed)
        out.append(realistic_field(rng, n, n, outline=shapes, name=f"irregular-{n}x{n}"))
    return out
