"""Python side of `npm run bench`: the same prompts, seeds and fixed length (min = max codes) through
Python onnxruntime on the shipped graphs (attt2m.runtime.onnx_backend) and through the PyTorch sampler
(attt2m.runtime.generate.TorchBackend), when the training runs under --ckpt exist. Prints one JSON
object on stdout; a skipped PyTorch row is {"torch": {"skipped": reason}}.

    .venv/bin/python bench/py_bench.py --models public/models --ckpt runs/shipped --codes 49 \
        --prompts-json '["a person walks", ...]' --seed 0 --warmup 2
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def percentiles(xs: list[float]) -> dict:
    return {"p50": float(np.percentile(xs, 50)), "p95": float(np.percentile(xs, 95))}


def time_backend(b, prompts: list[str], seed: int, codes: int, warmup: int, guidance: float | None = None) -> dict:
    """Per prompt: text features, the step loop, decoding (ms). Checks every motion has `codes` codes.
    guidance None: the backend's default (the manifest's; 1 = one batch row)."""
    enc, gen, dec, tot = [], [], [], []
    for k, p in enumerate(prompts[:warmup] + prompts):
        t0 = time.perf_counter()
        text = b.text(p)
        t1 = time.perf_counter()
        tokens, _ = b.sample(text, seed, min_codes=codes, guidance=guidance)
        t2 = time.perf_counter()
        feats = b.decode(tokens, text.sentence)
        t3 = time.perf_counter()
        if len(tokens) != codes or feats.shape[0] != 4 * codes:
            raise SystemExit(f"py_bench: {p!r} gave {len(tokens)} codes / {feats.shape[0]} frames, expected {codes} / {4 * codes}")
        if k < warmup:
            continue
        enc.append((t1 - t0) * 1e3), gen.append((t2 - t1) * 1e3), dec.append((t3 - t2) * 1e3), tot.append((t3 - t0) * 1e3)
    return {"encode_ms": percentiles(enc), "generate_ms": percentiles(gen), "decode_ms": percentiles(dec),
            "total_ms": percentiles(tot)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", required=True, help="folder with manifest.json and the graphs")
    ap.add_argument("--ckpt", required=True, help="folder with the torch runs gpt/ and vq/")
    ap.add_argument("--codes", type=int, default=49)
    ap.add_argument("--prompts-json", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    import torch

    torch.set_num_threads(a.threads)
    from attt2m.runtime.generate import TorchBackend
    from attt2m.runtime.onnx_backend import OnnxBackend

    prompts = json.loads(a.prompts_json)
    ckpt = Path(a.ckpt)
    # The PyTorch row needs the training runs, which are not in git: without them it is skipped (the
    # reason goes into the output), and the onnxruntime rows are timed as always.
    missing = [ckpt / sub / "ckpt.pt" for sub in ("gpt", "vq") if not (ckpt / sub / "ckpt.pt").is_file()]
    skip_torch = (f"{', '.join(map(str, missing))} not found: the PyTorch row needs the training runs "
                  "(`attt2m recipe run recipes/shipped.toml`, or rebuilt from the graphs: docs/export.md, "
                  "\"PyTorch checkpoints back from the shipped graphs\"; BENCH_CKPT names another folder)"
                  if missing else None)
    t0 = time.perf_counter()
    onnx = OnnxBackend(a.models, threads=a.threads)
    onnx_load = (time.perf_counter() - t0) * 1e3
    if not skip_torch and onnx.manifest.get("residual"):   # TorchBackend(gpt, vq) would time the base codes alone
        skip_torch = ("the model decodes residual codes; the PyTorch row times a generator and a VQ run "
                      "(BENCH_CKPT/gpt, BENCH_CKPT/vq) without them, so it is not the model the other rows time")
    if skip_torch:
        print(f"py_bench: PyTorch row skipped: {skip_torch}", file=sys.stderr)
    with torch.no_grad():
        out = {"onnxruntime": {"load_ms": onnx_load, "threads": a.threads, **time_backend(onnx, prompts, a.seed, a.codes, a.warmup)}}
        if skip_torch:
            out["torch"] = {"skipped": skip_torch}
        else:
            t0 = time.perf_counter()
            tb = TorchBackend(ckpt / "gpt", ckpt / "vq")
            torch_load = (time.perf_counter() - t0) * 1e3
            out["torch"] = {"load_ms": torch_load, "threads": a.threads, "checkpoint": str(ckpt),
                            **time_backend(tb, prompts, a.seed, a.codes, a.warmup)}
        if onnx.sampling["guidance"] != 1:     # the same graphs unguided (the app's "Guided" off)
            out["onnxruntime_unguided"] = {"threads": a.threads, "guidance": 1.0,
                                           **time_backend(onnx, prompts, a.seed, a.codes, a.warmup, guidance=1.0)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
