"""The generator's fixed input transform in C, read off the shipped model's own graph.

Both shipped networks start with a parameter-free transform (training's ``GatedInput``): slice
ratios and a log total level, quantised to 8 bit in front of the first convolution. In the INT8
graph that is a dozen full-resolution onnxruntime steps, about 10 ms of a 1280x720 frame on one
core, after the runtime's own normalisation pass. ``libgdinput.so`` (``firmware/src/gated_input.c``)
does normalisation and transform in one pass on the raw frames.

Nothing is re-implemented from the training code: :func:`cut_model` finds the transform in the
model's graph, in one of its two forms, and needs the onnx package:
- float (``FLOAT_SUM``, what ``gatedepth_train.quantize`` makes): the transform in float32 and one
  quantisation, into the first convolution's tensor. The C code repeats the float operations; only
  the log level comes from the graph, as the 256 sums where its byte steps up, found by bisection
  on the graph's own nodes and checked on every sum the camera's whole-number DN can give.
- quantised sum (``QUANTISED_SUM``, earlier models; ``quantize_int8(..., quantise_input=True)`` makes one
  for the tests): the sum and the ratios quantised on the way.
  :func:`read_tables` tabulates every later step by running the graph's own nodes on all 256
  quantised values (the log level and the ratios' divisor depend on the quantised sum alone, the
  concatenation's requantisation on one quantised value alone).
Both with onnxruntime alone. What remains of the graph is a model whose input is the first
convolution's uint8 tensor. :mod:`gatedepth.fast_graph` prepares the cut where onnx is installed, and
:class:`gatedepth.model_runtime.ModelDecoder` uses it only where it gives the full graph's depth bit
for bit on its check frames, and the full graph otherwise.
"""

from __future__ import annotations

import ctypes
import errno
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from gatedepth import native

LIB_NAME = "libgdinput.so"
ENV = "GATEDEPTH_INPUT_LIB"
LEVELS = 1024  # GD_INPUT_LEVELS: normalised slice values with whole-number dark levels
LOOKUP_BYTES = 256 * LEVELS  # GD_INPUT_LOOKUP_BYTES
INPUT_NAME = "gated_u8"  # the cut model's input: (N, H, W, 4) uint8, the first convolution's tensor
QUANTISED_SUM, FLOAT_SUM = 0, 1  # enum gd_input_form


class GatedInputError(RuntimeError):
    """The model's graph does not hold the transform this code knows, or the library is unusable."""


class _Tables(ctypes.Structure):
    """Mirror of ``struct gd_input_tables`` (gated_input.h); its size is checked against the C one."""

    _fields_ = [("form", ctypes.c_int32),
                ("sum_scale", ctypes.c_float), ("sum_zero", ctypes.c_int32),
                ("ratio_scale", ctypes.c_float), ("ratio_zero", ctypes.c_int32),
                ("ratio_nan", ctypes.c_int32), ("divisor", ctypes.c_float * 256),
                ("ratio_out", ctypes.c_uint8 * 256), ("level_out", ctypes.c_uint8 * 256),
                ("eps", ctypes.c_float), ("out_scale", ctypes.c_float), ("out_zero", ctypes.c_int32),
                ("level_from", ctypes.c_float * 256)]


def _zeros(dtype: type, n: int = 256) -> np.ndarray:
    return np.zeros(n, dtype)


@dataclass(frozen=True)
class InputTables:
    form: int
    # quantised-sum form
    sum_scale: float = 0.0
    sum_zero: int = 0
    ratio_scale: float = 0.0
    ratio_zero: int = 0
    ratio_nan: int = 0
    divisor: np.ndarray = field(default_factory=lambda: _zeros(np.float32))  # by quantised sum
    # quantised ratio -> channels 0..2; quantised sum -> channel 3
    ratio_out: np.ndarray = field(default_factory=lambda: _zeros(np.uint8))
    level_out: np.ndarray = field(default_factory=lambda: _zeros(np.uint8))
    # float form; level_from[q]: the smallest sum whose level byte is q or more ([0] -inf, +inf: none)
    eps: float = 0.0
    out_scale: float = 0.0
    out_zero: int = 0
    level_from: np.ndarray = field(default_factory=lambda: _zeros(np.float32))

    def as_struct(self) -> _Tables:
        t = _Tables(form=self.form, sum_scale=self.sum_scale, sum_zero=self.sum_zero,
                    ratio_scale=self.ratio_scale, ratio_zero=self.ratio_zero, ratio_nan=self.ratio_nan,
                    eps=self.eps, out_scale=self.out_scale, out_zero=self.out_zero)
        for name, dtype in (("divisor", np.float32), ("ratio_out", np.uint8), ("level_out", np.uint8),
                            ("level_from", np.float32)):
            src = np.ascontiguousarray(getattr(self, name), dtype)
            if src.shape != (256,):
                raise GatedInputError(f"input tables: {name} holds {src.size} values, expected 256")
            ctypes.memmove(getattr(t, name), src.ctypes.data, src.nbytes)
        return t


@dataclass(frozen=True)
class InputCut:
    """The input transform cut out of a model: ``part``, every step the C code does not repeat, as a
    graph for onnxruntime, and the quantisations' parameters.

    Float form: ``part`` reads ``x`` (N,3,H,W) float32, the clipped slices, and gives ``cat``
    (N,4,H,W) uint8; ``eps`` is the ratios' divisor's constant, ``out_scale``/``out_zero`` the one
    quantisation. Quantised-sum form: ``part`` reads ``sum_q`` (N,1,H,W) and ``ratio_q`` (N,3,H,W)
    uint8, ``nan`` (n) float32 and gives ``cat``, ``divisor`` (N,1,H,W) float32 and ``nan_q`` (n)
    uint8: every step after the two per-pixel quantisations, and the ratios' quantiser."""

    part: bytes
    form: int = QUANTISED_SUM
    sum_scale: float = 0.0
    sum_zero: int = 0
    ratio_scale: float = 0.0
    ratio_zero: int = 0
    eps: float = 0.0
    out_scale: float = 0.0
    out_zero: int = 0


def find_library() -> Path | None:
    return native.find_library(LIB_NAME, ENV)


@lru_cache(maxsize=4)
def _load_library(path: Path) -> ctypes.CDLL:
    vp = ctypes.c_void_p
    return native.load_checked(
        path, LIB_NAME, {"gd_gated_input": ([vp, vp, ctypes.c_size_t, vp, vp, vp, vp], ctypes.c_int),
                         "gd_gated_input_lookup_table": ([vp, vp], ctypes.c_int)},
        "gd_gated_input_tables_size", "struct gd_input_tables", _Tables, GatedInputError)


class NativeInput:
    """Raw (3, H, W) uint16 slices (+ ambient) -> (H, W, 4) uint8, the cut model's input."""

    def __init__(self, tables: InputTables, dark_levels: tuple[float, ...], lib_path: Path) -> None:
        self.lib = _load_library(lib_path)
        self.lib_path = lib_path
        self._tables = tables.as_struct()  # kept alive: the C code reads it on every call
        d = [float(x) for x in dark_levels]
        if len(d) not in (3, 4):
            raise GatedInputError(f"dark_levels must hold 3 or 4 values, got {len(d)}")
        self._dark = np.asarray(d if len(d) == 4 else d + [d[0]], dtype=np.float32)  # as normalise() does
        self._lookup = None  # whole-number dark levels (the camera's): table lookups for arithmetic
        if all(float(x).is_integer() and abs(x) < 65536 for x in self._dark):
            self._lookup = np.empty(LOOKUP_BYTES, dtype=np.uint8)
            if self.lib.gd_gated_input_lookup_table(ctypes.addressof(self._tables),
                                                    self._lookup.ctypes.data) != 0:
                raise GatedInputError("gd_gated_input_lookup_table: the tables are not valid (an unknown "
                                      "form, a scale or eps that is not positive, a zero point outside "
                                      "0..255, or level thresholds that decrease)")

    def __call__(self, slices: np.ndarray, ambient: np.ndarray | None) -> np.ndarray:
        s = np.ascontiguousarray(slices, dtype=np.uint16)
        if s.ndim != 3 or s.shape[0] != 3:
            raise ValueError(f"slices must be (3, H, W), got shape {s.shape}")
        a = None
        if ambient is not None:
            a = np.ascontiguousarray(ambient, dtype=np.uint16)
            if a.shape != s.shape[1:]:
                raise ValueError(f"ambient must be {s.shape[1:]} like the slices, got {a.shape}")
        out = np.empty((*s.shape[1:], 4), dtype=np.uint8)
        rc = self.lib.gd_gated_input(s.ctypes.data, a.ctypes.data if a is not None else None,
                                     s.shape[1] * s.shape[2], self._dark.ctypes.data,
                                     ctypes.addressof(self._tables),
                                     self._lookup.ctypes.data if self._lookup is not None else None,
                                     out.ctypes.data)
        if rc != 0:
            err = ctypes.get_errno()
            why = (" (no pixels, tables that are not valid, or dark levels not whole numbers with the "
                   "lookup table)") if err == errno.EINVAL else ""
            raise GatedInputError(f"gd_gated_input: {os.strerror(err) if err else 'failed'}{why}")
        return out


def nodes_for(graph, outputs: list[str], stop: set[str]) -> list:  # noqa: ANN001 (onnx types)
    """The graph's nodes needed for ``outputs`` when the tensors in ``stop`` are given, in graph order."""
    producer = {o: n for n in graph.node for o in n.output}
    need: set[int] = set()
    stack, seen = list(outputs), set()
    while stack:
        t = stack.pop()
        if t in stop or t in seen:
            continue
        seen.add(t)
        node = producer.get(t)
        if node is not None and id(node) not in need:
            need.add(id(node))
            stack.extend(node.input)
    return [n for n in graph.node if id(n) in need]


def _model_of(model, nodes: list, inputs: list, outputs: list, extra: list | None = None) -> bytes:  # noqa: ANN001
    """A model of ``nodes`` with the initializers of ``model`` they read (and ``extra`` ones)."""
    import onnx
    from onnx import helper

    read = {i for n in nodes for i in n.input}
    graph = helper.make_graph(nodes, "part", inputs, outputs,
                              [t for t in model.graph.initializer if t.name in read] + (extra or []))
    part = helper.make_model(graph, opset_imports=list(model.opset_import), ir_version=model.ir_version)
    onnx.checker.check_model(part)
    return part.SerializeToString()


def cut_model(model_bytes: bytes) -> tuple[InputCut, bytes]:
    """The model's input transform cut out of its graph, and the rest of the graph (input
    ``gated_u8``, (N, H, W, 4) uint8, transposed to the graph's NCHW by its first node, which
    onnxruntime cancels against its own transpose in front of the NHWC int8 convolution). Needs the
    onnx package; GatedInputError if the graph does not start with that transform."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    model = onnx.load_from_string(model_bytes)
    g = model.graph
    init = {t.name: numpy_helper.to_array(t) for t in g.initializer}
    consumers: dict[str, list] = {}
    for n in g.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)

    def only(tensor: str, op: str) -> onnx.NodeProto:
        return _only(consumers, tensor, op)

    def scalar(name: str) -> float:
        if name not in init or init[name].size != 1:
            raise GatedInputError(f"input transform not found: {name!r} is not a constant scalar")
        return float(init[name].reshape(()))

    if len(g.input) != 1:
        raise GatedInputError(f"the model has {len(g.input)} inputs, the transform needs one")
    x = g.input[0].name
    clip = only(x, "Clip")
    if len(clip.input) < 2 or scalar(clip.input[1]) != 0.0 or (len(clip.input) > 2 and clip.input[2]):
        raise GatedInputError("input transform not found: the first Clip is not max(x, 0)")
    reduce = only(clip.output[0], "ReduceSum")
    axes = init.get(reduce.input[1]) if len(reduce.input) > 1 else None
    keep = next((a.i for a in reduce.attribute if a.name == "keepdims"), 1)
    if axes is None or axes.tolist() != [1] or keep != 1:
        raise GatedInputError("input transform not found: the sum is not over the slices")
    if not [n for n in consumers.get(reduce.output[0], []) if n.op_type == "QuantizeLinear"]:
        return _cut_float(model, init, consumers, clip, reduce, scalar)
    q_sum = only(reduce.output[0], "QuantizeLinear")
    div = only(clip.output[0], "Div")
    if div.input[0] != clip.output[0]:
        raise GatedInputError("input transform not found: the ratios do not divide the slices")
    q_ratio = only(div.output[0], "QuantizeLinear")
    # the stem's input: the quantised concatenation, read by one DequantizeLinear into a Conv
    concat = only(only(q_ratio.output[0], "DequantizeLinear").output[0], "Concat")
    q_cat = only(concat.output[0], "QuantizeLinear")
    cat = q_cat.output[0]
    if not consumers.get(cat) or any(n.op_type != "DequantizeLinear" for n in consumers[cat]):
        raise GatedInputError("input transform not found: the concatenation does not feed the network")
    sum_t, ratio_t, div_t = q_sum.output[0], q_ratio.output[0], div.input[1]

    u8, f32 = TensorProto.UINT8, TensorProto.FLOAT
    part_nodes = nodes_for(g, [cat, div_t], {sum_t, ratio_t})
    if any(x in n.input for n in part_nodes):
        raise GatedInputError("input transform not found: its later steps read the raw input directly")
    ratio_scale, ratio_zero = scalar(q_ratio.input[1]), _zero_point(q_ratio, init)
    # fixed names outside, the graph's own inside; and what its quantiser makes of 0 / 0 (a dark
    # pixel: every slice and the divisor 0) from the same QuantizeLinear as the ratios'
    part_nodes = [helper.make_node("Identity", ["sum_q"], [sum_t]),
                  helper.make_node("Identity", ["ratio_q"], [ratio_t]), *part_nodes,
                  helper.make_node("Identity", [cat], ["cat"]),
                  helper.make_node("Identity", [div_t], ["divisor"]),
                  helper.make_node("QuantizeLinear", ["nan", "nan_scale", "nan_zero"], ["nan_q"])]
    part = _model_of(model, part_nodes,
                     [helper.make_tensor_value_info("sum_q", u8, ["N", 1, "H", "W"]),
                      helper.make_tensor_value_info("ratio_q", u8, ["N", 3, "H", "W"]),
                      helper.make_tensor_value_info("nan", f32, ["n"])],
                     [helper.make_tensor_value_info("cat", u8, ["N", 4, "H", "W"]),
                      helper.make_tensor_value_info("divisor", f32, ["N", 1, "H", "W"]),
                      helper.make_tensor_value_info("nan_q", u8, ["n"])],
                     [numpy_helper.from_array(np.asarray(ratio_scale, np.float32), "nan_scale"),
                      numpy_helper.from_array(np.asarray(ratio_zero, np.uint8), "nan_zero")])
    cut = InputCut(part=part, form=QUANTISED_SUM, sum_scale=scalar(q_sum.input[1]),
                   sum_zero=_zero_point(q_sum, init), ratio_scale=ratio_scale, ratio_zero=ratio_zero)
    return cut, _rest_of(model, cat)


def _only(consumers: dict, tensor: str, op: str):  # noqa: ANN202 (onnx types)
    found = [n for n in consumers.get(tensor, []) if n.op_type == op]
    if len(found) != 1:
        raise GatedInputError(f"input transform not found: {len(found)} {op} nodes read {tensor!r}")
    return found[0]


def _zero_point(q, init: dict) -> int:  # noqa: ANN001 (onnx types)
    if len(q.input) < 3 or not q.input[2]:
        return 0
    if q.input[2] not in init or init[q.input[2]].dtype != np.uint8 or init[q.input[2]].size != 1:
        raise GatedInputError(f"input transform not found: {q.output[0]!r} is not quantised to uint8")
    return int(init[q.input[2]].reshape(()))


def _rest_of(model, cat: str) -> bytes:  # noqa: ANN001
    """The network after the transform, reading ``gated_u8`` (N, H, W, 4) in place of ``cat``."""
    from onnx import TensorProto, helper

    g = model.graph
    rest = [helper.make_node("Transpose", [INPUT_NAME], [cat], name="gated_u8_to_nchw", perm=[0, 3, 1, 2])]
    rest += nodes_for(g, [o.name for o in g.output], {cat})
    if any(g.input[0].name in n.input for n in rest):
        raise GatedInputError("input transform not found: the network reads the raw input past it")
    return _model_of(model, rest, [helper.make_tensor_value_info(INPUT_NAME, TensorProto.UINT8,
                                                                   ["N", "H", "W", 4])], list(g.output))


def _cut_float(model, init: dict, consumers: dict, clip, reduce, scalar) -> tuple[InputCut, bytes]:  # noqa: ANN001
    """The float form: slices / (sum + eps) and a level of the sum alone, concatenated in that
    order and quantised once into the tensor that only the network's DequantizeLinear nodes read.
    ``init``, ``consumers`` and ``scalar`` are :func:`cut_model`'s."""
    from onnx import TensorProto, helper

    g = model.graph
    producer = {o: n for n in g.node for o in n.output}
    x, clip_t, sum_t = g.input[0].name, clip.output[0], reduce.output[0]

    def only(tensor: str, op: str):  # noqa: ANN202
        return _only(consumers, tensor, op)

    div = only(clip_t, "Div")
    add = producer.get(div.input[1])
    if div.input[0] != clip_t or add is None or add.op_type != "Add" or sum_t not in add.input:
        raise GatedInputError("input transform not found: the ratios do not divide the slices by sum + eps")
    eps = scalar(next(i for i in add.input if i != sum_t))
    if not (np.isfinite(eps) and eps > 0):
        raise GatedInputError(f"input transform not found: the ratios' eps is {eps}, not positive")
    concat = only(div.output[0], "Concat")
    axis = next((a.i for a in concat.attribute if a.name == "axis"), None)
    if axis != 1 or len(concat.input) != 2 or concat.input[0] != div.output[0]:
        raise GatedInputError("input transform not found: the concatenation is not (ratios, level)")
    level = nodes_for(g, [concat.input[1]], {sum_t})
    if any(clip_t in n.input or x in n.input for n in level):
        raise GatedInputError("input transform not found: the level reads more than the sum")
    q_cat = only(concat.output[0], "QuantizeLinear")
    cat = q_cat.output[0]
    if not consumers.get(cat) or any(n.op_type != "DequantizeLinear" for n in consumers[cat]):
        raise GatedInputError("input transform not found: the concatenation does not feed the network")
    part_nodes = nodes_for(g, [cat], {clip_t})
    if any(x in n.input for n in part_nodes):
        raise GatedInputError("input transform not found: its later steps read the raw input directly")
    part_nodes = [helper.make_node("Identity", ["x"], [clip_t]), *part_nodes,
                  helper.make_node("Identity", [cat], ["cat"])]
    part = _model_of(model, part_nodes,
                     [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 3, "H", "W"])],
                     [helper.make_tensor_value_info("cat", TensorProto.UINT8, ["N", 4, "H", "W"])])
    cut = InputCut(part=part, form=FLOAT_SUM, eps=eps, out_scale=scalar(q_cat.input[1]),
                   out_zero=_zero_point(q_cat, init))
    return cut, _rest_of(model, cat)


def read_tables(cut: InputCut, session_options: object = None) -> InputTables:
    """The tables, read off the cut's part graph by onnxruntime (no onnx package needed)."""
    import onnxruntime as ort

    try:
        sess = ort.InferenceSession(cut.part, sess_options=session_options,
                                    providers=["CPUExecutionProvider"])
        if cut.form == FLOAT_SUM:
            return _float_tables(sess, cut)
        if cut.form != QUANTISED_SUM:
            raise GatedInputError(f"input transform: unknown form {cut.form}")
        return _quantised_sum_tables(sess, cut)
    except GatedInputError:
        raise
    except Exception as exc:  # onnxruntime raises its own types
        raise GatedInputError(f"input transform: its part graph does not run ({exc})") from exc


def _quantised_sum_tables(sess, cut: InputCut) -> InputTables:  # noqa: ANN001
    """Every later step run on all 256 quantised values, each in many positions."""
    reps = 64  # every value in many positions: vector bodies and tails of the kernels alike
    values = np.tile(np.arange(256, dtype=np.uint8), reps).reshape(1, 1, 1, -1)
    out_cat, out_div, out_nan = sess.run(None, {"sum_q": values, "ratio_q": np.repeat(values, 3, axis=1),
                                                 "nan": np.full(64, np.nan, np.float32)})
    if out_cat.shape[:2] != (1, 4):
        raise GatedInputError(f"input transform: {out_cat.shape[1]} channels, expected 4")
    per_value = out_cat[0, :, 0].reshape(4, reps, 256)
    div_values = np.asarray(out_div, np.float32).reshape(reps, 256)
    if not ((per_value == per_value[:, :1]).all() and (div_values == div_values[:1]).all()
            and (per_value[:3] == per_value[:1]).all() and (out_nan == out_nan[0]).all()):
        raise GatedInputError("input transform: a tabulated step depends on more than its own value")
    return InputTables(
        form=QUANTISED_SUM, sum_scale=cut.sum_scale, sum_zero=cut.sum_zero, ratio_scale=cut.ratio_scale,
        ratio_zero=cut.ratio_zero, ratio_nan=int(out_nan[0]), divisor=div_values[0].copy(),
        ratio_out=per_value[0, 0].copy(), level_out=per_value[3, 0].copy())


def whole_dn_sums() -> np.ndarray:
    """Every float32 sum (c0 + c1) + c2 of three slices a whole number of DN (0..1023) above dark:
    8216 values, the only sums the camera's frames give."""
    v = np.arange(LEVELS, dtype=np.float32) / np.float32(1023.0)
    pairs = np.unique(np.add.outer(v, v))
    return np.unique(np.add.outer(pairs, v))


def _quantise(v: np.ndarray, scale: float, zero: int) -> np.ndarray:
    """onnxruntime's QuantizeLinear to uint8 as gated_input.c does it: divide, saturate, round even."""
    q = np.clip(v / np.float32(scale), np.float32(-zero), np.float32(255 - zero))
    return (np.rint(q).astype(np.int32) + zero).astype(np.uint8)


def _float_tables(sess, cut: InputCut) -> InputTables:  # noqa: ANN001
    """The sums where the level byte steps up, by bisection on the part graph (a pixel (s, 0, 0)
    has the sum s); then the C code's arithmetic against the graph on every whole-DN sum and on
    random pixels, so that tables that would not give the graph's bytes are refused here."""
    reps = 16  # every value in several positions: vector bodies and tails of the kernels alike

    def cat_of(x: np.ndarray) -> np.ndarray:  # (3, n) float32 pixels -> (4, n) bytes
        n = x.shape[1]
        out = sess.run(None, {"x": np.tile(x, reps).reshape(1, 3, 1, reps * n)})[0]
        if out.shape[:2] != (1, 4):
            raise GatedInputError(f"input transform: {out.shape[1]} channels, expected 4")
        per = out[0, :, 0].reshape(4, reps, n)
        if not (per == per[:, :1]).all():
            raise GatedInputError("input transform: a pixel's bytes depend on where it is in the frame")
        return per[:, 0]

    def level_of(sums: np.ndarray) -> np.ndarray:
        x = np.zeros((3, sums.size), np.float32)
        x[0] = sums
        return cat_of(x)[3].astype(np.int32)

    top = np.float32(3.0)  # three slices at full scale
    q = np.arange(1, 256)
    b0, b_top = level_of(np.array([0.0, top], np.float32))
    lo = np.zeros(q.size, np.int64)  # float32 bit patterns: level below q at lo, q or more at hi
    hi = np.full(q.size, np.array(top).view(np.int32), np.int64)
    todo = (q > b0) & (q <= b_top)
    while ((hi - lo > 1) & todo).any():
        mid = (lo + hi) // 2
        up = level_of(mid.astype(np.int32).view(np.float32)) >= q
        lo, hi = np.where(todo & ~up, mid, lo), np.where(todo & up, mid, hi)
    level_from = np.concatenate([[-np.inf], np.where(q <= b0, -np.inf, np.where(q > b_top, np.inf,
                                                     hi.astype(np.int32).view(np.float32)))])
    level_from = level_from.astype(np.float32)
    tables = InputTables(form=FLOAT_SUM, eps=cut.eps, out_scale=cut.out_scale, out_zero=cut.out_zero,
                         level_from=level_from)
    sums = whole_dn_sums()
    if not np.array_equal(level_of(sums), np.searchsorted(level_from, sums, side="right") - 1):
        raise GatedInputError("input transform: the graph's level is not a nondecreasing function of the sum")
    rng = np.random.default_rng(0)
    x = rng.integers(0, LEVELS, (3, 4096)).astype(np.float32) / np.float32(1023.0)
    x[:, :3] = [[0, 1, 0], [0, 1, 0], [0, 1, 1]]  # dark, saturated, two slices saturated
    s = (x[0] + x[1]) + x[2]
    want = np.concatenate([_quantise(x / (s + np.float32(cut.eps)), cut.out_scale, cut.out_zero),
                           (np.searchsorted(level_from, s, side="right") - 1).astype(np.uint8)[None]])
    if not np.array_equal(cat_of(x), want):
        raise GatedInputError("input transform: the graph's ratios are not slice / (sum + eps) quantised "
                              f"with scale {cut.out_scale:g} and zero point {cut.out_zero}")
    return tables
