"""Writes web/test/fixtures/residual: a random-init tiny model WITH a residual generator (2 residual
layers of 32 codes, a caption-reading decoder that reads every layer), exported end to end by
`attt2m export --residual` with fp16 graph weights and residual guidance 1.5, for pipeline.test.ts
(the web's residual passes against Python's codes, bit for bit) and e2e/residual.spec.ts. Rerun when
the export or the contract changes:

    .venv/bin/python web/test/make_residual_fixture.py

Copied: manifest.json, golden.json (each case's `residual_codes` with the manifest's residual
sampling), word_kv / generator_step / vq_decoder / residual_step .onnx. The text encoder and
tokenizer are public/models' files (the test checks their sha256 against this manifest). Also
cases.json: Python's residual codes (attt2m.runtime.onnx_backend, Python onnxruntime) at other
residual settings than the manifest's (unguided, argmax, another temperature and top_k) and for the
samples view's seeds s..s+3, each seed alone.
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "web" / "test" / "fixtures" / "residual"
COPY = ["manifest.json", "golden.json", "word_kv.onnx", "generator_step.onnx", "vq_decoder.onnx", "residual_step.onnx"]
SETTINGS = [dict(guidance=1.0), dict(temperature=0.0), dict(temperature=0.0, guidance=2.0),
            dict(temperature=0.7, top_k=0, guidance=1.0), dict(temperature=1.3, top_k=7)]
PROMPTS = [("a person walks forward and waves with the left hand", 3), ("a man kicks with his right leg", 4294967295),
           ("run", 11)]
SAMPLES = ("a person jumps up and down", [20, 21, 22, 23])


def share_text_encoder(path: Path) -> None:
    """The fixture reads public/models' text encoder: its entry becomes that manifest's (the same
    exported graph, prepared there: docs/export.md "Prepared graphs")."""
    m = json.loads(path.read_text())
    m["files"]["text_encoder"] = json.loads((REPO / "public" / "models" / "manifest.json").read_text())["files"]["text_encoder"]
    path.write_text(json.dumps(m, indent=1) + "\n")


def main() -> int:
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run([py, "-m", "attt2m.export.random_init", "--preset", "tiny", "--out", str(tmp), "--seed", "3",
                        "--decoder-text-dim", "384", "--residual-layers", "2", "--residual-codebook-size", "32",
                        "--residual-cond-drop", "0.1"], check=True, stdout=subprocess.DEVNULL)
        subprocess.run([py, "-m", "attt2m.export", "--gpt", str(tmp / "gpt"), "--residual", str(tmp / "residual"),
                        "--out", str(tmp / "models"), "--graph-weights", "fp16", "--residual-guidance", "1.5",
                        "--model-version", "random-init-tiny-residual", "--training-data", "random init (fixture)"],
                       check=True, stdout=subprocess.DEVNULL)
        from attt2m.runtime.onnx_backend import OnnxBackend

        b = OnnxBackend(tmp / "models")
        cases = []
        for text, seed in PROMPTS:
            t = b.text(text)
            codes, _ = b.sample(t, seed)
            for s in SETTINGS:
                cases.append({"text": text, "seed": seed, "tokens": codes, "residual": s,
                              "residual_codes": b.residual_codes(t, codes, seed, **s).tolist()})
        text, seeds = SAMPLES
        samples = [{"seed": s, "residual_codes": b.generate(text, s).residual_codes.tolist()} for s in seeds]
        OUT.mkdir(parents=True, exist_ok=True)
        for old in OUT.iterdir():
            old.unlink()
        for name in COPY:
            shutil.copy(tmp / "models" / name, OUT / name)
    share_text_encoder(OUT / "manifest.json")
    (OUT / "cases.json").write_text(json.dumps({"model_version": b.manifest["model_version"], "cases": cases,
                                                "samples": {"text": text, "motions": samples}}) + "\n")
    total = sum(p.stat().st_size for p in OUT.iterdir())
    print(f"wrote {OUT.relative_to(REPO)} ({total // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
