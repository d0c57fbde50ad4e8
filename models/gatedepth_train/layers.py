"""Losses of Gated2Depth (+ the stage-3 re-rendering loss). Depth is in units of MAX_DEPTH_M.

- multi-scale masked L1 (scale weights 1, 0.8, 0.6); targets are averaged per bin over the valid
  samples only, so a sparse 64-line lidar target gives a mask of bins that received a sample;
- total variation weighted by the input gradient (edges of the slices may carry depth edges),
  vertical term weighted above the horizontal one (lidar lines are sparse vertically);
- least-squares GAN (LSGAN) for G and D;
- stage 3: L1 between the input slices and their re-rendering from (depth, albedo, ambient).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

SCALE_WEIGHTS = (1.0, 0.8, 0.6)


def bin_target(target: torch.Tensor, mask: torch.Tensor, factor: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Average ``target`` over ``factor`` x ``factor`` bins using only masked samples.

    Returns (binned target, bin mask). A bin with no sample is masked out, never zero-filled.
    """
    if factor == 1:
        return target, mask
    m = mask.float()
    num = F.avg_pool2d(target * m, factor)
    den = F.avg_pool2d(m, factor)
    out_mask = den > 0
    return torch.where(out_mask, num / den.clamp_min(1e-12), torch.zeros_like(num)), out_mask


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask.float()
    return ((pred - target).abs() * m).sum() / m.sum().clamp_min(1.0)


def multiscale_l1(preds: list[torch.Tensor], target: torch.Tensor, mask: torch.Tensor,
                  weights: tuple[float, ...] = SCALE_WEIGHTS) -> torch.Tensor:
    """``preds`` at full, 1/2, 1/4 scale; ``target``/``mask`` at full scale (N,1,H,W)."""
    total = target.new_zeros(())
    for pred, w in zip(preds, weights, strict=False):
        factor = target.shape[-1] // pred.shape[-1]
        t, m = bin_target(target, mask, factor)
        total = total + w * masked_l1(pred, t, m)
    return total


def gradient_weighted_tv(depth: torch.Tensor, image: torch.Tensor, w_vertical: float = 1.0,
                         w_horizontal: float = 0.5, edge_scale: float = 10.0) -> torch.Tensor:
    """TV of ``depth`` damped where the slices have strong gradients (likely depth edges)."""
    gray = image.mean(dim=1, keepdim=True)
    dx = (depth[..., :, 1:] - depth[..., :, :-1]).abs()
    dy = (depth[..., 1:, :] - depth[..., :-1, :]).abs()
    ix = (gray[..., :, 1:] - gray[..., :, :-1]).abs()
    iy = (gray[..., 1:, :] - gray[..., :-1, :]).abs()
    return (w_horizontal * (dx * torch.exp(-edge_scale * ix)).mean()
            + w_vertical * (dy * torch.exp(-edge_scale * iy)).mean())


def lsgan_d_loss(real_score: torch.Tensor, fake_score: torch.Tensor) -> torch.Tensor:
    return 0.5 * (((real_score - 1.0) ** 2).mean() + (fake_score ** 2).mean())


def lsgan_g_loss(fake_score: torch.Tensor) -> torch.Tensor:
    return 0.5 * ((fake_score - 1.0) ** 2).mean()


def rerender_l1(rendered: torch.Tensor, observed: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Stage-3 self-supervision: per-slice L1 where the pixel is illuminated and not saturated."""
    return masked_l1(rendered, observed, valid.expand_as(observed))
