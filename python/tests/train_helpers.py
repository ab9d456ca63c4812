"""A tiny synthetic dataset in the HumanML3D layout for the training tests (random smooth features)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

CAPTIONS = ["a person walks forward", "someone waves the left hand", "a man jumps up and down",
            "a person turns around", "the person kicks with the right foot", "a person sits down"]


def write_dataset(root: Path, D: int = 263, n: int = 8, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    for sub in ("new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    names = [f"{i:06d}" for i in range(n)]
    feats = []
    for i, name in enumerate(names):
        T = int(rng.integers(40, 90))
        f = (np.cumsum(rng.normal(size=(T, D)), 0) / 10).astype(np.float32)
        np.save(root / "new_joint_vecs" / f"{name}.npy", f)
        feats.append(f)
        caps = [CAPTIONS[i % len(CAPTIONS)], CAPTIONS[(i + 1) % len(CAPTIONS)]]
        lines = [f"{c}#{' '.join(w + '/NOUN' for w in c.split())}#0.0#0.0" for c in caps]
        lines.append(f"{CAPTIONS[(i + 2) % len(CAPTIONS)]}#x/NOUN#0.5#1.5")        # a timed segment
        (root / "texts" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    allf = np.concatenate(feats)
    np.save(root / "Mean.npy", allf.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (allf.std(0) + 1e-3).astype(np.float32))
    (root / "train.txt").write_text("\n".join(names[:6]) + "\n")
    (root / "val.txt").write_text("\n".join(names[6:]) + "\n")
    (root / "test.txt").write_text("\n".join(names[6:]) + "\n")
    return root


def generated_windows(t, where, codes, M: int):
    """The windows of a vq Trainer's batch that its generator wrote (`generated_codes`), each as
    (b, k0, the clip's true codes at the window's phase (L,), word features (1, N, 384), sentence
    (1, 384)); asserts that the windows past the generator's max_codes kept the encoder's codes (-1)."""
    import torch

    fpc = t.model.frames_per_code
    for b, (i, s, c) in enumerate(where.tolist()):
        k0 = s // fpc
        if k0 + M > t.generator.cfg.max_codes:
            assert (codes[b] == -1).all()
            continue
        clip = torch.from_numpy(t.train_data.motions[i][s % fpc:])
        with torch.no_grad():
            true = t.model.encode(clip[: len(clip) // fpc * fpc][None])[0]
        w, sv = (torch.from_numpy(a)[None] for a in t.text[t.train_data.entries[i].captions[c].text])
        yield b, k0, true, w, sv
