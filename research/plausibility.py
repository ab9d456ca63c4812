"""Diagnostic (not a test): how physically plausible are the joints a person sees, the shipped model's
generations against the corpus's own clips for the same captions?

For the first N whole clips (40-199 frames) of a split, the exported ONNX model (what the app and
`attt2m generate` run) generates the clip's first caption (seed = the clip's index in SPLIT.txt).
Three motions per clip: the corpus clip as it is (`recover_joints` of its features: the real
motion), the generation as the app shows it (`motion_joints`: the rigid skeleton and the foot lock)
and the generation's raw joints (`recover_joints` + `ground_feet`, what was shown before the rig).
Per motion, then the mean over motions:

- bone length: for each bone, its mean |length - mean length| / mean length over the frames, and its
  spread (max - min) / mean length; the mean of both over the bones, and the largest spread (a rigid
  skeleton: all 0);
- skating (GMD's ratio): the share of frames in which a foot joint (ankles and toes) is within 5 cm of
  the floor in this and the previous frame and moves faster than 0.5 m/s horizontally, averaged over
  the four joints;
- floor penetration: the depth of the lowest joint below the floor (y = 0): its mean over all frames,
  and over the frames where a joint is below;
- jerk: the mean magnitude of the joints' third time derivative (m/s^3);
- and how far the shown joints are from the raw ones (mean, 95th percentile, largest; m), with the
  road not taken: forward kinematics of the features' own rotations (rot6d, HumanML3D's
  `recover_from_rot`) from the recovered root, grounded.

    .venv/bin/python research/plausibility.py --data data/corpus --split test -n 100
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from scipy.spatial.transform import Rotation

from attt2m.motion.features import forward_kinematics, ground_feet, motion_joints, recover_joints, recover_root
from attt2m.motion.quaternion import cont6d_to_matrix
from attt2m.motion.skeleton import T2M, Skeleton
from attt2m.runtime.onnx_backend import OnnxBackend
from clips import arguments, whole_clips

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


def rot6d_joints(f: np.ndarray, skel: Skeleton) -> np.ndarray:
    """Features (T, D) -> joints by forward kinematics of their rot6d rotations from the recovered root."""
    r_rot, r_pos = recover_root(f, skel)
    m = cont6d_to_matrix(f[:, skel.layout["rot6d"]].reshape(len(f), skel.n_joints - 1, 6))
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(len(f), -1, 4)[..., [3, 0, 1, 2]]
    return forward_kinematics(np.concatenate([r_rot[:, None], q], 1), r_pos, skel)


def measures(j: np.ndarray, skel: Skeleton) -> dict[str, float]:
    below, below_where = penetration(j)
    return {**bone_lengths(j, skel), "skating ratio": skating(j, skel), "floor penetration (m)": below,
            "  where below (m)": below_where, "jerk (m/s^3)": jerk(j, skel.fps)}


def main(argv: list[str] | None = None) -> int:
    a = arguments(__doc__, n=100).parse_args(argv)
    be = OnnxBackend(a.models, threads=1)
    root = Path(a.data)
    kinds = ("corpus", "generated", "generated raw")
    rows: dict[str, list[dict[str, float]]] = {k: [] for k in kinds}
    offset: list[np.ndarray] = []
    rot6d: list[tuple[np.ndarray, float]] = []
    for seed, x, caption in whole_clips(root, a.split, a.n):
        text = be.text(caption)
        codes, _ = be.sample(text, seed)
        f = be.features(text, codes, seed)
        shown, raw = motion_joints(f), ground_feet(recover_joints(f), f)
        rows["corpus"].append(measures(recover_joints(x), T2M))
        rows["generated"].append(measures(shown, T2M))
        rows["generated raw"].append(measures(raw, T2M))
        offset.append(np.linalg.norm(shown - raw, axis=-1).reshape(-1))
        by_rot = ground_feet(rot6d_joints(f, T2M), f)
        rot6d.append((np.linalg.norm(by_rot - raw, axis=-1).reshape(-1), skating(by_rot, T2M)))
    n = len(rows["corpus"])
    print(f"{a.split}: {n} whole clips of {root}, model {be.manifest.get('model_version', '?')} "
          f"(its default sampling), mean over motions; ratio = generated / corpus")
    print(f"  {'measure':<24} {'corpus':>10} {'generated':>10} {'ratio':>7} {'raw':>10} {'ratio':>7}")
    for k in rows["corpus"][0] if n else []:
        c, g, r = (float(np.mean([row[k] for row in rows[t]])) for t in kinds)
        ratio = lambda v: f"{v / c:.2f}" if c > 1e-4 else "-"
        print(f"  {k:<24} {c:>10.4f} {g:>10.4f} {ratio(g):>7} {r:>10.4f} {ratio(r):>7}")
    if n:
        d = np.concatenate(offset)
        print(f"  shown - raw joints (m): mean {d.mean():.4f}, 95th percentile {np.quantile(d, 0.95):.4f}, "
              f"largest {d.max():.4f}")
        r = np.concatenate([e for e, _ in rot6d])
        print(f"  rot6d forward kinematics - raw joints (m): mean {r.mean():.4f}, 95th percentile "
              f"{np.quantile(r, 0.95):.4f}; its skating ratio {np.mean([k for _, k in rot6d]):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
