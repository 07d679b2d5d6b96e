"""Instances: the paper's rectangles, a fixed irregular suite, and seeded random fields."""

from __future__ import annotations

import numpy as np

from agri_gym.field import CellKind, Field

__all__ = [
    "PAPER_SIZES",
    "irregular_suite",
    "paper_instances",
    "parse_size",
    "random_field",
    "random_irregular_field",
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
                name=name or f"irregular-{rows}x{cols}",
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
