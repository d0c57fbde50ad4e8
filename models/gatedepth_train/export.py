"""Export the generator to ONNX (opset 17, dynamic H/W) as the runtime runs it.

The exported graph takes the normalised slices (N,3,H,W), H and W multiples of the stride, and
returns depth in metres (N,1,H,W) clipped to [0, MAX_DEPTH_M]; the auxiliary outputs (1/2, 1/4)
and the stage-3 albedo/ambient head are not part of it. Every 2x2 stride-2 ConvTranspose is then
rewritten as a 1x1 Conv to 4x channels + DepthToSpace: onnxruntime has no 8-bit ConvTranspose, so
without this rewrite those layers stay FP32 with layout transposes around them.
"""

from __future__ import annotations

from pathlib import Path

import onnx
import torch
from torch import nn

from .networks import build_generator
from .networks.generator import MAX_DEPTH_M
from .onnx_rewrite import rewrite_conv_transpose

OPSET = 17
INPUT_NAME, OUTPUT_NAME = "slices", "depth"


class ExportWrapper(nn.Module):
    def __init__(self, gen: nn.Module) -> None:
        super().__init__()
        self.gen = gen

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp(self.gen(x)[0][0] * MAX_DEPTH_M, 0.0, MAX_DEPTH_M)


def load_generator(path: Path) -> tuple[nn.Module, dict]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    gen = build_generator(ckpt["arch"], int(ckpt["width"]))
    gen.load_state_dict(ckpt["state_dict"])
    return gen.eval(), ckpt


def export_onnx(gen: nn.Module, path: Path, sample_hw: tuple[int, int] = (64, 128)) -> Path:
    """Export with dynamic batch/H/W, then rewrite the transposed convs (see module doc)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    x = torch.zeros(1, 3, *sample_hw)
    raw = path.with_suffix(".raw.onnx")
    torch.onnx.export(ExportWrapper(gen.eval()), (x,), str(raw), input_names=[INPUT_NAME],
                      output_names=[OUTPUT_NAME], opset_version=OPSET, dynamo=False,
                      dynamic_axes={INPUT_NAME: {0: "N", 2: "H", 3: "W"},
                                    OUTPUT_NAME: {0: "N", 2: "H", 3: "W"}})
    model = rewrite_conv_transpose(onnx.load(str(raw)))
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    raw.unlink()
    return path


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="export generator.pt to FP32 ONNX (opset 17, dynamic H/W)",
                                epilog="example: python -m gatedepth_train.export runs/paper/generator.pt "
                                       "out/paper_fp32.onnx")
    p.add_argument("checkpoint", type=Path)
    p.add_argument("out", type=Path)
    a = p.parse_args(argv)
    gen, _ = load_generator(a.checkpoint)
    print(export_onnx(gen, a.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
