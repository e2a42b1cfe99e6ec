"""Terrain patches: random rough ground and planar slopes (section IV-A.2).

Every env stands on its own square patch of ``TerrainConfig.patch_size`` metres centred on its
origin. Patches are drawn from a small pool of variants (``num_variants``) so that the scene holds
few distinct heightfields: a share ``slope_fraction`` of the variants are planar slopes in a random
direction, the rest random rough ground. The pool is stored on the device as ``heights``
(V, n, n) [m] so kernels can look the terrain height up under any point (:func:`terrain_height`),
with the same bilinear interpolation as the heightfield the collision pipeline sees.

Heightfield convention (Newton ``Heightfield``): ``data[r, c]`` is the height at
``x = -hx + c * 2 hx / (ncol - 1)``, ``y = -hy + r * 2 hy / (nrow - 1)`` of the patch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .config import TerrainConfig


@dataclass
class TerrainPool:
    heights: np.ndarray
    """(V, n, n) float32 heights [m] of each variant."""
    is_slope: np.ndarray
    """(V,) bool: variant is a slope (else rough or flat)."""
    env_variant: np.ndarray
    """(N,) int32: variant of each env."""
    half_size: float
    """Half the patch edge [m]."""
    flat: bool

    @property
    def resolution(self) -> int:
        return self.heights.shape[1]


def _rough(rng: np.random.Generator, n: int, amplitude: float, cell: float) -> np.ndarray:
    """Uniform random heights in [-a/2, a/2], smoothed once with a 3x3 box filter so that a
    0.2 m cell gives ground a foot can stand on; zero mean."""
    h = rng.uniform(-0.5 * amplitude, 0.5 * amplitude, size=(n, n))
    p = np.pad(h, 1, mode="edge")
    h = sum(p[i:i + n, j:j + n] for i in range(3) for j in range(3)) / 9.0
    # flatten a 1 m square around the spawn point so every episode starts on level ground
    c = (n - 1) / 2.0
    r = int(np.ceil(0.5 / cell))
    h[int(c) - r:int(c) + r + 1, int(c) - r:int(c) + r + 1] *= 0.25
    return (h - h.mean()).astype(np.float32)


def _slope(rng: np.random.Generator, n: int, slope: float, half: float) -> np.ndarray:
    """Planar slope ``h = s (x cos t + y sin t)``, zero at the patch centre."""
    theta = rng.uniform(-np.pi, np.pi)
    xs = np.linspace(-half, half, n)
    x, y = np.meshgrid(xs, xs)  # x varies along columns, y along rows
    return (slope * (x * np.cos(theta) + y * np.sin(theta))).astype(np.float32)


def make_pool(cfg: TerrainConfig, num_envs: int, seed: int, num_variants: int = 20) -> TerrainPool:
    """Draw the variant pool and assign one variant to every env (exactly ``slope_fraction`` of
    the variants are slopes; envs are assigned round-robin over a seeded permutation)."""
    cfg.validate()
    rng = np.random.default_rng(seed + 7919)
    half = 0.5 * cfg.patch_size
    n = int(round(cfg.patch_size / cfg.resolution)) + 1
    if cfg.kind == "flat":
        return TerrainPool(np.zeros((1, 2, 2), np.float32), np.zeros(1, bool),
                           np.zeros(num_envs, np.int32), half, True)
    v = int(num_variants)
    if cfg.kind == "rough":
        n_slope = 0
    elif cfg.kind == "slope":
        n_slope = v
    else:
        n_slope = int(round(cfg.slope_fraction * v))
    heights = np.zeros((v, n, n), np.float32)
    is_slope = np.zeros(v, bool)
    for i in range(v):
        if i < n_slope:
            # slopes spread over (0, difficulty] of max_slope, never 0
            s = cfg.max_slope * cfg.difficulty * (i + 1) / max(n_slope, 1)
            heights[i] = _slope(rng, n, s, half)
            is_slope[i] = True
        else:
            a = cfg.max_roughness * cfg.difficulty * (0.5 + 0.5 * rng.uniform())
            heights[i] = _rough(rng, n, a, cfg.resolution)
    order = rng.permutation(v)
    env_variant = order[np.arange(num_envs) % v].astype(np.int32)
    return TerrainPool(heights, is_slope, env_variant, half, False)


@wp.func
def terrain_height(heights: wp.array3d(dtype=wp.float32), variant: int, half: float,
                   x: float, y: float) -> float:
    """Terrain height [m] at env-local (x, y): bilinear in the variant's grid, clamped at the
    patch border (the ground plane beyond a patch is at the border height)."""
    n = heights.shape[1]
    if n < 3:
        return 0.0
    cell = 2.0 * half / float(n - 1)
    fx = wp.clamp((x + half) / cell, 0.0, float(n - 1) - 1.0e-4)
    fy = wp.clamp((y + half) / cell, 0.0, float(n - 1) - 1.0e-4)
    c0 = int(wp.floor(fx))
    r0 = int(wp.floor(fy))
    tx = fx - float(c0)
    ty = fy - float(r0)
    h00 = heights[variant, r0, c0]
    h01 = heights[variant, r0, c0 + 1]
    h10 = heights[variant, r0 + 1, c0]
    h11 = heights[variant, r0 + 1, c0 + 1]
    return (1.0 - ty) * ((1.0 - tx) * h00 + tx * h01) + ty * ((1.0 - tx) * h10 + tx * h11)


def terrain_height_np(pool: TerrainPool, env: int, x: float, y: float) -> float:
    """NumPy twin of :func:`terrain_height` (for placement on the host and for tests)."""
    if pool.flat:
        return 0.0
    h = pool.heights[pool.env_variant[env]]
    n = h.shape[0]
    cell = 2.0 * pool.half_size / (n - 1)
    fx = np.clip((x + pool.half_size) / cell, 0.0, n - 1 - 1e-4)
    fy = np.clip((y + pool.half_size) / cell, 0.0, n - 1 - 1e-4)
    c0, r0 = int(np.floor(fx)), int(np.floor(fy))
    tx, ty = fx - c0, fy - r0
    return float((1 - ty) * ((1 - tx) * h[r0, c0] + tx * h[r0, c0 + 1])
                 + ty * ((1 - tx) * h[r0 + 1, c0] + tx * h[r0 + 1, c0 + 1]))
