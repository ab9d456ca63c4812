"""Writes web/test/fixtures/timeline.json: Python's timeline of prompts (docs/contract.md "Timeline";
issue #25) for continuation.test.ts, pipeline.test.ts, e2e/timeline.spec.ts and
python/tests/test_timeline_fixture.py. Rerun after an export of public/models:

    .venv/bin/python web/test/make_timeline_fixture.py

- rules: attt2m.models.sample's segment_seed, seconds_to_codes and segment_plan over many inputs,
  and attt2m.runtime.generate.check_timeline's verdict (which segments are bad) on bad timelines;
- splice: attt2m.runtime.generate.decode_timeline over a pseudo-decoder (seeded float32 frames per
  call), the frames of every call and the spliced result, bit for bit;
- model: the shipped model through attt2m.runtime.onnx_backend (Python onnxruntime, what `attt2m
  generate --then` runs): a three-segment timeline (the model decides, 2.0 s, the model decides)
  for three seeds: each segment's codes, prefix length and frames, the whole motion's tokens; for
  the first seed also the spliced features at the frames around each boundary and the joints
  (motion_joints of the whole motion) at a few frames; with the model_version and the sha256 of
  the graphs it was made with;
- residual: the same timeline (seed 3) on web/test/fixtures/residual (a residual generator and a
  decoder of every layer, code_layers 3: each segment's residual passes over its own codes with its
  seed, the decode reading the rows), its text encoder and tokenizer public/models' files: codes,
  every layer's rows, frames and features around the boundaries.
"""
import json
import tempfile
from pathlib import Path

import numpy as np

from attt2m.models import sample as S
from attt2m.motion.features import motion_joints
from attt2m.runtime import generate as G
from attt2m.runtime.onnx_backend import OnnxBackend

OUT = Path(__file__).with_name("fixtures") / "timeline.json"

# ---------------------------------------------------------------- the rules
seeds = [[s, k, S.segment_seed(s, k)] for s in [0, 3, 7, -1, -5, 2 ** 32 - 1, 4294967296, 123456789012345, -999999999999]
         for k in range(8)]
secs = [[s, fps, S.seconds_to_codes(s, fps, 4, 49)] for s in [0.4, 0.5, 0.6, 1.0, 1.3, 2.0, 2.5, 3.14, 4.9, 5.0, 7.25, 9.7, 9.8]
        for fps in [20, 12.5]]
plans = [[n, c, mn, *S.segment_plan(n, c, 49, mn)] for n in [0, 1, 5, 11, 12, 13, 40, 200]
         for c in [None, 1, 2, 10, 36, 37, 47, 48, 49] for mn in [0, 1, 3]]


def verdict(segs):
    try:
        G.check_timeline([G.Segment(t, s) for t, s in segs])
        return None
    except ValueError as e:
        return str(e)


checks = [dict(segments=[list(x) for x in segs], message=verdict(segs)) for segs in [
    [("walk", None), ("  ", None), ("jump", None)],
    [("walk", None), *[(f"step {k}", None) for k in range(8)]],
    [("walk", None), ("jump", 12.0)],
    [("walk", 0.2), ("jump", None)],
    [("walk", None), ("", None), ("jump", 0.0)],
    [("walk", 0.4), ("jump", 9.8), ("wave", None)],
]]

# ---------------------------------------------------------------- the splice, over a pseudo-decoder
rng = np.random.default_rng(25)
D = 3
splice_cases = []
for seg_codes in [[10, 3, 5], [2, 1, 7, 14], [1], [20, 2, 9], [3, 3, 3, 3]]:
    codes = [[int(c) for c in rng.integers(0, 100, n)] for n in seg_codes]
    calls = []

    def decode(c, sentence):
        x = rng.normal(size=(4 * len(c), D)).astype(np.float32)
        calls.append(x)
        return x

    f, bounds = G.decode_timeline(decode, codes, [None] * len(codes))
    splice_cases.append(dict(codes=codes, calls=[x.astype(float).ravel().tolist() for x in calls],
                             features=f.astype(float).ravel().tolist(), bounds=[list(b) for b in bounds]))

# ---------------------------------------------------------------- the shipped model
backend = OnnxBackend(threads=1)
m = backend.manifest
skel = G.backend_skeleton(backend)
TIMELINE = [("a person walks forward", None), ("jumps in place", 2.0), ("waves the right hand", None)]
cases = []
for k, seed in enumerate([3, 7, 2026]):
    r = G.sample_timeline(backend, [G.Segment(t, s) for t, s in TIMELINE], seed)
    case = dict(seed=seed, segments=[dict(text=t, seconds=s, codes=[int(c) for c in p["codes"]], prefix=p["prefix"],
                                          start_frame=int(a), end_frame=int(b),
                                          **({"residual_codes": p["residual_codes"].tolist()} if "residual_codes" in p else {}))
                                     for (t, s), p, (a, b) in zip(TIMELINE, r["plan"], r["bounds"])],
                tokens=[int(c) for p in r["plan"] for c in p["codes"]], frames=int(len(r["features"])))
    if k == 0:                       # the spliced features and the joints of one case
        feats = r["features"]
        joints = motion_joints(feats, skel)
        T = len(feats)
        near = sorted({b + d for _, b in r["bounds"][:-1] for d in (-25, -24, -17, -16, -9, -1, 0, 1) if 0 <= b + d < T})
        jf = sorted({0, T // 2, T - 1, *[b - 1 for _, b in r["bounds"][:-1]], *[b for _, b in r["bounds"][:-1]]})
        case["features_sample"] = dict(frames=near, values=feats[near].astype(float).tolist())
        case["joints_sample"] = dict(frames=jf, values=joints[jf].astype(float).tolist())
    cases.append(case)



def boundary_sample(r) -> dict:
    feats, T = r["features"], len(r["features"])
    near = sorted({b + d for _, b in r["bounds"][:-1] for d in (-25, -24, -17, -16, -9, -1, 0, 1) if 0 <= b + d < T})
    return dict(frames=near, values=feats[near].astype(float).tolist())


# the residual fixture's graphs with public/models' text encoder and tokenizer (its manifest names them)
RES = Path(__file__).with_name("fixtures") / "residual"
with tempfile.TemporaryDirectory() as tmp:
    rm = json.loads((RES / "manifest.json").read_text())
    for k, f in rm["files"].items():
        src = RES / f["path"] if (RES / f["path"]).exists() else backend.dir / f["path"]
        (Path(tmp) / f["path"]).symlink_to(src.resolve())
    (Path(tmp) / "manifest.json").symlink_to((RES / "manifest.json").resolve())
    rb = OnnxBackend(tmp, threads=1)
    r = G.sample_timeline(rb, [G.Segment(t, s) for t, s in TIMELINE], 3)
    residual = dict(model_version=rm["model_version"], seed=3, code_layers=rm["decoder"]["code_layers"],
                    segments=[dict(text=t, seconds=s, codes=[int(c) for c in p["codes"]], prefix=p["prefix"],
                                   residual_codes=p["residual_codes"].tolist(), start_frame=int(a), end_frame=int(b))
                              for (t, s), p, (a, b) in zip(TIMELINE, r["plan"], r["bounds"])],
                    frames=int(len(r["features"])), features_sample=boundary_sample(r))

OUT.parent.mkdir(exist_ok=True)
OUT.write_text(json.dumps(dict(
    rules=dict(max_codes=49, frames_per_code=4, seeds=seeds, seconds=secs, plans=plans, checks=checks),
    splice=dict(D=D, cases=splice_cases),
    model=dict(model_version=m["model_version"], generator_step_sha256=m["files"]["generator_step"]["sha256"],
               generator_prefill_sha256=m["files"].get("generator_prefill", {}).get("sha256"),
               vq_decoder_sha256=m["files"]["vq_decoder"]["sha256"], sampling=m["sampling"], cases=cases),
    residual=residual,
)))
print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")
