"""Ground for the simulation: a flat plane or a seeded random heightfield.

Level 0 is a flat plane at ``z = 0``. A level ``L > 0`` is a heightfield of smoothed Gaussian
noise whose peak deviation is ``L * amplitude_per_level`` (0.5 cm per level by default, so 2 cm
at the default ``max_level`` 4). The field is reproducible from the seed (a
:class:`numpy.random.Generator`), and flattened to ``z = 0`` in a disc around the origin, with a
smooth blend, so that the robot can stand at its start.

Examples
--------
>>> parse_terrain("rough:2").level
2
>>> parse_terrain("flat") == TerrainConfig()
True
"""

from __future__ import annotations

__all__ = ["Terrain", "TerrainConfig", "height_grid", "make_terrain", "parse_terrain"]

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.ndimage import gaussian_filter

from toolkit._pybullet import p
from toolkit.errors import ToolkitInputError


@dataclass(frozen=True)
class TerrainConfig:
    """How rough the ground is and how large.

    Parameters
    ----------
    level : int
        Roughness level, 0 (flat) to ``max_level``.
    max_level : int
        Highest level; its bumps are ``max_level * amplitude_per_level`` high.
    size_m : float
        Side of the square heightfield, m (centred on the origin).
    resolution : float
        Grid spacing, m.
    amplitude_per_level : float
        Peak bump height added per level, m.
    bump_length : float
        Correlation length of the bumps (Gaussian smoothing sigma), m.
    flat_radius : float
        Radius of the flat disc around the start, m (blended over another ``bump_length``
        times two).

    Examples
    --------
    >>> TerrainConfig(level=4).amplitude
    0.02
    >>> TerrainConfig(level=5)
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: terrain level must be an integer in 0..4, got 5
    """

    level: int = 0
    max_level: int = 4
    size_m: float = 8.0
    resolution: float = 0.04
    amplitude_per_level: float = 0.005
    bump_length: float = 0.08
    flat_radius: float = 0.3

    def __post_init__(self) -> None:
        if isinstance(self.max_level, bool) or not isinstance(self.max_level, int):
            raise ToolkitInputError(f"terrain max_level must be an integer, got {self.max_level}")
        if self.max_level < 1:
            raise ToolkitInputError(f"terrain max_level must be >= 1, got {self.max_level}")
        level = self.level
        if (
            isinstance(level, bool)
            or not isinstance(level, int)
            or not 0 <= level <= self.max_level
        ):
            raise ToolkitInputError(
                f"terrain level must be an integer in 0..{self.max_level}, got {level}"
            )
        for name in ("size_m", "resolution", "amplitude_per_level", "bump_length"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ToolkitInputError(f"terrain {name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.flat_radius) and self.flat_radius >= 0):
            raise ToolkitInputError(f"terrain flat_radius must be >= 0, got {self.flat_radius}")
        if self.size_m / self.resolution < 4 or self.size_m / self.resolution > 2048:
            raise ToolkitInputError("terrain size_m / resolution must lie in 4..2048 cells")

    @property
    def amplitude(self) -> float:
        """Peak bump height of this level, m (0 when flat)."""
        return self.level * self.amplitude_per_level

    @property
    def cells(self) -> int:
        """Number of grid points along each side."""
        return round(self.size_m / self.resolution) + 1


def parse_terrain(text: str) -> TerrainConfig:
    """Parse ``"flat"`` or ``"rough:LEVEL"`` into a :class:`TerrainConfig`.

    Raises
    ------
    ToolkitInputError
        On any other text or a level outside ``1..max_level``.

    Examples
    --------
    >>> parse_terrain("rough:9")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: terrain level must be an integer in 0..4, got 9
    >>> parse_terrain("bumpy")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: unknown terrain 'bumpy'; use 'flat' or 'rough:LEVEL' ...
    """
    if isinstance(text, TerrainConfig):
        return text
    if not isinstance(text, str):
        raise ToolkitInputError(f"terrain must be a string, got {text!r}")
    s = text.strip().lower()
    if s in ("flat", "rough:0"):
        return TerrainConfig()
    kind, sep, level = s.partition(":")
    if kind == "rough" and sep and level.strip().lstrip("+").isdigit():
        return TerrainConfig(level=int(level))
    raise ToolkitInputError(
        f"unknown terrain {text!r}; use 'flat' or 'rough:LEVEL' "
        f"(LEVEL 1..{TerrainConfig.max_level})"
    )


def height_grid(config: TerrainConfig, seed: int) -> np.ndarray:
    """Terrain heights on the grid, shape (cells, cells), indexed ``[ix, iy]``, m.

    Grid point ``[i, j]`` lies at ``x = -size/2 + i * resolution``, likewise ``y``.

    Examples
    --------
    >>> cfg = TerrainConfig(level=2, size_m=2.0)
    >>> h = height_grid(cfg, seed=1)
    >>> bool(np.array_equal(h, height_grid(cfg, seed=1))), round(float(abs(h).max()), 4)
    (True, 0.01)
    >>> abs(float(h[h.shape[0] // 2, h.shape[1] // 2]))
    0.0
    """
    n = config.cells
    if config.level == 0:
        return np.zeros((n, n))
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((n, n))
    h = gaussian_filter(noise, sigma=config.bump_length / config.resolution, mode="wrap")
    x = -0.5 * config.size_m + config.resolution * np.arange(n)
    r = np.hypot(x[:, None], x[None, :])
    blend = 2.0 * config.bump_length
    # 0 inside the flat disc, 1 beyond its blend ring, a smooth cosine ramp between.
    s = np.clip((r - config.flat_radius) / blend, 0.0, 1.0)
    mask = 0.5 - 0.5 * np.cos(np.pi * s)
    h = (h - h.mean()) * mask
    peak = np.abs(h).max()
    return h * (config.amplitude / peak) if peak > 0 else h


@dataclass(frozen=True, eq=False)
class Terrain:
    """A ground built in a PyBullet client.

    Attributes
    ----------
    config : TerrainConfig
    body : int
        PyBullet body id of the ground.
    heights : ndarray or None
        The heightfield grid (``None`` for the flat plane), see :func:`height_grid`.
    """

    config: TerrainConfig
    body: int
    heights: np.ndarray | None

    def height_at(self, x: float, y: float) -> float:
        """Ground height under ``(x, y)``, m (bilinear in the grid; 0 off the field)."""
        if self.heights is None:
            return 0.0
        cfg = self.config
        n = self.heights.shape[0]
        fx = (x + 0.5 * cfg.size_m) / cfg.resolution
        fy = (y + 0.5 * cfg.size_m) / cfg.resolution
        if not (0 <= fx <= n - 1 and 0 <= fy <= n - 1):
            return 0.0
        i, j = min(int(fx), n - 2), min(int(fy), n - 2)
        a, b = fx - i, fy - j
        h = self.heights
        return float(
            (1 - a) * (1 - b) * h[i, j]
            + a * (1 - b) * h[i + 1, j]
            + (1 - a) * b * h[i, j + 1]
            + a * b * h[i + 1, j + 1]
        )


def make_terrain(client: Any, config: TerrainConfig, seed: int = 0) -> Terrain:
    """Build the ground described by ``config`` in a PyBullet client.

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        Where to build it.
    config : TerrainConfig
        Level and size.
    seed : int
        Seed of the heightfield noise (ignored at level 0).

    Returns
    -------
    Terrain
        With friction 1.0 (set by the world on every body it builds).
    """
    if config.level == 0:
        shape = client.createCollisionShape(p.GEOM_PLANE)
        body = client.createMultiBody(0, shape)
        client.changeDynamics(body, -1, lateralFriction=1.0)
        return Terrain(config, body, None)
    h = height_grid(config, seed)
    n = h.shape[0]
    # PyBullet reads the data row-major with x varying fastest: data[ix + iy * n].
    data = h.T.ravel().tolist()
    shape = client.createCollisionShape(
        p.GEOM_HEIGHTFIELD,
        meshScale=[config.resolution, config.resolution, 1.0],
        heightfieldTextureScaling=(n - 1) / 2,
        heightfieldData=data,
        numHeightfieldRows=n,
        numHeightfieldColumns=n,
    )
    # PyBullet centres a heightfield on its height range: shift it back so z is absolute.
    z0 = 0.5 * (float(h.max()) + float(h.min()))
    body = client.createMultiBody(0, shape, basePosition=[0.0, 0.0, z0])
    client.changeDynamics(body, -1, lateralFriction=1.0)
    return Terrain(config, body, h)
