"""Prepared graphs: the session onnxruntime would build from an exported graph, built once at export.

An exported graph stores its weights small (int8 with fp16 scales, fp16: `quantize.store_int8`) and
rebuilds them in fp32 with Cast / Mul / Reshape nodes that onnxruntime folds when it opens the
session, after its graph optimisations. On a first visit that work is most of a session's creation in
WebAssembly. A prepared graph is the same graph after onnxruntime's optimisations (level EXTENDED:
the fusions and the constant folding, not the CPU-specific layouts), opened with the optimiser off;
its folded fp32 weights are external data, rebuilt by the loader from a weights file that keeps
them small:

    X.onnx      the optimised graph; each folded weight an external tensor of the virtual file
                `X.fp32` (offset, length), in the order of the blocks
    X.weights   the blocks, one after the other, each 4-byte aligned:
                {kind: "i8", shape: [A, B, C]}: q int8 (A, B, C), then s fp32 (A, C):
                                                 w[a, b, c] = fp32(q[a, b, c] * s[a, c])
                {kind: "f16", shape: [n]}:       n fp16 values: w = fp32(v)

Both are exact in fp32 (one rounding of a product of an int8 and an fp32; fp16 -> fp32 is exact), so
the rebuilt weights are the ones onnxruntime folds, bit for bit, and the session computes what the
exported graph computes (tests: python/tests/test_prepare.py; the web's golden tests)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import numpy_helper

from attt2m.manifest import GRAPH_KEYS

MIN_EXTERNAL = 1024          # folded weights with fewer entries stay in the graph


def _sources(model: onnx.ModelProto) -> dict[str, tuple]:
    """name of a folded weight -> ("i8", q, s) or ("f16", v), from the exported graph's dequantising nodes."""
    inits = {t.name: t for t in model.graph.initializer}
    made = {o: n for n in model.graph.node for o in n.output}
    used_by: dict[str, list] = {}
    for n in model.graph.node:
        for i in n.input:
            used_by.setdefault(i, []).append(n)

    def const(name: str) -> np.ndarray | None:            # an initializer, or Cast(fp16 initializer)
        if name in inits:
            return numpy_helper.to_array(inits[name])
        n = made.get(name)
        if n is not None and n.op_type == "Cast" and n.input[0] in inits:
            return numpy_helper.to_array(inits[n.input[0]]).astype(np.float32)
        return None

    out = {}
    for n in model.graph.node:
        if n.op_type == "Cast" and n.input[0] in inits:
            src = numpy_helper.to_array(inits[n.input[0]])
            if src.dtype == np.float16:
                out[n.output[0]] = ("f16", src)
        if n.op_type != "Mul":
            continue
        cast = made.get(n.input[0])
        if cast is None or cast.op_type != "Cast" or cast.input[0] not in inits:
            continue
        q, s = numpy_helper.to_array(inits[cast.input[0]]), const(n.input[1])
        if q.dtype != np.int8 or s is None or s.ndim != q.ndim:
            continue
        ones = [i for i in range(q.ndim) if s.shape[i] == 1 and q.shape[i] != 1]
        if not ones or ones != list(range(ones[0], ones[-1] + 1)) or \
                any(s.shape[i] != q.shape[i] for i in range(q.ndim) if i not in ones):
            continue                                      # scales broadcast over one run of axes only
        A, B = int(np.prod(q.shape[:ones[0]])), int(np.prod(q.shape[ones[0]:ones[-1] + 1]))
        block = ("i8", q.reshape(A, B, -1), s.reshape(A, 1, -1))
        out[n.output[0]] = block
        after = used_by.get(n.output[0], [])
        if len(after) == 1 and after[0].op_type == "Reshape":
            out[after[0].output[0]] = block
    return out


def _value(block: tuple) -> np.ndarray:
    return (block[1].astype(np.float32) * block[2]).reshape(-1) if block[0] == "i8" else block[1].astype(np.float32).reshape(-1)


def optimise(model: onnx.ModelProto) -> onnx.ModelProto:
    """onnxruntime's graph optimisations at level EXTENDED, as a model (constant folding included)."""
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as work:
        so = ort.SessionOptions()
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        so.optimized_model_filepath = str(Path(work) / "opt.onnx")
        ort.InferenceSession(model.SerializeToString(), so, providers=["CPUExecutionProvider"])
        return onnx.load(so.optimized_model_filepath)


def prepare(graph: Path) -> tuple[Path, dict]:
    """Rewrite `graph` (X.onnx) in place as a prepared graph and write X.weights beside it.
    Returns (the weights file, the manifest's `external` and `blocks` for it)."""
    graph = Path(graph)
    src = onnx.load(str(graph))
    sources = _sources(src)
    opt = optimise(src)
    virtual = graph.with_suffix(".fp32").name
    chunks, blocks, offset = [], [], 0
    for t in opt.graph.initializer:
        if t.data_type != onnx.TensorProto.FLOAT or t.name not in sources:
            continue
        block = sources[t.name]
        value = numpy_helper.to_array(t).reshape(-1)
        if value.size < MIN_EXTERNAL or not np.array_equal(value.view(np.uint32), _value(block).view(np.uint32)):
            continue                                      # not the exported weight as it is: stays in the graph
        if block[0] == "i8":
            A, B, C = block[1].shape
            q = block[1].tobytes()
            chunks += [q, bytes(-len(q) % 4), np.ascontiguousarray(block[2].reshape(A, C), np.float32).tobytes()]
            blocks.append({"kind": "i8", "shape": [A, B, C]})
        else:
            v = block[1].astype(np.float16).tobytes()
            chunks += [v, bytes(-len(v) % 4)]
            blocks.append({"kind": "f16", "shape": [int(value.size)]})
        name, dims = t.name, list(t.dims)
        t.Clear()
        t.name, t.data_type = name, onnx.TensorProto.FLOAT
        t.dims.extend(dims)
        t.data_location = onnx.TensorProto.EXTERNAL
        for k, v in (("location", virtual), ("offset", str(offset)), ("length", str(4 * value.size))):
            e = t.external_data.add()
            e.key, e.value = k, v
        offset += 4 * value.size
    weights = graph.with_suffix(".weights")
    weights.write_bytes(b"".join(chunks))
    onnx.save(opt, str(graph))
    return weights, {"external": virtual, "blocks": blocks}


def fp32_weights(weights: bytes, blocks: list[dict]) -> np.ndarray:
    """The virtual file X.fp32 from X.weights and its blocks (the loaders' half; web: src/prepared.ts)."""
    out, p = [], 0
    for b in blocks:
        if b["kind"] == "i8":
            A, B, C = b["shape"]
            q = np.frombuffer(weights, np.int8, A * B * C, p).reshape(A, B, C)
            p += A * B * C + (-(A * B * C) % 4)
            s = np.frombuffer(weights, np.float32, A * C, p).reshape(A, 1, C)
            p += 4 * A * C
            out.append((q.astype(np.float32) * s).reshape(-1))
        elif b["kind"] == "f16":
            (n,) = b["shape"]
            out.append(np.frombuffer(weights, np.float16, n, p).astype(np.float32))
            p += 2 * n + (-(2 * n) % 4)
        else:
            raise ValueError(f"weights block {b!r}: the kind must be 'i8' or 'f16'")
    if p != len(weights):
        raise ValueError(f"the weights file has {len(weights)} bytes, its blocks {p}")
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def load_prepared(graph: Path, weights: bytes, blocks: list[dict]) -> bytes:
    """A prepared graph with its external weights filled in, as model bytes for onnxruntime."""
    m = onnx.load(str(graph), load_external_data=False)
    data = fp32_weights(weights, blocks).tobytes()
    for t in m.graph.initializer:
        if t.data_location != onnx.TensorProto.EXTERNAL:
            continue
        e = {x.key: x.value for x in t.external_data}
        off, n = int(e["offset"]), int(e["length"])
        if off + n > len(data):
            raise ValueError(f"{graph}: {t.name} reads bytes {off}..{off + n} of {len(data)}")
        t.raw_data = data[off:off + n]
        del t.external_data[:]
        t.data_location = onnx.TensorProto.DEFAULT
    return m.SerializeToString()


def graph_source(model_dir: str | Path, entry: dict) -> str | bytes:
    """A graph of an export folder as onnxruntime takes it: its path, or a prepared graph's bytes with
    its weights filled in (the web does the same: web/src/prepared.ts)."""
    d = Path(model_dir)
    if "weights" not in entry:
        return str(d / entry["path"])
    w = entry["weights"]
    return load_prepared(d / entry["path"], (d / w["path"]).read_bytes(), w["blocks"])


def standalone(model_dir: str | Path, entry: dict, out: str | Path) -> Path:
    """A graph of an export folder as one self-contained ONNX file (for tools that open a graph by
    its path): a prepared graph's `graph_source` written to `out`; any other graph's own path."""
    src = graph_source(model_dir, entry)
    if isinstance(src, str):
        return Path(src)
    out = Path(out)
    out.write_bytes(src)
    return out


def prepare_export(model_dir: str | Path, max_bytes: int | None = None) -> dict:
    """Every graph of an export folder prepared in place, its manifest's entries updated (each graph's
    `weights`); the model_version is kept (the model computes what it computed). The files must total
    at most max_bytes (default: the export's MAX_BYTES). Then golden.json is
    computed again from the prepared files and must give the same tokens and joints within 1e-5, else
    the folder is left as it was. -> {key: (graph bytes, weights bytes)}."""
    import json
    import shutil

    from attt2m.export import golden as golden_mod
    from attt2m.export.run import MAX_BYTES
    from attt2m.manifest import check_budget, file_entry, read_manifest, verify_files, write_manifest
    from attt2m.motion.skeleton import get_skeleton
    from attt2m.runtime.onnx_backend import OnnxBackend

    d = Path(model_dir)
    m = read_manifest(d)
    verify_files(m, d)
    done = [k for k in GRAPH_KEYS if "weights" in m["files"].get(k, {})]
    if done:
        raise ValueError(f"{d}: {', '.join(done)} already prepared (prepare an export once)")
    keys = [k for k in GRAPH_KEYS if k in m["files"]]
    with tempfile.TemporaryDirectory() as work:
        backup = Path(work)
        for k in keys:
            shutil.copy2(d / m["files"][k]["path"], backup)
        shutil.copy2(d / "manifest.json", backup)
        try:
            files, sizes = dict(m["files"]), {}
            for k in keys:
                g = d / m["files"][k]["path"]
                weights, layout = prepare(g)
                files[k] = {**file_entry(d, g.name), "weights": {**file_entry(d, weights.name), **layout}}
                sizes[k] = (files[k]["bytes"], files[k]["weights"]["bytes"])
            check_budget(files, MAX_BYTES if max_bytes is None else max_bytes)   # RuntimeError naming every file
            write_manifest({**m, "files": files}, d)
            if "golden" in m["files"]:
                old = json.loads((d / m["files"]["golden"]["path"]).read_text())
                backend = OnnxBackend(d, threads=1)
                new = golden_mod.build_golden(backend, get_skeleton(m["skeleton"]["name"]))
                check_golden(old, new)
            return sizes
        except BaseException:
            for k in keys:
                shutil.copy2(backup / Path(m["files"][k]["path"]).name, d)
                (d / Path(m["files"][k]["path"]).with_suffix(".weights")).unlink(missing_ok=True)
            shutil.copy2(backup / "manifest.json", d)
            raise


def check_golden(old: dict, new: dict, atol: float = 1e-5) -> None:
    """The prepared files' golden.json against the exported ones': the same tokens (every layer, every
    segment), the sampled joints within atol."""
    codes = lambda c: (c["tokens"], c.get("residual_codes"), [s["tokens"] for s in c.get("segments", [])])
    for part in ("cases", "timelines"):
        a_all, b_all = old.get(part, []), new.get(part, [])
        if len(a_all) != len(b_all):
            raise ValueError(f"golden {part}: {len(b_all)} from the prepared graphs, {len(a_all)} exported")
        for a, b in zip(a_all, b_all):
            what = a.get("text") or [s["text"] for s in a["segments"]]
            if codes(a) != codes(b):
                raise ValueError(f"golden {part[:-1]} {what!r}: the prepared graphs give other codes")
            ja, jb = np.asarray(a["joints_sample"]["values"]), np.asarray(b["joints_sample"]["values"])
            if ja.shape != jb.shape or (ja.size and float(np.abs(ja - jb).max()) > atol):
                raise ValueError(f"golden {part[:-1]} {what!r}: the prepared graphs' joints differ by more than {atol}")


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m attt2m.export.prepare",
                                 description="prepare an export's graphs in place (docs/export.md \"Prepared graphs\")")
    ap.add_argument("models", help="an export folder (manifest.json and its files), e.g. public/models")
    ap.add_argument("--max-bytes", type=int, default=None, help="fail when the files total more (default 40 MB)")
    a = ap.parse_args(argv)
    try:
        sizes = prepare_export(a.models, a.max_bytes)
    except (ValueError, OSError, RuntimeError) as e:
        print(f"attt2m.export.prepare: {e}", file=sys.stderr)
        return 2
    for k, (g, w) in sizes.items():
        print(f"{k}: graph {g} bytes, weights {w} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

