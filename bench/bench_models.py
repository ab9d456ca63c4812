"""Benchmark (not a test): training steps/s of both stages at the shipped CPU config, and the time to
generate a 196-frame motion (49 codes) with full prefix recompute vs the KV cache.

    .venv/bin/python bench/bench_models.py [--threads 2] [--preset cpu] [--steps 5]

Synthetic inputs of the real shapes (no dataset needed); one warm-up step is not timed.
"""
from __future__ import annotations

import argparse
import json
import time

import torch
import torch.nn.functional as F

from attt2m.models.config import preset
from attt2m.models.gla import GLATransformer, TorchStepper
from attt2m.models.sample import sample_tokens
from attt2m.motion.skeleton import get_skeleton
from attt2m.models.vqvae import VQVAE


def timeit(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--gen-threads", type=int, default=1, help="threads for the generation timing (the web runs 1)")
    ap.add_argument("--words", type=int, default=12, help="word pieces per caption")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    res = {"threads": a.threads, "preset": a.preset}

    tv = preset("vq", a.preset)
    vq = VQVAE(tv.model, get_skeleton(tv.model.skeleton)).train()
    opt = torch.optim.AdamW(vq.parameters(), lr=tv.lr)
    x = torch.randn(tv.batch_size, tv.window, vq.feature_dim)

    def vq_step():
        _, L = vq(x)
        opt.zero_grad()
        L["loss"].backward()
        opt.step()
    s = timeit(vq_step, a.steps)
    res["vq"] = {"params_M": sum(p.numel() for p in vq.parameters()) / 1e6, "batch": tv.batch_size,
                 "window": tv.window, "sec_per_step": s, "steps_per_sec": 1 / s,
                 "minutes_for_default_steps": s * tv.steps / 60, "default_steps": tv.steps}

    tg = preset("gpt", a.preset)
    cfg = tg.model
    gpt = GLATransformer(cfg).train()
    opt = torch.optim.AdamW(gpt.parameters(), lr=tg.lr)
    B, M, N = tg.batch_size, cfg.max_codes, a.words
    target = torch.randint(0, cfg.codebook_size, (B, M + 1))
    sent, words, mask = torch.randn(B, 384), torch.randn(B, N, 384), torch.ones(B, N)

    def gpt_step():
        logits = gpt(gpt.corrupt(target[:, :-1]), sent, words, mask)
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), target.reshape(-1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    s = timeit(gpt_step, a.steps)
    res["gpt"] = {"params_M": sum(p.numel() for p in gpt.parameters()) / 1e6, "batch": B, "sec_per_step": s,
                  "steps_per_sec": 1 / s, "minutes_for_default_steps": s * tg.steps / 60, "default_steps": tg.steps}

    gpt.eval()
    vq.eval()
    torch.set_num_threads(a.gen_threads)
    w, st = torch.randn(N, 384), F.normalize(torch.randn(384), dim=0)
    gen = {}
    with torch.no_grad():
        for name, kv in (("full_recompute", False), ("kv_cache", True)):
            def run():
                codes = sample_tokens(TorchStepper(gpt, w, st, kv_cache=kv), seed=0, end_id=cfg.end_id,
                                      max_codes=M, min_codes=M)
                assert len(codes) == M
                vq.decode(torch.tensor([codes]))
            t = timeit(run, 3)
            ts = timeit(lambda: sample_tokens(TorchStepper(gpt, w, st, kv_cache=kv), seed=0, end_id=cfg.end_id,
                                              max_codes=M, min_codes=M), 3)
            gen[name] = {"seconds_196_frames_incl_decode": t, "seconds_49_steps": ts, "ms_per_step": 1000 * ts / M}
    res["generate"] = {"threads": a.gen_threads, **gen}
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
