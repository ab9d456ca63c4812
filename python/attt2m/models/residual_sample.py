"""The seeded sampler of the residual codes, generic over a pass function (torch or onnxruntime). No torch here.

The residual generator (models/residual.py) writes layer r = 1..R of a motion's codes in one pass
each, given the base codes (the GLA's) and the layers before r. This module draws the codes of a
pass from its logits with the draw of `attt2m.models.sample` (`choose`: the same float64 softmax,
cumulative sum and target = u * total), so TypeScript reproduces it with the same code:

RNG: one Mulberry32 stream per motion, state = (seed mod 2^32) XOR 0x80000000 (`residual_seed`):
the base sampler's stream of the same seed 2^31 draws on (Mulberry32 adds an odd constant per draw,
so these two streams never meet in the few hundred draws a motion takes).
Pass r = 1..R, for each position m = 0..M-1 of the motion (its M base codes), in this order:
    1. draw u (always, first, whatever the settings);
    2. logits = the pass's (K_res float32) at m -> float64 x; with guidance g != 1 the pass gives
       two rows (caption, empty caption): x = x_u + g * (x_c - x_u);
    3. temperature 0: the code is the first index of max(x) (u is still drawn);
       else x / temperature (when != 1), top_k as in `choose`, and the draw of `choose`
       (`p_j = exp(x_j - max x)`, cumulative sum in index order, the smallest j with c_j > u * c_K).
    No code is masked: there is no end token in a residual layer.
Pass r reads the codes of layers 0..r-1 that the passes before it wrote.
Result per motion: codes (M, 1 + R), layer 0 the base codes given.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from attt2m.models.sample import Mulberry32, choose

RESIDUAL_STREAM = 0x80000000    # XOR on the seed: the base stream of the same seed, 2^31 draws on


def residual_seed(seed: int) -> int:
    """The Mulberry32 state of a motion's residual stream, for the base sampler's `seed`."""
    return (int(seed) % 2 ** 32) ^ RESIDUAL_STREAM


def default_residual_sampling(residual_codebook_size: int) -> dict:
    """MoMask's residual sampling: temperature 1 over the top 10 % of the logits (its
    topk_filter_thres 0.9: k = ceil(0.1 K_res)); unguided (guidance 1) until a scale is chosen on val."""
    return {"temperature": 1.0, "top_k": math.ceil(0.1 * residual_codebook_size), "guidance": 1.0}


def residual_settings(defaults: dict, temperature: float | None = None, top_k: int | None = None,
                      guidance: float | None = None) -> dict:
    """Each residual sampler setting from `defaults` (a manifest's `residual.sampling`, or
    `default_residual_sampling`) unless given; what both generate backends draw with."""
    pick = lambda k, v, t: t(defaults[k] if v is None else v)
    return {"temperature": pick("temperature", temperature, float), "top_k": pick("top_k", top_k, int),
            "guidance": pick("guidance", guidance, float)}


def draw(logits, u: float, *, temperature: float = 1.0, top_k: int = 0, guidance: float = 1.0) -> int:
    """One residual code from its logits (K_res,) (guidance != 1: the rows (2, K_res) of the caption
    and the empty caption) and a uniform u: steps 2-3 above."""
    if temperature == 0:
        x = np.asarray(logits, dtype=np.float32).astype(np.float64)
        if guidance != 1:
            x = x[1] + guidance * (x[0] - x[1])
        return int(np.argmax(x))
    # choose() with allow_end: no index is masked, so end_id plays no part
    return choose(logits, u, end_id=0, allow_end=True, temperature=temperature, top_k=top_k, guidance=guidance)


def sample_residual(pass_fn: Callable[[np.ndarray, np.ndarray, int], np.ndarray], base: list, seeds: list[int], *,
                    residual_layers: int, temperature: float = 1.0, top_k: int = 0,
                    guidance: float = 1.0) -> list[np.ndarray]:
    """The R passes for B motions at once, each with its own stream (the algorithm above).
    base: B lists of base codes (lengths M_b >= 1); seeds: the base sampler's seed of each.
    `pass_fn(codes (B, M, 1 + R) int64, code_mask (B, M) float32, layer r) -> logits (B, M, K_res)`
    (guidance != 1: (B, 2, M, K_res), each row's caption and empty caption), M = max M_b; positions
    past a motion's M_b have code_mask 0 and codes 0, and layers >= r hold 0 (the pass reads layers < r).
    -> B arrays (M_b, 1 + R) int64."""
    R = int(residual_layers)
    if len(base) != len(seeds) or not base:
        raise ValueError(f"residual sampler: {len(base)} motions, {len(seeds)} seeds")
    lengths = [len(b) for b in base]
    if min(lengths) < 1:
        raise ValueError("residual sampler: a motion without codes")
    B, M = len(base), max(lengths)
    codes = np.zeros((B, M, 1 + R), np.int64)
    mask = np.zeros((B, M), np.float32)
    for b, row in enumerate(base):
        codes[b, :lengths[b], 0] = np.asarray(row, np.int64)
        mask[b, :lengths[b]] = 1.0
    rngs = [Mulberry32(residual_seed(s)) for s in seeds]
    for r in range(1, R + 1):
        logits = np.asarray(pass_fn(codes.copy(), mask, r))
        for b in range(B):
            for m in range(lengths[b]):
                u = rngs[b].random()                                 # first, always
                x = logits[b, :, m] if guidance != 1 else logits[b, m]
                codes[b, m, r] = draw(x, u, temperature=temperature, top_k=top_k, guidance=guidance)
    return [codes[b, :lengths[b]] for b in range(B)]
