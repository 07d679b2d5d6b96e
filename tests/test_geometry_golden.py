"""Golden travel times: the geometry at scale must give today's values to 1e-9.

``tests/data/golden_geometry.npz`` was written by ``scripts/make_golden_geometry.py`` with the
visibility-graph geometry as it stood before the scale rewrite (36 fields: the irregular suite,
pinch / border / wall cases and seeded random irregular fields up to 12x12).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agri_gym import Field, travel_time_matrix

GOLDEN = Path(__file__).parent / "data" / "golden_geometry.npz"


def _golden() -> list[tuple[str, np.ndarray]]:
    data = np.load(GOLDEN)
    n = len(data.files) // 2
    return [(str(data[f"ascii_{k}"]), data[f"dist_{k}"]) for k in range(n)]


CASES = _golden()


@pytest.mark.parametrize("art,dist", CASES, ids=[f"golden-{k}" for k in range(len(CASES))])
def test_travel_times_match_golden(art: str, dist: np.ndarray) -> None:
    field = Field.from_ascii(art)
    got = field.distance_matrix_m / field.cell_width_m
    np.testing.assert_allclose(got, dist, rtol=0, atol=1e-9)
    np.testing.assert_allclose(travel_time_matrix(field), dist, rtol=0, atol=1e-9)


@pytest.mark.parametrize("art,dist", CASES[:12], ids=[f"golden-{k}" for k in range(12)])
def test_pairwise_legs_match_golden(art: str, dist: np.ndarray) -> None:
    field = Field.from_ascii(art)
    rng = np.random.default_rng(0)
    targets = field.targets
    a = rng.choice(targets, size=200)
    b = rng.choice(targets, size=200)
    got = field.leg_distances_m(a, b) / field.cell_width_m
    pos = field.target_position
    np.testing.assert_allclose(got, dist[pos[a], pos[b]], rtol=0, atol=1e-9)
