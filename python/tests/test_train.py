"""Training CLI of both stages on a tiny synthetic HumanML3D-layout folder: checkpoints, metrics,
exact resume after kill -9 (crash injected with ATTT2M_KILL_AT_STEP, a real SIGKILL)."""
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from attt2m.training import checkpoint, cli, loop
from attt2m.data.readers import read_mean_std
from png_helpers import C, per_panel, read_png
from train_helpers import generated_windows, write_dataset

torch.set_num_threads(1)
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def vq_run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1"]) == 0
    return out


def losses(run: Path, split="train"):
    return [(m["step"], m["loss"]) for m in loop.read_jsonl(run / "metrics.jsonl") if m["split"] == split]


def train_process(args, **env):
    return subprocess.run([sys.executable, "-m", "attt2m.cli", "train", *args, "--threads", "1"],
                          env={**ENV, **env}, capture_output=True, text=True, timeout=120)


def test_vq_run_outputs(vq_run):
    ck = torch.load(vq_run / "ckpt.pt", weights_only=False)
    assert ck["step"] == 6 and ck["stage"] == "vq"
    assert {"config", "model", "optimizer", "scheduler", "rng", "mean", "std"} <= set(ck)
    tr = losses(vq_run)
    assert [s for s, _ in tr] == [1, 2, 3, 4, 5, 6]
    assert len(losses(vq_run, "val")) == 2                      # eval_every 3
    # curves.png: one panel per logged metric, its train curve (C0) in each, val points (C1) where logged
    recs = loop.read_jsonl(vq_run / "metrics.jsonl")
    keys = sorted({k for m in recs for k in m if k not in ("step", "split", "time", "lr") and isinstance(m[k], (int, float))})
    assert "loss" in keys and "rec" in keys
    img = read_png(vq_run / "curves.png")
    assert img.shape[:2] == (224, round(3.2 * len(keys) * 80))
    train, val = per_panel(img, C[0], 1, len(keys))[0], per_panel(img, C[1], 1, len(keys))[0]
    for k, n_train, n_val in zip(keys, train, val):
        assert n_train > 30, (k, train)
        assert (n_val > 10) == any(m["split"] == "val" and k in m for m in recs), (k, val)
    cfg = json.loads((vq_run / "config.json").read_text())
    assert cfg["stage"] == "vq" and cfg["model"]["codebook_size"] == 32


def test_gpt_run_tokenises_and_trains(data, vq_run, tmp_path):
    out = tmp_path / "gpt"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(out), "--preset", "tiny",
                       "--set", "d_model=16"]) == 0
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 6 and ck["config"]["model"]["d_model"] == 16
    items = torch.load(out / "codes_train.pt", weights_only=False)["items"]
    assert len(items) >= 6 and all(len(ph) == 4 for ph, _ in items)           # four frame phases
    assert all(int(c.max()) < 32 for ph, _ in items for c in ph)
    assert (data / "cache" / "text_minilm.npz").exists()
    assert all(l == l and l < 10 for _, l in losses(out))


def test_the_codes_cache_is_keyed_by_the_vq_weights_not_its_folder(data, vq_run, tmp_path, capsys):
    """A generator run given a copy of the VQ run in another folder (as `attt2m weights restore`
    makes one) reads the codes cache copied beside it; a VQ-VAE with other weights tokenises again."""
    args = ["--data", str(data), "--preset", "tiny", "--set", "d_model=16", "--set", "steps=1"]
    first = tmp_path / "first"
    assert cli.main(["gpt", "--vq", str(vq_run), "--out", str(first), *args]) == 0
    copy, other = tmp_path / "vq_copy", tmp_path / "vq_other"
    shutil.copytree(vq_run, copy)
    shutil.copytree(vq_run, other)
    ck = torch.load(other / "ckpt.pt", weights_only=False)
    name = next(k for k, v in ck["model"].items() if v.is_floating_point())
    ck["model"][name] = ck["model"][name] + 1e-3
    torch.save(ck, other / "ckpt.pt")
    for vq, tokenises in ((copy, False), (other, True)):
        out = tmp_path / f"run_{vq.name}"
        out.mkdir()
        for f in first.glob("codes_*.pt"):
            shutil.copy2(f, out)
        capsys.readouterr()
        assert cli.main(["gpt", "--vq", str(vq), "--out", str(out), *args]) == 0
        assert ("tokenising" in capsys.readouterr().err) == tokenises, vq


@pytest.mark.parametrize("stage", ["vq", "gpt"])
def test_kill9_resume_repeats_the_uninterrupted_run(stage, data, vq_run, tmp_path):
    extra = ["--vq", str(vq_run)] if stage == "gpt" else []
    common = [stage, "--data", str(data), "--preset", "tiny", "--set", "steps=9", *extra]
    a, b = tmp_path / "a", tmp_path / "b"
    assert cli.main([*common, "--out", str(a)]) == 0
    r = train_process([*common, "--out", str(b)], ATTT2M_KILL_AT_STEP="7")   # checkpoint at 6, killed after 7
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert torch.load(b / "ckpt.pt", weights_only=False)["step"] == 6
    assert [s for s, _ in losses(b)] == list(range(1, 8))
    assert cli.main([*common, "--out", str(b)]) == 0             # resumes in this process
    assert losses(b) == losses(a)                                   # bit-identical floats, steps 1..9
    sa = torch.load(a / "ckpt.pt", weights_only=False)["model"]
    sb = torch.load(b / "ckpt.pt", weights_only=False)["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_vq_decoder_steps_train_the_decoder_alone_on_fixed_codes(data, vq_run, tmp_path):
    """decoder_steps after `steps`: BPST, encoder and codebook stay as they were at `steps` (so the
    codes, what the generator learns, do not change); the decoder keeps learning; a run killed
    inside that phase resumes to the same curve, and a finished run extended with --set resumes."""
    common = ["vq", "--data", str(data), "--preset", "tiny", "--set", "decoder_steps=4"]
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert cli.main([*common, "--out", str(a)]) == 0
    s0 = torch.load(vq_run / "ckpt.pt", weights_only=False)["model"]        # the same run stopped at `steps`
    s1 = torch.load(a / "ckpt.pt", weights_only=False)["model"]
    assert torch.load(a / "ckpt.pt", weights_only=False)["step"] == 10
    frozen = [k for k in s0 if not k.startswith("decoder.")]
    assert frozen and all(torch.equal(s0[k], s1[k]) for k in frozen)
    assert not all(torch.equal(s0[k], s1[k]) for k in s0 if k.startswith("decoder."))
    vq0, _ = checkpoint.load_vq(vq_run)
    vq1, _ = checkpoint.load_vq(a)
    mean, std = read_mean_std(data)
    x = np.load(sorted((data / "new_joint_vecs").glob("*.npy"))[0])
    x = torch.tensor((x[: len(x) // vq0.frames_per_code * vq0.frames_per_code] - mean) / std, dtype=torch.float32)[None]
    with torch.no_grad():
        assert torch.equal(vq0.encode(x), vq1.encode(x))
    r = train_process([*common, "--out", str(b)], ATTT2M_KILL_AT_STEP="9")   # checkpoint at 8 (decoder phase), killed after 9
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert cli.main([*common, "--out", str(b)]) == 0
    assert losses(b) == losses(a)
    shutil.copytree(vq_run, c)                                      # finished at 6, then extended
    assert cli.main([*common, "--out", str(c)]) == 0
    assert losses(c) == losses(a)


def test_init_starts_a_caption_reading_decoder_from_a_trained_vq(data, vq_run, tmp_path):
    """--init: a new run from a trained VQ's weights and model config; with --set steps=0 it trains
    the decoder alone from step 0, and a decoder that now reads the caption (decoder_text_dim)
    gets zero-initialised FiLM layers that learn from each window's caption; the codes stay."""
    out = tmp_path / "film"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--init", str(vq_run), "--threads", "1",
                       "--set", "steps=0", "--set", "decoder_steps=4", "--set", "decoder_text_dim=384",
                       "--set", "film_rank=8", "--set", "alpha_end_peak=1", "--set", "log_every=1"]) == 0
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 4 and ck["config"]["model"]["codebook_size"] == 32      # the tiny model's config
    s0, s1 = torch.load(vq_run / "ckpt.pt", weights_only=False)["model"], ck["model"]
    assert all(torch.equal(s0[k], s1[k]) for k in s0 if not k.startswith("decoder."))
    film = [k for k in s1 if k.startswith("decoder.film.out.")]
    assert film and any(s1[k].abs().sum() > 0 for k in film)                      # learnt from zero
    assert all(m["end_peak"] >= 0 for m in loop.read_jsonl(out / "metrics.jsonl") if m["split"] == "train")
    vq, _ = checkpoint.load_vq(out)
    assert vq.reads_sentence
    from attt2m.evaluation.ablation import vq_errors                                        # reads each clip's first caption

    err = vq_errors(out, data, "val")
    assert err["frames"] > 0 and 0 < err["rec"] < 10
    with pytest.raises(ValueError, match="does not match this config"):
        cli.main(["vq", "--data", str(data), "--out", str(tmp_path / "bad"), "--init", str(vq_run),
                    "--set", "width=16"])


def test_decoder_only_init_keeps_the_init_normalisation_on_another_dataset(data, vq_run, tmp_path):
    """--init on a dataset with other Mean/Std: a decoder-only run (steps 0) normalises the motions as
    the init did (its codes stay the init's) and keeps that Mean/Std in its checkpoint; a run with joint
    steps is refused; the decoder-only run resumes (or is extended) on the other dataset with the
    normalisation of its own checkpoint, --init or not."""
    other = write_dataset(tmp_path / "other", seed=5)
    out = tmp_path / "dec"
    def decoder_only(decoder_steps):
        return ["vq", "--data", str(other), "--out", str(out), "--threads", "1", "--set", "steps=0",
                "--set", f"decoder_steps={decoder_steps}", "--set", "decoder_text_dim=384", "--set", "film_rank=8"]
    init_ck = torch.load(vq_run / "ckpt.pt", weights_only=False)
    assert not np.allclose(read_mean_std(other)[0], init_ck["mean"])
    assert cli.main([*decoder_only(2), "--init", str(vq_run)]) == 0
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 2 and np.array_equal(ck["mean"], init_ck["mean"]) and np.array_equal(ck["std"], init_ck["std"])
    with pytest.raises(ValueError, match="only a decoder-only run"):
        cli.main(["vq", "--data", str(other), "--out", str(tmp_path / "joint"), "--init", str(vq_run),
                  "--threads", "1", "--set", "steps=2"])
    assert cli.main(decoder_only(4)) == 0                     # resumed and extended, no --init
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 4 and np.array_equal(ck["mean"], init_ck["mean"])
    done = tmp_path / "done"                                   # a finished joint run trains nothing on it
    shutil.copytree(vq_run, done)
    assert cli.main(["vq", "--data", str(other), "--out", str(done), "--threads", "1"]) == 0
    assert torch.load(done / "ckpt.pt", weights_only=False)["step"] == 6
    with pytest.raises(ValueError, match="only a decoder-only run"):                  # but is not extended
        cli.main(["vq", "--data", str(other), "--out", str(done), "--threads", "1", "--set", "steps=8"])


def test_init_continues_a_generator_as_a_new_run(data, vq_run, tmp_path):
    """--init for the generator: a new run (step 0, fresh optimiser) from a trained one's weights and
    model config; the first step's weights differ from the source only by that step's update."""
    src = tmp_path / "gpt"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(src), "--preset", "tiny",
                       "--set", "d_model=16"]) == 0
    out = tmp_path / "gpt_more"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(out), "--init", str(src),
                       "--preset", "tiny", "--set", "steps=2", "--set", "seed=1"]) == 0
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 2 and ck["config"]["model"]["d_model"] == 16 and ck["config"]["seed"] == 1
    s0, s1 = torch.load(src / "ckpt.pt", weights_only=False)["model"], ck["model"]
    assert s0.keys() == s1.keys() and any(not torch.equal(s0[k], s1[k]) for k in s0)
    assert max(float((s0[k] - s1[k]).abs().max()) for k in s0) < 0.05           # two small steps, not a new model
    with pytest.raises(ValueError, match="not a GPT checkpoint"):
        cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(tmp_path / "bad"),
                    "--init", str(vq_run), "--preset", "tiny"])
    # a finished run (a recipe's restored stage) is not set up again: not even its VQ run is read
    before = (out / "ckpt.pt").read_bytes()
    assert cli.main(["gpt", "--data", str(data), "--vq", str(tmp_path / "no_such_vq"), "--out", str(out)]) == 0
    assert (out / "ckpt.pt").read_bytes() == before


def test_cond_drop_trains_the_empty_caption(data, vq_run, tmp_path):
    """cond_drop: each caption is replaced by the empty condition (zero features) with that
    probability. At 1 the text projections get no gradient (zero inputs): only the tiny weight decay
    moves their weights; at 0 they learn."""
    def run(p, name):
        out = tmp_path / name
        assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(out), "--preset", "tiny",
                           "--set", "d_model=16", "--set", f"cond_drop={p}"]) == 0
        return torch.load(out / "ckpt.pt", weights_only=False)

    from dataclasses import replace

    from attt2m.models.gla import GLATransformer

    torch.manual_seed(0)                                   # the trainer's initial weights (seed 0)
    init = GLATransformer(replace(cli.preset("gpt", "tiny").model, d_model=16)).state_dict()
    for p, moved in ((1.0, False), (0.0, True)):
        ck = run(p, f"drop{p}")
        assert ck["config"]["cond_drop"] == p
        for k in ("sent_proj.weight", "word_proj.weight"):
            assert torch.allclose(ck["model"][k], init[k], rtol=1e-4, atol=0) != moved, (p, k)


def test_bad_override_and_missing_vq(data, tmp_path):
    with pytest.raises(ValueError, match="no_such_field"):
        cli.main(["vq", "--data", str(data), "--out", str(tmp_path / "x"), "--preset", "tiny", "--set", "no_such_field=1"])
    with pytest.raises(FileNotFoundError, match="VQ checkpoint"):
        cli.main(["gpt", "--data", str(data), "--out", str(tmp_path / "y"), "--preset", "tiny", "--vq", str(tmp_path)])


def test_data_fingerprint_follows_the_files(tmp_path):
    root = write_dataset(tmp_path / "d")
    a = loop.data_fingerprint(root, "train")
    assert loop.data_fingerprint(root, "train") == a
    f = root / "texts" / "000000.txt"
    f.write_text(f.read_text() + "a person bows#a/DET#0.0#0.0\n")
    assert loop.data_fingerprint(root, "train") != a


def test_kit_layout_trains_through_the_same_code(tmp_path):
    data = write_dataset(tmp_path / "kit", D=251)
    out = tmp_path / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--set", "skeleton=kit",
                       "--set", "steps=2"]) == 0
    vq, meta = checkpoint.load_vq(out)
    assert vq.feature_dim == 251 and vq.spatial.n_tokens == 22 and meta["mean"].shape == (251,)
    with pytest.raises(ValueError, match="Mean.npy has shape"):
        cli.main(["vq", "--data", str(data), "--out", str(tmp_path / "vq2"), "--preset", "tiny"])


def _trainer(data, vq_run, out, init, **fields):
    """A gpt Trainer as `attt2m train gpt --init INIT --set k=v ...` builds it (before its first step)."""
    from argparse import Namespace

    from attt2m.models.config import TrainGPTConfig, from_dict

    cfg = from_dict(TrainGPTConfig, torch.load(Path(init) / "ckpt.pt", weights_only=False)["config"])
    for k, v in fields.items():
        setattr(cfg.model if hasattr(cfg.model, k) else cfg, k, v)
    args = Namespace(out=str(out), device="cpu", data=str(data), vq=str(vq_run), init=str(init))
    return cli.make_trainer("gpt", cfg, args)


@pytest.fixture(scope="module")
def guided_teacher(data, vq_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "gpt"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(out), "--preset", "tiny",
                       "--set", "d_model=16", "--set", "cond_drop=0.3"]) == 0
    return out


def test_distillation_loss_is_the_kl_from_the_guided_teacher(data, vq_run, guided_teacher, tmp_path):
    """teacher=RUN: the loss is KL(teacher's guided distribution || student). A student that is the
    teacher has KL 0 from its conditional distribution (guidance 1) and not from a guided one; the
    value equals the KL computed from the two rows by hand."""
    import torch.nn.functional as F

    from attt2m.models.gla import empty_condition

    for g in (1.0, 2.0):
        t = _trainer(data, vq_run, tmp_path / f"s{g}", guided_teacher, teacher=str(guided_teacher),
                     teacher_guidance=g, cond_drop=0.0)
        t.model.eval()
        batch = t.local_batch(t.train_data, loop.step_generator(0, 0))
        kl, m = t.loss(batch)
        assert set(m) == {"loss", "ce", "acc"}
        target, sent, words, mask = batch
        inp = target[:, :-1]
        with torch.no_grad():
            z_c = t.teacher(inp, sent, words, mask)
            z_u = t.teacher(inp, *empty_condition(sent, words), mask)
            z_s = t.model(inp, sent, words, mask)
        p = F.softmax(z_u + g * (z_c - z_u), -1)
        real = target != t.cfg.model.pad_id
        ref = (p * (p.log() - F.log_softmax(z_s, -1))).sum(-1)[real].mean()
        assert float(kl.detach()) == pytest.approx(float(ref), rel=1e-4, abs=1e-7)
        assert (float(kl.detach()) < 1e-6) == (g == 1.0), (g, m["loss"])


def test_a_teacher_that_reads_the_caption(data, vq_run, guided_teacher, tmp_path):
    """teacher_reads_caption at attribute_mask_share 1: the student reads every caption's
    attribute-free sentence, the teacher the caption's own (the batch's last tensor), and the loss is
    the KL between those two; without masking or a teacher it is refused."""
    import torch.nn.functional as F

    from attt2m.models.gla import empty_condition

    t = _trainer(data, vq_run, tmp_path / "s", guided_teacher, teacher=str(guided_teacher), teacher_guidance=2.0,
                 cond_drop=0.0, attribute_mask_share=1.0, teacher_reads_caption=True)
    t.model.eval()
    batch = t.local_batch(t.train_data, loop.step_generator(0, 0))
    target, sent, words, mask, caption_sent = batch
    assert not torch.equal(sent, caption_sent)                      # the student's sentences are not the captions'
    kl, _ = t.loss(batch)
    inp = target[:, :-1]
    with torch.no_grad():
        z_c = t.teacher(inp, caption_sent, words, mask)
        z_u = t.teacher(inp, *empty_condition(caption_sent, words), mask)
        z_s = t.model(inp, sent, words, mask)
    p = F.softmax(z_u + 2.0 * (z_c - z_u), -1)
    real = target != t.cfg.model.pad_id
    ref = (p * (p.log() - F.log_softmax(z_s, -1))).sum(-1)[real].mean()
    assert float(kl.detach()) == pytest.approx(float(ref), rel=1e-4, abs=1e-7)
    for fields in ({"attribute_mask_share": 0.0}, {"teacher": ""}):
        with pytest.raises(ValueError, match="teacher_reads_caption: needs a teacher and attribute_mask_share"):
            _trainer(data, vq_run, tmp_path / "bad", guided_teacher, **{"teacher": str(guided_teacher), "cond_drop": 0.0,
                     "attribute_mask_share": 1.0, "teacher_reads_caption": True, **fields})


def test_distillation_refuses_what_it_cannot_learn_from(data, vq_run, guided_teacher, tmp_path):
    with pytest.raises(ValueError, match="cond_drop must be 0"):
        _trainer(data, vq_run, tmp_path / "a", guided_teacher, teacher=str(guided_teacher), cond_drop=0.1)
    plain = tmp_path / "plain"
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(plain), "--preset", "tiny",
                       "--set", "d_model=16"]) == 0
    with pytest.raises(ValueError, match="teacher_guidance 1.5: .*without cond_drop"):
        _trainer(data, vq_run, tmp_path / "b", guided_teacher, teacher=str(plain), cond_drop=0.0)
    with pytest.raises(FileNotFoundError, match="GPT checkpoint"):
        _trainer(data, vq_run, tmp_path / "c", guided_teacher, teacher=str(tmp_path / "none"), cond_drop=0.0)


def test_init_global_layers_starts_a_shallower_generator(data, vq_run, guided_teacher, tmp_path):
    """--init RUN --set n_layer_global=1 --set init_global_layers=1: the new model's one Trans_global
    block is the source's block 1; every other tensor is the source's."""
    src = torch.load(guided_teacher / "ckpt.pt", weights_only=False)["model"]
    t = _trainer(data, vq_run, tmp_path / "s", guided_teacher, n_layer_global=1, init_global_layers="1")
    mine = t.model.state_dict()
    assert not any(k.startswith("blocks.1.") for k in mine)
    for k, v in mine.items():
        assert torch.equal(v, src[k.replace("blocks.0.", "blocks.1.")]), k
    for bad in ("0,1", "1,1", "2", "x"):
        with pytest.raises(ValueError, match="init_global_layers"):
            _trainer(data, vq_run, tmp_path / bad, guided_teacher, n_layer_global=1 if bad != "1,1" else 2,
                     init_global_layers=bad)
    with pytest.raises(ValueError, match="only with --init"):
        cli.main(["gpt", "--data", str(data), "--vq", str(vq_run), "--out", str(tmp_path / "noinit"),
                    "--preset", "tiny", "--set", "init_global_layers=0"])


def _vq_trainer(data, vq_run, out, **fields):
    """A vq Trainer as `attt2m train vq --init VQ_RUN --set k=v ...` builds it (before its first step)."""
    from argparse import Namespace

    from attt2m.models.config import TrainVQConfig, from_dict

    cfg = from_dict(TrainVQConfig, torch.load(Path(vq_run) / "ckpt.pt", weights_only=False)["config"])
    for k, v in fields.items():
        setattr(cfg.model if hasattr(cfg.model, k) else cfg, k, v)
    return cli.make_trainer("vq", cfg, Namespace(out=str(out), device="cpu", data=str(data), init=str(vq_run)))


def test_decoder_steps_on_a_generators_codes(data, vq_run, guided_teacher, tmp_path):
    """generator=RUN: in the decoder-only steps a share of the windows is decoded from codes the
    generator samples given the clip's true earlier codes and the window's caption. At a near-zero
    temperature those are the generator's argmax at exactly the window's positions (computed here
    from the clip's own codes); share 0 replaces nothing; the decoder trains on them; a decoder that
    does not read the caption, or no decoder-only steps, is refused."""
    fields = dict(steps=0, decoder_steps=2, decoder_text_dim=384, film_rank=8, generator=str(guided_teacher),
                  generator_temperature=1e-4, log_every=1)
    t = _vq_trainer(data, vq_run, tmp_path / "g", generator_share=1.0, **fields)
    t.model.freeze_codes()
    x, sent, where = t.local_batch(t.train_data, loop.step_generator(0, 0))
    M = x.shape[1] // t.model.frames_per_code
    codes = t.generated_codes(where, M)
    assert codes.shape == (len(x), M) and t.model.training
    g, K = t.generator, t.generator.cfg.codebook_size
    checked = 0
    for b, k0, true, w, sv in generated_windows(t, where, codes, M):
        with torch.no_grad():
            z = g(true[None, :k0 + M - 1], sv, w, torch.ones(1, w.shape[1]))
        assert torch.equal(codes[b], z[0, k0:k0 + M, :K].argmax(-1)), (b, k0)
        checked += 1
    assert checked >= 2
    with torch.no_grad():                                     # -1 everywhere = the encoder's own codes
        t.model.eval()
        a, _ = t.model(x, sentence=sent)
        b_, _ = t.model(x, sentence=sent, codes=torch.full((len(x), M), -1))
        assert torch.equal(a, b_)
    t0 = _vq_trainer(data, vq_run, tmp_path / "g0", generator_share=0.0, **fields)
    t0.model.freeze_codes()
    assert (t0.generated_codes(where, M) == -1).all()
    out = tmp_path / "run"
    sets = [x for k, v in {**fields, "generator_temperature": 0.7}.items() for x in ("--set", f"{k}={v}")]
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--init", str(vq_run), "--threads", "1", *sets]) == 0
    assert torch.load(out / "ckpt.pt", weights_only=False)["step"] == 2
    for bad in (dict(decoder_text_dim=0), dict(decoder_steps=0)):
        with pytest.raises(ValueError, match="generator .*both must be > 0"):
            _vq_trainer(data, vq_run, tmp_path / "bad", **{**fields, **bad})
    assert (out / "clip_codes.pt").exists()                   # a resumed run reads the clip codes back
    t2 = _vq_trainer(data, vq_run, out, generator_share=1.0, **fields)
    t2.model.freeze_codes()
    assert all(all(np.array_equal(p, q) for p, q in zip(a, b)) for a, b in zip(t2.frozen_codes(), t.frozen_codes()))
