"""Weight-only int8: large fp32 weights are stored as int8 with fp32 scales. Embedding tables
stay int8 at run time (Gather the int8 rows and their scales, then Cast -> Mul). MatMul weights are
rebuilt in fp32 by plain ops (Cast -> Mul -> Reshape) that read only initializers, so onnxruntime
folds them once when the session is created and the GEMMs are fp32; or (`matmul="nbits"`) they
stay 8-bit in com.microsoft MatMulNBits nodes.

Scales (symmetric, w ~= q * scale, q in [-127, 127]):
- MatMul weight W (K, N): one scale per output column and per block of `block` rows of K.
  One scale per whole column (block = K) cost too much on MiniLM (word cosine 0.9979 at 64 tokens);
  block 64 keeps sentence and word cosine >= 0.999 (measured: export/tests/test_text_encoder.py).
- Gather table E (V, D): one scale per row (one id's vector).

(`onnxruntime.quantization.quantize_dynamic` also quantises the activations: on MiniLM that cost
sentence cosine 0.94-0.98, see /work/shared/notes/text-encoder.md.)
"""
from __future__ import annotations

import numpy as np
import onnx
from onnx import helper, numpy_helper

from attt2m.models.quant import BLOCK, MIN_ELEMENTS, quantize_blocks, quantize_rows, symmetric   # the one definition of the numbers


MATMUL_MODES = ("folded", "nbits")
INT8_MIN_ELEMENTS = MIN_ELEMENTS   # store_int8's threshold (a test lowers it to reach a tiny model's weights)


def int8_choices(model: onnx.ModelProto, min_elements: int = MIN_ELEMENTS, block: int = BLOCK,
                 ops: tuple[str, ...] = ("MatMul", "Gather")) -> dict[str, str]:
    """The initializers `quantize_weights_int8` stores as int8: name -> "MatMul" (a 2-D weight read
    as MatMul's B, its K a multiple of `block`), "Gather" (a 2-D table read by Gather on axis 0) or,
    when `ops` names it, "Conv" (a Conv's weight, one scale per output channel); fp32 with >=
    min_elements entries."""
    inits = {t.name: t for t in model.graph.initializer}
    chosen: dict[str, str] = {}
    for node in model.graph.node:
        if node.op_type not in ops:
            continue
        name = node.input[0] if node.op_type == "Gather" else node.input[1]
        t = inits.get(name)
        if t is None or t.data_type != onnx.TensorProto.FLOAT or (len(t.dims) != 2 and node.op_type != "Conv"):
            continue
        if int(np.prod(t.dims)) < min_elements or (node.op_type == "MatMul" and t.dims[0] % block):
            continue
        if chosen.get(name, node.op_type) != node.op_type:
            raise ValueError(f"initializer {name!r} is used both as a MatMul weight and a Gather table")
        if node.op_type == "Gather" and any(a.name == "axis" and a.i != 0 for a in node.attribute):
            continue
        chosen[name] = node.op_type
    return chosen


def quantize_channels(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A Conv weight (C_out, ...) -> q int8 of its shape, scale f32 (C_out, 1, ...): one per output channel."""
    return symmetric(w, axis=tuple(range(1, w.ndim)))


def quantize_weights_int8(model: onnx.ModelProto, block: int = BLOCK,
                          min_elements: int = MIN_ELEMENTS, matmul: str = "folded",
                          ops: tuple[str, ...] = ("MatMul", "Gather")) -> onnx.ModelProto:
    """Replace every 2-D fp32 initializer with >= min_elements entries that feeds a MatMul (as B)
    or a Gather (as data) by its int8 form. Returns a new model.

    - Gather tables: the Gather reads the int8 table and the scales with the same indices, then
      Cast -> Mul on the L gathered rows only. The table stays int8 in memory (onnxruntime cannot
      fold it: the indices are an input), and the values equal the fp32-dequantised table's bit for bit.
    - MatMul weights, `matmul="folded"`: Cast -> Mul -> Reshape rebuild the fp32 weight; they read
      only initializers, so onnxruntime folds them to fp32 once at session creation (fp32 GEMM).
      `matmul="nbits"`: com.microsoft MatMulNBits (bits 8, block_size = block, uint8 q + 128 with
      the default zero point 128, the same scales): the weight stays 8-bit in memory, no folding,
      but each run dequantises (slower per run, faster session creation; docs/bench.md)."""
    if matmul not in MATMUL_MODES:
        raise ValueError(f"matmul must be one of {MATMUL_MODES}, not {matmul!r}")
    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    inits = {t.name: t for t in graph.initializer}
    chosen = int8_choices(model, min_elements, block, ops)
    new_nodes = []      # dequantising nodes of folded MatMul weights (prepended)
    replaced = {}       # index of a node in graph.node -> the nodes that take its place
    for name, op in chosen.items():
        w = numpy_helper.to_array(inits[name])
        q, scale = {"MatMul": lambda: quantize_blocks(w, block), "Gather": lambda: quantize_rows(w),
                    "Conv": lambda: quantize_channels(w)}[op]()
        graph.initializer.remove(inits[name])
        if op == "Conv":                      # folded like a MatMul weight; q has the weight's shape
            graph.initializer.extend([numpy_helper.from_array(q, f"{name}_int8"),
                                      numpy_helper.from_array(scale, f"{name}_scale")])
            new_nodes.append(helper.make_node("Cast", [f"{name}_int8"], [f"{name}_q"], to=onnx.TensorProto.FLOAT))
            new_nodes.append(helper.make_node("Mul", [f"{name}_q", f"{name}_scale"], [name]))
        elif op == "Gather":
            graph.initializer.extend([numpy_helper.from_array(q, f"{name}_int8"),
                                      numpy_helper.from_array(scale, f"{name}_scale")])
            users = [i for i, n in enumerate(graph.node) if n.op_type == "Gather" and n.input[0] == name]
            for k, i in enumerate(users):
                node = graph.node[i]
                ids, out, tag = node.input[1], node.output[0], f"{name}_g{k}"
                replaced[i] = [
                    helper.make_node("Gather", [f"{name}_int8", ids], [f"{tag}_q"], axis=0),
                    helper.make_node("Gather", [f"{name}_scale", ids], [f"{tag}_s"], axis=0),
                    helper.make_node("Cast", [f"{tag}_q"], [f"{tag}_qf"], to=onnx.TensorProto.FLOAT),
                    helper.make_node("Mul", [f"{tag}_qf", f"{tag}_s"], [out]),
                ]
        elif matmul == "nbits":
            nb, b, N = q.shape  # (K/block, block, N)
            packed = (q.astype(np.int16) + 128).astype(np.uint8).transpose(2, 0, 1)   # (N, K/block, block)
            graph.initializer.extend([numpy_helper.from_array(np.ascontiguousarray(packed), f"{name}_uint8"),
                                      numpy_helper.from_array(np.ascontiguousarray(scale[:, 0, :].T).reshape(-1),
                                                              f"{name}_scale")])      # (N * K/block,)
            for i in [i for i, n in enumerate(graph.node) if n.op_type == "MatMul" and n.input[1] == name]:
                node = graph.node[i]
                replaced[i] = [helper.make_node(
                    "MatMulNBits", [node.input[0], f"{name}_uint8", f"{name}_scale"], list(node.output),
                    domain="com.microsoft", K=nb * b, N=N, bits=8, block_size=b)]
        else:
            graph.initializer.extend([numpy_helper.from_array(q, f"{name}_int8"),
                                      numpy_helper.from_array(scale, f"{name}_scale"),
                                      numpy_helper.from_array(np.array(w.shape, np.int64), f"{name}_shape")])
            new_nodes.append(helper.make_node("Cast", [f"{name}_int8"], [f"{name}_q"], to=onnx.TensorProto.FLOAT))
            new_nodes.append(helper.make_node("Mul", [f"{name}_q", f"{name}_scale"], [f"{name}_blocks"]))
            new_nodes.append(helper.make_node("Reshape", [f"{name}_blocks", f"{name}_shape"], [name]))
    # Prepend: the dequantised weights must exist before any node reads them (topological order).
    nodes = new_nodes + [m for i, n in enumerate(graph.node) for m in replaced.get(i, [n])]
    del graph.node[:]
    graph.node.extend(nodes)
    if matmul == "nbits" and not any(o.domain == "com.microsoft" for o in model.opset_import):
        model.opset_import.append(helper.make_opsetid("com.microsoft", 1))
    onnx.checker.check_model(model)
    return model


def store_fp16(model: onnx.ModelProto, keep: frozenset[str] = frozenset()) -> onnx.ModelProto:
    """Every fp32 initializer of rank >= 2 (the weights; biases, norms, Mean/Std stay fp32) but those
    named in `keep` stored as fp16 and Cast back to fp32 in the graph (folded by onnxruntime at load:
    fp32 arithmetic on fp16-rounded weights). `round_weights_fp16` gives the PyTorch model the same weights."""
    model = onnx.ModelProto.FromString(model.SerializeToString())
    graph = model.graph
    casts = []
    for t in list(graph.initializer):
        if t.data_type != onnx.TensorProto.FLOAT or len(t.dims) < 2 or t.name in keep:
            continue
        w = numpy_helper.to_array(t)
        graph.initializer.remove(t)
        graph.initializer.append(numpy_helper.from_array(w.astype(np.float16), f"{t.name}_fp16"))
        casts.append(helper.make_node("Cast", [f"{t.name}_fp16"], [t.name], to=onnx.TensorProto.FLOAT))
    nodes = casts + list(graph.node)
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model)
    return model


def round_weights_fp16(module) -> None:
    """In place: every float parameter / buffer of rank >= 2 rounded to fp16 and back (what
    `store_fp16` does to the exported graph)."""
    import torch

    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            if t.is_floating_point() and t.dim() >= 2:
                t.copy_(t.half().float())


def store_int8(model: onnx.ModelProto, min_elements: int | None = None,
               ops: tuple[str, ...] = ("MatMul", "Gather")) -> tuple[onnx.ModelProto, dict[str, tuple[str, np.ndarray]]]:
    """A graph's storage for `--graph-weights int8`: its large weights of `ops` int8
    (`quantize_weights_int8`, folded), then every fp32 tensor of rank >= 2, the int8 scales
    included, fp16 (`store_fp16`): a weight is q * fp16(scale). -> the new model, and {name: (op,
    fp32 weight)} of the weights made int8, for `round_weights_like` to give PyTorch the same values."""
    n = INT8_MIN_ELEMENTS if min_elements is None else min_elements
    chosen = int8_choices(model, n, ops=ops)
    inits = {t.name: t for t in model.graph.initializer}
    originals = {name: (op, numpy_helper.to_array(inits[name]).copy()) for name, op in chosen.items()}
    return store_fp16(quantize_weights_int8(model, min_elements=n, ops=ops)), originals


def int8_values(op: str, w: np.ndarray) -> np.ndarray:
    """What a `store_int8` graph computes for the weight w of `op`: q * fp16(scale), in fp32."""
    q, scale = {"MatMul": quantize_blocks, "Gather": quantize_rows, "Conv": quantize_channels}[op](w)
    return (q.astype(np.float32) * scale.astype(np.float16).astype(np.float32)).reshape(w.shape)


def round_weights_like(module, originals: dict[str, tuple[str, np.ndarray]]) -> None:
    """In place, what `store_int8` (or, with no int8 weights, `store_fp16`) did to the graphs exported
    from `module`: a parameter that a graph holds as an int8 weight (a MatMul's B is a Linear's weight
    transposed, a Gather table or a Conv weight the parameter itself; matched by value) takes its
    `int8_values`, every other float tensor of rank >= 2 is rounded to fp16 (`round_weights_fp16`).
    A weight that matches no parameter raises."""
    import torch

    wanted: dict = {}                                   # (op, bytes) -> (names, values): graphs may share a weight
    for name, (op, w) in originals.items():
        names, _ = wanted.setdefault((op, w.tobytes()), ([], int8_values(op, w)))
        names.append(name)
    found: dict[str, torch.Tensor] = {}
    with torch.no_grad():
        for t in list(module.parameters()) + list(module.buffers()):
            if not (t.is_floating_point() and t.dim() >= 2):
                continue
            a = t.detach().cpu().numpy().astype(np.float32)
            keys = [("Gather", a.tobytes()), ("Conv", a.tobytes())]
            if a.ndim == 2:
                keys.insert(0, ("MatMul", np.ascontiguousarray(a.T).tobytes()))
            for op, key in keys:
                if (op, key) in wanted:
                    names, deq = wanted[(op, key)]
                    found.update({name: t for name in names})
                    t.copy_(torch.from_numpy(np.ascontiguousarray(deq.T if op == "MatMul" else deq)))
                    break
            else:
                t.copy_(t.half().float())
    missing = sorted(set(originals) - set(found))
    if missing:
        raise ValueError(f"int8 weights that match no parameter of {type(module).__name__}: {missing[:5]}")
