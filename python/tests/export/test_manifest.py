"""manifest.json and golden.json of an export (docs/contract.md), and the export's error paths."""
import copy
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from attt2m.models.sample import DEFAULT_SAMPLING
from attt2m.motion.features import ground_feet, motion_joints, recover_joints
from attt2m.motion.skeleton import T2M
from attt2m import manifest as manifest_mod

REPO = Path(__file__).resolve().parents[3]
CONTRACT_FILES = {"text_encoder", "word_kv", "generator_step", "generator_prefill", "vq_decoder", "tokenizer", "tokenizer_config",
                  "golden"}


@pytest.fixture(scope="module")
def manifest(exported):
    return json.loads((exported.out / "manifest.json").read_text())


def test_manifest_fields(manifest, exported, torch_models):
    gpt, vq, mean, std = torch_models
    assert manifest["format"] == "attt2m-manifest" and manifest["version"] == manifest_mod.VERSION
    assert manifest["model_version"].startswith("attt2m-") and len(manifest["model_version"]) == 19
    sk = manifest["skeleton"]
    assert (sk["name"], sk["fps"], sk["n_joints"], sk["feature_dim"]) == ("t2m", 20.0, 22, 263)
    assert sk["joint_names"] == list(T2M.joint_names) and sk["parents"] == list(T2M.parents)
    assert sk["parents"][0] == -1 and len(sk["joint_names"]) == 22
    assert sk["kinematic_chain"] == [list(c) for c in T2M.kinematic_chain]
    assert sk["feet_left"] == list(T2M.feet_left) and sk["feet_right"] == list(T2M.feet_right)
    n = manifest["normalisation"]
    assert n["applied_in_decoder"] is True
    np.testing.assert_array_equal(np.array(n["mean"], np.float32), mean)
    np.testing.assert_array_equal(np.array(n["std"], np.float32), std)
    t = manifest["text"]
    assert t == {"max_tokens": 64, "dim": 384, "cls_id": 101, "sep_id": 102, "pad_id": 0, "unk_id": 100,
                 "lowercase": True, "files": {"tokenizer": "tokenizer.json", "tokenizer_config": "tokenizer_config.json"}}
    c = gpt.cfg
    assert manifest["generator"] == {
        "codebook_size": c.codebook_size, "end_id": c.codebook_size, "pad_id": c.codebook_size + 1,
        "max_codes": 20, "frames_per_code": 4, "n_layer_global": c.n_layer_global, "n_layer_local": c.n_layer_local,
        "n_head": c.n_head, "head_dim": c.d_model // c.n_head, "d_model": c.d_model, "cond_drop": 0.0}
    assert manifest["sampling"] == {"rng": "mulberry32", "temperature": DEFAULT_SAMPLING["temperature"], "top_k": 0,
                                    "min_codes": 2, "guidance": 1.0}    # trained without cond_drop: unguided
    assert manifest["decoder"] == {"inputs": ["codes"], "reads_sentence": False, "code_layers": 1}
    assert manifest["residual"] is None and "residual_step" not in manifest["precision"]   # no --residual
    assert manifest["training_data"] == "random init (test)"
    assert manifest["evaluation"] == exported.evaluation
    assert manifest["created"].endswith("+00:00")


def schema_validator():
    import jsonschema

    jsonschema.Draft202012Validator.check_schema(manifest_mod.SCHEMA)   # a valid draft 2020-12 schema
    return jsonschema.Draft202012Validator(manifest_mod.SCHEMA)


def test_the_schema_is_package_data_and_names_the_version():
    from importlib import resources

    assert resources.files("attt2m").joinpath("manifest.schema.json").is_file()
    assert "manifest.schema.json" in (REPO / "python" / "pyproject.toml").read_text()   # [tool.setuptools.package-data]
    assert isinstance(manifest_mod.VERSION, int) and manifest_mod.SCHEMA["required"][1] == "version"
    # docs/contract.md's version history ends at this version
    versions = [int(v) for v in re.findall(r"^\| (\d+) \|", (REPO / "docs" / "contract.md").read_text(), re.M)]
    assert versions == list(range(1, manifest_mod.VERSION + 1))


def test_the_graph_keys_are_the_schema_s_graph_files(manifest):
    assert set(manifest_mod.GRAPH_KEYS) == {"text_encoder", "word_kv", "generator_step", "generator_prefill",
                                            "vq_decoder", "residual_step"}
    assert {"text_encoder", "word_kv", "generator_step", "vq_decoder"} <= set(manifest["files"])


def test_exported_and_shipped_manifests_validate_against_the_schema(manifest, exported):
    v = schema_validator()
    assert [e.message for e in v.iter_errors(manifest)] == []
    assert manifest_mod.read_manifest(exported.out) == manifest
    for d in (REPO / "public" / "models", REPO / "web" / "test" / "fixtures" / "guided",
              REPO / "web" / "test" / "fixtures" / "residual"):
        if (d / "manifest.json").is_file():
            m = json.loads((d / "manifest.json").read_text())
            assert [e.message for e in v.iter_errors(m)] == [], d
            manifest_mod.validate(m, str(d))


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(version=1), r"manifest version 1, this attt2m reads version \d+ only \(an older export"),
    (lambda m: m.update(version=manifest_mod.VERSION + 1), r"manifest version \d+, this attt2m reads version \d+ only \(written by a newer attt2m"),
    (lambda m: m.update(format="x"), r"format 'x' is not 'attt2m-manifest'"),
    (lambda m: m["sampling"].pop("guidance"), r"field sampling\.guidance missing"),
    (lambda m: m.pop("precision"), r"field precision missing"),
    (lambda m: m["generator"].update(max_codes="20"), r'field generator\.max_codes must be of type integer, got "20"'),
    (lambda m: m["decoder"].update(reads_sentence=1), r"field decoder\.reads_sentence must be of type boolean"),
    (lambda m: m["generator"].update(surprise=1), r"field generator\.surprise is not part of manifest version"),
    (lambda m: m["sampling"].update(rng="xorshift"), r'field sampling\.rng is "xorshift", must be "mulberry32"'),
    (lambda m: m["files"]["word_kv"].update(sha256="abc"), r"field files\.word_kv\.sha256 = \"abc\" must match"),
    (lambda m: m["files"]["word_kv"].update(path="../word_kv.onnx"), r"field files\.word_kv\.path = \"\.\./word_kv"),
    (lambda m: m["files"]["word_kv"].update(bytes=0), r"field files\.word_kv\.bytes = 0 must be >= 1"),
    (lambda m: m["decoder"].update(reads_sentence=True), r'field decoder\.inputs is \["codes"\], must be \["codes", "sentence"\] as decoder\.reads_sentence is true'),
    (lambda m: m["generator"].update(end_id=3), r"field generator\.end_id = 3 must equal codebook_size"),
    (lambda m: m["normalisation"]["std"].pop(), r"field normalisation\.std has 262 entries, feature_dim is 263"),
    (lambda m: m["skeleton"]["parents"].__setitem__(3, 7), r"field skeleton\.parents\.3 = 7 is not a valid parent"),
    (lambda m: m["skeleton"]["grounding"]["contact_dims"].pop(), r"field skeleton\.grounding\.foot_joints has 4 entries, contact_dims 3"),
    (lambda m: m.update(evaluation={}), r"field evaluation = \{\} must not be empty"),
    (lambda m: m["skeleton"]["rig"]["rest_offsets"].pop(), r"field skeleton\.rig\.rest_offsets has 21 entries, n_joints is 22"),
    (lambda m: m["skeleton"]["rig"]["legs"][0].__setitem__(3, 5), r"field skeleton\.rig\.legs: each leg's ankle and toe must be in grounding"),
    (lambda m: m["skeleton"]["rig"]["smoothing"].append(0.0), r"field skeleton\.rig\.smoothing has 4 weights"),
    (lambda m: m["skeleton"]["rig"].pop("hold_radius"), r"field skeleton\.rig\.hold_radius missing"),
])
def test_validate_names_the_version_or_the_field(manifest, edit, message):
    m = copy.deepcopy(manifest)
    edit(m)
    with pytest.raises(manifest_mod.ManifestError, match=r"^where: " + message):
        manifest_mod.validate(m, "where")


def test_golden_is_optional_and_evaluation_may_be_null(manifest):
    m = copy.deepcopy(manifest)
    del m["files"]["golden"]        # the manifest export writes before golden.json exists
    m["evaluation"] = None
    assert manifest_mod.validate(m) is m


def test_manifest_files_sizes_and_hashes(manifest, exported):
    files = manifest["files"]
    assert set(files) == CONTRACT_FILES
    for key, e in files.items():
        data = (exported.out / e["path"]).read_bytes()
        assert e["bytes"] == len(data), key
        assert e["sha256"] == hashlib.sha256(data).hexdigest(), key
    assert sum(e["bytes"] for e in files.values()) <= 40_000_000
    assert files["text_encoder"]["bytes"] < 25_000_000


def test_graph_io_is_the_contract(manifest, exported):
    def io(key):
        s = ort.InferenceSession(str(exported.out / manifest["files"][key]["path"]))
        return ([(i.name, i.type) for i in s.get_inputs()], [(o.name, o.type) for o in s.get_outputs()])

    assert io("text_encoder") == ([("input_ids", "tensor(int64)"), ("attention_mask", "tensor(int64)")],
                                  [("word_features", "tensor(float)"), ("sentence_feature", "tensor(float)")])
    f = "tensor(float)"
    assert io("word_kv") == ([("words", f)], [("word_key", f), ("word_value", f)])
    assert io("generator_step") == (
        [("code", "tensor(int64)"), ("position", "tensor(int64)"), ("sentence", f), ("word_key", f),
         ("word_value", f), ("word_mask", f), ("past_key", f), ("past_value", f)],
        [("logits", f), ("present_key", f), ("present_value", f), ("cross_attention", f)])
    assert io("vq_decoder") == ([("codes", "tensor(int64)")], [("features", f)])


def test_golden_reproduces_from_the_exported_files(exported, backend, manifest):
    golden = json.loads((exported.out / "golden.json").read_text())
    assert golden["model_version"] == manifest["model_version"]
    assert len(golden["cases"]) >= 8
    assert max(len(c["ids"]) for c in golden["cases"]) == 64  # one prompt is truncated
    for case in golden["cases"]:
        g = backend.generate(case["text"], case["seed"], guidance=case["guidance"])
        assert g.codes == case["tokens"] and g.text.ids == case["ids"], case["text"]
        assert case["frames"] == 4 * len(case["tokens"]) and len(case["tokens"]) >= 2
        joints = motion_joints(g.features, T2M)
        fr = case["joints_sample"]["frames"]
        assert fr[0] == 0 and fr[-1] == case["frames"] - 1
        np.testing.assert_allclose(np.array(case["joints_sample"]["values"]), joints[fr], atol=1e-5)
    rec = golden["recovery"]
    feats = np.array(rec["features"], np.float32)
    assert feats.shape[1] == 263 and len(feats) > 4
    np.testing.assert_allclose(np.array(rec["joints"]), recover_joints(feats, T2M), atol=1e-6)
    np.testing.assert_allclose(np.array(rec["grounded"]), ground_feet(recover_joints(feats, T2M), feats, T2M), atol=1e-6)
    assert np.ptp(np.array(rec["joints"])[:, 0, 1]) > 0  # the fixture moves (a constant one would test little)


def test_read_evaluation_errors(tmp_path):
    assert manifest_mod.read_evaluation(None) is None
    with pytest.raises(FileNotFoundError, match="nope.json"):
        manifest_mod.read_evaluation(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not JSON"):
        manifest_mod.read_evaluation(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ValueError, match="expected a non-empty JSON object"):
        manifest_mod.read_evaluation(bad)


def test_budget_check_names_the_files():
    files = {"text_encoder": {"path": "text_encoder.onnx", "bytes": 30_000_000},
             "generator_step": {"path": "generator_step.onnx", "bytes": 20_000_000}}
    with pytest.raises(RuntimeError, match=r"50000000 bytes > --max-bytes 40000000.*generator_step.onnx 20000000"):
        manifest_mod.check_budget(files, 40_000_000)
    assert manifest_mod.check_budget(files, 60_000_000) == 50_000_000


def test_export_refuses_a_gpt_of_another_codebook(tmp_path):
    import torch

    from attt2m.export.run import export
    from attt2m.export.random_init import write_random_checkpoints

    vq, gpt = write_random_checkpoints(tmp_path / "a", "tiny")
    ck = torch.load(gpt / "ckpt.pt", weights_only=False)
    ck["config"]["model"]["codebook_size"] = 16
    from attt2m.models.gla import GLATransformer
    from attt2m.models.config import from_dict, TrainGPTConfig
    ck["model"] = GLATransformer(from_dict(TrainGPTConfig, ck["config"]).model).state_dict()
    torch.save(ck, gpt / "ckpt.pt")
    with pytest.raises(ValueError, match="codebook_size 32 != .*ckpt.pt: 16"):
        export(vq, gpt, tmp_path / "out")


def test_export_refuses_guidance_for_a_gpt_without_cond_drop(tmp_path):
    """guidance != 1 compares with the empty caption, which only a generator trained with cond_drop
    has learnt; the manifest records the run's cond_drop (from_onnx reads it back)."""
    import json

    import torch

    from attt2m.export.run import export
    from attt2m.export.random_init import write_random_checkpoints

    vq, gpt = write_random_checkpoints(tmp_path / "a", "tiny")
    with pytest.raises(ValueError, match="--guidance 2.0: .* trained without cond_drop"):
        export(vq, gpt, tmp_path / "out", guidance=2.0)
    ck = torch.load(gpt / "ckpt.pt", weights_only=False)
    ck["config"]["cond_drop"] = 0.1
    torch.save(ck, gpt / "ckpt.pt")
    export(vq, gpt, tmp_path / "out")                                  # the default guidance for it
    m = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert m["sampling"]["guidance"] == DEFAULT_SAMPLING["guidance"] != 1 and m["generator"]["cond_drop"] == 0.1


def test_the_manifest_module_imports_neither_torch_nor_numpy():
    import subprocess
    import sys

    code = ("import sys; from attt2m import manifest\n"
            "manifest.read_manifest('web/test/fixtures/guided')\n"
            "print('torch' in sys.modules, 'numpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["False", "False"]
