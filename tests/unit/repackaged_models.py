"""Models that match their cards and load, yet are wrong: the shipped real-time network changed in
its graph and packaged again with a card that names the new file's sha256 (what a diverged training
run or a wrong export would ship)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
from gatedepth.card_file import card_path_for, sha256_of
from gatedepth.model_runtime import REALTIME_MODEL
from onnx import numpy_helper


def _package(model: onnx.ModelProto, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / REALTIME_MODEL.name
    data = model.SerializeToString()
    path.write_bytes(data)
    card = json.loads(card_path_for(REALTIME_MODEL).read_text())
    card["sha256"] = sha256_of(data)
    card_path_for(path).write_text(json.dumps(card, indent=1) + "\n")
    return path


def _output_conv(model: onnx.ModelProto) -> onnx.NodeProto:
    return [n for n in model.graph.node if n.op_type == "Conv"][-1]  # the FP32 head


def nan_output_model(folder: Path) -> Path:
    """The head conv's bias is NaN: every pixel decodes to NaN."""
    model = onnx.load(str(REALTIME_MODEL))
    bias = _output_conv(model).input[2]
    for i, t in enumerate(model.graph.initializer):
        if t.name == bias:
            arr = numpy_helper.to_array(t).copy()
            arr[:] = np.nan
            model.graph.initializer[i].CopyFrom(numpy_helper.from_array(arr, bias))
    return _package(model, folder)


def reversed_slices_model(folder: Path) -> Path:
    """The network reads its three slices in reverse order (slice 2 as slice 0): finite depth, wrong."""
    model = onnx.load(str(REALTIME_MODEL))
    inp = model.graph.input[0].name
    rev = onnx.helper.make_node("Slice", [inp, "rev_starts", "rev_ends", "rev_axes", "rev_steps"],
                                ["slices_reversed"], name="reverse_slices")
    for name, value in (("rev_starts", -1), ("rev_ends", -(2**62)), ("rev_axes", 1), ("rev_steps", -1)):
        model.graph.initializer.append(numpy_helper.from_array(np.array([value], np.int64), name))
    for node in model.graph.node:
        node.input[:] = ["slices_reversed" if i == inp else i for i in node.input]
    model.graph.node.insert(0, rev)
    return _package(model, folder)
