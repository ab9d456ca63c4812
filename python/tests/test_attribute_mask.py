"""Attribute masking (TrainGPTConfig.attribute_mask_share): some samples' sentence feature is the one
of their caption without its attribute phrases; their words are unchanged."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from attt2m.data.text import TextCache, attribute_free, cache_path
from attt2m.models.config import preset
from attt2m.training import cli, gpt
from train_helpers import write_dataset


@pytest.mark.parametrize("caption, free", [
    ("a person jogs backwards slowly", "a person jogs"),
    ("someone waves the left hand quickly", "someone waves the hand"),
    ("a man claps three times.", "a man claps."),
    ("a figure runs around in a clockwise circle", "a figure runs"),
    ("a woman walks sideways to the right", "a woman walks"),
    ("someone punches with the left fist while walking forward.", "someone punches with the fist while walking."),
    ("a person sits down", "a person sits down"),
    ("slowly", "slowly"),                                   # nothing would be left: the caption itself
])
def test_attribute_free(caption, free):
    assert attribute_free(caption) == free


def _data(mask):
    caps = ["a person jogs backwards slowly", "a man claps three times"]
    text = {}
    for k, c in enumerate(caps):
        text[c] = (np.full((3, 384), k, np.float32), np.full(384, k, np.float32))
        text[attribute_free(c)] = (np.full((2, 384), -1, np.float32), np.full(384, 10 + k, np.float32))
    items = [([np.arange(4, dtype=np.int16)], [c]) for c in caps]
    cfg = preset("gpt", "tiny").model
    return gpt.GPTData(items, text, cfg, attribute_mask=mask)


def test_share_zero_draws_nothing_and_share_one_masks_every_sentence_not_the_words():
    g0, g1 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    plain = _data(0.0).batch(g0, 8)
    # the same batch as a GPTData that knows nothing of masking (its draws unchanged)
    ref = gpt.GPTData(_data(0.0).items, _data(0.0).text, preset("gpt", "tiny").model).batch(g1, 8)
    for a, b in zip(plain, ref):
        assert torch.equal(a, b)
    target, sentence, words, mask = _data(1.0).batch(torch.Generator().manual_seed(3), 8)
    assert set(sentence[:, 0].tolist()) <= {10.0, 11.0}                      # attribute-free sentences
    assert (words[mask > 0] >= 0).all() and int(mask.sum(1).min()) == 3     # the caption's own words
    _, sentence_half, _, _ = _data(0.5).batch(torch.Generator().manual_seed(3), 64)
    masked = float((sentence_half[:, 0] >= 10).float().mean())
    assert 0.3 < masked < 0.7, masked


def test_training_with_attribute_masking_caches_the_attribute_free_captions(tmp_path):
    data = write_dataset(tmp_path / "ds")
    vq = tmp_path / "vq"
    assert cli.main(["vq", "--data", str(data), "--out", str(vq), "--preset", "tiny", "--threads", "1",
                     "--set", "steps=2", "--set", "decoder_steps=0"]) == 0
    assert cli.main(["gpt", "--data", str(data), "--vq", str(vq), "--out", str(tmp_path / "gpt"), "--preset", "tiny",
                     "--threads", "1", "--set", "steps=2", "--set", "attribute_mask_share=0.5"]) == 0
    cache = TextCache(cache_path(data))
    assert "the person kicks with the foot" in cache                  # "... with the right foot", attribute-free
    with pytest.raises(ValueError, match="attribute_mask_share"):
        cli.main(["gpt", "--data", str(data), "--vq", str(vq), "--out", str(tmp_path / "bad"), "--preset", "tiny",
                  "--threads", "1", "--set", "attribute_mask_share=2"])
