import pytest
import torch

from attt2m.models.config import VQConfig, preset
from attt2m.models.vqvae import VQVAE
from model_helpers import skeleton

torch.set_num_threads(1)
TINY = VQConfig(**{**preset("vq", "tiny").model.__dict__, "dropout": 0.0})


@pytest.mark.parametrize("name,D", [("t2m", 263), ("kit", 251)])
@pytest.mark.parametrize("bpst", [True, False])
def test_shapes(name, D, bpst):
    torch.manual_seed(0)
    cfg = VQConfig(**{**TINY.__dict__, "skeleton": name, "bpst": bpst})
    m = VQVAE(cfg, skel=skeleton(name))
    x = torch.randn(3, 32, D)
    x_hat, losses = m(x)
    assert x_hat.shape == x.shape
    assert set(losses) == {"loss", "rec", "vel", "pos_vel", "end_speed", "end_peak", "commit", "perplexity"}
    losses["loss"].backward()
    assert all(p.grad is not None for n, p in m.named_parameters()), "every parameter gets a gradient"
    m.eval()
    codes = m.encode(x)
    assert codes.shape == (3, 8) and codes.dtype == torch.long and int(codes.max()) < cfg.codebook_size
    assert m.decode(codes).shape == (3, 32, D)
    assert (m.spatial is not None) == bpst


def test_velocity_slice_and_frame_check():
    m = VQVAE(TINY, skel=skeleton("t2m"))
    assert (m.vel_slice.start, m.vel_slice.stop) == (193, 259)
    with pytest.raises(ValueError, match="multiple of 4"):
        m.encode(torch.randn(1, 30, 263))
    with pytest.raises(ValueError, match="263"):
        m.encode(torch.randn(1, 32, 250))


def test_end_speeds_read_the_chain_ends_only():
    m = VQVAE(TINY, skel=skeleton("t2m"))
    assert m.end_dims.tolist()[9:] == [4 + 3 * 20 + k for k in range(3)] + [4 + 3 * 19 + k for k in range(3)]
    x = torch.zeros(1, 8, 263)
    t = torch.arange(8.0)
    x[0, :, 4 + 3 * 19 + 0] = 0.3 * t                       # left wrist (joint 20) x moves 0.3 per frame
    x[0, :, 4 + 3 * 17 + 1] = 0.5 * t                       # left elbow (18): not a chain end
    s = m.end_speeds(x)                                     # ends: r foot, l foot, head, r wrist, l wrist
    assert s.shape == (1, 7, 5)
    assert torch.allclose(s[..., 4], torch.full((1, 7), 0.3), atol=1e-3)
    assert s[..., :4].max() < 1e-3
    _, losses = m(x)
    assert losses["end_speed"] > 0


def test_dead_codes_are_reset_to_encoder_outputs():
    torch.manual_seed(0)
    m = VQVAE(TINY, skel=skeleton("t2m"))
    x = torch.randn(4, 32, 263)
    m(x)                                                    # first batch initialises the codebook
    q = m.quantizer
    dead = torch.zeros(q.K, dtype=torch.bool)
    dead[:5] = True
    q.codebook[dead] = 1e3                                  # far away: nothing picks them
    q.code_count[dead] = 0.0
    with torch.no_grad():
        F_st = m.features(x).reshape(-1, q.dim)
    m(x)
    for k in range(5):                                      # each reset code is one of the encoder outputs
        assert q.codebook[k].abs().max() < 100
        assert (F_st - q.codebook[k]).abs().amax(1).min() < 1e-4


def test_reset_threshold_is_a_share_of_the_uniform_rate():
    from attt2m.models.vqvae import QuantizeEMAReset

    torch.manual_seed(0)
    q = QuantizeEMAReset(K=8, dim=2, decay=1.0, reset_share=0.5).train()   # decay 1: counts stay as set
    q.codebook.copy_(torch.arange(16.0).view(8, 2) * 10)
    counts = torch.tensor([5, 5, 5, 5, 1.5, 0.9, 0.5, 0.1])
    q.code_count.copy_(counts)
    q.code_sum.copy_(q.codebook * counts[:, None])          # EMA mean = the code itself
    q.initted.fill_(True)
    x = q.codebook[:4].repeat(4, 1)                         # N = 16 vectors: uniform share N / K = 2
    before = q.codebook.clone()
    q(x)
    kept = (q.codebook == before).all(1)
    # alive = 0.5 x 2 = 1 use per batch: 1.5 survives, 0.9 and below are reset (a fixed 1 would agree
    # here; at reset_share 0.125 the threshold is 0.25 and only the 0.1 code goes)
    assert kept.tolist() == [True] * 5 + [False] * 3
    q2 = QuantizeEMAReset(K=8, dim=2, decay=1.0, reset_share=0.125).train()
    q2.codebook.copy_(before)
    q2.code_count.copy_(counts)
    q2.code_sum.copy_(before * counts[:, None])
    q2.initted.fill_(True)
    q2(x)
    assert (q2.codebook == before).all(1).tolist() == [True] * 7 + [False]


def test_loss_decreases_when_fitting_a_batch():
    torch.manual_seed(0)
    m = VQVAE(TINY, skel=skeleton("t2m"))
    opt = torch.optim.Adam(m.parameters(), lr=2e-3)
    x = torch.randn(4, 32, 263).cumsum(1) / 5
    first = None
    for _ in range(60):
        _, L = m(x)
        opt.zero_grad()
        L["loss"].backward()
        opt.step()
        first = first if first is not None else float(L["rec"].detach())
    assert float(L["rec"].detach()) < 0.7 * first


FILM = VQConfig(**{**TINY.__dict__, "decoder_text_dim": 384, "film_rank": 8})


def test_film_decoder_starts_as_the_codes_only_decoder_and_then_reads_the_caption():
    torch.manual_seed(0)
    plain, film = VQVAE(TINY, skel=skeleton("t2m")).eval(), VQVAE(FILM, skel=skeleton("t2m")).eval()
    missing, unexpected = film.load_state_dict(plain.state_dict(), strict=False)
    assert not unexpected and missing and all(k.startswith("decoder.film.") for k in missing)
    assert film.reads_sentence and not plain.reads_sentence
    assert film.decoder.sites == [1, 4, 7]                      # after the first ReLU, after each upsampling conv
    codes = torch.randint(0, TINY.codebook_size, (2, 5))
    s = torch.randn(2, 384)
    with torch.no_grad():
        assert torch.equal(film.decode(codes, s), plain.decode(codes))   # zero-initialised FiLM: no change
        for f in film.decoder.film.out:
            torch.nn.init.normal_(f.weight, std=0.1)
        a, b = film.decode(codes, s), film.decode(codes, s.flip(0))
        one = film.decode(codes[:1], s[:1])[0]
    assert not torch.allclose(a, b, atol=1e-4)                  # the caption now changes the motion
    assert torch.allclose(a[0], one, atol=1e-6)                 # per motion: no mixing across the batch
    with pytest.raises(ValueError, match="sentence feature"):
        film.decode(codes)
    x_hat, L = film(torch.randn(2, 32, 263), sentence=s)
    L["loss"].backward()
    assert all(f.weight.grad is not None and f.weight.grad.abs().sum() > 0 for f in film.decoder.film.out)


def test_end_peak_is_the_windows_peak_speed_error():
    m = VQVAE(TINY, skel=skeleton("t2m"))
    T = 33
    x = torch.zeros(1, T, 263)
    assert m.peak_ends.tolist() == [2, 3, 4]                    # head, right wrist, left wrist: not the feet
    d = int(m.end_dims[3 * 3])                                  # x of the right wrist
    x[0, :, d] = torch.arange(T, dtype=torch.float32) * 0.1     # moves 0.1 a frame
    slow = x.clone()
    slow[0, :, d] = x[0, :, d] * 0.5
    assert float(m.end_peak(x, x)) == 0.0
    peak = float(m.end_peak(slow, x))
    assert abs(peak - 0.05 / 3) < 1e-4                          # 0.05 a frame slower, in one of 3 ends
    foot = x.clone()
    foot[0, :, int(m.end_dims[0])] = torch.arange(T, dtype=torch.float32)
    assert float(m.end_peak(foot, x)) == 0.0                    # a foot's pace is not this term's
    shuffled = x.clone()                                        # the same speeds elsewhere in each window
    shuffled[0, :9, d] = torch.tensor([0, .1, .1, .1, .1, .1, .1, .1, .8])
    assert float(m.end_peak(shuffled, x)) > peak                 # a 0.7 jump is a wrong peak
