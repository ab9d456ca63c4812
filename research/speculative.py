"""Diagnostic (not a test): exact speculative decoding with Jacobi drafts. How many generator runs
it needs, and what a run over T positions costs against a one-position step (issue #27).

Speculative sampling keeps sequential sampling's tokens: each step's u is the one the sequential
loop draws (Mulberry32, one per step), so a run over T positions samples its first row exactly; a
drafted code equal to its row's sample makes the next row exact too, and the first draft that
differs ends the run with that row's sample. The draft of code j is what the last run's row j gave
with its own u (a Jacobi iteration: the row was conditioned on a rejected draft, the u is the
true one), else prompt lookup (the code after the latest earlier occurrence of the last two codes,
else of the last one), else the last code. `research/draft_acceptance.py` counts prompt lookup alone.

1. **Runs**: for every whole clip of a split (< 200 frames) the exported model samples the first
   caption (seed = the clip's index, the app's sampling), sequentially and speculatively with
   windows of T positions; a run of T positions is emulated with T one-position steps of
   generator_step.onnx from the cache of the exact prefix (the same logits a T-position graph
   gives, up to rounding). Printed per T: runs / sequential steps, and that the codes are the
   sequential ones.
2. **Cost** (`--cost`): the shipped generator rebuilt from its graphs (`attt2m.export.from_onnx`), its
   step written for T positions (`steps_kv` below: the causal mask within the new positions) and
   exported with fp16 weights like the shipped step; native onnxruntime (1 thread) times one run for
   each T at a cache of 20 positions, median of 200, against the shipped one-position graph. The
   graph is written to `--graph` for `node research/speculative_positions.mjs GRAPH` (the same in
   onnxruntime-web, WASM, the app's runtime).

    .venv/bin/python research/speculative.py --data data/corpus --split test -n 200 --cost

`research/speculative.patch` is the app's side as it was measured in the browser (bench/ab.mjs):
the generator step for T positions in `GLATransformer.step_kv`, the speculative sampler in
Python and TypeScript, `?window=N`; it applies to commit 25f7f8c.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from attt2m.models.sample import Mulberry32, choose
from attt2m.runtime.onnx_backend import OnnxBackend, OnnxStepper
from clips import arguments, whole_clips
from draft_acceptance import draft as lookup


def draft(codes: list[int], guesses: dict[int, int], n: int, end: int) -> list[int]:
    """At most n codes to feed after `codes`: the last run's guess, else prompt lookup
    (`draft_acceptance.draft` over the last 2, then 1 codes), else the last code; stops before a
    guess of end."""
    seq, out = list(codes), []
    while len(out) < n:
        j = len(seq)
        nxt = guesses.get(j)
        if nxt is None:
            nxt = (lookup(seq, 1, orders=(2, 1)) or [seq[j - 1] if j else 0])[0]
        if nxt == end:
            break
        out.append(nxt)
        seq.append(nxt)
    return out


def speculative(be: OnnxBackend, text, seed: int, T: int, s: dict) -> tuple[list[int], int]:
    """The codes and the number of T-position runs; each run emulated by one-position steps from
    the cache of the exact prefix."""
    end, M = be.end_id, be.max_codes
    st = OnnxStepper(be.sessions["generator_step"], be.gen, text, be.sessions["word_kv"])
    rng = Mulberry32(seed)
    us = [rng.random() for _ in range(M + 1)]
    pick = lambda i, x: choose(x, us[i], end_id=end, allow_end=i >= s["min_codes"], temperature=s["temperature"],
                               top_k=s["top_k"])
    codes: list[int] = []
    guesses: dict[int, int] = {}
    runs = 0
    cache = (st.past_key, st.past_value)
    while len(codes) < M:
        i = len(codes)
        d = draft(codes, guesses, min(T, M - i) - 1, end)
        st.past_key, st.past_value = cache
        logits = [st(c, i + t) for t, c in enumerate([codes[-1] if i else -1] + d)]
        full = (st.past_key, st.past_value)
        runs += 1
        guesses = {}
        for t in range(len(d) + 1):
            j = pick(i + t, logits[t])
            if t < len(d) and j == d[t]:
                codes.append(j)
                continue
            guesses = {i + q: pick(i + q, logits[q]) for q in range(t + 1, len(d) + 1)}
            cache = tuple(x[:, :, :, :i + t + 1] for x in full)     # the positions fed exact codes
            if j == end:
                return codes, runs
            codes.append(j)
            break
    return codes, runs


def steps_kv(m, code, position, sentence, word_key, word_value, word_mask, past_key, past_value):
    """`GLATransformer.step_kv` for T new positions (a full model: local and global attention):
    code (B, T) the codes fed at positions P..P+T-1, position (1,) = P; each new position sees the
    cache and the new positions up to itself. -> logits (B, T, K+1), present_key / present_value
    (n_layer_global, B, H, P+T, Dh), cross_attention (n_layer_local, B, H, T, N)."""
    import torch

    from attt2m.models.gla import word_pad

    H = m.cfg.n_head
    T = code.shape[1]
    here = position + torch.arange(T)                                   # (T,)
    future = torch.arange(past_key.shape[3] + T)[None, :] > here[:, None]   # (T, P+T)
    pos = m.pos_emb[here].unsqueeze(0)                                  # (1, T, d)
    first = (here == 0).to(sentence.dtype).view(1, -1, 1)              # (1, T, 1)
    c = m.tok_emb(code) + pos                                           # (B, T, d)
    pad, atts = word_pad(word_mask), []
    for l, blk in enumerate(m.local):
        q = blk.cross.W_q(blk.ln_c(c)).unflatten(-1, (H, -1)).transpose(1, 2)     # (B, H, T, Dh)
        y, att = blk.cross.attend(q, word_key[l], word_value[l], pad)
        c = c + blk.cross.proj(y.transpose(1, 2).flatten(2))
        c = c + blk.ffn(blk.ln2(c))
        atts.append(att * (1.0 - first).unsqueeze(1))                  # (B, H, T, N)
    x = first * (m.sent_proj(sentence).unsqueeze(1) + pos) + (1.0 - first) * c
    keys, values = [], []
    for l, blk in enumerate(m.blocks):
        Dh = blk.proj.out_features // H
        q, k, v = blk.qkv(blk.ln1(x)).unflatten(-1, (3 * H, Dh)).transpose(1, 2).split(H, dim=1)
        k, v = torch.cat([past_key[l], k], 2), torch.cat([past_value[l], v], 2)   # (B, H, P+T, Dh)
        sc = math.sqrt(1.0 / math.sqrt(Dh))
        a = ((q * sc) @ (k.transpose(-1, -2) * sc)).masked_fill(future, float("-inf")).softmax(-1)
        x = x + blk.proj((a @ v).transpose(1, 2).flatten(2))
        x = x + blk.ffn(blk.ln2(x))
        keys.append(k)
        values.append(v)
    return m.head(m.ln_f(x)), torch.stack(keys), torch.stack(values), torch.stack(atts)


def export_steps(be: OnnxBackend, path: Path) -> None:
    """The shipped generator's T-position step (fp16 weights, fp32 compute), checked against T
    one-position steps of the shipped graph."""
    import onnx
    import torch
    from torch import nn

    from attt2m.export.from_onnx import gpt_from_graphs
    from attt2m.export.generator_step import INPUTS, OUTPUTS, example_inputs
    from attt2m.export.quantize import store_fp16

    model = gpt_from_graphs(be.dir, be.gen)
    if not (model.cfg.local_attention and model.cfg.global_attention):
        raise ValueError("steps_kv is written for a full model (local and global attention)")

    class Graph(nn.Module):
        def __init__(self):
            super().__init__()
            self.m = model.eval()

        def forward(self, *xs):
            return steps_kv(self.m, *xs)

    ex = list(example_inputs(model.cfg))
    ex[0] = torch.zeros(1, 3, dtype=torch.int64)
    with torch.no_grad():
        torch.onnx.export(Graph().eval(), tuple(ex), str(path), dynamo=False, opset_version=17, input_names=INPUTS,
                          output_names=OUTPUTS, dynamic_axes={
                              "code": {0: "B", 1: "T"}, "sentence": {0: "B"}, "word_key": {1: "B", 3: "N"},
                              "word_value": {1: "B", 3: "N"}, "word_mask": {0: "B", 1: "N"},
                              "past_key": {1: "B", 3: "P"}, "past_value": {1: "B", 3: "P"},
                              "logits": {0: "B", 1: "T"}, "present_key": {1: "B", 3: "PT"},
                              "present_value": {1: "B", 3: "PT"}, "cross_attention": {1: "B", 3: "T", 4: "N"}})
    onnx.save(store_fp16(onnx.load(str(path))), str(path))


def time_runs(sess, feeds: dict, reps: int = 200) -> float:
    for _ in range(10):
        sess.run(None, feeds)
    t = []
    for _ in range(reps):
        a = time.perf_counter()
        sess.run(None, feeds)
        t.append(time.perf_counter() - a)
    return 1e3 * float(np.median(t))


def cost(be: OnnxBackend, graph: Path, windows: list[int]) -> None:
    import onnxruntime as ort

    export_steps(be, graph)
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = 1, 1
    multi = ort.InferenceSession(str(graph), so, providers=["CPUExecutionProvider"])
    one = ort.InferenceSession(be.graph(be.manifest["files"]["generator_step"]), so, providers=["CPUExecutionProvider"])
    text = be.text("a person walks forward and waves with the left hand")
    st = OnnxStepper(one, be.gen, text, be.sessions["word_kv"])
    fed = [-1, 5, 9, 5, 9, 31, 7, 7, 12, 40, 41, 3, 5, 9, 60, 61, 62, 63, 64, 65, 66, 67, 68, 69, 70]
    ref = [st(c, p) for p, c in enumerate(fed)]                       # the one-position graph
    P = 20
    base = {**st.feeds, "past_key": st.past_key[:, :, :, :P], "past_value": st.past_value[:, :, :, :P]}
    g = {"code": np.array([fed[P:P + 4]], np.int64), "position": np.array([P], np.int64), **base}
    got = multi.run(None, g)[0][0]
    worst = float(np.abs(got - np.stack(ref[P:P + 4])).max())
    print(f"T-position graph vs one-position steps (T = 4 at P = {P}): logits max |diff| {worst:.2e}")
    one_ms = time_runs(one, {**base, "code": np.array([[fed[P]]], np.int64), "position": np.array([P], np.int64)})
    print(f"native onnxruntime, 1 thread, cache of {P}: median ms a run (x the one-position step)")
    print(f"  shipped step, T = 1: {one_ms:.3f}")
    for T in windows:
        ms = time_runs(multi, {**base, "code": np.full((1, T), 5, np.int64), "position": np.array([P], np.int64)})
        print(f"  T = {T:>2}: {ms:.3f} ({ms / one_ms:.2f}x)")


def main(argv: list[str] | None = None) -> int:
    ap = arguments(__doc__, n=200)
    ap.add_argument("-T", type=int, nargs="+", default=[2, 4, 8, 12], help="positions a run")
    ap.add_argument("--cost", action="store_true", help="also export and time the T-position step")
    ap.add_argument("--graph", default="/tmp/attt2m_generator_steps.onnx", help="where --cost writes its graph")
    a = ap.parse_args(argv)
    be = OnnxBackend(a.models, threads=1)
    s = {k: be.sampling[k] for k in ("temperature", "top_k", "min_codes")}
    if be.sampling["guidance"] != 1:
        raise SystemExit("speculative.py: a guided model (two rows a step) is not emulated here")
    clips = [(seed, be.text(caption)) for seed, _, caption in whole_clips(a.data, a.split, a.n)]
    seqs = [be.sample(t, seed)[0] for seed, t in clips]
    steps = sum(len(c) + (len(c) < be.max_codes) for c in seqs)     # the steps the sequential loop runs
    print(f"{a.split}: {len(seqs)} motions, {steps} sequential steps, model {be.manifest['model_version']}, "
          f"sampling {s}")
    print(f"  {'T':>3} {'runs / steps':>13} {'codes as sequential':>20}")
    for T in a.T:
        runs, same = 0, 0
        for (seed, t), ref in zip(clips, seqs):
            codes, r = speculative(be, t, seed, T, s)
            runs, same = runs + r, same + (codes == ref)
        print(f"  {T:>3} {runs / steps:>13.3f} {same:>14}/{len(seqs)}")
    if a.cost:
        cost(be, Path(a.graph), a.T)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
