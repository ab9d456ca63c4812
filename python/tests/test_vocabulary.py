"""attt2m.data.vocabulary: a prompt's words against the training captions' (the web's twin,
web/src/text.ts vocabularyNote, is checked on the same cases in web/test/text.test.ts)."""
import json
from pathlib import Path

import pytest

from attt2m.data import vocabulary as V
from train_helpers import write_dataset

CASES = json.loads((Path(__file__).parent / "vocabulary_cases.json").read_text(encoding="utf-8"))


@pytest.mark.parametrize("case", CASES["cases"], ids=lambda c: c["prompt"][:20])
def test_words_and_note(case):
    assert V.words(case["prompt"]) == case["words"]
    assert V.note(case["prompt"], CASES["vocabulary"]) == case["note"]


def test_training_vocabulary_is_the_train_captions_words(tmp_path):
    root = write_dataset(tmp_path / "data")
    vocab = V.training_vocabulary(root)
    names = (root / "train.txt").read_text().split()
    expected = {w for n in names for line in (root / "texts" / f"{n}.txt").read_text().splitlines() if line
                for w in V.words(line.split("#")[0])}
    assert vocab == sorted(expected) and vocab
    with pytest.raises(FileNotFoundError):
        V.training_vocabulary(tmp_path / "nowhere")
