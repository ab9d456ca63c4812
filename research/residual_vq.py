"""Diagnostic (not a test): what residual quantisation (VQConfig.residual_layers) buys in reconstruction.
For each VQ run and each number q of residual layers decoded (0 = the base codes alone, up to the
run's R), over the first N whole clips of a split (cut to whole codes): the latent's relative
quantisation error ||F_st - z_q||^2 / ||F_st||^2, the features' smooth-L1 in normalised units (the
training's `rec`), and the joints' error (recover_joints, mm: root-relative and global); also the
decoder on F_st itself (no codebook), and each layer's codes used and perplexity over the split.

    .venv/bin/python research/residual_vq.py --vq runs/rvq/r0 runs/rvq/r3 --data data/corpus --split val -n 300
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from attt2m.motion.features import recover_joints
from attt2m.training.checkpoint import load_vq


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vq", nargs="+", required=True, help="VQ run folders")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="val")
    ap.add_argument("-n", type=int, default=300)
    a = ap.parse_args()
    torch.set_num_threads(1)
    root = Path(a.data)
    names = [l.strip() for l in open(root / f"{a.split}.txt") if l.strip()][:a.n]
    print(f"{a.split}: first {len(names)} clips of {root}")
    print(f"  {'run':<16} {'decoded':<12} {'latent err':>10} {'rec':>8} {'joints mm':>10} {'global mm':>10}")
    for run in a.vq:
        vq, meta = load_vq(run)
        mean, std, R = meta["mean"], meta["std"], vq.cfg.residual_layers
        rows = {q: [] for q in [*range(R + 1), "F_st"]}                 # (latent err num, den, rec, mm, global mm, frames)
        codes_seen = [[] for _ in range(R + 1)]
        for n in names:
            x = np.load(root / "new_joint_vecs" / f"{n}.npy")
            T = len(x) // vq.frames_per_code * vq.frames_per_code
            if T == 0:
                continue
            x_norm = torch.tensor((x[:T] - mean) / std, dtype=torch.float32)[None]
            true = recover_joints(x[:T])
            with torch.no_grad():
                F_st = vq.features(x_norm)                              # (1, M, D_C)
                codes = vq.encode_residual(x_norm)                      # (1, M, 1 + R)
                for r in range(R + 1):
                    codes_seen[r].append(codes[0, :, r].numpy())
                for q in rows:
                    z = F_st if q == "F_st" else vq.dequantise(codes[..., :1 + q])
                    y = vq.decoder(z.transpose(1, 2)).transpose(1, 2)
                    j = recover_joints(y[0].numpy() * std + mean)
                    rel = np.linalg.norm((j - j[:, :1]) - (true - true[:, :1]), axis=-1).mean()
                    rows[q].append((float((F_st - z).square().sum()), float(F_st.square().sum()),
                                    float(F.smooth_l1_loss(y, x_norm)), 1000 * rel,
                                    1000 * np.linalg.norm(j - true, axis=-1).mean(), T))
        for q, v in rows.items():
            v = np.array(v)
            w = v[:, 5] / v[:, 5].sum()                                  # frame-weighted means
            label = "F_st (no VQ)" if q == "F_st" else f"base + {q}"
            print(f"  {Path(run).name:<16} {label:<12} {v[:, 0].sum() / v[:, 1].sum():>10.4f} {w @ v[:, 2]:>8.4f} "
                  f"{w @ v[:, 3]:>10.1f} {w @ v[:, 4]:>10.1f}")
        for r, c in enumerate(codes_seen):
            c = np.concatenate(c)
            K = vq.quantizers[r].K
            p = np.bincount(c, minlength=K) / len(c)
            ppl = float(np.exp(-(p * np.log(p + 1e-7)).sum()))
            print(f"  {Path(run).name:<16} layer {r}: {len(np.unique(c))} of {K} codes used, perplexity {ppl:.1f}")


if __name__ == "__main__":
    main()
