"""What the diagnostics share: the command line of a run over a split's whole clips, and the clips."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Iterator

import numpy as np


def arguments(doc: str, n: int) -> argparse.ArgumentParser:
    """--models, --data, --split, -n (the first N whole clips; 0: all)."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--models", default=None, help="exported model folder (default: public/models)")
    ap.add_argument("--data", default="data/corpus")
    ap.add_argument("--split", default="test")
    ap.add_argument("-n", type=int, default=n, help="first N whole clips of the split (0: all)")
    return ap


def whole_clips(data: str | Path, split: str, n: int = 0) -> Iterator[tuple[int, np.ndarray, str]]:
    """(seed = the clip's index in SPLIT.txt, its features (T, D), its first caption) for the first n
    clips of 40-199 frames (n = 0: all)."""
    root = Path(data)
    names = [line.strip() for line in open(root / f"{split}.txt") if line.strip()]
    kept = 0
    for seed, name in enumerate(names):
        if n and kept >= n:
            return
        x = np.load(root / "new_joint_vecs" / f"{name}.npy")
        if not 40 <= len(x) < 200:
            continue
        kept += 1
        yield seed, x, (root / "texts" / f"{name}.txt").read_text(encoding="utf-8").splitlines()[0].split("#")[0]
