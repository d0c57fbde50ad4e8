"""Gated2Depth generator speed on 1280x720 frames, side by side on the same frames (given:
``gatedepth bench --frames FILE``, see :mod:`gatedepth.benchmarks.frame_sets`):
onnxruntime FP32 (the shipped INT8 model with its weights dequantised, i.e. the same network) and
onnxruntime INT8 (the shipped file),
for the paper-size and the real-time variant; ratios; frames/s; and how many int8 TOPS the network's
convolutions achieve (onnxruntime profile) against a large MatMulInteger on this machine.
The runtime does not know torch: the comparison with torch eager is training-side
(`gatedepth_train.bench_eager`, `make bench-models`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import helper, numpy_helper

from gatedepth.model_runtime import PAPER_MODEL, REALTIME_MODEL, normalise
from gatedepth.ort_options import cpu_has_vnni, session_options

NEEDS_FRAME_SETS = True  # run(out_dir, frame_sets)
H, W = 720, 1280
CONV_OPS = {"Conv", "QLinearConv", "ConvInteger", "FusedConv", "NhwcQLinearConv", "NhwcFusedConv"}
MATMUL_MKN = (1024, 4096, 4096)


def bench_frames(frame_sets: list[np.ndarray]) -> list[np.ndarray]:
    """Preprocessed (1,3,H,W) network inputs of raw uint16 (4,H,W) ``frame_sets``."""
    from gatedepth.measurement import default_sensor

    dark = np.asarray(default_sensor().dark_levels)
    return [normalise(z[:3], z[3], dark)[None] for z in frame_sets]


def dequantize_qdq(model: onnx.ModelProto) -> onnx.ModelProto:
    """FP32 twin of a QDQ model: constant weights dequantised, activation Q->DQ pairs removed."""
    g = model.graph
    inits = {t.name: t for t in g.initializer}
    producer = {o: n for n in g.node for o in n.output}
    rename: dict[str, str] = {}
    keep, new_inits = [], []
    for n in g.node:
        if n.op_type == "DequantizeLinear" and n.input[0] in inits:
            q = numpy_helper.to_array(inits[n.input[0]]).astype(np.float32)
            scale = numpy_helper.to_array(inits[n.input[1]]).astype(np.float32)
            zp = numpy_helper.to_array(inits[n.input[2]]).astype(np.float32) if len(n.input) > 2 else 0.0
            axis = next((a.i for a in n.attribute if a.name == "axis"), 1)
            shape = [1] * max(q.ndim, 1)
            if np.size(scale) > 1:  # per-channel (weights along ``axis``, int32 biases along 0)
                shape[axis if q.ndim > 1 else 0] = -1
            zp_shape = shape if np.size(zp) > 1 else [1] * len(shape)
            w = (q - np.reshape(zp, zp_shape)) * np.reshape(scale, shape)
            new_inits.append(numpy_helper.from_array(w.astype(np.float32), n.output[0]))
        elif n.op_type == "DequantizeLinear" and producer.get(n.input[0]) is not None \
                and producer[n.input[0]].op_type == "QuantizeLinear":
            rename[n.output[0]] = producer[n.input[0]].input[0]
        elif n.op_type == "QuantizeLinear":
            continue
        else:
            keep.append(n)
    for n in keep:
        for i, name in enumerate(n.input):
            while name in rename:
                name = rename[name]
            n.input[i] = name
    for o in g.output:
        while o.name in rename:  # output directly behind a Q/DQ pair
            o.name = rename[o.name]
    used = {i for n in keep for i in n.input}
    del g.node[:]
    g.node.extend(keep)
    kept_inits = [t for t in g.initializer if t.name in used] + [t for t in new_inits if t.name in used]
    del g.initializer[:]
    g.initializer.extend(kept_inits)
    return model


def conv_macs(model: onnx.ModelProto, h: int = H, w: int = W) -> int:
    """Multiply-accumulates of every Conv for one (1,3,h,w) input (shape inference on fixed dims)."""
    m = onnx.ModelProto()
    m.CopyFrom(model)
    dims = m.graph.input[0].type.tensor_type.shape.dim
    for d, v in zip(dims, (1, 3, h, w), strict=True):
        d.ClearField("dim_param")
        d.dim_value = v
    m = onnx.shape_inference.infer_shapes(m)
    shapes = {vi.name: [d.dim_value for d in vi.type.tensor_type.shape.dim]
              for vi in list(m.graph.value_info) + list(m.graph.output)}
    inits = {t.name: list(t.dims) for t in m.graph.initializer}
    total = 0
    for n in m.graph.node:
        if n.op_type != "Conv" or n.output[0] not in shapes or n.input[1] not in inits:
            continue
        _, cout, ho, wo = shapes[n.output[0]]
        _, cin_g, kh, kw = inits[n.input[1]]
        total += cout * ho * wo * cin_g * kh * kw
    return int(total)


def session(model: bytes | str, profile: bool = False, threads: int = 0,
            exact_int8: bool = True) -> ort.InferenceSession:
    opts = session_options(threads, exact_int8=exact_int8)
    opts.enable_profiling = profile
    return ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])


def time_ms(fn: object, frames: list[np.ndarray], repeats: int) -> float:
    fn(frames[0])  # type: ignore[operator]  # warm-up
    t = []
    for k in range(repeats):
        t0 = time.perf_counter()
        fn(frames[k % len(frames)])  # type: ignore[operator]
        t.append(time.perf_counter() - t0)
    return float(np.median(t) * 1e3)


def conv_time_ms(model_bytes: bytes, frame: np.ndarray) -> float:
    """Time onnxruntime spends in convolution kernels for one frame (from its profile)."""
    s = session(model_bytes, profile=True)
    name = s.get_inputs()[0].name
    s.run(None, {name: frame})
    s.run(None, {name: frame})
    path = s.end_profiling()
    events = json.loads(Path(path).read_text())
    Path(path).unlink(missing_ok=True)
    runs: dict[int, float] = {}
    run_idx = -1
    for e in events:
        if e.get("cat") == "Session" and e.get("name") == "model_run":
            run_idx += 1
        if e.get("cat") == "Node" and e.get("name", "").endswith("_kernel_time") \
                and e.get("args", {}).get("op_name") in CONV_OPS:
            runs[run_idx] = runs.get(run_idx, 0.0) + e["dur"] / 1e3
    return min(runs.values()) if runs else float("nan")


def matmul_integer_tops() -> float:
    """int8 ops/s of one large MatMulInteger (uint8 x int8 -> int32) on this machine."""
    m, k, n = MATMUL_MKN
    rng = np.random.default_rng(0)
    b = numpy_helper.from_array(rng.integers(-128, 127, (k, n), dtype=np.int8), "B")
    # explicit zero points: without them the exact-INT8 key aborts onnxruntime (gatedepth.ort_options)
    zero_points = [numpy_helper.from_array(np.array(0, np.uint8), "A_zero"),
                   numpy_helper.from_array(np.array(0, np.int8), "B_zero")]
    node = helper.make_node("MatMulInteger", ["A", "B", "A_zero", "B_zero"], ["Y"])
    a_info = helper.make_tensor_value_info("A", onnx.TensorProto.UINT8, [m, k])
    y_info = helper.make_tensor_value_info("Y", onnx.TensorProto.INT32, [m, n])
    graph = helper.make_graph([node], "mm", [a_info], [y_info], [b, *zero_points])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    s = session(model.SerializeToString())
    a = rng.integers(0, 255, (m, k), dtype=np.uint8)
    ms = time_ms(lambda x: s.run(None, {"A": x}), [a], 5)
    return 2.0 * m * k * n / (ms * 1e-3) / 1e12


def decoder_ms(path: Path, frame_sets: list[np.ndarray], repeats: int, threads: int = 0,
               range_prior: bool = True) -> float:
    """What the runtime pays per frame set: ModelDecoder.decode (ambient/dark subtraction,
    normalisation, padding, network, crop, clip, the range prior on pixels without laser signal, the
    depth refinement) on raw uint16 images; ``range_prior=False``: without the range prior."""
    from gatedepth.gates import default_gates
    from gatedepth.model_runtime import ModelDecoder

    kw = {} if range_prior else {"range_prior": None}
    dec, gates = ModelDecoder(path, threads=threads, **kw), default_gates()
    return time_ms(lambda z: dec.decode(z[:3], z[3], gates), frame_sets, repeats)


def alternating_ms(decoders: list, frame_sets: list[np.ndarray], repeats: int) -> list[float]:
    """Median ms of ModelDecoder.decode for each decoder, alternating frame by frame so that all see
    the same machine (the first round is the warm-up)."""
    from gatedepth.gates import default_gates

    gates = default_gates()
    times: list[list[float]] = [[] for _ in decoders]
    for k in range(repeats + 1):
        z = frame_sets[k % len(frame_sets)]
        for i, dec in enumerate(decoders):
            t0 = time.perf_counter()
            dec.decode(z[:3], z[3], gates)
            if k:
                times[i].append(time.perf_counter() - t0)
    return [float(np.median(t) * 1e3) for t in times]


def fast_and_shipped_ms(path: Path, frame_sets: list[np.ndarray], repeats: int,
                        threads: int = 0) -> tuple[float, float]:
    """ModelDecoder.decode with the faster equivalent graph and with the graph as shipped (the same
    metres, bit for bit), side by side: medians."""
    from gatedepth.model_runtime import ModelDecoder

    fast = ModelDecoder(path, threads=threads)
    if fast.fast_session is None:
        print(f"bench: {path.name}: {fast.graph_note}", flush=True)
    fast_ms, shipped_ms = alternating_ms([fast, ModelDecoder(path, threads=threads, fast_graph="off")],
                                         frame_sets, repeats)
    return fast_ms, shipped_ms


def refine_ms(path: Path, frame_sets: list[np.ndarray], repeats: int,
              threads: int = 0) -> tuple[float, float, float]:
    """ModelDecoder.decode with the shipped depth refinement (gatedepth.depth_refine), with its last
    pass alone (NaN where it has one pass) and without it, side by side."""
    from gatedepth.model_runtime import ModelDecoder

    with_refine = ModelDecoder(path, threads=threads)
    if with_refine.refiner is None:
        return float("nan"), float("nan"), float("nan")
    print(f"bench: {path.name}: depth refinement {with_refine.refine_note}", flush=True)
    passes = with_refine.refiner.passes
    decoders = [with_refine, ModelDecoder(path, threads=threads, refine=None)]
    if len(passes) > 1:
        decoders.append(ModelDecoder(path, threads=threads, refine=passes[-1:]))
    times = alternating_ms(decoders, frame_sets, repeats)
    return times[0], times[2] if len(passes) > 1 else float("nan"), times[1]


class _WithConfidence:
    """A decoder's ``decode_with_confidence`` under the name :func:`alternating_ms` calls."""

    def __init__(self, dec: object) -> None:
        self.dec = dec

    def decode(self, slices: np.ndarray, ambient: np.ndarray | None, gates: object) -> object:
        return self.dec.decode_with_confidence(slices, ambient, gates)  # type: ignore[attr-defined]


def confidence_ms(path: Path, frame_sets: list[np.ndarray], repeats: int,
                  threads: int = 0) -> tuple[float, float]:
    """The same decoder's decode with its per-pixel confidence (gatedepth.depth_confidence) and
    without, side by side (NaN where the model has no confidence card)."""
    from gatedepth.model_runtime import ModelDecoder

    dec = ModelDecoder(path, threads=threads)
    if dec.confidence is None:
        return float("nan"), float("nan")
    with_conf, without = alternating_ms([_WithConfidence(dec), dec], frame_sets, repeats)
    return with_conf, without


def bench_model(path: Path, frames: list[np.ndarray], repeats: int,
                frame_sets: list[np.ndarray] | None = None) -> dict:
    int8_bytes = path.read_bytes()
    fp32_model = dequantize_qdq(onnx.load_from_string(int8_bytes))
    fp32_bytes = fp32_model.SerializeToString()
    s8, s32 = session(int8_bytes), session(fp32_bytes)
    name = s8.get_inputs()[0].name
    ms8 = time_ms(lambda x: s8.run(None, {name: x}), frames, repeats)
    ms32 = time_ms(lambda x: s32.run(None, {name: x}), frames, repeats)
    # One thread as well: on a busy 2-core box the spinning 2-thread pool can be the slower one.
    s8_1 = session(int8_bytes, threads=1)
    ms8_1 = time_ms(lambda x: s8_1.run(None, {name: x}), frames, repeats)
    # onnxruntime's default, whose u8s8 kernels saturate on x86 without VNNI (gatedepth.ort_options)
    s8_sat = session(int8_bytes, exact_int8=False)
    ms8_sat = time_ms(lambda x: s8_sat.run(None, {name: x}), frames, repeats)
    sat_err = float(np.abs(s8_sat.run(None, {name: frames[0]})[0] - s8.run(None, {name: frames[0]})[0]).max())
    macs = conv_macs(fp32_model, *frames[0].shape[2:])
    conv_ms = conv_time_ms(int8_bytes, frames[0])
    out = {"model": path.name, "ms_onnxruntime_int8": ms8, "ms_onnxruntime_int8_1thread": ms8_1,
           "ms_onnxruntime_int8_saturating": ms8_sat, "saturating_max_abs_diff_m": sat_err,
           "ms_onnxruntime_fp32": ms32, "fps_int8": 1e3 / ms8, "int8_speedup_vs_ort_fp32": ms32 / ms8,
           "conv_gmacs_per_frame": macs / 1e9, "int8_conv_ms": conv_ms,
           "int8_conv_tops": 2.0 * macs / (conv_ms * 1e-3) / 1e12 if np.isfinite(conv_ms) else float("nan"),
           "int8_network_tops": 2.0 * macs / (ms8 * 1e-3) / 1e12}
    if frame_sets:
        both, one = fast_and_shipped_ms(path, frame_sets, repeats), fast_and_shipped_ms(
            path, frame_sets, repeats, threads=1)
        out["ms_decoder_end_to_end"], out["ms_decoder_graph_as_shipped"] = both
        out["ms_decoder_end_to_end_1thread"], out["ms_decoder_graph_as_shipped_1thread"] = one
        out["ms_decoder_without_range_prior"] = decoder_ms(path, frame_sets, repeats, range_prior=False)
        for suffix, threads in (("", 0), ("_1thread", 1)):
            on, last, off = refine_ms(path, frame_sets, repeats, threads)
            out[f"ms_decoder_refined{suffix}"], out[f"ms_decoder_unrefined{suffix}"] = on, off
            out[f"ms_decoder_refined_last_pass{suffix}"] = last
        out["ms_decoder_with_confidence"], out["ms_decoder_without_confidence"] = confidence_ms(
            path, frame_sets, repeats)
    return out


def run(out_dir: Path, frame_sets: list[np.ndarray]) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = bench_frames(frame_sets)
    h, w = frame_sets[0].shape[1:]
    result: dict = {"frame": f"{w}x{h}", "threads": "onnxruntime default (all cores)",
                    "note": "FP32 = the shipped INT8 model with dequantised weights (same network); "
                            "torch eager: `make bench-models` (training side)"}
    for key, path, repeats in (("paper", PAPER_MODEL, 3), ("realtime", REALTIME_MODEL, 15)):
        if not path.exists():
            result[key] = f"skipped: {path} missing (make model)"
            continue
        print(f"bench model {key}: {path.name}", flush=True)
        result[key] = bench_model(path, frames, repeats, frame_sets)
    result["matmulinteger_tops"] = matmul_integer_tops()
    result["cpu_vnni"] = cpu_has_vnni()
    for key in ("paper", "realtime"):
        if isinstance(result.get(key), dict):
            m = result[key]
            m["share_of_matmulinteger_rate"] = m["int8_conv_tops"] / result["matmulinteger_tops"]
    try:
        from gatedepth.visualize import text_picture, write_png

        write_png(out_dir / "model_bench.png", text_picture(summary_text(result)))
    except ImportError:
        pass
    print(summary_text(result))
    return result


def summary_text(r: dict) -> str:
    lines = [f"Gated2Depth generator, {r['frame']} frame, ms per frame (median)"]
    for key in ("paper", "realtime"):
        m = r.get(key)
        if not isinstance(m, dict):
            lines.append(f"{key}: {m}")
            continue
        lines.append(f"{key:9s} ORT FP32 {m['ms_onnxruntime_fp32']:.0f} | "
                     f"ORT INT8 {m['ms_onnxruntime_int8']:.0f} ({m['fps_int8']:.1f} fps) | INT8 vs FP32 "
                     f"{m['int8_speedup_vs_ort_fp32']:.2f}x")
        lines.append(f"{'':9s} ORT INT8 on 1 thread {m['ms_onnxruntime_int8_1thread']:.0f} ms "
                     f"({1e3 / m['ms_onnxruntime_int8_1thread']:.1f} fps)")
        lines.append(f"{'':9s} ORT INT8 without the exact-INT8 key {m['ms_onnxruntime_int8_saturating']:.0f} "
                     f"ms: exact costs {m['ms_onnxruntime_int8'] / m['ms_onnxruntime_int8_saturating']:.2f}x "
                     f"here (CPU VNNI: {r.get('cpu_vnni')}); the depth differs by up to "
                     f"{m['saturating_max_abs_diff_m']:.2f} m")
        if "ms_decoder_end_to_end" in m:
            e2e, e2e1 = m["ms_decoder_end_to_end"], m["ms_decoder_end_to_end_1thread"]
            lines.append(f"{'':9s} runtime decode (raw frames -> metres) {e2e:.0f} ms ({1e3 / e2e:.1f} fps), "
                         f"1 thread {e2e1:.0f} ms ({1e3 / e2e1:.1f} fps)")
            if "ms_decoder_graph_as_shipped" in m:
                full, full1 = m["ms_decoder_graph_as_shipped"], m["ms_decoder_graph_as_shipped_1thread"]
                lines.append(f"{'':9s} the graph as shipped {full:.0f} ms, 1 thread {full1:.0f} ms: the "
                             f"faster equivalent is {full / e2e:.2f}x ({full1 / e2e1:.2f}x on 1 thread)")
            if "ms_decoder_without_range_prior" in m:
                bare = m["ms_decoder_without_range_prior"]
                lines.append(f"{'':9s} without the range prior {bare:.1f} ms: the prior costs "
                             f"{e2e - bare:+.1f} ms ({e2e / bare:.3f}x)")
            if np.isfinite(m.get("ms_decoder_refined", float("nan"))):
                for suffix, label in (("", "all cores"), ("_1thread", "1 thread")):
                    on, off = m[f"ms_decoder_refined{suffix}"], m[f"ms_decoder_unrefined{suffix}"]
                    lines.append(f"{'':9s} depth refinement ({label}, side by side): {on:.0f} against "
                                 f"{off:.0f} ms without, {on - off:+.1f} ms ({on / off:.2f}x)")
                    last = m.get(f"ms_decoder_refined_last_pass{suffix}", float("nan"))
                    if np.isfinite(last):
                        lines.append(f"{'':9s}   its last pass alone {last:.0f} ms: the passes before "
                                     f"it cost {on - last:+.1f} ms ({on / last:.2f}x)")
            if np.isfinite(m.get("ms_decoder_with_confidence", float("nan"))):
                on, off = m["ms_decoder_with_confidence"], m["ms_decoder_without_confidence"]
                lines.append(f"{'':9s} per-pixel confidence (side by side): {on:.0f} against {off:.0f} ms "
                             f"without, {on - off:+.1f} ms ({on / off:.2f}x)")
        lines.append(f"{'':9s} convs {m['conv_gmacs_per_frame']:.1f} GMAC, {m['int8_conv_ms']:.0f} ms -> "
                     f"{m['int8_conv_tops']:.2f} int8 TOPS")
    lines.append(f"MatMulInteger {MATMUL_MKN}: {r['matmulinteger_tops']:.2f} int8 TOPS")
    return "\n".join(lines)
