"""Differentiable gated measurement model for stage 3: slices from (depth, albedo, ambient).

The calibrated range-intensity profiles (``gatedepth.profiles``, DN per unit albedo) are tabulated
once on a fine range grid and linearly interpolated, so the re-rendering is differentiable in depth
and works for any profile object (Chebyshev or analytic), without torch in the runtime.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from .networks.generator import MAX_DEPTH_M

FULL_SCALE_DN = 1023.0


class ProfileRenderer(nn.Module):
    def __init__(self, profiles: Callable[[np.ndarray], np.ndarray], r_max: float = MAX_DEPTH_M,
                 step: float = 0.05) -> None:
        super().__init__()
        r = np.arange(0.0, r_max + step, step)
        table = np.asarray(profiles(r), dtype=np.float32).reshape(len(r), 3) / FULL_SCALE_DN
        self.step = step
        self.register_buffer("table", torch.from_numpy(np.ascontiguousarray(table.T)))  # (3, R)

    def profile(self, depth_m: torch.Tensor) -> torch.Tensor:
        """(N,1,H,W) metres -> (N,3,H,W) normalised DN per unit albedo."""
        n_r = self.table.shape[1]
        pos = (depth_m / self.step).clamp(0.0, n_r - 1.001)
        i0 = pos.floor().long()
        frac = pos - i0.float()
        flat0 = i0.reshape(-1)
        lo = self.table[:, flat0].reshape(3, *i0.shape)
        hi = self.table[:, (flat0 + 1).clamp_max(n_r - 1)].reshape(3, *i0.shape)
        out = lo + (hi - lo) * frac.unsqueeze(0)  # (3, N, 1, H, W)
        return out.squeeze(2).permute(1, 0, 2, 3)

    def forward(self, depth_norm: torch.Tensor, albedo: torch.Tensor, ambient: torch.Tensor,
                saturation: float = 1.0) -> torch.Tensor:
        """Normalised slices as the network sees them (dark level subtracted, /1023)."""
        signal = albedo * self.profile(depth_norm * MAX_DEPTH_M) + ambient
        return signal.clamp(max=saturation)
