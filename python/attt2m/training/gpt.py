"""Stage 2 training: the GLA generator (paper Sec. 3.3), `attt2m train gpt`.

The training motions (attt2m.data.readers entries, <= 196 frames; timed captions are sub-clip
entries) are tokenised by the frozen VQ-VAE once (RUN/codes_SPLIT.pt) at `phases` of the four
4-frame phases (augmentation); a training sample is one caption of an entry and one phase. The
loss is the next code's cross-entropy over [codes, end] with T2M-GPT's input corruption (`pkeep`).
Not in the paper: `cond_drop` trains the empty caption of classifier-free guidance; `teacher`
distils a guided generator's distribution into this one (KL divergence). Text features come from
DATA/cache/text_minilm.npz (built on first use, see attt2m.data.text)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F

from attt2m.data.text import caption_batch
from attt2m.training.checkpoint import load_vq, refuse_decoder_only
from attt2m.training.loop import Trainer, data_fingerprint, load_split
from attt2m.training.vq import tokenise


class GPTData:
    """(caption, code sequence) pairs; the batch of a step is a function of (seed, step)."""

    def __init__(self, items, text_cache, cfg_model):
        self.items, self.text, self.cfg = items, text_cache, cfg_model
        if not self.items:
            raise ValueError("GPT data: no (caption, codes) pairs")

    def batch(self, gen: torch.Generator, B: int):
        K, end, pad, M = self.cfg.codebook_size, self.cfg.end_id, self.cfg.pad_id, self.cfg.max_codes
        target = torch.full((B, M + 1), pad, dtype=torch.long)             # codes, end, pad...
        feats = []
        for b in range(B):
            phases, captions = self.items[int(torch.randint(0, len(self.items), (1,), generator=gen))]
            codes = phases[int(torch.randint(0, len(phases), (1,), generator=gen))][:M]   # clips <= 196 frames
            cap = captions[int(torch.randint(0, len(captions), (1,), generator=gen))]
            target[b, :len(codes)] = torch.from_numpy(codes.astype(np.int64))
            target[b, len(codes)] = end
            feats.append(self.text[cap])
        return (target, *caption_batch(feats))                            # + sentence, words, word_mask


def take_global_layers(state: dict, keep: str, n_layer_global: int, source) -> dict:
    """A generator state dict with only the Trans_global blocks listed in `keep` ("0,3"), renumbered
    0, 1, ...: a shallower model's start from a deeper one (`--init RUN --set n_layer_global=2
    --set init_global_layers=0,3`)."""
    try:
        idx = [int(t) for t in keep.split(",")]
    except ValueError:
        raise ValueError(f"init_global_layers {keep!r}: expected block numbers like 0,3") from None
    have = 1 + max((int(k.split(".")[1]) for k in state if k.startswith("blocks.")), default=-1)
    if len(idx) != n_layer_global or len(set(idx)) != len(idx) or not all(0 <= i < have for i in idx):
        raise ValueError(f"init_global_layers {keep!r}: needs {n_layer_global} distinct blocks of the {have} in {source}")
    out = {k: v for k, v in state.items() if not k.startswith("blocks.")}
    for k, v in state.items():
        if k.startswith("blocks.") and int(k.split(".")[1]) in idx:
            rest = k.split(".", 2)[2]
            out[f"blocks.{idx.index(int(k.split('.')[1]))}.{rest}"] = v
    return out



class GPTTrainer(Trainer):
    stage = "gpt"

    def setup(self):
        from attt2m.motion.skeleton import get_skeleton

        cfg, args = self.cfg, self.args
        from attt2m.models.gla import GLATransformer
        from attt2m.data.text import ensure_cache

        self.vq, vq_meta = load_vq(args.vq, self.device)
        refuse_decoder_only(vq_meta["decoder_only"], "--vq", vq_meta["path"])   # its encoder would tokenise the clips
        K = vq_meta["config"]["model"]["codebook_size"]
        if K != cfg.model.codebook_size:                      # the generator must speak the VQ's codes
            if self.rank == 0:
                print(f"[train] codebook_size {cfg.model.codebook_size} -> {K} (from the VQ checkpoint)", file=sys.stderr)
            cfg.model.codebook_size = K
        self.skel = get_skeleton(vq_meta["config"]["model"]["skeleton"])
        self.mean, self.std = vq_meta["mean"], vq_meta["std"]
        text = ensure_cache(self.data_dir) if self.rank == 0 else None
        if self.world > 1:
            dist.barrier()
            text = text or ensure_cache(self.data_dir)
        torch.manual_seed(cfg.seed)
        self.model = GLATransformer(cfg.model).to(self.device)
        if getattr(args, "init", None):
            self.init_from(args.init)
        self.teacher = self.load_teacher() if cfg.teacher else None
        self.train_data = GPTData(self.codes("train", vq_meta), text, cfg.model)
        self.val_data = self._maybe(lambda: GPTData(self.codes("val", vq_meta), text, cfg.model))

    def init_state(self, ck: dict, path) -> dict:
        if self.cfg.init_global_layers:
            return take_global_layers(ck["model"], self.cfg.init_global_layers, self.cfg.model.n_layer_global, path)
        return ck["model"]

    def extra_state(self) -> dict:
        return {"vq": str(Path(self.args.vq).resolve())}

    def load_teacher(self):
        """Guidance distillation: the frozen generator (trained with cond_drop) whose guided
        next-code distribution this run learns."""
        from attt2m.models.sample import check_guidance

        cfg = self.cfg
        if cfg.cond_drop:
            raise ValueError(f"teacher {cfg.teacher}: a distillation run learns the guided distribution itself; "
                             f"cond_drop must be 0 (is {cfg.cond_drop})")
        teacher, meta = self.frozen_generator(cfg.teacher, "teacher")
        check_guidance(cfg.teacher_guidance, meta["config"].get("cond_drop", 0.0), f"teacher {meta['path']}",
                       "teacher_guidance")
        if self.rank == 0:
            print(f"[train] distilling {meta['path']} (step {meta['step']}) at guidance {cfg.teacher_guidance}",
                  file=sys.stderr)
        return teacher

    def codes(self, split, vq_meta):
        """The split tokenised by the VQ-VAE, cached in OUT/codes_{split}.pt keyed by VQ checkpoint + data."""
        key = f"{vq_meta['path']}:{vq_meta['step']}:{self.data_dir.resolve()}:{data_fingerprint(self.data_dir, split)}:{self.cfg.phases}"

        def make():
            entries = load_split(self.data_dir, split, self.skel)
            if self.rank == 0:
                print(f"[train] tokenising {len(entries)} {split} entries x {self.cfg.phases} phases with the VQ-VAE ...",
                      file=sys.stderr, flush=True)
            return tokenise(self.vq, entries, self.mean, self.std, self.device, self.cfg.phases)
        return self.cached(self.out / f"codes_{split}.pt", key, make)

    def loss(self, batch):
        from attt2m.models.gla import empty_condition, with_empty_condition

        target, sent, words, mask = (t.to(self.device) for t in batch)
        inp = target[:, :-1]
        if self.model.training:
            inp = self.model.corrupt(inp)
            if self.cfg.cond_drop:                                           # classifier-free guidance
                drop = torch.rand(sent.shape[0], device=sent.device) < self.cfg.cond_drop   # (B,)
                e_sent, e_words = empty_condition(sent, words)
                sent = torch.where(drop[:, None], e_sent, sent)
                words = torch.where(drop[:, None, None], e_words, words)
        logits = self.net(inp, sent, words, mask)                            # (B, M+1, K+1)
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), target.reshape(-1),
                             ignore_index=self.cfg.model.pad_id)
        real = target != self.cfg.model.pad_id                               # (B, M+1)
        acc = ((logits.argmax(-1) == target) & real).sum().float() / real.sum().clamp(min=1)
        if self.teacher is None:
            return ce, {"loss": float(ce.detach()), "acc": float(acc)}
        with torch.no_grad():                                                # the teacher's guided distribution
            z = self.teacher(torch.cat([inp, inp]), *with_empty_condition(sent, words, mask))
            z_c, z_u = z.chunk(2)                                            # (B, M+1, K+1) each
            log_p = F.log_softmax(z_u + self.cfg.teacher_guidance * (z_c - z_u), dim=-1)
        kl = (log_p.exp() * (log_p - F.log_softmax(logits, dim=-1))).sum(-1)  # KL(teacher || student) (B, M+1)
        kl = (kl * real).sum() / real.sum().clamp(min=1)
        return kl, {"loss": float(kl.detach()), "ce": float(ce.detach()), "acc": float(acc)}
