"""INT8 sessions compute what the quantised graph means on every CPU: on x86 without VNNI,
onnxruntime's default u8s8 kernels saturate 16-bit pair sums (gatedepth.ort_options)."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL, ModelDecoder
from gatedepth.ort_options import EXACT_INT8_KEY, exact_int8_is_safe, session_options
from onnx import TensorProto, helper, numpy_helper

SCALE_X, SCALE_W, SCALE_Y = 1.0 / 255, 1.0 / 127, 0.05
C_IN, C_OUT, K = 16, 4, 3


def qdq_conv(weights: np.ndarray) -> bytes:
    """x (float) -> Q/DQ uint8 -> Conv with Q/DQ int8 weights -> Q/DQ uint8: onnxruntime fuses it
    into one u8s8 QLinearConv."""
    inits = [
        numpy_helper.from_array(weights, "w_q"),
        numpy_helper.from_array(np.array(SCALE_X, np.float32), "sx"),
        numpy_helper.from_array(np.array(0, np.uint8), "zx"),
        numpy_helper.from_array(np.full(C_OUT, SCALE_W, np.float32), "sw"),
        numpy_helper.from_array(np.zeros(C_OUT, np.int8), "zw"),
        numpy_helper.from_array(np.array(SCALE_Y, np.float32), "sy"),
        numpy_helper.from_array(np.array(128, np.uint8), "zy"),
    ]
    nodes = [
        helper.make_node("QuantizeLinear", ["x", "sx", "zx"], ["xq"]),
        helper.make_node("DequantizeLinear", ["xq", "sx", "zx"], ["xd"]),
        helper.make_node("DequantizeLinear", ["w_q", "sw", "zw"], ["wd"], axis=0),
        helper.make_node("Conv", ["xd", "wd"], ["y"], pads=[1, 1, 1, 1]),
        helper.make_node("QuantizeLinear", ["y", "sy", "zy"], ["yq"]),
        helper.make_node("DequantizeLinear", ["yq", "sy", "zy"], ["out"]),
    ]
    graph = helper.make_graph(nodes, "qdq_conv",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, C_IN, 8, 8])],
                              [helper.make_tensor_value_info("out", TensorProto.FLOAT, [1, C_OUT, 8, 8])],
                              inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    return model.SerializeToString()


def exact_reference(x: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The graph's meaning: int32 sums of uint8 x int8 products, then requantised."""
    xq = np.clip(np.rint(x / SCALE_X), 0, 255).astype(np.int64)[0]
    xp = np.pad(xq, ((0, 0), (1, 1), (1, 1)))
    acc = np.zeros((C_OUT, 8, 8), np.int64)
    for dy in range(K):
        for dx in range(K):
            w = weights[:, :, dy, dx].astype(np.int64)
            acc += np.einsum("oc,chw->ohw", w, xp[:, dy:dy + 8, dx:dx + 8])
    y = acc * (SCALE_X * SCALE_W)
    yq = np.clip(np.rint(y / SCALE_Y) + 128, 0, 255)
    return ((yq - 128) * SCALE_Y)[None].astype(np.float32)


def test_the_projects_int8_sessions_are_exact_where_the_default_may_saturate():
    # Full-scale activations against weights of -128 / 127 side by side: each pair of products is
    # about +-32400, and two such pairs summed in 16 bits overflow.
    rng = np.random.default_rng(7)
    weights = rng.choice(np.array([-128, -127, 127, 126], np.int8), size=(C_OUT, C_IN, K, K))
    x = np.ones((1, C_IN, 8, 8), np.float32)
    x[:, ::2] = rng.uniform(0.9, 1.0, (1, C_IN // 2, 8, 8))
    model = qdq_conv(weights)
    want = exact_reference(x, weights)
    got = ort.InferenceSession(model, session_options(threads=1), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(got.run(None, {"x": x})[0], want, rtol=0, atol=SCALE_Y * 1.01)
    onnx.checker.check_model(onnx.load_from_string(model))


def test_the_model_decoder_runs_its_sessions_exact():
    dec = ModelDecoder(REALTIME_MODEL, threads=1, fast_graph="now")
    for s in (dec.session, dec.fast_session):
        assert s is not None
        assert s.get_session_options().get_session_config_entry(EXACT_INT8_KEY) == "1"


def test_a_model_the_exact_key_would_abort_onnxruntime_on_is_run_without_it():
    """onnxruntime aborts the process when the key meets a MatMulInteger without zero points: such
    a model gets a session without the key (and the right product where no saturation occurs)."""
    b = np.arange(-8, 8, dtype=np.int8).reshape(4, 4)
    node = helper.make_node("MatMulInteger", ["A", "B"], ["Y"])
    graph = helper.make_graph([node], "mm", [helper.make_tensor_value_info("A", TensorProto.UINT8, [2, 4])],
                              [helper.make_tensor_value_info("Y", TensorProto.INT32, [2, 4])],
                              [numpy_helper.from_array(b, "B")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    data = model.SerializeToString()
    assert not exact_int8_is_safe(data)
    s = ort.InferenceSession(data, session_options(model=data),
                             providers=["CPUExecutionProvider"])
    a = np.array([[1, 2, 3, 4], [250, 0, 7, 255]], np.uint8)
    np.testing.assert_array_equal(s.run(None, {"A": a})[0], a.astype(np.int32) @ b.astype(np.int32))
    for shipped in (REALTIME_MODEL, PAPER_MODEL):
        assert exact_int8_is_safe(shipped.read_bytes()), shipped.name
