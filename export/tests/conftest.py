"""Puts export/ on sys.path (the exporter is a plain package, not installed), one torch thread,
no model hub."""
import os
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def text_encoder_dir(tmp_path_factory):
    """text_encoder.onnx (int8) + its fp32 source + tokenizer files, exported once per session."""
    from attt2m_export import text_encoder as te

    d = tmp_path_factory.mktemp("text_encoder")
    te.export_text_encoder(d, d)
    te.write_tokenizer_files(d)
    return d
