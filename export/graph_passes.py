"""Rewrites of exported ONNX graphs that onnxruntime does not do itself.

`drop_softmax_nan_guards`: torch exports masked attention as
`p = Softmax(s); Where(IsNaN(p), 0, p)`, guarding rows whose every key is masked
(softmax of all -inf is NaN). Each guard costs two extra passes over the
(B, heads, queries, L) attention matrix, about 40% of the completer's kernel time
at L = 5000 in onnxruntime. The completer always attends to a learned null token
that is never masked, so no row is ever fully masked and the guards are dead code
there; the pass is only for graphs where that holds.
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
