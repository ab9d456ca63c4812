"""The GPU machine's path (docs/device.md): the corpus and the text features from carried copies
(`ATTT2M_MOCAP_DIR`, `ATTT2M_MINILM_DIR`), and the pruned MiniLM of scripts/device_prepare.py,
whose features of the corpus's captions are the full model's bit for bit."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from attt2m.corpus import mocap
from attt2m.data.text import TextEncoder, dataset_captions, model_dir
from train_helpers import write_dataset

REPO = Path(__file__).resolve().parents[2]


def load_prepare():
    spec = importlib.util.spec_from_file_location("device_prepare", REPO / "scripts" / "device_prepare.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_mocap_dir_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ATTT2M_MOCAP_DIR", str(tmp_path))
    assert mocap.motions_dir() == tmp_path
    monkeypatch.delenv("ATTT2M_MOCAP_DIR")
    assert (mocap.motions_dir() / "humanoid3d_walk.txt").exists()


def test_a_missing_minilm_dir_is_named(monkeypatch, tmp_path):
    monkeypatch.setenv("ATTT2M_MINILM_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="ATTT2M_MINILM_DIR"):
        model_dir()


def test_the_pruned_minilm_keeps_the_corpus_features_and_refuses_other_words(monkeypatch, tmp_path):
    data = write_dataset(tmp_path / "ds")
    out = tmp_path / "carry"
    assert load_prepare().main(["--data", str(data), "--out", str(out)]) == 0     # checks bit-identity itself
    assert sorted(p.name for p in (out / "mocap").iterdir()) == sorted(p.name for p in mocap.motions_dir().glob("humanoid3d_*.txt"))
    unpacked = tmp_path / "minilm"
    unpacked.mkdir()
    import gzip
    import shutil

    for f in (out / "minilm").iterdir():
        if f.suffix == ".gz":
            with gzip.open(f) as g, open(unpacked / f.stem, "wb") as o:
                shutil.copyfileobj(g, o)
        else:
            shutil.copy(f, unpacked)
    caps = dataset_captions(data)[:8]
    full_w, full_s = TextEncoder().encode(caps)
    monkeypatch.setenv("ATTT2M_MINILM_DIR", str(unpacked))
    enc = TextEncoder()
    w, s = enc.encode(caps)
    assert np.array_equal(s, full_s) and all(np.array_equal(a, b) for a, b in zip(w, full_w))
    kept = set(json.loads((unpacked / "kept_ids.json").read_text()))
    assert len(kept) < 30522 // 4
    with pytest.raises(ValueError, match="not in the pruned MiniLM"):
        enc.ids("a xylophonist pirouettes")
