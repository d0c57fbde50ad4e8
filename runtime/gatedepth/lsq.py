"""Per-pixel least squares (the Gated2Depth paper's baseline): min over r, alpha of
||z - alpha * C(r)||^2, with z the three slices minus dark level and ambient.

For fixed r the best alpha is closed form, alpha = z.C / C.C, so the fit depends only on the
direction of z: the slices normalised by their sum leave two numbers (u, v) per pixel. Two
precomputed tables answer most of the work:

* a fine 2-D table of the optimal range over (u, v), interpolated bilinearly per pixel. It is built
  once per set of profiles by a global search over a range grid on a coarse (u, v) table, then
  refined by Gauss-Newton at every node;
* a fine 1-D range table of C(r) and dC/dr for the per-pixel polish: one (by default) vectorised
  Gauss-Newton step on r with alpha projected out (variable projection), kept only where it lowers
  the residual, which lands on the optimum a Levenberg-Marquardt fit reaches.

Without an ambient exposure (the Gated2Depth dataset layout) the ambient light is still in the
slices, the same level in each with the calibrated gates. ``fit(..., ambient=None)`` then fits it as
a third unknown, an offset common to the slices (``ambient_offset=False`` assumes it is zero, the
paper's baseline): with the offset and alpha projected out only the direction of z in the plane
orthogonal to (1, 1, 1) is left, an angle, answered by a 1-D start table and the same Gauss-Newton
polish on the centred profiles. Three slices, three unknowns: the fit is exact, so it cannot
reject a pixel by its residual; on the real day frame it removes the ambient's bias (least squares
read 30-50 m as 0.7x the lidar distance with the ambient assumed zero).

Non-illuminated pixels (max - min over the slices < 55), pixels whose best fit needs a negative
albedo and, given the sensor's saturation level, saturated pixels (a slice or the ambient exposure
at or above it: the clipped value biases the ratio the range comes from; on the simulated test split
least squares scored delta1 46 % by day and 91 % by night on them, against 99 % elsewhere) are
marked invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from gatedepth.profiles import Profiles

VALID_MIN_SPREAD = 55  # DN: max - min over the three slices below this = not illuminated
UV_LO, UV_HI = -0.25, 1.25  # table domain of z_i / sum(z); noise can push a pixel slightly outside [0, 1]


@dataclass
class LsqTables:
    """Range table (C and dC/dr on a fine uniform grid) and the 2-D start tables over (u, v)."""

    r_min: float
    r_max: float
    step_m: float
    cols: list[np.ndarray]  # 6 x (n,) float32: C_0..2, dC_0..2/dr at r_min + k * step
    coarse: np.ndarray  # (m, m) float32 global-search range at cell centres
    fine: np.ndarray  # (n + 1, n + 1) float32 optimal range at nodes, for bilinear lookup


def _coarse_search(profiles: Profiles, r_min: float, r_max: float, size: int,
                   search_step_m: float) -> np.ndarray:
    """For the unit direction of each cell centre, the grid range whose profile direction has the
    largest cosine with it (= the least residual once alpha >= 0 is chosen optimally)."""
    rs = np.arange(r_min, r_max + search_step_m / 2, search_step_m)
    cs = profiles(rs)
    norm = np.linalg.norm(cs, axis=1)
    ok = norm > 1e-9
    rs, chat = rs[ok], cs[ok] / norm[ok, None]
    centres = UV_LO + (np.arange(size) + 0.5) * (UV_HI - UV_LO) / size
    u, v = np.meshgrid(centres, centres, indexing="ij")
    d = np.stack([u, v, 1.0 - u - v], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    best = np.empty(d.shape[0], dtype=np.float32)
    for s in range(0, d.shape[0], 8192):
        best[s:s + 8192] = rs[np.argmax(d[s:s + 8192] @ chat.T, axis=1)]
    return best.reshape(size, size)


def build_tables(profiles: Profiles, r_min: float = 3.0, r_max: float = 150.0, step_m: float = 0.002,
                 coarse_size: int = 256, fine_size: int = 1024, search_step_m: float = 0.25) -> LsqTables:
    r = np.arange(r_min, r_max + step_m / 2, step_m)
    c = profiles(r)
    dc = np.gradient(c, step_m, axis=0)
    cols = [np.ascontiguousarray(a, dtype=np.float32) for a in (*c.T, *dc.T)]
    coarse = _coarse_search(profiles, r_min, r_max, coarse_size, search_step_m)
    tables = LsqTables(r_min, r_max, step_m, cols, coarse, np.zeros((2, 2), np.float32))
    # Fine table: every node direction fitted from the coarse start with a few Gauss-Newton steps.
    nodes = (UV_LO + np.arange(fine_size + 1) * (UV_HI - UV_LO) / fine_size).astype(np.float32)
    u, v = np.meshgrid(nodes, nodes, indexing="ij")
    d = np.stack([u.ravel(), v.ravel(), (1 - u - v).ravel()]).astype(np.float32)
    solver = _Solver(tables, r_min, r_max)
    r_nodes = solver.refine(d[0], d[1], d[2], solver.coarse_start(d[0], d[1], d[2]), iterations=4)[0]
    tables.fine = r_nodes.reshape(fine_size + 1, fine_size + 1)
    return tables


@dataclass
class _Solver:
    tables: LsqTables
    r_min: float
    r_max: float

    def lookup(self, r: np.ndarray, k: int = 6) -> list[np.ndarray]:
        """[C_0, C_1, C_2, dC_0, dC_1, dC_2][:k] at ``r`` (nearest entry of the 2 mm range table)."""
        t = self.tables
        idx = ((r - np.float32(t.r_min)) * np.float32(1.0 / t.step_m) + np.float32(0.5)).astype(np.int32)
        np.clip(idx, 0, t.cols[0].shape[0] - 1, out=idx)
        return [np.take(t.cols[j], idx) for j in range(k)]

    @staticmethod
    def _uv(z0: np.ndarray, z1: np.ndarray, z2: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) in table units: z0 / S and z1 / S mapped to [0, n] over the table domain."""
        s = z0 + z1 + z2
        s[np.abs(s) < 1e-6] = 1e-6
        inv = np.float32(n / (UV_HI - UV_LO)) / s
        off = np.float32(-UV_LO * n / (UV_HI - UV_LO))
        return z0 * inv + off, z1 * inv + off

    def coarse_start(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        n = self.tables.coarse.shape[0]
        fu, fv = self._uv(z0, z1, z2, n)
        iu = np.clip(fu, 0, n - 1).astype(np.int32)
        iv = np.clip(fv, 0, n - 1).astype(np.int32)
        return np.take(self.tables.coarse.reshape(-1), iu * n + iv)

    def fine_start(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of the fine table of optimal ranges."""
        n = self.tables.fine.shape[0] - 1
        fu, fv = self._uv(z0, z1, z2, n)
        np.clip(fu, 0, n - 1e-3, out=fu)
        np.clip(fv, 0, n - 1e-3, out=fv)
        iu = fu.astype(np.int32)
        iv = fv.astype(np.int32)
        fu -= iu
        fv -= iv
        k = iu * (n + 1) + iv
        f = self.tables.fine.reshape(-1)
        top = np.take(f, k)
        top += fv * (np.take(f, k + 1) - top)
        k += n + 1
        bottom = np.take(f, k)
        bottom += fv * (np.take(f, k + 1) - bottom)
        top += fu * (bottom - top)
        return top

    def refine(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray, r: np.ndarray,
               iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(range, alpha, residual norm^2) after Gauss-Newton steps from ``r``; z_i (N,) float32."""
        zz = z0 * z0 + z1 * z1 + z2 * z2
        best_r = best_res = best_alpha = None
        for it in range(iterations + 1):
            c0, c1, c2, *d = self.lookup(r, 6 if it < iterations else 3)
            cc = c0 * c0 + c1 * c1 + c2 * c2 + np.float32(1e-12)
            zc = z0 * c0 + z1 * c1 + z2 * c2
            alpha = zc / cc
            res = zz - alpha * zc
            # Keep the best range seen: where the profiles are flat (e.g. only one slice lit) a
            # Gauss-Newton step can wander off and must not make the fit worse than its start.
            if best_r is None:
                best_r, best_res, best_alpha = r, res, alpha
            else:
                better = res < best_res
                best_r = np.where(better, r, best_r)
                best_res = np.where(better, res, best_res)
                best_alpha = np.where(better, alpha, best_alpha)
            if it == iterations:
                break
            d0, d1, d2 = d
            # Gauss-Newton on r with alpha projected out, e = z - alpha C:
            # dr = (dC . e) / (alpha |dC_perp|^2), |dC_perp|^2 = |dC|^2 - (dC . C)^2 / |C|^2.
            dce = d0 * z0 + d1 * z1 + d2 * z2
            dcc = d0 * c0 + d1 * c1 + d2 * c2
            dce -= alpha * dcc
            dperp2 = d0 * d0 + d1 * d1 + d2 * d2 - dcc * dcc / cc
            step = dce / (alpha * dperp2 + np.float32(1e-12))
            np.clip(step, -2.0, 2.0, out=step)
            r = np.clip(r + step, self.r_min, self.r_max)
        return best_r, best_alpha, best_res


class OffsetFreeStart:
    """Start ranges when the ambient level is a free offset: only the direction of z in the plane
    orthogonal to (1, 1, 1) is left, an angle. For each of ``bins`` angles, the range whose profile
    direction is closest (largest cosine; the smallest such range where several tie, as beyond the
    last gate), from least squares' range table."""

    def __init__(self, tables: LsqTables, bins: int = 4096, step_m: float = 0.05) -> None:
        k = max(1, round(step_m / tables.step_m))
        c = np.stack([tables.cols[i][::k] for i in range(3)]).astype(np.float64)
        ranges = (tables.r_min + tables.step_m * k * np.arange(c.shape[1])).astype(np.float32)
        x, y = plane_coordinates(c[0], c[1], c[2])
        ok = np.hypot(x, y) > 1e-9
        angle = np.arctan2(y[ok], x[ok])
        centres = -np.pi + (np.arange(bins) + 0.5) * (2 * np.pi / bins)
        ranges = ranges[ok]
        self.table = np.empty(bins, dtype=np.float32)
        for b in range(0, bins, 256):
            cosine = np.cos(centres[b:b + 256, None] - angle[None, :])  # (256, ranges)
            best = np.argmax(cosine >= cosine.max(axis=1, keepdims=True) - 1e-9, axis=1)  # first = nearest
            self.table[b:b + 256] = ranges[best]
        self.bins = bins

    def __call__(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        x, y = plane_coordinates(z0, z1, z2)
        k = (np.arctan2(y, x) + np.float32(np.pi)) * np.float32(self.bins / (2 * np.pi))
        return np.take(self.table, np.clip(k.astype(np.int32), 0, self.bins - 1))


def plane_coordinates(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of (a, b, c) in the plane orthogonal to (1, 1, 1): a common offset drops out."""
    return (a - b) * np.float32(1 / math.sqrt(2)), (a + b - 2 * c) * np.float32(1 / math.sqrt(6))


@dataclass
class LeastSquares:
    """Fast per-pixel fit for one set of profiles (build once: the tables take about a second)."""

    profiles: Profiles
    r_min: float = 3.0
    r_max: float = 150.0
    iterations: int = 1
    tables: LsqTables = field(init=False)

    def __post_init__(self) -> None:
        self.tables = build_tables(self.profiles, self.r_min, self.r_max)
        self._solver = _Solver(self.tables, self.r_min, self.r_max)
        self._offset: tuple[OffsetFreeStart, _Solver] | None = None

    def initial_range(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        return self._solver.fine_start(z0, z1, z2)

    def _offset_free(self) -> tuple[OffsetFreeStart, _Solver]:
        """Start table and solver on the centred profiles (built on first use, about 0.1 s)."""
        if self._offset is None:
            cols = list(self.tables.cols)
            for base in (0, 3):  # C and dC/dr minus their mean over the slices
                mean = (cols[base] + cols[base + 1] + cols[base + 2]) / np.float32(3.0)
                for k in range(base, base + 3):
                    cols[k] = cols[k] - mean
            centred = replace(self.tables, cols=cols)
            self._offset = (OffsetFreeStart(self.tables), _Solver(centred, self.r_min, self.r_max))
        return self._offset

    def offset_free_range(self, z0: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> np.ndarray:
        """Start range with an unknown offset common to the three slices (see the module text)."""
        return self._offset_free()[0](z0, z1, z2)

    def fit_points_offset_free(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(range, alpha, offset, residual norm^2) for ``z`` (3, N) float32 signals above dark,
        with the ambient level a free offset common to the slices."""
        z = np.asarray(z, dtype=np.float32)
        start, solver = self._offset_free()
        mean = (z[0] + z[1] + z[2]) / np.float32(3.0)
        zc = [np.ascontiguousarray(z[k] - mean) for k in range(3)]
        r, alpha, res = solver.refine(*zc, start(*zc), self.iterations)
        c = self._solver.lookup(r, 3)
        offset = mean - alpha * (c[0] + c[1] + c[2]) / np.float32(3.0)
        return r, alpha, offset, res

    def profile_lookup(self, r: np.ndarray, k: int = 6) -> list[np.ndarray]:
        """[C_0, C_1, C_2, dC_0/dr, dC_1/dr, dC_2/dr][:k] at ranges ``r`` (float32) from the 2 mm table."""
        return self._solver.lookup(r, k)

    def fit_points(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(range, alpha, residual norm^2) for ``z`` (3, N) float32 signals above dark and ambient."""
        z = np.asarray(z, dtype=np.float32)
        z0, z1, z2 = (np.ascontiguousarray(z[k]) for k in range(3))
        return self._fit_rows(z0, z1, z2)

    def _fit_rows(self, z0: np.ndarray, z1: np.ndarray,
                  z2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self._solver.fine_start(z0, z1, z2)
        return self._solver.refine(z0, z1, z2, r, self.iterations)

    def fit(self, slices: np.ndarray, dark: np.ndarray, ambient: np.ndarray | None = None,
            ambient_dark: float = 0.0, ambient_offset: bool = True,
            saturation_dn: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Depth (float32, 0 = none) and validity (bool) for raw slices (3, H, W) uint16.

        Without ``ambient`` the ambient level is fitted as a common offset, unless
        ``ambient_offset`` is False (then it is taken as zero). With ``saturation_dn``, a pixel with
        a slice or the ambient exposure at or above it is saturated and left unanswered."""
        shape = slices.shape[1:]
        raw = slices.reshape(3, -1)
        top = raw.max(axis=0)
        spread = top.astype(np.int32) - raw.min(axis=0)
        valid = spread >= VALID_MIN_SPREAD
        if saturation_dn is not None:
            valid &= top < saturation_dn
            if ambient is not None:
                valid &= ambient.reshape(-1) < saturation_dn
        sel = np.flatnonzero(valid)
        offset = np.asarray(dark, dtype=np.float32)[:3]
        amb = None
        if ambient is not None:
            amb = ambient.reshape(-1)[sel].astype(np.float32) - np.float32(ambient_dark)
        rows = []
        for k in range(3):
            zk = raw[k, sel].astype(np.float32)
            zk -= offset[k]
            if amb is not None:
                zk -= amb
            rows.append(zk)
        if amb is None and ambient_offset:
            r, alpha, _, _ = self.fit_points_offset_free(np.stack(rows))
        else:
            r, alpha, _ = self._fit_rows(*rows)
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
