"""Checkpoints: the one place that reads and writes them (`attt2m train`'s RUN/ckpt.pt, the exporter's
and `from_onnx`'s rebuilt ones). A checkpoint is a dict with `stage` ("vq" | "gpt" | "residual"),
`config` (the training config as a dict), `model` (a state dict), `step`, and per stage: `mean` /
`std` / `skeleton` (vq), `vq` (gpt, residual: the VQ run it was trained on); a training run adds its optimizer,
scheduler and RNG states (attt2m.training.loop)."""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import torch

from attt2m.models.config import TrainGPTConfig, TrainResidualConfig, TrainVQConfig, from_dict

CKPT = "ckpt.pt"


def atomic_save(obj, path: Path):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_checkpoint(path, device="cpu") -> dict:
    """torch.load of a checkpoint we wrote; a corrupt or foreign file -> ValueError naming it."""
    try:
        ck = torch.load(path, weights_only=False, map_location=device)
    except (RuntimeError, EOFError, OSError, ValueError, ImportError, AttributeError, pickle.UnpicklingError) as e:
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {' '.join(str(e).split())[:160]})") from None
    if not isinstance(ck, dict):
        raise ValueError(f"{path}: not an attt2m checkpoint (holds a {type(ck).__name__})")
    return ck


def open_checkpoint(path, stage: str, device="cpu"):
    """RUN dir or its ckpt.pt -> (path, checkpoint dict) of a `stage` ("vq" | "gpt" | "residual") run, else a clear error."""
    p = Path(path)
    p = p / CKPT if p.is_dir() else p
    if not p.exists():
        raise FileNotFoundError(f"{stage.upper()} checkpoint {p} not found (train it with `attt2m train {stage}`)")
    ck = read_checkpoint(p, device)
    if ck.get("stage") != stage:
        raise ValueError(f"{p}: not a {stage.upper()} checkpoint (stage {ck.get('stage')!r})")
    return p, ck


def refuse_decoder_only(reason: str | None, flag: str, path) -> None:
    """A VQ checkpoint from `from_onnx --decoder-only` (`reason` set) must not tokenise or start a run."""
    if reason:
        raise ValueError(f"{flag} {path}: a decoder-only checkpoint ({reason}): its encoder does not give the "
                         "model's codes; use the VQ run that trained them")


def load_vq(path, device="cpu"):
    """A trained VQ-VAE from RUN/vq (or its ckpt.pt), frozen. -> (model, meta {config, mean, std, step, path})."""
    from attt2m.motion.skeleton import get_skeleton
    from attt2m.models.vqvae import VQVAE

    p, ck = open_checkpoint(path, "vq", device)
    cfg = from_dict(TrainVQConfig, ck["config"])
    m = VQVAE(cfg.model, get_skeleton(cfg.model.skeleton)).to(device)
    m.load_state_dict(ck["model"])
    m.eval()
    for q in m.parameters():
        q.requires_grad_(False)
    return m, {"config": ck["config"], "mean": np.asarray(ck["mean"], np.float32),
               "std": np.asarray(ck["std"], np.float32), "step": ck["step"], "path": str(p.resolve()),
               "decoder_only": ck.get("decoder_only")}             # from_onnx --decoder-only: not to tokenise with


def load_gpt(path, device="cpu"):
    from attt2m.models.gla import GLATransformer

    p, ck = open_checkpoint(path, "gpt", device)
    cfg = from_dict(TrainGPTConfig, ck["config"])
    m = GLATransformer(cfg.model).to(device)
    m.load_state_dict(ck["model"])
    return m.eval(), {"config": ck["config"], "step": ck["step"], "path": str(p.resolve()), "vq": ck.get("vq")}


def load_residual(path, device="cpu"):
    """A trained residual generator from RUN/residual (or its ckpt.pt), in eval mode.
    -> (model, meta {config, step, path, vq})."""
    from attt2m.models.residual import ResidualTransformer

    p, ck = open_checkpoint(path, "residual", device)
    cfg = from_dict(TrainResidualConfig, ck["config"])
    m = ResidualTransformer(cfg.model).to(device)
    m.load_state_dict(ck["model"])
    return m.eval(), {"config": ck["config"], "step": ck["step"], "path": str(p.resolve()), "vq": ck.get("vq")}
