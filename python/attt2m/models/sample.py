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

With a prefix (continuation: codes p_1..p_L, L >= 1, that the new codes follow; a timeline's
prefix ends with the end token, see sample_timeline; docs/contract.md):
    0. prefill: step(prev, q) for q = 0..L-1 with prev = -1 at q = 0, else p_q; their logits are not
       read and no u is drawn;
then steps 1-8 as above, step i at position L + i with prev_code = p_L at i = 0; i counts the
new codes only (min_codes, max_codes are the new segment's). The result is the new codes alone.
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
                 min_codes: int = 0, temperature: float = 1.0, top_k: int = 0, guidance: float = 1.0,
                 prefix: list[int] | None = None,
                 prefill: Callable[[list[int]], "np.ndarray"] | None = None) -> list[list[int]]:
    """The algorithm above for B sequences at once, each with its own Mulberry32 stream:
    `step(prev_codes, position) -> logits (B, K+1)` (with guidance != 1: (B, 2, K+1), each row's
    caption and empty caption) is called until every sequence has ended or max_codes codes.
    A sequence that has ended keeps its last code in `prev_codes`; its rows are not read.
    `prefix`: codes every row continues (prefilled at positions 0..L-1, no draws; the step at
    position L + i gives new code i; max_codes and min_codes count new codes). `prefill(prefix)
    -> logits (B, K+1)`: positions 0..L in one run (the prefix fed at 1..L, the step's cache then
    holds them), whose logits are step 0's; without it the L + 1 positions are stepped one by one."""
    if min_codes > max_codes:
        raise ValueError(f"sampler: min_codes {min_codes} > max_codes {max_codes}")
    prefix = [int(c) for c in (prefix or [])]
    if any(not 0 <= c <= end_id for c in prefix):
        raise ValueError(f"sampler: prefix codes must be codes 0..{end_id - 1} or end {end_id}, got {prefix}")
    rngs = [Mulberry32(s) for s in seeds]
    codes: list[list[int]] = [[] for _ in seeds]
    done = [False] * len(seeds)
    L = len(prefix)
    one_run = bool(L and prefill)                        # positions 0..L in one prefill run
    if not one_run:
        for q in range(L):                               # prefill: the prefix's positions, no draws
            step([prefix[q - 1] if q else -1] * len(seeds), q)
    prev = [prefix[-1] if L else -1] * len(seeds)
    for i in range(max_codes + 1):
        us = [r.random() for r in rngs]                  # one draw per step, first, always
        if i == max_codes or all(done):
            break
        logits = prefill(prefix) if i == 0 and one_run else step(list(prev), L + i)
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
                  min_codes: int = 0, temperature: float = 1.0, top_k: int = 0, guidance: float = 1.0,
                  prefix: list[int] | None = None, prefill: Callable[[list[int]], "np.ndarray"] | None = None) -> list[int]:
    """One sequence: `step(prev_code, position) -> logits (K+1,)` (with guidance != 1: (2, K+1), the
    caption's row and the empty caption's), through `sample_batch`; `prefill(prefix) -> logits`
    likewise one row's."""
    one = None if prefill is None else (lambda codes: np.asarray(prefill(codes))[None])
    return sample_batch(lambda prev, i: np.asarray(step(prev[0], i))[None], [seed], end_id=end_id,
                        max_codes=max_codes, min_codes=min_codes, temperature=temperature, top_k=top_k,
                        guidance=guidance, prefix=prefix, prefill=one)[0]


# ---------------------------------------------------------------- a timeline of prompts (continuation)
# docs/contract.md "Timeline". A timeline is segments 1..S (S <= MAX_SEGMENTS), each a caption and a
# length (seconds, or None: the model decides). Segment k (0-based) continues the code stream so far:
# its sampler is prefilled with the stream's last L codes and the end token (that motion ended there).
PREFIX_CODES = 12          # a segment continues the last <= 12 codes (2.4 s) of the motion before it
MAX_SEGMENTS = 8
MIN_SECONDS, MAX_SECONDS = 0.4, 9.8
SEED_STEP = 0x9E3779B9     # segment k samples with the stream of seed + k * SEED_STEP (mod 2^32)


def segment_seed(seed: int, k: int) -> int:
    """The Mulberry32 seed of segment k (0-based) of a timeline sampled with `seed`: segment 0 has
    the seed itself (a one-prompt timeline is today's prompt), segment k the seed moved by k golden
    steps, so no two segments of one timeline, nor a segment of seed s and one of seed s + 1, share a stream."""
    return (int(seed) + int(k) * SEED_STEP) % 2 ** 32


def seconds_to_codes(seconds: float, fps: float, frames_per_code: int, max_codes: int) -> int:
    """A length in seconds -> codes, as the app rounds it: floor(seconds * fps / frames_per_code + 0.5)
    (JavaScript's Math.round), within 1..max_codes."""
    import math

    return max(1, min(int(max_codes), int(math.floor(float(seconds) * fps / frames_per_code + 0.5))))


def segment_plan(stream_len: int, codes: int | None, max_codes: int, min_codes: int) -> tuple[int, int, int]:
    """How a segment samples after `stream_len` codes of the segments before it: -> (L, min, max).
    Its prefix = the last L of those codes and the end token (L + 1 positions; L = 0: no prefix at
    all, the segment starts afresh), L = min(PREFIX_CODES, stream_len, max_codes - 1 - n) where n =
    `codes` (a fixed length) or 1 with the model deciding (the generator holds max_codes positions
    after the sentence: every one the prefix takes is one a segment cannot use), 0 if that is < 1.
    It samples min..max new codes: a fixed length n..n; else min(min_codes, max)..max, max =
    max_codes - (L + 1 if L else 0)."""
    n = 1 if codes is None else int(codes)
    if not 1 <= n <= max_codes:
        raise ValueError(f"segment_plan: {n} codes outside 1..{max_codes}")
    L = max(0, min(PREFIX_CODES, int(stream_len), int(max_codes) - 1 - n))
    if codes is not None:
        return L, n, n
    hi = int(max_codes) - (L + 1 if L else 0)
    return L, min(int(min_codes), hi), hi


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


def sample_timeline(sample_segment: Callable[[int, list, int, int, int], list], lengths: list, *, seed: int,
                    end_id: int, max_codes: int, min_codes: int) -> list[dict]:
    """A timeline's codes, segment after segment (docs/contract.md "Timeline"). `lengths[k]`: segment
    k's number of codes, or None (the model decides); `sample_segment(k, prefix, min_codes, max_codes,
    seed) -> new codes` samples segment k with `sample_tokens(..., prefix=prefix)` on its own caption.
    Segment k continues the codes of the segments before it (their concatenation, `stream`): its
    prefix is the stream's last L codes then end_id (nothing when L = 0; `segment_plan`) and its
    seed `segment_seed(seed, k)`. -> per segment {"codes": its new codes, "prefix": L}; the whole
    motion's codes are the concatenation of the segments' codes."""
    stream: list[int] = []
    out = []
    for k, n in enumerate(lengths):
        L, lo, hi = segment_plan(len(stream), n, max_codes, min_codes)
        prefix = stream[len(stream) - L:] + [int(end_id)] if L else []
        codes = [int(c) for c in sample_segment(k, prefix, lo, hi, segment_seed(seed, k))]
        out.append({"codes": codes, "prefix": L})
        stream += codes
    return out
