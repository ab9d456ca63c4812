import numpy as np
import pytest
import torch

from attt2m.data.text import MAX_TOKENS, TextCache, write_cache
from model_helpers import text_encoder

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def enc():
    return text_encoder()


def test_shapes_and_pooling(enc):
    texts = ["a person waves with the left hand", "walk"]
    words, sent = enc.encode(texts)
    assert sent.shape == (2, 384) and sent.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(sent, axis=1), 1.0, atol=1e-5)
    for t, w in zip(texts, words):
        ids = enc.ids(t)
        assert ids[0] == 101 and ids[-1] == 102            # [CLS] ... [SEP]
        assert w.shape == (len(ids) - 2, 384)
    assert words[1].shape[0] == 1


def test_batch_padding_does_not_change_features(enc):
    texts = ["a person kicks", "a person slowly walks forward then turns around to the left"]
    words_b, sent_b = enc.encode(texts)
    for i, t in enumerate(texts):
        w1, s1 = enc.encode([t])
        np.testing.assert_allclose(w1[0], words_b[i], atol=1e-4)
        np.testing.assert_allclose(s1[0], sent_b[i], atol=1e-5)


def test_truncation_and_unknown(enc):
    long = " ".join(["jump"] * 200)
    assert len(enc.ids(long)) == MAX_TOKENS
    words, _ = enc.encode([long, "\U0001F600"])
    assert words[0].shape == (MAX_TOKENS - 2, 384)
    assert words[1].shape == (1, 384)                       # [UNK]


def test_left_right_word_features_differ(enc):
    words, sent = enc.encode(["waves with the left hand", "waves with the right hand"])
    assert float(sent[0] @ sent[1]) > 0.9                   # the sentence barely separates them
    i = enc.ids("waves with the left hand")[1:-1].index(enc.tokenizer.token_to_id("left"))
    a, b = words[0][i], words[1][i]
    assert float(a @ b / np.linalg.norm(a) / np.linalg.norm(b)) < 0.95


def test_cache_roundtrip(enc, tmp_path):
    caps = ["a man runs", "a man runs", "someone sits down"]
    p = write_cache(tmp_path / "cache" / "t.npz", caps, enc)
    c = TextCache(p)
    assert sorted(c.captions) == ["a man runs", "someone sits down"]
    w, s = c["someone sits down"]
    w0, s0 = enc.encode(["someone sits down"])
    np.testing.assert_allclose(w, w0[0], atol=2e-2)         # float16 storage
    np.testing.assert_allclose(s, s0[0], atol=2e-3)
    with pytest.raises(KeyError, match="not in text cache"):
        c["unknown caption"]


def test_text_cache_cli_covers_every_caption(enc, tmp_path, capsys):
    import json

    from attt2m import cli
    from attt2m.data.text import cache_path, dataset_captions
    from train_helpers import write_dataset

    root = write_dataset(tmp_path / "ds")
    assert cli.main(["text-cache", str(root)]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    caps = set(dataset_captions(root))
    assert info["captions"] == len(caps)
    c = TextCache(cache_path(root))
    assert set(c.captions) == caps
    w, s = c["a person walks forward"]
    assert w.shape == (len(enc.ids("a person walks forward")) - 2, 384)
