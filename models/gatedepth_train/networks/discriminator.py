"""PatchGAN discriminator: five 4x4 stride-2 convs with LeakyReLU(0.2), conditioned on the slices."""

from __future__ import annotations

import torch
from torch import nn


class PatchDiscriminator(nn.Module):
    def __init__(self, base: int = 64, in_ch: int = 3 + 1) -> None:
        super().__init__()
        chans = [base, base * 2, base * 4, base * 8]
        layers: list[nn.Module] = []
        cin = in_ch
        for c in chans:
            layers += [nn.Conv2d(cin, c, 4, stride=2, padding=1), nn.LeakyReLU(0.2, inplace=True)]
            cin = c
        layers.append(nn.Conv2d(cin, 1, 4, stride=2, padding=1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Patch scores for (slices, depth in units of MAX_DEPTH_M)."""
        return self.net(torch.cat([x, depth], dim=1))
