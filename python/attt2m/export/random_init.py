"""Random-init checkpoints in `attt2m train`'s format (what `attt2m.training.checkpoint.load_vq/load_gpt` read), for
the parity tests and for a development export before a trained model exists:

    .venv/bin/python -m attt2m.export.random_init --preset tiny --out /tmp/rand
    .venv/bin/python -m attt2m.export --gpt /tmp/rand/gpt --out public/models

The VQ codebook is filled with N(0, 1) rows (an untrained EMA codebook is all zeros, which would
decode every code to the same frames); Mean/Std are HumanML3D-like: mean 0, std in [0.5, 1.5).
`--residual-layers R` (with `--residual-codebook-size`): a residual VQ-VAE (its residual codebooks
N(0, 1) too) and a residual generator in OUT/residual (the preset's, with the VQ's sizes; its weights
spread by N(0, 0.1) so that its passes' logits differ by position and layer), for
`attt2m export --residual OUT/residual`.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch


def write_random_checkpoints(out: str | Path, preset_name: str = "tiny", seed: int = 0,
                             max_codes: int | None = None, decoder_text_dim: int = 0,
                             cond_drop: float = 0.0, residual_layers: int = 0, residual_codebook_size: int = 0,
                             residual_cond_drop: float = 0.0, residual_word_attention: bool = True) -> tuple[Path, Path]:
    """decoder_text_dim > 0: a VQ decoder that reads the caption, its FiLM layers random too.
    cond_drop > 0: recorded as the generator's training share of empty captions, so its export
    samples with guidance (the weights are random either way). residual_layers > 0: a residual
    VQ-VAE and OUT/residual/ckpt.pt, a residual generator for it (`residual_cond_drop` recorded as
    its cond_drop). -> the vq and gpt run folders."""
    from attt2m.models.config import preset, to_dict
    from attt2m.models.gla import GLATransformer
    from attt2m.motion.skeleton import get_skeleton
    from attt2m.training.checkpoint import CKPT
    from attt2m.models.vqvae import VQVAE

    out = Path(out)
    torch.manual_seed(seed)
    vq_cfg, gpt_cfg = preset("vq", preset_name), preset("gpt", preset_name)
    gpt_cfg.model.codebook_size = vq_cfg.model.codebook_size
    if max_codes is not None:
        gpt_cfg.model.max_codes = max_codes
    vq_cfg.model.decoder_text_dim = decoder_text_dim
    vq_cfg.model.residual_layers = residual_layers
    vq_cfg.model.residual_codebook_size = residual_codebook_size
    gpt_cfg.cond_drop = cond_drop
    skel = get_skeleton(vq_cfg.model.skeleton)
    vq = VQVAE(vq_cfg.model, skel)
    with torch.no_grad():
        for q in vq.quantizers:                    # the base codebook, then any residual ones
            q.codebook.normal_()
            q.initted.fill_(True)
        if vq.reads_sentence:                     # zero-initialised FiLM would not read the caption
            for f in vq.decoder.film.out:
                f.weight.normal_(std=0.1)
    rng = np.random.default_rng(seed)
    mean = np.zeros(skel.feature_dim, np.float32)
    std = (0.5 + rng.random(skel.feature_dim)).astype(np.float32)
    gpt = GLATransformer(gpt_cfg.model)
    vq_path, gpt_path = out / "vq" / CKPT, out / "gpt" / CKPT
    vq_path.parent.mkdir(parents=True, exist_ok=True)
    gpt_path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"stage": "vq", "config": to_dict(vq_cfg), "model": vq.state_dict(), "step": 0,
                "mean": mean, "std": std, "skeleton": skel.name}, vq_path)
    torch.save({"stage": "gpt", "config": to_dict(gpt_cfg), "model": gpt.state_dict(), "step": 0,
                "mean": mean, "std": std, "skeleton": skel.name, "vq": str(vq_path.parent.resolve())}, gpt_path)
    if residual_layers:
        from attt2m.models.residual import ResidualTransformer

        res_cfg = preset("residual", preset_name)
        res_cfg.model.codebook_size = vq_cfg.model.codebook_size
        res_cfg.model.residual_codebook_size = residual_codebook_size or vq_cfg.model.codebook_size
        res_cfg.model.residual_layers = residual_layers
        res_cfg.model.max_codes = max(res_cfg.model.max_codes, gpt_cfg.model.max_codes)
        res_cfg.model.word_attention = residual_word_attention
        res_cfg.cond_drop = residual_cond_drop
        res = ResidualTransformer(res_cfg.model)
        with torch.no_grad():                     # a fresh init's 0.02 weights give near-uniform logits
            for p in res.parameters():
                p.add_(torch.randn_like(p) * 0.1)
        res_path = out / "residual" / CKPT
        res_path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"stage": "residual", "config": to_dict(res_cfg), "model": res.state_dict(), "step": 0,
                    "vq": str(vq_path.parent.resolve())}, res_path)
    return vq_path.parent, gpt_path.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m attt2m.export.random_init", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="writes OUT/vq/ckpt.pt and OUT/gpt/ckpt.pt")
    ap.add_argument("--preset", default="tiny", help="attt2m.models.config preset: tiny | cpu | paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-codes", type=int, default=None, help="override the preset's max_codes")
    ap.add_argument("--decoder-text-dim", type=int, default=0, help="a VQ decoder that reads the caption (384)")
    ap.add_argument("--cond-drop", type=float, default=0.0, help="record a cond_drop: the export samples with guidance")
    ap.add_argument("--residual-layers", type=int, default=0,
                    help="R > 0: a residual VQ-VAE and OUT/residual, a residual generator for it")
    ap.add_argument("--residual-codebook-size", type=int, default=0, help="K_res (0: the base codebook's K)")
    ap.add_argument("--residual-cond-drop", type=float, default=0.0, help="the residual generator's recorded cond_drop")
    ap.add_argument("--no-residual-word-attention", dest="residual_word_attention", action="store_false",
                    help="a residual generator without cross-attention to the words")
    a = ap.parse_args(argv)
    vq, gpt = write_random_checkpoints(a.out, a.preset, a.seed, a.max_codes, a.decoder_text_dim, a.cond_drop,
                                       a.residual_layers, a.residual_codebook_size, a.residual_cond_drop,
                                       a.residual_word_attention)
    print(f"{vq}\n{gpt}" + (f"\n{Path(a.out) / 'residual'}" if a.residual_layers else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
