"""Fog: two-way attenuation of the laser return and near-range backscatter into the gates."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

BACKSCATTER_GAIN = 0.5  # share of the extinction that scatters back towards the camera (phase)


def fog_attenuation(range_m: np.ndarray, extinction: float) -> np.ndarray:
    """Two-way Beer-Lambert transmission exp(-2 beta r) (1 where range is 0 / no return)."""
    return np.exp(-2.0 * extinction * range_m).astype(np.float32)


def backscatter_table(profiles: Callable[[np.ndarray], np.ndarray], extinction: float,
                      r_max: float = 200.0, step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative backscatter B_i(R) = int_0^R k beta C_i(r) exp(-2 beta r) dr in DN per unit albedo.

    Each fog layer [r, r+dr] returns like a target of albedo k*beta*dr at range r, so a pixel whose
    ray ends at range R (or at r_max for the sky) collects B_i(R). Returns (r grid, (N, 3) table)."""
    r = np.arange(0.0, r_max + step, step)
    rc = np.clip(r, 1.5, None)  # profiles are only defined away from the camera; gates are closed there
    c = np.clip(profiles(rc), 0.0, None) * np.exp(-2.0 * extinction * r)[:, None]
    dens = BACKSCATTER_GAIN * extinction * c
    cum = np.concatenate([np.zeros((1, c.shape[1])), np.cumsum(0.5 * (dens[1:] + dens[:-1]) * step, axis=0)])
    return r, cum


def backscatter(range_m: np.ndarray, profiles: Callable[[np.ndarray], np.ndarray], extinction: float,
                r_max: float = 200.0) -> np.ndarray:
    """(3, H, W) backscatter DN per slice for rays ending at range_m (0 = no return: r_max)."""
    r, cum = backscatter_table(profiles, extinction, r_max)
    rr = np.where(range_m > 0, np.minimum(range_m, r_max), r_max)
    return np.stack([np.interp(rr, r, cum[:, i]).astype(np.float32) for i in range(cum.shape[1])])
