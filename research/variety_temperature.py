"""Diagnostic (not a test): which sampling temperature (the app's "variety") should be the default?
For a few temperatures, on the first N whole clips (40-199 frames) of a split (`val`: the split the
defaults are chosen on), the shipped ONNX model (what the app and `attt2m generate` run) samples
each clip's first caption with the samples view's seeds s..s+3 (s = the clip's index in SPLIT.txt,
so sample 0 is `research/gen_consistency.py`'s one sample) and measures

- variety: the mean pairwise distance of the caption's samples (`research/variety.py`'s measure:
  root-relative poses plus pelvis paths, resampled to 64 frames; cm), median and mean over captions,
  and the median over the captions of one standing action (variety.py's caption set: no locomotion,
  whose pelvis paths dominate the distance);
- the caption checks (`attt2m.corpus.checks.check_motion` on the joints the app shows, as
  `research/gen_consistency.py` reads them): the share of all samples that pass every check, of
  sample 0 alone, and per check.

Every temperature samples the same captions with the same seeds, so the differences between rows are
paired. The rule for the default: the highest temperature whose all-passed rate is within 2 points of
the best row's (printed at the end); the table gives each row's difference to the best with its
paired standard error (over captions, of the difference in the share of a caption's samples that pass).

    .venv/bin/python research/variety_temperature.py --data data/corpus --split val -n 200
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from attt2m.corpus.checks import check_motion
from attt2m.motion.features import motion_joints
from attt2m.runtime.onnx_backend import OnnxBackend
from clips import arguments, whole_clips
from variety import STANDING, mean_pairwise

WITHIN = 0.02   # the rule: within 2 points of the best all-passed rate


def main(argv: list[str] | None = None) -> int:
    ap = arguments(__doc__, 80)
    ap.set_defaults(split="val")
    ap.add_argument("--temperatures", default="0.5,0.7,0.85,1.0", help="comma-separated")
    ap.add_argument("--samples", type=int, default=4, help="samples per caption (seeds s..s+K-1)")
    a = ap.parse_args(argv)
    temps = [float(t) for t in a.temperatures.split(",")]
    root = Path(a.data)
    names = [line.strip() for line in open(root / f"{a.split}.txt") if line.strip()]
    be = OnnxBackend(a.models, threads=1)
    t0 = time.perf_counter()
    rows = {t: {"variety": [], "all": [], "first": [], "checks": {}, "passed": []} for t in temps}
    standing: list[bool] = []             # per caption: one standing action (variety.py's set)
    real_all: list[bool] = []
    for seed, x, caption in whole_clips(root, a.split, a.n):
        lab_path = root / "labels" / f"{names[seed]}.json"
        if not lab_path.is_file():
            continue
        labels = json.loads(lab_path.read_text())
        real_all.append(check_motion(motion_joints(x), labels)["all"])
        acts = labels["actions"]
        standing.append(len(acts) == 1 and acts[0]["action"] in STANDING and labels.get("source") != "mocap")
        text = be.text(caption)
        for t in temps:
            r = rows[t]
            motions = []
            for k in range(a.samples):
                codes, _ = be.sample(text, seed + k, temperature=t)
                j = motion_joints(be.features(text, codes, seed + k))
                motions.append(j)
                c = check_motion(j, labels)
                r["all"].append(c["all"])
                passed = passed + c["all"] if k else c["all"]
                if k == 0:
                    r["first"].append(c["all"])
                for name, v in c.items():
                    r["checks"].setdefault(name, []).append(bool(v))
            r["variety"].append(100 * mean_pairwise(motions))
            r["passed"].append(passed / a.samples)
    n = len(real_all)
    print(f"{a.split}: {n} whole clips x {a.samples} samples (seeds s..s+{a.samples - 1}), model "
          f"{be.manifest.get('model_version', '?')} (manifest temperature {be.sampling['temperature']}, "
          f"guidance {be.sampling['guidance']}, top_k {be.sampling['top_k']}); real motions all passed "
          f"{100 * np.mean(real_all):.1f} %; {time.perf_counter() - t0:.0f} s")
    names_shown = [k for k in ("action", "side", "direction", "path", "reps", "gait", "speed")
                   if any(k in r["checks"] for r in rows.values())]
    st = np.array(standing)
    print(f"| temperature | variety, median / mean (cm) | variety, {st.sum()} standing-action captions, median (cm) "
          "| all passed, every sample (s.e.) | - the best (paired s.e.) | all passed, sample 0 | "
          + " / ".join(names_shown) + " |")
    print("|---|---|---|---|---|---|---|")
    rate = {t: float(np.mean(rows[t]["all"])) for t in temps}
    best_t = max(temps, key=lambda t: rate[t])
    best = rate[best_t]
    for t in temps:
        r = rows[t]
        p = rate[t]
        se = np.sqrt(p * (1 - p) / len(r["all"]))
        diff = np.array(r["passed"]) - np.array(rows[best_t]["passed"])
        dse = diff.std(ddof=1) / np.sqrt(len(diff))
        per = " / ".join(f"{100 * np.mean(r['checks'][k]):.1f}" for k in names_shown if k in r["checks"])
        v = np.array(r["variety"])
        print(f"| {t:g} | {np.median(v):.2f} / {np.mean(v):.2f} | {np.median(v[st]) if st.any() else float('nan'):.2f} "
              f"| {100 * p:.1f} % ({100 * se:.1f}; {len(r['all'])}) | {100 * diff.mean():+.1f} ({100 * dse:.1f}) "
              f"| {100 * np.mean(r['first']):.1f} % | {per} |")
    pick = max(t for t in temps if rate[t] >= best - WITHIN - 1e-12)
    print(f"the highest temperature within {100 * WITHIN:.0f} points of the best all-passed rate "
          f"({100 * best:.1f} %): {pick:g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
