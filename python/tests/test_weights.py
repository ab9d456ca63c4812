"""attt2m.training.weights: a run's weights packed for the repository (fp16, no optimizer state) and
restored as a run that evaluation, export and the next training stage start from."""
from __future__ import annotations

import json

import pytest
import torch

from attt2m.cli import main as attt2m
from attt2m.export.round_fp16 import round_checkpoint
from attt2m.training import checkpoint, cli, loop
from attt2m.training import weights as W
from train_helpers import write_dataset

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def vq_run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(out), "--preset", "tiny", "--threads", "1",
                     "--set", "steps=4", "--set", "decoder_steps=0"]) == 0
    return out


def test_fp16_rounded_weights_come_back_bit_for_bit(vq_run, tmp_path):
    run = tmp_path / "rounded"
    run.mkdir()
    (run / checkpoint.CKPT).write_bytes((vq_run / checkpoint.CKPT).read_bytes())
    round_checkpoint(run)
    s = W.pack(run, tmp_path / "w" / "vq.pt")
    assert s["exact"] and s["halved"] > 0
    packed = torch.load(tmp_path / "w" / "vq.pt", weights_only=False)
    assert "optimizer" not in packed and "rng" not in packed
    W.restore(tmp_path / "w" / "vq.pt", tmp_path / "back")
    a = torch.load(run / checkpoint.CKPT, weights_only=False)
    b = torch.load(tmp_path / "back" / checkpoint.CKPT, weights_only=False)
    assert a["model"].keys() == b["model"].keys()
    for k, v in a["model"].items():
        assert v.dtype == b["model"][k].dtype and torch.equal(v, b["model"][k]), k
    assert b["step"] == a["step"] and b["config"] == a["config"]
    assert (b["mean"] == a["mean"]).all() and (b["std"] == a["std"]).all()


def test_unrounded_weights_are_packed_rounded_and_say_so(vq_run, tmp_path):
    s = W.pack(vq_run, tmp_path / "vq.pt")
    assert not s["exact"]
    assert torch.load(tmp_path / "vq.pt", weights_only=False)["fp16_exact"] is False


def test_training_starts_from_restored_weights(data, vq_run, tmp_path):
    """The next stage reads a restored VQ run; a restored run whose steps are done trains nothing;
    extended, it goes on from its step with a fresh optimizer."""
    W.pack(vq_run, tmp_path / "vq.pt")
    W.restore(tmp_path / "vq.pt", tmp_path / "vq")
    assert cli.main(["gpt", "--data", str(data), "--vq", str(tmp_path / "vq"), "--out", str(tmp_path / "gpt"),
                     "--preset", "tiny", "--threads", "1", "--set", "steps=2"]) == 0
    assert checkpoint.read_checkpoint(tmp_path / "gpt" / checkpoint.CKPT)["step"] == 2
    before = (tmp_path / "vq" / checkpoint.CKPT).read_bytes()
    common = ["vq", "--data", str(data), "--out", str(tmp_path / "vq"), "--preset", "tiny", "--threads", "1",
              "--set", "decoder_steps=0"]
    assert cli.main(common + ["--set", "steps=4"]) == 0
    assert (tmp_path / "vq" / checkpoint.CKPT).read_bytes() == before            # done: nothing trained
    assert cli.main(common + ["--set", "steps=6"]) == 0
    ck = checkpoint.read_checkpoint(tmp_path / "vq" / checkpoint.CKPT)
    assert ck["step"] == 6 and "optimizer" in ck
    steps = [m["step"] for m in loop.read_jsonl(tmp_path / "vq" / "metrics.jsonl") if m["split"] == "train"]
    assert steps and min(steps) > 4


def test_cli_and_bad_input(vq_run, tmp_path, capsys):
    f = tmp_path / "w.pt"
    assert attt2m(["weights", "pack", str(vq_run), str(f)]) == 0
    assert "MB" in capsys.readouterr().out
    assert attt2m(["weights", "restore", str(tmp_path / "none.pt"), str(tmp_path / "r"), "--missing-ok"]) == 0
    assert not (tmp_path / "r").exists()
    assert attt2m(["weights", "restore", str(f), str(tmp_path / "r")]) == 0
    assert attt2m(["weights", "restore", str(f), str(tmp_path / "r")]) == 2          # never over a run
    assert "exists" in capsys.readouterr().err
    assert attt2m(["weights", "restore", str(vq_run / checkpoint.CKPT), str(tmp_path / "r2")]) == 2
    assert "not packed weights" in capsys.readouterr().err
    assert attt2m(["weights", "pack", str(tmp_path / "nothing"), str(f)]) == 2


def test_the_shipped_chains_vq_restores_from_the_repository_and_runs(tmp_path):
    """weights/shipped/vq.pt (recipes/shipped.toml's first stage, committed): exact fp16 weights that
    come back as a VQ run the next stage reads, with its 3 residual layers."""
    from pathlib import Path

    from attt2m.training.checkpoint import load_vq

    f = Path(__file__).resolve().parents[2] / "weights" / "shipped" / "vq.pt"
    if not f.is_file():
        pytest.skip(f"{f}: no packed weights in this checkout")
    packed = torch.load(f, weights_only=False)
    assert packed["format"] == W.FORMAT and packed["fp16_exact"] and "optimizer" not in packed
    W.restore(f, tmp_path / "vq")
    vq, meta = load_vq(tmp_path / "vq")
    assert meta["config"]["model"]["residual_layers"] == 3 and len(vq.residual_quantizers) == 3
    x = torch.randn(1, 32, vq.feature_dim)
    with torch.no_grad():
        codes = vq.encode_residual(x)
        assert codes.shape == (1, 8, 4)
        assert vq.decode(codes).shape == (1, 32, vq.feature_dim)


def test_like_leaves_out_what_another_packed_file_holds(vq_run, tmp_path):
    """pack --like OTHER: the tensors OTHER holds with the same values are left out (a decoder trained
    on a frozen encoder keeps only its decoder) and come back from OTHER on restore, bit for bit; a
    changed or missing OTHER, or one outside FILE's folder, is named."""
    base, film = tmp_path / "base", tmp_path / "film"
    for r in (base, film):
        r.mkdir()
        (r / checkpoint.CKPT).write_bytes((vq_run / checkpoint.CKPT).read_bytes())
        round_checkpoint(r)
    ck = torch.load(film / checkpoint.CKPT, weights_only=False)
    changed = [k for k in ck["model"] if k.startswith("decoder.") and ck["model"][k].is_floating_point()]
    for k in changed:                                     # "train" the decoder alone
        ck["model"][k] = (ck["model"][k] + 1).half().float()
    torch.save(ck, film / checkpoint.CKPT)
    w = tmp_path / "w"
    W.pack(base, w / "vq.pt")
    s = W.pack(film, w / "vq_film.pt", like=w / "vq.pt")
    alone = W.pack(film, tmp_path / "alone.pt")
    assert s["shared"] == len(ck["model"]) - len(changed) and s["bytes"] < alone["bytes"] / 2
    assert s["tensors"] == alone["tensors"] and s["exact"]
    W.restore(w / "vq_film.pt", tmp_path / "back")
    b = torch.load(tmp_path / "back" / checkpoint.CKPT, weights_only=False)["model"]
    assert b.keys() == ck["model"].keys() and all(torch.equal(b[k], v) for k, v in ck["model"].items())
    with pytest.raises(ValueError, match="must be in the folder of"):
        W.pack(film, tmp_path / "elsewhere.pt", like=w / "vq.pt")
    W.pack(film, w / "vq.pt")                             # OTHER changes after the pack
    with pytest.raises(ValueError, match=r"vq.pt has changed since it was packed against it"):
        W.restore(w / "vq_film.pt", tmp_path / "back2")
    (w / "vq.pt").unlink()
    with pytest.raises(FileNotFoundError, match=r"its shared tensors are in .*vq.pt, which is missing"):
        W.restore(w / "vq_film.pt", tmp_path / "back3")


def test_the_shipped_chains_vq_film_restores_with_the_vqs_encoder(tmp_path):
    """weights/shipped/vq_film.pt holds the caption-reading decoder; its encoder and codebooks are vq.pt's."""
    from pathlib import Path

    from attt2m.training.checkpoint import load_vq

    d = Path(__file__).resolve().parents[2] / "weights" / "shipped"
    if not (d / "vq_film.pt").is_file():
        pytest.skip(f"{d}: no vq_film.pt in this checkout")
    W.restore(d / "vq_film.pt", tmp_path / "vq_film")
    W.restore(d / "vq.pt", tmp_path / "vq")
    film, _ = load_vq(tmp_path / "vq_film")
    vq, _ = load_vq(tmp_path / "vq")
    assert film.reads_sentence and not vq.reads_sentence
    x = torch.randn(1, 32, vq.feature_dim)
    with torch.no_grad():
        assert torch.equal(film.encode_residual(x), vq.encode_residual(x))


def test_the_shipped_model_rebuilds_from_the_repository_bit_for_bit(tmp_path):
    """public/models is rebuilt from weights/shipped/ alone: the runs recipes/shipped.toml's export
    reads, restored from their packed files, export to the same graphs (the same content-addressed
    model_version and sha256 per file, the prepared graphs' weights files too) on any host; the VQ
    encoder and codebooks come from vq.pt."""
    from pathlib import Path

    from attt2m.training import recipe as R

    repo = Path(__file__).resolve().parents[2]
    shipped = json.loads((repo / "public" / "models" / "manifest.json").read_text())
    rec = R.load_recipe(repo / "recipes" / "shipped.toml")
    values = R.Values(data="D", run=str(tmp_path / "runs"), threads="1", models=str(tmp_path / "models"),
                      temperature="0.7", weights=str(repo / "weights" / "shipped"), dry_run=True)
    argv = next(R.step_argv(s, values) for s in rec["step"] if s.get("name") == "export")[2:]
    for flag in ("--training-data", "--vocabulary"):              # the manifest's text, not the graphs: they need the corpus
        i = argv.index(flag)
        del argv[i:i + 2]
    for flag in ("--vq", "--gpt", "--residual"):
        run = Path(argv[argv.index(flag) + 1])
        W.restore(repo / "weights" / "shipped" / f"{run.name}.pt", run)
    assert attt2m(argv) == 0
    rebuilt = json.loads((tmp_path / "models" / "manifest.json").read_text())
    assert rebuilt["model_version"] == shipped["model_version"]
    for k in ("text_encoder", "word_kv", "generator_step", "generator_prefill", "residual_step", "vq_decoder", "tokenizer"):
        assert rebuilt["files"][k]["sha256"] == shipped["files"][k]["sha256"], k
        assert rebuilt["files"][k].get("weights") == shipped["files"][k].get("weights"), k    # prepared graphs' weights files
