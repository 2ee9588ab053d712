"""Tests of toolkit.sim.terrain: parsing, flat level 0, reproducible heightfields."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import ToolkitInputError
from toolkit.sim import SimWorld, TerrainConfig, height_grid, parse_terrain


def test_parse_terrain() -> None:
    assert parse_terrain("flat") == TerrainConfig(level=0)
    assert parse_terrain(" Rough:3 ").level == 3
    for bad in ("", "rough", "rough:", "rough:x", "rough:-1", "rough:5", "hilly:1", "flat:1"):
        with pytest.raises(ToolkitInputError, match="terrain"):
            parse_terrain(bad)


def test_level_zero_is_flat(solo12) -> None:
    assert not height_grid(TerrainConfig(), seed=3).any()
    with SimWorld(solo12, TerrainConfig(), seed=3) as world:
        assert world.terrain.heights is None
        for x, y in [(0.0, 0.0), (1.3, -2.0), (-3.0, 0.7)]:
            hit = world.client.rayTest([x, y, 1.0], [x, y, -1.0])[0]
            assert hit[0] == world.terrain.body
            assert hit[3][2] == pytest.approx(0.0, abs=1e-9)


def test_heightfield_reproducible_and_bounded() -> None:
    cfg = TerrainConfig(level=2, size_m=3.0)
    a, b = height_grid(cfg, seed=7), height_grid(cfg, seed=7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, height_grid(cfg, seed=8))
    assert np.abs(a).max() == pytest.approx(cfg.amplitude)
    assert np.abs(height_grid(TerrainConfig(level=4, size_m=3.0), seed=7)).max() == pytest.approx(
        0.02
    )
    # Flat under the start.
    n = cfg.cells
    x = -0.5 * cfg.size_m + cfg.resolution * np.arange(n)
    r = np.hypot(x[:, None], x[None, :])
    assert np.abs(a[r <= cfg.flat_radius]).max() == 0.0


def test_heightfield_in_pybullet_matches_grid(solo12) -> None:
    with SimWorld(solo12, TerrainConfig(level=3), seed=5) as world:
        rng = np.random.default_rng(0)
        errors = []
        for x, y in rng.uniform(-3.5, 3.5, size=(50, 2)):
            hit = world.client.rayTest([x, y, 1.0], [x, y, -1.0])[0]
            errors.append(hit[3][2] - world.terrain.height_at(x, y))
        # Triangles vs bilinear interpolation of the same grid: sub-millimetre.
        assert np.abs(errors).max() < 1e-3
        assert np.abs(world.terrain.heights).max() > 0.01
