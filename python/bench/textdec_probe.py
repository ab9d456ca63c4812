"""Diagnostic (not a test, not the product): can a VQ decoder that also reads the caption draw a
quick limb at its pace? (docs/models.md, "Where the pace is lost".)

Copies a VQ run's decoder, adds FiLM from the sentence feature (h * (1 + g(s)) + b(s), zero-
initialised, after the decoder's first ReLU and after each upsampling conv), and trains it alone on
the frozen codes of `train` windows (a random caption of the clip per window) with the VQ loss's
reconstruction terms plus, optionally, a pace term on the chain ends' speed (`--loss`):
  sorted: L1 between the sorted speeds in 8-frame windows (where in the window does not matter);
  peak:   |max decoded speed - max true speed| per 8-frame window (the peak itself).
`--no-caption` zeroes the sentence feature: the same steps as a plain decoder fine-tune (control).
Then runs the caption checks on the reconstructions of the first N `val` motions (decoded with the
clip's first caption) and prints the speed check by category / speed label and the one-sided
effector speed / reference by speed label (as python/bench/vq_consistency.py does).

    .venv/bin/python python/bench/textdec_probe.py --vq runs/exp_dec14400/vq --steps 1500 --loss peak --weight 4
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from attt2m.corpus.checks import SIDE, SPEED_REF, Motion, check_motion
from attt2m.data import load_dataset
from attt2m.features import motion_joints
from attt2m.text import TextCache
from attt2m.train import load_vq

FILM_AT = (1, 4, 7)   # TCNDecoder.net indices (down_t = 2): after the first ReLU, after each upsample's conv
WINDOW = 8            # frames of a pace window


class FiLMDecoder(nn.Module):
    def __init__(self, dec: nn.Module, width: int, text_dim: int):
        super().__init__()
        self.net = dec.net
        self.film = nn.ModuleList(nn.Linear(text_dim, 2 * width) for _ in FILM_AT)
        for f in self.film:
            nn.init.zeros_(f.weight)
            nn.init.zeros_(f.bias)

    def forward(self, z, s):                                   # z (B, D_C, M), s (B, 384) -> (B, D, 4M)
        h, j = z, 0
        for i, layer in enumerate(self.net):
            h = layer(h)
            if i in FILM_AT:
                g, b = self.film[j](s).unsqueeze(-1).chunk(2, 1)
                h = h * (1 + g) + b
                j += 1
        return h


def pace_loss(kind: str, vq, x_hat, x):
    a, b = vq.end_speeds(x_hat), vq.end_speeds(x)                # (B, T-1, E)
    out = []
    for o in (0, WINDOW // 2):
        n = (a.shape[1] - o) // WINDOW * WINDOW
        wa, wb = (t[:, o:o + n].unflatten(1, (-1, WINDOW)) for t in (a, b))   # (B, n/W, W, E)
        if kind == "sorted":
            out.append(F.l1_loss(wa.sort(dim=2).values, wb.sort(dim=2).values))
        else:
            out.append((wa.amax(2) - wb.amax(2)).abs().mean())
    return torch.stack(out).mean()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vq", default="runs/exp_dec14400/vq", help="a VQ run (its unrounded checkpoint)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--loss", choices=("none", "sorted", "peak"), default="peak")
    ap.add_argument("--weight", type=float, default=4.0)
    ap.add_argument("--no-caption", action="store_true")
    ap.add_argument("-n", type=int, default=400, help="val motions checked")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    vq, meta = load_vq(a.vq)
    mean, std = meta["mean"], meta["std"]
    root = Path(a.data)
    cache = TextCache(root / "cache" / "text_minilm.npz")
    dec = FiLMDecoder(vq.decoder, vq.cfg.width, 384)
    for p in dec.parameters():
        p.requires_grad_(True)
    W = 48
    items = []
    for e in load_dataset(root, "train"):
        caps = [c.text for c in e.captions if c.text in cache]
        if len(e.features) >= W and caps:
            items.append((((e.features - mean) / std).astype(np.float32), caps))
    opt = torch.optim.AdamW(dec.parameters(), lr=2e-4, betas=(0.9, 0.99))
    g = torch.Generator().manual_seed(0)
    t0 = time.time()
    dec.train()
    for step in range(a.steps):
        for pg in opt.param_groups:
            pg["lr"] = 2e-4 * (0.05 if step >= 0.8 * a.steps else 1.0)
        xs, ss = [], []
        for i in torch.randint(0, len(items), (40,), generator=g).tolist():
            m, caps = items[i]
            s0 = int(torch.randint(0, len(m) - W + 1, (1,), generator=g))
            xs.append(m[s0:s0 + W])
            ss.append(cache[caps[int(torch.randint(0, len(caps), (1,), generator=g))]][1])
        x, s = torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ss))
        if a.no_caption:
            s = torch.zeros_like(s)
        with torch.no_grad():
            z = vq.quantizer.dequantize(vq.encode(x)).transpose(1, 2)
        xh = dec(z, s).transpose(1, 2)
        loss = F.smooth_l1_loss(xh, x) + vq.cfg.alpha_vel * F.smooth_l1_loss(xh[..., vq.vel_slice], x[..., vq.vel_slice])
        if a.loss != "none":
            loss = loss + a.weight * pace_loss(a.loss, vq, xh, x)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 250 == 0 or step == a.steps - 1:
            print(f"step {step} loss {loss.item():.4f} ({time.time() - t0:.0f} s)", flush=True)
    dec.eval()

    rates: dict[str, list[bool]] = {}
    pace: dict[str, list[bool]] = {}
    speeds: dict[str, list[float]] = {}
    fpc = vq.frames_per_code
    for n in [l.strip() for l in open(root / "val.txt") if l.strip()][:a.n]:
        labels = json.loads((root / "labels" / f"{n}.json").read_text())
        x = np.load(root / "new_joint_vecs" / f"{n}.npy")
        x = x[:len(x) // fpc * fpc]
        xn = torch.tensor((x - mean) / std, dtype=torch.float32)[None]
        s = torch.zeros(1, 384) if a.no_caption else torch.from_numpy(cache[labels["captions"][0]][1])[None]
        with torch.no_grad():
            y = dec(vq.quantizer.dequantize(vq.encode(xn)).transpose(1, 2), s).transpose(1, 2)[0].numpy() * std + mean
        j = motion_joints(y)
        ch = check_motion(j, labels)
        for k, v in ch.items():
            rates.setdefault(k, []).append(bool(v))
        act = (labels.get("actions") or [{}])[0]
        if "speed" in ch and act.get("speed"):
            pace.setdefault(f"{act.get('category', '?')} {act['speed']}", []).append(bool(ch["speed"]))
        if act.get("category") in ("arm", "leg") and act.get("speed") and act.get("side") in ("left", "right"):
            eff = SIDE[act["side"]]["wrist" if act["category"] == "arm" else "ankle"]
            m = Motion(j)
            speeds.setdefault(act["speed"], []).append(float(np.percentile(m.speed(eff, m.win(act, labels)), 95)) / SPEED_REF[act["action"]])
    print(f"decoder-only FiLM probe: {a.steps} steps, loss {a.loss} (weight {a.weight}), caption {'off' if a.no_caption else 'on'}; first {a.n} val motions")
    for k in sorted(rates):
        print(f"  reconstruction {k:<10} {np.mean(rates[k]):.3f}  ({len(rates[k])} motions)")
    print("speed check by the first action's category and speed label:")
    for k in sorted(pace):
        print(f"  {k:<20} {np.mean(pace[k]):.2f}  ({len(pace[k])} motions)")
    print("one-sided arm/leg actions: effector speed / reference (median; slow < 0.79 < normal < 1.29 < fast)")
    for k in ("slow", "normal", "fast"):
        if k in speeds:
            print(f"  {k:<8} {len(speeds[k]):>4}  {np.median(speeds[k]):.2f}")


if __name__ == "__main__":
    main()
