"""Diagnostic (not a test): how many generator calls would exact speculative decoding save, with the
motion's own earlier codes as the draft?

Exact speculative decoding keeps the tokens of sequential sampling: a draft of the next k codes is
verified in one multi-position call, and code i is kept while the seeded sampler's draw from the
true conditional equals the draft; the first mismatch is replaced by the sampled code and the rest
is dropped. So the calls it needs can be counted from the token sequences sequential sampling
gives, without the multi-position graph: at position i the draft continues the sequence by
prompt-lookup (the code that followed the latest earlier occurrence of the last n codes, n = 3, 2,
1 tried in turn; none: no draft), up to k codes; the call accepts the longest matching prefix and
adds one sampled code.

For every whole clip of a split (< 200 frames), the exported model generates the first caption (seed
= the clip's index, the app's sampling); printed per k: calls / sequential steps (the end code and
the first step included), and the mean accepted draft length per call.

    .venv/bin/python research/draft_acceptance.py --data data/corpus --split test -n 300
"""
from __future__ import annotations

from attt2m.runtime.onnx_backend import OnnxBackend
from clips import arguments, whole_clips


def draft(codes: list[int], k: int, orders=(3, 2, 1)) -> list[int]:
    """Up to k codes continuing `codes` by prompt lookup (empty when nothing earlier matches)."""
    out = list(codes)
    for _ in range(k):
        nxt = None
        for n in orders:
            if len(out) <= n:
                continue
            tail = out[-n:]
            for s in range(len(out) - n - 1, -1, -1):          # the latest earlier occurrence
                if out[s:s + n] == tail:
                    nxt = out[s + n]
                    break
            if nxt is not None:
                break
        if nxt is None:
            break
        out.append(nxt)
    return out[len(codes):]


def calls(codes: list[int], end: int, k: int) -> tuple[int, int]:
    """(verify calls, draft codes accepted) to produce `codes` + end with drafts of up to k codes."""
    seq = list(codes) + [end]
    i = n_calls = accepted = 0
    while i < len(seq):
        d = draft(seq[:i], k) if k else []
        m = 0
        while m < len(d) and i + m < len(seq) and d[m] == seq[i + m]:
            m += 1
        accepted += m
        i += m + 1                      # the matched drafts and one sampled code
        n_calls += 1
    return n_calls, accepted


def main(argv: list[str] | None = None) -> int:
    ap = arguments(__doc__, n=300)
    ap.add_argument("-k", type=int, nargs="+", default=[1, 2, 4, 8], help="draft lengths")
    a = ap.parse_args(argv)
    be = OnnxBackend(a.models, threads=1)
    end = int(be.gen["end_id"])
    seqs = [be.sample(be.text(caption), seed)[0] for seed, _, caption in whole_clips(a.data, a.split, a.n)]
    steps = sum(len(c) + 1 for c in seqs)
    print(f"{a.split}: {len(seqs)} motions, {steps} sequential steps (codes + end), model "
          f"{be.manifest.get('model_version', '?')}")
    print(f"  {'k':>3} {'calls / steps':>14} {'accepted per call':>18}")
    for k in a.k:
        n_calls = accepted = 0
        for c in seqs:
            nc, acc = calls(c, end, k)
            n_calls, accepted = n_calls + nc, accepted + acc
        print(f"  {k:>3} {n_calls / steps:>14.3f} {accepted / n_calls:>18.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
