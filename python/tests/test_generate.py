import ast
import json
import pathlib

import numpy as np
import pytest
import torch

from attt2m.runtime import generate
from attt2m.training import cli
from attt2m.motion.bvh import read_bvh
from train_helpers import write_dataset

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    data = write_dataset(tmp_path_factory.mktemp("ds"))
    run = tmp_path_factory.mktemp("run")
    assert cli.main(["vq", "--data", str(data), "--out", str(run / "vq"), "--preset", "tiny", "--set", "steps=2"]) == 0
    assert cli.main(["gpt", "--data", str(data), "--vq", str(run / "vq"), "--out", str(run / "gpt"),
                       "--preset", "tiny", "--set", "steps=2"]) == 0
    return run


def test_generate_cli_writes_all_three(run, tmp_path):
    outs = [str(tmp_path / f"m.{e}") for e in ("npy", "json", "bvh")]
    assert generate.main(["a person waves with the left hand", "--seed", "7", "--checkpoint", str(run),
                          "--min-codes", "3", "--out", *outs]) == 0
    r = json.loads((tmp_path / "m.json").read_text())
    assert r["text"] == "a person waves with the left hand" and r["seed"] == 7 and r["fps"] == 20.0
    M = len(r["tokens"])
    assert 3 <= M <= 12 and all(0 <= t < 32 for t in r["tokens"])            # tiny: K = 32, max 12 codes
    # every setting it sampled with (the defaults, --min-codes given): enough to sample it again
    assert r["sampling"] == {"temperature": 0.7, "top_k": 0, "min_codes": 3, "guidance": 1.0}
    joints = np.array(r["joints"])
    assert joints.shape == (4 * M, 22, 3) and r["frames"] == 4 * M
    npy = np.load(tmp_path / "m.npy")
    np.testing.assert_allclose(npy, joints, atol=1e-5)
    b = read_bvh(tmp_path / "m.bvh")
    assert len(b["names"]) == 22 and b["motion"].shape[0] == 4 * M and b["frame_time"] == pytest.approx(0.05)


def test_variety_flag_samples_at_that_temperature_and_the_json_says_so(run, tmp_path):
    """--variety T is the sampling temperature (--temperature, its old name, the same setting); the JSON's
    sampling.temperature records it, and the tokens are those of the backend sampled at T."""
    def cli_json(*flags, seed=5):
        out = tmp_path / f"m{len(list(tmp_path.iterdir()))}.json"
        assert generate.main(["a person jumps", "--seed", str(seed), "--checkpoint", str(run), "--min-codes", "2",
                              *flags, "--out", str(out)]) == 0
        return json.loads(out.read_text())

    r = cli_json("--variety", "1.3")
    assert r["sampling"] == {"temperature": 1.3, "top_k": 0, "min_codes": 2, "guidance": 1.0}
    assert cli_json("--temperature", "1.3")["tokens"] == r["tokens"]
    be = generate.TorchBackend(run / "gpt")
    assert generate.run(be, "a person jumps", 5, [], min_codes=2, temperature=1.3)["tokens"] == r["tokens"]
    assert cli_json()["sampling"]["temperature"] == 0.7                     # the default: the model's
    # the temperature matters: over a few seeds, 0.3 and 1.3 sample other tokens
    assert any(generate.run(be, "a person jumps", s, [], min_codes=2, temperature=0.3)["tokens"]
               != generate.run(be, "a person jumps", s, [], min_codes=2, temperature=1.3)["tokens"] for s in range(6))


def test_variety_on_the_shipped_model_gives_the_web_fixtures_tokens(tmp_path):
    """`attt2m generate --variety T` on public/models samples what web/test/fixtures/variety.json holds
    (which pipeline.test.ts checks the browser pipeline against, bit for bit)."""
    from attt2m.runtime.onnx_backend import DEFAULT_MODELS

    if not (DEFAULT_MODELS / "manifest.json").is_file():
        pytest.skip(f"no exported model in {DEFAULT_MODELS}")
    fx = json.loads((pathlib.Path(__file__).resolve().parents[2] / "web/test/fixtures/variety.json").read_text())
    manifest = json.loads((DEFAULT_MODELS / "manifest.json").read_text())
    if manifest["files"]["generator_step"]["sha256"] != fx["model"]["generator_step_sha256"]:
        pytest.fail(f"web/test/fixtures/variety.json is of {fx['model']['model_version']}, public/models holds "
                    f"{manifest['model_version']}: rerun .venv/bin/python web/test/make_variety_fixture.py")
    for c in fx["model"]["cases"][::3]:
        out = tmp_path / "m.json"
        assert generate.main([c["text"], "--seed", str(c["seed"]), "--variety", str(c["temperature"]),
                              "--out", str(out)]) == 0
        r = json.loads(out.read_text())
        assert r["tokens"] == c["tokens"] and r["sampling"]["temperature"] == c["temperature"]
        assert r["backend"] == "onnx"


def test_seeded_and_backend_calls_agree(run):
    be = generate.TorchBackend(run / "gpt")                 # the VQ run comes from the GPT checkpoint
    a = generate.run(be, "a man jumps", 3, [], min_codes=2)
    b = generate.run(be, "a man jumps", 3, [], min_codes=2)
    assert a["tokens"] == b["tokens"] and a["joints"] == b["joints"]
    seqs = {tuple(generate.run(be, "a man jumps", s, [], min_codes=2)["tokens"]) for s in range(6)}
    assert len(seqs) > 1                                    # the seed matters
    att = a["attention"]                                    # (steps, n_layer_local, H, N)
    assert att.shape[1:3] == (1, 2) and np.allclose(att[1:].sum(-1), 1, atol=1e-5) and (att[0] == 0).all()
    from attt2m.motion.features import motion_joints

    feats = be.decode(a["tokens"])
    np.testing.assert_allclose(np.round(motion_joints(feats), 5), np.array(a["joints"]), atol=1e-5)


def test_guidance_needs_a_generator_trained_with_cond_drop(run, tmp_path):
    """A generator trained without cond_drop samples unguided by default and refuses --guidance;
    one trained with it takes the guidance (two rows a step) and samples other codes with it."""
    be = generate.TorchBackend(run / "gpt")
    assert be.sampling["guidance"] == 1.0
    with pytest.raises(ValueError, match="without cond_drop"):
        generate.run(be, "a man jumps", 3, [], guidance=2.0)
    data = write_dataset(tmp_path / "ds")
    assert cli.main(["gpt", "--data", str(data), "--vq", str(run / "vq"), "--out", str(tmp_path / "gpt"),
                       "--preset", "tiny", "--set", "steps=2", "--set", "cond_drop=0.2"]) == 0
    g = generate.TorchBackend(tmp_path / "gpt")
    plain = [generate.run(g, "a man jumps", s, [], min_codes=2, guidance=1.0)["tokens"] for s in range(6)]
    guided = [generate.run(g, "a man jumps", s, [], min_codes=2, guidance=4.0)["tokens"] for s in range(6)]
    assert plain != guided


def test_bad_extension(run, tmp_path):
    with pytest.raises(ValueError, match="unknown extension"):
        generate.main(["walk", "--checkpoint", str(run), "--min-codes", "1", "--out", str(tmp_path / "m.txt")])


def test_no_torch_at_module_level():
    src = pathlib.Path(generate.__file__).read_text()
    top = [n for n in ast.parse(src).body if isinstance(n, (ast.Import, ast.ImportFrom))]
    mods = {a.name for n in top if isinstance(n, ast.Import) for a in n.names} | \
           {n.module for n in top if isinstance(n, ast.ImportFrom)}
    assert not any(m and m.split(".")[0] == "torch" for m in mods)
    assert not ({"attt2m.training.loop", "attt2m.models.gla", "attt2m.models.vqvae"} & mods)


def test_backend_leaves_grad_mode_alone(run):
    generate.TorchBackend(run / "gpt")
    assert torch.is_grad_enabled()
