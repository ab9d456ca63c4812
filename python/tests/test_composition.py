"""research/composition.py's pure measures: word pieces -> words, the attention share of a word, KL / top-1."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "research"))
from composition import COMBINATIONS, attention_share, kl_top1, piece_words, word_pieces  # noqa: E402


def test_piece_words_join_word_pieces_as_the_app():
    pieces = ["a", "man", "claps", "th", "##rice", "."]
    assert piece_words(pieces) == [("a", [0]), ("man", [1]), ("claps", [2]), ("thrice", [3, 4]), (".", [5])]
    assert word_pieces(pieces, ("three", "times", "thrice")) == [3, 4]
    assert word_pieces(["##x", "jo", "##gs"], ("jogs",)) == [1, 2]       # a leading '##' piece is a word
    assert word_pieces(["a", "person"], ("backward",)) == []


def test_attention_share_sums_pieces_then_averages_heads_and_codes():
    M, L, H, N = 3, 2, 4, 6
    att = np.zeros((M, L, H, N))
    att[..., 0] = 1.0                                   # everything on "a" ...
    att[:, 1, :2, :] = 0.0
    att[:, 1, :2, 3], att[:, 1, :2, 4] = 0.25, 0.5      # ... but layer 1, heads 0-1: 0.75 on th + ##rice
    att[:, 1, :2, 0] = 0.25
    share = attention_share(att, ["a", "man", "claps", "th", "##rice", "."], ("thrice",))
    np.testing.assert_allclose(share, [0.0, 0.75 / 2])
    assert np.isnan(attention_share(att, ["a", "man"], ("thrice",))).all()
    assert np.isnan(attention_share(att[:0], ["a", "th", "##rice"], ("thrice",))).all()


def test_kl_top1():
    p = np.array([[0.5, 0.5, 0.0], [0.9, 0.05, 0.05]])
    kl, top = kl_top1(p, p)
    np.testing.assert_allclose(kl, 0, atol=1e-9)
    kl, top = kl_top1(p, np.array([[0.25, 0.75, 0.0], [0.05, 0.9, 0.05]]))
    np.testing.assert_allclose(kl[0], 0.5 * np.log(2) + 0.5 * np.log(0.5 / 0.75))
    assert kl[1] > 0 and top[1] == 0


def test_the_combinations_are_the_corpus_held_out_ones():
    from attt2m.corpus.build import HELD_OUT

    assert set(COMBINATIONS) == set(HELD_OUT)
