"""Checkpoints: the one place that reads and writes them (`attt2m train`'s RUN/ckpt.pt, the exporter's
and `from_onnx`'s rebuilt ones). A checkpoint is a dict with `stage` ("vq" | "gpt" | "residual"),
`config` (the training config as a dict), `model` (a state dict), `step`, and per stage: `mean` /
`std` / `skeleton` (vq), `vq` (gpt, residual: the VQ run it was trained on); a training run adds its optimizer,
scheduler and RNG states (attt2m.training.loop)."""
from __future__ import annotations

import hashlib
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


def state_digest(tensors, *arrays) -> str:
    """Named tensors [(name, tensor), ...] and plain arrays, hashed by value (names, dtypes, shapes and
    bytes): the same weights restored or copied to another folder or host give the same digest."""
    h = hashlib.sha256()
    for k, t in tensors:
        t = t.detach().cpu().contiguous()
        h.update(f"{k}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    for a in arrays:
        h.update(np.asarray(a, np.float32).tobytes())
    return h.hexdigest()[:16]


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


def vq_residual_sizes(vq_cfg) -> dict:
    """The code sizes of a VQ-VAE's layers, as a residual generator's config names them."""
    return {"codebook_size": vq_cfg.codebook_size,
            "residual_codebook_size": vq_cfg.residual_codebook_size or vq_cfg.codebook_size,
            "residual_layers": vq_cfg.residual_layers}


def check_residual(res_model, res_path: str, vq_model, vq_path: str, max_codes: int) -> None:
    """--residual must write the VQ-VAE's residual layers: the same K and K_res, its first n <= R
    layers (n < R: a model trained with `layers` n, which the VQ-VAE's `first_layers(n)` decodes),
    and positions for every code the generator writes; else a ValueError naming both checkpoints."""
    want = vq_residual_sizes(vq_model.cfg)
    if want["residual_layers"] < 1:
        raise ValueError(f"--residual {res_path}: the VQ-VAE {vq_path} has no residual layers (residual_layers 0): "
                         "its decoder reads the base codes only; export without --residual, or with a residual VQ-VAE")
    bad = [f"{k} {getattr(res_model.cfg, k)} != {v}" for k, v in want.items() if getattr(res_model.cfg, k) != v
           and not (k == "residual_layers" and 1 <= res_model.cfg.residual_layers < v)]
    if bad:
        raise ValueError(f"--residual {res_path}: {', '.join(bad)} of the VQ-VAE {vq_path} (a residual generator "
                         "writes its VQ-VAE's codes: train it with `attt2m train residual --vq` on this VQ)")
    if res_model.cfg.max_codes < max_codes:
        raise ValueError(f"--residual {res_path}: max_codes {res_model.cfg.max_codes} < the generator's {max_codes} "
                         "(a motion's every code needs a position)")
