"""Real-time generator for the embedded target (our design, trained exactly like the paper's).

Why this shape: depth from gated slices is mostly a per-pixel intensity ratio, refined by context.
So the heavy work runs at 1/4 .. 1/16 resolution with depthwise-separable convs, and full
resolution only gets a thin guided-upsampling stage that sees the raw slices again, so edges follow
the image rather than the coarse grid. Outputs at full, 1/2 and 1/4 scale like the paper's U-Net,
so the same multi-scale losses apply. 2x2 stride-2 transposed convs are kept (rewritten to
1x1 conv + DepthToSpace at export for int8).
"""

from __future__ import annotations

import torch
from torch import nn

from .generator import GatedInput, init_depth_heads


def ds_conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """Depthwise 3x3 + pointwise 1x1 + LeakyReLU(0.2)."""
    return nn.Sequential(
        nn.Conv2d(cin, cin, 3, stride=stride, padding=1, groups=cin),
        nn.Conv2d(cin, cout, 1), nn.LeakyReLU(0.2, inplace=True),
    )


class RealtimeGenerator(nn.Module):
    """Returns ``([d_full, d_half, d_quarter], features)`` like :class:`Generator`."""

    stride = 16

    def __init__(self, base: int = 16, in_ch: int = 3, guide_ch: int = 8) -> None:
        super().__init__()
        c0, c1, c2, c3 = base, 2 * base, 4 * base, 6 * base
        self.feat_ch = guide_ch
        act = nn.LeakyReLU(0.2, inplace=True)
        self.inp = GatedInput()
        in_ch = GatedInput.out_ch
        self.stem = nn.Sequential(nn.Conv2d(in_ch, c0, 3, stride=2, padding=1), act)  # 1/2
        self.enc4 = nn.Sequential(ds_conv(c0, c1, stride=2), ds_conv(c1, c1))  # 1/4
        self.pool = nn.MaxPool2d(2)
        self.enc8 = nn.Sequential(ds_conv(c1, c2), ds_conv(c2, c2))  # 1/8
        self.enc16 = nn.Sequential(ds_conv(c2, c3), ds_conv(c3, c3))  # 1/16: context
        self.up8 = nn.ConvTranspose2d(c3, c2, 2, stride=2)
        self.dec8 = ds_conv(2 * c2, c2)
        self.up4 = nn.ConvTranspose2d(c2, c1, 2, stride=2)
        self.dec4 = ds_conv(2 * c1, c1)
        self.up2 = nn.ConvTranspose2d(c1, c0, 2, stride=2)
        self.dec2 = ds_conv(2 * c0, c0)
        # Guided upsampling: learned 2x upsampling of the half-res features, fused with the slices.
        self.up1 = nn.ConvTranspose2d(c0, guide_ch, 2, stride=2)
        self.guide = ds_conv(guide_ch + in_ch, guide_ch)
        self.head1 = nn.Conv2d(guide_ch, 1, 1)
        self.head2 = nn.Conv2d(c0, 1, 1)
        self.head4 = nn.Conv2d(c1, 1, 1)
        init_depth_heads([self.head1, self.head2, self.head4])

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        x = self.inp(x)
        s2 = self.stem(x)
        s4 = self.enc4(s2)
        s8 = self.enc8(self.pool(s4))
        s16 = self.enc16(self.pool(s8))
        d8 = self.dec8(torch.cat([self.up8(s16), s8], dim=1))
        d4 = self.dec4(torch.cat([self.up4(d8), s4], dim=1))
        d2 = self.dec2(torch.cat([self.up2(d4), s2], dim=1))
        f1 = self.guide(torch.cat([self.up1(d2), x], dim=1))
        return [self.head1(f1), self.head2(d2), self.head4(d4)], f1
