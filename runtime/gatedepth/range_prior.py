"""Range prior per image position: where a pixel has no laser signal, the depth a network reads
from its ambient appearance is kept only inside the range that pixel's position allows.

A gated camera measures range only where the laser returns light. Elsewhere a network answers from
what the pixel looks like in the slices' ambient light and from where it sits in the image. Its
appearance cues are learned on simulated streets and do not carry over to real ones: on the real
day frame with lidar, the real-time network was right (delta1) on 39 % of its unlit pixels, while the
simulator's median depth at each pixel position alone was right on 78 %. Position does carry over:
the camera's mounting (height, pitch, intrinsics) fixes where the road is in the image.

So each pixel position has a plausible range [lo, hi]: the quantiles ``q`` and ``1 - q`` of the
depth seen at that position over the simulated training drives (no surface = sky = the far end
``max_depth_m``), per ``cell`` x ``cell`` block. A network's answer on a pixel without laser signal
(max - min over the slices below least squares' 55 DN) is clipped into that range; a pixel with
laser signal keeps the network's answer, which reads the measurement there. The prior belongs to
the camera geometry it was built for (``image_shape``): other frame sizes (crops, other cameras)
are decoded without it.

The file (``models/quantized/range_prior.npz``) has a card beside it (``range_prior.json``: sha256,
data, command, the validation table the quantile was chosen by); ``gatedepth_train.range_prior``
builds both from a simulated dataset.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatedepth import MODELS_DIR
from gatedepth.card_file import card_mismatch, card_path_for, sha256_of
from gatedepth.lsq import VALID_MIN_SPREAD

RANGE_PRIOR = MODELS_DIR / "range_prior.npz"


class RangePriorError(ValueError):
    """The range prior file or its card is missing, corrupt or inconsistent."""


def unlit(slices: np.ndarray) -> np.ndarray:
    """(H, W) bool: no laser signal (max - min over the three raw slices below least squares' test)."""
    s = np.asarray(slices)
    hi = np.maximum(np.maximum(s[0], s[1]), s[2])  # elementwise: faster than a reduction over axis 0
    lo = np.minimum(np.minimum(s[0], s[1]), s[2])
    hi -= lo  # >= 0, no wrap-around in unsigned types
    return hi < VALID_MIN_SPREAD


def cell_samples(depths: list[np.ndarray] | np.ndarray, cell: int, max_depth_m: float,
                 min_depth_m: float = 1.0) -> np.ndarray:
    """(H / cell, W / cell, N) log depth: every pixel of each cell over all frames (0 = far)."""
    stack = np.stack([np.asarray(d, dtype=np.float32) for d in depths])
    n, h, w = stack.shape
    if h % cell or w % cell:
        raise RangePriorError(f"range prior: {h}x{w} frames are not a multiple of {cell}-px cells")
    d = np.log(np.clip(np.where(stack > 0, stack, np.float32(max_depth_m)), min_depth_m, max_depth_m))
    del stack
    cells = d.reshape(n, h // cell, cell, w // cell, cell).transpose(1, 3, 0, 2, 4)
    return np.ascontiguousarray(cells).reshape(h // cell, w // cell, -1)


@dataclass
class RangePrior:
    lo: np.ndarray  # (H / cell, W / cell) float32 metres
    hi: np.ndarray
    image_shape: tuple[int, int]  # (H, W) of the frames it was built for
    cell: int
    quantile: float
    card: dict = field(default_factory=dict)
    _full: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        h, w = self.image_shape
        if self.lo.shape != self.hi.shape or self.lo.shape != (h // self.cell, w // self.cell):
            raise RangePriorError(f"range prior: bounds {self.lo.shape} / {self.hi.shape} do not fit "
                                  f"{self.image_shape} frames in {self.cell}-px cells")
        if not (np.isfinite(self.lo).all() and np.isfinite(self.hi).all()):
            raise RangePriorError("range prior: bounds are not finite")
        if (self.lo <= 0).any() or (self.lo > self.hi).any():
            raise RangePriorError("range prior: needs 0 < lo <= hi at every cell")

    @classmethod
    def from_samples(cls, samples: np.ndarray, quantiles: list[float], image_shape: tuple[int, int],
                     cell: int) -> list[RangePrior]:
        """One prior per quantile from :func:`cell_samples` (one partial sort for all of them)."""
        for q in quantiles:
            if not 0.0 < q < 0.5:
                raise RangePriorError(f"range prior: quantile {q} outside (0, 0.5)")
        levels = [*quantiles, *(1.0 - q for q in quantiles)]
        qs = np.exp(np.quantile(samples, levels, axis=-1)).astype(np.float32)
        k = len(quantiles)
        return [cls(qs[i], qs[k + i], image_shape, cell, q) for i, q in enumerate(quantiles)]

    @classmethod
    def load(cls, path: Path = RANGE_PRIOR) -> RangePrior:
        path = Path(path)
        try:
            data = path.read_bytes()
            card = json.loads(card_path_for(path).read_text())
        except FileNotFoundError as exc:
            raise RangePriorError(f"{exc.filename}: missing") from exc
        except (OSError, ValueError) as exc:
            raise RangePriorError(f"{path}: cannot read the range prior or its card ({exc})") from exc
        why = card_mismatch(path, data, card.get("sha256"))
        if why is not None:
            raise RangePriorError(why)
        try:
            with np.load(io.BytesIO(data)) as z:
                lo, hi = z["lo"].astype(np.float32), z["hi"].astype(np.float32)
            shape = tuple(int(v) for v in card["image_shape"])
            return cls(lo, hi, (shape[0], shape[1]), int(card["cell"]), float(card["quantile"]), card)
        except (KeyError, ValueError, TypeError, OSError) as exc:
            raise RangePriorError(f"{path}: not a valid range prior ({exc!r})") from exc

    def save(self, path: Path, card: dict) -> dict:
        """Write the npz and its card (``card`` plus the prior's own fields and the file's sha256)."""
        path = Path(path)
        buf = io.BytesIO()
        np.savez_compressed(buf, lo=self.lo, hi=self.hi)
        data = buf.getvalue()
        path.write_bytes(data)
        full = {**card, "file": path.name, "sha256": sha256_of(data), "image_shape": list(self.image_shape),
                "cell": self.cell, "quantile": self.quantile}
        card_path_for(path).write_text(json.dumps(full, indent=1) + "\n")
        self.card = full
        return full

    def applies_to(self, shape: tuple[int, ...]) -> bool:
        return tuple(shape[-2:]) == self.image_shape

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) lower and upper bound at full resolution (each cell's value over its block)."""
        key = self.image_shape
        if key not in self._full:
            c = self.cell
            self._full[key] = (np.repeat(np.repeat(self.lo, c, axis=0), c, axis=1),
                               np.repeat(np.repeat(self.hi, c, axis=0), c, axis=1))
        return self._full[key]

    def apply(self, depth: np.ndarray, slices: np.ndarray, no_signal: np.ndarray | None = None) -> np.ndarray:
        """``depth`` with every pixel without laser signal clipped into its position's range; the
        same array unchanged for frames of another size. ``no_signal``: :func:`unlit` of the slices
        where the caller has it already."""
        if not self.applies_to(depth.shape):
            return depth
        shape = np.asarray(slices).shape
        if tuple(shape[1:]) != tuple(depth.shape):
            raise RangePriorError(f"range prior: slices {shape} and depth {depth.shape} differ")
        lo, hi = self.bounds()
        out = np.clip(depth, lo, hi).astype(np.float32, copy=False)
        if no_signal is None:
            no_signal = unlit(slices)
        np.copyto(out, depth, where=~no_signal)  # the measurement's pixels keep the network's answer
        return out
