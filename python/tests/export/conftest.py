"""The exporter's tests: one torch thread, no model hub."""
import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def text_encoder_dir(tmp_path_factory):
    """text_encoder.onnx (int8) + its fp32 source + tokenizer files, exported once per session."""
    from attt2m.export import text_encoder as te

    d = tmp_path_factory.mktemp("text_encoder")
    te.export_text_encoder(d, d)
    te.write_tokenizer_files(d)
    return d


EVALUATION = {"split": "test", "FID": [1.25, 0.05], "R_precision_top3": [0.5, 0.01], "note": "made-up figures for the test"}


@pytest.fixture(scope="session")
def exported(tmp_path_factory):
    """Random-init tiny checkpoints (attt2m train's format) exported through the CLI, with an
    evaluation JSON and a training-data description."""
    import json
    from types import SimpleNamespace

    from attt2m.export.run import main
    from attt2m.export.random_init import write_random_checkpoints

    d = tmp_path_factory.mktemp("exported")
    vq, gpt = write_random_checkpoints(d / "runs", "tiny", seed=0, max_codes=20)
    ev = d / "results.json"
    ev.write_text(json.dumps(EVALUATION))
    out = d / "models"
    assert main(["--vq", str(vq), "--gpt", str(gpt), "--out", str(out), "--eval", str(ev),
                 "--training-data", "random init (test)", "--min-codes", "2"]) == 0
    return SimpleNamespace(out=out, vq=vq, gpt=gpt, evaluation=EVALUATION)


@pytest.fixture(scope="session")
def backend(exported):
    from attt2m.runtime.onnx_backend import OnnxBackend

    return OnnxBackend(exported.out)


@pytest.fixture(scope="session")
def torch_models(exported):
    from attt2m.training.checkpoint import load_gpt, load_vq

    gpt, _ = load_gpt(exported.gpt)
    vq, meta = load_vq(exported.vq)
    return gpt, vq, meta["mean"], meta["std"]
