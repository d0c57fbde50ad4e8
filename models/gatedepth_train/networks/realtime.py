"""Real-time generator for the embedded target (our design, trained exactly like the paper's).

Why this shape (measured with onnxruntime INT8 on 2 cores at 1280x720):
- Every full-resolution tensor costs milliseconds however few channels it has (memory traffic,
  Q/DQ, layout), and depthwise int8 convs ran at 0.03 TOPS against ~1 TOPS for dense ones. So
  nothing but the fixed input transform and the final DepthToSpace touches full resolution, and
  all learned layers are dense 3x3 convs at 1/4 .. 1/16 scale.
- The stem is a 4x4 stride-4 conv: it sees every full-resolution pixel (a learned
  space-to-depth), so sub-pixel edges are not averaged away before the network can use them.
- The output is predicted at 1/4 scale as 16 sub-pixel depths per cell and rearranged by
  DepthToSpace: learned full-resolution output at 1/4-scale cost, edges placed by the features
  rather than by bilinear blur.
- Depth below the beam cut-off or beyond the last gate has no laser signal: only image position
  and context decide it, so the 1/16 level has a large receptive field (three convs, one dilated)
  and training uses full-height crops whose borders are the image's borders.
Outputs at full, 1/4 and 1/8 scale for the multi-scale losses (the loss reads the scale from the
shape). 2x2 stride-2 transposed convs are rewritten to 1x1 conv + DepthToSpace at export for int8.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .generator import GatedInput, init_depth_heads

SUBPIXEL = 4


def conv(cin: int, cout: int, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation),
                         nn.LeakyReLU(0.2, inplace=True))


class RealtimeGenerator(nn.Module):
    """Returns ``([d_full, d_quarter, d_eighth], features)`` like :class:`Generator`."""

    stride = 16

    def __init__(self, base: int = 16) -> None:
        super().__init__()
        c4, c8, c16 = 2 * base, 3 * base, 4 * base
        self.feat_ch = c4
        self.inp = GatedInput()
        self.stem = nn.Sequential(nn.Conv2d(GatedInput.out_ch, c4, SUBPIXEL, stride=SUBPIXEL),
                                  nn.LeakyReLU(0.2, inplace=True))  # 1/4
        self.enc4 = conv(c4, c4)
        self.pool = nn.MaxPool2d(2)
        self.enc8 = nn.Sequential(conv(c4, c8), conv(c8, c8))  # 1/8
        self.enc16 = nn.Sequential(conv(c8, c16), conv(c16, c16, dilation=2), conv(c16, c16))  # 1/16
        self.up8 = nn.ConvTranspose2d(c16, c8, 2, stride=2)
        self.dec8 = conv(2 * c8, c8)
        self.up4 = nn.ConvTranspose2d(c8, c4, 2, stride=2)
        self.dec4 = conv(2 * c4, c4)
        self.head_sub = nn.Conv2d(c4, SUBPIXEL * SUBPIXEL, 1)  # 16 sub-pixel depths per 1/4 cell
        self.head4 = nn.Conv2d(c4, 1, 1)
        self.head8 = nn.Conv2d(c8, 1, 1)
        init_depth_heads([self.head_sub, self.head4, self.head8])

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        s4 = self.enc4(self.stem(self.inp(x)))
        s8 = self.enc8(self.pool(s4))
        s16 = self.enc16(self.pool(s8))
        d8 = self.dec8(torch.cat([self.up8(s16), s8], dim=1))
        d4 = self.dec4(torch.cat([self.up4(d8), s4], dim=1))
        full = F.pixel_shuffle(self.head_sub(d4), SUBPIXEL)
        return [full, self.head4(d4), self.head8(d8)], d4



