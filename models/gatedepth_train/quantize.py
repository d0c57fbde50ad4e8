"""Static INT8 quantisation with onnxruntime's tools (QDQ, per-channel weights, QUInt8 activations).

Calibration data: simulated frames preprocessed exactly as the runtime does (``normalise``), as
crops (bottom and upper parts alternating) to keep calibration quick. ``quant_pre_process``
runs first (shape inference + optimisation; symbolic shape inference skipped: dynamic H/W).

The fixed input transform in front of the first convolution stays FP32 and is quantised once, at the
first convolution's input. Quantising its intermediate tensors (onnxruntime's default) put the
total intensity on a linear 8-bit grid of about 13 DN per step: every pixel without laser signal
got the same log level, and a network that reads those pixels from their faint light lost 9 points
of simulated delta1 against its own FP32 graph (measured: 84.3 against 93.1 %; FP32 transform:
93.7 %). libgdinput.so computes the FP32 transform on the raw frames (gatedepth.gated_input).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
from gatedepth.dataset import Dataset
from gatedepth.gated_input import nodes_for
from gatedepth.model_runtime import normalise, pad_to_stride
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

from .export import INPUT_NAME


class FrameReader(CalibrationDataReader):
    """Feeds preprocessed (1,3,h,w) crops of dataset frames, one per call."""

    def __init__(self, root: Path, ids: list[str], dark_levels: tuple[float, ...], stride: int,
                 crop: tuple[int, int] = (368, 640)) -> None:
        self.data = Dataset(Path(root))
        self.ids = list(ids)
        self.dark = np.asarray(dark_levels)
        self.stride, self.crop = stride, crop
        self.pos = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self.pos >= len(self.ids):
            return None
        fid = self.ids[self.pos]
        self.pos += 1
        x = normalise(self.data.read_slices(fid), self.data.read_ambient(fid), self.dark)
        h, w = x.shape[1:]
        ch, cw = min(self.crop[0], h), min(self.crop[1], w)
        # Alternate crop positions so both the near road (bottom) and the far scene are seen.
        y0 = (h - ch) if self.pos % 2 else max(0, (h - ch) // 3)
        x0 = ((self.pos * 397) % max(1, w - cw + 1))
        x = x[:, y0:y0 + ch, x0:x0 + cw]
        return {INPUT_NAME: pad_to_stride(x, self.stride)[None].astype(np.float32)}

    def rewind(self) -> None:
        self.pos = 0


def output_head_nodes(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes from the graph output back to (and including) the last Conv.

    They stay FP32: quantising the depth output to 8 bit over 0-150 m would mean 0.6 m steps, and
    the 1x1 output conv is cheap.
    """
    producer = {o: n for n in model.graph.node for o in n.output}
    names, tensor = [], model.graph.output[0].name
    while tensor in producer:
        node = producer[tensor]
        names.append(node.name)
        if node.op_type == "Conv":
            break
        tensor = node.input[0]
    return names


def input_transform_nodes(model: onnx.ModelProto) -> list[str]:
    """Names of the nodes the first Conv's input is computed by: the parameter-free input transform."""
    first = next(n for n in model.graph.node if n.op_type == "Conv")
    return [n.name for n in nodes_for(model.graph, [first.input[0]], set())]


def quantize_int8(fp32: Path, out: Path, reader: CalibrationDataReader, quantise_input: bool = False) -> Path:
    """Static QDQ INT8 of ``fp32``. The input transform stays float32 up to one quantisation at the
    first conv's input; ``quantise_input`` quantises it too, as the earlier quantiser did (a graph
    of the runtime's quantised-sum form, kept for its tests)."""
    out = Path(out)
    pre = out.with_suffix(".pre.onnx")
    quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
    pre_model = onnx.load(str(pre))
    quantize_static(
        str(pre), str(out), reader, quant_format=QuantFormat.QDQ, per_channel=True,
        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
        # MinMax adds ReduceMin/ReduceMax outputs, so only scalars per frame are kept. (Its
        # CalibMaxIntermediateOutputs option drops the data in onnxruntime 1.23: not used.)
        calibrate_method=CalibrationMethod.MinMax,
        nodes_to_exclude=output_head_nodes(pre_model)
        + ([] if quantise_input else input_transform_nodes(pre_model)),
    )
    pre.unlink()
    return out
