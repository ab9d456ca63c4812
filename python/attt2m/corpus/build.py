"""Build the corpus: sample specs from a seed, render motions (procedural, or motion capture
with procedural layers), mirror each one, caption, check, extract features and write the
HumanML3D layout. Deterministic: motion i depends only on (seed, i, variety).

`variety` scales how differently each clip is performed (`procedural.Style`: posture, sway,
amplitude, aim, tempo and timing within the labels; for motion capture a time warp and arm and
head offsets). Its draws come from their own random stream, so variety 0 builds the corpus
exactly as it was built before styles existed (the shipped model's corpus)."""
from __future__ import annotations

import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from . import captions as C
from . import mocap
from .checks import check_motion
from .procedural import SPEED_SCALE, Style, Timeline, posture
from .rig import FPS, canonicalise, mirror

ARM_ONE = ["wave", "raise_forward", "raise_sideways", "raise_overhead", "punch", "reach", "point"]
ARM_BOTH = ["wave", "raise_forward", "raise_sideways", "raise_overhead", "clap", "cross", "stretch"]
LEG = ["kick_forward", "kick_sideways", "knee_raise", "stand_on_one_leg"]
BODY = ["squat", "jump_in_place", "jump_forward", "bow", "bend_over", "sit_down", "turn"]
WHILE_ARM = ["wave", "raise_forward", "raise_sideways", "raise_overhead", "punch", "point"]
REPS = {"punch", "clap", "kick_forward", "kick_sideways", "knee_raise", "squat", "jump_in_place",
        "jump_forward", "bow"}
MIN_S, MAX_S = 2.0, 9.8        # clip duration; 9.8 s = 196 feature frames
MIRROR_SWAP = {"left": "right", "right": "left", "clockwise": "counterclockwise",
               "counterclockwise": "clockwise"}

# held out of train / val / test: combinations never seen in training (the model saw each part)
HELD_OUT = {
    "jog backward": lambda a, L: a.get("gait") == "jog" and a.get("direction") == "backward",
    "run in a circle": lambda a, L: a.get("gait") == "run" and a.get("path") == "circle",
    "kick sideways quickly": lambda a, L: a["action"] == "kick_sideways" and a.get("speed") == "fast",
    "clap three times": lambda a, L: a["action"] == "clap" and a.get("reps") == 3,
    "punch while walking": lambda a, L: L["composition"] == "while" and a["action"] == "punch"
                                        and L["actions"][0].get("gait") == "walk",
    "squat then jump": lambda a, L: L["composition"] == "then" and L["actions"][0]["action"] == "squat"
                                    and L["actions"][1]["action"].startswith("jump"),
}


def held_out(labels: dict) -> list[str]:
    return [k for k, f in HELD_OUT.items() if any(f(a, labels) for a in labels["actions"])]


def _speed(rng) -> str:
    return str(rng.choice(["slow", "normal", "fast"], p=[0.25, 0.5, 0.25]))


def _reps(rng, act) -> int | None:
    return int(rng.choice([1, 2, 3], p=[0.35, 0.35, 0.3])) if act in REPS else None


def _standing_action(rng, cat: str | None = None) -> dict:
    cat = cat or str(rng.choice(["arm", "arms", "leg", "body"], p=[0.35, 0.2, 0.2, 0.25]))
    act = str(rng.choice({"arm": ARM_ONE, "arms": ARM_BOTH, "leg": LEG, "body": BODY}[cat]))
    a = {"category": cat, "action": act, "speed": _speed(rng), "reps": _reps(rng, act)}
    if cat == "arm" or cat == "leg":
        a["side"] = str(rng.choice(["left", "right"]))
    elif cat == "arms":
        a["side"] = "both"
    if act == "turn":
        a["angle"] = str(rng.choice(["left", "right", "around"]))
    if act in ("bend_over", "sit_down", "cross", "stretch"):
        a["speed"] = str(rng.choice(["slow", "normal"], p=[0.3, 0.7]))
    if act in ("turn", "stand_on_one_leg", "jump_in_place", "jump_forward"):
        a["speed"] = None          # no speed word: their pace is not varied
    return a


def _locomotion_action(rng, straight_only: bool = False, crossed: bool = False) -> dict:
    """crossed: every gait also goes backward and jogs go sideways too (but for the held-out pairs),
    so no direction word comes with one gait only."""
    gait = str(rng.choice(["walk", "jog", "run"], p=[0.5, 0.3, 0.2]))
    if gait == "walk":
        direction = str(rng.choice(["forward", "backward", "left", "right"], p=[0.45, 0.25, 0.15, 0.15]))
    elif gait == "jog" and crossed:
        direction = str(rng.choice(["forward", "backward", "left", "right"], p=[0.6, 0.2, 0.1, 0.1]))
    elif gait == "jog":
        direction = str(rng.choice(["forward", "backward"], p=[0.75, 0.25]))
    elif crossed:
        direction = str(rng.choice(["forward", "backward"], p=[0.75, 0.25]))
    else:
        direction = "forward"
    path = "straight"
    a = {"category": "locomotion", "action": gait, "gait": gait, "direction": direction,
         "speed": _speed(rng), "path": path}
    if direction == "forward" and not straight_only and rng.random() < 0.35:
        a["path"] = "circle"
        a["turn"] = str(rng.choice(["clockwise", "counterclockwise"]))
    return a


def action_duration(a: dict, rng) -> float:
    k = SPEED_SCALE[a.get("speed") or "normal"]
    act, reps = a["action"], a.get("reps") or 1
    if a["category"] in ("arm", "arms"):
        if act in ("punch", "clap"):
            return 0.6 + reps * (0.75 if act == "punch" else 0.6) * k
        return float(rng.uniform(1.6, 2.6)) * k
    if a["category"] == "leg":
        if act == "stand_on_one_leg":
            return float(rng.uniform(2.0, 3.5)) * k
        return 0.5 + reps * (0.9 if act.startswith("kick") else 1.2) * k
    if a["category"] == "body":
        return {"squat": 0.3 + reps * 1.6 * k, "jump_in_place": reps * 1.15 * k ** 0.5 + 0.1,
                "jump_forward": reps * 1.15 * k ** 0.5 + 0.1, "bow": 0.2 + reps * 1.7 * k,
                "bend_over": 2.6 * k, "sit_down": 1.8 * k,
                "turn": (2.2 if a.get("angle") == "around" else 1.5) * k}[act]
    raise ValueError(a)


def _apply(tl: Timeline, a: dict, t0: float, t1: float, rng) -> None:
    cat, act = a["category"], a["action"]
    if cat in ("arm", "arms"):
        for s in (["left", "right"] if a["side"] == "both" else [a["side"]]):
            tl.arm(t0, t1, s, act, a["speed"], a.get("reps") or 1)
    elif cat == "leg":
        tl.leg(t0, t1, a["side"], act, a.get("reps") or 1)
    elif act == "squat":
        tl.squat(t0, t1, a["reps"])
    elif act == "bow":
        tl.bow(t0, t1, a["reps"])
    elif act == "bend_over":
        tl.bend_over(t0, t1, a["speed"])
    elif act == "sit_down":
        tl.sit_down(t0, t1)
    elif act == "turn":
        tl.turn(t0, t1, {"left": 1, "right": -1, "around": float(rng.choice([-1, 1]))}[a["angle"]]
                * (np.pi if a["angle"] == "around" else np.pi / 2))
    elif act.startswith("jump"):
        t = t0
        for _ in range(a["reps"]):
            t = tl.jump(t, float(rng.uniform(0.5, 0.75)) if act == "jump_forward" else 0.0) + 0.05
    elif cat == "locomotion":
        rate = 0.0
        if a["path"] == "circle":
            rate = a["circle_rate"] * (1 if a["turn"] == "counterclockwise" else -1)
        tl.locomotion(t0, t1, a["gait"], a["direction"], a["speed"], rate)
    else:
        raise ValueError(a)


def _loco_duration(a: dict, rng) -> float:
    if a["path"] == "circle":
        dur = float(rng.uniform(6.5, 8.8))
        # cover ~0.9-1.1 turns in the moving time (ramps excluded)
        a["circle_rate"] = float(rng.uniform(0.85, 1.05)) * 2 * np.pi / (dur - 0.8)
        return dur
    return float(rng.uniform(3.0, 7.0))


def sample_spec(seed: int, i: int, crossed: bool = False) -> dict:
    """The spec of motion i: drawn again (same generator) until it fits in MAX_S, so slow
    actions are never squeezed."""
    rng = np.random.default_rng([seed, i])
    while True:
        spec = _draw(rng, seed, i, crossed)
        if spec is not None:
            return spec


def _draw(rng, seed: int, i: int, crossed: bool = False) -> dict | None:
    kind = str(rng.choice(["standing", "locomotion", "while", "then", "mocap"], p=[0.42, 0.18, 0.16, 0.18, 0.06]))
    pre = float(rng.uniform(0.25, 0.7))
    post = float(rng.uniform(0.4, 0.8))
    if kind == "standing":
        acts, comp = [_standing_action(rng)], "single"
        d = action_duration(acts[0], rng)
        acts[0]["start"], acts[0]["end"] = pre, pre + d
    elif kind == "locomotion":
        acts, comp = [_locomotion_action(rng, crossed=crossed)], "single"
        d = _loco_duration(acts[0], rng)
        acts[0]["start"], acts[0]["end"] = 0.1, 0.1 + d
    elif kind == "while":
        loco = _locomotion_action(rng, crossed=crossed)
        loco["direction"] = "forward" if rng.random() < 0.8 else loco["direction"]
        if loco["direction"] != "forward":
            loco.pop("turn", None), loco.update(path="straight")
        if loco["gait"] == "run":
            loco["gait"] = loco["action"] = "jog"
        if loco["gait"] == "jog" and loco["direction"] in ("left", "right"):
            loco["direction"] = "forward"
        side = str(rng.choice(["left", "right", "both"], p=[0.4, 0.4, 0.2]))
        act = str(rng.choice(WHILE_ARM))
        if side == "both" and act in ("punch", "point"):
            side = str(rng.choice(["left", "right"]))
        arm = {"category": "arm" if side != "both" else "arms", "action": act, "side": side,
               "speed": None, "reps": None}
        d = max(_loco_duration(loco, rng), 4.0)
        loco["start"], loco["end"] = 0.1, 0.1 + d
        arm["start"], arm["end"] = 0.1 + 0.2 * d, 0.1 + 0.85 * d
        acts, comp = [loco, arm], "while"
    elif kind == "then":
        comp = "then"
        r = rng.random()
        if r < 0.25:
            a1 = _locomotion_action(rng, straight_only=True, crossed=crossed)
            a1["speed"] = "normal"
            a2 = _standing_action(rng)
            while a2["action"] in ("jump_forward",):
                a2 = _standing_action(rng)
        elif r < 0.4:
            a1 = _standing_action(rng)
            while a1["action"] in ("sit_down",):
                a1 = _standing_action(rng)
            a2 = _locomotion_action(rng, straight_only=True, crossed=crossed)
            a2["speed"] = "normal"
        else:
            a1 = _standing_action(rng)
            while a1["action"] == "sit_down":
                a1 = _standing_action(rng)
            a2 = _standing_action(rng)
            while a2["action"] == a1["action"] or a2["category"] == a1["category"] == "leg":
                a2 = _standing_action(rng)
        d1 = _loco_duration(a1, rng) * 0.6 if a1["category"] == "locomotion" else action_duration(a1, rng)
        d2 = _loco_duration(a2, rng) * 0.6 if a2["category"] == "locomotion" else action_duration(a2, rng)
        gap = float(rng.uniform(0.2, 0.5))
        a1["start"], a1["end"] = pre, pre + d1
        a2["start"], a2["end"] = pre + d1 + gap, pre + d1 + gap + d2
        acts = [a1, a2]
    else:
        clip = mocap.CLIPS[int(rng.integers(len(mocap.CLIPS)))]
        a = {"category": "mocap", "action": mocap.ACTION[clip], "clip": clip,
             "rate": round(float(rng.uniform(0.85, 1.15)), 3)}     # a little time-warp for variety
        acts, comp = [a], "single"
        return {"seed": seed, "index": i, "kind": kind, "composition": comp, "actions": acts, "pre": pre, "post": post}
    end = max(a["end"] for a in acts) + post
    if acts[0]["category"] == "locomotion" and comp != "then":
        end = acts[0]["end"] + 0.05
    if end > MAX_S:
        return None
    duration = float(max(end, MIN_S))
    # sit_down stays seated: its window ends with the clip
    if acts[-1]["action"] == "sit_down":
        acts[-1]["end"] = min(acts[-1]["end"], duration - 0.4)
    return {"seed": seed, "index": i, "kind": kind, "composition": comp, "actions": acts, "duration": duration}


def style_for(spec: dict, variety: float) -> Style | None:
    """The clip's performer: drawn from the stream (seed, index, 11); None at variety 0."""
    if variety <= 0:
        return None
    return Style.draw(np.random.default_rng([spec["seed"], spec["index"], 11]), variety)


def render(spec: dict, variety: float = 0.0) -> tuple[np.ndarray, dict]:
    """spec -> joints (T,22,3) float64 canonicalised, labels."""
    rng = np.random.default_rng([spec["seed"], spec["index"], 7])
    style = style_for(spec, variety)
    if spec["kind"] == "mocap":
        a = spec["actions"][0]
        warp = None
        if style:     # a slow, smooth change of pace along the clip (the whole clip's rate is the spec's)
            w_rng = np.random.default_rng([spec["seed"], spec["index"], 12])
            warp = (min(0.9, 0.15 * variety) * float(w_rng.uniform(0.4, 1.0)), int(w_rng.integers(1, 3)),
                    float(w_rng.uniform(0, 2 * np.pi)))
        j = mocap.load_t2m(a["clip"], rate=a["rate"], warp=warp)
        if style:
            j = posture(j, style)
        pre, post = int(spec["pre"] * FPS), int(spec["post"] * FPS)
        j = np.concatenate([np.repeat(j[:1], pre, 0), j, np.repeat(j[-1:], post, 0)])
        n_max = int(MAX_S * FPS) + 1
        j = j[:n_max]
        if len(j) < MIN_S * FPS + 1:
            j = np.concatenate([j, np.repeat(j[-1:], int(MIN_S * FPS) + 1 - len(j), 0)])
        dur = (len(j) - 1) / FPS
        a = dict(a, start=0.0, end=dur)
        labels = {"composition": "single", "actions": [a], "duration": dur, "source": "mocap"}
        return canonicalise(j), labels
    n = int(round(spec["duration"] * FPS)) + 1
    tl = Timeline(n, rng, style=style)
    base = None
    acts = spec["actions"]
    if spec["composition"] == "while" and acts[0]["direction"] in ("forward", "backward") \
            and acts[0]["path"] == "straight" and acts[0]["gait"] == "walk" and acts[0]["speed"] != "fast" \
            and rng.random() < 0.6:
        base = mocap.locomotion_base(acts[0], n, rng)
    for a in acts:
        if base is None or a["category"] != "locomotion":
            _apply(tl, a, a["start"], a["end"], rng)
    if base is None:
        j = tl.render()
        source = "procedural"
    else:
        j = mocap.layer_arms(posture(base, style) if style else base, tl)
        source = "mocap:" + base_name(acts[0])
    labels = {"composition": spec["composition"], "actions": [
        {k: v for k, v in a.items() if k != "circle_rate"} for a in acts],
        "duration": (n - 1) / FPS, "source": source}
    return canonicalise(j), labels


def base_name(a: dict) -> str:
    return "walk" + ("(reversed)" if a["direction"] == "backward" else "")


def mirror_labels(labels: dict) -> dict:
    out = json.loads(json.dumps(labels))
    for a in out["actions"]:
        for k in ("side", "direction", "turn", "angle"):
            if a.get(k) in MIRROR_SWAP:
                a[k] = MIRROR_SWAP[a[k]]
    out["mirrored"] = True
    return out


def make_pair(seed: int, i: int, variety: float = 0.0, crossed: bool = False) -> list[tuple[str, np.ndarray, dict, list[str]]]:
    spec = sample_spec(seed, i, crossed)
    j, labels = render(spec, variety)
    out = []
    for name, jj, ll in ((f"{i:06d}", j, labels), (f"M{i:06d}", mirror(j), mirror_labels(labels))):
        ll = dict(ll, name=name, group=f"{i:06d}")
        rng = np.random.default_rng([seed, i, 1 if name.startswith("M") else 0])
        caps = C.make_captions(ll, rng, int(rng.integers(3, 5)))
        out.append((name, jj, ll, caps))
    return out


SEGMENT_CAPTIONS = 3   # timed captions per segment of a "then" motion


def segment_frames(labels: dict, n_frames: int) -> list[tuple[int, int]]:
    """The feature frames [a, b) of each segment of a "then" motion (two actions one after the
    other), tiling its n_frames: segment 1 runs from the start to the middle of the gap between
    the actions, segment 2 from there to the end. [] for any other motion."""
    acts = labels["actions"]
    if labels["composition"] != "then" or len(acts) != 2 or not all("start" in a and "end" in a for a in acts):
        return []
    b = int(round((acts[0]["end"] + acts[1]["start"]) / 2 * FPS))
    b = min(max(b, 1), n_frames - 1)
    return [(0, b), (b, n_frames)]


def segments(labels: dict, n_frames: int, seed: int, i: int) -> list[dict]:
    """labels["segments"] of a motion (see segment_frames): per segment its seconds [start, end)
    (what its timed text lines say), frames [a, b), the index of its action in labels["actions"]
    and SEGMENT_CAPTIONS captions of that action alone (the grammar's single-action captions),
    drawn from a stream of their own (seed, i, mirrored, 20 + k), so that the whole motion's
    captions are what they were before segments existed."""
    out = []
    for k, (a, b) in enumerate(segment_frames(labels, n_frames)):
        rng = np.random.default_rng([seed, i, 1 if labels.get("mirrored") else 0, 20 + k])
        caps = C.make_captions({"composition": "single", "actions": [labels["actions"][k]]}, rng, SEGMENT_CAPTIONS)
        out.append({"start": round(a / FPS, 2), "end": round(b / FPS, 2), "frames": [a, b], "action": k,
                    "captions": caps})
    return out


def segment_labels(labels: dict, k: int) -> dict:
    """Segment k of a motion (labels["segments"][k]) as labels of a motion of its own, for
    check_motion on its frames alone: its one action, timed from the segment's start, and the
    duration of its frames (so a window of those frames is read at scale 1)."""
    seg = labels["segments"][k]
    a, b = seg["frames"]
    dur = (b - a - 1) / FPS
    act = dict(labels["actions"][seg["action"]])
    act["start"] = min(max(act["start"] - a / FPS, 0.0), dur)
    act["end"] = min(max(act["end"] - a / FPS, act["start"]), dur)
    return {"composition": "single", "actions": [act], "duration": dur, "source": labels.get("source"), "segment": k}


def _worker(args):
    from attt2m.motion.features import extract_features, recover_joints
    seed, i, out, variety, crossed = args
    rows = []
    for name, j, labels, caps in make_pair(seed, i, variety, crossed):
        feats = extract_features(j.astype(np.float32)).astype(np.float32)
        rec = recover_joints(feats).astype(np.float32)
        res = check_motion(rec, labels)
        segs = segments(labels, len(feats), seed, i)
        labels = dict(labels, captions=caps, held_out=held_out(labels), checks=res, **({"segments": segs} if segs else {}))
        for k, s in enumerate(segs):                  # each segment judged on its own frames
            s["checks"] = check_motion(rec[s["frames"][0]:s["frames"][1]], segment_labels(labels, k))
        np.save(out / "new_joint_vecs" / f"{name}.npy", feats)
        np.save(out / "new_joints" / f"{name}.npy", rec)
        (out / "texts" / f"{name}.txt").write_text(
            C.text_lines(caps) + "".join(C.timed_lines(s["captions"], s["start"], s["end"]) for s in segs))
        (out / "labels" / f"{name}.json").write_text(json.dumps(labels, indent=1, sort_keys=True) + "\n")
        rows.append((name, labels["group"], bool(labels["held_out"]), res["all"], len(feats)))
    return rows


def write_stats(out: Path, train: list[str], skel=None) -> None:
    """OUT/Mean.npy, OUT/Std.npy from the `train` motions, the way HumanML3D makes them
    (`features.normalisation_stats`: Std averaged per feature group). `skel=None`: inferred
    from the first motion's feature dim."""
    from attt2m.data.readers import read_motion
    from attt2m.motion.features import normalisation_stats
    from attt2m.motion.skeleton import skeleton_for_dim

    s1, s2, count = 0.0, 0.0, 0
    for n in train:               # running sums in float64: the features never sit in memory at once
        f = read_motion(out / "new_joint_vecs" / f"{n}.npy", skel).astype(np.float64)
        skel = skel or skeleton_for_dim(f.shape[1])
        s1, s2, count = s1 + f.sum(0), s2 + (f * f).sum(0), count + len(f)
    mean, std = normalisation_stats(s1, s2, count, skel)
    np.save(out / "Mean.npy", mean)
    np.save(out / "Std.npy", std)


def build(out: Path, seed: int = 0, limit: int | None = None, n_motions: int = 10400,
          workers: int = 2, variety: float = 0.0, crossed: bool = False, log=print) -> dict:
    out = Path(out)
    for d in ("new_joint_vecs", "new_joints", "texts", "labels"):
        (out / d).mkdir(parents=True, exist_ok=True)
    total = n_motions if limit is None else min(limit, n_motions)
    n_pairs = (total + 1) // 2
    t0 = time.time()
    jobs = [(seed, i, out, variety, crossed) for i in range(n_pairs)]
    if workers > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            rows = [r for rr in pool.imap(_worker, jobs, chunksize=16) for r in rr]
    else:
        rows = [r for job in jobs for r in _worker(job)]
    rows = rows[:total]
    # splits by group (a motion and its mirror together)
    rng = np.random.default_rng([seed, 99])
    groups = sorted({r[1] for r in rows})
    held = {r[1] for r in rows if r[2]}
    u = dict(zip(groups, rng.random(len(groups))))
    split = {}
    for g in groups:
        split[g] = "test_unseen" if g in held else "train" if u[g] < 0.8 else "val" if u[g] < 0.9 else "test"
    names = {s: [r[0] for r in rows if split[r[1]] == s] for s in ("train", "val", "test", "test_unseen")}
    for s, ns in names.items():
        (out / f"{s}.txt").write_text("".join(n + "\n" for n in ns))
    # drop files of an odd last mirror cut by --limit
    kept = {r[0] for r in rows}
    for d, ext in (("new_joint_vecs", ".npy"), ("new_joints", ".npy"), ("texts", ".txt"), ("labels", ".json")):
        for p in (out / d).iterdir():
            if p.name[: -len(ext)] not in kept:
                p.unlink()
    if not names["train"]:
        raise ValueError(f"corpus {out}: no training motion (limit {limit} too small?)")
    write_stats(out, names["train"])
    stats = {"motions": len(rows), "seed": seed, **({"variety": variety} if variety else {}),
             **({"crossed": True} if crossed else {}), "splits": {s: len(v) for s, v in names.items()},
             "checks_passed": int(sum(r[3] for r in rows)), "frames": int(sum(r[4] for r in rows)),
             "held_out": list(HELD_OUT)}
    (out / "corpus.json").write_text(json.dumps(stats, indent=1) + "\n")
    log(json.dumps(dict(stats, seconds=round(time.time() - t0, 1))))
    return stats
