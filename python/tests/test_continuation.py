"""Continuation (issue #25): the corpus's timed segment captions, training on a prefix of codes with
the loss on the new segment only, sampling after a prefilled prefix (no random draws), and
`attt2m generate --then` (a timeline of prompts: JSON segments that tile the motion, clear errors)."""
from __future__ import annotations

import argparse
import json
import subprocess
import types
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from attt2m.corpus import build as B
from attt2m.corpus import captions as C
from attt2m.corpus.checks import check_motion
from attt2m.data.readers import load_dataset, read_texts
from attt2m.models import sample as S
from attt2m.models.config import preset
from attt2m.models.gla import GLATransformer, TorchStepper
from attt2m.runtime import generate as G
from attt2m.training import cli, gpt, loop

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[2]
BEFORE = "85b629f0f22310165d1badd9727d5e634a73e5f7"     # the commit continuation was built on


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("corpus") / "c"
    B.build(out, seed=3, limit=60, workers=1, log=lambda *_: None)
    return out


@pytest.fixture(scope="module")
def vq_run(corpus, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "vq"
    assert cli.main(["vq", "--data", str(corpus), "--out", str(out), "--preset", "tiny", "--threads", "1"]) == 0
    return out


def names(root: Path, split: str | None = None) -> list[str]:
    if split:
        return (root / f"{split}.txt").read_text().split()
    return sorted(p.stem for p in (root / "labels").glob("*.json"))


# ---------------------------------------------------------------- the corpus's timed lines
def test_then_motions_have_timed_lines_per_segment_that_the_readers_cut(corpus):
    n_then = 0
    for n in names(corpus):
        labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
        caps = read_texts(corpus / "texts" / f"{n}.txt")
        feats = np.load(corpus / "new_joint_vecs" / f"{n}.npy")
        whole, timed = [c for c in caps if c.whole], [c for c in caps if not c.whole]
        assert [c.text for c in whole] == labels["captions"]           # the whole motion's lines as before
        if labels["composition"] != "then":
            assert not timed and "segments" not in labels, n
            continue
        n_then += 1
        segs = labels["segments"]
        assert [s["frames"][0] for s in segs] == [0, segs[0]["frames"][1]] and segs[-1]["frames"][1] == len(feats)
        a1, a2 = labels["actions"]
        assert a1["end"] * 20 <= segs[1]["frames"][0] + 1 and segs[1]["frames"][0] <= a2["start"] * 20 + 1   # in the gap
        for k, s in enumerate(segs):
            lines = [c for c in timed if (c.start, c.end) == (s["start"], s["end"])]
            assert [c.text for c in lines] == s["captions"] and len(lines) == B.SEGMENT_CAPTIONS
            assert [int(s["start"] * 20), int(s["end"] * 20)] == s["frames"]       # what the readers cut
            # the captions of that action alone (the single-action grammar): no "then" in them
            assert all(" then " not in c and not c.startswith("first") for c in s["captions"])
    assert n_then >= 6
    entries = load_dataset(corpus, "train")
    subs = [e for e in entries if e.name != e.clip]
    assert subs, "no segment long enough to be an entry of its own"
    for e in subs:
        labels = json.loads((corpus / "labels" / f"{e.clip}.json").read_text())
        seg = next(s for s in labels["segments"] if s["frames"][0] == e.start_frame)
        full = np.load(corpus / "new_joint_vecs" / f"{e.clip}.npy")
        assert e.name == f"{e.clip}@{seg['frames'][0]}-{seg['frames'][1]}"
        np.testing.assert_array_equal(e.features, full[seg["frames"][0]:seg["frames"][1]])
        assert sorted(c.text for c in e.captions) == sorted(seg["captions"])
    whole_entries = [e for e in entries if e.name == e.clip]
    assert len(whole_entries) == len(names(corpus, "train"))


def test_each_segment_passes_its_own_checks_on_its_own_frames(corpus):
    judged = passed = 0
    for n in names(corpus):
        labels = json.loads((corpus / "labels" / f"{n}.json").read_text())
        joints = np.load(corpus / "new_joints" / f"{n}.npy")
        for k, s in enumerate(labels.get("segments", [])):
            a, b = s["frames"]
            sl = B.segment_labels(labels, k)
            assert sl["composition"] == "single" and sl["actions"][0]["action"] == labels["actions"][k]["action"]
            res = check_motion(joints[a:b], sl)
            assert res == s["checks"], (n, k)
            judged += 1
            passed += res["all"]
    assert judged >= 12 and passed >= 0.95 * judged, (passed, judged)


# the whole-motion caption lines of motions 0-11 (and mirrors) of seed 0, as the builder wrote them
# before segments existed (commit 85b629f); test_corpus_variety.py pins the motions themselves
CAPTIONS_DIGEST = "a87120be56c3b03f43c93efefbd52833f12a293224010ceacf23e1b333cbac55"


def test_segments_do_not_change_the_motions_or_their_captions():
    import hashlib

    h = hashlib.sha256()
    for i in range(12):
        for _, _, _, caps in B.make_pair(0, i):
            h.update(C.text_lines(caps).encode())
    assert h.hexdigest() == CAPTIONS_DIGEST
    i = next(i for i in range(60) if B.sample_spec(3, i)["composition"] == "then")
    (name, j, labels, caps), _ = B.make_pair(3, i)
    segs = B.segments(labels, len(j) - 1, 3, i)                    # segments draw from streams of their own
    assert len(segs) == 2 and all(len(s["captions"]) == B.SEGMENT_CAPTIONS for s in segs)
    assert B.segments(labels, len(j) - 1, 3, i) == segs
    assert B.segment_frames({"composition": "single", "actions": labels["actions"][:1]}, 100) == []


# ---------------------------------------------------------------- training
def _args(data, vq, out):
    return argparse.Namespace(data=str(data), vq=str(vq), out=str(out), init=None, device="cpu")


def _losses(run: Path):
    return [(m["step"], m["loss"], m["acc"]) for m in loop.read_jsonl(run / "metrics.jsonl") if m["split"] == "train"]


def _gpt_before():
    """training/gpt.py as it was before continuation (git show BEFORE:...), as a module."""
    r = subprocess.run(["git", "-C", str(REPO), "show", f"{BEFORE}:python/attt2m/training/gpt.py"],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"git cannot show {BEFORE[:7]} here: {r.stderr.strip()[:200]}")
    mod = types.ModuleType("gpt_before_continuation")
    exec(compile(r.stdout, f"{BEFORE[:7]}:training/gpt.py", "exec"), mod.__dict__)
    return mod


def test_share_zero_trains_exactly_as_before_continuation(corpus, vq_run, tmp_path):
    def cfg(share=0.0):
        c = preset("gpt", "tiny")
        c.steps, c.eval_every, c.continuation_share = 4, 100, share
        c.model.max_codes = 49
        return c

    _gpt_before().GPTTrainer(cfg(), _args(corpus, vq_run, tmp_path / "before")).run()
    gpt.GPTTrainer(cfg(), _args(corpus, vq_run, tmp_path / "now")).run()
    before, now = _losses(tmp_path / "before"), _losses(tmp_path / "now")
    assert len(now) == 4 and now == before                                 # bit for bit
    a = torch.load(tmp_path / "before" / "ckpt.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "now" / "ckpt.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    gpt.GPTTrainer(cfg(0.5), _args(corpus, vq_run, tmp_path / "cont")).run()
    assert _losses(tmp_path / "cont") != now                               # the share changes the batches
    items = torch.load(tmp_path / "cont" / "continuation_train.pt", weights_only=False)["items"]
    assert items and all(1 <= len(p) <= S.PREFIX_CODES and len(p) + 1 + len(t) <= 49 for ph, _ in items for p, t in ph)


def test_continuation_items_cut_the_clip_codes_at_the_segment_boundary():
    from attt2m.data.readers import Caption, Entry

    e = Entry("x", np.zeros((100, 4), np.float32), [Caption("whole", ("w/X",))], timed=[
        Caption("first", ("f/X",), 0.0, 2.0), Caption("second", ("s/X",), 2.0, 5.0), Caption("again", ("a/X",), 2.0, 5.0)])
    codes = [np.arange(25, dtype=np.int16), np.arange(100, 124, dtype=np.int16)]     # phases 0 and 2 (fpc 4)
    (pairs, caps), = gpt.continuation_items([e], [codes], 20.0, 4, 2, 49)
    assert caps == ["second", "again"]
    (p0, t0), (p2, t2) = pairs
    assert list(p0) == list(range(0, 10)) and list(t0) == list(range(10, 25))        # frame 40 = code 10 at phase 0
    assert list(p2) == list(range(100, 110)) and list(t2) == list(range(110, 124))   # (40 - 2) / 4 + 0.5 -> 10
    (pairs, _), = gpt.continuation_items([e], [codes], 20.0, 4, 2, 49, prefix_codes=4)
    assert list(pairs[0][0]) == [6, 7, 8, 9]
    (pairs, _), = gpt.continuation_items([e], [codes], 20.0, 4, 2, 18)               # prefix + end + target <= max
    assert [(len(p), len(t)) for p, t in pairs] == [(2, 15), (3, 14)]
    gap = Entry("y", e.features, e.captions, timed=[Caption("a", ("a/X",), 0.0, 1.0), Caption("b", ("b/X",), 2.0, 3.0)])
    assert gpt.continuation_items([gap], [codes], 20.0, 4, 2, 49) == []              # not consecutive


def test_the_loss_leaves_the_prefix_out():
    cfg = preset("gpt", "tiny")
    cfg.model.max_codes, cfg.continuation_share = 20, 0.5
    model = GLATransformer(cfg.model).eval()
    tr = gpt.GPTTrainer.__new__(gpt.GPTTrainer)
    tr.cfg, tr.model, tr.net, tr.device, tr.teacher = cfg, model, model, torch.device("cpu"), None
    K, end, pad, M = 32, cfg.model.end_id, cfg.model.pad_id, 20
    g = torch.Generator().manual_seed(0)
    target = torch.full((2, M + 1), pad)
    seq0 = torch.randint(0, K, (9,), generator=g)                 # row 0: prefix of 4, then 5 codes
    seq1 = torch.randint(0, K, (6,), generator=g)                 # row 1: no prefix, 6 codes
    target[0, :9], target[0, 9] = seq0, end
    target[1, :6], target[1, 6] = seq1, end
    sent, words, mask = torch.randn(2, 384, generator=g), torch.randn(2, 3, 384, generator=g), torch.ones(2, 3)
    prefix = torch.tensor([4, 0])
    loss, m = tr.loss((target, sent, words, mask, prefix))
    with torch.no_grad():
        logits = model(target[:, :-1], sent, words, mask)           # the prefix codes are inputs (positions 1..4)
    lp = F.log_softmax(logits, -1)
    want = [-lp[0, p, target[0, p]] for p in range(4, 10)] + [-lp[1, p, target[1, p]] for p in range(0, 7)]
    loss = loss.detach()
    assert float(loss) == pytest.approx(float(torch.stack(want).mean()), rel=1e-6)
    with_prefix = [-lp[0, p, target[0, p]] for p in range(0, 4)] + want
    assert float(loss) != pytest.approx(float(torch.stack(with_prefix).mean()), rel=1e-3)
    # changing what the prefix positions would be asked to predict changes nothing; changing a new code does
    t2 = target.clone()
    t2[0, 5] = (t2[0, 5] + 1) % K
    assert float(tr.loss((t2, sent, words, mask, prefix))[0].detach()) != pytest.approx(float(loss), rel=1e-6)
    data = gpt.GPTData([([np.arange(5, dtype=np.int16)], ["c"])], {"c": (np.zeros((2, 384), np.float32), np.zeros(384, np.float32)),
                                                                     "d": (np.zeros((3, 384), np.float32), np.zeros(384, np.float32))},
                       cfg.model, [([(np.array([1, 2, 3], np.int16), np.array([7, 8], np.int16))], ["d"])], 0.999)
    t, _, _, _, pre = data.batch(torch.Generator().manual_seed(1), 2)
    # the prefix, the end token (the segment before ended there), the new codes and end; no loss on 4 positions
    assert pre.tolist() == [4, 4] and t[0, :7].tolist() == [1, 2, 3, end, 7, 8, end] and (t[0, 7:] == pad).all()


# ---------------------------------------------------------------- sampling with a prefix
def test_a_prefix_is_prefilled_without_random_draws():
    calls = []
    rng = np.random.default_rng(0)
    table = rng.normal(size=(60, 9)).astype(np.float32)

    def step(prev, pos):                                  # logits of the new code depend on how far it is
        calls.append((prev, pos))
        return table[pos - L]

    L = 0
    plain = S.sample_tokens(step, seed=5, end_id=8, max_codes=20, min_codes=3)
    calls.clear()
    L = 3
    cont = S.sample_tokens(step, seed=5, end_id=8, max_codes=20, min_codes=3, prefix=[4, 1, 6])
    assert cont == plain                                  # the same u for new code i: the prefix drew nothing
    assert calls[:4] == [(-1, 0), (4, 1), (1, 2), (6, 3)]  # prefill, then new code 0 after the prefix's last
    assert [p for _, p in calls] == list(range(3 + len(cont) + (len(cont) < 20)))
    assert S.sample_tokens(step, seed=5, end_id=8, max_codes=20, min_codes=3, prefix=[4, 1, 6]) == cont
    with pytest.raises(ValueError, match="prefix"):
        S.sample_tokens(step, seed=5, end_id=8, prefix=[9])


def test_prefilled_kv_cache_is_the_full_recompute_and_the_timeline_is_seeded():
    cfg = preset("gpt", "tiny").model
    cfg.max_codes = 30
    torch.manual_seed(0)
    model = GLATransformer(cfg).eval()
    words, sentence = np.random.default_rng(1).normal(size=(4, 384)).astype(np.float32), np.ones(384, np.float32) / 20
    kw = dict(seed=11, end_id=cfg.end_id, max_codes=10, min_codes=4, temperature=1.3)
    pre = [3, 9, 27, 1, 0]
    a = S.sample_tokens(TorchStepper(model, words, sentence), prefix=pre, **kw)
    b = S.sample_tokens(TorchStepper(model, words, sentence, kv_cache=False), prefix=pre, **kw)
    assert a == b and 4 <= len(a) <= 10
    step = TorchStepper(model, words, sentence)                    # the prefill is the forward pass over the prefix
    for q in range(len(pre)):
        step(pre[q - 1] if q else -1, q)
    with torch.no_grad():
        ref = model(torch.tensor([pre]), step.sentence, step.words, step.word_mask)[0, -1].numpy()
    np.testing.assert_allclose(step(pre[-1], len(pre)), ref, atol=1e-5)
    # the timeline: segment k seeded with segment_seed(seed, k), prefixed with the stream's last <= 12 codes
    seen = []

    def one(k, prefix, lo, hi, sd):
        seen.append((k, list(prefix), lo, hi, sd))
        return S.sample_tokens(TorchStepper(model, words, sentence), seed=sd, end_id=cfg.end_id, max_codes=hi,
                               min_codes=lo, prefix=prefix)

    plan = S.sample_timeline(one, [None, 10, None], seed=3, end_id=cfg.end_id, max_codes=30, min_codes=2)
    assert plan == S.sample_timeline(one, [None, 10, None], seed=3, end_id=cfg.end_id, max_codes=30, min_codes=2)
    stream = [c for p in plan for c in p["codes"]]
    assert seen[0][1:] == ([], 2, 30, 3) and len(plan[1]["codes"]) == 10
    n0 = len(plan[0]["codes"])
    end = [cfg.end_id]
    assert seen[1][1] == plan[0]["codes"][-12:] + end and seen[1][2:4] == (10, 10) and seen[1][4] == S.segment_seed(3, 1)
    assert seen[2][1] == stream[n0 + 10 - 12:n0 + 10] + end and seen[2][3] == 30 - len(seen[2][1])
    assert S.segment_seed(3, 0) == 3 and S.segment_seed(3, 1) == (3 + 0x9E3779B9) % 2 ** 32
    assert S.segment_seed(2 ** 32 - 1, 2) == (2 ** 32 - 1 + 2 * 0x9E3779B9) % 2 ** 32
    assert S.segment_plan(40, 49, 49, 1) == (0, 49, 49)                   # a 9.8 s segment has no room for a prefix
    assert S.segment_plan(40, 48, 49, 1) == (0, 48, 48) and S.segment_plan(40, 47, 49, 1) == (1, 47, 47)
    assert S.segment_plan(40, 40, 49, 1) == (8, 40, 40) and S.segment_plan(5, None, 49, 1) == (5, 1, 43)
    assert S.segment_plan(40, None, 49, 1) == (12, 1, 36) and S.segment_plan(0, None, 49, 1) == (0, 1, 49)
    assert S.seconds_to_codes(0.4, 20, 4, 49) == 2 and S.seconds_to_codes(9.8, 20, 4, 49) == 49
    assert S.seconds_to_codes(0.5, 20, 4, 49) == 3                        # 2.5 rounds up, as Math.round


def test_decode_timeline_replaces_then_blends_before_each_boundary():
    calls = []

    def decode(codes, sentence):                          # every frame of a call = the call's number
        calls.append((list(codes), sentence))
        return np.full((4 * len(codes), 2), float(len(calls)), np.float32)

    f, bounds = G.decode_timeline(decode, [[1] * 10, [2] * 3, [3] * 5], ["s1", "s2", "s3"])
    assert bounds == [(0, 40), (40, 52), (52, 72)] and len(f) == 72
    assert calls[1] == ([1] * 10 + [2] * 3, "s2") and calls[2] == ([1] * 9 + [2] * 3 + [3] * 5, "s3")
    v = f[:, 0]
    ramp = np.arange(1, 9) / 9
    # boundary 40: frames 24..39 became call 2's, 16..23 fade from call 1's to call 2's
    assert (v[:16] == 1).all()
    np.testing.assert_array_equal(v[16:24], np.float32((1 - ramp) * 1 + ramp * 2))
    # boundary 52: frames 36..51 became call 3's (back over segment 2's 12 frames into segment 1), 28..35 fade
    assert (v[24:28] == 2).all() and (v[36:] == 3).all()
    np.testing.assert_array_equal(v[28:36], np.float32((1 - ramp) * 2 + ramp * 3))
    f2, _ = G.decode_timeline(decode, [[1]], ["s"])
    assert len(f2) == 4


# ---------------------------------------------------------------- attt2m generate --then
@pytest.fixture(scope="module")
def run(corpus, vq_run, tmp_path_factory) -> Path:
    r = tmp_path_factory.mktemp("gen")
    (r / "vq").symlink_to(vq_run)
    assert cli.main(["gpt", "--data", str(corpus), "--vq", str(vq_run), "--out", str(r / "gpt"), "--preset", "tiny",
                     "--set", "steps=2", "--set", "max_codes=49", "--set", "continuation_share=0.3"]) == 0
    return r


def test_generate_then_writes_segments_that_tile_the_motion(run, tmp_path):
    from attt2m.motion.bvh import read_bvh

    outs = [str(tmp_path / "m.json"), str(tmp_path / "m.bvh"), str(tmp_path / "m.npy")]
    argv = ["a person walks forward", "--then", "jumps in place", "--seconds", "2.0", "--then", "waves the right hand",
            "--seed", "3", "--checkpoint", str(run), "--out", *outs]
    assert G.main(argv) == 0
    r = json.loads((tmp_path / "m.json").read_text())
    segs = r["segments"]
    assert [s["text"] for s in segs] == ["a person walks forward", "jumps in place", "waves the right hand"]
    assert [s["seconds"] for s in segs] == [None, 2.0, None] and len(segs[1]["tokens"]) == 10
    assert segs[0]["start_frame"] == 0 and segs[-1]["end_frame"] == r["frames"]
    assert all(a["end_frame"] == b["start_frame"] for a, b in zip(segs, segs[1:]))
    assert all(s["end_frame"] - s["start_frame"] == 4 * len(s["tokens"]) > 0 for s in segs)
    assert r["tokens"] == [c for s in segs for c in s["tokens"]] and r["text"] == "a person walks forward"
    assert np.array(r["joints"]).shape == (r["frames"], 22, 3)
    assert read_bvh(tmp_path / "m.bvh")["motion"].shape[0] == r["frames"]
    np.testing.assert_allclose(np.load(tmp_path / "m.npy"), np.array(r["joints"]), atol=1e-5)
    assert G.main(argv) == 0 and json.loads((tmp_path / "m.json").read_text())["tokens"] == r["tokens"]   # seeded
    # a one-prompt timeline samples what the plain prompt does (no prefix: as before continuation)
    be = G.TorchBackend(run / "gpt")
    one = G.run_timeline(be, [G.Segment("a person jumps")], 5, [])
    assert one["tokens"] == G.run(be, "a person jumps", 5, [])["tokens"] and len(one["segments"]) == 1
    # each segment after the first continued the motion so far: its sampler was prefilled with that
    tl = G.sample_timeline(be, [G.Segment(s["text"], s["seconds"]) for s in segs], 3)
    assert [p["codes"] for p in tl["plan"]] == [s["tokens"] for s in segs]
    assert [p["prefix"] for p in tl["plan"]] == [0] + [min(12, len(segs[0]["tokens"]) + (k > 1) * 10) for k in (1, 2)]


def test_generate_then_runs_the_shipped_onnx_model(tmp_path):
    """The shipped generator was not trained to continue, but its KV cache takes a prefix all the same."""
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS

    if not (DEFAULT_MODELS / "manifest.json").is_file():
        pytest.skip(f"no exported model in {DEFAULT_MODELS}")
    out = tmp_path / "m.json"
    assert G.main(["a person walks forward", "--then", "jumps in place", "--then", "waves the right hand",
                   "--seed", "3", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["backend"] == "onnx" and len(r["segments"]) == 3 and r["segments"][-1]["end_frame"] == r["frames"]
    assert G.main(["a person walks forward", "--seed", "3", "--out", str(tmp_path / "p.json")]) == 0
    p = json.loads((tmp_path / "p.json").read_text())
    assert "segments" not in p and r["segments"][0]["tokens"] == p["tokens"]    # segment 1 = the prompt alone


@pytest.mark.parametrize("argv, named", [
    (["walk", "--then", "  ", "--then", "jump"], ["segment 2", "empty"]),
    (["walk", *sum([["--then", f"step {k}"] for k in range(8)], [])], ["9 segments", "at most 8", "segment 9", "step 7"]),
    (["walk", "--then", "jump", "--seconds", "12"], ["segment 2", "'jump'", "12 s", "0.4-9.8"]),
    (["walk", "--seconds", "0.2", "--then", "jump"], ["segment 1", "'walk'", "0.2 s"]),
    (["walk", "--then", "", "--then", "jump", "--seconds", "0"], ["segment 2", "empty", "segment 3", "'jump'", "0 s"]),
    (["walk", "--then", "jump", "--seconds", "1", "--seconds", "2"], ["--seconds given twice", "segment 2"]),
])
def test_bad_timelines_are_named_by_segment(argv, named, capsys, tmp_path):
    from attt2m.cli import main as attt2m

    try:
        rc = attt2m(["generate", *argv, "--models", str(tmp_path / "none"), "--out", str(tmp_path / "m.json")])
    except SystemExit as e:                              # argparse's own errors (exit 2, message on stderr)
        rc = e.code
    err = capsys.readouterr().err
    assert rc != 0 and "Traceback" not in err
    line = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", "      "))]
    assert len(line) == 1, err
    for n in named:
        assert n in line[0], (n, line[0])
    assert not (tmp_path / "m.json").exists()
    import re                                            # only the bad segments are named
    assert set(re.findall(r"segment (\d+)", line[0])) == {n.split()[1] for n in named if n.startswith("segment ")}
