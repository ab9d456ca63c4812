"""Where the browser / onnxruntime ratio comes from: the same graphs, and single kernels of their
shapes, timed in Python onnxruntime (native CPU kernels) and in onnxruntime-web (WASM, in Node:
the V8 engine that Chromium runs, without a page), each on 1 thread.

    .venv/bin/python bench/kernel_ratio.py [--models public/models] [--rounds 3] [--reps 30]

Graphs: single MatMul / Conv nodes of the shapes that dominate each shipped graph, written here
with `onnx.helper`, and the shipped graphs themselves (text encoder on 12 word pieces, word_kv,
one generator step at a cache of 24 codes, the VQ decoder on 49 codes). Python and Node alternate
round by round, so a shared machine's load hits both alike; per graph the median over the runs
of every round, and the ratio WASM / native of those medians. Prints a markdown table and writes
bench/kernel_ratio.json.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def kernel_graphs(out: Path) -> list[dict]:
    """Single-node graphs with the shipped models' shapes; weights are initializers (as in the models)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    specs = []

    def save(name, node, inputs, weights, output_shape, what):
        g = helper.make_graph(
            [node], name,
            [helper.make_tensor_value_info(k, TensorProto.FLOAT, s) for k, s in inputs.items()],
            [helper.make_tensor_value_info("y", TensorProto.FLOAT, output_shape)],
            [numpy_helper.from_array(w.astype(np.float32), k) for k, w in weights.items()])
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
        m.ir_version = 8
        onnx.save(m, out / f"{name}.onnx")
        specs.append({"name": name, "what": what, "file": str(out / f"{name}.onnx"),
                      "inputs": {k: {"dtype": "float32", "shape": s} for k, s in inputs.items()}})

    w = lambda *s: rng.standard_normal(s) * 0.05  # noqa: E731
    save("matmul_1x256x1024", helper.make_node("MatMul", ["x", "w"], ["y"]), {"x": [1, 256]}, {"w": w(256, 1024)},
         [1, 1024], "generator step: one token through an FFN matrix (d 256 -> 1024)")
    save("matmul_12x384x1536", helper.make_node("MatMul", ["x", "w"], ["y"]), {"x": [12, 384]}, {"w": w(384, 1536)},
         [12, 1536], "text encoder: 12 word pieces through an FFN matrix (384 -> 1536)")
    save("conv_256x256k3_t196", helper.make_node("Conv", ["x", "w", "b"], ["y"], pads=[1, 1], kernel_shape=[3]),
         {"x": [1, 256, 196]}, {"w": w(256, 256, 3), "b": w(256)}, [1, 256, 196],
         "VQ decoder: a width-256 conv over 196 frames")
    return specs


def model_graphs(models: Path) -> list[dict]:
    from attt2m.export.prepare import standalone

    m = json.loads((models / "manifest.json").read_text())
    g, K = m["generator"], int(m["generator"]["codebook_size"])
    nG, H, Dh, nL = g["n_layer_global"], g["n_head"], g["head_dim"], g["n_layer_local"]
    E = int(m["text"]["dim"])
    work = Path(tempfile.mkdtemp(prefix="attt2m-kernel-ratio-"))   # prepared graphs, made self-contained
    f = lambda k: str(standalone(models, m["files"][k], work / f"{k}.onnx"))  # noqa: E731
    N, P = 10, 24
    return [
        {"name": "text_encoder.onnx", "what": "12 tokens ([CLS] + 10 pieces + [SEP])", "file": f("text_encoder"),
         "inputs": {"input_ids": {"dtype": "int64", "shape": [1, 12], "fill": 2000},
                    "attention_mask": {"dtype": "int64", "shape": [1, 12], "fill": 1}}},
        {"name": "word_kv.onnx", "what": f"{N} word pieces", "file": f("word_kv"),
         "inputs": {"words": {"dtype": "float32", "shape": [1, N, E]}}},
        {"name": "generator_step.onnx", "what": f"one step, cache of {P} codes, {N} word pieces", "file": f("generator_step"),
         "inputs": {"code": {"dtype": "int64", "shape": [1, 1], "fill": 3},
                    "position": {"dtype": "int64", "shape": [1], "fill": P},
                    "sentence": {"dtype": "float32", "shape": [1, E]},
                    "word_key": {"dtype": "float32", "shape": [nL, 1, H, N, Dh]},
                    "word_value": {"dtype": "float32", "shape": [nL, 1, H, N, Dh]},
                    "word_mask": {"dtype": "float32", "shape": [1, N], "fill": 1.0},
                    "past_key": {"dtype": "float32", "shape": [nG, 1, H, P, Dh]},
                    "past_value": {"dtype": "float32", "shape": [nG, 1, H, P, Dh]}}},
        {"name": "vq_decoder.onnx", "what": "49 codes -> 196 frames", "file": f("vq_decoder"),
         "inputs": {"codes": {"dtype": "int64", "shape": [1, 49], "fill": K // 2}}},
    ]


def feed(spec: dict) -> dict:
    """The same inputs the Node side builds (kernel_ratio.mjs): a fill value, or a fixed ramp for floats."""
    out = {}
    for k, s in spec["inputs"].items():
        n = int(np.prod(s["shape"]))
        if "fill" in s:
            a = np.full(n, s["fill"], dtype=s["dtype"])
        else:
            a = (((np.arange(n) % 17) - 8) * 0.01).astype(s["dtype"])
        out[k] = a.reshape(s["shape"])
    return out


def time_python(specs: list[dict], reps: int) -> dict:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    res = {}
    for s in specs:
        sess = ort.InferenceSession(s["file"], so, providers=["CPUExecutionProvider"])
        x = feed(s)
        for _ in range(5):
            sess.run(None, x)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            sess.run(None, x)
            ts.append((time.perf_counter() - t0) * 1e3)
        res[s["name"]] = ts
    return res


def time_node(spec_file: Path, reps: int) -> dict:
    p = subprocess.run(["node", str(HERE / "kernel_ratio.mjs"), str(spec_file), str(reps)], cwd=ROOT,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"kernel_ratio: node failed ({p.returncode}):\n{p.stderr}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def machine() -> str:
    """CPU model and the widest SIMD the native kernels can use (what the WASM build cannot: 128-bit)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.machine()
    name = next((l.split(":", 1)[1].strip() for l in info.splitlines() if l.startswith("model name")), platform.machine())
    flags = next((l.split(":", 1)[1].split() for l in info.splitlines() if l.startswith("flags")), [])
    simd = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "SSE"
    return f"{info.count('processor')} x {name}, {simd}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=str(ROOT / "public" / "models"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--out", default=str(HERE / "kernel_ratio.json"))
    a = ap.parse_args(argv)
    models = Path(a.models)
    if not (models / "manifest.json").is_file():
        print(f"kernel_ratio: {models / 'manifest.json'} not found", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        specs = kernel_graphs(Path(tmp)) + model_graphs(models)
        spec_file = Path(tmp) / "specs.json"
        spec_file.write_text(json.dumps(specs))
        py = {s["name"]: [] for s in specs}
        js = {s["name"]: [] for s in specs}
        for r in range(a.rounds):
            for k, v in time_python(specs, a.reps).items():
                py[k] += v
            for k, v in time_node(spec_file, a.reps).items():
                js[k] += v
            print(f"kernel_ratio: round {r + 1}/{a.rounds} done", file=sys.stderr)
    rows = []
    for s in specs:
        p50p, p50j = float(np.median(py[s["name"]])), float(np.median(js[s["name"]]))
        rows.append({"graph": s["name"], "what": s["what"], "onnxruntime_ms": {"p50": p50p, "min": float(np.min(py[s["name"]]))},
                     "onnxruntime_web_ms": {"p50": p50j, "min": float(np.min(js[s["name"]]))}, "ratio_p50": p50j / p50p})
    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    import onnxruntime

    web = json.loads((ROOT / "node_modules" / "onnxruntime-web" / "package.json").read_text())["version"]
    out = {"machine": machine(), "onnxruntime": onnxruntime.__version__, "onnxruntime_web": web, "threads": 1, "rounds": a.rounds, "reps": a.reps,
           "load_at_end": load, "rows": rows}
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    print("| graph | what | onnxruntime p50 (min), ms | onnxruntime-web WASM p50 (min), ms | WASM / native |")
    print("|---|---|---|---|---|")
    for r in rows:
        o, w = r["onnxruntime_ms"], r["onnxruntime_web_ms"]
        print(f"| {r['graph']} | {r['what']} | {o['p50']:.3f} ({o['min']:.3f}) | {w['p50']:.3f} ({w['min']:.3f}) | {r['ratio_p50']:.2f} |")
    print(f"\n{out['machine']}; onnxruntime {out['onnxruntime']} (native) vs onnxruntime-web {web} (WASM SIMD, Node "
          f"{subprocess.run(['node', '--version'], capture_output=True, text=True).stdout.strip()}); 1 thread each, "
          f"{a.rounds} alternating rounds x {a.reps} runs; 1-min load average {load} at the end.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
