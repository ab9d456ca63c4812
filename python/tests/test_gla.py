import pytest
import torch

from attt2m.models.config import GLAConfig, preset
from attt2m.models.gla import GLATransformer

torch.set_num_threads(1)
TINY = preset("gpt", "tiny").model
SWITCHES = [(True, True), (False, True), (True, False), (False, False)]   # (local, global): AS5, AS2, AS3, AS1


def make(local=True, global_=True, seed=0):
    torch.manual_seed(seed)
    cfg = GLAConfig(**{**TINY.__dict__, "local_attention": local, "global_attention": global_})
    return GLATransformer(cfg).eval(), cfg


def batch(cfg, B=2, T=7, N=5):
    g = torch.Generator().manual_seed(1)
    codes = torch.randint(0, cfg.codebook_size, (B, T), generator=g)
    s = torch.nn.functional.normalize(torch.randn(B, 384, generator=g), dim=-1)
    w = torch.randn(B, N, 384, generator=g)
    wm = torch.ones(B, N)
    wm[1, 3:] = 0
    return codes, s, w, wm


@pytest.mark.parametrize("local,global_", SWITCHES)
def test_shapes_and_kv_cache_matches_full_recompute(local, global_):
    m, cfg = make(local, global_)
    codes, s, w, wm = batch(cfg)
    logits = m(codes, s, w, wm)
    assert logits.shape == (2, 8, cfg.codebook_size + 1)
    pk, pv = m.empty_cache(2)
    steps = []
    for p in range(codes.shape[1] + 1):
        code = codes[:, p - 1:p] if p > 0 else torch.full((2, 1), cfg.pad_id)
        l, pk, pv, att = m.step(code, torch.tensor([p]), s, w, wm, pk, pv)
        assert pk.shape == (cfg.n_layer_global, 2, cfg.n_head, p + 1, cfg.head_dim)
        assert att.shape == ((cfg.n_layer_local if local else 0), 2, cfg.n_head, 5)
        steps.append(l)
    torch.testing.assert_close(torch.stack(steps, 1), logits, atol=1e-5, rtol=1e-5)


def test_position0_ignores_code_and_has_zero_attention():
    m, cfg = make()
    codes, s, w, wm = batch(cfg)
    pk, pv = m.empty_cache(2)
    a = m.step(torch.zeros(2, 1, dtype=torch.long), torch.tensor([0]), s, w, wm, pk, pv)
    b = m.step(torch.full((2, 1), 5), torch.tensor([0]), s, w, wm, pk, pv)
    torch.testing.assert_close(a[0], b[0])
    assert (a[3] == 0).all()


def test_causal_and_padding_masked():
    m, cfg = make()
    codes, s, w, wm = batch(cfg)
    logits, atts = m(codes, s, w, wm, return_attention=True)
    codes2 = codes.clone()
    codes2[:, 4:] = (codes2[:, 4:] + 1) % cfg.codebook_size
    torch.testing.assert_close(m(codes2, s, w, wm)[:, :5], logits[:, :5])          # future codes unseen
    assert not torch.allclose(m(codes2, s, w, wm)[:, 5:], logits[:, 5:])
    w2 = w.clone()
    w2[1, 3:] = 100.0                                                               # padding words
    torch.testing.assert_close(m(codes, s, w2, wm), logits)
    assert len(atts) == cfg.n_layer_local
    for a in atts:                                                                  # (B, H, T, N)
        assert a.shape == (2, cfg.n_head, 7, 5)
        torch.testing.assert_close(a.sum(-1), torch.ones(2, cfg.n_head, 7))
        assert (a[1, :, :, 3:] < 1e-6).all() and (a[0] > 0).all()                  # every real word seen


@pytest.mark.parametrize("local,global_", SWITCHES)
def test_switches_decide_what_the_text_reaches(local, global_):
    m, cfg = make(local, global_)
    codes, s, w, wm = batch(cfg)
    base = m(codes, s, w, wm)
    moved_words = not torch.allclose(m(codes, s, w + 1.0, wm), base)
    moved_sentence = not torch.allclose(m(codes, -s, w, wm), base)
    assert moved_words == local
    assert moved_sentence == (global_ or not local)                               # AS1 concatenates e_Omega
    has = {n.split(".")[0] for n, _ in m.named_parameters()}
    assert ("sent_proj" in has) == global_ and ("word_proj" in has) == local


def test_corrupt_keeps_special_tokens():
    m, cfg = make()
    g = torch.Generator().manual_seed(0)
    codes = torch.randint(0, cfg.codebook_size, (64, 40), generator=g)
    codes[:, 30] = cfg.end_id
    codes[:, 31:] = cfg.pad_id
    out = m.corrupt(codes, generator=g)
    assert (out[:, 30:] == codes[:, 30:]).all()
    kept = (out[:, :30] == codes[:, :30]).float().mean()
    assert 0.45 < kept < 0.6                                   # pkeep 0.5 (+ random hits of the same code)
    assert int(out[:, :30].max()) < cfg.codebook_size


def test_too_many_codes():
    m, cfg = make()
    codes, s, w, wm = batch(cfg, T=cfg.max_codes + 1)
    with pytest.raises(ValueError, match="max_codes"):
        m(codes, s, w, wm)


def test_prefill_is_the_steps_from_position_0_at_once():
    """prefill_kv over codes fed at positions 1..T: the logits at position T, the cache of positions
    0..T and each position's cross-attention (row 0 zeros) are those of T + 1 step_kv calls."""
    m, cfg = make()
    codes, s, w, wm = batch(cfg)
    wk, wv = m.word_kv(w)
    with torch.no_grad():
        logits, K, V, att = m.prefill_kv(codes, s, wk, wv, wm)
        pk, pv = m.empty_cache(2)
        rows = []
        for p in range(codes.shape[1] + 1):
            code = codes[:, p - 1:p] if p > 0 else torch.zeros(2, 1, dtype=torch.long)
            last, pk, pv, a = m.step_kv(code, torch.tensor([p]), s, wk, wv, wm, pk, pv)
            rows.append(a)
    assert K.shape == (cfg.n_layer_global, 2, cfg.n_head, codes.shape[1] + 1, cfg.head_dim)
    assert att.shape == (cfg.n_layer_local, 2, cfg.n_head, codes.shape[1] + 1, 5)
    torch.testing.assert_close(logits, last, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close((K, V), (pk, pv), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(att, torch.stack(rows, 3), atol=1e-6, rtol=1e-6)
    assert att[:, :, :, 0].abs().max() == 0


def test_prefill_needs_the_full_model():
    m, cfg = make(local=False)
    codes, s, w, wm = batch(cfg)
    with pytest.raises(ValueError, match="a full GLA generator only"):
        m.prefill_kv(codes, s, *m.word_kv(w), wm)
