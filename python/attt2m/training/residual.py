"""The residual generator's training (models/residual.py; MoMask's residual transformer), `attt2m train residual`.

    attt2m train residual --data DIR --vq RUN/vq --out RUN/residual [--preset cpu|tiny] [--set ...]

The training motions are tokenised once by the frozen residual VQ-VAE (`VQVAE.encode_residual`:
codes (M, 1 + R) per motion, RUN/codes_SPLIT.pt, keyed by the VQ checkpoint and the data) at
`phases` of the four 4-frame phases, as the GLA's stage does (training/gpt.py). A sample is one
caption of an entry at one phase, and one layer r drawn uniformly in 1..R; the loss is the
cross-entropy of layer r's codes at every position of the motion, given the true layers 0..r-1.
`cond_drop` trains the empty caption (gla.empty_condition) for classifier-free guidance.
Validation scores every layer of every sample (`ce_r`, `acc_r`; `loss` their mean). A VQ-VAE
without residual layers is refused. `layers` n: the model learns the first n of the VQ-VAE's R
layers alone (every sample's r in 1..n), what an export with `--residual-layers n` decodes;
`init_blocks` with `--init` starts a shallower model from some blocks of a deeper one (its tables
of the layers past n dropped)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from attt2m.data.text import caption_batch
from attt2m.training.loop import Trainer, data_fingerprint, load_split
from attt2m.training.vq import tokenise


class ResidualData:
    """(caption, every layer's codes) pairs; the batch of a step is a function of (seed, step)."""

    def __init__(self, items, text_cache, cfg_model):
        self.items, self.text, self.cfg = items, text_cache, cfg_model
        if not self.items:
            raise ValueError("residual data: no (caption, codes) pairs")

    def batch(self, gen: torch.Generator, B: int):
        """-> codes (B, M, 1 + R) int64 (0 past a motion's end), code_mask (B, M) f32, layer (B,) int64
        in 1..R, and the captions' sentence (B, 384), words (B, N, 384), word_mask (B, N); M = the
        longest motion of the batch."""
        cfg = self.cfg
        rows, feats = [], []
        for _ in range(B):
            phases, captions = self.items[int(torch.randint(0, len(self.items), (1,), generator=gen))]
            rows.append(phases[int(torch.randint(0, len(phases), (1,), generator=gen))][:cfg.max_codes, :1 + cfg.residual_layers])
            feats.append(self.text[captions[int(torch.randint(0, len(captions), (1,), generator=gen))]])
        layer = torch.randint(1, cfg.residual_layers + 1, (B,), generator=gen)
        M = max(len(c) for c in rows)
        codes = torch.zeros(B, M, 1 + cfg.residual_layers, dtype=torch.long)
        mask = torch.zeros(B, M)
        for b, c in enumerate(rows):
            codes[b, :len(c)] = torch.from_numpy(c.astype(np.int64))
            mask[b, :len(c)] = 1.0
        return (codes, mask, layer, *caption_batch(feats))


def residual_sizes(vq_config: dict, path) -> dict:
    """The code sizes a residual generator of this VQ checkpoint's model speaks; its residual layers must exist."""
    m = vq_config["model"]
    R = int(m.get("residual_layers", 0))
    if R < 1:
        raise ValueError(f"--vq {path}: this VQ-VAE has no residual layers (residual_layers {R}), so there are no "
                         "residual codes to learn: train one with `attt2m train vq --set residual_layers=3`")
    K = int(m["codebook_size"])
    return {"codebook_size": K, "residual_codebook_size": int(m.get("residual_codebook_size", 0)) or K,
            "residual_layers": R}


class ResidualTrainer(Trainer):
    stage = "residual"

    def setup(self):
        from attt2m.models.residual import ResidualTransformer

        cfg, args = self.cfg, self.args
        vq_meta = self.code_source(residual_sizes)                     # the VQ's codes decide K, K_res, R
        R, n = cfg.model.residual_layers, cfg.layers
        if n:
            if not 1 <= n <= R:
                raise ValueError(f"layers {n}: the VQ-VAE {vq_meta['path']} has residual layers 1..{R}")
            cfg.model.residual_layers = n                              # the first n layers alone
        text = self.text_cache()
        torch.manual_seed(cfg.seed)
        self.model = ResidualTransformer(cfg.model).to(self.device)
        if getattr(args, "init", None):
            self.init_from(args.init)
        self.train_data = ResidualData(self.codes("train", vq_meta), text, cfg.model)
        self.val_data = self._maybe(lambda: ResidualData(self.codes("val", vq_meta), text, cfg.model))

    def init_state(self, ck: dict, path) -> dict:
        """--init's weights: the blocks `init_blocks` names (all by default), and the tables of the
        layers this model writes (the first n of a model that writes more)."""
        from attt2m.training.gpt import take_global_layers

        state = dict(ck["model"])
        n = self.cfg.model.residual_layers
        if "res_emb" in state and state["res_emb"].shape[0] > n:
            for k in ("res_emb", "res_bias", "layer_emb.weight"):
                state[k] = state[k][:n].clone()
        if self.cfg.init_blocks:
            state = take_global_layers(state, self.cfg.init_blocks, self.cfg.model.n_layer, path, "init_blocks")
        return state

    def extra_state(self) -> dict:
        return {"vq": str(Path(self.args.vq).resolve())}

    def codes(self, split, vq_meta):
        """The split's codes of every layer, cached in OUT/codes_{split}.pt keyed by VQ checkpoint + data."""
        key = (f"residual:{vq_meta['weights']}:{self.data_dir.resolve()}:"
               f"{data_fingerprint(self.data_dir, split)}:{self.cfg.phases}")

        def make():
            entries = load_split(self.data_dir, split, self.skel)
            if self.rank == 0:
                print(f"[train] tokenising {len(entries)} {split} entries x {self.cfg.phases} phases, "
                      f"{1 + self.vq.cfg.residual_layers} layers, with the VQ-VAE ...", file=sys.stderr, flush=True)
            return tokenise(self.vq, entries, self.mean, self.std, self.device, self.cfg.phases, residual=True)
        return self.cached(self.out / f"codes_{split}.pt", key, make)

    def layer_loss(self, layer, codes, mask, sent, words, word_mask):
        """Cross-entropy and accuracy of layer r's codes (one r per sample, layer (B,)) at the real positions."""
        logits = self.net(layer, codes, sent, words, word_mask, mask)              # (B, M, K_res)
        target = codes.gather(2, layer.view(-1, 1, 1).expand(-1, codes.shape[1], 1))[..., 0]   # (B, M)
        real = mask > 0
        ce = F.cross_entropy(logits[real], target[real])
        acc = (logits.argmax(-1) == target)[real].float().mean()
        return ce, acc

    def loss(self, batch):
        from attt2m.models.gla import empty_condition

        codes, mask, layer, sent, words, word_mask = (t.to(self.device) for t in batch)
        if self.model.training:
            if self.cfg.cond_drop:                                                 # classifier-free guidance
                drop = torch.rand(sent.shape[0], device=sent.device) < self.cfg.cond_drop   # (B,)
                e_sent, e_words = empty_condition(sent, words)
                sent = torch.where(drop[:, None], e_sent, sent)
                words = torch.where(drop[:, None, None], e_words, words)
            ce, acc = self.layer_loss(layer, codes, mask, sent, words, word_mask)
            return ce, {"loss": float(ce.detach()), "acc": float(acc)}
        metrics, total = {}, 0.0                                                   # validation: every layer
        for r in range(1, self.cfg.model.residual_layers + 1):
            ce, acc = self.layer_loss(torch.full_like(layer, r), codes, mask, sent, words, word_mask)
            metrics.update({f"ce_{r}": float(ce), f"acc_{r}": float(acc)})
            total += float(ce) / self.cfg.model.residual_layers
        return torch.tensor(total), {"loss": total, **metrics}
