"""`attt2m export --residual` (manifest version 10, docs/contract.md "Residual codes"): a random-init tiny
model with 2 residual layers exported end to end; the manifest's residual fields and their
validation; the export's refusals; OnnxBackend's residual codes against PyTorch's
`ResidualTransformer.sample`; the decoder at every depth; golden.json; `attt2m generate`'s JSON;
`python -m attt2m.manifest --upgrade` (versions 7, 8, 9 -> 10)."""
import copy
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import onnxruntime as ort
import pytest
import torch

from attt2m import manifest as manifest_mod
from attt2m.models.residual_sample import RESIDUAL_STREAM

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning:torch.onnx", "ignore::DeprecationWarning",
                                        "ignore::torch.jit.TracerWarning")
REPO = Path(__file__).resolve().parents[3]
INPUTS = ["codes", "layer", "sentence", "words", "word_mask", "code_mask"]


def random_residual(d: Path, **kw):
    from attt2m.export.random_init import write_random_checkpoints

    vq, gpt = write_random_checkpoints(d, "tiny", seed=2, decoder_text_dim=384, residual_layers=2,
                                       residual_codebook_size=16, residual_cond_drop=0.1, **kw)
    return vq, gpt, d / "residual"


@pytest.fixture(scope="module")
def rexp(tmp_path_factory):
    from attt2m.export.run import main

    d = tmp_path_factory.mktemp("residual_export")
    vq, gpt, res = random_residual(d / "runs")
    out = d / "models"
    assert main(["--gpt", str(gpt), "--residual", str(res), "--out", str(out), "--residual-guidance", "1.5",
                 "--training-data", "random init (test)"]) == 0
    return SimpleNamespace(out=out, vq=vq, gpt=gpt, res=res, manifest=json.loads((out / "manifest.json").read_text()))


@pytest.fixture(scope="module")
def backend(rexp):
    from attt2m.runtime.onnx_backend import OnnxBackend

    return OnnxBackend(rexp.out)


def test_the_manifest_names_the_residual_generator_and_its_graph(rexp):
    m = rexp.manifest
    assert m["version"] == manifest_mod.VERSION == 10
    assert m["residual"] == {"layers": 2, "codebook_size": 16, "d_model": 32, "n_layer": 2, "n_head": 2,
                             "word_attention": True, "inputs": INPUTS, "cond_drop": 0.1,
                             "sampling": {"rng": "mulberry32", "seed_xor": 2 ** 31, "temperature": 1.0, "top_k": 2,
                                          "guidance": 1.5}}          # top_k = ceil(0.1 x 16)
    assert m["decoder"] == {"inputs": ["codes", "sentence"], "reads_sentence": True, "code_layers": 3}
    assert m["files"]["residual_step"]["path"] == "residual_step.onnx"
    assert m["precision"]["residual_step"] == "fp32 weights, fp32 compute"
    graphs = ["text_encoder", "word_kv", "generator_step", "generator_prefill", "vq_decoder", "residual_step"]
    assert m["model_version"] == "attt2m-" + manifest_mod.hash_files([rexp.out / m["files"][k]["path"] for k in graphs])[:12]
    manifest_mod.verify_files(m, rexp.out)
    io = lambda k: [(i.name, i.type, len(i.shape)) for i in ort.InferenceSession(str(rexp.out / m["files"][k]["path"])).get_inputs()]
    assert io("residual_step") == [("codes", "tensor(int64)", 3), ("layer", "tensor(int64)", 1), ("sentence", "tensor(float)", 2),
                                   ("words", "tensor(float)", 3), ("word_mask", "tensor(float)", 2), ("code_mask", "tensor(float)", 2)]
    assert io("vq_decoder") == [("codes", "tensor(int64)", 3), ("sentence", "tensor(float)", 2)]   # [1, M, L]


def test_a_manifest_with_a_residual_generator_validates(rexp):
    import jsonschema

    assert list(jsonschema.Draft202012Validator(manifest_mod.SCHEMA).iter_errors(rexp.manifest)) == []
    assert manifest_mod.validate(copy.deepcopy(rexp.manifest)) == rexp.manifest
    fixture = REPO / "web" / "test" / "fixtures" / "residual"          # the web's fixture (make_residual_fixture.py)
    manifest_mod.validate(json.loads((fixture / "manifest.json").read_text()), str(fixture))


def _no_residual(m):
    m["residual"] = None
    m["decoder"]["code_layers"] = 1
    del m["files"]["residual_step"], m["precision"]["residual_step"]


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.pop("residual"), r"field residual missing"),
    (lambda m: m["decoder"].pop("code_layers"), r"field decoder\.code_layers missing"),
    (lambda m: m["decoder"].update(code_layers=2), r"field decoder\.code_layers = 2 must equal residual\.layers \+ 1 = 3"),
    (lambda m: m["decoder"].update(code_layers=0), r"field decoder\.code_layers = 0 must be >= 1"),
    (lambda m: m["residual"].update(layers=3), r"field decoder\.code_layers = 3 must equal residual\.layers \+ 1 = 4"),
    (lambda m: m["residual"].update(cond_drop=0.0), r"field residual\.sampling\.guidance = 1\.5 needs residual\.cond_drop > 0"),
    (lambda m: m["residual"].update(word_attention=False),
     r'field residual\.inputs is \["codes", .*, must be \["codes", "layer", "sentence", "code_mask"\] as residual\.word_attention is false'),
    (lambda m: m["residual"].update(inputs=INPUTS[:3] + INPUTS[5:]),
     r'field residual\.inputs is \["codes", "layer", "sentence", "code_mask"\], must be \["codes", "layer", "sentence", "words", "word_mask", "code_mask"\] as residual\.word_attention is true'),
    (lambda m: m["residual"]["sampling"].update(seed_xor=0), r"field residual\.sampling\.seed_xor is 0, must be 2147483648"),
    (lambda m: m["residual"]["sampling"].update(temperature=-1), r"field residual\.sampling\.temperature = -1 must be >= 0"),
    (lambda m: m["residual"]["sampling"].pop("top_k"), r"field residual\.sampling\.top_k missing"),
    (lambda m: m["residual"].update(extra=1), r"field residual\.extra is not part of manifest version 10"),
    (lambda m: m["files"].pop("residual_step"), r"field files\.residual_step missing \(residual is not null\)"),
    (lambda m: m["precision"].pop("residual_step"), r"field precision\.residual_step missing \(residual is not null\)"),
    (lambda m: m.update(residual=None), r"field decoder\.code_layers = 3 must be 1 without a residual generator"),
    (lambda m: (_no_residual(m), m["files"].update(residual_step={"path": "r.onnx", "bytes": 1, "sha256": "0" * 64})),
     r"field files\.residual_step is there, but residual is null"),
    (lambda m: (_no_residual(m), m["precision"].update(residual_step="fp32")), r"field precision\.residual_step is there, but residual is null"),
])
def test_validate_names_each_bad_residual_field(rexp, edit, message):
    m = copy.deepcopy(rexp.manifest)
    edit(m)
    with pytest.raises(manifest_mod.ManifestError, match=r"^where: " + message):
        manifest_mod.validate(m, "where")


def test_a_manifest_without_a_residual_generator_validates(rexp):
    m = copy.deepcopy(rexp.manifest)
    _no_residual(m)
    assert manifest_mod.validate(m) is m
    m["residual"] = copy.deepcopy(rexp.manifest["residual"])      # unguided needs no cond_drop
    m["residual"].update(cond_drop=0.0, sampling={**m["residual"]["sampling"], "guidance": 1.0})
    m["decoder"]["code_layers"] = 3
    m["files"]["residual_step"], m["precision"]["residual_step"] = rexp.manifest["files"]["residual_step"], "fp16"
    assert manifest_mod.validate(m) is m


# ------------------------------------------------------------------ the export's refusals
def _rewrite_residual(res: Path, **cfg):
    from attt2m.models.config import TrainResidualConfig, from_dict
    from attt2m.models.residual import ResidualTransformer

    ck = torch.load(res / "ckpt.pt", weights_only=False)
    ck["config"]["model"].update(cfg)
    ck["model"] = ResidualTransformer(from_dict(TrainResidualConfig, ck["config"]).model).state_dict()
    torch.save(ck, res / "ckpt.pt")


@pytest.mark.parametrize("change, kw, message", [
    (dict(residual_codebook_size=32), {}, r"residual_codebook_size 32 != 16 of the VQ-VAE"),
    (dict(residual_layers=3), {}, r"residual_layers 3 != 2 of the VQ-VAE"),
    (dict(codebook_size=16), {}, r"codebook_size 16 != 32 of the VQ-VAE"),
    (dict(max_codes=6), {}, r"max_codes 6 < the generator's 12"),
    ({}, dict(residual_guidance=2.0), r"--residual-guidance 2\.0: the residual generator .* trained without cond_drop"),
    ({}, dict(residual_top_k=-1), r"--residual-top-k -1 must be >= 0"),
])
def test_the_export_refuses_a_residual_generator_of_other_codes(tmp_path, change, kw, message):
    from attt2m.export.run import export

    vq, gpt, res = random_residual(tmp_path / "runs")
    if change:
        _rewrite_residual(res, **change)
    if "residual_guidance" in kw:
        ck = torch.load(res / "ckpt.pt", weights_only=False)
        ck["config"]["cond_drop"] = 0.0
        torch.save(ck, res / "ckpt.pt")
    with pytest.raises(ValueError, match=message):
        export(vq, gpt, tmp_path / "out", residual=res, **kw)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())    # refused before any file


def test_the_export_refuses_a_residual_generator_for_a_vq_without_residual_layers(tmp_path):
    from attt2m.export.random_init import write_random_checkpoints
    from attt2m.export.run import export

    _, _, res = random_residual(tmp_path / "r")
    vq, gpt = write_random_checkpoints(tmp_path / "plain", "tiny")
    with pytest.raises(ValueError, match=r"--residual .*: the VQ-VAE .* has no residual layers \(residual_layers 0\)"):
        export(vq, gpt, tmp_path / "out", residual=res)


# ------------------------------------------------------------------ the onnxruntime backend
def _torch_residual(rexp):
    from attt2m.training.checkpoint import load_residual

    return load_residual(rexp.res)[0]


@pytest.mark.parametrize("setting", [{}, dict(guidance=1.0), dict(temperature=0.0), dict(temperature=0.7, top_k=0)])
def test_backend_residual_codes_equal_pytorchs_sample(rexp, backend, setting):
    model = _torch_residual(rexp)
    s = {**{k: rexp.manifest["residual"]["sampling"][k] for k in ("temperature", "top_k", "guidance")}, **setting}
    seen = set()
    for prompt, seed in [("a person walks forward", 0), ("a person waves with the left hand", 1), ("jump", 7),
                         ("the man sits down", 2 ** 32 - 1)]:
        t = backend.text(prompt)
        codes, _ = backend.sample(t, seed)
        got = backend.residual_codes(t, codes, seed, **setting)
        ref = model.sample(torch.tensor([codes]), t.sentence[None], t.words[None], np.ones((1, len(t.words)), np.float32),
                           [seed], **s)[0]
        assert got.shape == (len(codes), 3) and got[:, 0].tolist() == codes
        assert got.tolist() == ref.tolist(), (prompt, seed, setting)
        seen.add(json.dumps(got[:, 1:].tolist()))
    assert len(seen) > 1


def test_generate_decodes_every_layer(rexp, backend):
    from attt2m.training.checkpoint import load_vq

    vq, meta = load_vq(rexp.vq)
    g = backend.generate("a person waves with the left hand", 3)
    assert g.residual_codes.shape == (len(g.codes), 3) and g.residual_codes[:, 0].tolist() == g.codes
    s = torch.from_numpy(g.text.sentence[None])
    codes = torch.from_numpy(g.residual_codes)[None]
    for L in (1, 2, 3):
        with torch.no_grad():
            ref = vq.decode(codes[..., :L], s)[0].numpy() * meta["std"] + meta["mean"]
        np.testing.assert_allclose(backend.decode(g.residual_codes[:, :L], g.text.sentence), ref, atol=1e-4, rtol=0)
    np.testing.assert_array_equal(g.features, backend.decode(g.residual_codes, g.text.sentence))
    np.testing.assert_array_equal(g.features, backend.features(g.text, g.codes, 3))          # what the diagnostics decode
    np.testing.assert_array_equal(backend.decode(g.codes, g.text.sentence), backend.decode(g.residual_codes[:, :1], g.text.sentence))
    assert np.abs(g.features - backend.decode(g.codes, g.text.sentence)).max() > 1e-2     # the residual layers count
    with pytest.raises(ValueError, match=r"layer 1's codes must lie in \[0, 16\)"):
        backend.decode(np.array([[0, 16, 0]]), g.text.sentence)
    with pytest.raises(ValueError, match=r"L in 1\.\.3"):
        backend.decode(np.zeros((2, 4), np.int64), g.text.sentence)



def test_residual_layers_exports_the_first_layers_alone(rexp, backend, tmp_path):
    """--residual-layers 1 of a model with 2: the generator runs pass 1 alone and its codes are the
    full model's layer 1 (the same stream); the decoder reads those two layers as the full one does."""
    from attt2m.export.run import export, main

    out = tmp_path / "one"
    assert main(["--gpt", str(rexp.gpt), "--residual", str(rexp.res), "--residual-layers", "1", "--out", str(out),
                 "--residual-guidance", "1.5"]) == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["residual"]["layers"] == 1 and m["decoder"]["code_layers"] == 2
    from attt2m.runtime.onnx_backend import OnnxBackend

    one = OnnxBackend(out)
    for prompt, seed in [("a person waves with the left hand", 3), ("jump", 7)]:
        g, g1 = backend.generate(prompt, seed), one.generate(prompt, seed)
        assert g1.codes == g.codes and g1.residual_codes.tolist() == g.residual_codes[:, :2].tolist()
        np.testing.assert_allclose(g1.features, backend.decode(g.residual_codes[:, :2], g.text.sentence), atol=1e-5, rtol=0)
    for n, message in [(0, r"--residual-layers 0: the VQ-VAE .* has residual layers 1\.\.2"),
                       (3, r"--residual-layers 3: the VQ-VAE .* has residual layers 1\.\.2")]:
        with pytest.raises(ValueError, match=message):
            export(rexp.vq, rexp.gpt, tmp_path / f"bad{n}", residual=rexp.res, residual_layers=n)
    with pytest.raises(ValueError, match=r"--residual-layers 1: only with --residual"):
        export(rexp.vq, rexp.gpt, tmp_path / "bad", residual_layers=1)


def test_first_layers_keep_the_passes_and_the_decoding_they_keep():
    """ResidualTransformer.first_layers(n): passes 1..n give the full model's logits; VQVAE.first_layers(n)
    decodes n + 1 layers as the full model does."""
    from attt2m.models.config import ResidualConfig, VQConfig
    from attt2m.models.residual import ResidualTransformer
    from attt2m.models.vqvae import VQVAE

    torch.manual_seed(0)
    res = ResidualTransformer(ResidualConfig(codebook_size=8, residual_codebook_size=6, residual_layers=3, d_model=32,
                                             n_head=2, n_layer=1, max_codes=10)).eval()
    one = res.first_layers(2)
    codes = torch.cat([torch.randint(0, 8, (2, 5, 1)), torch.randint(0, 6, (2, 5, 3))], -1)
    args = (torch.randn(2, 384), torch.randn(2, 4, 384), torch.ones(2, 4), torch.ones(2, 5))
    with torch.no_grad():
        for r in (1, 2):
            torch.testing.assert_close(one.forward_layer(torch.tensor([r]), codes[..., :3], *args),
                                       res.forward_layer(torch.tensor([r]), codes, *args), rtol=0, atol=1e-6)
    assert one.cfg.residual_layers == 2 and res.cfg.residual_layers == 3
    with pytest.raises(ValueError, match=r"first_layers\(4\): this residual generator writes layers 1\.\.3"):
        res.first_layers(4)
    vq = VQVAE(VQConfig(residual_layers=3, codebook_size=8, residual_codebook_size=6)).eval()
    vq1 = vq.first_layers(1)
    assert len(vq1.quantizers) == 2 and len(vq.quantizers) == 4 and vq1.cfg.residual_layers == 1
    c = torch.cat([torch.randint(0, 8, (1, 4, 1)), torch.randint(0, 6, (1, 4, 1))], -1)
    with torch.no_grad():
        torch.testing.assert_close(vq1.decode(c), vq.decode(c), rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"L in 1\.\.2|1 \+ 1 layers"):
        vq1.decode(torch.zeros(1, 4, 3, dtype=torch.long))

def test_golden_holds_every_layers_codes_and_their_joints(rexp, backend):
    from attt2m.motion.features import motion_joints
    from attt2m.motion.skeleton import T2M

    golden = json.loads((rexp.out / "golden.json").read_text())
    for c in golden["cases"]:
        g = backend.generate(c["text"], c["seed"], guidance=c["guidance"])
        assert c["tokens"] == g.codes and c["residual_codes"] == g.residual_codes.tolist()
        assert [row[0] for row in c["residual_codes"]] == c["tokens"]
        fr = c["joints_sample"]["frames"]
        np.testing.assert_allclose(np.array(c["joints_sample"]["values"]), motion_joints(g.features, T2M)[fr], atol=1e-5)
    c = golden["cases"][0]
    base = motion_joints(backend.decode(c["tokens"], backend.text(c["text"]).sentence), T2M)
    assert np.abs(np.array(c["joints_sample"]["values"]) - base[c["joints_sample"]["frames"]]).max() > 1e-3


def test_attt2m_generate_writes_the_residual_codes(rexp, tmp_path):
    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "attt2m.cli", "generate", "a person jumps", "--seed", "4", "--models",
                        str(rexp.out), "--out", str(out)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    j = json.loads(out.read_text())
    assert list(j)[:5] == ["text", "seed", "fps", "tokens", "residual_codes"]
    assert [row[0] for row in j["residual_codes"]] == j["tokens"] and len(j["residual_codes"][0]) == 3
    assert len(j["joints"]) == 4 * len(j["tokens"])


def test_the_torch_backend_runs_the_residual_passes_as_the_onnx_one(rexp, backend, tmp_path):
    """`attt2m generate --gpt G --residual R` (TorchBackend) draws the same codes of every layer as the
    exported model, decodes them alike and writes them in its JSON; --checkpoint picks RUN/residual."""
    from attt2m.runtime import generate as G

    t = G.TorchBackend(rexp.gpt, rexp.vq, residual=rexp.res)
    t.residual_sampling = dict(rexp.manifest["residual"]["sampling"])       # the export's guidance 1.5
    for prompt, seed in [("a person walks forward", 0), ("jump", 7)]:
        tt, ot = t.text(prompt), backend.text(prompt)
        codes, _ = backend.sample(ot, seed)
        assert t.sample(tt, seed)[0] == codes
        got = t.residual_codes(tt, codes, seed)
        assert got.tolist() == backend.residual_codes(ot, codes, seed).tolist() and got.shape == (len(codes), 3)
        np.testing.assert_allclose(t.decode(got, tt.sentence), backend.decode(got, ot.sentence), atol=1e-4, rtol=0)
    assert G.TorchBackend(rexp.gpt, rexp.vq).residual_codes(tt, codes, 0) is None        # no residual run: base codes
    run = tmp_path / "run"
    for k, src in {"gpt": rexp.gpt, "vq": rexp.vq, "residual": rexp.res}.items():
        shutil.copytree(src, run / k)
    out = tmp_path / "m.json"
    assert G.main(["a person jumps", "--seed", "4", "--checkpoint", str(run), "--out", str(out)]) == 0
    j = json.loads(out.read_text())
    assert [row[0] for row in j["residual_codes"]] == j["tokens"] and len(j["residual_codes"][0]) == 3
    with pytest.raises(ValueError, match=r"--residual is a torch run"):
        G.main(["a person jumps", "--residual", str(rexp.res), "--models", str(rexp.out), "--out", str(out)])


def test_a_timeline_decodes_each_segments_every_layer(rexp, backend, tmp_path):
    """A timeline on a residual model: segment k's layers are the residual passes over its own codes
    with its own seed (a prompt's residual codes), the decode reads the rows; torch and onnx agree;
    `attt2m generate --then` writes the rows whole and per segment."""
    from attt2m.models.sample import segment_seed
    from attt2m.runtime import generate as G

    segs = [G.Segment("a person walks forward", 1.2), G.Segment("jump", 0.8), G.Segment("a person waves", None)]
    r = G.sample_timeline(backend, segs, 5)
    t = G.TorchBackend(rexp.gpt, rexp.vq, residual=rexp.res)
    t.residual_sampling = dict(rexp.manifest["residual"]["sampling"])
    rt = G.sample_timeline(t, segs, 5)
    for k, (p, q) in enumerate(zip(r["plan"], rt["plan"])):
        assert p["residual_codes"][:, 0].tolist() == p["codes"] and p["residual_codes"].shape[1] == 3
        assert p["residual_codes"].tolist() == backend.residual_codes(backend.text(segs[k].text), p["codes"],
                                                                      segment_seed(5, k)).tolist()
        assert q["residual_codes"].tolist() == p["residual_codes"].tolist()
    np.testing.assert_allclose(rt["features"], r["features"], atol=1e-4, rtol=0)
    base, _ = G.decode_timeline(backend.decode, [p["codes"] for p in r["plan"]], [x.sentence for x in r["texts"]])
    assert base.shape == r["features"].shape and np.abs(base - r["features"]).max() > 1e-2
    out = tmp_path / "t.json"
    assert G.main(["a person walks forward", "--seconds", "1.2", "--then", "jump", "--seconds", "0.8", "--seed", "5",
                   "--models", str(rexp.out), "--out", str(out)]) == 0
    j = json.loads(out.read_text())
    assert [sg["residual_codes"] for sg in j["segments"]] == [p["residual_codes"].tolist() for p in r["plan"][:2]]
    assert j["residual_codes"] == [row for sg in j["segments"] for row in sg["residual_codes"]]


def test_the_torch_backend_refuses_a_residual_generator_of_other_codes(rexp, tmp_path):
    from attt2m.export.random_init import write_random_checkpoints
    from attt2m.runtime.generate import TorchBackend

    _, _ = write_random_checkpoints(tmp_path / "other", "tiny", seed=2, residual_layers=3, residual_codebook_size=16)
    with pytest.raises(ValueError, match=r"residual_layers 3 != 2 of the VQ-VAE"):
        TorchBackend(rexp.gpt, rexp.vq, residual=tmp_path / "other" / "residual")


def test_int8_graph_weights_store_the_generator_side_graphs_in_int8(rexp, tmp_path, monkeypatch):
    """--graph-weights int8: word_kv, generator_step and residual_step hold their large MatMul /
    Gather weights as int8, the decoder its Conv weights (the tiny model's reach the threshold once
    it is lowered), every other weight and the scales fp16; the export's parity check passes against
    PyTorch with the same values (round_weights_like), the files are smaller than fp16's, and the
    model samples."""
    import onnx

    from attt2m.export import quantize
    from attt2m.export.run import export
    from attt2m.runtime.onnx_backend import OnnxBackend

    monkeypatch.setattr(quantize, "INT8_MIN_ELEMENTS", 256)
    r16 = export(rexp.vq, rexp.gpt, tmp_path / "fp16", residual=rexp.res, graph_weights="fp16", residual_guidance=1.5)
    r8 = export(rexp.vq, rexp.gpt, tmp_path / "int8", residual=rexp.res, graph_weights="int8", residual_guidance=1.5)
    assert max(r8["parity_max_abs"].values()) < 1e-4
    m = json.loads((tmp_path / "int8" / "manifest.json").read_text())
    for key in ("word_kv", "generator_step", "residual_step", "vq_decoder"):
        g = onnx.load(str(tmp_path / "int8" / m["files"][key]["path"]))
        assert any(t.name.endswith("_int8") and t.data_type == onnx.TensorProto.INT8 for t in g.graph.initializer), key
        assert not any(t.data_type == onnx.TensorProto.FLOAT and len(t.dims) >= 2 for t in g.graph.initializer), key
        assert r8["files"][key] < r16["files"][key], key
        assert m["precision"][key] == ("int8 conv weights per output channel (fp16 scales), the rest fp16, fp32 compute"
                                       if key == "vq_decoder" else
                                       "int8 weights in blocks of 64 (fp16 scales), the rest fp16, fp32 compute")
    g = OnnxBackend(tmp_path / "int8").generate("a person waves with the left hand", 3)
    assert g.residual_codes.shape == (len(g.codes), 3)


def test_round_weights_like_names_a_weight_it_cannot_place():
    from attt2m.export.quantize import round_weights_like

    from attt2m.models.quant import quantize_blocks

    lin = torch.nn.Linear(64, 3)
    w = lin.weight.detach().numpy().T.copy()                          # (K 64, N 3): the graph's MatMul B
    round_weights_like(lin, {"g:w": ("MatMul", w)})                   # found: a Linear's weight transposed
    q, scale = quantize_blocks(w)
    np.testing.assert_array_equal(lin.weight.detach().numpy(),
                                  (q * scale.astype(np.float16).astype(np.float32)).reshape(w.shape).T)
    assert np.abs(lin.weight.detach().numpy() - w.T).max() > 0
    conv = torch.nn.Conv1d(8, 4, 3)
    c = conv.weight.detach().numpy().copy()
    round_weights_like(conv, {"d:c": ("Conv", c)})                    # a Conv weight as it is
    s = np.abs(c).max(axis=(1, 2), keepdims=True) / 127
    np.testing.assert_allclose(conv.weight.detach().numpy(), np.clip(np.rint(c / s), -127, 127) * s, rtol=2e-3)
    with pytest.raises(ValueError, match=r"match no parameter of Linear: \['g:other'\]"):
        round_weights_like(torch.nn.Linear(64, 3), {"g:other": ("MatMul", np.ones((64, 3), np.float32))})


def test_a_residual_generator_without_word_attention_exports_and_samples(tmp_path):
    from attt2m.export.run import export
    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.training.checkpoint import load_residual

    vq, gpt, res = random_residual(tmp_path / "runs", residual_word_attention=False)
    export(vq, gpt, tmp_path / "out", residual=res, graph_weights="fp16")
    b = OnnxBackend(tmp_path / "out")
    assert b.residual["inputs"] == ["codes", "layer", "sentence", "code_mask"] and b.residual["sampling"]["guidance"] == 1
    assert [i.name for i in b.sessions["residual_step"].get_inputs()] == b.residual["inputs"]
    model = load_residual(res)[0]
    from attt2m.export.quantize import round_weights_fp16

    round_weights_fp16(model)                                            # the graph's fp16 weights
    t = b.text("a person walks")
    codes, _ = b.sample(t, 9)
    ref = model.sample(torch.tensor([codes]), t.sentence[None], t.words[None], np.ones((1, len(t.words)), np.float32), [9],
                       top_k=2)[0]
    assert b.residual_codes(t, codes, 9).tolist() == ref.tolist()


def test_from_onnx_refuses_a_model_with_a_residual_generator(rexp, tmp_path):
    from attt2m.export.from_onnx import rebuild

    with pytest.raises(ValueError, match=r"a model with a residual generator .*from_onnx rebuilds models without one only"):
        rebuild(rexp.out, rexp.vq, tmp_path / "out")
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ versions 7, 8, 9 -> 10 (python -m attt2m.manifest --upgrade)
def _as_version7(m: dict) -> dict:
    old = {k: v for k, v in copy.deepcopy(m).items() if k != "residual"}
    old["version"] = 7
    del old["decoder"]["code_layers"]
    return old


def test_upgrade_turns_a_version_7_8_or_9_manifest_into_version_10(tmp_path):
    """A manifest without a residual generator, a prefill graph or prepared graphs (web/test/fixtures/guided's,
    written as version 8, upgraded; its text encoder's entry as exported): the same manifest as version 7,
    8 or 9 upgrades to it byte for byte."""
    fixture = REPO / "web" / "test" / "fixtures" / "guided"
    m = json.loads((fixture / "manifest.json").read_text())
    weights = m["files"]["text_encoder"].pop("weights")                 # public/models' prepared text encoder
    text = json.dumps(m, indent=1) + "\n"
    assert m["residual"] is None and m["decoder"]["code_layers"] == 1
    up = manifest_mod.upgrade(_as_version7(m))
    assert json.dumps(up, indent=1) + "\n" == text                       # the same bytes, keys in order
    assert json.dumps(manifest_mod.upgrade({**m, "version": 8}), indent=1) + "\n" == text
    assert json.dumps(manifest_mod.upgrade({**m, "version": 9}), indent=1) + "\n" == text
    assert manifest_mod.upgrade(m) is m                                  # already version 10
    with pytest.raises(manifest_mod.ManifestError, match=r"manifest version 6: --upgrade turns version 7, 8 or 9 into 10 only"):
        manifest_mod.upgrade({**_as_version7(m), "version": 6})
    with pytest.raises(manifest_mod.ManifestError, match=r"version-7 manifest with version-8 fields"):
        manifest_mod.upgrade({**_as_version7(m), "residual": None})
    pf = {"path": "generator_prefill.onnx", "bytes": 1, "sha256": "0" * 64}
    with pytest.raises(manifest_mod.ManifestError, match=r"version-8 manifest with version-9 fields"):
        manifest_mod.upgrade({**m, "version": 8, "files": {**m["files"], "generator_prefill": pf}})
    prepared = {**m["files"]["text_encoder"], "weights": weights}
    with pytest.raises(manifest_mod.ManifestError, match=r"version-9 manifest with version-10 fields"):
        manifest_mod.upgrade({**m, "version": 9, "files": {**m["files"], "text_encoder": prepared}})
    # the command, on a folder with the manifest and only some of its files (a fixture's): those are checked
    d = tmp_path / "models"
    d.mkdir()
    (d / "manifest.json").write_text(json.dumps(_as_version7(m), indent=1) + "\n")
    shutil.copy(fixture / "golden.json", d / "golden.json")
    cmd = [sys.executable, "-m", "attt2m.manifest", "--upgrade", str(d)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 0 and "version 7 -> 10" in r.stdout, r.stderr
    assert (d / "manifest.json").read_text() == text
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 0 and "already version 10" in r.stdout
    (d / "manifest.json").write_text(json.dumps(_as_version7(m)))
    (d / "golden.json").write_text("{}")                                 # a file that is not the manifest's
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "golden.json" in r.stderr and json.loads((d / "manifest.json").read_text())["version"] == 7
