"""The measurement model of one frame set:

    z_i = clip(round(dark_i + gain * Poisson((s * albedo * C_i(r) * T + backscatter_i + ambient_i) / gain)
                     + N(0, read_noise^2)), 0, 1023)

for the gated slices i = 0..2 (s = the released model's 2x albedo scale, T the two-way atmospheric
transmission), and the same without the laser term for the ambient exposure (index 3).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatedepth.profiles import CALIBRATION_PATH, Profiles, tabulate

NUM_EXPOSURES = 4
AMBIENT = 3


@dataclass
class SensorModel:
    """10-bit gated CMOS sensor. ``gain`` is DN per photo-electron (scales the Poisson part)."""

    dark_levels: tuple[float, float, float, float] = (87.0, 70.0, 87.0, 87.0)  # slices 0..2, ambient
    gain: float = 0.058
    read_noise_dn: float = 0.2
    albedo_scale: float = 2.0  # the released model: slice = 2 * albedo * C(r) + dark
    full_scale: int = 1023
    # At or above this a pixel is saturated. The real frames' saturated pixels pile up at about
    # 1015 DN (each pixel's full well differs), not at the 10-bit full scale: of the night frame's
    # slice values at or above 1000 DN, 97.5 % are below 1023.
    saturation_dn: int = 1000

    def dark(self) -> np.ndarray:
        return np.asarray(self.dark_levels, dtype=np.float64)


def default_sensor(path: Path = CALIBRATION_PATH) -> SensorModel:
    """Dark levels of the calibration and noise parameters estimated from the real frame
    (see :mod:`gatedepth.noise`); the ambient exposure is assumed to share slice 0's dark level."""
    with open(path) as f:
        cal = json.load(f)
    dark = [float(d) for d in cal["dark_levels"]]
    return SensorModel(dark_levels=(dark[0], dark[1], dark[2], dark[0]),
                       gain=float(cal["sensor"]["gain_dn_per_electron"]),
                       read_noise_dn=float(cal["sensor"]["read_noise_dn"]))


_TABLES: dict[str, tuple[np.ndarray, np.ndarray]] = {}
_TABLE_STEP_M = 0.005
_TABLE_MAX_M = 250.0
_TABLE_CACHE_SIZE = 16


def profile_values(profiles: Profiles, depth: np.ndarray) -> np.ndarray:
    """C(depth) as (3, H, W) from a cached 5 mm table (exact to << 1 DN); no return -> 0."""
    key = profiles.calibration_id
    if key not in _TABLES:
        if len(_TABLES) >= _TABLE_CACHE_SIZE:  # gate changes over CAN: keep the most recent few
            _TABLES.pop(next(iter(_TABLES)))
        _TABLES[key] = tabulate(profiles, _TABLE_MAX_M, _TABLE_STEP_M)
    r, table = _TABLES[key]
    d = np.asarray(depth, dtype=np.float64)
    hit = np.isfinite(d) & (d > 0)
    dd = np.where(hit, d, 0.0)
    out = np.stack([np.interp(dd, r, table[:, i], right=0.0) for i in range(3)])
    out[:, ~hit] = 0.0
    return out


def _per_exposure(x: np.ndarray | float | None, n: int, shape: tuple[int, int], name: str) -> np.ndarray:
    if x is None:
        return np.zeros((n,) + shape)
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0 or a.shape == shape:
        return np.broadcast_to(a, (n,) + shape)
    if a.shape == (n,) + shape:
        return a
    raise ValueError(f"{name}: expected shape {shape} or {(n,) + shape}, got {a.shape}")


def expected_exposures(depth: np.ndarray, albedo: np.ndarray, ambient: np.ndarray | float,
                       profiles: Profiles, sensor: SensorModel, attenuation: np.ndarray | None = None,
                       backscatter: np.ndarray | None = None) -> np.ndarray:
    """Noiseless, unquantised, unclipped mean signal above dark in DN, (4, H, W) float64."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth.shape}")
    shape = depth.shape
    alb = np.broadcast_to(np.asarray(albedo, dtype=np.float64), shape)
    laser = profile_values(profiles, depth) * (sensor.albedo_scale * alb)
    if attenuation is not None:
        laser = laser * np.broadcast_to(np.asarray(attenuation, dtype=np.float64), shape)
    laser = laser + _per_exposure(backscatter, 3, shape, "backscatter")
    mean = _per_exposure(ambient, NUM_EXPOSURES, shape, "ambient").copy()
    mean[:3] += laser
    return mean


def render_exposures(depth: np.ndarray, albedo: np.ndarray, ambient: np.ndarray | float, profiles: Profiles,
                     sensor: SensorModel, rng: np.random.Generator | None,
                     attenuation: np.ndarray | None = None,
                     backscatter: np.ndarray | None = None) -> np.ndarray:
    """Slices 0..2 then the ambient exposure as uint16 (4, H, W) 10-bit values.

    ``depth`` in metres (0 or inf: no return, e.g. sky); ``albedo`` NIR albedo in [0, 1];
    ``ambient`` DN above dark, (H, W) for every exposure alike or (4, H, W); ``attenuation`` the two-way
    transmission (fog) multiplying the laser return; ``backscatter`` DN added to the gated slices,
    (H, W) or (3, H, W). ``rng`` None renders the noiseless mean (still quantised and saturated).
    """
    mean = np.clip(expected_exposures(depth, albedo, ambient, profiles, sensor, attenuation, backscatter),
                   0.0, None)
    if rng is not None:
        electrons = rng.poisson(mean / sensor.gain)
        value = electrons * sensor.gain + rng.normal(0.0, sensor.read_noise_dn, mean.shape)
    else:
        value = mean
    value = value + sensor.dark()[:, None, None]
    return np.clip(np.rint(value), 0, sensor.full_scale).astype(np.uint16)
