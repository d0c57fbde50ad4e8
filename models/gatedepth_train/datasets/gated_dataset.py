"""Gated2Depth / Gated2Gated dataset layout on disk, as training samples.

Read through :class:`gatedepth.dataset.Dataset`: slices, the optional ambient exposure
(``gated_passive_10bit``), dense ``depth_compressed`` (simulated) or sparse
``depth_hdl64_gated_compressed`` (lidar-like), splits. Frames without labels use target "none".

Augmentations on top of the simulator's own randomisation, all of the kind a real camera shows:
random crops, horizontal flips, signal gain jitter, weakening the laser return in places, unequal
ambient gains of the slices, and dropping the ambient exposure (then only the nominal dark level is
subtracted, as the runtime does when no ambient frame is available).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import torch
from gatedepth.dataset import Dataset, DatasetError
from gatedepth.model_runtime import FULL_SCALE_DN, ambient_dark_level, normalise
from torch.utils.data import Dataset as TorchDataset
from tqdm import tqdm

from ..networks.generator import MAX_DEPTH_M

TARGETS = ("dense", "sparse", "none")
SATURATED_DN = 1020
ILLUMINATED_DN = 20  # max - min over the slices below this carries no laser signal worth re-rendering
# The default range each slice's share of the ambient light is drawn from (a run may name its own,
# `--ambient_gain_range`). The real slices do not collect ambient light equally: on the real night
# frame's sky, which returns no laser light, slice 1 reads 0.96 of slice 0 and 0.94 of slice 2; on its
# flat road at 7-9 m slice 1 collects at most 0.88 of slice 2's. The frames cannot pin the gains, so
# training covers a range instead of fixing one.
AMBIENT_GAIN_RANGE = (0.85, 1.05)


def read_ids(root: Path, split: str | None) -> list[str]:
    """Ids of ``split`` (split names or files, comma-separated), or every frame when ``split`` is None."""
    ds = Dataset(Path(root))
    if split is None:
        ids = ds.ids()
    else:
        ids = [i for part in split.split(",") if part.strip() for i in ds.read_split(part.strip())]
    if not ids:
        raise DatasetError(f"{root}: no frames")
    return ids


def dim_laser(slices: np.ndarray, ambient: np.ndarray, dark: np.ndarray,
              rng: np.random.Generator) -> np.ndarray:
    """The slices with their laser return weakened by a smooth random field, the ambient light kept.

    Real surfaces return far less laser light than the simulator's at some places (the real day
    frame's road: an effective reflectance of 0.000-0.005 at 10-30 m), so that whole regions at
    any range carry no laser signal. The field keeps 0 (nothing left) on about a quarter of the
    crop, all of it on another quarter, and ramps in between. Needs the ambient exposure, which
    says what each slice reads without the laser. Float32 DN, like the raw slices otherwise.
    """
    h, w = slices.shape[1:]
    grid = rng.random((int(rng.integers(3, 9)), int(rng.integers(4, 13))), dtype=np.float32)
    keep = np.clip(2.0 * cv2.resize(grid, (w, h), interpolation=cv2.INTER_LINEAR) - 0.5, 0.0, 1.0)
    unlit = dark[:3, None, None] + (ambient.astype(np.float32) - ambient_dark_level(dark))[None]
    return unlit + keep[None] * (slices.astype(np.float32) - unlit)


def unequal_ambient(slices: np.ndarray, ambient: np.ndarray, dark: np.ndarray, rng: np.random.Generator,
                    gain_range: tuple[float, float] = AMBIENT_GAIN_RANGE) -> np.ndarray:
    """The slices with the ambient light in each scaled by its own random gain, the laser return
    kept. Needs the ambient exposure, which says how much ambient light each slice holds (above its
    dark level). Float32 DN, clipped to the 10-bit full scale."""
    gains = rng.uniform(gain_range[0], gain_range[1], size=3).astype(np.float32)
    above_dark = ambient.astype(np.float32) - ambient_dark_level(dark)
    out = slices.astype(np.float32) + (gains - 1.0)[:, None, None] * above_dark[None]
    return np.clip(out, 0.0, FULL_SCALE_DN)


class GatedDataset(TorchDataset):
    def __init__(self, root: Path, split: str | None, target: str, dark_levels: tuple[float, ...],
                 crop: tuple[int, int] | None = None, augment: bool = False, seed: int = 0,
                 p_drop_ambient: float = 0.3, gain_jitter: float = 0.15, cache_frames: bool = False,
                 p_dim_laser: float = 0.0, p_ambient_gain: float = 0.0,
                 ambient_gain_range: tuple[float, float] = AMBIENT_GAIN_RANGE) -> None:
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        self.root = Path(root)
        self.data = Dataset(self.root)
        self.ids = read_ids(self.root, split)
        self.target = target
        self.dark = np.asarray(dark_levels, dtype=np.float32)
        self.crop = crop
        self.augment = augment
        self.p_drop_ambient = p_drop_ambient
        self.gain_jitter = gain_jitter
        self.p_dim_laser = p_dim_laser
        self.p_ambient_gain = p_ambient_gain
        lo, hi = (float(g) for g in ambient_gain_range)
        if not 0.0 < lo <= hi:
            raise ValueError(f"ambient_gain_range must satisfy 0 < lo <= hi, got {ambient_gain_range}")
        self.ambient_gain_range = (lo, hi)
        self.rng = np.random.default_rng(seed)
        # Decoded frames kept in memory (uint16 slices, float16 depth: ~9 MB per 1280x720 frame):
        # decoding four PNGs and an npz costs more than a training step of the real-time net.
        self.cache_frames = cache_frames
        self._cache: dict[int, tuple[np.ndarray, np.ndarray | None, np.ndarray | None]] = {}

    def __len__(self) -> int:
        return len(self.ids)

    def preload(self, threads: int = 1) -> None:
        """Decode every frame into the cache now (PNG and npz decoding release the GIL, so threads
        help); data-loader workers forked afterwards read the same pages instead of decoding again."""
        missing = [i for i in range(len(self)) if i not in self._cache]
        with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
            for i, raw in zip(missing, tqdm(pool.map(self.load_raw, missing), total=len(missing),
                                            desc=f"decode {self.root.name}", unit="frame",
                                            disable=not missing), strict=True):
                self._cache[i] = self._cached(raw)

    @staticmethod
    def _cached(raw: tuple[np.ndarray, np.ndarray | None, np.ndarray | None]
                ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        slices, ambient, depth = raw
        return slices, ambient, (depth.astype(np.float16) if depth is not None else None)

    def load_raw(self, index: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(slices uint16 (3,H,W), ambient uint16 (H,W) | None, depth metres (H,W) | None)."""
        fid = self.ids[index]
        slices, ambient = self.data.read_slices(fid), self.data.read_ambient(fid)
        depth = None
        if self.target != "none":
            depth = self.data.read_dense(fid) if self.target == "dense" else self.data.read_lidar(fid)
            if depth is None:
                raise DatasetError(f"{self.root}: frame {fid} has no {self.target} depth")
        return slices, ambient, depth

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if index in self._cache:
            slices, ambient, depth = self._cache[index]
        else:
            slices, ambient, depth = self.load_raw(index)
            if self.cache_frames:
                self._cache[index] = self._cached((slices, ambient, depth))
        if depth is not None:
            depth = depth.astype(np.float32)
        h, w = slices.shape[1:]
        if self.crop is not None:
            ch, cw = min(self.crop[0], h), min(self.crop[1], w)
            y0 = int(self.rng.integers(0, h - ch + 1)) if self.augment else (h - ch) // 2
            x0 = int(self.rng.integers(0, w - cw + 1)) if self.augment else (w - cw) // 2
            sl = (slice(y0, y0 + ch), slice(x0, x0 + cw))
            slices = slices[:, sl[0], sl[1]]
            ambient = ambient[sl] if ambient is not None else None
            depth = depth[sl] if depth is not None else None
        dim = self.augment and ambient is not None and self.p_dim_laser > 0  # no draw when off
        if dim and self.rng.random() < self.p_dim_laser:
            slices = dim_laser(slices, ambient, self.dark, self.rng)
        # after dimming, which takes what exceeds the equal ambient light for laser return
        unequal = self.augment and ambient is not None and self.p_ambient_gain > 0  # no draw when off
        if unequal and self.rng.random() < self.p_ambient_gain:
            slices = unequal_ambient(slices, ambient, self.dark, self.rng, self.ambient_gain_range)
        if self.augment and ambient is not None and self.rng.random() < self.p_drop_ambient:
            ambient = None
        x = normalise(slices, ambient, self.dark)
        if self.augment and self.gain_jitter > 0:
            x = x * np.float32(1.0 + self.rng.uniform(-self.gain_jitter, self.gain_jitter))
        raw_max, raw_min = slices.max(axis=0), slices.min(axis=0)
        # Pixels the re-rendering loss may use: laser signal present, nothing saturated.
        render_ok = (raw_max < SATURATED_DN) & ((raw_max.astype(np.int32) - raw_min) >= ILLUMINATED_DN)
        out = {"x": x, "render_ok": render_ok[None]}
        if depth is not None:
            out["depth"] = (depth / MAX_DEPTH_M)[None].astype(np.float32)
            out["mask"] = (depth > 0)[None]
        if self.augment and self.rng.random() < 0.5:
            out = {k: np.ascontiguousarray(v[..., ::-1]) for k, v in out.items()}
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in out.items()}

