"""Physics-consistent decoding (``gatedepth infer --method fused``): the network's depth is the
prior, the three slices are the measurement, and each pixel gets its maximum a posteriori range.

On every pixel with laser signal (max - min over the slices >= 55 DN, least squares' test) it
minimises over range r and laser return alpha (NIR albedo times the sensor's albedo scale)

    J(r, alpha) = 1/2 (z - alpha C(r))^T Sigma^-1 (z - alpha C(r)) + rho(r - r_net)

* z: the slices minus their dark levels and, where an ambient exposure exists, minus it (above its
  own dark level); C(r) the calibrated profiles (least squares' 2 mm range table).
* Sigma: the Poisson-Gaussian noise of :mod:`gatedepth.noise` at each measured value. The ambient
  exposure's noise is subtracted from all three slices alike, so Sigma = diag(v) + v_amb 1 1^T,
  inverted in closed form (Sherman-Morrison). A saturated slice (at or above the sensor's saturation
  level) only says "at least that much" and gets no weight.
* Without an ambient exposure (the Gated2Depth dataset layout) the ambient light is still in the
  slices, the same level in each with the calibrated gates: it becomes a third unknown, an offset
  common to the slices, fitted with alpha (the same algebra with v_amb -> infinity), as least
  squares does then (its offset-free start table gives the first start).
* rho: a Student-t prior of width sigma_net around the network's depth
  (:class:`gatedepth.network_prior.PriorWidth`).

For fixed r the best alpha is closed form (projected out, clamped at 0). r follows Gauss-Newton
from two starts, least squares' global optimum (its start table) and the network's depth; the one
with the lower J wins, so a wrong network cannot keep a clear measurement in a side minimum, and an
ambiguous measurement takes the side the network points to. Pixels without laser signal, or whose
best fit needs a negative return, keep the network's depth exactly (as :class:`ModelDecoder` gives it:
inside the range prior of :mod:`gatedepth.range_prior` where there is no laser signal).

Beside the depth it reports the posterior standard deviation sigma (metres; Laplace approximation:
1 / sqrt of the curvature of J at the answer, with alpha projected out; widened where the three
slices disagree with the profiles beyond noise, e.g. mixed pixels at depth edges) and a
confidence in [0, 1]: the posterior probability that the true range lies within
``CONFIDENCE_TOLERANCE`` (5 %) of the answer, erf(0.05 r / (sqrt(2) sigma)). Pixels decided by
the network alone carry the prior's width. That width was measured on simulated frames, where the
network's median error is about the same on pixels with and without laser signal; on real frames
it is larger, so there the confidence of network-only pixels is optimistic.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import erf

from gatedepth.confidence_metrics import CONFIDENCE_TOLERANCE
from gatedepth.decoders import least_squares_for
from gatedepth.gates import GateConfig
from gatedepth.lsq import VALID_MIN_SPREAD, LeastSquares
from gatedepth.measurement import SensorModel, default_sensor
from gatedepth.model_runtime import REALTIME_MODEL, ModelDecoder
from gatedepth.network_prior import PriorWidth, depth_gradient
from gatedepth.noise import expected_variance
from gatedepth.profiles import profiles_for

CHI2_99_ONE_DOF = 6.635  # 99 % point of chi^2 with one degree of freedom (3 slices - r - alpha)
CHUNK = 32768  # lit pixels per work item at most: numpy's per-call cost stays small beside the work
ROW_BLOCK = 90  # rows per work item of the whole-frame phases


class FusedInputError(ValueError):
    """Input the fused decoder cannot use (non-finite values, wrong shapes); the message says which."""


_ERF_STEP = 1.0 / 1024.0
_ERF_TABLE = erf(np.arange(0.0, 4.0 + _ERF_STEP, _ERF_STEP)).astype(np.float32)  # erf(4) = 1 - 1.5e-8


def confidence_of(depth: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Posterior probability (Gaussian) that the truth is within CONFIDENCE_TOLERANCE of ``depth``:
    erf(tol r / (sqrt(2) sigma)), from a table (step 1/1024, error < 5e-4)."""
    x = np.float32(CONFIDENCE_TOLERANCE / math.sqrt(2.0) / _ERF_STEP) * depth
    x /= np.maximum(sigma, np.float32(1e-6))
    x += np.float32(0.5)
    np.clip(x, 0, _ERF_TABLE.size - 1, out=x)
    return np.take(_ERF_TABLE, x.astype(np.int32))


@dataclass
class FusedResult:
    depth: np.ndarray  # (H, W) float32 metres, every pixel answered
    sigma: np.ndarray  # (H, W) float32 posterior standard deviation, metres
    confidence: np.ndarray  # (H, W) float32 in [0, 1]
    measured: np.ndarray  # (H, W) bool: the slices took part (laser signal and a positive return)


@dataclass
class _Pixels:
    """One chunk of lit pixels: signals, inverse noise variances and the prior."""

    z: tuple[np.ndarray, np.ndarray, np.ndarray]
    u: tuple[np.ndarray, np.ndarray, np.ndarray]  # 1 / variance of each slice, 0 if saturated
    kappa: np.ndarray  # Sherman-Morrison term of the ambient noise (or unknown level) common to the slices
    mean: np.ndarray  # prior mean (network depth)
    nu_s2: np.ndarray  # dof * sigma_net^2
    dof_data: np.ndarray  # unsaturated slices - fitted linear parameters (the chi^2's degrees of freedom)


@dataclass
class _Eval:
    r: np.ndarray
    alpha: np.ndarray
    chi2: np.ndarray
    cost: np.ndarray
    step: np.ndarray
    curvature: np.ndarray


class _MapSolver:
    """Vectorised Gauss-Newton on J(r) with alpha projected out, over one chunk of pixels."""

    def __init__(self, lsq: LeastSquares, px: _Pixels, dof: float) -> None:
        self.lsq, self.px = lsq, px
        self.nu1 = np.float32(dof + 1.0)
        self.lo, self.hi = np.float32(lsq.r_min), np.float32(lsq.r_max)
        z0, z1, z2 = px.z
        u0, u1, u2 = px.u
        self.uz = (u0 * z0, u1 * z1, u2 * z2)
        self.sz = self.uz[0] + self.uz[1] + self.uz[2]
        self.zz = self.uz[0] * z0 + self.uz[1] * z1 + self.uz[2] * z2 - px.kappa * self.sz * self.sz

    def _fit_alpha(self, c: list[np.ndarray]) -> tuple[np.ndarray, ...]:
        """Inner products <x, y> = sum u x y - kappa (sum u x)(sum u y) = x^T Sigma^-1 y with C."""
        px = self.px
        u0, u1, u2 = px.u
        uz0, uz1, uz2 = self.uz
        uc0, uc1, uc2 = u0 * c[0], u1 * c[1], u2 * c[2]
        sc = uc0 + uc1 + uc2
        ks = px.kappa * sc
        cc = uc0 * c[0] + uc1 * c[1] + uc2 * c[2] - ks * sc + np.float32(1e-12)
        zc = uz0 * c[0] + uz1 * c[1] + uz2 * c[2] - ks * self.sz
        alpha = np.maximum(zc / cc, np.float32(0.0))
        chi2 = np.maximum(self.zz - alpha * zc, np.float32(0.0))
        return uc0, uc1, uc2, ks, cc, alpha, chi2

    def _prior_cost(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dev = r - self.px.mean
        return dev, np.float32(0.5) * self.nu1 * np.log1p(dev * dev / self.px.nu_s2)

    def cost(self, r: np.ndarray) -> np.ndarray:
        """J at ``r`` (alpha at its optimum)."""
        chi2 = self._fit_alpha(self.lsq.profile_lookup(r, 3))[-1]
        return np.float32(0.5) * chi2 + self._prior_cost(r)[1]

    def evaluate(self, r: np.ndarray) -> _Eval:
        """J, alpha, chi^2, the Gauss-Newton step and the curvature of J at ``r``."""
        px = self.px
        c = self.lsq.profile_lookup(r, 6)
        d0, d1, d2 = c[3], c[4], c[5]
        uc0, uc1, uc2, ks, cc, alpha, chi2 = self._fit_alpha(c)
        dev, prior_cost = self._prior_cost(r)
        u0, u1, u2 = px.u
        uz0, uz1, uz2 = self.uz
        sd = u0 * d0 + u1 * d1 + u2 * d2
        dz = uz0 * d0 + uz1 * d1 + uz2 * d2 - px.kappa * self.sz * sd
        dc = uc0 * d0 + uc1 * d1 + uc2 * d2 - ks * sd
        dd = u0 * d0 * d0 + u1 * d1 * d1 + u2 * d2 * d2 - px.kappa * sd * sd
        dperp2 = np.maximum(dd - dc * dc / cc, np.float32(0.0))
        prior_curv = self.nu1 / (px.nu_s2 + dev * dev)  # rho'(dev) / dev of the Student-t
        curvature = alpha * alpha * dperp2 + prior_curv
        # Gauss-Newton: dr = (alpha <dC, e> - rho'(dev)) / (alpha^2 |dC_perp|^2 + rho'(dev) / dev).
        step = (alpha * (dz - alpha * dc) - prior_curv * dev) / curvature
        return _Eval(r, alpha, chi2, np.float32(0.5) * chi2 + prior_cost, step, curvature)

    def descend(self, r: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray]:
        """(best range, its J) after ``iterations`` Gauss-Newton steps from ``r``. A step that does
        not lower J is not taken and is halved for the next try (where the profiles are flat a
        full step can wander off)."""
        r = np.clip(r, self.lo, self.hi)
        ev = self.evaluate(r)
        best_r, best_cost, step = r, ev.cost, ev.step
        for k in range(iterations):
            limit = np.float32(2.0) + np.float32(0.05) * best_r
            r = np.clip(best_r + np.clip(step, -limit, limit), self.lo, self.hi)
            last = k == iterations - 1
            if last:
                cost = self.cost(r)
            else:
                ev = self.evaluate(r)
                cost = ev.cost
            better = cost < best_cost
            best_r = np.where(better, r, best_r)
            best_cost = np.where(better, cost, best_cost)
            if not last:
                step = np.where(better, ev.step, np.float32(0.5) * step)
        return best_r, best_cost


@dataclass
class FusedSolver:
    """The per-pixel MAP fit for one set of profiles and one sensor, given any prior depth.
    ``iterations``: Gauss-Newton steps from least squares' optimum (one more from the prior's depth).
    """

    lsq: LeastSquares
    sensor: SensorModel
    prior: PriorWidth = PriorWidth()
    iterations: int = 1

    @property
    def _prior_only(self) -> float:
        """Posterior sigma / sigma_net without measurement: the Student-t's curvature at its mode is
        (nu + 1) / (nu sigma_net^2)."""
        return math.sqrt(self.prior.dof / (self.prior.dof + 1.0))

    def fuse(self, slices: np.ndarray, ambient: np.ndarray | None, prior_depth: np.ndarray,
             pool: ThreadPoolExecutor | None = None, workers: int = 1) -> FusedResult:
        """Fuse raw slices (3, H, W) and the ambient exposure (H, W) or None with a prior depth (H, W).

        Three phases, each split over ``pool`` (``workers`` threads): the prior's width and the
        laser test per block of rows; the MAP fit per chunk of lit pixels (as many chunks per
        worker); the confidence per block of rows.
        """
        slices, ambient, prior_depth = _checked(slices, ambient, prior_depth)
        run = pool.map if pool is not None else map
        h, w = prior_depth.shape
        prior = np.ascontiguousarray(prior_depth, dtype=np.float32)
        padded = np.pad(prior, 1, mode="edge")
        sigma_net = np.empty_like(prior)
        raw = slices.reshape(3, -1)
        blocks = [slice(r, min(r + ROW_BLOCK, h)) for r in range(0, h, ROW_BLOCK)]

        def prior_and_lit(rows: slice) -> np.ndarray:
            sigma_net[rows] = self.prior.sigma(prior[rows], depth_gradient(prior, rows, padded))
            part = slices[:, rows].reshape(3, -1)
            spread = part.max(axis=0).astype(np.int32)
            spread -= part.min(axis=0)
            return np.flatnonzero(spread >= VALID_MIN_SPREAD) + rows.start * w

        sel = np.concatenate(list(run(prior_and_lit, blocks)))
        depth = prior.reshape(-1).copy()
        sigma = sigma_net.reshape(-1) * np.float32(self._prior_only)
        measured = np.zeros(h * w, dtype=bool)
        amb = None if ambient is None else ambient.reshape(-1)
        n = -(-sel.size // CHUNK)
        chunks = np.array_split(sel, -(-n // workers) * workers) if sel.size else []
        fits = run(lambda idx: self._fit(raw, amb, prior.reshape(-1), sigma_net.reshape(-1), idx), chunks)
        for idx, (r, s, ok) in zip(chunks, fits, strict=True):
            good = idx[ok]
            depth[good] = r[ok]
            sigma[good] = s[ok]
            measured[good] = True
        depth = depth.reshape(h, w)
        sigma = sigma.reshape(h, w)
        confidence = np.empty_like(depth)

        def confidence_rows(rows: slice) -> None:
            confidence[rows] = confidence_of(depth[rows], sigma[rows])

        list(run(confidence_rows, blocks))
        return FusedResult(depth, sigma, confidence, measured.reshape(h, w))

    def _pixels(self, raw: np.ndarray, amb: np.ndarray | None, prior: np.ndarray, sigma_net: np.ndarray,
                idx: np.ndarray) -> _Pixels:
        s = self.sensor
        dark = s.dark().astype(np.float32)
        saturated_dn = float(s.saturation_dn)
        amb_dn = None
        if amb is not None:
            amb_dn = amb[idx].astype(np.float32) - dark[3]
            v_amb = expected_variance(amb_dn, s.gain, s.read_noise_dn).astype(np.float32)
        zs, us = [], []
        for k in range(3):
            rk = raw[k, idx]
            above = rk.astype(np.float32) - dark[k]
            u = 1.0 / expected_variance(above, s.gain, s.read_noise_dn).astype(np.float32)
            u[rk >= saturated_dn] = 0.0  # saturated: the value is only a lower bound
            zs.append(above - amb_dn if amb_dn is not None else above)
            us.append(u)
        used = (us[0] > 0).astype(np.float32) + (us[1] > 0) + (us[2] > 0)
        s_u = us[0] + us[1] + us[2]
        if amb is not None:
            kappa = v_amb / (1.0 + v_amb * s_u)
            dof = used - 2.0
        else:
            # No ambient exposure: the ambient level is a third unknown, an offset common to the
            # slices; fitting it is the limit v_amb -> inf of a noise common to them: kappa = 1/sum u.
            kappa = 1.0 / np.maximum(s_u, np.float32(1e-12))
            dof = used - 3.0
        mean = prior[idx]
        sn = sigma_net[idx]
        return _Pixels(z=(zs[0], zs[1], zs[2]), u=(us[0], us[1], us[2]), kappa=kappa.astype(np.float32),
                       mean=mean, nu_s2=np.float32(self.prior.dof) * sn * sn, dof_data=dof)

    def _fit(self, raw: np.ndarray, amb: np.ndarray | None, prior: np.ndarray, sigma_net: np.ndarray,
             idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(range, posterior sigma, measured) for the lit pixels ``idx``."""
        px = self._pixels(raw, amb, prior, sigma_net, idx)
        solver = _MapSolver(self.lsq, px, self.prior.dof)
        # The data's own optimum (least squares', or with the ambient level fitted) is one step from
        # the MAP of its basin; the network's depth may be farther from the MAP of its own, so that
        # descent gets one more step.
        start = self.lsq.initial_range(*px.z) if amb is not None else self.lsq.offset_free_range(*px.z)
        r_a, cost_a = solver.descend(start, self.iterations)
        r_b, cost_b = solver.descend(px.mean, self.iterations + 1)
        ev = solver.evaluate(np.where(cost_b < cost_a, r_b, r_a))
        sigma = 1.0 / np.sqrt(ev.curvature)
        # Slices that disagree with the profiles beyond noise (mixed pixels at edges, multipath):
        # past chi^2's 99 % point for one degree of freedom (with none, any misfit is one) the fit
        # is not trusted to its curvature; widen by sqrt(chi^2 / that).
        inflate = np.where(px.dof_data >= 0, ev.chi2 * np.float32(1.0 / CHI2_99_ONE_DOF), 1.0)
        sigma *= np.sqrt(np.maximum(inflate, 1.0))
        # ... but a measurement never leaves the answer less certain than the network alone.
        np.minimum(sigma, np.sqrt(px.nu_s2 / self.prior.dof) * np.float32(self._prior_only), out=sigma)
        return ev.r, sigma.astype(np.float32), ev.alpha > 0


def _finite(name: str, a: np.ndarray) -> None:
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise FusedInputError(f"{name}: numeric values expected, got dtype {a.dtype}")
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise FusedInputError(f"{name}: {int(np.count_nonzero(~np.isfinite(a)))} non-finite value(s) "
                              "(NaN or inf)")


def check_frames(slices: np.ndarray, ambient: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Slices (3, H, W) and ambient exposure (H, W) or None, numeric and finite."""
    slices = np.asarray(slices)
    if slices.ndim != 3 or slices.shape[0] != 3:
        raise FusedInputError(f"slices must be (3, H, W), got {slices.shape}")
    _finite("slices", slices)
    if ambient is None:
        return slices, None
    ambient = np.asarray(ambient)
    if ambient.shape != slices.shape[1:]:
        raise FusedInputError(f"ambient exposure {ambient.shape} does not match the slices "
                              f"{slices.shape[1:]}")
    _finite("ambient exposure", ambient)
    return slices, ambient


def _checked(slices: np.ndarray, ambient: np.ndarray | None,
             prior_depth: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    slices, ambient = check_frames(slices, ambient)
    prior_depth = np.asarray(prior_depth)
    if prior_depth.shape != slices.shape[1:]:
        raise FusedInputError(f"prior depth {prior_depth.shape} does not match the slices {slices.shape[1:]}")
    _finite("prior depth", prior_depth)
    if (prior_depth <= 0).any():
        raise FusedInputError(f"prior depth: {int((prior_depth <= 0).sum())} value(s) <= 0 m")
    return slices, ambient, prior_depth


class FusedDecoder:
    """The INT8 network's depth refined by the slices' likelihood (``--method fused``).

    ``threads`` is shared: onnxruntime's intra-op threads for the network, then as many workers
    for the per-pixel fit (0 = all cores). Its network runs without the depth refinement
    (:mod:`gatedepth.depth_refine`): its frame budget has no room for it (the refinement's two
    passes cost about two thirds of the network's time). Bound to the network's gates like
    :class:`ModelDecoder` (:class:`gatedepth.decoders.DecoderChooser` falls back to least squares
    for other gates).
    """

    name = "fused"

    def __init__(self, model_path: Path | None = None, threads: int = 0, sensor: SensorModel | None = None,
                 prior: PriorWidth | None = None, iterations: int = 1,
                 model: ModelDecoder | None = None) -> None:
        self.model = model if model is not None else ModelDecoder(
            model_path if model_path is not None else REALTIME_MODEL, threads=threads, spin=False,
            refine=None)
        self.sensor = sensor if sensor is not None else default_sensor()
        self.prior = prior if prior is not None else PriorWidth()
        self.iterations = iterations
        self.threads = threads if threads > 0 else (os.cpu_count() or 1)
        self.pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None

    def matches(self, gates: GateConfig) -> bool:
        return self.model.matches(gates)

    def solver(self, gates: GateConfig) -> FusedSolver:
        return FusedSolver(least_squares_for(profiles_for(gates)), self.sensor, self.prior, self.iterations)

    def network_depth(self, slices: np.ndarray, ambient: np.ndarray | None, gates: GateConfig) -> np.ndarray:
        """The network's depth; a network answer that is not finite is an error, not a hole."""
        depth, valid = self.model.decode(slices, ambient, gates)
        if not valid.all():
            raise FusedInputError(f"network output: {int((~valid).sum())} non-finite value(s)")
        return depth

    def decode_full(self, slices: np.ndarray, ambient: np.ndarray | None, gates: GateConfig) -> FusedResult:
        slices, ambient = check_frames(slices, ambient)
        prior = self.network_depth(slices, ambient, gates)
        return self.solver(gates).fuse(slices, ambient, prior, self.pool, self.threads)

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None,
               gates: GateConfig) -> tuple[np.ndarray, np.ndarray]:
        res = self.decode_full(slices, ambient, gates)
        return res.depth, np.ones(res.depth.shape, dtype=bool)
