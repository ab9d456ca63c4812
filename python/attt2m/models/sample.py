"""The seeded code sampler, generic over a step function (torch or onnxruntime). No torch here.

It must agree bit for bit with `web/src/sampler.ts` (docs/contract.md, "Sampler"):

RNG, Mulberry32 over a uint32 state; `state = seed mod 2^32`. Each draw:
    state = (state + 0x6D2B79F5) mod 2^32
    t = state
    t = imul(t ^ (t >>> 15), t | 1)
    t ^= t + imul(t ^ (t >>> 7), t | 61)
    out = (t ^ (t >>> 14)) >>> 0            # uint32; imul = low 32 bits of the product
    u = out / 2^32                          # float64 in [0, 1)

Step i (0-based, i = number of codes generated so far):
    1. draw u (always, first, even when the outcome is forced);
    2. if i == max_codes: the result is end -> stop;
    3. logits = step(prev_code, i) (K+1 float32) -> float64 x;  prev_code = -1 at i = 0;
       with classifier-free guidance (guidance g != 1) the step gives two rows (2, K+1): the
       caption's x_c and the empty caption's x_u (gla.empty_condition); x = x_u + g * (x_c - x_u);
    4. if i < min_codes: x[end] = -inf;
    5. if temperature != 1: x = x / temperature;
    6. if top_k > 0: thr = the top_k-th largest x; every x_j < thr -> -inf;
    7. p_j = exp(x_j - max(x)); c_j = cumulative sum in index order; target = u * c_K;
       sample = the smallest j with c_j > target (if none: the last j with p_j > 0);
    8. sample == end -> stop (end is not part of the result), else append it.
Result: the list of codes; frames = 4 x len(codes).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

MASK32 = 0xFFFFFFFF


def _imul(a: int, b: int) -> int:
    return (a * b) & MASK32


class Mulberry32:
    def __init__(self, seed: int):
        self.state = int(seed) % 2 ** 32

    def next_uint32(self) -> int:
        self.state = (self.state + 0x6D2B79F5) & MASK32
        t = self.state
        t = _imul(t ^ (t >> 15), t | 1)
        t ^= (t + _imul(t ^ (t >> 7), t | 61)) & MASK32
        return (t ^ (t >> 14)) & MASK32

    def random(self) -> float:
        return self.next_uint32() / 2 ** 32


def choose(logits, u: float, *, end_id: int, allow_end: bool, temperature: float = 1.0, top_k: int = 0,
           guidance: float = 1.0) -> int:
    """Steps 3-7 of the algorithm for one logits vector (K+1,) (with guidance != 1: the rows (2, K+1)
    of the caption and of the empty caption) and one uniform u."""
    x = np.asarray(logits, dtype=np.float32).astype(np.float64)
    if guidance != 1:
        if x.ndim != 2 or x.shape[0] != 2:
            raise ValueError(f"sampler: guidance {guidance} needs logits (2, K+1) (caption, empty caption), "
                             f"got shape {x.shape}")
        x = x[1] + guidance * (x[0] - x[1])
    x = x.copy()
    if x.ndim != 1 or not (0 <= end_id < x.shape[0]):
        raise ValueError(f"sampler: logits must be 1-D with end_id {end_id} inside, got shape {x.shape}")
    if not allow_end:
        x[end_id] = -np.inf
    if temperature != 1:
        if not temperature > 0:
            raise ValueError(f"sampler: temperature must be > 0, got {temperature}")
        x = x / temperature
    if top_k > 0:
        thr = np.sort(x)[::-1][min(top_k, x.shape[0]) - 1]
        x = np.where(x < thr, -np.inf, x)
    p = np.exp(x - np.max(x))
    c = np.cumsum(p)
    target = u * c[-1]
    hit = np.nonzero(c > target)[0]
    if hit.size:
        return int(hit[0])
    return int(np.nonzero(p > 0)[0][-1])


def sample_batch(step: Callable[[list, int], "np.ndarray"], seeds: list[int], *, end_id: int, max_codes: int = 49,
                 min_codes: int = 0, temperature: float = 1.0, top_k: int = 0, guidance: float = 1.0) -> list[list[int]]:
    """The algorithm above for B sequences at once, each with its own Mulberry32 stream:
    `step(prev_codes, position) -> logits (B, K+1)` (with guidance != 1: (B, 2, K+1), each row's
    caption and empty caption) is called until every sequence has ended or max_codes codes.
    A sequence that has ended keeps its last code in `prev_codes`; its rows are not read."""
    if min_codes > max_codes:
        raise ValueError(f"sampler: min_codes {min_codes} > max_codes {max_codes}")
    rngs = [Mulberry32(s) for s in seeds]
    codes: list[list[int]] = [[] for _ in seeds]
    done = [False] * len(seeds)
    prev = [-1] * len(seeds)
    for i in range(max_codes + 1):
        us = [r.random() for r in rngs]                  # one draw per step, first, always
        if i == max_codes or all(done):
            break
        logits = step(list(prev), i)
        for b, u in enumerate(us):
            if done[b]:
                continue
            j = choose(logits[b], u, end_id=end_id, allow_end=i >= min_codes,
                       temperature=temperature, top_k=top_k, guidance=guidance)
            if j == end_id:
                done[b] = True
            else:
                codes[b].append(j)
                prev[b] = j
    return codes


def sample_tokens(step: Callable[[int, int], "np.ndarray"], *, seed: int, end_id: int, max_codes: int = 49,
                  min_codes: int = 0, temperature: float = 1.0, top_k: int = 0, guidance: float = 1.0) -> list[int]:
    """One sequence: `step(prev_code, position) -> logits (K+1,)` (with guidance != 1: (2, K+1), the
    caption's row and the empty caption's), through `sample_batch`."""
    return sample_batch(lambda prev, i: np.asarray(step(prev[0], i))[None], [seed], end_id=end_id,
                        max_codes=max_codes, min_codes=min_codes, temperature=temperature, top_k=top_k,
                        guidance=guidance)[0]


# What the app and `attt2m generate` sample with unless told otherwise (the export writes it into the
# manifest). Temperature 0.7 and guidance 1.5 were chosen on the `val` split (docs/models.md
# "Sampling"); guidance applies only to a generator trained with cond_drop (else 1: none). The
# evaluation protocol keeps the paper's plain softmax, unguided (`attt2m evaluate run` defaults).
DEFAULT_SAMPLING = {"temperature": 0.7, "top_k": 0, "min_codes": 1, "guidance": 1.5}


def default_guidance(cond_drop: float) -> float:
    """DEFAULT_SAMPLING's guidance for a generator trained with cond_drop, else 1 (none)."""
    return float(DEFAULT_SAMPLING["guidance"]) if cond_drop else 1.0


def check_guidance(guidance: float, cond_drop: float, model: str, flag: str = "guidance") -> None:
    """Guidance != 1 compares with the empty caption, which only a generator trained with cond_drop
    has learnt: a clear error otherwise."""
    if guidance != 1 and not cond_drop:
        raise ValueError(f"{flag} {guidance}: {model} was trained without cond_drop, so it has not learnt the "
                         "empty caption that guidance compares with (use 1)")


def settings(defaults: dict, temperature: float | None = None, top_k: int | None = None,
             min_codes: int | None = None, guidance: float | None = None) -> dict:
    """Each sampler setting from `defaults` (a manifest's `sampling` block: temperature, top_k,
    min_codes, guidance) unless given; what both generate backends sample with."""
    pick = lambda k, v, t: t(defaults[k] if v is None else v)
    return {"temperature": pick("temperature", temperature, float), "top_k": pick("top_k", top_k, int),
            "min_codes": pick("min_codes", min_codes, int), "guidance": pick("guidance", guidance, float)}
