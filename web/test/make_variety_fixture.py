"""Writes web/test/fixtures/variety.json: Python's tokens at sampling temperatures other than the
shipped 0.7 (the app's "variety"), for sampler.test.ts and pipeline.test.ts (golden.json's cases are
all at the manifest's temperature). Rerun after an export of public/models:

    .venv/bin/python web/test/make_variety_fixture.py

- runs: attt2m.models.sample.sample_tokens over a fixed pseudo-model (logits from a seeded table by
  previous code and position) at temperatures 0.3-1.3, with and without top_k / min_codes;
- model: the shipped model through attt2m.runtime.onnx_backend (Python onnxruntime, what `attt2m
  generate` runs) for a few prompts and seeds at temperatures 0.5, 0.85, 1.0 and 1.3, the manifest's
  other settings; with the model_version and generator_step.onnx's sha256 it was made with.
"""
import json
from pathlib import Path

import numpy as np

from attt2m.models.sample import sample_tokens
from attt2m.runtime.onnx_backend import OnnxBackend

OUT = Path(__file__).with_name("fixtures") / "variety.json"

K = 7
table = (np.random.default_rng(24).normal(size=(K + 1, 21, K + 1)) * 2).astype(np.float32)
runs = []
for seed in [0, 5, 2026]:
    for temperature in [0.3, 0.5, 0.85, 1.0, 1.3]:
        for min_codes, max_codes, top_k in [(0, 20, 0), (3, 9, 4)]:
            toks = sample_tokens(lambda prev, i: table[prev, i], seed=seed, end_id=K, max_codes=max_codes,
                                 min_codes=min_codes, top_k=top_k, temperature=temperature)
            runs.append(dict(seed=seed, temperature=temperature, min_codes=min_codes, max_codes=max_codes,
                             top_k=top_k, tokens=toks))

backend = OnnxBackend(threads=1)
m = backend.manifest
cases = []
for text, seed in [("a person walks forward and waves with the left hand", 3), ("a man kicks with his right leg", 11),
                   ("someone jumps up and down", 2026)]:
    for temperature in [0.5, 0.85, 1.0, 1.3]:
        codes = backend.generate(text, seed, temperature=temperature).codes
        cases.append(dict(text=text, seed=seed, temperature=temperature, tokens=[int(c) for c in codes]))

OUT.parent.mkdir(exist_ok=True)
OUT.write_text(json.dumps(dict(
    runs=dict(K=K, table=table.tolist(), cases=runs),
    model=dict(model_version=m["model_version"], generator_step_sha256=m["files"]["generator_step"]["sha256"],
               sampling=m["sampling"], cases=cases),
), indent=None))
print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")
