"""Diagnostic (not a test): do the VQ-VAE's own reconstructions keep what the captions say?
Encodes and decodes the first N motions of a split and runs the corpus caption checks on the
recovered joints of the original and of the reconstruction.

    .venv/bin/python python/bench/vq_consistency.py --vq runs/shipped/vq --data data/corpus --split test -n 100
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from attt2m.corpus.checks import check_motion
from attt2m.features import recover_joints
from attt2m.train import load_vq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vq", default="runs/shipped/vq")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="test")
    ap.add_argument("-n", type=int, default=100)
    a = ap.parse_args()
    torch.set_num_threads(1)
    vq, meta = load_vq(a.vq)
    mean, std = meta["mean"], meta["std"]
    root = Path(a.data)
    names = [l.strip() for l in open(root / f"{a.split}.txt") if l.strip()][:a.n]
    rates: dict[str, list[bool]] = {}
    moves: dict[str, list[float]] = {}
    for n in names:
        labels = json.loads((root / "labels" / f"{n}.json").read_text())
        x = np.load(root / "new_joint_vecs" / f"{n}.npy")
        T = len(x) // 4 * 4                                               # whole codes
        with torch.no_grad():
            codes = vq.encode(torch.tensor((x[:T] - mean) / std, dtype=torch.float32)[None])
            y = vq.decode(codes)[0].numpy() * std + mean
        joints = {}
        for tag, feats in (("original", x[:T]), ("reconstruction", y)):
            joints[tag] = recover_joints(feats)
            for k, v in check_motion(joints[tag], labels).items():
                rates.setdefault(f"{tag} {k}", []).append(bool(v))
        # how much the body moves about the root: time std of root-relative joints, reconstruction / original
        cat = (labels.get("actions") or [{}])[0].get("category", labels.get("source", "?"))
        rel = {t: (j - j[:, :1]).std(0).mean() for t, j in joints.items()}
        moves.setdefault(cat, []).append(rel["reconstruction"] / max(rel["original"], 1e-6))
    print(f"{a.split}: first {len(names)} motions, VQ {a.vq}")
    for k in sorted(rates):
        print(f"  {k:<28} {np.mean(rates[k]):.3f}  ({len(rates[k])} motions)")
    print("movement about the root, reconstruction / original (1 = as much), by first action's category:")
    for k in sorted(moves):
        print(f"  {k:<28} {np.mean(moves[k]):.2f}  ({len(moves[k])} motions)")


if __name__ == "__main__":
    main()
