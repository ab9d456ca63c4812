"""The folder a GPU machine's run carries (docs/device.md): run here, before `run` with carry [".device"].

    .venv/bin/python scripts/device_prepare.py --data data/corpus_next [--out .device]

The GPU machine has torch, transformers and tokenizers but neither pybullet nor the MiniLM wheel,
and a run carries at most 64 MiB. So the folder holds
- `mocap/`: the DeepMimic clips the corpus builder reads (`ATTT2M_MOCAP_DIR`);
- `minilm/`: MiniLM with every word-piece row that the corpus's captions (and their attribute-free
  forms) do not use set to zero, gzipped (`ATTT2M_MINILM_DIR` once unpacked): its features of those
  captions are the full model's, bit for bit (checked here), and `kept_ids.json` lists the rows kept.
The corpus must be the one the GPU machine builds (the same `attt2m corpus build` arguments).
"""
from __future__ import annotations

import argparse
import gzip
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from attt2m.corpus.mocap import motions_dir
from attt2m.data.text import TextEncoder, attribute_free, dataset_captions, load_tokenizer, model_dir

MINILM_FILES = ["config.json", "tokenizer.json", "tokenizer_config.json", "special_tokens_map.json", "vocab.txt"]
SPECIAL = 1000       # [PAD], [UNK], [CLS], [SEP], [MASK] and the unused rows before the first word


def kept_ids(captions: list[str]) -> list[int]:
    tok = load_tokenizer()
    ids = {i for c in captions for i in tok.encode(c).ids}
    return sorted(ids | set(range(SPECIAL)))


def prune(src: Path, dst: Path, keep: list[int]) -> None:
    from safetensors.numpy import load_file, save_file

    w = load_file(str(src / "model.safetensors"))
    key = next(k for k in w if k.endswith("word_embeddings.weight"))
    table = np.zeros_like(w[key])
    table[keep] = w[key][keep]
    w[key] = table
    tmp = dst / "model.safetensors"
    save_file(w, str(tmp))
    with open(tmp, "rb") as f, gzip.open(dst / "model.safetensors.gz", "wb", compresslevel=6) as g:
        shutil.copyfileobj(f, g)


def check(captions: list[str], pruned: Path) -> None:
    """The pruned copy's features of a sample of the captions equal the full model's, bit for bit."""
    import os

    sample = captions[:: max(1, len(captions) // 300)]
    full_w, full_s = TextEncoder().encode(sample)
    os.environ["ATTT2M_MINILM_DIR"] = str(pruned)
    try:
        w, s = TextEncoder().encode(sample)
    finally:
        del os.environ["ATTT2M_MINILM_DIR"]
    if not (np.array_equal(full_s, s) and all(np.array_equal(a, b) for a, b in zip(full_w, w))):
        raise SystemExit("device_prepare: the pruned MiniLM's features differ from the full model's")


def ignore(out: Path) -> None:
    """A folder inside this checkout goes into .git/info/exclude (it travels as `carry`, not as a file of
    the tree); one outside it is left alone."""
    root = Path(__file__).resolve().parents[1]
    try:
        rel = out.resolve().relative_to(root)
    except ValueError:
        return
    git = subprocess.run(["git", "rev-parse", "--git-path", "info/exclude"], cwd=root, capture_output=True, text=True)
    if git.returncode:
        return
    exclude, line = root / git.stdout.strip(), f"/{rel.as_posix()}/"
    exclude.parent.mkdir(parents=True, exist_ok=True)
    if line not in (exclude.read_text().split() if exclude.exists() else []):
        with exclude.open("a") as f:
            f.write(line + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="the corpus the GPU machine will build (its captions)")
    ap.add_argument("--out", default=".device")
    a = ap.parse_args(argv)
    out = Path(a.out)
    shutil.rmtree(out, ignore_errors=True)
    (out / "mocap").mkdir(parents=True)
    (out / "minilm").mkdir()
    for clip in sorted(motions_dir().glob("humanoid3d_*.txt")):
        shutil.copy(clip, out / "mocap")
    caps = dataset_captions(a.data)
    caps = sorted(set(caps + [attribute_free(c) for c in caps] + [""]))
    keep = kept_ids(caps)
    src = model_dir()
    for f in MINILM_FILES:
        shutil.copy(src / f, out / "minilm")
    prune(src, out / "minilm", keep)
    (out / "minilm" / "kept_ids.json").write_text(json.dumps(keep))
    check(caps, out / "minilm")
    (out / "minilm" / "model.safetensors").unlink()          # the gzipped copy travels
    ignore(out)
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(json.dumps({"out": str(out), "captions": len(caps), "word_pieces_kept": len(keep),
                      "bytes": size}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
