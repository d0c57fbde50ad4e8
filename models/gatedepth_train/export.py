"""Export the generator to ONNX (opset 17, dynamic H/W) as the runtime runs it.

The exported graph takes the normalised slices (N,3,H,W), H and W multiples of the stride, and
returns depth in metres (N,1,H,W) clipped to [0, MAX_DEPTH_M]; the auxiliary outputs (1/2, 1/4)
and the stage-3 albedo/ambient head are not part of it. Every 2x2 stride-2 ConvTranspose is then
rewritten as a 1x1 Conv to 4x channels + DepthToSpace: onnxruntime has no 8-bit ConvTranspose, so
without this rewrite those layers stay FP32 with layout transposes around them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import helper, numpy_helper
from torch import nn

from .networks import build_generator
from .networks.generator import MAX_DEPTH_M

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


def _attr(node: onnx.NodeProto, name: str, default: object) -> object:
    for a in node.attribute:
        if a.name == name:
            return helper.get_attribute_value(a)
    return default


def rewrite_conv_transpose(model: onnx.ModelProto) -> onnx.ModelProto:
    """Replace each ConvTranspose(k=2, s=2, no padding, group 1) by Conv 1x1 + DepthToSpace(CRD).

    ConvTranspose: y[o, 2h+i, 2w+j] = sum_c x[c, h, w] W[c, o, i, j] + b[o].
    DepthToSpace(CRD, 2): y[o, 2h+i, 2w+j] = z[4o + 2i + j, h, w], so the 1x1 conv needs
    W'[4o + 2i + j, c] = W[c, o, i, j] and b'[4o + 2i + j] = b[o]: exact, not an approximation.
    """
    graph = model.graph
    inits = {t.name: t for t in graph.initializer}
    new_nodes: list[onnx.NodeProto] = []
    for node in graph.node:
        ok = (node.op_type == "ConvTranspose" and list(_attr(node, "kernel_shape", [2, 2])) == [2, 2]
              and list(_attr(node, "strides", [1, 1])) == [2, 2] and int(_attr(node, "group", 1)) == 1
              and not any(_attr(node, "pads", [0, 0, 0, 0]))
              and not any(_attr(node, "output_padding", [0, 0]))
              and list(_attr(node, "dilations", [1, 1])) == [1, 1] and node.input[1] in inits)
        if not ok:
            new_nodes.append(node)
            continue
        w = numpy_helper.to_array(inits[node.input[1]])  # (Cin, Cout, 2, 2)
        cin, cout = w.shape[:2]
        w1 = np.ascontiguousarray(w.transpose(1, 2, 3, 0).reshape(cout * 4, cin, 1, 1))
        b = numpy_helper.to_array(inits[node.input[2]]) if len(node.input) > 2 and node.input[2] else \
            np.zeros(cout, dtype=w.dtype)
        b1 = np.repeat(b, 4)
        base = node.name or node.output[0]
        wn, bn, mid = f"{base}_as_conv_W", f"{base}_as_conv_B", f"{base}_as_conv_out"
        graph.initializer.extend([numpy_helper.from_array(w1, wn), numpy_helper.from_array(b1, bn)])
        new_nodes.append(helper.make_node("Conv", [node.input[0], wn, bn], [mid], name=f"{base}_as_conv",
                                          kernel_shape=[1, 1]))
        new_nodes.append(helper.make_node("DepthToSpace", [mid], list(node.output), name=f"{base}_d2s",
                                          blocksize=2, mode="CRD"))
    del graph.node[:]
    graph.node.extend(new_nodes)
    used = {i for n in graph.node for i in n.input}
    keep = [t for t in graph.initializer if t.name in used]
    del graph.initializer[:]
    graph.initializer.extend(keep)
    return model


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
