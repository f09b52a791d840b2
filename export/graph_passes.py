"""Rewrites of exported ONNX graphs that onnxruntime does not do itself.

`drop_softmax_nan_guards`: torch exports masked attention as
`p = Softmax(s); Where(IsNaN(p), 0, p)`, guarding rows whose every key is masked
(softmax of all -inf is NaN). Each guard costs two extra passes over the
(B, heads, queries, L) attention matrix, about 40% of the completer's kernel time
at L = 5000 in onnxruntime. The completer always attends to a learned null token
that is never masked, so no row is ever fully masked and the guards are dead code
there; the pass is only for graphs where that holds.

`pad_conv_channels`: onnxruntime's CPU convolutions run fastest on channel counts that are
multiples of 8 (its blocked NCHWc layout); a conv reading, say, 38 channels (the residual
completer's head: features, prior, samples' fill, fill, ...) takes a slower path. The pass
pads such a conv's input with zero channels and its weights with zero taps: the same sums,
0.4 ms off the completer's second part on 2 cores (bench/results/completer_parts.md).
"""

from __future__ import annotations

import onnx


def drop_softmax_nan_guards(model: onnx.ModelProto) -> int:
    """Remove every `Where(IsNaN(p), c, p)` with `p` a Softmax output, in place.

    Returns the number of guards removed.
    """
    nodes = list(model.graph.node)
    producer = {out: n for n in nodes for out in n.output}
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for n in nodes:
        for name in n.input:
            consumers.setdefault(name, []).append(n)
    graph_outputs = {o.name for o in model.graph.output}
    removed = []
    for where in nodes:
        if where.op_type != "Where" or len(where.input) != 3:
            continue
        isnan = producer.get(where.input[0])
        if isnan is None or isnan.op_type != "IsNaN":
            continue
        prob = isnan.input[0]
        if where.input[2] != prob or producer.get(prob) is None:
            continue
        if producer[prob].op_type != "Softmax" or where.output[0] in graph_outputs:
            continue
        for consumer in consumers.get(where.output[0], []):
            consumer.input[:] = [
                prob if name == where.output[0] else name for name in consumer.input
            ]
        removed.append(where)
        if all(c is where for c in consumers.get(isnan.output[0], [])):
            removed.append(isnan)
    for n in removed:
        model.graph.node.remove(n)
    # The guards' zero constants (initializers or Constant nodes) are left without a
    # consumer: drop them too, or onnxruntime warns about each at every session start.
    used = {name for n in model.graph.node for name in n.input} | graph_outputs
    for init in [i for i in model.graph.initializer if i.name not in used]:
        model.graph.initializer.remove(init)
    for const in [
        n for n in model.graph.node if n.op_type == "Constant" and not set(n.output) & used
    ]:
        model.graph.node.remove(const)
    return sum(1 for n in removed if n.op_type == "Where")


def pad_conv_channels(model: onnx.ModelProto, multiple: int = 8) -> int:
    """Pad the input of every ungrouped Conv whose weight is an initializer and whose input
    channel count C is above `multiple` and not a multiple of it: a `Pad` of zero channels
    on the input and zero weights for them, in place. Returns the number of convs padded."""
    from collections import Counter

    import numpy as np
    from onnx import helper, numpy_helper

    inits = {i.name: i for i in model.graph.initializer}
    # a weight another node also reads stays as it is (padding it would break that reader)
    readers = Counter(name for n in model.graph.node for name in n.input)
    nodes, padded = [], 0
    for node in model.graph.node:
        weight = inits.get(node.input[1]) if node.op_type == "Conv" else None
        if weight is not None and readers[weight.name] > 1:
            weight = None
        group = next((a.i for a in node.attribute if a.name == "group"), 1)
        if weight is not None and group == 1:
            w = numpy_helper.to_array(weight)
            extra = -w.shape[1] % multiple
            if w.shape[1] > multiple and extra:
                zeros = np.zeros((w.shape[0], extra, *w.shape[2:]), w.dtype)
                weight.CopyFrom(numpy_helper.from_array(np.concatenate([w, zeros], 1), weight.name))
                pads = f"{node.output[0]}_channel_pads"
                rank = w.ndim  # (B, C, spatial...): pad C at its end only
                amounts = np.zeros(2 * rank, np.int64)
                amounts[rank + 1] = extra
                model.graph.initializer.append(numpy_helper.from_array(amounts, pads))
                wide = f"{node.input[0]}_padded_for_{node.output[0]}"
                nodes.append(helper.make_node("Pad", [node.input[0], pads], [wide]))
                node.input[0] = wide
                padded += 1
        nodes.append(node)
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    return padded


def completer_graph_passes(model: onnx.ModelProto) -> int:
    """The texture completer's rewrites (`drop_softmax_nan_guards`, `pad_conv_channels`), in
    place; returns the number of rewrites."""
    return drop_softmax_nan_guards(model) + pad_conv_channels(model)
