"""Diagnostic (not a test): how physically plausible are the joints a person sees, the shipped model's
generations against the corpus's own clips for the same captions?

For the first N whole clips (40-199 frames) of a split, the exported ONNX model (what the app and
`attt2m generate` run) generates the clip's first caption (seed = the clip's index in SPLIT.txt), and
both motions are read as the app shows them (`motion_joints`: recovery, then foot grounding).
Per motion, then the mean over motions:

- bone length: for each bone, its mean |length - mean length| / mean length over the frames, and its
  spread (max - min) / mean length; the mean of both over the bones, and the largest spread (a rigid
  skeleton: all 0);
- skating (GMD's ratio): the share of frames in which a foot joint (ankles and toes) is within 5 cm of
  the floor in this and the previous frame and moves faster than 0.5 m/s horizontally, averaged over
  the four joints;
- floor penetration: the depth of the lowest joint below the floor (y = 0): its mean over all frames,
  and over the frames where a joint is below;
- jerk: the mean magnitude of the joints' third time derivative (m/s^3).

    .venv/bin/python research/plausibility.py --data data/corpus --split test -n 100
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from attt2m.motion.features import motion_joints
from attt2m.motion.skeleton import T2M, Skeleton
from attt2m.runtime.onnx_backend import OnnxBackend

FOOT_JOINTS = ("left_ankle", "right_ankle", "left_foot", "right_foot")
SKATE_HEIGHT, SKATE_SPEED = 0.05, 0.5  # m, m/s (GMD)


def bone_lengths(j: np.ndarray, skel: Skeleton) -> dict[str, float]:
    """joints (T, J, 3) -> mean relative deviation, mean and largest relative spread of the bones' lengths."""
    kids = [k for k, p in enumerate(skel.parents) if p >= 0]
    L = np.linalg.norm(j[:, kids] - j[:, [skel.parents[k] for k in kids]], axis=-1)  # (T, B)
    mean = L.mean(0)
    spread = (L.max(0) - L.min(0)) / mean                                            # (B,)
    return {"bone length deviation": float((np.abs(L - mean) / mean).mean()),
            "bone spread, mean": float(spread.mean()), "bone spread, largest": float(spread.max())}


def skating(j: np.ndarray, skel: Skeleton) -> float:
    feet = [skel.joint_names.index(n) for n in FOOT_JOINTS]
    y = j[:, feet, 1]                                                  # (T, 4)
    v = np.linalg.norm(np.diff(j[:, feet][:, :, [0, 2]], axis=0), axis=-1) * skel.fps  # (T-1, 4)
    low = (y[1:] < SKATE_HEIGHT) & (y[:-1] < SKATE_HEIGHT)
    return float((low & (v > SKATE_SPEED)).mean())


def penetration(j: np.ndarray) -> tuple[float, float]:
    depth = np.maximum(0.0, -j[..., 1].min(1))                          # (T,)
    return float(depth.mean()), float(depth[depth > 0].mean()) if (depth > 0).any() else 0.0


def jerk(j: np.ndarray, fps: float) -> float:
    return float(np.linalg.norm(np.diff(j, n=3, axis=0), axis=-1).mean() * fps ** 3)


def measures(j: np.ndarray, skel: Skeleton) -> dict[str, float]:
    below, below_where = penetration(j)
    return {**bone_lengths(j, skel), "skating ratio": skating(j, skel), "floor penetration (m)": below,
            "  where below (m)": below_where, "jerk (m/s^3)": jerk(j, skel.fps)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=None, help="exported model folder (default: public/models)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="test")
    ap.add_argument("-n", type=int, default=100, help="first N whole clips of the split (0: all)")
    a = ap.parse_args(argv)
    be = OnnxBackend(a.models, threads=1)
    root = Path(a.data)
    names = [line.strip() for line in open(root / f"{a.split}.txt") if line.strip()]
    rows: dict[str, list[dict[str, float]]] = {"corpus": [], "generated": []}
    for seed, name in enumerate(names):
        if a.n and len(rows["corpus"]) >= a.n:
            break
        x = np.load(root / "new_joint_vecs" / f"{name}.npy")
        if not 40 <= len(x) < 200:
            continue
        caption = (root / "texts" / f"{name}.txt").read_text(encoding="utf-8").splitlines()[0].split("#")[0]
        text = be.text(caption)
        codes, _ = be.sample(text, seed)
        rows["corpus"].append(measures(motion_joints(x), T2M))
        rows["generated"].append(measures(motion_joints(be.decode(codes, text.sentence)), T2M))
    n = len(rows["corpus"])
    print(f"{a.split}: {n} whole clips of {root}, model {be.manifest.get('model_version', '?')} "
          f"(its default sampling), mean over motions")
    print(f"  {'measure':<24} {'corpus':>10} {'generated':>10} {'ratio':>7}")
    for k in rows["corpus"][0] if n else []:
        c, g = (float(np.mean([r[k] for r in rows[t]])) for t in ("corpus", "generated"))
        ratio = f"{g / c:.2f}" if c > 1e-4 else "-"
        print(f"  {k:<24} {c:>10.4f} {g:>10.4f} {ratio:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
