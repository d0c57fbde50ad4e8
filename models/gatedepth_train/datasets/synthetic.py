"""A tiny synthetic Gated2Depth-layout dataset (tests and smoke runs; the real data is the simulator's).

Each frame: a road-like depth ramp plus a few fronto-parallel boxes, random albedo patches and
ambient, rendered through the calibrated profiles and the sensor noise model of ``gatedepth``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gatedepth.dataset import DatasetWriter
from gatedepth.gates import default_gates
from gatedepth.measurement import default_sensor, render_exposures
from gatedepth.profiles import profiles_for


def synthetic_frame(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth metres (H,W), albedo (H,W))."""
    rows = np.arange(h, dtype=np.float64)[:, None]
    horizon = h * rng.uniform(0.3, 0.45)
    depth = np.where(rows > horizon, np.clip(8.0 * h / np.maximum(rows - horizon, 1.0), 3.0, 140.0),
                     rng.uniform(60, 140))
    depth = np.broadcast_to(depth, (h, w)).copy()
    albedo = np.full((h, w), rng.uniform(0.1, 0.4))
    for _ in range(int(rng.integers(2, 6))):
        y0, x0 = int(rng.integers(0, h * 3 // 4)), int(rng.integers(0, w - 4))
        bh, bw = int(rng.integers(h // 8, h // 2)), int(rng.integers(w // 10, w // 3))
        depth[y0:y0 + bh, x0:x0 + bw] = rng.uniform(5, 90)
        albedo[y0:y0 + bh, x0:x0 + bw] = rng.uniform(0.05, 0.9)
    return depth, albedo


def write_synthetic_dataset(root: Path, frames: int = 6, h: int = 64, w: int = 128, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    profiles, sensor = profiles_for(default_gates()), default_sensor()
    writer = DatasetWriter(Path(root))
    ids = []
    for k in range(frames):
        depth, albedo = synthetic_frame(rng, h, w)
        ambient = rng.uniform(0, 40) * np.ones((h, w))
        exposures = render_exposures(depth, albedo, ambient, profiles, sensor, rng)
        lidar = np.zeros_like(depth)
        lidar[:: max(2, h // 16)] = depth[:: max(2, h // 16)]
        fid = f"syn_{k:04d}"
        writer.write_sample(fid, exposures, dense_depth=depth.astype(np.float32),
                            lidar_depth=lidar.astype(np.float32))
        ids.append(fid)
    n_val = max(1, frames // 4)
    writer.write_splits({"train_day": ids[:-n_val], "train_night": ids[:-n_val], "val_day": ids[-n_val:],
                         "val_night": ids[-n_val:], "test_day": ids[-n_val:], "test_night": ids[-n_val:]})
    return Path(root)
