"""Stage 2 training: the GLA generator (paper Sec. 3.3), `attt2m train gpt`.

The training motions (attt2m.data.readers entries, <= 196 frames; timed captions are sub-clip
entries) are tokenised by the frozen VQ-VAE once (RUN/codes_SPLIT.pt) at `phases` of the four
4-frame phases (augmentation); a training sample is one caption of an entry and one phase. The
loss is the next code's cross-entropy over [codes, end] with T2M-GPT's input corruption (`pkeep`).
Not in the paper: `cond_drop` trains the empty caption of classifier-free guidance; `teacher`
distils a guided generator's distribution into this one (KL divergence); `continuation_share`
trains continuing a prefix of codes under the next segment's caption (GPTData, continuation_items;
docs/models.md "Continuation"). Text features come from DATA/cache/text_minilm.npz (built on first
use, see attt2m.data.text)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from attt2m.data.text import attribute_free, caption_batch
from attt2m.training.loop import Trainer, data_fingerprint, load_split
from attt2m.training.vq import tokenise


class GPTData:
    """(caption, code sequence) pairs; the batch of a step is a function of (seed, step).

    Continuation (not in the paper; `TrainGPTConfig.continuation_share` > 0, with `continuations`
    from `continuation_items`): each sample is, with that probability, a prefix of codes (the end
    of a segment of a sequence motion), the end token (the segment ended there), then the next
    segment's codes and end, given that segment's timed caption. The prefix and its end token sit
    in the sequence where earlier codes do (positions 1..L+1), so the batch also gives each row's
    prefix length L + 1 and the loss leaves those positions out. At share 0 no draw is added: the
    batches (and losses) are the ones before continuation existed.

    Attribute masking (not in the paper; `TrainGPTConfig.attribute_mask_share` > 0): each sample's
    sentence feature is, with that probability, the one of its caption without the attribute
    phrases (`attribute_free`: speed, repetitions, direction, path, side), its words unchanged, so
    the attributes have to come through the motion-word cross-attention. At 0 no draw is added.
    With `caption_sentence_too` the batch ends with every sample's own caption's sentence feature
    (B, 384) as well, for a teacher that reads the whole caption (`teacher_reads_caption`)."""

    def __init__(self, items, text_cache, cfg_model, continuations=None, share: float = 0.0,
                 attribute_mask: float = 0.0, caption_sentence_too: bool = False):
        self.items, self.text, self.cfg = items, text_cache, cfg_model
        self.cont, self.share = continuations or [], float(share)
        self.attribute_mask = float(attribute_mask)
        self.caption_sentence_too = caption_sentence_too
        if not self.items:
            raise ValueError("GPT data: no (caption, codes) pairs")

    def batch(self, gen: torch.Generator, B: int):
        K, end, pad, M = self.cfg.codebook_size, self.cfg.end_id, self.cfg.pad_id, self.cfg.max_codes
        target = torch.full((B, M + 1), pad, dtype=torch.long)             # codes, end, pad...
        prefix = torch.zeros(B, dtype=torch.long)                           # continuation: prefix codes per row
        feats, caps = [], []
        for b in range(B):
            if self.share > 0 and self.cont and float(torch.rand(1, generator=gen)) < self.share:
                phases, captions = self.cont[int(torch.randint(0, len(self.cont), (1,), generator=gen))]
                pre, codes = phases[int(torch.randint(0, len(phases), (1,), generator=gen))]
                cap = captions[int(torch.randint(0, len(captions), (1,), generator=gen))]
                seq = np.concatenate([pre, [end], codes]).astype(np.int64)  # len <= M (continuation_items)
                target[b, :len(seq)] = torch.from_numpy(seq)
                target[b, len(seq)] = end
                prefix[b] = len(pre) + 1                                   # the prefix and its end token
                feats.append(self.features(cap, gen))
                caps.append(cap)
                continue
            phases, captions = self.items[int(torch.randint(0, len(self.items), (1,), generator=gen))]
            codes = phases[int(torch.randint(0, len(phases), (1,), generator=gen))][:M]   # clips <= 196 frames
            cap = captions[int(torch.randint(0, len(captions), (1,), generator=gen))]
            target[b, :len(codes)] = torch.from_numpy(codes.astype(np.int64))
            target[b, len(codes)] = end
            feats.append(self.features(cap, gen))
            caps.append(cap)
        out = (target, *caption_batch(feats))                               # + sentence, words, word_mask
        if self.share > 0:
            out += (prefix,)                                                # + prefix
        if self.caption_sentence_too:                                       # + the captions' own sentences (B, 384)
            out += (torch.from_numpy(np.stack([self.text[c][1] for c in caps]).astype(np.float32)),)
        return out

    def features(self, cap: str, gen: torch.Generator):
        """(words (N, 384), sentence (384,)) of a caption; the sentence attribute-free at attribute_mask."""
        if self.attribute_mask > 0 and float(torch.rand(1, generator=gen)) < self.attribute_mask:
            return self.text[cap][0], self.text[attribute_free(cap)][1]
        return self.text[cap]


def timed_spans(entry, fps: float) -> list[tuple[int, int, list[str]]]:
    """The distinct timed spans of a whole-clip entry as the readers cut them: (first frame, end
    frame, captions), in time order."""
    spans: dict = {}
    for c in entry.timed:
        a, b = int(c.start * fps), min(int(c.end * fps), len(entry.features))
        spans.setdefault((a, b), []).append(c.text)
    return [(a, b, caps) for (a, b), caps in sorted(spans.items())]


def continuation_items(entries, phase_codes, fps: float, fpc: int, phases: int, max_codes: int,
                       prefix_codes: int = 12, tolerance: int = 2):
    """Continuation samples of whole-clip entries whose timed spans follow one another (the
    corpus's "then" motions: segment 1 from the start, segment 2 from where it ends; a HumanML3D
    clip's consecutive timed captions alike, within `tolerance` frames): for every pair of
    consecutive spans (s, s+1), each phase gives the prefix = the clip's codes of the last
    <= prefix_codes codes of span s (up to where span s+1 begins) and the target = the clip's codes
    of span s+1; captions = span s+1's timed captions. A prefix is shortened so that prefix + its
    end token + target <= max_codes (what the position embedding holds); a pair without a code on
    either side is left out. `phase_codes[i]`: the code arrays of entries[i] at the offsets k * fpc // phases
    (attt2m.training.vq.tokenise), code j covering frames [offset + fpc j, offset + fpc (j + 1)).
    -> [([(prefix, target) per phase], captions)]."""
    offsets = [k * fpc // phases for k in range(phases)]
    out = []
    for e, codes in zip(entries, phase_codes):
        spans = timed_spans(e, fps)
        for (a0, b0, _), (a1, b1, caps) in zip(spans, spans[1:]):
            if abs(a1 - b0) > tolerance or a0 >= b0 or a1 >= b1:
                continue
            pairs = []
            for off, c in zip(offsets, codes):
                k0 = int(np.floor((a1 - off) / fpc + 0.5))                  # span s+1's first code
                k1 = min(len(c), int(np.floor((b1 - off) / fpc + 0.5)))
                n = k1 - k0
                L = min(prefix_codes, k0, max_codes - 1 - n)
                if n >= 1 and L >= 1:
                    pairs.append((c[k0 - L:k0], c[k0:k1]))
            if pairs:
                out.append((pairs, caps))
    return out


def take_global_layers(state: dict, keep: str, n_layer_global: int, source, field: str = "init_global_layers") -> dict:
    """A state dict with only the blocks (`blocks.i.`: Trans_global's, or the residual generator's)
    listed in `keep` ("0,3"), renumbered 0, 1, ...: a shallower model's start from a deeper one
    (`--init RUN --set n_layer_global=2 --set init_global_layers=0,3`)."""
    try:
        idx = [int(t) for t in keep.split(",")]
    except ValueError:
        raise ValueError(f"{field} {keep!r}: expected block numbers like 0,3") from None
    have = 1 + max((int(k.split(".")[1]) for k in state if k.startswith("blocks.")), default=-1)
    if len(idx) != n_layer_global or len(set(idx)) != len(idx) or not all(0 <= i < have for i in idx):
        raise ValueError(f"{field} {keep!r}: needs {n_layer_global} distinct blocks of the {have} in {source}")
    out = {k: v for k, v in state.items() if not k.startswith("blocks.")}
    for k, v in state.items():
        if k.startswith("blocks.") and int(k.split(".")[1]) in idx:
            rest = k.split(".", 2)[2]
            out[f"blocks.{idx.index(int(k.split('.')[1]))}.{rest}"] = v
    return out



class GPTTrainer(Trainer):
    stage = "gpt"

    def setup(self):
        from attt2m.models.gla import GLATransformer

        cfg, args = self.cfg, self.args
        vq_meta = self.code_source(lambda c, _: {"codebook_size": c["model"]["codebook_size"]})
        if not 0.0 <= cfg.attribute_mask_share <= 1.0:
            raise ValueError(f"attribute_mask_share {cfg.attribute_mask_share}: expected a share in [0, 1]")
        text = self.text_cache(attribute_free_too=cfg.attribute_mask_share > 0)   # attribute-free forms too
        torch.manual_seed(cfg.seed)
        self.model = GLATransformer(cfg.model).to(self.device)
        if getattr(args, "init", None):
            self.init_from(args.init)
        self.teacher = self.load_teacher() if cfg.teacher else None
        share = cfg.continuation_share
        if not 0.0 <= share < 1.0:
            raise ValueError(f"continuation_share {share}: expected a share in [0, 1)")
        cont = self.continuations("train", vq_meta) if share else None
        if share and not cont:
            raise ValueError(f"continuation_share {share}: {self.data_dir}/train has no clip with consecutive timed "
                             "captions to continue (build the corpus with this version of attt2m corpus build)")
        if cfg.teacher_reads_caption and not (cfg.teacher and cfg.attribute_mask_share > 0):
            raise ValueError("teacher_reads_caption: needs a teacher and attribute_mask_share > 0")
        self.train_data = GPTData(self.codes("train", vq_meta), text, cfg.model, cont, share, cfg.attribute_mask_share,
                                  caption_sentence_too=cfg.teacher_reads_caption)
        self.val_data = self._maybe(lambda: GPTData(self.codes("val", vq_meta), text, cfg.model,
                                                    self.continuations("val", vq_meta) if share else None, share,
                                                    caption_sentence_too=cfg.teacher_reads_caption))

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
        """The split tokenised by the VQ-VAE, cached in OUT/codes_{split}.pt keyed by the VQ's weights (their digest,
        wherever the run lies) + data."""
        key = f"{vq_meta['weights']}:{self.data_dir.resolve()}:{data_fingerprint(self.data_dir, split)}:{self.cfg.phases}"

        def make():
            entries = load_split(self.data_dir, split, self.skel)
            if self.rank == 0:
                print(f"[train] tokenising {len(entries)} {split} entries x {self.cfg.phases} phases with the VQ-VAE ...",
                      file=sys.stderr, flush=True)
            return tokenise(self.vq, entries, self.mean, self.std, self.device, self.cfg.phases)
        return self.cached(self.out / f"codes_{split}.pt", key, make)

    def continuations(self, split, vq_meta):
        """The split's continuation samples (`continuation_items`), cached in
        OUT/continuation_{split}.pt keyed as the codes are."""
        from attt2m.models.sample import PREFIX_CODES

        cfg = self.cfg
        key = (f"{vq_meta['weights']}:{self.data_dir.resolve()}:{data_fingerprint(self.data_dir, split)}:"
               f"{cfg.phases}:{cfg.model.max_codes}:{PREFIX_CODES}")

        def make():
            fpc = self.vq.frames_per_code
            entries = [e for e in load_split(self.data_dir, split, self.skel)
                       if e.name == e.clip and len(e.timed) and len(e.features) >= 2 * fpc]
            if not entries:
                return []
            codes = [ph for ph, _ in tokenise(self.vq, entries, self.mean, self.std, self.device, cfg.phases)]
            items = continuation_items(entries, codes, self.skel.fps, fpc, cfg.phases, cfg.model.max_codes, PREFIX_CODES)
            if self.rank == 0:
                print(f"[train] {len(items)} {split} continuations from {len(entries)} clips with timed captions",
                      file=sys.stderr, flush=True)
            return items
        return self.cached(self.out / f"continuation_{split}.pt", key, make)

    def loss(self, batch):
        from attt2m.models.gla import empty_condition, with_empty_condition

        target, sent, words, mask, *rest = (t.to(self.device) for t in batch)
        teacher_sent = rest.pop() if self.cfg.teacher_reads_caption else sent   # the batch's last: the captions' own
        inp = target[:, :-1]
        if rest:                                                             # continuation: the prefix codes are
            pos = torch.arange(target.shape[1], device=target.device)        # inputs only, no loss on them
            target = torch.where(pos[None] < rest[0][:, None], self.cfg.model.pad_id, target)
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
            z = self.teacher(torch.cat([inp, inp]), *with_empty_condition(teacher_sent, words, mask))
            z_c, z_u = z.chunk(2)                                            # (B, M+1, K+1) each
            log_p = F.log_softmax(z_u + self.cfg.teacher_guidance * (z_c - z_u), dim=-1)
        kl = (log_p.exp() * (log_p - F.log_softmax(logits, dim=-1))).sum(-1)  # KL(teacher || student) (B, M+1)
        kl = (kl * real).sum() / real.sum().clamp(min=1)
        return kl, {"loss": float(kl.detach()), "ce": float(ce.detach()), "acc": float(acc)}
