"""`make bench` model figures: the FP32 twin is the same network, and the figures are consistent."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from gatedepth.benchmarks import model as bench
from gatedepth.model_runtime import REALTIME_MODEL
from gatedepth_sim.commands.frames import bench_frame_sets

pytestmark = pytest.mark.skipif(not REALTIME_MODEL.exists(), reason="shipped real-time model missing")


@pytest.fixture(scope="module")
def frame_sets():
    # A quarter-size crop (368x640, a multiple of the stride) of two simulated night frame sets.
    return [z[:, 352:720, 320:960].copy() for z in bench_frame_sets(2)]


def test_dequantised_twin_computes_the_same_depth_as_the_int8_model(frame_sets):
    x = bench.bench_frames(frame_sets)[0]
    int8 = onnx.load(str(REALTIME_MODEL))
    twin = bench.dequantize_qdq(onnx.load(str(REALTIME_MODEL)))
    ops = {n.op_type for n in twin.graph.node}
    assert "QuantizeLinear" not in ops and "DequantizeLinear" not in ops
    run = [ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
           for m in (int8, twin)]
    d8, d32 = (s.run(None, {"slices": x})[0] for s in run)
    ratio = np.maximum(d8, 1.0) / np.maximum(d32, 1.0)
    ratio = np.maximum(ratio, 1.0 / ratio)
    # Same weights, only activation rounding differs. Measured: real-time v2 median 2.7 %, 99.5 % of
    # pixels within 25 % (v1, with depthwise convs: 5 % and 93 %). A wrong dequantisation (axis,
    # zero point, scale) gives garbage depth instead.
    assert np.median(ratio) < 1.10
    assert np.mean(ratio < 1.25) > 0.9


def test_bench_figures_are_measured_and_consistent(frame_sets):
    frames = bench.bench_frames(frame_sets)
    r = bench.bench_model(REALTIME_MODEL, frames, repeats=2, frame_sets=frame_sets)
    for k in ("ms_onnxruntime_int8", "ms_onnxruntime_fp32", "ms_decoder_end_to_end",
              "ms_decoder_without_range_prior", "ms_decoder_graph_as_shipped",
              "ms_decoder_graph_as_shipped_1thread", "int8_conv_ms", "ms_decoder_with_confidence",
              "ms_decoder_without_confidence"):
        assert np.isfinite(r[k]) and r[k] > 0, k
    assert r["int8_speedup_vs_ort_fp32"] == pytest.approx(r["ms_onnxruntime_fp32"] / r["ms_onnxruntime_int8"])
    assert r["conv_gmacs_per_frame"] > 0.1  # counted on a full 1280x720 frame
    text = bench.summary_text({"frame": "640x360", "paper": "skipped: test", "realtime": r,
                               "matmulinteger_tops": 1.0})
    assert "runtime decode" in text and "realtime" in text and "the graph as shipped" in text
    assert "per-pixel confidence (side by side)" in text
