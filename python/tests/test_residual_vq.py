"""Residual quantisation in the VQ-VAE (VQConfig.residual_layers, MoMask): 0 layers is the model as it
was (keys, outputs, a training run's losses: values recorded at commit 3b6e8d2, before the switch
existed); with R layers each one lowers the latent's quantisation error; quantizer dropout; decode of
base codes; checkpoints; freeze_codes."""
import hashlib
import os
import socket
import sys

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from attt2m.models.config import VQConfig, preset
from attt2m.models.vqvae import VQVAE
from attt2m.training import cli, loop
from attt2m.training.checkpoint import load_vq
from model_helpers import skeleton
from train_helpers import write_dataset

torch.set_num_threads(1)
TINY = preset("vq", "tiny").model
NO_DROPOUT = VQConfig(**{**TINY.__dict__, "dropout": 0.0})


def residual(R: int, **kw) -> VQConfig:
    return VQConfig(**{**NO_DROPOUT.__dict__, "residual_layers": R, **kw})


def key_digest(m) -> tuple[int, str]:
    lines = "\n".join(f"{k} {tuple(v.shape)}" for k, v in m.state_dict().items())
    return len(m.state_dict()), hashlib.sha256(lines.encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


def fixed_batch():
    return torch.randn(2, 16, 263, generator=torch.Generator().manual_seed(1))


# ------------------------------------------------------------------ 0 layers: the model as it was
def test_no_residual_layers_is_the_model_as_it_was():
    assert TINY.residual_layers == 0
    for cfg in (TINY, VQConfig(**{**TINY.__dict__, "residual_layers": 0, "quantizer_dropout": 0.5})):
        torch.manual_seed(0)
        m = VQVAE(cfg, skel=skeleton("t2m"))
        assert key_digest(m) == (59, "22b84c927edb4792")                  # recorded at 3b6e8d2
        assert sum(p.numel() for p in m.parameters()) == 101239
        x = fixed_batch()
        with torch.no_grad():
            _, L = m(x)                                                    # training mode: the EMA update
        assert set(L) == {"loss", "rec", "vel", "pos_vel", "end_speed", "end_peak", "commit", "perplexity"}
        assert float(L["loss"]) == pytest.approx(0.6444954, rel=1e-5)
        assert float(L["perplexity"]) == pytest.approx(7.9999924, rel=1e-5)
        m.eval()
        with torch.no_grad():
            x_hat, L = m(x)
            assert float(L["loss"]) == pytest.approx(0.6444957, rel=1e-5)
            assert float(L["commit"]) == pytest.approx(8.12e-05, rel=1e-3)
            assert float(x_hat.sum()) == pytest.approx(27.6925259, rel=1e-5)
            assert m.encode(x).tolist() == [[19, 18, 30, 17], [21, 24, 27, 4]]


# (step, split, loss, commit, perplexity) of `attt2m train vq --preset tiny --set decoder_steps=2` on
# write_dataset(), recorded at 3b6e8d2: 2 warm-up steps, 4 joint ones, 2 of the decoder alone
RECORDED = [
    (1, "train", 0.5716472268104553, 0.0, 0.0),
    (2, "train", 0.7389543056488037, 0.0, 0.0),
    (3, "train", 0.5854887366294861, 5.417412921815412e-06, 15.99997329711914),
    (3, "val", 0.6427740752696991, 0.0037922787596471608, 6.640178561210632),
    (4, "train", 0.6307582855224609, 0.001025424338877201, 14.672042846679688),
    (5, "train", 0.6709617376327515, 0.0044177500531077385, 10.040907859802246),
    (6, "train", 0.8344376683235168, 0.0050345491617918015, 4.5316481590271),
    (6, "val", 0.6429252922534943, 0.003614127868786454, 6.469056248664856),
    (7, "train", 0.5806719064712524, 0.0034982669167220592, 9.717852592468262),
    (8, "train", 0.8000605702400208, 0.0029745008796453476, 5.970362663269043),
    (8, "val", 0.6431225538253784, 0.003614127868786454, 6.469056248664856),
]


def test_no_residual_layers_trains_as_before(data, tmp_path):
    out = tmp_path / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1",
                     "--set", "decoder_steps=2"]) == 0
    got = loop.read_jsonl(out / "metrics.jsonl")
    assert [(m["step"], m["split"]) for m in got] == [r[:2] for r in RECORDED]
    for m, (_, _, loss, commit, ppl) in zip(got, RECORDED):
        assert (m["loss"], m["commit"], m["perplexity"]) == pytest.approx((loss, commit, ppl), rel=1e-4, abs=1e-9), m
        assert not any(k.startswith(("perplexity_", "layers_kept")) for k in m)


# ------------------------------------------------------------------ R layers
def test_each_residual_layer_lowers_the_quantisation_error():
    torch.manual_seed(0)
    m = VQVAE(residual(3, quantizer_dropout=0.0), skel=skeleton("t2m"))
    x = torch.randn(8, 32, 263, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        for _ in range(5):                                                 # EMA updates of every layer
            _, L = m(x)
        assert set(L) >= {"perplexity_1", "perplexity_2", "perplexity_3"} and float(L["layers_kept"]) == 3
        m.eval()
        F_st = m.features(x)                                               # (B, M, D_C)
        codes = m.encode_residual(x)                                       # (B, M, 1 + R)
        assert codes.shape == (8, 8, 4) and int(codes.max()) < TINY.codebook_size
        err = [float((F_st - m.dequantise(codes[..., :1 + q])).square().mean()) for q in range(4)]
    assert all(b < 0.9 * a for a, b in zip(err, err[1:])), err             # each layer takes a tenth or more off
    assert torch.equal(m.encode(x), codes[..., 0])                         # the base codes are encode()'s
    assert torch.equal(m.encode_residual(x, 1), codes[..., :2])
    with torch.no_grad():
        z, kept, _, _ = m.quantise(F_st)
    assert torch.equal(kept, codes)                                        # forward codes as encode does
    torch.testing.assert_close(z, m.dequantise(codes), rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="3 residual layers"):
        m.encode_residual(x, 4)


def test_residual_codebooks_have_their_own_size_and_state():
    m = VQVAE(residual(2, residual_codebook_size=8), skel=skeleton("t2m"))
    assert [q.K for q in m.quantizers] == [TINY.codebook_size, 8, 8]
    keys = set(m.state_dict())
    for r in (0, 1):
        assert {f"residual_quantizers.{r}.{b}" for b in ("codebook", "code_sum", "code_count", "initted")} <= keys
    with pytest.raises(ValueError, match="quantizer_dropout"):
        VQVAE(residual(1, quantizer_dropout=1.5), skel=skeleton("t2m"))


def test_decode_reads_base_codes_or_any_number_of_layers():
    torch.manual_seed(0)
    m = VQVAE(residual(2, quantizer_dropout=0.0), skel=skeleton("t2m"))
    for _ in range(3):                                                     # seeds and updates every codebook
        m(torch.randn(16, 32, 263))                                        # (N = 128 vectors > K = 32)
    m.eval()
    codes = m.encode_residual(torch.randn(2, 32, 263))                     # (2, 8, 3)
    with torch.no_grad():
        assert torch.equal(m.decode(codes[..., 0]), m.decode(codes[..., :1]))
        z = sum(q.dequantize(codes[..., r]) for r, q in enumerate(m.quantizers))
        torch.testing.assert_close(m.decode(codes), m.decoder(z.transpose(1, 2)).transpose(1, 2), rtol=0, atol=1e-6)
        assert not torch.allclose(m.decode(codes), m.decode(codes[..., :2]))
    with pytest.raises(ValueError, match="1 \\+ 2 layers"):
        m.decode(torch.zeros(2, 8, 4, dtype=torch.long))


def test_the_encoder_gradient_passes_once():
    torch.manual_seed(0)
    m = VQVAE(residual(3, quantizer_dropout=0.0), skel=skeleton("t2m"))
    F_st = torch.randn(2, 4, TINY.code_dim, requires_grad=True)
    z, _, commit, _ = m.quantise(F_st)
    w = torch.randn_like(z)
    (g,) = torch.autograd.grad((z * w).sum(), F_st)
    torch.testing.assert_close(g, w)                                       # straight-through, not 1 + R times
    assert commit.requires_grad


# ------------------------------------------------------------------ quantizer dropout
def test_quantizer_dropout_keeps_0_to_R_layers_in_training_only():
    torch.manual_seed(0)
    m = VQVAE(residual(3, quantizer_dropout=1.0), skel=skeleton("t2m"))
    x = torch.randn(2, 16, 263)
    seen = []
    with torch.no_grad():
        for _ in range(40):
            before = [q.code_count.clone() for q in m.quantizers]
            _, L = m(x)
            q = int(L["layers_kept"])
            seen.append(q)
            for r, (qz, b) in enumerate(zip(m.quantizers, before)):       # a dropped layer is not updated
                assert torch.equal(qz.code_count, b) == (r > q), (r, q)
    assert set(seen) == {0, 1, 2, 3}                                       # uniform over 0..R
    half = VQVAE(residual(3, quantizer_dropout=0.5), skel=skeleton("t2m"))
    kept = [half.dropout_layers() for _ in range(400)]
    assert 0.55 < kept.count(3) / 400 < 0.75                                # 0.5 + 0.5 / 4 keep all
    m.eval()
    with torch.no_grad():
        assert all(int(m(x)[1]["layers_kept"]) == 3 for _ in range(10))  # never in eval mode
        assert m.encode_residual(x).shape[-1] == 4
    m.train()
    assert m.encode_residual(x).shape[-1] == 4                             # nor when encoding


def _dropout_worker(rank, port, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.set_num_threads(1)
    torch.manual_seed(rank)                                                # the loop seeds each rank apart
    m = VQVAE(residual(3, quantizer_dropout=1.0), skel=skeleton("t2m"))
    torch.save([m.dropout_layers() for _ in range(12)], f"{out}/q{rank}.pt")
    dist.destroy_process_group()


def test_quantizer_dropout_is_rank_0s_on_every_rank(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_dropout_worker, args=(port, str(tmp_path)), nprocs=2, join=True)
    q0, q1 = (torch.load(tmp_path / f"q{r}.pt") for r in (0, 1))
    assert q0 == q1 and len(set(q0)) > 1


# ------------------------------------------------------------------ freezing, training, checkpoints
def test_freeze_codes_freezes_every_codebook():
    torch.manual_seed(0)
    m = VQVAE(residual(2, quantizer_dropout=1.0), skel=skeleton("t2m"))
    x = torch.randn(2, 16, 263)
    m(x)
    m.freeze_codes().train()
    assert all(not q.training for q in m.quantizers) and m.training
    before = {k: v.clone() for k, v in m.state_dict().items() if "quantizer" in k}
    assert any(k.startswith("residual_quantizers.1.") for k in before)
    kept = {int(m(x)[1]["layers_kept"]) for _ in range(30)}
    assert kept == {0, 1, 2}                      # the decoder still reads every depth (quantizer dropout)
    assert all(torch.equal(v, m.state_dict()[k]) for k, v in before.items())
    m.eval()
    assert all(int(m(x)[1]["layers_kept"]) == 2 for _ in range(5))       # evaluation reads every layer


def test_training_cli_checkpoint_and_init(data, tmp_path):
    out = tmp_path / "rvq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1",
                     "--set", "residual_layers=2", "--set", "residual_codebook_size=16",
                     "--set", "decoder_steps=2"]) == 0
    rows = loop.read_jsonl(out / "metrics.jsonl")
    assert all({"perplexity_1", "perplexity_2", "layers_kept"} <= set(r) for r in rows)
    assert max(r["perplexity_2"] for r in rows if r["split"] == "train") > 1
    assert [r["layers_kept"] for r in rows if r["split"] == "val"] == [2, 2, 2]
    vq, meta = load_vq(out)
    assert meta["config"]["model"]["residual_layers"] == 2 and len(vq.residual_quantizers) == 2
    assert all(bool(q.initted) and q.K == k for q, k in zip(vq.quantizers, (32, 16, 16)))
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert all(torch.equal(v, vq.state_dict()[k]) for k, v in ck["model"].items())
    x = fixed_batch()
    assert vq.encode_residual(x).shape == (2, 4, 3)
    # residual layers added to a trained single-codebook run: they start unseeded
    base = tmp_path / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(base), "--preset", "tiny", "--threads", "1",
                     "--set", "steps=3"]) == 0
    grown = tmp_path / "grown"
    assert cli.main(["vq", "--data", str(data), "--out", str(grown), "--preset", "tiny", "--threads", "1",
                     "--init", str(base), "--set", "residual_layers=1", "--set", "quantizer_dropout=0", "--set", "ae_warmup=0",
                     "--set", "steps=2"]) == 0
    g, _ = load_vq(grown)
    assert bool(g.residual_quantizers[0].initted)
