"""Networks: the paper's U-Net generator, the real-time variant, the PatchGAN discriminator."""

from __future__ import annotations

from torch import nn

from .aux_head import AuxHead
from .discriminator import PatchDiscriminator
from .generator import Generator
from .realtime import RealtimeGenerator

__all__ = ["GENERATORS", "AuxHead", "Generator", "PatchDiscriminator", "RealtimeGenerator", "build_generator"]


GENERATORS: dict[str, type[Generator] | type[RealtimeGenerator]] = {"paper": Generator,
                                                                    "realtime": RealtimeGenerator}


def build_generator(arch: str, width: int) -> nn.Module:
    """``arch`` is ``paper`` (U-Net 32-64-128-256-512 at width 32) or ``realtime``."""
    if arch not in GENERATORS:
        raise ValueError(f"unknown generator architecture {arch!r} (paper | realtime)")
    return GENERATORS[arch](base=width)
