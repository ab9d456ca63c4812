"""Diagnostic (not a test): do the shipped model's generated motions keep what the captions say, and
where do they lose it? The exported ONNX model (`attt2m.runtime.onnx_backend`, what `attt2m generate` and the
app run) generates every whole clip of a split (< 200 frames, as the evaluation) from its first
caption, seed = the clip's index in SPLIT.txt; the corpus caption checks run on the generated and on
the original joints. Prints the pass rates, the speed check by the first action's category and speed
label (original / generated), the effector pace the speed check reads (95th percentile of the
wrist or ankle speed in the action's window / the action's reference, checks.SPEED_REF; median,
original / generated), the generated length / the clip's, and for captions that name a count,
how often the generated motion repeats fewer times, as many or more.
`--clip-length` makes each motion exactly as long as its clip (min_codes = max_codes = frames / 4,
as MDM / MoMask evaluate; the app's fixed-length setting) instead of letting the model end it.
`--residual-temperature / --residual-top-k / --residual-guidance` sample the residual layers otherwise
than the manifest says (the base codes, and so the seeds' motions, stay the same); `--whole-window`
judges a one-action clip over the whole motion instead of its label's window.

    .venv/bin/python research/gen_consistency.py --data data/corpus --split val
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from attt2m.corpus import checks as C
from attt2m.corpus.checks import SIDE, SPEED_RATIO, SPEED_REF, Motion, check_motion
from attt2m.data.text import attribute_free
from attt2m.motion.features import motion_joints
from attt2m.runtime.onnx_backend import OnnxBackend
from attt2m.models.sample import sample_tokens, settings

EFFECTOR = {"arm": "wrist", "arms": "wrist", "leg": "ankle"}


def pace(m: Motion, act: dict, labels: dict) -> float:
    """The speed check's reading of a limb action: effector speed (95th percentile in the window) / reference."""
    sides = ["left", "right"] if act["side"] == "both" else [act["side"]]
    w = m.win(act, labels)
    return max(float(np.percentile(m.speed(SIDE[s][EFFECTOR[act["category"]]], w), 95)) for s in sides) / SPEED_REF[act["action"]]


DIRECTION = ("straight ahead", "backwards", "backward", "forwards", "forward", "sideways")


def without_direction(caption: str) -> str:
    """The caption without its direction words (as data.text.attribute_free does for every attribute)."""
    words = f" {' '.join(caption.lower().split())} "
    for ph in DIRECTION:
        words = words.replace(f" {ph} ", " ")
    return " ".join(words.split()) or caption


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=None, help="exported model folder (default: public/models)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="val")
    ap.add_argument("-n", type=int, default=0, help="first N clips of the split (0: all)")
    ap.add_argument("--temperature", type=float, default=None, help="default: the manifest's")
    ap.add_argument("--clip-length", action="store_true", help="generate exactly the clip's length")
    ap.add_argument("--sentence", choices=["caption", "attribute-free", "attribute-free-all"], default="caption",
                    help="the sentence feature the generator reads: the caption's (the app), or that of the caption "
                         "without its attribute phrases (data.text.attribute_free; the words stay the caption's); "
                         "-all: the residual generator and the decoder read it too")
    ap.add_argument("--attribute-guidance", type=float, default=1.0, metavar="G",
                    help="G != 1: each step's logits u + G (c - u), c the caption's, u those of the caption without "
                         "its attribute phrases (data.text.attribute_free; words and sentence), which pushes the "
                         "motion towards what the attribute words add; a caption without them is sampled as it is")
    ap.add_argument("--guided-phrases", choices=["all", "direction"], default="all",
                    help="which attribute phrases --attribute-guidance's other row leaves out: all of them, or "
                         "the direction words alone (backward(s), forward(s), sideways, straight ahead)")
    ap.add_argument("--residual-temperature", type=float, default=None, help="the residual generator's sampling (default: the manifest's residual.sampling)")
    ap.add_argument("--residual-top-k", type=int, default=None)
    ap.add_argument("--residual-guidance", type=float, default=None)
    ap.add_argument("--whole-window", action="store_true",
                    help="judge a clip of one action with its window set to the whole motion (the label's "
                         "start / end left out), both the original and the generated motion")
    a = ap.parse_args()
    be = OnnxBackend(a.models, threads=1)
    if be.residual is not None:
        for k, v in (("temperature", a.residual_temperature), ("top_k", a.residual_top_k), ("guidance", a.residual_guidance)):
            if v is not None:
                be.residual["sampling"][k] = v
    without = attribute_free if a.guided_phrases == "all" else without_direction
    root = Path(a.data)
    names = [l.strip() for l in open(root / f"{a.split}.txt") if l.strip()]
    names = names[:a.n] if a.n else names
    rates: dict[str, list[bool]] = {}
    by_label: dict[str, list[list[bool]]] = {}        # "category speed" -> [original, generated] speed check
    paces: dict[str, list[list[float]]] = {}          # "category speed" -> [original, generated] pace
    length: list[float] = []
    reps: dict[str, list[list[int]]] = {}             # "action xN" -> [original, generated] counted repetitions
    bumps: list[int] = []                             # what checks.count_bumps counted in one check_motion
    count_bumps = C.count_bumps
    C.count_bumps = lambda *args, **kw: bumps.append(count_bumps(*args, **kw)) or bumps[-1]
    for seed, n in enumerate(names):
        lab_path = root / "labels" / f"{n}.json"
        if not lab_path.exists():
            continue
        labels = json.loads(lab_path.read_text())
        if a.whole_window and len(labels["actions"]) == 1:
            labels["actions"][0].update(start=0.0, end=labels["duration"])
        x = np.load(root / "new_joint_vecs" / f"{n}.npy")
        if not 40 <= len(x) < 200:
            continue
        caption = (root / "texts" / f"{n}.txt").read_text(encoding="utf-8").splitlines()[0].split("#")[0]
        text = be.text(caption)
        full = text
        if a.sentence != "caption":
            text = dataclasses.replace(text, sentence=be.text(attribute_free(caption)).sentence)
        if a.clip_length:
            M = min(len(x) // 4, int(be.gen["max_codes"]))
            codes = sample_tokens(be.stepper(text), seed=seed, end_id=int(be.gen["end_id"]), max_codes=M,
                                  **settings(be.sampling, a.temperature, None, M, None))
        elif a.attribute_guidance != 1 and without(caption) != caption:
            c, u = be.stepper(text), be.stepper(be.text(without(caption)))
            codes = sample_tokens(lambda prev, i: np.stack([c(prev, i), u(prev, i)]), seed=seed,
                                  end_id=int(be.gen["end_id"]), max_codes=int(be.gen["max_codes"]),
                                  **settings(be.sampling, a.temperature, None, None, a.attribute_guidance))
        else:
            codes, _ = be.sample(text, seed, temperature=a.temperature)
        joints = {"original": motion_joints(x),
                  "generated": motion_joints(be.features(text if a.sentence == "attribute-free-all" else full, codes, seed))}
        checks, counted = {}, {}
        for t, j in joints.items():
            bumps.clear()
            checks[t] = check_motion(j, labels)
            counted[t] = bumps[0] if bumps else None
        asked = next((act for act in labels["actions"] if act.get("reps")), None)
        if asked is not None and counted["generated"] is not None:
            reps.setdefault(f"{asked['action']} x{asked['reps']}", []).append([counted[t] for t in joints])
        for t, c in checks.items():
            for k, v in c.items():
                rates.setdefault(f"{t} {k}", []).append(bool(v))
        length.append(4 * len(codes) / len(x))
        act = labels["actions"][0]
        key = f"{act['category']} {act.get('speed') or '-'}"
        if "speed" in checks["original"] and act.get("speed"):
            by_label.setdefault(key, []).append([checks[t]["speed"] for t in joints])
        if act["category"] in EFFECTOR and act.get("speed") and act.get("side"):
            paces.setdefault(key, []).append([pace(Motion(j), act, labels) for j in joints.values()])
    print(f"{a.split}: {len(length)} whole clips, model {be.dir} ({be.manifest.get('model_version', '?')}), "
          f"temperature {a.temperature if a.temperature is not None else be.sampling['temperature']}, "
          f"{'the clip length' if a.clip_length else 'the model ends each motion'}, sentence: {a.sentence}, "
          f"attribute guidance {a.attribute_guidance} ({a.guided_phrases})"
          + (f", residual sampling {be.residual['sampling']}" if be.residual is not None else "")
          + (", one action's window = the whole motion" if a.whole_window else ""))
    for k in sorted(rates):
        print(f"  {k:<24} {np.mean(rates[k]):.3f}  ({len(rates[k])} motions)")
    print(f"generated length / clip length: median {np.median(length):.2f}, 10-90 % {np.percentile(length, 10):.2f}-{np.percentile(length, 90):.2f}")
    show("speed check by the first action's category and speed label: original / generated", by_label, np.mean)
    lo, hi = SPEED_RATIO
    show(f"limb actions: effector pace / reference, median (the check: slow < {lo} < normal < {hi} < fast): "
         "original / generated", paces, np.median)
    print("repetitions the reps check counted, by action and the count asked: how often the generated motion "
          "counts fewer / as many / more (the originals' share that count as asked)")
    for n in (1, 2, 3):
        reps[f"every action x{n}"] = [r for k, v in reps.items() if k.endswith(f" x{n}") for r in v]
    for k in sorted(reps):
        if not reps[k]:
            continue
        o, g = np.array(reps[k]).T
        n = int(k.rsplit("x", 1)[1])
        print(f"  {k:<22} {np.mean(g < n):.2f} / {np.mean(g == n):.2f} / {np.mean(g > n):.2f}  "
              f"(originals {np.mean(o == n):.2f}; {len(g)} motions)")


def show(title: str, rows: dict[str, list[list]], agg) -> None:
    """One line per key: agg over its motions of [original, generated]."""
    print(title)
    for k in sorted(rows):
        v = agg(np.array(rows[k], dtype=float), axis=0)
        print(f"  {k:<18} {v[0]:.2f} / {v[1]:.2f}  ({len(rows[k])} motions)")


if __name__ == "__main__":
    main()
