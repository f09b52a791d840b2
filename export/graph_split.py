"""An exported graph cut in two at some of its inputs, so the first part can run before those
inputs exist (`split_at_inputs`).

Why: a residual texture completer (`training.texture.completer`) reads its classical fills
(`handtex.completer_inputs`) only in its head, after the transformer, the decoder and the
samples' pull-push. The fills are numpy work on one core; onnxruntime's two threads leave
the other core idle often enough that the fills, computed on a helper thread while the first
part runs, cost almost nothing (`handtex.runtime.models.Models.start_complete`). The two
parts compute exactly the whole graph's nodes, so their composition is the whole graph
(`export.parity.completer_parity` checks it).

The cut: the second part holds every node that depends, directly or through other nodes, on
a `late` input, plus copies of the constant-only nodes it reads (shape constants and the
like, which depend on no input); the first part holds what the second reads from the rest
of the graph, and its outputs are exactly those tensors (the second part's inputs, beside
the late inputs, in the same names).
"""

from __future__ import annotations

from collections.abc import Iterable

import onnx
from onnx import helper, shape_inference


def split_at_inputs(
    model: onnx.ModelProto, late: Iterable[str]
) -> tuple[onnx.ModelProto, onnx.ModelProto]:
    """(first, second): `model` cut before the nodes that read the `late` inputs (module
    docstring). First: the other graph inputs -> the tensors the second reads; second: those
    tensors (and any other graph input it reads) and the late inputs -> the graph's
    outputs. Both keep the model's opsets, IR version and metadata.

    Raises:
        ValueError: a late name is not a graph input, a graph output does not depend on the
            late inputs (the second part would not produce it), or shape inference gives no
            type for a tensor the parts pass.
    """
    late = list(late)
    graph = model.graph
    inputs = [i.name for i in graph.input]
    unknown = sorted(set(late) - set(inputs))
    if unknown:
        raise ValueError(f"not inputs of the graph: {unknown} (its inputs: {inputs})")
    # Tensors that depend on any input (`dynamic`), and on the late inputs (`after`).
    dynamic, after = _reached(graph.node, inputs), _reached(graph.node, late)
    outputs = [o.name for o in graph.output]
    early_outputs = [name for name in outputs if name not in after]
    if early_outputs:
        raise ValueError(f"outputs {early_outputs} do not depend on the late inputs {late}")
    # Nodes by their index (protobuf gives a new wrapper object at each access: no ids).
    nodes = list(graph.node)
    second = {i for i, n in enumerate(nodes) if any(name in after for name in n.output)}
    second |= _static_ancestors(nodes, second, dynamic)
    second_nodes = [n for i, n in enumerate(nodes) if i in second]
    produced_second = {name for n in second_nodes for name in n.output}
    # what the second part reads that it does not make: the cut (graph inputs included,
    # the late ones apart)
    cut = []
    for node in second_nodes:
        for name in node.input:
            if name and name in dynamic and name not in produced_second and name not in late:
                if name not in cut:
                    cut.append(name)
    first_nodes = _needed(nodes, cut, exclude=second - _static(nodes, dynamic))
    typed = shape_inference.infer_shapes(model)
    info = {v.name: v for v in (*typed.graph.value_info, *typed.graph.input, *typed.graph.output)}
    untyped = [name for name in cut if name not in info]
    if untyped:
        raise ValueError(f"shape inference gives no type for the cut's tensors {untyped}")
    first_inputs = [name for name in inputs if name not in late]
    # a graph input the second part reads is fed to it directly, not passed through the first
    passed = [name for name in cut if name not in inputs]
    first = _part(model, first_nodes, first_inputs, passed, info, "first")
    second = _part(model, second_nodes, [*cut, *late], outputs, info, "second")
    return first, second


def _reached(nodes, sources: Iterable[str]) -> set[str]:
    """The tensors that depend on `sources` (themselves included), repeated to a fixed point
    so that the order of the node list does not matter."""
    reached, grew = set(sources), True
    while grew:
        grew = False
        for node in nodes:
            if any(name in reached for name in node.input) and not set(node.output) <= reached:
                reached.update(node.output)
                grew = True
    return reached


def _static(nodes: list, dynamic: set[str]) -> set[int]:
    """Indices of the nodes that depend on no graph input (constants and what is computed
    from them alone)."""
    return {i for i, n in enumerate(nodes) if not any(name in dynamic for name in n.output)}


def _static_ancestors(nodes: list, chosen: set[int], dynamic: set[str]) -> set[int]:
    """Indices of the constant-only nodes that the `chosen` nodes read, directly or through
    other constant-only nodes: the second part gets its own copies."""
    static = _static(nodes, dynamic)
    producer = {name: i for i, n in enumerate(nodes) for name in n.output}
    found: set[int] = set()
    stack = [name for i in chosen for name in nodes[i].input]
    while stack:
        i = producer.get(stack.pop())
        if i is None or i not in static or i in found:
            continue
        found.add(i)
        stack.extend(nodes[i].input)
    return found


def _needed(nodes: list, wanted: list[str], exclude: set[int]) -> list:
    """The nodes (not in `exclude`) that the `wanted` tensors need, in graph order."""
    needed, keep = set(wanted), set()
    for i in range(len(nodes) - 1, -1, -1):
        if i not in exclude and any(name in needed for name in nodes[i].output):
            keep.add(i)
            needed.update(nodes[i].input)
    return [n for i, n in enumerate(nodes) if i in keep]


def _part(model, nodes, inputs, outputs, info, name) -> onnx.ModelProto:
    """A model of `nodes` reading `inputs` and giving `outputs` (value infos from `info`),
    with the initializers they use and `model`'s opsets, IR version and metadata."""
    used = {x for n in nodes for x in n.input}
    graph = helper.make_graph(
        nodes,
        f"{model.graph.name}_{name}",
        [info[i] for i in inputs],
        [info[o] for o in outputs],
        [init for init in model.graph.initializer if init.name in used],
    )
    part = helper.make_model(graph, opset_imports=model.opset_import, ir_version=model.ir_version)
    for prop in model.metadata_props:
        part.metadata_props.add(key=prop.key, value=prop.value)
    onnx.checker.check_model(part)
    return part
