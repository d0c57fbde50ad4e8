"""ONNX graph rewrites for INT8 speed (no torch needed, so the runtime tests can check them)."""

from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper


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
