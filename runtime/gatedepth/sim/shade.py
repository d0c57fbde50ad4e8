"""Per-pixel surface properties from the ray-cast hits: material, textured NIR albedo,
incidence cosine, retro-reflection, sky view (for ambient light) and light emission."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatedepth.sim.camera import Camera
from gatedepth.sim.raster import AXIS_CURVED, AXIS_X, AXIS_Y, Hits
from gatedepth.sim.scene import Cylinder, Material, Primitive, Sphere

_TILE = 256
# One fixed random tile: procedural texture is a lookup, cheaper than hashing every pixel.
_NOISE = np.random.default_rng(12345).random((_TILE, _TILE)).astype(np.float32) * 2.0 - 1.0


@dataclass
class Shading:
    material: np.ndarray  # (H, W) uint8
    albedo: np.ndarray  # (H, W) float32 textured diffuse NIR albedo
    cosine: np.ndarray  # (H, W) float32 |cos| between surface normal and viewing ray
    retro: np.ndarray  # (H, W) float32 retro-reflective gain
    sky_view: np.ndarray  # (H, W) float32 share of sky light the surface receives (1 for sky)
    emission: np.ndarray  # (H, W) float32 own light (DN at nominal ambient gain)
    x: np.ndarray  # (H, W) float32 world coordinates of the hit points
    y: np.ndarray
    z: np.ndarray


def _tex(a: np.ndarray, b: np.ndarray, cell: float, seed: np.ndarray) -> np.ndarray:
    ia = (np.floor(a * (1.0 / cell)).astype(np.int64) + seed) & (_TILE - 1)
    ib = (np.floor(b * (1.0 / cell)).astype(np.int64) + (seed >> 8)) & (_TILE - 1)
    return _NOISE[ib, ia]


def _props(prims: list[Primitive]) -> dict[str, np.ndarray]:
    n = len(prims)
    # Index n is the sky.
    out = {
        "mat": np.zeros(n + 1, np.uint8),
        "alb": np.zeros(n + 1, np.float32),
        "retro": np.zeros(n + 1, np.float32),
        "emit": np.zeros(n + 1, np.float32),
        "tex": np.zeros(n + 1, np.float32),
        "seed": np.zeros(n + 1, np.int64),
        "cx": np.zeros(n + 1, np.float32),
        "cy": np.zeros(n + 1, np.float32),
        "cz": np.zeros(n + 1, np.float32),
        "sph": np.zeros(n + 1, bool),
    }
    for k, p in enumerate(prims):
        s = p.surface
        out["mat"][k] = int(s.material)
        out["alb"][k] = s.albedo
        out["retro"][k] = s.retro
        out["emit"][k] = s.emission
        out["tex"][k] = s.texture
        out["seed"][k] = s.seed & 0xFFFF
        if isinstance(p, Cylinder):
            out["cx"][k], out["cz"][k] = p.x, p.z
        elif isinstance(p, Sphere):
            out["cx"][k], out["cy"][k], out["cz"][k] = p.center
            out["sph"][k] = True
    return out


def shade(hits: Hits, prims: list[Primitive], cam: Camera, origin: tuple[float, float, float]) -> Shading:
    n = len(prims)
    idx = np.where(hits.index < 0, n, hits.index)
    sky = hits.index < 0
    pr = _props(prims)
    depth = np.where(sky, 0.0, hits.depth).astype(np.float32)
    dx = cam.ray_x.astype(np.float32)[None, :]
    dy = cam.ray_y.astype(np.float32)[:, None]
    x = origin[0] + depth * dx
    y = origin[1] + depth * dy
    z = origin[2] + depth
    axis = hits.axis
    mat = pr["mat"][idx]
    alb = pr["alb"][idx]
    seed = pr["seed"][idx]
    # Texture coordinates in the surface's own plane.
    a = np.where(axis == AXIS_X, z, x)
    b = np.where(axis == AXIS_Y, z, y)
    if np.any(axis == AXIS_CURVED):
        a = np.where(axis == AXIS_CURVED, x + z, a)
    var = 0.65 * _tex(a, b, 0.15, seed) + 0.35 * _tex(a, b, 1.7, seed + 77)
    alb = alb * (1.0 + pr["tex"][idx] * var)
    retro = pr["retro"][idx]
    emit = pr["emit"][idx]

    # Road markings: dashed centre line, dashed lane/parking boundary, solid edge lines.
    road = mat == Material.ROAD
    ax = np.abs(x)
    paint = road & (
        ((ax < 0.075) & (np.mod(z, 9.0) < 3.0))
        | ((np.abs(ax - 3.5) < 0.06) & (np.mod(z, 6.0) < 3.0))
        | ((ax > 5.75) & (ax < 5.9))
    )
    mat = np.where(paint, np.uint8(Material.MARKING), mat)
    alb = np.where(paint, np.float32(0.55), alb)
    retro = np.where(paint, np.float32(0.6), retro)  # glass beads

    # Facade windows on a per-building grid; some lit at night (emission set by the caller's gain).
    bld = mat == Material.BUILDING
    if np.any(bld):
        s = np.where(axis == AXIS_X, z, x) + (seed % 97).astype(np.float32) * 0.1
        pitch = 2.6 + (seed % 7).astype(np.float32) * 0.25
        fs = np.mod(s, pitch) / pitch
        fy = np.mod(y, 3.1) / 3.1
        win = bld & (fs > 0.25) & (fs < 0.72) & (fy > 0.3) & (fy < 0.78) & (y > 2.5)
        mat = np.where(win, np.uint8(Material.WINDOW), mat)
        alb = np.where(win, alb * 0.25, alb)

    # Incidence cosine between the normal and the ray (the illuminator sits next to the camera);
    # Z faces keep 1/norm.
    norm = cam.ray_norm
    cosine = np.empty(depth.shape, np.float32)
    cosine[:] = 1.0 / norm
    np.copyto(cosine, np.abs(np.broadcast_to(dx, depth.shape)) / norm, where=axis == AXIS_X)
    np.copyto(cosine, np.abs(np.broadcast_to(dy, depth.shape)) / norm, where=axis == AXIS_Y)
    curved = (axis == AXIS_CURVED) & ~sky
    if np.any(curved):
        nx = x - pr["cx"][idx]
        nz = z - pr["cz"][idx]
        ny = np.where(pr["sph"][idx], y - pr["cy"][idx], 0.0)
        nl = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-6
        c = np.abs(nx * dx + ny * dy + nz) / (nl * norm)
        np.copyto(cosine, c, where=curved)

    # Share of sky light: up-facing surfaces see the whole sky, walls about half.
    sky_view = np.where(axis == AXIS_Y, np.where(dy < 0, np.float32(1.0), np.float32(0.1)), np.float32(0.5))
    sky_view = np.where(sky, np.float32(1.0), sky_view).astype(np.float32)
    cosine[sky] = 0.0
    alb[sky] = 0.0
    return Shading(mat, alb.astype(np.float32), cosine, retro.astype(np.float32), sky_view,
                   emit.astype(np.float32), x, y, z)
