"""Poisson-Gaussian sensor noise (Foi et al. 2008): var(z) = gain * (E[z] - dark) + read_noise^2 + 1/12.

``gain`` is DN per photo-electron (the Poisson part scales with the signal), ``read_noise`` the
Gaussian part in DN, 1/12 DN^2 the 10-bit quantisation. :func:`estimate_poisson_gaussian` measures
both from one real image the way Foi et al. do: local mean vs local variance of a high-pass residual
over small blocks, keeping smooth blocks, then a line fit of variance against mean.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

QUANT_VAR = 1.0 / 12.0
BLOCK = 8


def expected_variance(signal_dn: np.ndarray, gain: float, read_noise_dn: float) -> np.ndarray:
    """Variance in DN^2 of a pixel whose noiseless value is ``signal_dn`` above the dark level."""
    return gain * np.maximum(signal_dn, 0.0) + read_noise_dn**2 + QUANT_VAR


def block_statistics(image: np.ndarray, block: int = BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """Per block: mean, and noise variance from the diagonal second difference (blind to planes)."""
    x = image.astype(np.float64)
    # h = (x00 - x01 - x10 + x11) / 2 has variance sigma^2 for white noise and cancels linear gradients.
    h = (x[:-1, :-1] - x[:-1, 1:] - x[1:, :-1] + x[1:, 1:]) / 2.0
    hh, ww = (h.shape[0] // block) * block, (h.shape[1] // block) * block
    hb = h[:hh, :ww].reshape(hh // block, block, ww // block, block)
    xb = x[:hh, :ww].reshape(hh // block, block, ww // block, block)
    valid = ((xb > 0) & (xb < 1023)).all(axis=(1, 3))  # no rectification border, no saturation
    means = xb.mean(axis=(1, 3))[valid]
    variances = (hb**2).mean(axis=(1, 3))[valid]
    return means, variances


def quartile_bias() -> float:
    """Lower quartile / true variance of the block statistic, measured on simulated white noise."""
    rng = np.random.default_rng(0)
    _, vn = block_statistics(np.round(rng.normal(500.0, 4.0, (400, 400))))
    return float(np.percentile(vn, 25) / (16.0 + QUANT_VAR))


def estimate_poisson_gaussian(images: list[np.ndarray], dark_levels: list[float],
                              bins: int = 24) -> dict[str, float]:
    """Fit var = gain * (mean - dark) + read^2 + 1/12 over blocks of all ``images``.

    In each signal bin the lower quartile of block variances is taken (textured blocks only ever add
    variance), corrected by the quartile/mean ratio of the block statistic measured on pure noise.
    """
    sig, var = [], []
    for img, dark in zip(images, dark_levels, strict=True):
        m, v = block_statistics(img)
        sig.append(m - dark)
        var.append(v)
    s, v = np.concatenate(sig), np.concatenate(var)
    keep = (s > 0) & (s < 200)  # above ~200 DN smooth blocks are too rare: texture dominates
    s, v = s[keep], v[keep]
    q_bias = quartile_bias()
    edges = np.unique(np.percentile(s, np.linspace(0, 100, bins + 1)))
    xs, ys, ws = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (s >= lo) & (s < hi)
        if sel.sum() < 200:
            continue
        xs.append(s[sel].mean())
        ys.append(np.percentile(v[sel], 25) / q_bias)
        ws.append(np.sqrt(sel.sum()) / ys[-1])  # the spread of a variance estimate grows with it
    xs_a, ys_a, ws_a = np.array(xs), np.array(ys), np.array(ws)
    A = np.stack([xs_a, np.ones_like(xs_a)], axis=1) * ws_a[:, None]
    (gain, intercept), *_ = np.linalg.lstsq(A, ys_a * ws_a, rcond=None)
    read = float(np.sqrt(max(intercept - QUANT_VAR, 0.0)))
    return {"gain_dn_per_electron": float(gain), "read_noise_dn": read,
            "fit_points": int(len(xs_a)), "blocks": int(len(s))}


def estimate_from_real_frame(frame_dir: Path, dark_levels: list[float]) -> dict[str, float]:
    """Noise parameters of the real camera from the three slices of one Gated2Depth-layout frame."""
    images = []
    for i in range(3):
        files = sorted((Path(frame_dir) / f"gated{i}_10bit").glob("*.png"))
        if not files:
            raise FileNotFoundError(f"{frame_dir}/gated{i}_10bit: no PNG")
        img = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{files[0]}: unreadable image")
        images.append(img)
    out = estimate_poisson_gaussian(images, dark_levels[:3])
    out["method"] = ("Foi et al. 2008: 8x8 blocks, diagonal second difference, lower-quartile variance per "
                     "signal bin, weighted line fit var = gain*(mean-dark) + read^2 + 1/12")
    return out
