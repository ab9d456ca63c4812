"""Diagnostic (not a test): where does the shipped model's composition fail (issue #28 item 2)? For
each combination held out of training (`attt2m.corpus.build.HELD_OUT`, the `test_unseen` split) its
caption is split into the word that carries the unseen part (`Combination.word`: "backward(s)", "circle",
"quickly", "three times" / "thrice", "punch", "jump") and the rest, and two training neighbours are
searched among the train split's captions (nearest by MiniLM sentence cosine, the same composition
as the held-out clip where the group has one):

    rest: the rest with another value of the word   (jog forward for jog backward; walking while
          another arm action for punch while walking; squat then something else)
    word: the word in a seen combination             (walk backward; punch while jogging or standing;
          something else then jump)

Per combination it prints, as markdown tables:
1. the caption checks of one generated motion per held-out clip (its first caption, seed = its
   index in test_unseen.txt, the app's sampling: the manifest's temperature, one row; the joints
   the app shows, `motion_joints`: rigid, feet locked, as `gen_consistency.py`), and the same
   motion read against the rest neighbour's and the word neighbour's labels (which part did it
   perform?); 1b. for scale, the same on the `test` split's clips of each neighbour group (seen
   combinations; `--seen` clips each);
2. the sentence feature (the shipped int8 `text_encoder.onnx`): cosine of every caption of a
   held-out clip to its nearest rest and word neighbours and to its paraphrases (the clip's other
   captions, the scale of a harmless rewording); which group the nearest training caption is in;
   the cosine of the word's own contextual feature (pieces averaged) to that word in the word
   neighbour;
3. the motion-word cross-attention (`generator_step.onnx`'s output, the app's heatmap): per
   Trans_local layer, averaged over heads and over the generated codes, the share of attention on
   the word's pieces (pieces of one word summed, as `web/src/heatmap.ts`), for the held-out caption
   and for its word neighbour generated with the same seed (and that neighbour's checks);
4. the train split's coverage of the attribute pairs around each combination (clips per pair);
5. the logit probe: along the held-out caption's own sampled codes (teacher-forced), the KL
   divergence from its next-code distribution (at the sampling temperature) to those of the rest
   neighbour, the word neighbour and a paraphrase, and their top-1 agreement, by thirds of the
   sequence (the first code, from the sentence token alone, separately);
6. the word hidden from the cross-attention (`word_mask` 0 on its pieces, the sentence feature
   kept): the checks and KL(full || masked) along the codes, for the held-out caption and its word
   neighbour (does the generator need the word where it has seen it?);
7. the sentence's lean, cos(rest neighbour) - cos(word neighbour) of the first caption, against
   the word's check, within each combination.

`--per-combination N` keeps the first N clips of each combination (0: all 642; squat then jump has 2).
All of them: about 7 minutes at 1 thread on a shared 2-core host (encoding the 18,540 distinct train
captions is 70-120 s of it).

    .venv/bin/python research/composition.py --data data/corpus
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

Pred = Callable[[dict, dict], bool]          # (action, labels) -> bool, as build.HELD_OUT


def _jump(a: dict) -> bool:
    return a["action"].startswith("jump")


def _walking_while(L: dict) -> bool:
    return L["composition"] == "while" and L["actions"][0].get("gait") == "walk"


@dataclass(frozen=True)
class Combination:
    word: tuple[str, ...]        # the word forms that carry the unseen part (lower case)
    rest: Pred                   # the rest neighbour's group: the rest, another value of the word
    seen_word: Pred              # the word neighbour's group: the word in a seen combination
    rest_name: str
    word_name: str
    key: str                     # the check that reads the word's part


COMBINATIONS: dict[str, Combination] = {
    "jog backward": Combination(
        ("backward", "backwards"),
        lambda a, L: a.get("gait") == "jog" and a.get("direction") == "forward" and a.get("path") == "straight",
        lambda a, L: a.get("gait") == "walk" and a.get("direction") == "backward",
        "jog forward", "walk backward", "direction"),
    "run in a circle": Combination(
        ("circle",),
        lambda a, L: a.get("gait") == "run" and a.get("path") == "straight",
        lambda a, L: a.get("gait") in ("walk", "jog") and a.get("path") == "circle",
        "run forward", "walk / jog in a circle", "path"),
    "kick sideways quickly": Combination(
        ("quickly", "fast", "rapidly"),
        lambda a, L: a["action"] == "kick_sideways" and a.get("speed") in ("slow", "normal"),
        lambda a, L: a["action"] != "kick_sideways" and a.get("speed") == "fast",
        "kick sideways slowly / normally", "another action quickly", "speed"),
    "clap three times": Combination(
        ("three", "times", "thrice"),
        lambda a, L: a["action"] == "clap" and a.get("reps") in (1, 2),
        lambda a, L: a["action"] != "clap" and a.get("reps") == 3,
        "clap once / twice", "another action three times", "reps"),
    "punch while walking": Combination(
        ("punch", "punches", "punching"),
        lambda a, L: _walking_while(L) and a is L["actions"][1] and a["action"] != "punch",
        lambda a, L: a["action"] == "punch" and not _walking_while(L),
        "another arm action while walking", "punch standing / while jogging", "action"),
    "squat then jump": Combination(
        ("jump", "jumps", "jumping", "leap", "leaps", "hop", "hops"),
        lambda a, L: L["composition"] == "then" and a is L["actions"][0] and a["action"] == "squat"
        and not _jump(L["actions"][1]),
        lambda a, L: L["composition"] == "then" and a is L["actions"][1] and _jump(a)
        and L["actions"][0]["action"] != "squat" and not _jump(L["actions"][0]),
        "squat then another action", "another action (not a jump) then jump", "action"),
}


def piece_words(pieces: list[str]) -> list[tuple[str, list[int]]]:
    """Word pieces -> words as `web/src/text.ts` piecesToWords: a '##' piece joins the word before it.
    -> [(word, [piece indices])]."""
    words: list[tuple[str, list[int]]] = []
    for k, p in enumerate(pieces):
        if p.startswith("##") and words:
            words[-1] = (words[-1][0] + p[2:], words[-1][1] + [k])
        else:
            words.append((p, [k]))
    return words


def word_pieces(pieces: list[str], forms: tuple[str, ...]) -> list[int]:
    """The indices of the pieces of every word in `forms` (lower case)."""
    return [k for w, ks in piece_words(pieces) if w.lower() in forms for k in ks]


def attention_share(attention: np.ndarray, pieces: list[str], forms: tuple[str, ...]) -> np.ndarray:
    """attention (M, L, H, N): each generated code's cross-attention over the N pieces -> (L,): per
    layer, averaged over heads and codes, the attention mass on the words in `forms` (their pieces
    summed). NaN per layer when no word of `forms` is in the caption or M = 0."""
    ks = word_pieces(pieces, forms)
    if not ks or len(attention) == 0:
        return np.full(attention.shape[1], np.nan)
    return attention[..., ks].sum(-1).mean(axis=(0, 2))


def kl_top1(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of next-code probabilities (S, K+1) -> KL(p || q) per row (nats) and top-1 agreement per row."""
    eps = 1e-12
    kl = (p * (np.log(p + eps) - np.log(q + eps))).sum(-1)
    return kl, (p.argmax(-1) == q.argmax(-1)).astype(float)


def softmax(x: np.ndarray, temperature: float) -> np.ndarray:
    z = np.asarray(x, np.float64) / temperature
    z = np.exp(z - z.max(-1, keepdims=True))
    return z / z.sum(-1, keepdims=True)


def caption_of(line: str) -> str:
    return line.split("#")[0]


def in_group(pred: Pred, L: dict) -> bool:
    return any(pred(a, L) for a in L["actions"])


def encode_sentences(be, captions: list[str], batch: int = 64) -> np.ndarray:
    """(B, 384) sentence features of the shipped text encoder, batched by equal token length (no padding)."""
    ids = [be.tokenizer.encode(c).ids for c in captions]
    out = np.zeros((len(captions), 384), np.float32)
    by_len: dict[int, list[int]] = {}
    for i, x in enumerate(ids):
        by_len.setdefault(len(x), []).append(i)
    for idx in by_len.values():
        for b in range(0, len(idx), batch):
            rows = idx[b:b + batch]
            x = np.array([ids[i] for i in rows], np.int64)
            _, s = be.sessions["text_encoder"].run(None, {"input_ids": x, "attention_mask": np.ones_like(x)})
            out[rows] = s
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def stepper(be, text, masked: list[int] = ()):
    """The ONNX step of one caption (one row), the pieces `masked` hidden from the cross-attention."""
    step = be.stepper(text)
    if len(masked):
        step.feeds["word_mask"] = step.feeds["word_mask"].copy()
        step.feeds["word_mask"][0, list(masked)] = 0.0
    return step


def generate(be, text, seed: int, temperature: float, masked: list[int] = ()) -> tuple[list[int], np.ndarray]:
    """Codes and the cross-attention rows of the generated codes (M, L, H, N), the app's sampling
    (one row), optionally with the pieces `masked` hidden from the cross-attention."""
    from attt2m.models.sample import sample_tokens, settings

    step = stepper(be, text, masked)
    codes = sample_tokens(step, seed=seed, end_id=int(be.gen["end_id"]), max_codes=int(be.gen["max_codes"]),
                          **settings(be.sampling, temperature))
    return codes, np.stack(step.attention)[1:len(codes) + 1]


def teacher_forced(be, text, codes: list[int], masked: list[int] = ()) -> np.ndarray:
    """Logits (len(codes) + 1, K+1) of each next code given the caption and the codes before it."""
    step = stepper(be, text, masked)
    return np.stack([step(codes[i - 1] if i else -1, i) for i in range(min(len(codes) + 1, int(be.gen["max_codes"])))])


def word_feature(text, forms: tuple[str, ...]) -> np.ndarray | None:
    ks = word_pieces(text.pieces, forms)
    return text.words[ks].mean(0) if ks else None


def cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def pct(v) -> str:
    v = [x for x in v if x is not None and not np.isnan(x)]
    return f"{100 * np.mean(v):.1f}" if v else "-"


def num(v, f: str = ".3f") -> str:
    v = [x for x in v if x is not None and not np.isnan(x)]
    return format(float(np.mean(v)), f) if v else "-"


def table(header: list[str], rows: list[list]) -> None:
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")
    print()


# --- coverage: (row, column) keys of one train clip's labels, per combination ----------------------

def _cov_locomotion(L: dict) -> list[tuple[str, str]]:
    return [(a["gait"], "circle" if a.get("path") == "circle" else a["direction"])
            for a in L["actions"] if a["category"] == "locomotion"]


def _cov_speed(L: dict) -> list[tuple[str, str]]:
    return [(a["action"] if a["category"] == "leg" else a["category"], a["speed"])
            for a in L["actions"] if a.get("speed")]


def _cov_reps(L: dict) -> list[tuple[str, str]]:
    return [(a["action"], f"x{a['reps']}") for a in L["actions"] if a.get("reps")]


def _cov_while(L: dict) -> list[tuple[str, str]]:
    ctx = {"single": "standing", "then": "in a 'then'"}.get(L["composition"])
    if ctx is None:
        ctx = "while " + {"walk": "walking", "jog": "jogging", "run": "running"}[L["actions"][0]["gait"]]
    return [(a["action"], ctx) for a in L["actions"] if a["category"] in ("arm", "arms")]


def _cov_then(L: dict) -> list[tuple[str, str]]:
    def part(x: dict) -> str:
        return x["action"] if x["action"] in ("squat", "jump_in_place", "jump_forward") else "other"

    if L["composition"] == "single":
        return [(part(L["actions"][0]), "alone")]
    if L["composition"] != "then":
        return []
    return [(part(L["actions"][0]), "then " + part(L["actions"][1]))]


COVERAGE = {"jog backward": _cov_locomotion, "run in a circle": _cov_locomotion,
            "kick sideways quickly": _cov_speed, "clap three times": _cov_reps,
            "punch while walking": _cov_while, "squat then jump": _cov_then}
COVERAGE_TITLE = {"jog backward": "locomotion actions: gait x direction / path (jog backward, run in a circle)",
                  "kick sideways quickly": "actions with a speed: leg action or category x speed",
                  "clap three times": "actions with repetitions: action x count",
                  "punch while walking": "arm actions x context",
                  "squat then jump": "'then' pairs: first x second action (squat, jumps, other), and each alone"}


def coverage(train_labels: list[dict]) -> None:
    print("## 4. Coverage of the train split (clips; an action counted once per clip and pair)\n")
    done = set()
    for name, f in COVERAGE.items():
        if f in done:
            continue
        done.add(f)
        c = Counter(k for L in train_labels for k in set(f(L)))
        rows = sorted({r for r, _ in c})
        cols = sorted({k for _, k in c})
        print(f"{COVERAGE_TITLE[name]}\n")
        table(["", *cols], [[r, *[c.get((r, k), 0) for k in cols]] for r in rows])


# --- the run ----------------------------------------------------------------------------------------

def main() -> None:
    # not clips.arguments: this reads two fixed splits (test_unseen and train; test for table 1b), no -n / --split
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=None, help="exported model folder (default: public/models)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--per-combination", type=int, default=0, help="first N clips of each combination (0: all)")
    ap.add_argument("--temperature", type=float, default=None, help="default: the manifest's")
    ap.add_argument("--seen", type=int, default=40, help="test clips per neighbour group for the seen parts (table 1b)")
    a = ap.parse_args()
    from attt2m.corpus.build import HELD_OUT
    from attt2m.corpus.checks import check_motion
    from attt2m.motion.features import motion_joints
    from attt2m.runtime.onnx_backend import OnnxBackend

    t0 = time.time()
    be = OnnxBackend(a.models, threads=1)
    T = a.temperature if a.temperature is not None else float(be.sampling["temperature"])
    if float(be.sampling.get("guidance", 1)) != 1:
        raise SystemExit("composition.py probes one row per step: a model sampled with guidance 1")
    root = Path(a.data)

    def names(split: str) -> list[str]:
        return [line.strip() for line in open(root / f"{split}.txt") if line.strip()]

    def labels(n: str) -> dict:
        return json.loads((root / "labels" / f"{n}.json").read_text())

    def captions(n: str) -> list[str]:
        return [caption_of(x) for x in (root / "texts" / f"{n}.txt").read_text(encoding="utf-8").splitlines() if x.strip()]

    # training captions: unique text -> the clips that carry it
    train = names("train")
    train_labels = [labels(n) for n in train]
    cap_clips: dict[str, list[int]] = {}
    for i, n in enumerate(train):
        for c in captions(n):
            cap_clips.setdefault(c, []).append(i)
    train_caps = list(cap_clips)
    S = encode_sentences(be, train_caps)
    print(f"model {be.dir} ({be.manifest.get('model_version', '?')}), temperature {T}, guidance "
          f"{be.sampling.get('guidance', 1)}; {len(train)} train clips, {len(train_caps)} distinct captions "
          f"encoded in {time.time() - t0:.0f} s\n")

    def group_mask(pred: Pred, comp: str | None, words: tuple[str, ...] | None = None) -> np.ndarray:
        """Train captions in the group (any of their clips), of composition comp (None: any), holding a word of `words`."""
        m = np.zeros(len(train_caps), bool)
        for j, c in enumerate(train_caps):
            if words is not None and not set(re.findall(r"[a-z]+", c.lower())) & set(words):
                continue
            m[j] = any(in_group(pred, train_labels[i]) and (comp is None or train_labels[i]["composition"] == comp)
                       for i in cap_clips[c])
        return m

    masks: dict[tuple, np.ndarray] = {}

    def nearest(h: np.ndarray, pred: Pred, comp: str, words=None) -> tuple[int, float]:
        """The nearest train caption of the group (same composition if the group has one there)."""
        for cp in (comp, None):
            key = (id(pred), cp, words)
            if key not in masks:
                masks[key] = group_mask(pred, cp, words)
            m = masks[key]
            if m.any():
                sims = np.where(m, S @ h, -np.inf)
                j = int(sims.argmax())
                return j, float(sims[j])
        raise ValueError("empty group")

    def clip_of(j: int, pred: Pred) -> dict:
        return next(train_labels[i] for i in cap_clips[train_caps[j]] if in_group(pred, train_labels[i]))

    # held-out clips per combination
    unseen = names("test_unseen")
    per: dict[str, list[tuple[int, str, dict]]] = {k: [] for k in COMBINATIONS}
    for seed, n in enumerate(unseen):
        L = labels(n)
        x = np.load(root / "new_joint_vecs" / f"{n}.npy", mmap_mode="r")
        if not 40 <= len(x) < 200 or not L.get("held_out"):
            continue
        k = L["held_out"][0]
        if not a.per_combination or len(per[k]) < a.per_combination:
            per[k].append((seed, n, L))
    assert set(per) == set(HELD_OUT), "COMBINATIONS must name build.HELD_OUT's combinations"

    R: dict[str, dict[str, list]] = {k: {} for k in COMBINATIONS}

    def put(k: str, key: str, v) -> None:
        R[k].setdefault(key, []).append(v)

    examples: dict[str, list[str]] = {k: [] for k in COMBINATIONS}
    for k, comb in COMBINATIONS.items():
        for seed, n, L in per[k]:
            caps = captions(n)
            texts = [be.text(c) for c in caps]
            hs = np.stack([t.sentence for t in texts])
            hs = hs / np.linalg.norm(hs, axis=1, keepdims=True)
            # 2. the sentence feature, every caption of the clip
            for ci, (c, t, h) in enumerate(zip(caps, texts, hs)):
                jr, sr = nearest(h, comb.rest, L["composition"])
                jw, sw = nearest(h, comb.seen_word, L["composition"])
                j0 = int((S @ h).argmax())
                put(k, "cos rest", sr)
                put(k, "cos word", sw)
                put(k, "rest closer", float(sr > sw))
                put(k, "cos nearest", float(S[j0] @ h))
                g0 = [g for g, p in (("rest", comb.rest), ("word", comb.seen_word))
                      if any(in_group(p, train_labels[i]) for i in cap_clips[train_caps[j0]])]
                put(k, "nearest in rest", float("rest" in g0))
                put(k, "nearest in word", float("word" in g0))
                if len(caps) > 1:
                    put(k, "cos paraphrase", float(np.mean([h @ hs[o] for o in range(len(caps)) if o != ci])))
                jwn, _ = nearest(h, comb.seen_word, L["composition"], comb.word)
                wf, wn = word_feature(t, comb.word), word_feature(be.text(train_caps[jwn]), comb.word)
                if wf is not None and wn is not None:
                    put(k, "cos word feature", cos(wf, wn))
                if len(examples[k]) < 2 and ci == 0:
                    examples[k].append(f"{c!r}: rest {train_caps[jr]!r} ({sr:.3f}), word {train_caps[jw]!r} ({sw:.3f}), "
                                       f"nearest {train_caps[j0]!r} ({float(S[j0] @ h):.3f}, {'/'.join(g0) or 'other'})")
            # 1. generation from the first caption, checks against its own and the neighbours' labels
            t, h = texts[0], hs[0]
            codes, att = generate(be, t, seed, T)
            j = motion_joints(be.features(t, codes, seed))
            for key, v in check_motion(j, L).items():
                put(k, f"check {key}", float(v))
                put(k, f"check {key} {L['composition']}", float(v))
            jr, sr = nearest(h, comb.rest, L["composition"])
            jw, sw = nearest(h, comb.seen_word, L["composition"], comb.word)
            put(k, "margin", sr - sw)
            put(k, "margin key", float(check_motion(j, L).get(comb.key, np.nan)))
            for who, lab in (("rest", clip_of(jr, comb.rest)), ("word", clip_of(jw, comb.seen_word))):
                c = check_motion(j, lab)
                put(k, f"follows {who}", float(c["all"]))
                put(k, f"key {who}", float(c.get(comb.key, np.nan)))
            put(k, "length", len(codes))
            # 3. the cross-attention on the word: held-out caption vs its word neighbour, same seed
            share = attention_share(att, t.pieces, comb.word)
            tw = be.text(train_caps[jw])
            codes_w, att_w = generate(be, tw, seed, T)
            share_w = attention_share(att_w, tw.pieces, comb.word)
            nk = len(word_pieces(t.pieces, comb.word))
            for li in range(len(share)):
                put(k, f"att held-out L{li}", share[li])
                put(k, f"att word L{li}", share_w[li])
            put(k, "uniform held-out", nk / len(t.pieces) if nk else np.nan)
            put(k, "uniform word", len(word_pieces(tw.pieces, comb.word)) / len(tw.pieces))
            lab_w = clip_of(jw, comb.seen_word)
            jw_gen = motion_joints(be.features(tw, codes_w, seed))
            cw = check_motion(jw_gen, lab_w)
            put(k, "word neighbour own checks", float(cw["all"]))
            put(k, "mask word key full", float(cw.get(comb.key, np.nan)))
            # 6. the word hidden from the cross-attention (the sentence feature unchanged)
            for who, tx, lab, cs in (("held-out", t, L, codes), ("word", tw, lab_w, codes_w)):
                ks = word_pieces(tx.pieces, comb.word)
                cm, _ = generate(be, tx, seed, T, ks)
                c = check_motion(motion_joints(be.features(tx, cm, seed)), lab)
                put(k, f"mask {who} key", float(c.get(comb.key, np.nan)))
                put(k, f"mask {who} all", float(c["all"]))
                kl, _ = kl_top1(softmax(teacher_forced(be, tx, cs), T), softmax(teacher_forced(be, tx, cs, ks), T))
                put(k, f"mask {who} kl", float(kl.mean()))
                put(k, f"mask {who} kl first", float(kl[0]))
            # 5. the logit probe along the held-out caption's own codes
            pH = softmax(teacher_forced(be, t, codes), T)
            probes = {"rest": be.text(train_caps[jr]), "word": tw}
            if len(caps) > 1:
                probes["paraphrase"] = texts[1]
            S_ = len(pH)
            thirds = [np.arange(1, S_)[i * (S_ - 1) // 3:(i + 1) * (S_ - 1) // 3] for i in range(3)]
            for pn, pt in probes.items():
                kl, top = kl_top1(pH, softmax(teacher_forced(be, pt, codes), T))
                put(k, f"kl {pn} first", kl[0])
                put(k, f"top1 {pn} all", float(top.mean()))
                put(k, f"kl {pn} all", float(kl.mean()))
                for i, ix in enumerate(thirds):
                    if len(ix):
                        put(k, f"kl {pn} third{i}", float(kl[ix].mean()))
        print(f"# {k}: {len(per[k])} clips done ({time.time() - t0:.0f} s)", file=sys.stderr)

    # the seen parts on the test split: its whole clips in each neighbour group, first caption
    seen: dict[str, dict[str, list]] = {k: {} for k in COMBINATIONS}
    for seed, n in enumerate(names("test")):
        L = labels(n)
        todo = [(k, who) for k, comb in COMBINATIONS.items() for who, pred in (("rest", comb.rest), ("word", comb.seen_word))
                if in_group(pred, L) and len(seen[k].get(f"{who} all", [])) < a.seen]
        if not todo:
            continue
        x = np.load(root / "new_joint_vecs" / f"{n}.npy", mmap_mode="r")
        if not 40 <= len(x) < 200:
            continue
        t = be.text(captions(n)[0])
        codes, _ = generate(be, t, seed, T)
        c = check_motion(motion_joints(be.features(t, codes, seed)), L)
        for k, who in todo:
            seen[k].setdefault(f"{who} all", []).append(float(c["all"]))
            seen[k].setdefault(f"{who} key", []).append(float(c.get(COMBINATIONS[k].key, np.nan)))
    print(f"# test split's seen groups done ({time.time() - t0:.0f} s)", file=sys.stderr)

    report(R, per, examples, be)
    print(f"## 1b. The seen parts on `test` (up to the first {a.seen} whole clips of each neighbour group; first caption, "
          "seed = index in test.txt)\n")
    table(["combination", "rest group: n, all, the word's check, %", "word group: n, all, the word's check, %"],
          [[k, *[f"{len(seen[k].get(f'{w} all', []))}: {pct(seen[k].get(f'{w} all', []))}, "
                 f"{COMBINATIONS[k].key} {pct(seen[k].get(f'{w} key', []))}" for w in ("rest", "word")]] for k in COMBINATIONS])
    print("## 7. The sentence's lean and the outcome: held-out clips split at the combination's median of "
          "cos(rest neighbour) - cos(word neighbour) of the first caption\n")
    rows = []
    for k in COMBINATIONS:
        m, ok = np.array(R[k]["margin"]), np.array(R[k]["margin key"])
        if len(m) < 4:
            continue
        lo = m <= np.median(m)
        r = np.corrcoef(m, ok)[0, 1] if ok.std() > 0 else np.nan
        rows.append([k, len(m), f"{np.median(m):+.3f}", f"{COMBINATIONS[k].key}: {pct(ok[lo])} / {pct(ok[~lo])}", f"{r:+.2f}"])
    table(["combination", "n", "median lean to the rest", "the word's check, leaning less / more to the rest, %",
           "correlation (lean, check)"], rows)
    coverage(train_labels)
    print(f"total {time.time() - t0:.0f} s")


def report(R: dict, per: dict, examples: dict, be) -> None:
    ks = list(COMBINATIONS)
    nL = int(be.gen["n_layer_local"])
    print("## 1. Caption checks of one generated motion per held-out clip (first caption), %\n")
    checks = ["all", "action", "side", "speed", "reps", "direction", "path", "gait"]
    rows = []
    for k in ks:
        r, key = R[k], COMBINATIONS[k].key
        rows.append([k, len(per[k]), *[pct(r.get(f"check {c}", [])) for c in checks],
                     f"{key}: {pct(r[f'check {key}'])} / {pct(r['key rest'])} / {pct(r['key word'])}",
                     f"{pct(r['follows rest'])} / {pct(r['follows word'])}"])
        comps = sorted({L["composition"] for _, _, L in per[k]})
        for comp in comps if len(comps) > 1 else ():
            rows.append([f"... {comp}", len(r[f"check all {comp}"]), *[pct(r.get(f"check {c} {comp}", [])) for c in checks], "", ""])
    all_ = [x for k in ks for x in R[k]["check all"]]
    rows.append(["**all**", len(all_), pct(all_), *[""] * (len(checks) - 1), "",
                 f"{pct([x for k in ks for x in R[k]['follows rest']])} / {pct([x for k in ks for x in R[k]['follows word']])}"])
    table(["combination", "n", *checks, "the word's check against its own / the rest neighbour's / the word neighbour's labels",
           "all checks against the rest / word neighbour's labels"], rows)

    print("## 2. Sentence feature (MiniLM, int8 ONNX): cosine of each held-out caption to its nearest training captions\n")
    rows = []
    for k in ks:
        r, c = R[k], COMBINATIONS[k]
        rows.append([k, len(r["cos rest"]), f"{c.rest_name}: {num(r['cos rest'])}", f"{c.word_name}: {num(r['cos word'])}",
                     pct(r["rest closer"]), num(r["cos nearest"]), pct(r["nearest in rest"]), pct(r["nearest in word"]),
                     num(r.get("cos paraphrase", [])), num(r.get("cos word feature", []))])
    table(["combination", "captions", "rest neighbour", "word neighbour", "rest closer, %", "nearest overall",
           "nearest is a rest caption, %", "nearest is a word caption, %", "paraphrases (same clip)",
           "the word's own feature vs in the word neighbour"], rows)
    for k in ks:
        for e in examples[k]:
            print(f"- {k}: {e}")
    print()

    print("## 3. Cross-attention on the word (share of each code's attention, mean over heads and codes; "
          "uniform = the word's pieces / all pieces)\n")
    rows = []
    for k in ks:
        r = R[k]
        held = " / ".join(num(r[f"att held-out L{li}"]) for li in range(nL))
        seen = " / ".join(num(r[f"att word L{li}"]) for li in range(nL))
        rows.append([k, f"`{'/'.join(COMBINATIONS[k].word)}`", len(r["length"]), held, num(r["uniform held-out"]),
                     seen, num(r["uniform word"]), pct(r["word neighbour own checks"])])
    table(["combination", "word", "n", "held-out caption, " + " / ".join(f"L{li}" for li in range(nL)), "uniform",
           "word neighbour (seen), " + " / ".join(f"L{li}" for li in range(nL)), "uniform",
           "word neighbour's checks (all), %"], rows)

    print(f"## 5. Logit probe: KL(held-out || neighbour) of the next-code distribution at the sampling temperature, "
          "along the held-out caption's own codes (nats; first code / thirds of the rest), top-1 agreement\n")
    rows = []
    for k in ks:
        r = R[k]
        for pn in ("rest", "word", "paraphrase"):
            if f"kl {pn} all" not in r:
                continue
            rows.append([k, pn, len(r[f"kl {pn} all"]), num(r[f"kl {pn} first"], ".2f"),
                         *[num(r.get(f"kl {pn} third{i}", []), ".2f") for i in range(3)],
                         num(r[f"kl {pn} all"], ".2f"), pct(r[f"top1 {pn} all"])])
    table(["combination", "neighbour", "n", "KL first code", "KL 1st third", "KL 2nd third", "KL 3rd third",
           "KL mean", "top-1 agree, %"], rows)

    print("## 6. The word hidden from the cross-attention (word_mask 0 on its pieces; the sentence feature unchanged)\n")
    rows = []
    for k in ks:
        r, key = R[k], COMBINATIONS[k].key
        rows.append([k, len(r["mask held-out key"]), f"{key}: {pct(r[f'check {key}'])} / {pct(r['mask held-out key'])}",
                     f"{pct(r['check all'])} / {pct(r['mask held-out all'])}",
                     f"{num(r['mask held-out kl first'], '.2f')} / {num(r['mask held-out kl'], '.2f')}",
                     f"{key}: {pct(r['mask word key full'])} / {pct(r['mask word key'])}",
                     f"{pct(r['word neighbour own checks'])} / {pct(r['mask word all'])}",
                     f"{num(r['mask word kl first'], '.2f')} / {num(r['mask word kl'], '.2f')}"])
    table(["combination", "n", "held-out: the word's check, full / masked, %", "held-out: all, full / masked, %",
           "held-out: KL(full || masked), first code / mean", "word neighbour: the word's check, full / masked, %",
           "word neighbour: all, full / masked, %", "word neighbour: KL first / mean"], rows)


if __name__ == "__main__":
    main()
