"""Diagnostic (not a test): a timeline of prompts against one caption (issue #25's measures).

Every "then" motion of a split (two actions one after the other, `labels["segments"]`, 40-199
frames) is generated twice with seed = its index in SPLIT.txt, through the exported model
(`attt2m.runtime.onnx_backend`, what `attt2m generate` runs, residual layers included):
- as a timeline of two segments (`attt2m.runtime.generate.sample_timeline`): each segment's first
  timed caption, at the clip's segment length (`--seconds`), the second continuing the first;
- as one motion of its first whole caption ("A then B"), exactly as long as the clip.
Each segment is judged by its own caption's checks on its own frames (`corpus.build.segment_labels`,
what the corpus's own segments pass); for the one-caption motion the frames are the clip's.
Transitions (timeline): the joints' jerk (mean |third difference| over joints, x fps^3) within
0.5 s of the boundary against the median of the two segments' mean jerk; the largest per-frame
root step within 0.5 s of the boundary against the largest per-frame root step of the split's
clips. Cost (`--timing N`, the first N motions, each timed 3 times, interleaved, the fastest of
each): the second segment's time inside the timeline (the timeline's minus its first segment's
alone) over the time of that segment's caption as a motion of its own of the same length.

    .venv/bin/python research/timeline.py --data data/corpus_next --split test --models DIR
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from clips import arguments  # noqa: E402

from attt2m.corpus.build import segment_labels
from attt2m.corpus.checks import check_motion
from attt2m.motion.features import motion_joints
from attt2m.runtime.generate import Segment, sample_timeline
from attt2m.runtime.onnx_backend import OnnxBackend

WINDOW_S = 0.5


def frame_jerk(j: np.ndarray, fps: float) -> np.ndarray:
    """(T, J, 3) -> (T - 3,) mean over joints of |third difference| x fps^3; value f spans frames f..f+3."""
    return np.linalg.norm(np.diff(j, n=3, axis=0), axis=-1).mean(-1) * fps ** 3


def root_steps(j: np.ndarray) -> np.ndarray:
    """(T, J, 3) -> (T - 1,) the pelvis's displacement per frame, metres."""
    return np.linalg.norm(np.diff(j[:, 0], axis=0), axis=-1)


def clock(f) -> float:
    """Seconds one call of f takes."""
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def then_motions(root: Path, split: str, n: int):
    """(seed, name, labels, features) of the split's "then" motions with segments, 40-199 frames."""
    names = [line.strip() for line in open(root / f"{split}.txt") if line.strip()]
    kept = 0
    for seed, name in enumerate(names):
        if n and kept >= n:
            return
        labels = json.loads((root / "labels" / f"{name}.json").read_text())
        if len(labels.get("segments") or []) != 2:
            continue
        x = np.load(root / "new_joint_vecs" / f"{name}.npy")
        if not 40 <= len(x) < 200:
            continue
        kept += 1
        yield seed, name, labels, x


def main(argv: list[str] | None = None) -> int:
    ap = arguments(__doc__, 0)
    ap.add_argument("--timing", type=int, default=30, help="motions whose cost is timed (0: none)")
    ap.add_argument("--prefix-codes", type=int, default=None,
                    help="a segment continues at most this many codes (default: the contract's PREFIX_CODES)")
    a = ap.parse_args(argv)
    if a.prefix_codes is not None:                      # segment_plan reads the module's constant
        import attt2m.models.sample as sample_mod
        sample_mod.PREFIX_CODES = a.prefix_codes
    be = OnnxBackend(a.models, threads=1)
    fps = float(be.manifest["skeleton"]["fps"])
    root = Path(a.data)
    w = int(round(WINDOW_S * fps))
    passed = {"timeline": [], "caption": [], "corpus": []}        # per segment: all checks
    jerk_ratio, boundary_step, corpus_step, cost = [], [], [], []
    for i, (seed, name, labels, x) in enumerate(then_motions(root, a.split, a.n)):
        segs = labels["segments"]
        specs = [Segment(s["captions"][0], (s["frames"][1] - s["frames"][0]) / fps) for s in segs]
        r = sample_timeline(be, specs, seed)
        jt = motion_joints(r["features"])
        caption = (root / "texts" / f"{name}.txt").read_text(encoding="utf-8").splitlines()[0].split("#")[0]
        text = be.text(caption)
        M = min(len(x) // 4, int(be.gen["max_codes"]))
        codes, _ = be.sample(text, seed, min_codes=M, max_codes=M)
        jc = motion_joints(be.features(text, codes, seed))
        jo = motion_joints(x)
        corpus_step.append(float(root_steps(jo).max()))
        for k, s in enumerate(segs):
            lab = segment_labels(labels, k)
            a0, b0 = r["bounds"][k]
            passed["timeline"].append(check_motion(jt[a0:b0], lab)["all"])
            f0, f1 = (int(round(v * len(jc) / len(x))) for v in s["frames"])
            passed["caption"].append(check_motion(jc[f0:f1], lab)["all"])
            passed["corpus"].append(bool(s["checks"]["all"]))
        b = r["bounds"][1][0]
        fj = frame_jerk(jt, fps)
        seg_jerk = [fj[max(a0, 0):max(b0 - 3, a0 + 1)].mean() for a0, b0 in r["bounds"]]
        jerk_ratio.append(float(fj[max(b - w - 3, 0):b + w].mean() / np.median(seg_jerk)))
        boundary_step.append(float(root_steps(jt)[max(b - w, 0):b + w].max()))
        if i < a.timing:
            runs = {"both": lambda: sample_timeline(be, specs, seed), "first": lambda: sample_timeline(be, specs[:1], seed),
                    "second": lambda: sample_timeline(be, specs[1:], seed)}
            best = {k: min(clock(f) for _ in range(3)) for k, f in runs.items()}
            cost.append((best["both"] - best["first"]) / best["second"])
    n = len(jerk_ratio)
    print(f"{a.split}: {n} \"then\" motions x 2 segments, model {be.dir} ({be.manifest.get('model_version', '?')}), "
          f"temperature {be.sampling['temperature']}")
    for k, v in passed.items():
        what = {"timeline": "timeline of two prompts", "caption": "one caption (A then B), the clip's frames",
                "corpus": "the corpus's own clips"}[k]
        print(f"  per-segment pass rate, {what:<42} {np.mean(v):.3f}  ({len(v)} segments)")
    jr = np.array(jerk_ratio)
    print(f"  jerk within {WINDOW_S:g} s of the boundary / the segments' median: median {np.median(jr):.2f}, "
          f"mean {jr.mean():.2f}, 90th percentile {np.percentile(jr, 90):.2f}, <= 1.5 in {np.mean(jr <= 1.5):.3f}")
    print(f"  largest root step near a boundary {max(boundary_step) * 100:.2f} cm (median {np.median(boundary_step) * 100:.2f}); "
          f"the split's clips' largest per-frame root step {max(corpus_step) * 100:.2f} cm")
    if cost:
        print(f"  a continued segment's cost / the same segment alone (Python onnxruntime, {len(cost)} motions): "
              f"median {np.median(cost):.2f}, 90th percentile {np.percentile(cost, 90):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
