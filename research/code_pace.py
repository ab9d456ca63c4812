"""Diagnostic (not a test): does the code at a one-arm lift tell the lift's pace? For the single-action
one-arm lifts (raise, reach, point) with a speed label among the first N clips of a split, finds the
frame where the wrist has covered half its way from the first pose (the lift's midpoint), takes the
code of that frame (and its two neighbours), and prints how much the code tells the speed label and
the midpoint's phase inside the code: entropy H(label) and H(label | code) in bits (0 = the code
decides it; with few lifts per code sequence the neighbours' figure is optimistic).

    .venv/bin/python research/code_pace.py --vq runs/shipped/vq --split train -n 3000
"""
from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import torch

from attt2m.corpus.checks import SIDE, Motion
from attt2m.motion.features import motion_joints
from attt2m.training.checkpoint import load_vq

LIFTS = ("raise_forward", "raise_sideways", "raise_overhead", "reach", "point")


def conditional_entropy(pairs: list[tuple]) -> tuple[float, float, int]:
    """pairs (code, label) -> H(label), H(label | code) in bits, number of distinct codes."""
    by: dict = defaultdict(Counter)
    for code, label in pairs:
        by[code][label] += 1
    H = lambda c: -sum(v / sum(c.values()) * np.log2(v / sum(c.values())) for v in c.values())  # noqa: E731
    n = len(pairs)
    return H(Counter(l for _, l in pairs)), sum(sum(c.values()) / n * H(c) for c in by.values()), len(by)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vq", default="runs/shipped/vq")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="train")
    ap.add_argument("-n", type=int, default=3000)
    a = ap.parse_args()
    torch.set_num_threads(1)
    vq, meta = load_vq(a.vq)
    mean, std = meta["mean"], meta["std"]
    root, fpc = Path(a.data), vq.frames_per_code
    rows = []   # (speed label, phase in the code, code, (code before, code, code after))
    for name in [l.strip() for l in open(root / f"{a.split}.txt") if l.strip()][:a.n]:
        labels = json.loads((root / "labels" / f"{name}.json").read_text())
        acts = labels.get("actions") or []
        if len(acts) != 1:
            continue
        act = acts[0]
        if act.get("category") != "arm" or act.get("action") not in LIFTS or not act.get("speed") \
                or act.get("side") not in ("left", "right"):
            continue
        x = np.load(root / "new_joint_vecs" / f"{name}.npy")
        x = x[:len(x) // fpc * fpc]
        m = Motion(motion_joints(x))
        w = SIDE[act["side"]]["wrist"]
        d = np.linalg.norm(m.local[:, w] - m.local[:1, w], axis=-1)
        if d.max() < 0.1:
            continue
        f = int(np.argmax(d >= 0.5 * d.max()))
        with torch.no_grad():
            c = vq.encode(torch.tensor((x - mean) / std, dtype=torch.float32)[None])[0].tolist()
        k = f // fpc
        rows.append((act["speed"], f % fpc, c[k], (c[k - 1] if k else -1, c[k], c[k + 1] if k + 1 < len(c) else -1)))
    print(f"{len(rows)} one-arm lifts in the first {a.n} {a.split} clips")
    for what, col in (("code at the midpoint", 2), ("codes k-1, k, k+1", 3)):
        for label, li in (("speed label", 0), ("phase in the code", 1)):
            H, Hc, n = conditional_entropy([(r[col], r[li]) for r in rows])
            print(f"  {what:<22} {label:<18} H {H:.2f} bits, given the code(s) {Hc:.2f} bits ({n} distinct)")
    for s in ("slow", "normal", "fast"):
        c = Counter(r[2] for r in rows if r[0] == s)
        print(f"  {s:<7} {sum(c.values()):>4} lifts on {len(c)} codes; most used {c.most_common(4)}")


if __name__ == "__main__":
    main()
