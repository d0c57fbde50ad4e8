"""How far the network's depth is to be trusted: the width of the prior the fused decoder
(:mod:`gatedepth.fused`) puts around it, from the depth and its local gradient."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

_RELATIVE_STEP_M = 0.01  # grid of the tabulated relative width


@dataclass(frozen=True)
class PriorWidth:
    """Width of the network prior at the network's depth r and local depth gradient |grad r| (m/px,
    the larger central difference along rows and columns):

        sigma_net = max(sqrt((relative(r) r)^2 + (edge_px |grad r|)^2), floor_m)

    with relative(r) interpolated linearly between ``knots_m`` / ``relative``. The defaults were
    measured for the shipped real-time INT8 network as the fused decoder runs it (range prior, no
    refinement) on 32 simulated 1280x720 frames (day and night, half of them without the ambient
    exposure, 27 M pixels) of drives used neither for its training nor for the tests
    (``python -m gatedepth_train.prior_width``), as 1.4826 x the median absolute relative error
    (the sigma of a Gaussian core), at the centre of each depth bin:
    * relative(r): 11 % at 6-10 m, 7.9 % at 10-20 m, 7.4 % at 20-40 m, 7.3 % at 40-80 m, 10 % at
      80-110 m, 16 % at 110-145 m, 44 % at 145-200 m (the network stops at 150 m); 30 % at 3 m
      (below 6 m too few pixels to measure). The simulator is not the real camera: on real frames
      the network is worse still.
    * ``edge_px`` 1.45: the error grows with the gradient (median 5.3 / 6.1 / 7.7 / 26 % at
      |grad r| / r < 2 / 2-5 / 5-10 / 10-30 % per pixel), as if depth edges were placed to 1.45 px
      (the network predicts 4x4 cells at a quarter of the resolution).
    * ``dof`` 2: the errors are heavy-tailed (90th percentile 2.5-6.1x the median at 6-80 m; a
      Student-t of 2 degrees of freedom has 3.6x, of 4 2.9x); its pull fades with distance, so a
      clear measurement overrules a wrong network instead of being dragged towards it.
    * ``floor_m``: the range table's resolution and the profiles' accuracy near 3 m.
    """

    knots_m: tuple[float, ...] = (3.0, 8.0, 15.0, 30.0, 60.0, 95.0, 127.5, 172.5)
    relative: tuple[float, ...] = (0.30, 0.11, 0.079, 0.074, 0.073, 0.10, 0.16, 0.44)
    edge_px: float = 1.45
    floor_m: float = 0.25
    dof: float = 2.0

    def __post_init__(self) -> None:
        if len(self.knots_m) != len(self.relative) or not self.knots_m:
            raise ValueError("prior width: knots_m and relative must have the same, non-zero length")
        if any(b <= a for a, b in zip(self.knots_m, self.knots_m[1:], strict=False)):
            raise ValueError(f"prior width: knots_m must increase, got {self.knots_m}")
        if not (min(self.relative) > 0 and self.edge_px >= 0 and self.floor_m > 0 and self.dof > 0):
            raise ValueError(f"prior width parameters must be positive: {self}")

    @cached_property
    def _relative_table(self) -> np.ndarray:
        """relative(r) on a 1 cm grid from 0 m to the last knot (held constant beyond, like np.interp)."""
        grid = np.arange(0.0, self.knots_m[-1] + 2 * _RELATIVE_STEP_M, _RELATIVE_STEP_M)
        return np.interp(grid, self.knots_m, self.relative).astype(np.float32)

    def sigma(self, depth: np.ndarray, gradient: np.ndarray) -> np.ndarray:
        """sigma_net (float32, metres) for the network's depth and its gradient (same shape)."""
        table = self._relative_table
        k = np.asarray(depth, dtype=np.float32) * np.float32(1.0 / _RELATIVE_STEP_M)
        k += np.float32(0.5)
        np.clip(k, 0, table.size - 1, out=k)
        s = np.take(table, k.astype(np.int32))
        s *= depth
        s *= s
        g = np.float32(self.edge_px) * gradient
        s += g * g
        np.sqrt(s, out=s)
        return np.maximum(s, np.float32(self.floor_m), out=s)


def depth_gradient(depth: np.ndarray, rows: slice | None = None,
                   padded: np.ndarray | None = None) -> np.ndarray:
    """float32 |grad depth| in m/px, the larger of |d(x+1) - d(x-1)| / 2 and |d(y+1) - d(y-1)| / 2
    (border pixels replicated), for ``rows`` of ``depth``; ``padded`` is depth edge-padded by 1."""
    p = padded if padded is not None else np.pad(np.asarray(depth, dtype=np.float32), 1, mode="edge")
    r0, r1, _ = (rows or slice(None)).indices(p.shape[0] - 2)
    g = np.abs(p[r0 + 1:r1 + 1, 2:] - p[r0 + 1:r1 + 1, :-2])
    gy = np.abs(p[r0 + 2:r1 + 2, 1:-1] - p[r0:r1, 1:-1])
    np.maximum(g, gy, out=g)
    g *= np.float32(0.5)
    return g
