"""Per-pixel least squares (the Gated2Depth paper's baseline): min over r, alpha of
||z - alpha * C(r)||^2, with z the three slices minus dark level and ambient.

For fixed r the best alpha is closed form, alpha = z.C / C.C, so the fit depends only on the
direction of z: the slices normalised by their sum leave two numbers per pixel, and a precomputed
2-D table over those two numbers gives the global minimum on a grid of ranges. A few vectorised
Gauss-Newton steps on r (variable projection: alpha eliminated) then refine it to the same optimum
a Levenberg-Marquardt fit reaches. Non-illuminated pixels (max - min over the slices < 55) and
pixels whose best fit needs a negative albedo are marked invalid.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gatedepth.profiles import Profiles

VALID_MIN_SPREAD = 55  # DN: max - min over the three slices below this = not illuminated


@dataclass
class LsqTables:
    """Range table (C and dC/dr on a fine uniform grid) and the 2-D start table over (z0/S, z1/S)."""

    r_min: float
    r_max: float
    step_m: float
    cols: list[np.ndarray]  # 6 x (n,) float32: C_0..2, dC_0..2/dr at r_min + k * step
    lut: np.ndarray  # (lut_size, lut_size) float32 start range per normalised cell
    lut_lo: float
    lut_scale: float  # cells per unit of normalised coordinate


def build_tables(profiles: Profiles, r_min: float = 3.0, r_max: float = 150.0, step_m: float = 0.002,
                 lut_size: int = 256, lut_lo: float = -0.25, lut_hi: float = 1.25,
                 search_step_m: float = 0.1) -> LsqTables:
    r = np.arange(r_min, r_max + step_m / 2, step_m)
    c = profiles(r)
    dc = np.gradient(c, step_m, axis=0)
    cols = [np.ascontiguousarray(a, dtype=np.float32) for a in (*c.T, *dc.T)]
    # Start table: for the unit direction of each cell centre, the grid range with the largest
    # cosine to C(r) (= the least residual once alpha >= 0 is chosen optimally).
    rs = np.arange(r_min, r_max + search_step_m / 2, search_step_m)
    cs = profiles(rs)
    norm = np.linalg.norm(cs, axis=1)
    ok = norm > 1e-9
    rs, chat = rs[ok], cs[ok] / norm[ok, None]
    centres = lut_lo + (np.arange(lut_size) + 0.5) * (lut_hi - lut_lo) / lut_size
    u, v = np.meshgrid(centres, centres, indexing="ij")
    d = np.stack([u, v, 1.0 - u - v], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    best = np.empty(d.shape[0], dtype=np.float32)
    for s in range(0, d.shape[0], 8192):
        cos = d[s:s + 8192] @ chat.T
        best[s:s + 8192] = rs[np.argmax(cos, axis=1)]
    return LsqTables(r_min, r_max, step_m, cols, best.reshape(lut_size, lut_size), lut_lo,
                     lut_size / (lut_hi - lut_lo))


@dataclass
class LeastSquares:
    """Fast per-pixel fit for one set of profiles; :meth:`fit` works on (3, N) or (3, H, W) signals."""

    profiles: Profiles
    r_min: float = 3.0
    r_max: float = 150.0
    iterations: int = 3
    tables: LsqTables = field(init=False)

    def __post_init__(self) -> None:
        self.tables = build_tables(self.profiles, self.r_min, self.r_max)

    def _lookup(self, r: np.ndarray) -> list[np.ndarray]:
        """[C_0, C_1, C_2, dC_0, dC_1, dC_2] at ``r`` (nearest entry of the fine range table)."""
        t = self.tables
        idx = ((r - np.float32(t.r_min)) * np.float32(1.0 / t.step_m) + np.float32(0.5)).astype(np.int32)
        np.clip(idx, 0, t.cols[0].shape[0] - 1, out=idx)
        return [np.take(t.cols[k], idx) for k in range(6)]

    def initial_range(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        """Start range from the 2-D table over the slices normalised by their sum."""
        t = self.tables
        s = z0 + z1 + z2
        s[np.abs(s) < 1e-6] = 1e-6
        inv = np.float32(t.lut_scale) / s
        off = np.float32(-t.lut_lo * t.lut_scale)
        n = t.lut.shape[0]
        iu = np.clip(z0 * inv + off, 0, n - 1).astype(np.int32)
        iv = np.clip(z1 * inv + off, 0, n - 1).astype(np.int32)
        return np.take(t.lut.reshape(-1), iu * n + iv)

    def fit_points(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(range, alpha, residual norm^2) for ``z`` (3, N) float32 signals above dark and ambient."""
        z0, z1, z2 = (np.ascontiguousarray(z[k], dtype=np.float32) for k in range(3))
        r = self.initial_range(z0, z1, z2)
        zz = z0 * z0 + z1 * z1 + z2 * z2
        best_r = best_res = None
        for it in range(self.iterations + 1):
            c0, c1, c2, d0, d1, d2 = self._lookup(r)
            cc = c0 * c0 + c1 * c1 + c2 * c2 + np.float32(1e-12)
            alpha = (z0 * c0 + z1 * c1 + z2 * c2) / cc
            res = zz - alpha * alpha * cc
            # Keep the best range seen: where the profiles are flat (e.g. only one slice lit) a
            # Gauss-Newton step can wander off and must not make the fit worse than its start.
            if best_r is None:
                best_r, best_res = r.copy(), res
            else:
                better = res < best_res
                best_r = np.where(better, r, best_r)
                best_res = np.where(better, res, best_res)
            if it == self.iterations:
                break
            # e = z - alpha C; Gauss-Newton on r with alpha projected out:
            # dr = (dC . e) / (alpha |dC_perp|^2), |dC_perp|^2 = |dC|^2 - (dC . C)^2 / |C|^2.
            dce = d0 * (z0 - alpha * c0) + d1 * (z1 - alpha * c1) + d2 * (z2 - alpha * c2)
            dcc = d0 * c0 + d1 * c1 + d2 * c2
            dperp2 = d0 * d0 + d1 * d1 + d2 * d2 - dcc * dcc / cc
            step = dce / (alpha * dperp2 + np.float32(1e-12))
            np.clip(step, -2.0, 2.0, out=step)
            r = np.clip(r + step, self.r_min, self.r_max)
        r, resid = best_r, best_res
        c0, c1, c2, *_ = self._lookup(r)
        alpha = (z0 * c0 + z1 * c1 + z2 * c2) / (c0 * c0 + c1 * c1 + c2 * c2 + np.float32(1e-12))
        return r, alpha, resid

    def fit(self, slices: np.ndarray, dark: np.ndarray, ambient: np.ndarray | None = None,
            ambient_dark: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Depth (float32, 0 = none) and validity (bool) for raw slices (3, H, W) uint16."""
        shape = slices.shape[1:]
        raw = slices.reshape(3, -1)
        spread = raw.max(axis=0).astype(np.int32) - raw.min(axis=0)
        valid = spread >= VALID_MIN_SPREAD
        sel = np.flatnonzero(valid)
        z = raw[:, sel].astype(np.float32) - np.asarray(dark, dtype=np.float32)[:3, None]
        if ambient is not None:
            z -= (ambient.reshape(-1)[sel].astype(np.float32) - np.float32(ambient_dark))[None, :]
        r, alpha, _ = self.fit_points(z)
        good = alpha > 0
        depth = np.zeros(raw.shape[1], dtype=np.float32)
        depth[sel[good]] = r[good]
        valid[sel[~good]] = False
        return depth.reshape(shape), valid.reshape(shape)


def scipy_fit(profiles: Profiles, z: np.ndarray, r_min: float = 3.0, r_max: float = 150.0,
              r_start: np.ndarray | None = None) -> np.ndarray:
    """Reference: scipy Levenberg-Marquardt over (r, alpha) per pixel on the exact profiles, started
    from the best point of a 1 m grid (or ``r_start``). Slow: for tests and the benchmark."""
    from scipy.optimize import least_squares

    grid = np.arange(r_min, r_max + 0.5, 1.0)
    cg = profiles(grid)
    out = np.empty(z.shape[0])
    for k, zk in enumerate(np.asarray(z, dtype=np.float64)):
        if r_start is None:
            a = (cg @ zk) / np.maximum((cg * cg).sum(1), 1e-12)
            res = ((zk[None] - a[:, None] * cg) ** 2).sum(1) + np.where(a > 0, 0.0, 1e12)
            r0 = float(grid[np.argmin(res)])
        else:
            r0 = float(r_start[k])
        c0 = profiles(np.array(r0))
        a0 = float(zk @ c0 / max(c0 @ c0, 1e-12))
        sol = least_squares(lambda p, zk=zk: zk - p[1] * profiles(np.array(p[0])), [r0, a0], method="lm")
        out[k] = float(np.clip(sol.x[0], r_min, r_max))
    return out
