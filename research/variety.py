"""Diagnostic (not a test): how much do motions of one caption differ, in the corpus and in the model's
samples? (issue #24's measure)

Distance of two motions: both resampled to 64 frames (linear in time); the mean over frames and
joints of the distance between their root-relative poses (each joint minus the pelvis), plus the
mean over frames of the distance between their pelvis paths (each from its first frame). Metres.

- corpus: for every caption that two or more clips of a split share, whose clips are one standing
  action (wave, raise, point, reach, punch, bow, bend over, sit down, squat, cross arms, clap,
  stretch), the mean distance over its pairs of clips; printed: the median over captions, per
  action and overall;
- model (`--samples K`, default 4): for the first `--captions` of those captions, the shipped model's
  K samples (seeds 0..K-1, the app's sampling), the mean distance over their pairs, and its ratio to
  the corpus's for that caption (median over captions).
Joints are `recover_joints` for the corpus's clips and `motion_joints` (what the app shows) for the
samples.

    .venv/bin/python research/variety.py --data data/corpus --split train --captions 40
"""
from __future__ import annotations

import argparse
import itertools
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from attt2m.motion.features import motion_joints, recover_joints

STANDING = {"wave", "raise_forward", "raise_sideways", "raise_overhead", "point", "reach", "punch", "bow",
            "bend_over", "sit_down", "squat", "cross", "clap", "stretch"}
FRAMES = 64


def resample(j: np.ndarray, n: int = FRAMES) -> np.ndarray:
    """(T, J, 3) -> (n, J, 3), linear in time."""
    t = np.linspace(0, len(j) - 1, n)
    lo = np.floor(t).astype(int)
    hi = np.minimum(lo + 1, len(j) - 1)
    w = (t - lo)[:, None, None]
    return j[lo] * (1 - w) + j[hi] * w


def distance(a: np.ndarray, b: np.ndarray) -> float:
    """The measure above, for joints (T, J, 3) of any lengths."""
    a, b = resample(np.asarray(a, np.float64)), resample(np.asarray(b, np.float64))
    pose = np.linalg.norm((a - a[:, :1]) - (b - b[:, :1]), axis=-1).mean()
    path = np.linalg.norm((a[:, 0] - a[0, 0]) - (b[:, 0] - b[0, 0]), axis=-1).mean()
    return float(pose + path)


def mean_pairwise(motions: list[np.ndarray]) -> float:
    return float(np.mean([distance(a, b) for a, b in itertools.combinations(motions, 2)]))


def shared_captions(root: Path, split: str) -> dict[str, tuple[str, list[str]]]:
    """caption -> (action, clips) for captions of two or more single-standing-action clips."""
    by_caption: dict[str, set[str]] = defaultdict(set)
    action: dict[str, str] = {}
    for name in (line.strip() for line in open(root / f"{split}.txt") if line.strip()):
        lab_path = root / "labels" / f"{name}.json"
        if not lab_path.is_file():
            continue
        lab = json.loads(lab_path.read_text())
        acts = lab["actions"]
        if len(acts) != 1 or acts[0]["action"] not in STANDING or lab.get("source") == "mocap":
            continue
        for c in lab["captions"]:
            by_caption[c.strip().lower()].add(name)
            action[c.strip().lower()] = acts[0]["action"]
    return {c: (action[c], sorted(n)) for c, n in sorted(by_caption.items()) if len(n) >= 2}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=None, help="exported model folder (default: public/models)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="train")
    ap.add_argument("--captions", type=int, default=40, help="captions the model samples (0: none)")
    ap.add_argument("--samples", type=int, default=4)
    a = ap.parse_args(argv)
    root = Path(a.data)
    shared = shared_captions(root, a.split)
    joints = lambda n: recover_joints(np.load(root / "new_joint_vecs" / f"{n}.npy"))
    corpus = {c: mean_pairwise([joints(n) for n in names[:6]]) for c, (_, names) in shared.items()}
    per_action: dict[str, list[float]] = defaultdict(list)
    for c, (act, _) in shared.items():
        per_action[act].append(corpus[c])
    print(f"{a.split}: {len(shared)} captions shared by 2+ clips of one standing action "
          f"(up to 6 clips each); median of the mean pairwise distance (m)")
    for act, v in sorted(per_action.items()):
        print(f"  corpus {act:<16} {np.median(v):.4f}  ({len(v)} captions)")
    print(f"  corpus {'all':<16} {np.median(list(corpus.values())):.4f}")
    if a.captions and shared:
        from attt2m.runtime.onnx_backend import OnnxBackend

        be = OnnxBackend(a.models, threads=1)
        ratios, dists = [], []
        for c in list(shared)[:a.captions]:
            text = be.text(c)
            motions = []
            for seed in range(a.samples):
                codes, _ = be.sample(text, seed)
                motions.append(motion_joints(be.features(text, codes, seed)))
            d = mean_pairwise(motions)
            dists.append(d)
            ratios.append(d / corpus[c])
        print(f"  model, {len(dists)} captions x {a.samples} seeds ({be.manifest.get('model_version', '?')}): "
              f"median {np.median(dists):.4f}, median ratio to the corpus's {np.median(ratios):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
