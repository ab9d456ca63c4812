"""attt2m.runtime.onnx_backend: the shipped-files path of `attt2m generate` (no torch), on a random-init
tiny export written in tmp_path."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
PROMPTS = ["a person walks forward", "a person waves with the left hand", "jump",
           "the man sits down on a chair and stands up again", "dance, spin, bow!"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from attt2m.export.run import export
    from attt2m.export.random_init import write_random_checkpoints

    from train_helpers import write_dataset

    d = tmp_path_factory.mktemp("backend")
    vq, gpt = write_random_checkpoints(d / "runs", "tiny", seed=1)
    export(vq, gpt, d / "models", training_data="random init (test)", vocabulary_from=write_dataset(d / "data"))
    return d / "models", vq, gpt


def test_backend_does_not_import_torch(exported):
    out = exported[0]
    code = (
        "import json, sys\n"
        "from attt2m.runtime.onnx_backend import OnnxBackend\n"
        f"g = OnnxBackend({str(out)!r}).generate('a person walks forward', seed=5)\n"
        "print(json.dumps({'codes': g.codes, 'frames': len(g.features),\n"
        "                  'torch': 'torch' in sys.modules, 'transformers': 'transformers' in sys.modules}))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["torch"] is False and res["transformers"] is False
    assert res["frames"] == 4 * len(res["codes"]) and len(res["codes"]) >= 1


def test_same_tokens_and_features_as_the_torch_checkpoint(exported):
    import torch

    from attt2m.models.gla import TorchStepper
    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.models.sample import sample_tokens
    from attt2m.training.checkpoint import load_gpt, load_vq

    out, vq_dir, gpt_dir = exported
    b = OnnxBackend(out)
    gpt, _ = load_gpt(gpt_dir)
    vq, meta = load_vq(vq_dir)
    for prompt, seed in [("a person walks forward", 0), ("a person waves", 1), ("jump twice", 99),
                         ("the man sits down", 2 ** 31), ("run!", 7)]:
        g = b.generate(prompt, seed)
        ref = sample_tokens(TorchStepper(gpt, g.text.words, g.text.sentence), seed=seed, end_id=gpt.cfg.end_id,
                            max_codes=gpt.cfg.max_codes, min_codes=b.sampling["min_codes"],
                            temperature=b.sampling["temperature"])  # the manifest's defaults
        assert g.codes == ref, prompt
        with torch.no_grad():
            x = vq.decode(torch.tensor([ref]))[0].numpy() * meta["std"] + meta["mean"]
        np.testing.assert_allclose(g.features, x, atol=1e-4, rtol=0)


def test_a_prefix_prefilled_in_one_run_samples_what_its_steps_and_torch_sample(exported):
    """generator_prefill.onnx runs a continued segment's prefix (codes + end) at once: the same new
    codes and attention rows as the prefix stepped through generator_step.onnx, and as the torch
    checkpoint's prefill (TorchStepper.prefill)."""
    from attt2m.models.gla import TorchStepper
    from attt2m.models.sample import sample_tokens
    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.training.checkpoint import load_gpt

    out, _, gpt_dir = exported
    b = OnnxBackend(out)
    gpt, _ = load_gpt(gpt_dir)
    assert "generator_prefill" in b.sessions
    for prompt, seed, prefix in [("a person waves", 1, [3, 7, 1, 12]), ("jump twice", 99, [5, 5, 5, 5, 5, 5, 2]),
                                 ("run!", 7, [0])]:
        prefix = prefix + [b.end_id]
        text = b.text(prompt)
        codes, att = b.sample(text, seed, prefix=prefix)
        prefill = b.sessions.pop("generator_prefill")
        try:
            stepped, att_stepped = b.sample(text, seed, prefix=prefix)
        finally:
            b.sessions["generator_prefill"] = prefill
        assert codes == stepped and att.shape == att_stepped.shape, prompt
        np.testing.assert_allclose(att, att_stepped, atol=1e-5)
        step = TorchStepper(gpt, text.words, text.sentence)
        ref = sample_tokens(step, seed=seed, end_id=gpt.cfg.end_id, max_codes=gpt.cfg.max_codes - len(prefix),
                            min_codes=b.sampling["min_codes"], temperature=b.sampling["temperature"], prefix=prefix,
                            prefill=step.prefill)
        assert codes == ref, prompt


def test_text_features_agree_with_the_torch_text_encoder(exported):
    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.data.text import TextEncoder

    b = OnnxBackend(exported[0])
    prompts = ["a person walks forward", "someone does a cartwheel -- then bows; 3 times!"]
    words, sentence = TextEncoder().encode(prompts)
    for p, w, s in zip(prompts, words, sentence):
        t = b.text(p)
        assert t.words.shape == w.shape
        cos = (t.words * w).sum(-1) / np.linalg.norm(t.words, axis=-1) / np.linalg.norm(w, axis=-1)
        assert cos.min() >= 0.999
        assert float(t.sentence @ s) >= 0.999


def tampered(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_a_changed_file_is_named(exported, tmp_path):
    from attt2m.runtime.onnx_backend import ManifestError, OnnxBackend

    d = tampered(exported[0], tmp_path / "m")
    p = d / "generator_step.onnx"
    data = bytearray(p.read_bytes())
    data[-1] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(ManifestError, match=r"generator_step\.onnx: sha256 [0-9a-f]{64} does not match manifest files\.generator_step"):
        OnnxBackend(d)


def test_missing_or_truncated_files_are_named(exported, tmp_path):
    from attt2m.runtime.onnx_backend import ManifestError, OnnxBackend

    d = tampered(exported[0], tmp_path / "m")
    (d / "vq_decoder.onnx").write_bytes((d / "vq_decoder.onnx").read_bytes()[:100])
    with pytest.raises(ManifestError, match=r"vq_decoder\.onnx: 100 bytes, manifest files\.vq_decoder says"):
        OnnxBackend(d)
    shutil.copy(exported[0] / "vq_decoder.onnx", d / "vq_decoder.onnx")
    (d / "tokenizer.json").unlink()
    with pytest.raises(ManifestError, match=r"tokenizer\.json: missing \(manifest files\.tokenizer\)"):
        OnnxBackend(d)


def test_bad_manifests(exported, tmp_path):
    from attt2m.runtime.onnx_backend import ManifestError, OnnxBackend

    with pytest.raises(ManifestError, match="no manifest"):
        OnnxBackend(tmp_path)
    d = tampered(exported[0], tmp_path / "m")
    m = json.loads((d / "manifest.json").read_text())
    del m["generator"]["end_id"]
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match=r"manifest\.json: field generator\.end_id missing"):
        OnnxBackend(d)
    (d / "manifest.json").write_text("{")
    with pytest.raises(ManifestError, match=r"manifest\.json: not JSON"):
        OnnxBackend(d)


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(version=1), r"manifest version 1, this attt2m reads version \d+ only"),
    (lambda m: m["sampling"].pop("temperature"), r"field sampling\.temperature missing"),
    (lambda m: m["generator"].update(n_head=4.5), r"field generator\.n_head must be of type integer, got 4\.5"),
    (lambda m: m["skeleton"].update(fps="20"), r'field skeleton\.fps must be of type number, got "20"'),
    (lambda m: m["files"]["vq_decoder"].pop("sha256"), r"field files\.vq_decoder\.sha256 missing"),
])
def test_a_manifest_of_another_version_or_shape_is_refused(exported, tmp_path, edit, message):
    """attt2m.manifest validates against manifest.schema.json before any file is opened."""
    from attt2m.runtime.onnx_backend import ManifestError, OnnxBackend

    d = tampered(exported[0], tmp_path / "m")
    m = json.loads((d / "manifest.json").read_text())
    edit(m)
    (d / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match=r"manifest\.json: " + message):
        OnnxBackend(d, verify=False)


def test_decode_rejects_codes_outside_the_codebook(exported):
    from attt2m.runtime.onnx_backend import OnnxBackend

    b = OnnxBackend(exported[0])
    assert b.decode([]).shape == (0, 263)
    with pytest.raises(ValueError, match=r"codes must lie in \[0, 32\), got min 0 max 32"):
        b.decode([0, 32])


def test_empty_prompt_is_refused(exported):
    from attt2m.runtime.onnx_backend import OnnxBackend

    b = OnnxBackend(exported[0])
    for prompt in ("", "   \n"):
        with pytest.raises(ValueError, match="has no word pieces"):
            b.text(prompt)
    assert b.text("🙂").pieces == ["[UNK]"]


def test_default_models_dir_is_public_models():
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS

    assert DEFAULT_MODELS == REPO / "public" / "models"


def test_the_exporter_is_part_of_the_installed_package(tmp_path):
    """`attt2m export` and `python -m attt2m.export` run from any folder: no sys.path or PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    via_cli = ("import sys, attt2m.export.run as m; print(m.__file__, file=sys.stderr); "
               "from attt2m.cli import main; sys.exit(main(['export', '--help']))")
    for cmd in (["-c", via_cli], ["-m", "attt2m.export", "--help"]):
        r = subprocess.run([sys.executable, *cmd], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
        assert r.returncode == 0, r.stderr
        assert "--gpt" in r.stdout and "--eval" in r.stdout
        if cmd[0] == "-c":    # the module is the installed package's, not a copy on a path
            assert Path(r.stderr.strip().splitlines()[-1]).is_relative_to(REPO / "python" / "attt2m"), r.stderr


def test_generate_cli_default_backend_is_onnx_without_torch(exported, tmp_path):
    """`attt2m generate` with no checkpoint runs this backend and imports no torch."""
    out = tmp_path / "m.json"
    code = (
        "import json, sys\n"
        "from attt2m.runtime.generate import main\n"
        f"rc = main(['a person walks forward', '--seed', '3', '--models', {str(exported[0])!r}, '--out', {str(out)!r}])\n"
        "print(json.dumps({'rc': rc, 'torch': 'torch' in sys.modules}))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res == {"rc": 0, "torch": False}
    m = json.loads(out.read_text())
    assert m["backend"] == "onnx" and m["frames"] == 4 * len(m["tokens"])


def test_same_tokens_as_attt2m_generate_torch_backend(exported):
    """generate's own torch backend (TorchBackend) and this one agree token for token, end to end:
    the torch path encodes text with MiniLM's weights rounded as in the int8 graph (attt2m.models.quant),
    so both see the same text features (within ~1e-6), and the generators agree given those."""
    from attt2m.runtime.generate import TorchBackend
    from attt2m.runtime.onnx_backend import OnnxBackend

    out, vq_dir, gpt_dir = exported
    t, o = TorchBackend(gpt_dir, vq_dir), OnnxBackend(out)
    for i, prompt in enumerate(PROMPTS):
        tt, ot = t.text(prompt), o.text(prompt)
        assert tt.ids == ot.ids and tt.pieces == ot.pieces
        np.testing.assert_allclose(tt.words, ot.words, atol=1e-4, rtol=0)
        np.testing.assert_allclose(tt.sentence, ot.sentence, atol=1e-5, rtol=0)
        codes, att = o.sample(ot, i)
        ref, ref_att = t.sample(tt, i)                     # each path with its own text features
        assert codes == ref, prompt
        np.testing.assert_allclose(att, ref_att, atol=1e-4, rtol=0)
        np.testing.assert_allclose(o.decode(codes), t.decode(ref), atol=1e-4, rtol=0)


def test_fp16_export_of_rounded_checkpoints_gives_the_checkpoints_tokens(tmp_path):
    """The shipped recipe: round the checkpoints to fp16 (attt2m.export.round_fp16), export with
    --graph-weights fp16: then `attt2m generate --checkpoint` and the shipped files are one model."""
    from attt2m.export.run import export
    from attt2m.export.random_init import write_random_checkpoints
    from attt2m.export.round_fp16 import round_checkpoint

    from attt2m.runtime.generate import TorchBackend
    from attt2m.runtime.onnx_backend import OnnxBackend

    # with a decoder that reads the caption, as the shipped one does
    vq, gpt = write_random_checkpoints(tmp_path / "runs", "tiny", seed=3, decoder_text_dim=384)
    assert round_checkpoint(vq) > 0 and round_checkpoint(gpt) > 0
    assert round_checkpoint(gpt) == 0                      # idempotent: already fp16 values
    export(vq, gpt, tmp_path / "models", training_data="random init (test)", graph_weights="fp16")
    t, o = TorchBackend(gpt, vq), OnnxBackend(tmp_path / "models")
    assert o.reads_sentence and t.vq.reads_sentence
    for i, prompt in enumerate(PROMPTS):
        ot, tt = o.text(prompt), t.text(prompt)
        codes, _ = o.sample(ot, 100 + i)
        ref, _ = t.sample(tt, 100 + i)
        assert codes == ref, prompt
        np.testing.assert_allclose(o.decode(codes, ot.sentence), t.decode(ref, tt.sentence), atol=1e-4, rtol=0)


def test_shipped_models_verify_and_reproduce_their_golden_file():
    """public/models as committed: every sha256 matches and golden.json replays (first 3 cases)."""
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS, OnnxBackend

    if not (DEFAULT_MODELS / "manifest.json").is_file():
        pytest.skip(f"no exported model in {DEFAULT_MODELS} (run the export, docs/export.md)")
    b = OnnxBackend()
    golden = json.loads((DEFAULT_MODELS / "golden.json").read_text())
    assert golden["model_version"] == b.manifest["model_version"]
    for case in golden["cases"][:3] + golden["cases"][-1:]:       # the last one unguided
        g = b.generate(case["text"], case["seed"], guidance=case["guidance"])
        assert g.codes == case["tokens"], case["text"]
        assert len(g.features) == case["frames"]
    from attt2m.runtime.generate import Segment, sample_timeline

    for t in golden["timelines"]:                                  # `attt2m generate --then` replays them
        r = sample_timeline(b, [Segment(s["text"], s["seconds"]) for s in t["segments"]], t["seed"])
        assert [list(map(int, p["codes"])) for p in r["plan"]] == [s["tokens"] for s in t["segments"]]


def test_bench_times_the_torch_row_only_when_the_runs_exist(exported, tmp_path, capsys):
    """bench/py_bench.py (`npm run bench`'s Python side): without training runs under --ckpt (a fresh
    clone) the PyTorch row is skipped with the reason and onnxruntime is timed; with them, both."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("py_bench", REPO / "bench" / "py_bench.py")
    py_bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(py_bench)
    models, vq, gpt = exported
    assert vq.parent == gpt.parent and {vq.name, gpt.name} == {"vq", "gpt"}
    codes = json.loads((models / "manifest.json").read_text())["generator"]["max_codes"]   # min = max: a fixed length
    args = ["--models", str(models), "--codes", str(codes), "--prompts-json", '["a person walks", "a person jumps"]',
            "--warmup", "0"]
    assert py_bench.main(args + ["--ckpt", str(tmp_path / "no_runs")]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out.strip().splitlines()[-1])
    assert set(out["torch"]) == {"skipped"} and "gpt/ckpt.pt" in out["torch"]["skipped"]
    assert "PyTorch row skipped" in cap.err
    assert out["onnxruntime"]["total_ms"]["p50"] > 0
    assert py_bench.main(args + ["--ckpt", str(vq.parent)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "skipped" not in out["torch"] and out["torch"]["total_ms"]["p50"] > 0


def test_generate_names_the_words_the_model_was_not_trained_on(exported, tmp_path, capsys):
    """The export writes the training captions' word forms (text.vocabulary); `attt2m generate` says
    on stderr which words of a prompt are not among them, and nothing when all are."""
    from attt2m.data.vocabulary import training_vocabulary
    from attt2m.runtime.generate import main

    manifest = json.loads((exported[0] / "manifest.json").read_text())
    vocab = manifest["text"]["vocabulary"]
    assert vocab == training_vocabulary(exported[0].parent / "data") and "person" in vocab
    out = str(tmp_path / "m.json")
    assert main(["a person juggles", "--models", str(exported[0]), "--out", out]) == 0
    assert "attt2m generate: note: the model has not seen 'juggles'; it will guess" in capsys.readouterr().err
    known = " ".join(vocab[:3])
    assert main([known, "--models", str(exported[0]), "--out", out]) == 0
    assert "note:" not in capsys.readouterr().err
