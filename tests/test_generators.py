"""Realistic field generator and the scale suite: array-level properties, small real Fields."""

from collections import deque

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agri_gym import CellKind, Field
from agri_gym.generators import (
    OUTLINES,
    random_realistic_field,
    realistic_field,
    realistic_kinds,
    scale_suite,
)

TARGET, FREE, NOFLY = int(CellKind.TARGET), int(CellKind.FREE), int(CellKind.NOFLY)


def bfs_reach(kinds: np.ndarray, start: int) -> np.ndarray:
    """Plain BFS over 4-neighbours (independent of the generator's scipy check)."""
    rows, cols = kinds.shape
    seen = np.zeros_like(kinds, dtype=bool)
    r0, c0 = divmod(start, cols)
    seen[r0, c0] = True
    todo = deque([(r0, c0)])
    while todo:
        r, c = todo.popleft()
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= rr < rows and 0 <= cc < cols and not seen[rr, cc] and kinds[rr, cc] != NOFLY:
                seen[rr, cc] = True
                todo.append((rr, cc))
    return seen


def inside_outline(seed: int, rows: int, cols: int, **kw) -> np.ndarray:
    # Outline, tracks and start are drawn before any obstacle, so the same seed without
    # obstacles shows the outline.
    kinds, _ = realistic_kinds(np.random.default_rng(seed), rows, cols, nofly_fraction=0.0, **kw)
    return kinds != NOFLY


sizes = st.integers(1, 60)
fractions = st.floats(0.0, 0.3)


@given(st.integers(0, 2**32 - 1), sizes, sizes, fractions)
def test_kinds_are_valid_and_connected(seed, rows, cols, fraction):
    kinds, start = realistic_kinds(np.random.default_rng(seed), rows, cols, nofly_fraction=fraction)
    assert kinds.shape == (rows, cols) and kinds.dtype == np.int8
    assert set(np.unique(kinds)) <= {TARGET, FREE, NOFLY}
    assert kinds.ravel()[start] == TARGET
    reach = bfs_reach(kinds, start)
    assert reach[kinds == TARGET].all(), "a target cannot be reached from the start"


@given(st.integers(0, 2**32 - 1), st.integers(5, 60), st.integers(5, 60), st.floats(0.0, 0.25))
def test_nofly_fraction_is_near_the_request(seed, rows, cols, fraction):
    kinds, _ = realistic_kinds(np.random.default_rng(seed), rows, cols, nofly_fraction=fraction)
    inside = inside_outline(seed, rows, cols)
    assert not (kinds[~inside] != NOFLY).any()  # outside the outline stays no-fly
    obstacles = int((kinds[inside] == NOFLY).sum())
    want = round(fraction * int(inside.sum()))
    assert abs(obstacles - want) <= max(2, 0.03 * inside.sum())


@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(1, 40))
def test_same_seed_same_field(seed, rows, cols):
    a = realistic_kinds(np.random.default_rng(seed), rows, cols)
    b = realistic_kinds(np.random.default_rng(seed), rows, cols)
    assert a[1] == b[1] and np.array_equal(a[0], b[0])


def test_different_seeds_differ():
    drawn = {realistic_kinds(np.random.default_rng(s), 30, 30)[0].tobytes() for s in range(10)}
    assert len(drawn) == 10


@pytest.mark.parametrize("outline", [s for s in OUTLINES if s != "rect"])
def test_outlines_are_non_convex_cut_outs(outline):
    for seed in range(5):
        inside = inside_outline(seed, 30, 40, outline=outline, tracks=0)
        assert 0.5 * inside.size < inside.sum() < inside.size
        # a row or column whose inside cells are not one contiguous stretch, or a corner
        # missing: either way, not the full rectangle
        assert not inside.all()


def test_rect_without_obstacles_or_tracks_is_all_targets():
    kinds, start = realistic_kinds(
        np.random.default_rng(0), 12, 9, nofly_fraction=0.0, outline="rect", tracks=0
    )
    assert (kinds == TARGET).all()
    r, c = divmod(start, 9)
    assert 0 < r < 11 and 0 < c < 8  # an inner start


def test_track_crosses_the_whole_field():
    for seed in range(10):
        kinds, _ = realistic_kinds(np.random.default_rng(seed), 25, 30, outline="rect", tracks=1)
        rows_free = [r for r in range(25) if (kinds[r] == FREE).all()]
        cols_free = [c for c in range(30) if (kinds[:, c] == FREE).all()]
        assert len(rows_free) + len(cols_free) == 1


def test_pylons_are_isolated_and_clumps_are_blobs():
    kinds, _ = realistic_kinds(
        np.random.default_rng(1), 60, 60, nofly_fraction=0.1, outline="rect", tracks=0
    )
    from scipy import ndimage

    labels, n = ndimage.label(kinds == NOFLY, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    assert (sizes == 1).sum() >= 10  # 10% of 360 obstacle cells are single pylons
    assert sizes.max() >= 20  # and the rest grew into clumps
    assert n < 0.2 * 360


@pytest.mark.parametrize("start", ["inner", "corner", "random"])
def test_start_modes(start):
    kinds, cell = realistic_kinds(np.random.default_rng(3), 20, 20, outline="rect", start=start)
    r, c = divmod(cell, 20)
    if start == "corner":
        assert cell == int(np.flatnonzero(kinds.ravel() == TARGET)[0])
    if start == "inner":
        assert all(kinds[rr, cc] == TARGET for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1)))


@given(st.integers(0, 2**32 - 1), st.integers(1, 10), st.integers(1, 10))
def test_small_realistic_fields_pass_the_field_check(seed, rows, cols):
    # the Field's own (exact geometry) reachability check agrees with the generator's
    fld = realistic_field(np.random.default_rng(seed), rows, cols, nofly_fraction=0.2)
    assert isinstance(fld, Field) and fld.n_targets >= 1
    assert fld.kind_grid.ravel()[fld.start] == TARGET


def test_random_realistic_field_respects_size_ranges():
    rng = np.random.default_rng(0)
    for _ in range(20):
        fld = random_realistic_field(rng, rows=(4, 9), cols=(3, 5))
        assert 4 <= fld.rows <= 9 and 3 <= fld.cols <= 5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rows": 0}, "rows"),
        ({"cols": 2.5}, "cols"),
        ({"nofly_fraction": 0.9}, "nofly_fraction"),
        ({"pylon_share": -0.1}, "pylon_share"),
        ({"outline": "star"}, "outline"),
        ({"tracks": -1}, "tracks"),
        ({"start": "edge"}, "start"),
    ],
)
def test_bad_arguments(kwargs, match):
    args = {"rows": 10, "cols": 10, **kwargs}
    rows, cols = args.pop("rows"), args.pop("cols")
    with pytest.raises(ValueError, match=match):
        realistic_kinds(np.random.default_rng(0), rows, cols, **args)


def test_scale_suite_small_size():
    rect, irregular = scale_suite((20,))
    assert rect.name == "rect-20x20" and rect.n_targets == 400 and rect.start == 0
    assert irregular.name == "irregular-20x20" and (irregular.rows, irregular.cols) == (20, 20)
    assert scale_suite((20,)) == [rect, irregular]  # fixed seeds: the suite never changes


def test_canonical_100x100_layout():
    # array level: the Field build is the geometry's job (and benchmark)
    kinds, start = realistic_kinds(
        np.random.default_rng(100), 100, 100, outline=("cut", "notch"), nofly_fraction=0.1
    )
    inside = inside_outline(100, 100, 100, outline=("cut", "notch"))
    assert abs((kinds[inside] == NOFLY).mean() - 0.1) < 0.005
    assert (kinds == FREE).sum() >= 50 and bfs_reach(kinds, start)[kinds == TARGET].all()


def test_scale_suite():
    suite = scale_suite()
    names = [f.name for f in suite]
    assert names == [f"{k}-{n}x{n}" for n in (20, 50, 100) for k in ("rect", "irregular")]
    for fld in suite:
        kinds = fld.kind_grid
        if fld.name.startswith("rect"):
            assert fld.n_targets == fld.n_cells and fld.start == 0
            continue
        assert (kinds == FREE).any() and (kinds == NOFLY).any()  # a track, obstacles
        r, c = divmod(fld.start, fld.cols)
        assert 0 < r < fld.rows - 1 and 0 < c < fld.cols - 1  # an inner start
        assert bfs_reach(np.asarray(kinds), fld.start)[np.asarray(kinds) == TARGET].all()
