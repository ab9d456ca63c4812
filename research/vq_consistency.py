"""Diagnostic (not a test): do the VQ-VAE's own reconstructions keep what the captions say?
Encodes and decodes the first N motions of a split and runs the corpus caption checks on the
joints of the original and of the reconstruction (`motion_joints`: recovery + foot grounding, what
the product shows; also the reconstruction's joints without the grounding). Also prints, for the one-sided arm
and leg actions with a speed label, the effector speed the speed check reads (95th percentile /
the action's reference, checks.SPEED_REF) of the original, of the reconstruction, and of the
decoder reading the encoder output F_st unquantised: what the codebook costs, apart from the
encoder and decoder. And the speed check's pass rate by the first action's category and speed
label (where a pace is lost: standing limbs or locomotion, slow or fast), and for the one-arm
lifts (raise, reach, point: single-action clips) the rise time of the wrist's lift (10-90 % of its
distance from the first pose, frames) by speed label: how fast the decoder lets an arm go up.

    .venv/bin/python research/vq_consistency.py --vq runs/shipped/vq --data data/corpus --split test -n 100
    .venv/bin/python research/vq_consistency.py --vq runs/next/vq --data data/corpus_v1 --split val -n 200 --layers 3
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from attt2m.corpus.checks import SIDE, SPEED_RATIO, SPEED_REF, Motion, check_motion
from attt2m.motion.features import ground_feet, motion_joints, recover_joints
from attt2m.data.text import TextCache
from attt2m.training.checkpoint import load_vq


LIFTS = ("raise_forward", "raise_sideways", "raise_overhead", "reach", "point")


def rise_frames(d: np.ndarray) -> float | None:
    """Frames (sub-frame, linear interpolation) from 10 % to 90 % of the first rise of d (T,) from
    d[0] to its maximum; None when it hardly moves (< 5 cm)."""
    d = d - d[0]
    top = d.max()
    if top < 0.05:
        return None

    def cross(level: float) -> float:
        i = int(np.argmax(d >= level))
        return float(i) if i == 0 else i - 1 + (level - d[i - 1]) / (d[i] - d[i - 1])
    return cross(0.9 * top) - cross(0.1 * top)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vq", default="runs/shipped/vq")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="test")
    ap.add_argument("-n", type=int, default=100)
    ap.add_argument("--layers", type=int, default=0,
                    help="residual layers decoded after the base code (a VQ with residual_layers; 0 = the base codes alone)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    vq, meta = load_vq(a.vq)
    mean, std = meta["mean"], meta["std"]
    root = Path(a.data)
    names = [l.strip() for l in open(root / f"{a.split}.txt") if l.strip()][:a.n]
    cache = TextCache(root / "cache" / "text_minilm.npz") if vq.reads_sentence else None   # decoded with the first caption
    rates: dict[str, list[bool]] = {}
    moves: dict[str, list[float]] = {}
    speeds: dict[str, list[list[float]]] = {}
    pace: dict[str, list[list[bool]]] = {}                               # "category speed" -> [original, reconstruction]
    lifts: dict[str, list[list[float]]] = {}                             # speed -> rise frames [original, reconstruction, unquantised]
    for n in names:
        labels = json.loads((root / "labels" / f"{n}.json").read_text())
        x = np.load(root / "new_joint_vecs" / f"{n}.npy")
        T = len(x) // vq.frames_per_code * vq.frames_per_code            # whole codes
        x_norm = torch.tensor((x[:T] - mean) / std, dtype=torch.float32)[None]
        s = torch.from_numpy(cache[labels["captions"][0]][1])[None] if cache else None
        with torch.no_grad():
            codes = vq.encode_residual(x_norm, a.layers) if a.layers else vq.encode(x_norm)   # (1, M[, 1 + q])
            y = vq.decode(codes, s)[0].numpy() * std + mean
            y_cont = vq(x_norm, quantise=False, sentence=s)[0][0].numpy() * std + mean   # the decoder on F_st itself
        y_raw = recover_joints(y)
        joints = {"original": motion_joints(x[:T]), "reconstruction": ground_feet(y_raw, y)}
        checks = {tag: check_motion(j, labels) for tag, j in (*joints.items(), ("reconstr. ungrounded", y_raw))}
        for tag, c in checks.items():
            for k, v in c.items():
                rates.setdefault(f"{tag} {k}", []).append(bool(v))
        act = (labels.get("actions") or [{}])[0]
        cat = act.get("category", labels.get("source", "?"))
        if "speed" in checks["original"] and act.get("speed"):
            pace.setdefault(f"{cat} {act['speed']}", []).append([checks[t]["speed"] for t in joints])
        if cat in ("arm", "leg") and act.get("speed") and act.get("side") in ("left", "right"):
            eff = SIDE[act["side"]]["wrist" if cat == "arm" else "ankle"]
            ms = [Motion(j) for j in (joints["original"], joints["reconstruction"], motion_joints(y_cont))]
            speeds.setdefault(act["speed"], []).append(
                [float(np.percentile(m.speed(eff, m.win(act, labels)), 95)) / SPEED_REF[act["action"]] for m in ms])
            if cat == "arm" and len(labels["actions"]) == 1 and act["action"] in LIFTS:
                r = [rise_frames(np.linalg.norm(m.local[:, eff] - m.local[0, eff], axis=-1)) for m in ms]
                if r[0] is not None:                                      # a column that does not lift: left out of its median
                    lifts.setdefault(act["speed"], []).append([np.nan if v is None else v for v in r])
        # how much the body moves about the root: time std of root-relative joints, reconstruction / original
        rel = {t: (j - j[:, :1]).std(0).mean() for t, j in joints.items()}
        moves.setdefault(cat, []).append(rel["reconstruction"] / max(rel["original"], 1e-6))
    print(f"{a.split}: first {len(names)} motions, VQ {a.vq}")
    for k in sorted(rates):
        print(f"  {k:<28} {np.mean(rates[k]):.3f}  ({len(rates[k])} motions)")
    print("movement about the root, reconstruction / original (1 = as much), by first action's category:")
    for k in sorted(moves):
        print(f"  {k:<28} {np.mean(moves[k]):.2f}  ({len(moves[k])} motions)")
    print("speed check by the first action's category and speed label: original / reconstruction")
    for k in sorted(pace):
        v = np.mean(pace[k], axis=0)
        print(f"  {k:<28} {v[0]:.2f} / {v[1]:.2f}  ({len(pace[k])} motions)")
    lo, hi = SPEED_RATIO
    print(f"one-sided arm/leg actions: effector speed / reference (median; the check: slow < {lo} < normal < {hi} < fast)")
    print(f"  {'label':<8} {'n':>4} {'original':>9} {'reconstr.':>10} {'unquantised':>12}")
    for k in ("slow", "normal", "fast"):
        if k in speeds:
            v = np.median(np.array(speeds[k]), axis=0)
            print(f"  {k:<8} {len(speeds[k]):>4} {v[0]:>9.2f} {v[1]:>10.2f} {v[2]:>12.2f}")
    print("one-arm lifts (raise / reach / point, single-action clips): rise time 10-90 %, frames (median)")
    print(f"  {'label':<8} {'n':>4} {'original':>9} {'reconstr.':>10} {'unquantised':>12}")
    for k in ("slow", "normal", "fast"):
        if k in lifts:
            a = np.array(lifts[k])
            v = [f"{np.nanmedian(c):.1f}" if np.isfinite(c).any() else "-" for c in a.T]
            print(f"  {k:<8} {len(a):>4} {v[0]:>9} {v[1]:>10} {v[2]:>12}")


if __name__ == "__main__":
    main()
