"""Laser shadows: the illuminator sits beside/below the camera, so some surfaces the camera sees
are hidden from the laser. A shadow map (depth + primitive index rendered from the illuminator,
which is a pure translation of the camera) answers "does the illuminator see this point?"."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gatedepth.sim.camera import Camera
from gatedepth.sim.raster import NEAR_M, cast
from gatedepth.sim.scene import Primitive

DEFAULT_OFFSET_M = (0.15, -0.3, 0.0)  # illuminator 0.3 m below and 0.15 m right of the camera


def illuminated(prims: list[Primitive], cam: Camera, origin: tuple[float, float, float],
                offset: tuple[float, float, float], index: np.ndarray, x: np.ndarray, y: np.ndarray,
                z: np.ndarray, far: float, scale: float = 0.5, margin: int = 48) -> np.ndarray:
    """(H, W) bool: the surface point seen by each pixel is visible from the illuminator.

    Primitives are convex, so a point is always lit by its own primitive's front; another
    primitive shadows it only if it is nearer to the illuminator along the same ray (with a
    small relative bias against sampling error of the lower-resolution map)."""
    lx, ly, lz = (origin[i] + offset[i] for i in range(3))
    sc = cam.scaled(scale)
    sc = replace(sc, width=sc.width + 2 * margin, height=sc.height + 2 * margin,
                 cx=sc.cx + margin, cy=sc.cy + margin)
    smap = cast(prims, sc, (lx, ly, lz), far * 1.05)
    zl = z - lz
    hit = index >= 0
    ok = hit & (zl > NEAR_M)
    zs = np.where(ok, zl, 1.0)
    u = np.rint(sc.cx + sc.fx * (x - lx) / zs).astype(np.int32)
    v = np.rint(sc.cy - sc.fy * (y - ly) / zs).astype(np.int32)
    inside = ok & (u >= 0) & (u < sc.width) & (v >= 0) & (v < sc.height)
    uc = np.clip(u, 0, sc.width - 1)
    vc = np.clip(v, 0, sc.height - 1)
    sd = smap.depth[vc, uc]
    si = smap.index[vc, uc]
    lit = ~inside | (si == index) | (zl <= sd * 1.01 + 0.05)
    return lit & hit
