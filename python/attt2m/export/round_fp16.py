"""Round trained checkpoints' weights to fp16 in place: what `--graph-weights fp16` stores in the
graphs, so the PyTorch checkpoint and the shipped ONNX files are one model and
`attt2m generate --checkpoint RUN` gives the shipped model's tokens.

    .venv/bin/python -m attt2m.export.round_fp16 runs/shipped/vq runs/shipped/gpt
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch

from attt2m.training.checkpoint import CKPT, atomic_save


def round_checkpoint(path) -> int:
    """Every float tensor of rank >= 2 of the model state (weights and buffers: what
    `quantize.round_weights_fp16` rounds) -> fp16 -> fp32. Returns how many changed."""
    p = Path(path)
    p = p / CKPT if p.is_dir() else p
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no checkpoint to round")
    ck = torch.load(p, weights_only=False, map_location="cpu")
    if "model" not in ck:
        raise ValueError(f"{p}: not an attt2m training checkpoint (no 'model' state)")
    n = 0
    for k, v in ck["model"].items():
        if v.is_floating_point() and v.dim() >= 2:
            r = v.half().float()
            n += int(not torch.equal(r, v))
            ck["model"][k] = r
    ck["weights"] = "fp16-rounded"
    atomic_save(ck, p)
    return n


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    for a in args:
        try:
            print(f"{a}: {round_checkpoint(a)} tensors rounded to fp16")
        except (FileNotFoundError, ValueError) as e:
            print(f"round_fp16: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
