"""Stage 1 training: the BPST VQ-VAE (paper Sec. 3.2, Eq. 3-4), `attt2m train vq`.

Windows of `window` frames from the training motions, normalised by the dataset's Mean / Std. A
short autoencoder warm-up (`ae_warmup` steps without the codebook), then the codebook; after
`steps`, `decoder_steps` more train the decoder alone on the frozen codes (not in the paper: a
decoder that reads the caption, `decoder_text_dim`, learns there; `generator`: a share of the
windows is decoded from a trained generator's codes, so the decoder meets what it will be given).
With residual layers (`VQConfig.residual_layers`) the loss sums every layer's commitment, quantizer
dropout runs in the joint steps, and the metrics add each layer's `perplexity_r` and `layers_kept`."""
from __future__ import annotations

import sys

import numpy as np
import torch
import torch.distributed as dist

from attt2m.data.text import caption_batch
from attt2m.training.checkpoint import state_digest
from attt2m.training.loop import Trainer, data_fingerprint, load_split, total_steps


class VQData:
    """Normalised training windows and, for a decoder that reads the caption (`text` given), one
    random caption's sentence feature per window; the batch of a step is a function of (seed, step).
    `where=True`: the batch also says where each window is from, (B, 3) = (motion, first frame, caption)."""

    def __init__(self, root, split, skel, window: int, mean, std, text=None, where: bool = False):
        entries = [e for e in load_split(root, split, skel) if len(e.features) >= window]
        if not entries:
            raise ValueError(f"{root}: no {split} motion has >= {window} frames (window)")
        self.entries, self.where = entries, where
        self.motions = [((e.features - mean) / std).astype(np.float32) for e in entries]
        self.sentences = None
        if text is not None:
            bare = [e.name for e in entries if not e.captions]
            if bare:
                raise ValueError(f"{root}: {split} motion(s) {bare[:5]} have no caption, and the decoder reads one")
            self.sentences = [np.stack([text[c.text][1] for c in e.captions]) for e in entries]   # (n_caps, S)
        self.window = window

    def batch(self, gen: torch.Generator, B: int):
        idx = torch.randint(0, len(self.motions), (B,), generator=gen).tolist()
        out, sents, where = [], [], []
        for i in idx:
            m = self.motions[i]
            s = int(torch.randint(0, len(m) - self.window + 1, (1,), generator=gen))
            out.append(m[s:s + self.window])
            c = -1
            if self.sentences is not None:
                caps = self.sentences[i]
                c = int(torch.randint(0, len(caps), (1,), generator=gen))
                sents.append(caps[c])
            where.append((i, s, c))
        x = torch.from_numpy(np.stack(out))                               # (B, window, D)
        if self.sentences is None:
            return x
        sents = torch.from_numpy(np.stack(sents))                         # (B, S)
        return (x, sents, torch.tensor(where)) if self.where else (x, sents)


@torch.no_grad()
def tokenise(vq, entries, mean, std, device, phases: int = 4, batch: int = 64, residual: bool = False) -> list:
    """-> items: (code arrays at `phases` frame offsets in 0..3, [captions]) per entry (sub-clips are
    entries). Windows of equal length are encoded together (no padding: codes do not depend on batching).
    `residual`: every layer's codes, arrays (M, 1 + R) (`VQVAE.encode_residual`), instead of the base codes (M,)."""
    vq.eval()
    fpc = vq.frames_per_code
    if not 1 <= phases <= fpc:
        raise ValueError(f"phases must be 1..{fpc}, got {phases}")
    offsets = [k * fpc // phases for k in range(phases)]
    jobs = []                                                        # (entry index, phase, frames)
    for i, e in enumerate(entries):
        x = ((e.features - mean) / std).astype(np.float32)
        for ph in [o for o in offsets if len(x) - o >= fpc]:
            part = x[ph:]
            jobs.append((i, ph, part[:len(part) // fpc * fpc]))
    codes: dict = {}
    by_len: dict = {}
    for j, (_, _, part) in enumerate(jobs):
        by_len.setdefault(len(part), []).append(j)
    for idx in by_len.values():
        for c in range(0, len(idx), batch):
            chunk = idx[c:c + batch]
            xb = torch.from_numpy(np.stack([jobs[j][2] for j in chunk])).to(device)
            out = (vq.encode_residual(xb) if residual else vq.encode(xb)).cpu().numpy().astype(np.int16)
            for j, row in zip(chunk, out):
                codes[j] = row
    items: dict = {}
    for j, (i, ph, _) in enumerate(jobs):
        items.setdefault(i, []).append(codes[j])
    return [(items[i], [c.text for c in entries[i].captions]) for i in sorted(items)]



class VQTrainer(Trainer):
    stage = "vq"
    # a decoder that now reads the caption: FiLM starts at zero; residual layers added to a trained VQ-VAE:
    # their codebooks are seeded at their first quantised step
    new_at_init = ("decoder.film.", "residual_quantizers.")

    def setup(self):
        from attt2m.data.readers import read_mean_std
        from attt2m.motion.skeleton import get_skeleton

        cfg, args = self.cfg, self.args
        self.skel = get_skeleton(cfg.model.skeleton)
        self.mean, self.std = (a.astype(np.float32) for a in read_mean_std(self.data_dir))
        ck = self.own_checkpoint                          # resume: the run normalises as it always did
        if ck is not None:                                # (a finished run trains nothing: any data will do)
            self.adopt_normalisation(ck, f"the run {self.out}", done=int(ck["step"]) >= total_steps(cfg))
        if self.mean.shape != (self.skel.feature_dim,):
            raise ValueError(f"{self.data_dir}/Mean.npy has shape {self.mean.shape}, skeleton "
                             f"{self.skel.name} needs ({self.skel.feature_dim},): pass --set skeleton=kit?")
        from attt2m.models.vqvae import VQVAE

        self.model = VQVAE(cfg.model, self.skel).to(self.device)
        if getattr(args, "init", None):
            self.init_from(args.init)
        text = None
        if cfg.generator and not (cfg.model.decoder_text_dim and cfg.decoder_steps):
            raise ValueError(f"generator {cfg.generator}: its codes are for the decoder-only steps of a decoder "
                             f"that reads the caption (decoder_steps {cfg.decoder_steps}, decoder_text_dim "
                             f"{cfg.model.decoder_text_dim}: both must be > 0)")
        if cfg.model.decoder_text_dim:                        # the decoder reads each window's caption
            from attt2m.data.text import ensure_cache

            text = ensure_cache(self.data_dir) if self.rank == 0 else None
            if self.world > 1:
                dist.barrier()
                text = text or ensure_cache(self.data_dir)
        self.train_data = VQData(self.data_dir, "train", self.skel, cfg.window, self.mean, self.std, text,
                                 where=bool(cfg.generator))
        self.text, self.generator, self.clip_codes = text, self.load_generator() if cfg.generator else None, None
        self.residual_generator = self.load_residual_generator() if cfg.residual_generator else None
        self.val_data = self._maybe(lambda: VQData(self.data_dir, "val", self.skel, cfg.window, self.mean,
                                                   self.std, text))

    def adopt_normalisation(self, ck: dict, whose: str, done: bool = False):
        """A checkpoint whose Mean/Std differ from the data's: a decoder-only run (steps 0) keeps its
        codes, so it normalises the motions as that checkpoint did, and so does a finished run; any
        other run is refused."""
        if np.allclose(ck["mean"], self.mean) and np.allclose(ck["std"], self.std):
            return
        if self.cfg.steps and not done:
            raise ValueError(f"{whose}: its Mean/Std differ from {self.data_dir}'s (another dataset?); "
                             f"only a decoder-only run (steps 0) keeps another normalisation")
        self.mean, self.std = (np.asarray(a, dtype=np.float32) for a in (ck["mean"], ck["std"]))
        if self.rank == 0:
            print(f"[train] the motions of {self.data_dir} normalised with the Mean/Std of {whose}", file=sys.stderr)

    def init_state(self, ck: dict, path) -> dict:
        self.adopt_normalisation(ck, f"--init {path}")
        return ck["model"]

    def before_step(self, step: int):
        if step >= self.cfg.steps and not self.model.codes_frozen:        # decoder fine-tune
            self.model.freeze_codes()
            self.wrap()

    def load_generator(self):
        """TrainVQConfig.generator: the frozen GLA generator whose samples some windows are decoded from."""
        g, meta = self.frozen_generator(self.cfg.generator, "generator")
        if self.rank == 0:
            print(f"[train] decoder-only steps also on the codes of {meta['path']} (step {meta['step']}), "
                  f"{self.cfg.generator_share:.0%} of the windows", file=sys.stderr)
        return g

    def load_residual_generator(self):
        """TrainVQConfig.residual_generator: the frozen residual generator that writes the first
        `residual_generator_layers` residual layers of the generated windows."""
        from attt2m.training.checkpoint import check_residual, load_residual

        cfg = self.cfg
        if not cfg.generator:
            raise ValueError(f"residual_generator {cfg.residual_generator}: it writes over a generator's base codes; "
                             "set generator too")
        r, meta = load_residual(cfg.residual_generator, self.device)
        check_residual(r, cfg.residual_generator, self.model, "this run", self.generator.cfg.max_codes)
        if not 1 <= cfg.residual_generator_layers <= r.cfg.residual_layers:
            raise ValueError(f"residual_generator_layers {cfg.residual_generator_layers}: {meta['path']} writes "
                             f"layers 1..{r.cfg.residual_layers}")
        for q in r.parameters():
            q.requires_grad_(False)
        if self.rank == 0:
            print(f"[train] ... and residual layers 1..{cfg.residual_generator_layers} of those windows by "
                  f"{meta['path']} (step {meta['step']})", file=sys.stderr)
        return r

    @torch.no_grad()
    def residual_codes(self, base, code_mask, sentences, words, mask):
        """base (R, L) int64 (the windows' base codes and the true codes before them), code_mask (R, L)
        1 = a position of the motion, the windows' captions -> (R, L, 1 + n): layers 1..n sampled one pass
        a layer, as the export's sampler does (temperature, top 10 % of K_res), each pass reading the
        layers below it."""
        from attt2m.models.residual_sample import default_residual_sampling

        r, cfg = self.residual_generator, self.cfg
        n, R, Kr = cfg.residual_generator_layers, r.cfg.residual_layers, r.cfg.residual_codebook_size
        codes = torch.zeros((*base.shape, 1 + R), dtype=torch.long, device=base.device)   # (R_, L, 1 + R)
        codes[..., 0] = base
        top_k = default_residual_sampling(Kr)["top_k"]                                  # the export's
        for layer in range(1, n + 1):
            logits = r.forward_layer(torch.tensor([layer], device=base.device), codes, sentences, words, mask,
                                     code_mask).float() / max(cfg.residual_generator_temperature, 1e-6)
            kth = logits.topk(top_k, -1).values[..., -1:]
            p = torch.softmax(logits.masked_fill(logits < kth, float("-inf")), -1)     # (R_, L, K_res)
            codes[..., layer] = torch.multinomial(p.reshape(-1, Kr).cpu(), 1).view(base.shape).to(base.device)
        return codes[..., :1 + n]

    def frozen_codes(self) -> list:
        """The frozen encoder's codes of every training clip at every phase, cached in OUT/clip_codes.pt
        keyed by the encoder's weights and the data (a resumed run does not tokenise again)."""
        weights = state_digest((k, v) for m in self.model._code_side() for k, v in m.state_dict().items())
        key = f"{weights}:{self.data_dir.resolve()}:{data_fingerprint(self.data_dir, 'train')}"

        def make():
            data, fpc = self.train_data, self.model.frames_per_code
            if self.rank == 0:
                print(f"[train] tokenising {len(data.entries)} train clips x {fpc} phases for the generator ...",
                      file=sys.stderr, flush=True)
            codes = [c for c, _ in tokenise(self.model, data.entries, self.mean, self.std, self.device, fpc)]
            self.model.train()                        # tokenise() left the model in eval mode
            return codes
        return self.cached(self.out / "clip_codes.pt", key, make)

    @torch.no_grad()
    def generated_codes(self, where, M: int):
        """where (B, 3) (motion, first frame, caption) -> codes (B, M), -1 = the encoder's: for a share of
        the windows, each code sampled from the generator given the clip's true codes before it (from the
        clip's first frame of the window's phase) and the window's caption; windows past the generator's
        max_codes keep theirs. With a residual generator (B, M, 1 + n): its layers over those base codes."""
        g, cfg, fpc = self.generator, self.cfg, self.model.frames_per_code
        if self.clip_codes is None:
            self.clip_codes = self.frozen_codes()
        n = cfg.residual_generator_layers if self.residual_generator is not None else 0
        out = torch.full((len(where), M, 1 + n) if n else (len(where), M), -1, dtype=torch.long)
        rows = []
        for b in (torch.rand(len(where)) < cfg.generator_share).nonzero()[:, 0].tolist():
            i, s, c = where[b].tolist()
            k0 = s // fpc                              # the window's first code at phase s % fpc
            if k0 + M <= g.cfg.max_codes:
                rows.append((b, k0, self.clip_codes[i][s % fpc][:k0 + M],
                             self.text[self.train_data.entries[i].captions[c].text]))
        if not rows:
            return out
        L = max(k0 + M - 1 for _, k0, _, _ in rows)
        inp = torch.full((len(rows), L), g.cfg.pad_id, dtype=torch.long)    # (R, L) true earlier codes
        for r, (_, k0, codes, _) in enumerate(rows):
            inp[r, :k0 + M - 1] = torch.from_numpy(codes[:k0 + M - 1].astype(np.int64))
        sent, words, mask = caption_batch([t for *_, t in rows])            # (R, 384), (R, N, 384), (R, N)
        logits = g(inp.to(self.device), sent.to(self.device), words.to(self.device), mask.to(self.device))
        K = g.cfg.codebook_size                                              # (R, 1+L, K+1): no end code here
        pick = torch.stack([logits[r, k0:k0 + M, :K] for r, (_, k0, _, _) in enumerate(rows)])   # (R, M, K)
        p = torch.softmax(pick.float() / cfg.generator_temperature, -1)
        codes = torch.multinomial(p.reshape(-1, K).cpu(), 1).view(len(rows), M)
        if n:                                    # the whole base sequence so far: true codes, then the window's
            full = torch.cat([inp, inp.new_zeros(len(rows), 1)], 1).clamp(max=K - 1)     # (R, L + 1); pad: any code
            code_mask = torch.zeros(full.shape)                                            # 1 = a position of the row
            for r, (_, k0, _, _) in enumerate(rows):
                full[r, k0:k0 + M], code_mask[r, :k0 + M] = codes[r], 1
            layered = self.residual_codes(full.to(self.device), code_mask.to(self.device), sent.to(self.device),
                                          words.to(self.device), mask.to(self.device))
            codes = torch.stack([layered[r, k0:k0 + M] for r, (_, k0, _, _) in enumerate(rows)]).cpu()  # (R, M, 1 + n)
        out[[b for b, *_ in rows]] = codes
        return out

    def loss(self, batch):
        x, sentence, where = (batch, None, None) if isinstance(batch, torch.Tensor) else (*batch, None)[:3]
        quantise = self.model.codes_frozen or self.step >= self.cfg.ae_warmup      # warm-up: no codebook yet
        codes = None
        if where is not None and self.model.codes_frozen and self.model.training:   # TrainVQConfig.generator
            codes = self.generated_codes(where, x.shape[1] // self.model.frames_per_code).to(self.device)
        _, L = self.net(x.to(self.device), quantise=quantise,
                        sentence=None if sentence is None else sentence.to(self.device), codes=codes)
        return L["loss"], {k: float(v.detach()) for k, v in L.items()}
