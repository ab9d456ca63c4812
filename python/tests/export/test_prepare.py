"""attt2m.export.prepare: a prepared export is the same model as the export it came from (the same
codes, features and golden.json), its weights rebuilt bit for bit as onnxruntime folds them."""
import json
import shutil
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from attt2m import manifest as manifest_mod
from attt2m.export import prepare as prep
from attt2m.export.random_init import write_random_checkpoints

PROMPT = "a person waves with the left hand"


@pytest.fixture(scope="module")
def pair(tmp_path_factory, monkeypatch_module):
    """A tiny residual model exported with int8 graph weights, as it is and prepared."""
    from attt2m.export import quantize
    from attt2m.export.run import export

    monkeypatch_module.setattr(quantize, "INT8_MIN_ELEMENTS", 256)   # the tiny model's weights reach it
    d = tmp_path_factory.mktemp("prepare")
    vq, gpt = write_random_checkpoints(d / "runs", "tiny", seed=1, residual_layers=2, residual_codebook_size=16)
    kw = dict(residual=d / "runs" / "residual", graph_weights="int8", training_data="random init (test)")
    plain = export(vq, gpt, d / "plain", **kw)
    prepared = export(vq, gpt, d / "prepared", prepare=True, **kw)
    return SimpleNamespace(plain=d / "plain", prepared=d / "prepared", reports=(plain, prepared))


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_every_graph_is_prepared_and_the_model_is_the_same(pair):
    a = manifest_mod.read_manifest(pair.plain)
    b = manifest_mod.read_manifest(pair.prepared)
    assert a["model_version"] == b["model_version"]        # named by the exported graphs
    for key in prep.GRAPH_KEYS:
        if key in a["files"]:
            w = b["files"][key]["weights"]
            assert w["path"] == f"{key}.weights" and w["external"] == f"{key}.fp32"
            assert {bl["kind"] for bl in w["blocks"]} <= {"i8", "f16"} and w["blocks"], key
            assert "weights" not in a["files"][key]
    assert json.loads((pair.plain / "golden.json").read_text()) == json.loads((pair.prepared / "golden.json").read_text())
    manifest_mod.verify_files(b, pair.prepared)              # the weights files' sizes and sha256 too


def test_the_prepared_backend_generates_what_the_exported_one_does(pair):
    from attt2m.runtime.onnx_backend import OnnxBackend

    for seed in (0, 5):
        ga = OnnxBackend(pair.plain).generate(PROMPT, seed)
        gb = OnnxBackend(pair.prepared).generate(PROMPT, seed)
        assert ga.codes == gb.codes and np.array_equal(ga.residual_codes, gb.residual_codes)
        np.testing.assert_allclose(gb.features, ga.features, atol=1e-5)


def test_the_rebuilt_weights_are_what_onnxruntime_folds_bit_for_bit(pair):
    m = manifest_mod.read_manifest(pair.prepared)
    for key in ("generator_step", "vq_decoder", "residual_step"):
        folded = {t.name: numpy_helper.to_array(t) for t in prep.optimise(onnx.load(str(pair.plain / f"{key}.onnx"))).graph.initializer}
        w = m["files"][key]["weights"]
        data = prep.fp32_weights((pair.prepared / w["path"]).read_bytes(), w["blocks"])
        g = onnx.load(str(pair.prepared / f"{key}.onnx"), load_external_data=False)
        external = [t for t in g.graph.initializer if t.data_location == onnx.TensorProto.EXTERNAL]
        assert external, key
        for t in external:
            e = {x.key: x.value for x in t.external_data}
            assert e["location"] == w["external"]
            off, n = int(e["offset"]) // 4, int(e["length"]) // 4
            assert data[off:off + n].view(np.uint32).tolist() == folded[t.name].reshape(-1).view(np.uint32).tolist(), t.name


def test_a_bad_weights_file_or_block_list_is_refused_by_name(pair, tmp_path):
    m = manifest_mod.read_manifest(pair.prepared)
    w = m["files"]["generator_step"]["weights"]
    data = (pair.prepared / w["path"]).read_bytes()
    with pytest.raises(ValueError, match=r"the weights file has \d+ bytes, its blocks \d+"):
        prep.fp32_weights(data + b"\0\0\0\0", w["blocks"])
    with pytest.raises(ValueError, match=r"the kind must be 'i8' or 'f16'"):
        prep.fp32_weights(data, [{"kind": "i4", "shape": [1]}])
    bad = json.loads(json.dumps(m))
    bad["files"]["generator_step"]["weights"]["blocks"][0]["shape"][0] += 1
    with pytest.raises(manifest_mod.ManifestError, match=r"files\.generator_step\.weights\.blocks need \d+ bytes"):
        manifest_mod.validate(bad)
    bad = json.loads(json.dumps(m))
    bad["files"]["tokenizer"]["weights"] = w
    with pytest.raises(manifest_mod.ManifestError, match=r"files\.tokenizer\.weights"):
        manifest_mod.validate(bad)


def test_a_folder_is_prepared_once_and_left_as_it_was_when_the_check_fails(pair, tmp_path):
    with pytest.raises(ValueError, match=r"already prepared"):
        prep.prepare_export(pair.prepared)
    d = tmp_path / "m"
    shutil.copytree(pair.plain, d)
    golden = json.loads((d / "golden.json").read_text())        # a golden.json other codes than the graphs'
    golden["cases"][0]["tokens"] = golden["cases"][0]["tokens"] + [0]
    (d / "golden.json").write_text(json.dumps(golden))
    m = manifest_mod.read_manifest(d)
    manifest_mod.write_manifest({**m, "files": {**m["files"], "golden": manifest_mod.file_entry(d, "golden.json")}}, d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    with pytest.raises(ValueError, match=r"the prepared graphs give other codes"):
        prep.prepare_export(d)
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before


def test_the_budget_given_is_the_one_checked(pair, tmp_path):
    d = tmp_path / "m"
    shutil.copytree(pair.plain, d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    with pytest.raises(RuntimeError, match=r"exported files total \d+ bytes > --max-bytes 1000"):
        prep.prepare_export(d, max_bytes=1000)
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
    assert prep.prepare_export(d, max_bytes=10 ** 9)


def test_the_shipped_model_is_prepared():
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS

    m = manifest_mod.read_manifest(DEFAULT_MODELS)
    assert all("weights" in m["files"][k] for k in prep.GRAPH_KEYS if k in m["files"])


def test_from_onnx_refuses_prepared_graphs(pair):
    from attt2m.export.from_onnx import gpt_from_graphs, vq_from_graph

    gen = manifest_mod.read_manifest(pair.prepared)["generator"]
    with pytest.raises(ValueError, match=r"prepared graphs \(text_encoder, .*from_onnx reads graphs as exported"):
        gpt_from_graphs(pair.prepared, gen)
    with pytest.raises(ValueError, match=r"prepared graphs"):
        vq_from_graph(pair.prepared, pair.prepared)


def test_standalone_gives_a_self_contained_graph(pair, tmp_path):
    import onnxruntime as ort

    m = manifest_mod.read_manifest(pair.prepared)
    p = prep.standalone(pair.prepared, m["files"]["word_kv"], tmp_path / "word_kv.onnx")
    assert p == tmp_path / "word_kv.onnx"
    x = {"words": np.linspace(-1, 1, 2 * 3 * 384, dtype=np.float32).reshape(2, 3, 384)}
    a = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(None, x)
    b = ort.InferenceSession(str(pair.plain / "word_kv.onnx"), providers=["CPUExecutionProvider"]).run(None, x)
    for u, v in zip(a, b):
        np.testing.assert_allclose(u, v, atol=1e-6)
    assert prep.standalone(pair.plain, manifest_mod.read_manifest(pair.plain)["files"]["word_kv"], tmp_path / "x") == pair.plain / "word_kv.onnx"
