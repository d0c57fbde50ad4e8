"""The 2x2 stride-2 ConvTranspose -> 1x1 Conv + DepthToSpace rewrite is exact (no torch needed)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "models"))
from gatedepth_train.onnx_rewrite import rewrite_conv_transpose  # noqa: E402


def convt_model(cin: int, cout: int, kernel: int, stride: int, seed: int) -> onnx.ModelProto:
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(cin, cout, kernel, kernel)).astype(np.float32)
    b = rng.normal(size=(cout,)).astype(np.float32)
    node = helper.make_node("ConvTranspose", ["x", "W", "B"], ["y"], name="up", kernel_shape=[kernel, kernel],
                            strides=[stride, stride])
    graph = helper.make_graph(
        [node], "g", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, cin, "H", "W"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, None)],
        initializer=[numpy_helper.from_array(w, "W"), numpy_helper.from_array(b, "B")])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)


def run(model: onnx.ModelProto, x: np.ndarray) -> np.ndarray:
    return ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"]).run(
        None, {"x": x})[0]


def test_rewrite_of_2x2_stride2_conv_transpose_is_exact():
    model = convt_model(cin=12, cout=5, kernel=2, stride=2, seed=0)
    x = np.random.default_rng(1).normal(size=(1, 12, 7, 9)).astype(np.float32)
    want = run(model, x)
    rewritten = rewrite_conv_transpose(onnx.load_from_string(model.SerializeToString()))
    ops = [n.op_type for n in rewritten.graph.node]
    assert ops == ["Conv", "DepthToSpace"]
    got = run(rewritten, x)
    assert got.shape == want.shape == (1, 5, 14, 18)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_other_conv_transposes_are_left_alone():
    model = convt_model(cin=4, cout=3, kernel=3, stride=2, seed=2)
    rewritten = rewrite_conv_transpose(onnx.load_from_string(model.SerializeToString()))
    assert [n.op_type for n in rewritten.graph.node] == ["ConvTranspose"]
