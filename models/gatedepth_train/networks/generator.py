"""Gated2Depth generator: multi-scale U-Net (ICCV 2019).

Encoder 32-64-128-256-512 channels at base width 32, each level two 3x3 convs + LeakyReLU(0.2),
2x2 max-pool between levels; decoder with 2x2 stride-2 transposed convs and skip concatenation;
1x1 depth outputs at full, 1/2 and 1/4 scale. Depth is predicted in units of ``MAX_DEPTH_M``.
"""

from __future__ import annotations

import torch
from torch import nn

MAX_DEPTH_M = 150.0


def double_conv(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1), nn.LeakyReLU(0.2, inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1), nn.LeakyReLU(0.2, inplace=True),
    )


class GatedInput(nn.Module):
    """Fixed (parameter-free) input transform: per-pixel slice ratios and log total intensity.

    Depth is encoded in the *ratios* of the three slices; their absolute level spans three decades
    (albedo, 1/r^2, day/night). Raw levels quantised linearly to 8 bit leave dark, far pixels with a
    level or two, which made INT8 depart from FP32 by ~10 points of delta1 at night; ratios in [0, 1]
    plus a log level are well conditioned for 8-bit activations, and albedo-invariant for learning.
    It runs in FP32 in front of the first (quantised) conv; the model input stays the paper's z/1023.
    """

    out_ch = 4
    eps = 2.0 / 1023.0  # about the read noise: ratios of pure noise are damped towards 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = torch.clamp(x, min=0.0)
        total = s.sum(dim=1, keepdim=True)
        ratios = s / (total + self.eps)
        level = torch.log(total + 1e-3) * (1.0 / 7.0) + 1.0  # ~0 at 1e-3, ~1.16 at 3 (all saturated)
        return torch.cat([ratios, level], dim=1)


def init_depth_heads(heads: nn.ModuleList | list[nn.Module], depth_m: float = 30.0) -> None:
    """Start the depth outputs at a plausible mid range instead of 0 m (shorter schedules converge)."""
    for h in heads:
        nn.init.constant_(h.bias, depth_m / MAX_DEPTH_M)


class Generator(nn.Module):
    """Returns ``([d_full, d_half, d_quarter], features)``; ``features`` feed the stage-3 aux head."""

    stride = 16  # four 2x2 poolings: inputs must be a multiple of 16

    def __init__(self, base: int = 32, in_ch: int = 3, levels: int = 5) -> None:
        super().__init__()
        chans = [base * 2**i for i in range(levels)]
        self.chans = chans
        self.feat_ch = chans[0]
        self.inp = GatedInput()
        self.enc = nn.ModuleList()
        cin = GatedInput.out_ch
        for c in chans:
            self.enc.append(double_conv(cin, c))
            cin = c
        self.pool = nn.MaxPool2d(2)
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for c_hi, c_lo in zip(reversed(chans[1:]), reversed(chans[:-1]), strict=True):
            self.up.append(nn.ConvTranspose2d(c_hi, c_lo, 2, stride=2))
            self.dec.append(double_conv(2 * c_lo, c_lo))
        # Output heads at 1/4, 1/2 and full scale (decoder levels levels-3, levels-2, levels-1).
        self.heads = nn.ModuleList([nn.Conv2d(c, 1, 1) for c in chans[:3]])
        init_depth_heads(self.heads)

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        x = self.inp(x)
        skips = []
        for i, block in enumerate(self.enc):
            if i:
                x = self.pool(x)
            x = block(x)
            skips.append(x)
        x = skips.pop()
        feats: list[torch.Tensor] = []
        for up, dec in zip(self.up, self.dec, strict=True):
            x = dec(torch.cat([up(x), skips.pop()], dim=1))
            feats.append(x)
        # feats[-1] full, feats[-2] 1/2, feats[-3] 1/4
        depths = [self.heads[0](feats[-1]), self.heads[1](feats[-2]), self.heads[2](feats[-3])]
        return depths, feats[-1]
