import ast
import pathlib

import numpy as np
import pytest
import torch

from attt2m.models.config import preset
from attt2m.models.gla import GLATransformer, TorchStepper
from attt2m.models.sample import Mulberry32, choose, sample_tokens

torch.set_num_threads(1)

# reference values from the contract's formula run in Node (Math.imul, >>>)
KNOWN = {
    0: [1144304738, 1416247, 958946056, 627933444, 2007157716],
    7: [50271532, 266108690, 4195786334, 3002305430, 2239590375],
    123456789: [1107202814, 4169434471, 3372958138, 885470128, 1301683845],
    4294967295: [3850105811, 813802916, 3073704848, 4054706436, 3630262831],
    -1: [3850105811, 813802916, 3073704848, 4054706436, 3630262831],
    2 ** 32 + 7: [50271532, 266108690, 4195786334, 3002305430, 2239590375],
}


@pytest.mark.parametrize("seed", list(KNOWN))
def test_mulberry32_known_values(seed):
    r = Mulberry32(seed)
    assert [r.next_uint32() for _ in range(5)] == KNOWN[seed]
    u = Mulberry32(seed).random()
    assert u == KNOWN[seed][0] / 2 ** 32 and 0 <= u < 1


def test_choose_cdf_rule():
    logits = np.log(np.array([0.1, 0.2, 0.3, 0.4], np.float32))
    # c = [.1, .3, .6, 1.0] (times exp(-max) scale): smallest j with c_j > u * c_K
    assert [choose(logits, u, end_id=3, allow_end=True) for u in (0.0, 0.099, 0.1, 0.35, 0.6, 0.999)] == [0, 0, 1, 2, 3, 3]
    assert choose(logits, 0.999, end_id=3, allow_end=False) == 2      # end masked
    assert choose(logits, 0.0, end_id=3, allow_end=True, top_k=2) == 2   # only the two largest survive
    assert choose(logits, 0.99, end_id=3, allow_end=True, top_k=1) == 3
    # temperature -> 0 sharpens towards the argmax
    assert choose(logits, 0.5, end_id=3, allow_end=True, temperature=0.01) == 3
    with pytest.raises(ValueError, match="temperature"):
        choose(logits, 0.5, end_id=3, allow_end=True, temperature=0.0)


def test_top_k_keeps_ties():
    logits = np.array([1.0, 2.0, 2.0, 0.0], np.float32)
    assert choose(logits, 0.0, end_id=3, allow_end=True, top_k=1) == 1
    assert choose(logits, 0.99, end_id=3, allow_end=True, top_k=1) == 2


def test_guidance_mixes_the_caption_and_the_empty_caption_rows():
    """x = x_u + g * (x_c - x_u) in float64 from the float32 rows (contract step 3)."""
    xc = np.array([0.0, 1.0, 0.5, -1.0], np.float32)       # the caption prefers code 1
    xu = np.array([0.0, 1.5, 0.0, -1.0], np.float32)       # the empty caption prefers it more
    rows = np.stack([xc, xu])
    for g in (0.5, 2.0, 3.0):
        mixed = xu.astype(np.float64) + g * (xc.astype(np.float64) - xu.astype(np.float64))
        for u in (0.0, 0.2, 0.5, 0.8, 0.999):
            assert choose(rows, u, end_id=3, allow_end=True, guidance=g) == choose(mixed, u, end_id=3, allow_end=True)
    # g = 3 moves the mass from code 1 (preferred without the caption) to code 2 (what the caption adds)
    p = lambda g: np.mean([choose(rows, u, end_id=3, allow_end=True, guidance=g) == 2 for u in np.linspace(0, 0.999, 400)])
    assert p(3.0) > p(1.5) > 0.1
    with pytest.raises(ValueError, match="guidance"):
        choose(xc, 0.5, end_id=3, allow_end=True, guidance=2.0)          # one row only


class Scripted:
    """A fake step function: fixed logits per position; records the calls."""

    def __init__(self, K, table):
        self.K, self.table, self.calls = K, table, []

    def __call__(self, prev, pos):
        self.calls.append((prev, pos))
        x = np.full(self.K + 1, -30.0, np.float32)
        x[self.table(pos)] = 0.0
        return x


def test_end_min_and_max_codes():
    K = 8
    always_end = Scripted(K, lambda p: K)
    assert sample_tokens(always_end, seed=1, end_id=K) == []
    forced = Scripted(K, lambda p: [K, p % K])                # end or code p, equally likely
    out = sample_tokens(forced, seed=3, end_id=K, min_codes=5, max_codes=12)
    assert len(out) >= 5 and out == [p % K for p in range(len(out))]
    never_end = Scripted(K, lambda p: 2)
    assert sample_tokens(never_end, seed=0, end_id=K, max_codes=6) == [2] * 6
    assert never_end.calls == [(-1, 0), (2, 1), (2, 2), (2, 3), (2, 4), (2, 5)]   # prev code, position


def test_one_draw_per_step_even_when_forced():
    K = 8
    step = Scripted(K, lambda p: list(range(K + 1)))          # uniform
    codes = sample_tokens(step, seed=42, end_id=K, max_codes=4, min_codes=4)
    r = Mulberry32(42)
    us = [r.random() for _ in range(4)]
    expect = [int(np.floor(u * K)) for u in us]              # end masked: uniform over K codes
    assert codes == expect


def test_kv_cache_and_full_recompute_sample_the_same():
    torch.manual_seed(0)
    cfg = preset("gpt", "tiny").model
    m = GLATransformer(cfg).eval()
    words, sent = torch.randn(4, 384), torch.nn.functional.normalize(torch.randn(384), dim=0)
    for seed in (0, 1, 2):
        a = sample_tokens(TorchStepper(m, words, sent, kv_cache=True), seed=seed, end_id=cfg.end_id,
                          max_codes=cfg.max_codes)
        b = sample_tokens(TorchStepper(m, words, sent, kv_cache=False), seed=seed, end_id=cfg.end_id,
                          max_codes=cfg.max_codes)
        assert a == b


def test_sample_module_does_not_import_torch():
    src = pathlib.Path(__import__("attt2m.models.sample").models.sample.__file__).read_text()
    names = {a.name.split(".")[0] for n in ast.walk(ast.parse(src)) if isinstance(n, (ast.Import, ast.ImportFrom))
             for a in getattr(n, "names", [])} | {n.module.split(".")[0] for n in ast.walk(ast.parse(src))
                                                 if isinstance(n, ast.ImportFrom) and n.module}
    assert "torch" not in names


def test_sample_batch_rows_are_the_single_sequence_sampler():
    """Each row of `sample_batch` gets exactly `sample_tokens`'s codes for its seed and logits, also
    when the rows end at different steps and with guidance's two rows per sequence."""
    from attt2m.models.sample import sample_batch

    K = 9

    def logits_of(row: int, prev: int, i: int, guided: bool):
        r = np.random.default_rng([row, prev + 1, i])
        x = r.standard_normal((2, K + 1) if guided else K + 1).astype(np.float32)
        x[..., K] += 0.4 * i - 1.0                      # the end grows likelier, at another step per row
        return x

    seeds = [0, 7, 2 ** 32 - 1, 123456]
    for guidance in (1.0, 1.5):
        g = guidance != 1
        got = sample_batch(lambda prev, i: np.stack([logits_of(b, p, i, g) for b, p in enumerate(prev)]), seeds,
                           end_id=K, max_codes=12, min_codes=2, temperature=0.8, guidance=guidance)
        want = [sample_tokens(lambda p, i, b=b: logits_of(b, p, i, g), seed=s, end_id=K, max_codes=12, min_codes=2,
                              temperature=0.8, guidance=guidance) for b, s in enumerate(seeds)]
        assert got == want
        assert len({len(c) for c in got}) > 1           # the rows really ended at different steps


def test_a_prefill_gives_step_0_and_replaces_the_prefix_steps():
    """With `prefill`, the prefix's L + 1 positions are not stepped: prefill(prefix) is called once
    and its logits are step 0's; the draws and the later steps are those of the stepped prefix."""
    from attt2m.models.sample import sample_batch

    K, prefix = 9, [3, 1, 4, 9]

    def logits_of(prev, i):
        return np.random.default_rng([prev + 1, i]).standard_normal(K + 1).astype(np.float32)

    calls = []

    def step(prev, i):
        calls.append(i)
        return np.stack([logits_of(p, i) for p in prev])

    stepped = sample_batch(step, [5, 6], end_id=K, max_codes=6, prefix=prefix)
    assert calls[:len(prefix) + 1] == [0, 1, 2, 3, 4]
    calls.clear()
    seen = []
    got = sample_batch(step, [5, 6], end_id=K, max_codes=6, prefix=prefix,
                       prefill=lambda codes: seen.append(list(codes)) or np.stack([logits_of(prefix[-1], len(prefix))] * 2))
    assert got == stepped and seen == [prefix] and calls[0] == len(prefix) + 1
    assert sample_batch(step, [5], end_id=K, max_codes=3, prefill=lambda c: 1 / 0) == sample_batch(step, [5], end_id=K, max_codes=3)
