"""The residual generator (models/residual.py, training/residual.py, export/residual_step.py): shapes
and masking; training on a tiny residual VQ's codes (the loss falls; exact resume after kill -9; a
VQ without residual layers refused); the seeded sampler's stream and determinism; the ONNX pass
against PyTorch; the decoder graph with the residual codebooks against VQVAE.decode."""
import json
import os
import signal
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

from attt2m.models.config import ResidualConfig, preset
from attt2m.models.residual import ResidualTransformer, TorchResidualPass
from attt2m.models.residual_sample import default_residual_sampling, residual_seed, sample_residual
from attt2m.models.sample import Mulberry32
from attt2m.training import cli, loop
from attt2m.training.checkpoint import load_residual, load_vq
from train_helpers import generated_windows, write_dataset

torch.set_num_threads(1)
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
TINY = preset("residual", "tiny").model           # K 32, K_res 32, R 2, d 32, 2 blocks, 12 codes
ATOL = 1e-4


def tiny(**kw) -> ResidualTransformer:
    torch.manual_seed(0)
    return ResidualTransformer(ResidualConfig(**{**TINY.__dict__, "dropout": 0.0, **kw})).eval()


def text(B: int, N: int = 5, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(B, 384, generator=g), torch.randn(B, N, 384, generator=g), torch.ones(B, N)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def rvq(data, tmp_path_factory):
    """A tiny VQ-VAE with 2 residual layers of 16 codes, trained a few steps."""
    out = tmp_path_factory.mktemp("run") / "rvq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1",
                     "--set", "residual_layers=2", "--set", "residual_codebook_size=16"]) == 0
    return out


def residual_args(data, vq, out, *extra):
    return ["residual", "--data", str(data), "--vq", str(vq), "--out", str(out), "--preset", "tiny", "--threads", "1",
            *extra]


# ------------------------------------------------------------------ the model
def test_shapes_and_what_a_pass_reads():
    m = tiny()
    R, K = TINY.residual_layers, TINY.residual_codebook_size
    codes = torch.randint(0, 32, (3, 7, 1 + R))
    sent, words, wmask = text(3)
    mask = torch.ones(3, 7)
    logits = m(torch.tensor([1, 2, 1]), codes, sent, words, wmask, mask)
    assert logits.shape == (3, 7, K)
    with torch.no_grad():
        l1 = m.forward_layer(torch.tensor([1]), codes, sent, words, wmask, mask)
        other = codes.clone()
        other[..., 1:] = torch.randint(0, 32, (3, 7, R))                   # layers >= 1 are not read at r = 1
        torch.testing.assert_close(m.forward_layer(torch.tensor([1]), other, sent, words, wmask, mask), l1,
                                   rtol=0, atol=0)
        l2 = m.forward_layer(torch.tensor([2]), codes, sent, words, wmask, mask)
        assert not torch.allclose(l1, l2)                                   # r = 2 reads layer 1 and its own table
        # per-sample layers (training) = one layer for all (a pass)
        torch.testing.assert_close(logits[0], l1[0], rtol=0, atol=1e-6)
        torch.testing.assert_close(logits[1], l2[1], rtol=0, atol=1e-6)
        # a padded row: its real positions as without the padding
        short = m.forward_layer(torch.tensor([2]), codes[:1, :4], sent[:1], words[:1], wmask[:1], mask[:1, :4])
        pad = mask.clone()
        pad[0, 4:] = 0
        torch.testing.assert_close(m.forward_layer(torch.tensor([2]), codes, sent, words, wmask, pad)[0, :4], short[0],
                                   rtol=0, atol=1e-5)
        # the words are read (cross-attention) unless word_attention is off
        assert not torch.allclose(m.forward_layer(torch.tensor([1]), codes, sent, words * 2, wmask, mask), l1)
    plain = tiny(word_attention=False)
    assert not any(k.startswith(("word_proj", "blocks.0.local")) for k in plain.state_dict())
    with torch.no_grad():
        a = plain.forward_layer(torch.tensor([1]), codes, sent, words, wmask, mask)
        torch.testing.assert_close(plain.forward_layer(torch.tensor([1]), codes, sent, words * 2, wmask, mask), a)
    with pytest.raises(ValueError, match="expected"):
        m(torch.tensor([1]), torch.zeros(1, 13, 1 + R, dtype=torch.long), sent[:1], words[:1], wmask[:1], mask[:1])
    with pytest.raises(ValueError, match="nothing to generate"):
        ResidualTransformer(ResidualConfig(**{**TINY.__dict__, "residual_layers": 0}))


# ------------------------------------------------------------------ sampling
def test_the_residual_stream_and_the_order_of_its_draws():
    """Uniform logits: the draw of code (r, m) is floor(u K) for the (r, m)-th u, r-major, of
    Mulberry32(seed XOR 2^31); layer 0 is the base codes; each pass reads the layers before it."""
    K, R = 8, 3
    seen = []

    def pass_fn(codes, code_mask, r):
        seen.append((r, codes.copy(), code_mask.copy()))
        return np.zeros((codes.shape[0], codes.shape[1], K), np.float32)

    base = [[3, 1, 4, 1, 5], [2, 7]]
    got = sample_residual(pass_fn, base, [7, 2 ** 32 + 9], residual_layers=R)
    assert [g.shape for g in got] == [(5, 4), (2, 4)]
    for b, seed in enumerate((7, 9)):
        rng = Mulberry32(seed ^ 0x80000000)
        assert residual_seed(seed) == seed ^ 0x80000000
        expect = [[int(rng.random() * K) for _ in base[b]] for _ in range(R)]
        assert got[b][:, 1:].T.tolist() == expect
        assert got[b][:, 0].tolist() == base[b]
    assert [r for r, _, _ in seen] == [1, 2, 3]
    for r, codes, mask in seen:
        assert codes.shape == (2, 5, 1 + R) and mask.tolist() == [[1] * 5, [1, 1, 0, 0, 0]]
        assert (codes[..., r:] == 0).all()                                  # layers >= r not written yet
        assert codes[0, :, :r].tolist() == got[0][:, :r].tolist()
    # temperature 0: argmax, and the stream still advances one u per code
    peak = lambda codes, mask, r: np.eye(K, dtype=np.float32)[(codes[..., r - 1] + 1) % K]
    assert sample_residual(peak, [[0, 5]], [1], residual_layers=2, temperature=0)[0].tolist() == [[0, 1, 2], [5, 6, 7]]
    assert default_residual_sampling(256) == {"temperature": 1.0, "top_k": 26, "guidance": 1.0}


def test_sampling_is_deterministic_for_a_seed():
    m = tiny()
    sent, words, wmask = text(2)
    base = torch.tensor([[1, 2, 3, 4, 5, 6], [7, 8, 9, -1, -1, -1]])
    a = m.sample(base, sent, words, wmask, [5, 6])
    assert a.shape == (2, 6, 1 + TINY.residual_layers)
    assert torch.equal(a[..., 0], base) and (a[1, 3:] == -1).all() and (a[1, :3] >= 0).all()
    assert torch.equal(m.sample(base, sent, words, wmask, [5, 6]), a)
    assert not torch.equal(m.sample(base, sent, words, wmask, [5, 7])[1], a[1])
    # a row is its own: the same codes alone as in a padded batch
    one = m.sample(base[1:, :3], sent[1:], words[1:], wmask[1:], [6])
    assert torch.equal(one[0], a[1, :3])
    # guidance mixes the caption's and the empty caption's rows; top_k and temperature 0 are seeded too
    for s in (dict(guidance=2.0), dict(top_k=3), dict(temperature=0.0), dict(temperature=0.5, top_k=5, guidance=1.5)):
        g = m.sample(base, sent, words, wmask, [5, 6], **s)
        assert torch.equal(g, m.sample(base, sent, words, wmask, [5, 6], **s)), s
        assert torch.equal(g[..., 0], base)
    step = TorchResidualPass(m, sent, words, wmask, guided=True)
    codes = np.zeros((2, 6, 3), np.int64)
    two = step(codes, np.ones((2, 6), np.float32), 1)
    assert two.shape == (2, 2, 6, TINY.residual_codebook_size)
    with torch.no_grad():
        empty = m.forward_layer(torch.tensor([1]), torch.from_numpy(codes), torch.zeros(2, 384), torch.zeros(2, 5, 384),
                                wmask, torch.ones(2, 6))
    np.testing.assert_allclose(two[:, 1], empty.numpy(), atol=1e-6)


# ------------------------------------------------------------------ training
def test_training_the_loss_falls_and_checkpoints(data, rvq, tmp_path):
    out = tmp_path / "res"
    assert cli.main(residual_args(data, rvq, out, "--set", "steps=40", "--set", "lr=3e-3", "--set", "warmup=1",
                                  "--set", "eval_every=20", "--set", "ckpt_every=20", "--set", "cond_drop=0")) == 0
    rows = loop.read_jsonl(out / "metrics.jsonl")
    train = [r["loss"] for r in rows if r["split"] == "train"]
    assert len(train) == 40 and np.mean(train[-8:]) < 0.8 * np.mean(train[:8]), train
    val = [r for r in rows if r["split"] == "val"]
    assert len(val) == 2 and all({"ce_1", "ce_2", "acc_1", "acc_2"} <= set(r) for r in val)
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["stage"] == "residual" and ck["step"] == 40 and ck["vq"] == str(rvq.resolve())
    m = ck["config"]["model"]
    assert (m["codebook_size"], m["residual_codebook_size"], m["residual_layers"]) == (32, 16, 2)   # from the VQ
    items = torch.load(out / "codes_train.pt", weights_only=False)["items"]
    vq, meta = load_vq(rvq)
    assert all(c.shape[1] == 3 for ph, _ in items for c in ph) and all(int(c[:, 1:].max()) < 16 for ph, _ in items for c in ph)
    x = np.load(data / "new_joint_vecs" / "000000.npy")                      # the cache is encode_residual's
    x = torch.from_numpy(((x[:len(x) // 4 * 4] - meta["mean"]) / meta["std"]).astype(np.float32))[None]
    assert items[0][0][0].tolist() == vq.encode_residual(x)[0].tolist()
    model, rmeta = load_residual(out)
    assert rmeta["step"] == 40 and model.cfg.residual_codebook_size == 16
    base = vq.encode(x)[:, :12]
    codes = model.sample(base, *text(1), [0])
    assert codes.shape == (1, base.shape[1], 3) and int(codes[..., 1:].max()) < 16
    vq.decode(codes)                                                          # what the decoder reads


def test_a_shallower_model_of_the_first_layers_starts_from_a_deeper_one(data, rvq, tmp_path):
    """`layers` 1 of the VQ's 2 and `init_blocks`: one block, started from block 1 of a 2-block run
    and its layer-1 tables; it learns and scores layer 1 alone, and the export decodes the VQ's
    first layer with it."""
    from attt2m.export.run import export

    deep, shallow = tmp_path / "deep", tmp_path / "shallow"
    assert cli.main(residual_args(data, rvq, deep, "--set", "steps=4")) == 0
    assert cli.main(residual_args(data, rvq, shallow, "--init", str(deep), "--set", "steps=4", "--set", "layers=1",
                                  "--set", "n_layer=1", "--set", "init_blocks=1", "--set", "lr=0")) == 0
    d, s = (torch.load(p / "ckpt.pt", weights_only=False) for p in (deep, shallow))
    assert s["config"]["model"]["residual_layers"] == 1 and s["config"]["model"]["n_layer"] == 1
    assert torch.equal(s["model"]["res_emb"], d["model"]["res_emb"][:1])
    assert all(torch.equal(v, d["model"][k.replace("blocks.0.", "blocks.1.")]) for k, v in s["model"].items()
               if k.startswith("blocks.0."))
    val = [r for r in loop.read_jsonl(shallow / "metrics.jsonl") if r["split"] == "val"]
    assert val and all("ce_1" in r and "ce_2" not in r for r in val)
    items = torch.load(shallow / "codes_train.pt", weights_only=False)["items"]
    assert all(c.shape[1] == 3 for ph, _ in items for c in ph)                 # the cache keeps every layer
    gpt = tmp_path / "gpt"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(rvq), "--out", str(gpt), "--preset", "tiny",
                     "--threads", "1", "--set", "steps=2"]) == 0
    with pytest.raises(ValueError, match=r"--residual-layers 2: the residual generator .* writes layers 1..1"):
        export(rvq, gpt, tmp_path / "bad", residual=shallow, residual_layers=2)
    export(rvq, gpt, tmp_path / "pub", residual=shallow)
    m = json.loads((tmp_path / "pub" / "manifest.json").read_text())
    assert m["residual"]["layers"] == 1 and m["decoder"]["code_layers"] == 2


def test_kill9_resume_repeats_the_uninterrupted_run(data, rvq, tmp_path):
    common = residual_args(data, rvq, "OUT", "--set", "steps=9")
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main([str(a) if x == "OUT" else x for x in common]) == 0
    r = subprocess.run([sys.executable, "-m", "attt2m.cli", "train", *[str(b) if x == "OUT" else x for x in common]],
                       env={**ENV, "ATTT2M_KILL_AT_STEP": "7"}, capture_output=True, text=True, timeout=180)
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert torch.load(b / "ckpt.pt", weights_only=False)["step"] == 6
    assert cli.main([str(b) if x == "OUT" else x for x in common]) == 0
    losses = lambda run: [(m["step"], m["split"], m["loss"]) for m in loop.read_jsonl(run / "metrics.jsonl")]
    assert losses(a) == losses(b) and len(losses(a)) == 9 + 3
    sa, sb = (torch.load(p / "ckpt.pt", weights_only=False)["model"] for p in (a, b))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_vq_without_residual_layers_is_refused(data, tmp_path):
    vq = tmp_path / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(vq), "--preset", "tiny", "--threads", "1",
                     "--set", "steps=2"]) == 0
    with pytest.raises(ValueError, match=r"no residual layers \(residual_layers 0\).*--set residual_layers=3"):
        cli.main(residual_args(data, vq, tmp_path / "res"))
    with pytest.raises(SystemExit, match="--vq RUN/vq is required"):
        cli.main(["residual", "--data", str(data), "--out", str(tmp_path / "x")])
    assert not (tmp_path / "res" / "ckpt.pt").exists()


def test_a_recipe_trains_the_residual_stage(tmp_path):
    from attt2m.training import recipe as R

    p = tmp_path / "r.toml"
    p.write_text('[[step]]\nname = "residual"\ntrain = "residual"\nout = "residual"\nvq = "vq"\n'
                 'set = { steps = 3000 }\n')
    step = R.load_recipe(p)["step"][0]
    argv = R.step_argv(step, R.Values(data="D", run="RUN", threads="1", models="M", temperature="0.7", weights="W"))
    assert argv == ["-m", "attt2m.cli", "train", "residual", "--data", "D", "--out", "RUN/residual", "--vq", "RUN/vq",
                    "--threads", "1", "--set", "steps=3000"]


# ------------------------------------------------------------------ ONNX
def _onnx_quiet():
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")


def test_onnx_pass_equals_the_torch_pass(tmp_path):
    import onnxruntime as ort

    from attt2m.export.residual_step import INPUTS, export_residual_step

    _onnx_quiet()
    torch.manual_seed(3)
    m = ResidualTransformer(preset("residual", "tiny").model).eval()          # dropout on in the config: eval()
    for p in m.parameters():                                                   # not a fresh init's tiny values
        p.data.add_(torch.randn_like(p) * 0.1)
    path = export_residual_step(m, tmp_path / "residual_step.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == INPUTS and [o.name for o in sess.get_outputs()] == ["logits"]
    R = m.cfg.residual_layers
    for B, M, N in ((1, 12, 4), (1, 1, 1), (2, 9, 6)):
        g = torch.Generator().manual_seed(B * 100 + M)
        codes = torch.randint(0, 32, (B, M, 1 + R), generator=g)
        sent, words = torch.randn(B, 384, generator=g), torch.randn(B, N, 384, generator=g)
        wmask, cmask = torch.ones(B, N), torch.ones(B, M)
        if B == 2:                                                             # a padded row: fewer words, codes
            wmask[1, N - 2:], cmask[1, M - 3:] = 0, 0
        for r in range(1, R + 1):
            feeds = {"codes": codes.numpy(), "layer": np.array([r], np.int64), "sentence": sent.numpy(),
                     "words": words.numpy(), "word_mask": wmask.numpy(), "code_mask": cmask.numpy()}
            with torch.no_grad():
                ref = m.forward_layer(torch.tensor([r]), codes, sent, words, wmask, cmask).numpy()
            got = sess.run(None, feeds)[0]
            assert got.shape == (B, M, m.cfg.residual_codebook_size)
            np.testing.assert_allclose(got, ref, atol=ATOL, rtol=0, err_msg=f"B {B} M {M} r {r}")
    # the same seeded codes through the graph as through torch
    def onnx_pass(codes, code_mask, r):
        return sess.run(None, {"codes": codes, "layer": np.array([r], np.int64), "sentence": sent.numpy(),
                               "words": words.numpy(), "word_mask": wmask.numpy(), "code_mask": code_mask})[0]
    sent, words, wmask = text(1, 6)
    base = [[int(c) for c in torch.randint(0, 32, (12,), generator=torch.Generator().manual_seed(9))]]
    for s in range(5):
        via_onnx = sample_residual(onnx_pass, base, [s], residual_layers=R)[0]
        assert m.sample(torch.tensor(base), sent, words, wmask, [s])[0].tolist() == via_onnx.tolist()


def test_decoder_graph_with_the_residual_codebooks_equals_decode(tmp_path):
    import onnxruntime as ort

    from attt2m.export.vq_decoder import DecoderGraph, decoder_inputs, export_vq_decoder
    from attt2m.models.vqvae import VQVAE
    from attt2m.motion.skeleton import get_skeleton

    _onnx_quiet()
    skel = get_skeleton("t2m")
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=263).astype(np.float32), (0.5 + rng.random(263)).astype(np.float32)
    for text_dim in (0, 384):
        cfg = preset("vq", "tiny").model
        cfg.residual_layers, cfg.residual_codebook_size, cfg.decoder_text_dim = 2, 16, text_dim
        torch.manual_seed(0)
        vq = VQVAE(cfg, skel).eval()
        with torch.no_grad():
            for q in vq.quantizers:
                q.codebook.normal_()
            if text_dim:
                for f in vq.decoder.film.out:
                    f.weight.normal_(std=0.1)
        path = export_vq_decoder(DecoderGraph(vq, mean, std, residual=True), tmp_path / f"dec{text_dim}.onnx")
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        assert [i.name for i in sess.get_inputs()] == decoder_inputs(vq)
        g = torch.Generator().manual_seed(text_dim)
        sentence = torch.randn(1, 384, generator=g) if text_dim else None
        for M in (1, 7):
            codes = torch.stack([torch.randint(0, q.K, (1, M), generator=g) for q in vq.quantizers], -1)   # (1, M, 3)
            for L in (1, 2, 3):
                feeds = {"codes": codes[..., :L].numpy(), **({"sentence": sentence.numpy()} if text_dim else {})}
                with torch.no_grad():
                    ref = vq.decode(codes[..., :L], sentence).numpy() * std + mean
                got = sess.run(None, feeds)[0]
                assert got.shape == (1, 4 * M, 263)
                np.testing.assert_allclose(got, ref, atol=ATOL, rtol=0, err_msg=f"M {M} L {L} text {text_dim}")
        # without residual=True the graph reads the base codes (1, M), as before residual layers existed
        base = export_vq_decoder(DecoderGraph(vq, mean, std), tmp_path / f"base{text_dim}.onnx")
        b = ort.InferenceSession(str(base), providers=["CPUExecutionProvider"])
        feeds = {"codes": codes[..., 0].numpy(), **({"sentence": sentence.numpy()} if text_dim else {})}
        with torch.no_grad():
            ref = vq.decode(codes[..., 0], sentence).numpy() * std + mean
        np.testing.assert_allclose(b.run(None, feeds)[0], ref, atol=ATOL, rtol=0)
    cfg = preset("vq", "tiny").model
    with pytest.raises(ValueError, match="no residual layers"):
        DecoderGraph(VQVAE(cfg, skel), mean, std, residual=True)


def test_decoder_steps_on_generated_base_and_residual_codes(data, rvq, tmp_path):
    """generator=RUN with residual_generator=RES: the generated windows get the generator's base codes
    and the residual generator's first n layers over them. At near-zero temperatures those are the
    generator's argmax at the window's positions and then, layer by layer, the residual pass's argmax
    over the clip's true codes before the window followed by the window's own; the decoder trains on
    them; a residual generator without a generator, or more layers than it writes, is refused."""
    from argparse import Namespace

    from attt2m.models.config import TrainVQConfig, from_dict
    from attt2m.training.checkpoint import load_gpt

    gpt = tmp_path / "gpt"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(rvq), "--out", str(gpt), "--preset", "tiny",
                     "--threads", "1", "--set", "d_model=16"]) == 0
    res = tmp_path / "res"
    assert cli.main(residual_args(data, rvq, res, "--set", "steps=4")) == 0
    fields = dict(steps=0, decoder_steps=2, decoder_text_dim=384, film_rank=8, generator=str(gpt),
                  generator_share=1.0, generator_temperature=1e-4, residual_generator=str(res),
                  residual_generator_layers=1, residual_generator_temperature=1e-4, log_every=1)

    def trainer(out, **over):
        cfg = from_dict(TrainVQConfig, torch.load(rvq / "ckpt.pt", weights_only=False)["config"])
        for k, v in {**fields, **over}.items():
            setattr(cfg.model if hasattr(cfg.model, k) else cfg, k, v)
        return cli.make_trainer("vq", cfg, Namespace(out=str(out), device="cpu", data=str(data), init=str(rvq)))

    t = trainer(tmp_path / "t")
    t.model.freeze_codes()
    x, sent, where = t.local_batch(t.train_data, loop.step_generator(0, 0))
    M = x.shape[1] // t.model.frames_per_code
    codes = t.generated_codes(where, M)
    assert codes.shape == (len(x), M, 2)
    g, _ = load_gpt(gpt)
    r, _ = load_residual(res)
    K = g.cfg.codebook_size
    checked = 0
    for b, k0, true, w, sv in generated_windows(t, where, codes, M):
        with torch.no_grad():
            base = g(true[None, :k0 + M - 1], sv, w, torch.ones(1, w.shape[1]))[0, k0:k0 + M, :K].argmax(-1)
            seq = torch.zeros(1, k0 + M, 1 + r.cfg.residual_layers, dtype=torch.long)
            seq[0, :k0, 0], seq[0, k0:, 0] = true[:k0], base
            layer1 = r.forward_layer(torch.tensor([1]), seq, sv, w, torch.ones(1, w.shape[1]),
                                     torch.ones(1, k0 + M))[0, k0:].argmax(-1)
        assert torch.equal(codes[b, :, 0], base), (b, k0)
        assert torch.equal(codes[b, :, 1], layer1), (b, k0)
        checked += 1
    assert checked >= 2
    out = tmp_path / "run"
    sets = [a for k, v in {**fields, "generator_share": 0.5}.items() for a in ("--set", f"{k}={v}")]
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--init", str(rvq), "--threads", "1", *sets]) == 0
    assert torch.load(out / "ckpt.pt", weights_only=False)["step"] == 2
    with pytest.raises(ValueError, match="set generator too"):
        trainer(tmp_path / "a", generator="")
    with pytest.raises(ValueError, match="residual_generator_layers 3"):
        trainer(tmp_path / "b", residual_generator_layers=3)
