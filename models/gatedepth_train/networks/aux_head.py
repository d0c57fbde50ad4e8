"""Stage-3 training head: albedo and ambient from the generator's last features (Gated2Gated idea).

Only used to re-render the slices through the calibrated profiles for the self-supervised loss;
dropped at export, so the shipped model is the plain generator.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class AuxHead(nn.Module):
    def __init__(self, in_ch: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(in_ch + 3, 16, 3, padding=1), nn.LeakyReLU(0.2, inplace=True),
                                  nn.Conv2d(16, 2, 1))

    def forward(self, feats: torch.Tensor, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns (albedo in [0, 2], ambient >= 0 in normalised DN), each (N,1,H,W).

        One ambient for all slices, as in the measurement model: with a free ambient per slice the
        three slices no longer constrain depth (4 unknowns for 3 values) and the loss says nothing.
        """
        if feats.shape[-2:] != x.shape[-2:]:
            feats = F.interpolate(feats, size=x.shape[-2:], mode="bilinear", align_corners=False)
        out = self.conv(torch.cat([feats, x], dim=1))
        return 2.0 * torch.sigmoid(out[:, :1]), F.softplus(out[:, 1:2]) * 0.05
