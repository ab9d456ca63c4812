"""The word forms a model was trained on, and a prompt's words outside them.

A word is a run of Unicode letters (category L*), lowercased; `web/src/text.ts` (`promptWords`)
splits the same way. The vocabulary is every word of every caption of a dataset's train split; the
export writes it into the manifest (`text.vocabulary`), so the app and `attt2m generate` can say
which words of a prompt the model has never seen.

    python -m attt2m.data.vocabulary --data data/corpus --manifest public/models/manifest.json
"""
from __future__ import annotations

import argparse
import json
import sys
import unicodedata
from pathlib import Path


def words(text: str) -> list[str]:
    """The prompt's words, lowercased, in order: runs of letters (anything else separates them)."""
    out, cur = [], []
    for ch in text:
        if unicodedata.category(ch).startswith("L"):
            cur.append(ch)
        elif cur:
            out.append("".join(cur).lower())
            cur = []
    if cur:
        out.append("".join(cur).lower())
    return out


def training_vocabulary(data: str | Path, split: str = "train") -> list[str]:
    """Sorted word forms of every caption of DATA's split (the released layout: SPLIT.txt, texts/)."""
    from attt2m.data.readers import read_texts

    root = Path(data)
    names = [n.strip() for n in (root / f"{split}.txt").read_text(encoding="utf-8").split() if n.strip()]
    if not names:
        raise ValueError(f"{root / f'{split}.txt'}: no motions listed")
    vocab: set[str] = set()
    for n in names:
        for cap in read_texts(root / "texts" / f"{n}.txt"):
            vocab.update(words(cap.text))
    return sorted(vocab)


def unseen(prompt: str, vocabulary) -> tuple[list[str], int]:
    """(the prompt's words not in the vocabulary, each once in order; how many of its words are in it)."""
    vocab = set(vocabulary)
    ws = words(prompt)
    return list(dict.fromkeys(w for w in ws if w not in vocab)), sum(w in vocab for w in ws)


def note(prompt: str, vocabulary) -> str | None:
    """What to tell a person about the prompt's words, or None when the model knows them all."""
    missing, known = unseen(prompt, vocabulary)
    if not missing:
        return None
    if known == 0:
        return "no word of this prompt is one the model was trained on (English motion captions): it will guess"
    quoted = [f"'{w}'" for w in missing]
    listed = quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]
    return f"the model has not seen {listed}; it will guess"


def main(argv: list[str] | None = None) -> int:
    """Writes DATA's train vocabulary into an exported manifest (validated before it is written)."""
    from attt2m import manifest as manifest_mod

    ap = argparse.ArgumentParser(prog="python -m attt2m.data.vocabulary", description=main.__doc__)
    ap.add_argument("--data", required=True, help="the dataset the model was trained on")
    ap.add_argument("--manifest", required=True, help="manifest.json to add text.vocabulary to")
    a = ap.parse_args(argv)
    path = Path(a.manifest)
    m = json.loads(path.read_text(encoding="utf-8"))
    m["text"]["vocabulary"] = training_vocabulary(a.data)
    manifest_mod.validate(m, str(path))
    path.write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
    print(f"{path}: text.vocabulary = {len(m['text']['vocabulary'])} word forms from {a.data}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
