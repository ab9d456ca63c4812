"""`golden.json`: what the web tests compare against (docs/contract.md), computed by running the
exported files through `attt2m.runtime.onnx_backend` (the same path the browser takes: int8 text encoder,
generator_step with its KV cache, the Mulberry32 sampler, vq_decoder) and
`attt2m.motion.features.motion_joints` (recovery, the rigid skeleton, grounding, the foot lock).
With a residual generator each case also holds `residual_codes` (M x (1 + R): the base codes, then the
residual passes' codes with the manifest's residual.sampling); its joints are decoded from every layer."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

PROMPTS = [
    ("a person walks forward and then turns around", 0),
    ("a person waves with the left hand", 1),
    ("a person waves with the right hand", 1),
    ("someone jumps up and down three times", 42),
    ("a man kicks with his right leg, then bows.", 7),
    ("the person sits down on a chair 🙂", 2026),
    ("run", 4294967295),
    ("with both arms outstretched at the side, bent at the elbow, the person raises arms straight "
     "overhead, before returning to the original position", 123456789),
    # > 62 word pieces: checks the web's truncation to max_tokens against the tokenizer's
    ("a person walks forward slowly, stops, looks to the left and to the right, raises both hands "
     "above the head, claps three times, turns around in a full circle, crouches down low to the "
     "ground, jumps up high, lands softly on both feet, and finally walks back to where they started, "
     "sits down on a wooden chair and rests there quietly for a while", 5),
    # unguided (guidance 1: one batch row), whatever the manifest's guidance: the app's "Guided" off
    ("a person waves with the left hand", 1, 1.0),
]
RECOVERY_FRAMES = 24
# a timeline of prompts (docs/contract.md "Timeline"): its segments (text, seconds or None: the model
# decides) and its seed; the web reproduces each segment's tokens bit for bit
TIMELINES = [
    ([("a person walks forward", None), ("jumps in place", 2.0), ("waves the right hand", None)], 3),
]


def sample_frames(T: int) -> list[int]:
    return sorted({0, T // 2, T - 1}) if T else []


def golden_case(backend, skel, text: str, seed: int, guidance: float | None = None) -> dict:
    """guidance None: the manifest's."""
    from attt2m.motion.features import motion_joints

    guidance = float(backend.sampling["guidance"] if guidance is None else guidance)
    g = backend.generate(text, seed, guidance=guidance)
    joints = motion_joints(g.features, skel) if len(g.features) else np.zeros((0, skel.n_joints, 3))
    frames = sample_frames(len(joints))
    layers = {} if g.residual_codes is None else {"residual_codes": g.residual_codes.tolist()}   # (M, 1 + R)
    return {"text": text, "seed": seed, "guidance": guidance, "ids": g.text.ids, "tokens": g.codes, **layers,
            "frames": len(g.features), "joints_sample": {"frames": frames, "values": joints[frames].astype(float).tolist()}}


def golden_timeline(backend, skel, segments, seed: int) -> dict:
    """One timeline through attt2m.runtime.generate.sample_timeline (what `attt2m generate --then`
    runs): each segment's tokens, prefix and frames, the whole motion's tokens, sampled joints (at the
    ends, the middle and each boundary)."""
    from attt2m.motion.features import motion_joints
    from attt2m.runtime.generate import Segment, sample_timeline

    r = sample_timeline(backend, [Segment(t, s) for t, s in segments], seed)
    joints = motion_joints(r["features"], skel)
    frames = sorted({*sample_frames(len(joints)), *[int(b) for _, b in r["bounds"][:-1]]})
    return {"seed": seed,
            "segments": [{"text": t, "seconds": s, "tokens": [int(c) for c in p["codes"]], "prefix": int(p["prefix"]),
                          "start_frame": int(a), "end_frame": int(b)}
                         for (t, s), p, (a, b) in zip(segments, r["plan"], r["bounds"])],
            "tokens": [int(c) for p in r["plan"] for c in p["codes"]], "frames": int(len(joints)),
            "joints_sample": {"frames": frames, "values": joints[frames].astype(float).tolist()}}


def build_golden(backend, skel, prompts=PROMPTS, timelines=TIMELINES) -> dict:
    from attt2m.motion.features import ground_feet, recover_joints

    cases = [golden_case(backend, skel, *p) for p in prompts]
    # recovery fixture: the decoded features of the first case that has frames (every layer's codes)
    feats = next((backend.decode(c.get("residual_codes", c["tokens"]), backend.text(c["text"]).sentence)
                  for c in cases if c["tokens"]), None)
    if feats is None:
        raise ValueError("golden: every golden prompt ended at once (no codes), no recovery fixture")
    from attt2m.motion.features import motion_joints

    feats = feats[:RECOVERY_FRAMES]
    joints = recover_joints(feats, skel)
    return {"model_version": backend.manifest["model_version"],
            "sampling": backend.manifest["sampling"], "cases": cases,
            "timelines": [golden_timeline(backend, skel, *t) for t in timelines],
            "recovery": {"features": feats.astype(float).tolist(),
                         "joints": joints.astype(float).tolist(),
                         "grounded": ground_feet(joints, feats, skel).astype(float).tolist(),
                         "motion": motion_joints(feats, skel).astype(float).tolist()}}


def write_golden(golden: dict, out: Path) -> Path:
    p = out / "golden.json"
    p.write_text(json.dumps(golden) + "\n", encoding="utf-8")
    return p


def rebuild(model_dir) -> dict:
    """golden.json of an exported folder computed again from its own files (the manifest's golden
    entry updated); refused if a case that was there gives other tokens. -> {cases, timelines}."""
    from attt2m.manifest import file_entry, write_manifest
    from attt2m.motion.skeleton import get_skeleton
    from attt2m.runtime.onnx_backend import OnnxBackend

    d = Path(model_dir)
    old = json.loads((d / "golden.json").read_text())
    backend = OnnxBackend(d, threads=1)
    new = build_golden(backend, get_skeleton(backend.manifest["skeleton"]["name"]))
    for a, b in zip(old["cases"], new["cases"]):
        if (a["text"], a["seed"], a["tokens"]) != (b["text"], b["seed"], b["tokens"]):
            raise ValueError(f"golden: {a['text']!r} (seed {a['seed']}) gives other tokens than {d}/golden.json holds")
    write_golden(new, d)
    m = {**backend.manifest, "files": {**backend.manifest["files"], "golden": file_entry(d, "golden.json")}}
    write_manifest(m, d)
    return {"cases": len(new["cases"]), "timelines": len(new["timelines"])}


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 2:
        print("usage: python -m attt2m.export.golden MODEL_DIR   (rewrites MODEL_DIR/golden.json from its files)",
              file=sys.stderr)
        raise SystemExit(2)
    print(json.dumps(rebuild(sys.argv[1])))
