"""An exact data-layout rewrite of the INT8 generators' upsampling for onnxruntime's NHWC kernels.

Export turns each 2x2 stride-2 transposed convolution into a 1x1 convolution and DepthToSpace (CRD),
followed by the concatenation with the skip connection. onnxruntime runs its int8 convolutions in
NHWC, so DepthToSpace and the concatenation (NCHW operators) cost a transpose on each side, and
DepthToSpace itself moves single bytes: 5-6 ms of a 1280x720 frame on one core.

:func:`upsampling_in_nhwc` reorders the 1x1 convolution's output channels from (c, i, j) to
(i, j, c) and does the rearrangement in NHWC (reshape, a transpose that moves rows of 2C bytes,
reshape), the concatenation on the channel axis of NHWC, and one transpose back to the NCHW the
next convolution's node is written in, which onnxruntime cancels against its own. Every value
is moved, none is computed differently: the runtime uses the rewritten graph only where its depth
equals the original's bit for bit (:class:`gatedepth.model_runtime.ModelDecoder`).
"""

from __future__ import annotations

import numpy as np


class LayoutError(RuntimeError):
    """The graph has no upsampling this rewrite knows (or one it cannot prove it keeps exact)."""


def upsampling_in_nhwc(model_bytes: bytes) -> bytes:
    """The model with every DepthToSpace(CRD, 2) + Concat upsampling rewritten; LayoutError if none."""
    import onnx
    from onnx import helper, numpy_helper

    model = onnx.load_from_string(model_bytes)
    g = model.graph
    inits = {t.name: t for t in g.initializer}
    producer = {o: n for n in g.node for o in n.output}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for n in g.node:
        for i in n.input:
            consumers.setdefault(i, []).append(n)

    def value(name: str) -> np.ndarray:
        if name not in inits:
            raise LayoutError(f"{name!r} is not a constant")
        return numpy_helper.to_array(inits[name])

    def sole(tensor: str, op: str) -> onnx.NodeProto:
        users = consumers.get(tensor, [])
        if len(users) != 1 or users[0].op_type != op:
            raise LayoutError(f"{tensor!r} is not read by exactly one {op}")
        return users[0]

    def made_by(tensor: str, op: str) -> onnx.NodeProto:
        node = producer.get(tensor)
        if node is None or node.op_type != op:
            raise LayoutError(f"{tensor!r} is not made by a {op}")
        return node

    replaced: dict[int, list[onnx.NodeProto]] = {}  # id(node) -> nodes in its place ([] = removed)
    for k, d2s in enumerate(n for n in list(g.node) if n.op_type == "DepthToSpace"):
        attrs = {a.name: helper.get_attribute_value(a) for a in d2s.attribute}
        if attrs.get("blocksize") != 2 or attrs.get("mode", b"DCR") != b"CRD":
            continue
        dq_in = made_by(d2s.input[0], "DequantizeLinear")
        q_conv = made_by(dq_in.input[0], "QuantizeLinear")
        conv = made_by(q_conv.input[0], "Conv")
        q_out = sole(d2s.output[0], "QuantizeLinear")
        dq_out = sole(q_out.output[0], "DequantizeLinear")
        cat = sole(dq_out.output[0], "Concat")
        q_cat = sole(cat.output[0], "QuantizeLinear")
        cat_axis = next((a.i for a in cat.attribute if a.name == "axis"), None)
        if len(consumers.get(dq_in.output[0], [])) != 1 or cat_axis != 1 or len(cat.input) != 2:
            raise LayoutError(f"{d2s.name}: not a DepthToSpace feeding a two-input channel concatenation")
        # DepthToSpace must move quantised values unchanged: the same quantisation on both sides
        for a, b in zip(dq_in.input[1:3], q_out.input[1:3], strict=True):
            if not np.array_equal(value(a), value(b)):
                raise LayoutError(f"{d2s.name}: quantised differently before and after")
        skip_dq = made_by(cat.input[1] if cat.input[0] == dq_out.output[0] else cat.input[0],
                          "DequantizeLinear")
        up_first = cat.input[0] == dq_out.output[0]
        w_dq, b_dq = made_by(conv.input[1], "DequantizeLinear"), made_by(conv.input[2], "DequantizeLinear")
        c4 = value(w_dq.input[0]).shape[0]
        if c4 % 4 or value(w_dq.input[0]).shape[2:] != (1, 1):
            raise LayoutError(f"{conv.name}: not a 1x1 convolution with 4C outputs")
        c = c4 // 4
        p = f"/nhwc_up{k}"
        # output channel (i * 2 + j) * C + c takes the old channel c * 4 + i * 2 + j
        order = np.array([ch * 4 + ij for ij in range(4) for ch in range(c)])
        for dq in (w_dq, b_dq):
            for slot, name in enumerate(dq.input):
                a = value(name) if name else np.zeros(())
                if a.ndim == 0 or a.shape[0] != c4:
                    continue  # per-tensor quantisation: nothing to reorder
                own = name if len(consumers.get(name, [])) == 1 else f"{name}{p}"  # shared: a copy
                t = numpy_helper.from_array(np.ascontiguousarray(a[order]), own)
                if own == name:
                    inits[name].CopyFrom(t)
                else:
                    g.initializer.append(t)
                    dq.input[slot] = own
        g.initializer.extend([numpy_helper.from_array(np.array(v, np.int64), p + name) for name, v in
                              (("_split", [0, 0, 0, 2, 2 * c]), ("_hw", [1, 2]), ("_n", [0]),
                               ("_two", [2, 2]), ("_c", [c]))])
        x = q_conv.output[0]
        up = [helper.make_node("Transpose", [x], [p + "_nhwc"], perm=[0, 2, 3, 1]),
              helper.make_node("Shape", [p + "_nhwc"], [p + "_shape"]),
              helper.make_node("Gather", [p + "_shape", p + "_n"], [p + "_N"], axis=0),
              helper.make_node("Gather", [p + "_shape", p + "_hw"], [p + "_HW"], axis=0),
              helper.make_node("Mul", [p + "_HW", p + "_two"], [p + "_HW2"]),
              helper.make_node("Concat", [p + "_N", p + "_HW2", p + "_c"], [p + "_up_shape"], axis=0),
              # (N, h, w, 2, 2C) -> (N, h, 2, w, 2C) -> (N, 2h, 2w, C)
              helper.make_node("Reshape", [p + "_nhwc", p + "_split"], [p + "_rows"]),
              helper.make_node("Transpose", [p + "_rows"], [p + "_interleaved"], perm=[0, 1, 3, 2, 4]),
              helper.make_node("Reshape", [p + "_interleaved", p + "_up_shape"], [p + "_up"]),
              helper.make_node("Transpose", [skip_dq.input[0]], [p + "_skip"], perm=[0, 2, 3, 1]),
              helper.make_node("DequantizeLinear", [p + "_up", *dq_out.input[1:]], [p + "_up_f"]),
              helper.make_node("DequantizeLinear", [p + "_skip", *skip_dq.input[1:]], [p + "_skip_f"]),
              helper.make_node("Concat", [p + "_up_f", p + "_skip_f"] if up_first else
                               [p + "_skip_f", p + "_up_f"], [p + "_cat"], axis=3),
              helper.make_node("QuantizeLinear", [p + "_cat", *q_cat.input[1:]], [p + "_cat_q"]),
              helper.make_node("Transpose", [p + "_cat_q"], [q_cat.output[0]], perm=[0, 3, 1, 2])]
        for node in (dq_in, d2s, q_out, dq_out, cat):
            replaced[id(node)] = []
        replaced[id(q_cat)] = up
    if not replaced:
        raise LayoutError("no DepthToSpace(CRD, 2) upsampling in the graph")
    nodes = [m for n in g.node for m in replaced.get(id(n), [n])]
    del g.node[:]
    g.node.extend(nodes)
    onnx.checker.check_model(model)
    return model.SerializeToString()
