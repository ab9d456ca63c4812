"""`attt2m train vq|gpt`: both stages, one loop.

    attt2m train vq  --data DIR --out RUN/vq  [--preset cpu|paper|tiny] [--set steps=3000 ...] [--no-bpst]
    attt2m train gpt --data DIR --vq RUN/vq --out RUN/gpt [--preset ...] [--no-local] [--no-global]
    torchrun --nproc_per_node N -m attt2m.cli train ...     (data parallel: gloo on CPU, nccl on GPU)

Reads any folder in the HumanML3D layout (attt2m.data.readers). Writes RUN/ckpt.pt (atomic), RUN/metrics.jsonl,
RUN/curves.png and RUN/config.json. Running the same command again on an existing RUN resumes from
ckpt.pt exactly: every step's batch and every random draw (dropout, code corruption, codebook reset)
come from generators seeded by (seed, step, rank), so a resumed run repeats the uninterrupted one
bit for bit; optimizer, scheduler and RNG states are saved too, and metrics past the checkpoint are
dropped from metrics.jsonl on resume.

The GPT stage tokenises the training motions (attt2m.data.readers entries, <= 196 frames; timed captions are
sub-clip entries) with the frozen VQ-VAE once (RUN/codes_SPLIT.pt) at `phases` of the four 4-frame phases
(augmentation; 2 in the CPU preset, tokenising costs one VQ pass over the data per phase);
a training sample is one caption of an entry and one phase. Text features come from DATA/cache/text_minilm.npz
(built on first use, see attt2m.data.text).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import pickle
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F

from attt2m.models.config import GLAConfig, TrainGPTConfig, TrainVQConfig, VQConfig, from_dict, preset, to_dict
from attt2m.data.text import caption_batch

CKPT = "ckpt.pt"


# ---------------------------------------------------------------- helpers
def rank_world():
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def step_generator(seed: int, step: int, salt: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed((seed * 1_000_003 + step * 7_919 + salt) % (2 ** 63))


def atomic_save(obj, path: Path):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def total_steps(cfg) -> int:
    """`steps`, plus the VQ stage's decoder fine-tune steps after them."""
    return cfg.steps + getattr(cfg, "decoder_steps", 0)


def lr_lambda(cfg):
    decay_step = int(cfg.lr_decay_at * cfg.steps)
    decoder_decay_step = cfg.steps + int(cfg.lr_decay_at * (total_steps(cfg) - cfg.steps))

    def f(step):
        if step >= cfg.steps:               # VQ decoder fine-tune: the same shape again, no warm-up
            return cfg.lr_decay if step >= decoder_decay_step else 1.0
        warm = min(1.0, (step + 1) / max(cfg.warmup, 1))
        return warm * (cfg.lr_decay if step >= decay_step else 1.0)
    return f


def parse_value(old, text: str):
    if isinstance(old, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected a boolean, got {text!r}")
    if isinstance(old, tuple):
        return tuple(float(t) for t in text.split(","))
    return type(old)(text)


def apply_overrides(cfg, sets: list[str]):
    """`--set key=value` on the training config or (`model.key` or a unique model field) its model."""
    for s in sets:
        if "=" not in s:
            raise ValueError(f"--set {s!r}: expected key=value")
        key, val = s.split("=", 1)
        key = key.removeprefix("model.")
        target = cfg if key in {f.name for f in dataclasses.fields(cfg)} and key != "model" else cfg.model
        if key not in {f.name for f in dataclasses.fields(target)}:
            raise ValueError(f"--set {key}: no such field in {type(cfg).__name__} or {type(cfg.model).__name__}")
        setattr(target, key, parse_value(getattr(target, key), val))
    return cfg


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


def read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:        # a torn last line after kill -9
                break
    return out


def plot_curves(metrics: list[dict], path: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({k for m in metrics for k in m if k not in ("step", "split", "time", "lr")
                   and isinstance(m[k], (int, float))})
    if not keys:
        return
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 2.8), squeeze=False)
    for ax, k in zip(axes[0], keys):
        for split in ("train", "val"):
            pts = [(m["step"], m[k]) for m in metrics if m.get("split") == split and k in m]
            if pts:
                ax.plot(*zip(*pts), label=split, marker="o" if split == "val" else None, ms=3)
        ax.set_title(k)
        ax.set_xlabel("step")
        if k in ("loss", "rec", "vel", "pos_vel", "end_speed", "ce", "commit"):
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)


# ---------------------------------------------------------------- data
def read_checkpoint(path, device="cpu") -> dict:
    """torch.load of a checkpoint we wrote; a corrupt or foreign file -> ValueError naming it."""
    try:
        ck = torch.load(path, weights_only=False, map_location=device)
    except (RuntimeError, EOFError, OSError, ValueError, ImportError, AttributeError, pickle.UnpicklingError) as e:
        raise ValueError(f"{path}: not a readable checkpoint ({type(e).__name__}: {' '.join(str(e).split())[:160]})") from None
    if not isinstance(ck, dict):
        raise ValueError(f"{path}: not an attt2m checkpoint (holds a {type(ck).__name__})")
    return ck


def load_split(root, split, skel):
    from attt2m.data.readers import load_dataset

    return load_dataset(root, split, skel=skel)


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


def data_fingerprint(root: Path, split: str) -> str:
    """Changes when the split's list or any of its motion / text files changes (size or mtime)."""
    h = hashlib.sha1()
    names = (root / f"{split}.txt").read_text() if (root / f"{split}.txt").exists() else ""
    h.update(names.encode())
    for n in names.split():
        for f in (root / "new_joint_vecs" / f"{n}.npy", root / "texts" / f"{n}.txt"):
            st = f.stat() if f.exists() else None
            h.update(f"{n}:{st.st_size if st else -1}:{st.st_mtime_ns if st else -1};".encode())
    return h.hexdigest()[:16]


@torch.no_grad()
def tokenise(vq, entries, mean, std, device, phases: int = 4, batch: int = 64) -> list:
    """-> items: (code arrays at `phases` frame offsets in 0..3, [captions]) per entry (sub-clips are
    entries). Windows of equal length are encoded together (no padding: codes do not depend on batching)."""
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
            out = vq.encode(xb).cpu().numpy().astype(np.int16)
            for j, row in zip(chunk, out):
                codes[j] = row
    items: dict = {}
    for j, (i, ph, _) in enumerate(jobs):
        items.setdefault(i, []).append(codes[j])
    return [(items[i], [c.text for c in entries[i].captions]) for i in sorted(items)]


# ---------------------------------------------------------------- the loop
class Trainer:
    def __init__(self, stage: str, cfg, args):
        self.stage, self.cfg, self.args = stage, cfg, args
        self.out = Path(args.out)
        self.rank, self.world = rank_world()
        if cfg.batch_size % self.world:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by {self.world} processes")
        self.device = torch.device(args.device if args.device != "auto" else
                                   (f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"))
        from attt2m.data.readers import read_mean_std
        from attt2m.motion.skeleton import get_skeleton

        self.data_dir = Path(args.data)
        torch.manual_seed(cfg.seed)                                   # the initial weights
        if stage == "vq":
            self.skel = get_skeleton(cfg.model.skeleton)
            self.mean, self.std = (a.astype(np.float32) for a in read_mean_std(self.data_dir))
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
            self.val_data = self._maybe(lambda: VQData(self.data_dir, "val", self.skel, cfg.window, self.mean,
                                                       self.std, text))
        else:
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
        self.wrap()
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas),
                                     weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lr_lambda(cfg))
        self.step = 0

    def init_from(self, path):
        """A new run starting from a trained one's weights (`--init`): every tensor must be there,
        but for the FiLM layers of a VQ decoder that now reads the caption (they start at zero)."""
        p, ck = open_checkpoint(path, self.stage)
        refuse_decoder_only(ck.get("decoder_only"), "--init", p)
        if self.stage == "gpt" and self.cfg.init_global_layers:
            ck["model"] = take_global_layers(ck["model"], self.cfg.init_global_layers, self.cfg.model.n_layer_global, p)
        if self.stage == "vq" and not (np.allclose(ck["mean"], self.mean) and np.allclose(ck["std"], self.std)):
            raise ValueError(f"--init {p}: its Mean/Std differ from {self.data_dir}'s (another dataset?)")
        mine = self.model.state_dict()
        shapes = [f"{k} {tuple(v.shape)} != {tuple(mine[k].shape)}" for k, v in ck["model"].items()
                  if k in mine and v.shape != mine[k].shape]
        if shapes:
            raise ValueError(f"--init {p}: its model does not match this config: {shapes[:4]}")
        missing, unexpected = self.model.load_state_dict(ck["model"], strict=False)
        bad = [k for k in missing if not (self.stage == "vq" and k.startswith("decoder.film."))] + list(unexpected)
        if bad:
            raise ValueError(f"--init {p}: its model does not match this config: {bad[:6]}")
        if self.rank == 0:
            print(f"[train] initialised from {p} (step {ck['step']})" + (f"; new: {len(missing)} FiLM tensors"
                  if missing else ""), file=sys.stderr)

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

    def frozen_generator(self, path, role: str):
        """A GLA run that this run reads but does not train (a distillation teacher, a VQ decoder's
        code writer): frozen, and it must speak this run's codebook."""
        g, meta = load_gpt(path, self.device)
        if g.cfg.codebook_size != self.cfg.model.codebook_size:
            raise ValueError(f"{role} {meta['path']}: codebook_size {g.cfg.codebook_size}, this run's VQ-VAE has "
                             f"{self.cfg.model.codebook_size}")
        for q in g.parameters():
            q.requires_grad_(False)
        return g, meta

    def load_generator(self):
        """TrainVQConfig.generator: the frozen GLA generator whose samples some windows are decoded from."""
        g, meta = self.frozen_generator(self.cfg.generator, "generator")
        if self.rank == 0:
            print(f"[train] decoder-only steps also on the codes of {meta['path']} (step {meta['step']}), "
                  f"{self.cfg.generator_share:.0%} of the windows", file=sys.stderr)
        return g

    def frozen_codes(self) -> list:
        """The frozen encoder's codes of every training clip at every phase, cached in OUT/clip_codes.pt
        keyed by the encoder's weights and the data (a resumed run does not tokenise again)."""
        h = hashlib.sha1()
        for m in self.model._code_side():
            for k, v in m.state_dict().items():
                h.update(k.encode() + v.detach().cpu().contiguous().numpy().tobytes())
        key = f"{h.hexdigest()}:{self.data_dir.resolve()}:{data_fingerprint(self.data_dir, 'train')}"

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
        max_codes keep theirs."""
        g, cfg, fpc = self.generator, self.cfg, self.model.frames_per_code
        if self.clip_codes is None:
            self.clip_codes = self.frozen_codes()
        out = torch.full((len(where), M), -1, dtype=torch.long)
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
        out[[b for b, *_ in rows]] = codes
        return out

    def wrap(self):
        """self.net: the model, under DistributedDataParallel when there are several processes (DDP
        tracks the parameters that require a gradient when it is built, so freezing re-wraps)."""
        self.net = self.model
        if self.world > 1:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None,
                broadcast_buffers=False)

    def _maybe(self, make):
        try:
            return make()
        except (ValueError, FileNotFoundError) as e:
            if self.rank == 0:
                print(f"[train] no validation data ({e}); validating on nothing", file=sys.stderr)
            return None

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

    def cached(self, path: Path, key: str, make):
        """make() once per key: its result is kept in PATH (written by rank 0) for a later or resumed run."""
        if path.exists():
            c = read_checkpoint(path)
            if c.get("key") == key and "items" in c:
                return c["items"]
        t0 = time.time()
        items = make()
        if self.rank == 0:
            print(f"[train] {path.name} made in {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_save({"key": key, "items": items}, path)
        return items

    # ---- one step
    def loss(self, batch, gen_eval: bool = False):
        from attt2m.models.gla import empty_condition, with_empty_condition

        if self.stage == "vq":
            x, sentence, where = (batch, None, None) if isinstance(batch, torch.Tensor) else (*batch, None)[:3]
            quantise = self.model.codes_frozen or self.step >= self.cfg.ae_warmup      # warm-up: no codebook yet
            codes = None
            if where is not None and self.model.codes_frozen and self.model.training:   # TrainVQConfig.generator
                codes = self.generated_codes(where, x.shape[1] // self.model.frames_per_code).to(self.device)
            _, L = self.net(x.to(self.device), quantise=quantise,
                            sentence=None if sentence is None else sentence.to(self.device), codes=codes)
            return L["loss"], {k: float(v.detach()) for k, v in L.items()}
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

    def local_batch(self, data, gen):
        b = data.batch(gen, self.cfg.batch_size)          # the global batch, identical on every rank
        r, w = self.rank, self.world
        if isinstance(b, torch.Tensor):
            return b[r::w]
        return tuple(t[r::w] for t in b)

    @torch.no_grad()
    def validate(self, n_batches: int = 4) -> dict | None:
        if self.val_data is None:
            return None
        self.model.eval()
        torch.manual_seed(self.cfg.seed)
        sums: dict = {}
        for i in range(n_batches):
            b = self.local_batch(self.val_data, step_generator(self.cfg.seed, i, salt=99))
            _, m = self.loss(b)
            for k, v in m.items():
                sums[k] = sums.get(k, 0.0) + v / n_batches
        self.model.train()
        if self.world > 1:
            t = torch.tensor([sums[k] for k in sorted(sums)], dtype=torch.float64)
            dist.all_reduce(t)
            sums = {k: float(v) / self.world for k, v in zip(sorted(sums), t)}
        return sums

    # ---- checkpoints
    def state(self) -> dict:
        extra = {"mean": self.mean, "std": self.std, "skeleton": self.skel.name}
        if self.stage == "gpt":
            extra["vq"] = str(Path(self.args.vq).resolve())
        return {"stage": self.stage, "config": to_dict(self.cfg), "model": self.model.state_dict(),
                "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(), "step": self.step,
                "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
                "data": {"seed": self.cfg.seed, "order": "batch(step) = f(seed, step, rank)"},
                "world_size": self.world, **extra}

    def save(self):
        if self.rank == 0:
            atomic_save(self.state(), self.out / CKPT)

    def resume(self, ck: dict):
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.sched.load_state_dict(ck["scheduler"])
        self.step = int(ck["step"])
        # the next step's lr from this run's schedule (it differs from the saved one when the run is
        # extended, e.g. --set steps=... or decoder_steps=...; the same value otherwise)
        f = lr_lambda(self.cfg)
        for g, base in zip(self.opt.param_groups, self.sched.base_lrs):
            g["lr"] = base * f(self.step)
        self.sched._last_lr = [g["lr"] for g in self.opt.param_groups]
        torch.set_rng_state(ck["rng"]["torch"])
        np.random.set_state(ck["rng"]["numpy"])

    # ---- run
    def run(self):
        cfg, out = self.cfg, self.out
        metrics_path = out / "metrics.jsonl"
        if self.rank == 0:
            out.mkdir(parents=True, exist_ok=True)
            (out / "config.json").write_text(json.dumps({"stage": self.stage, **to_dict(cfg)}, indent=1))
        ck_path = out / CKPT
        if ck_path.exists():
            self.resume(read_checkpoint(ck_path, self.device))
            if self.rank == 0:
                kept = [m for m in read_jsonl(metrics_path) if m["step"] <= self.step]
                tmp = metrics_path.with_suffix(".tmp")
                tmp.write_text("".join(json.dumps(m) + "\n" for m in kept))
                os.replace(tmp, metrics_path)
                print(f"[train] resumed {ck_path} at step {self.step}", file=sys.stderr)
        elif self.rank == 0 and metrics_path.exists():
            metrics_path.unlink()
        kill_at = int(os.environ.get("ATTT2M_KILL_AT_STEP", "0"))   # crash injection for the resume test
        n_params = sum(p.numel() for p in self.model.parameters())
        bar = None
        if self.rank == 0:
            from tqdm import tqdm

            bar = tqdm(total=total_steps(cfg), initial=self.step, desc=f"train {self.stage} ({n_params / 1e6:.2f}M)",
                       mininterval=2.0, dynamic_ncols=True)
        mf = open(metrics_path, "a") if self.rank == 0 else None
        self.model.train()
        acc: dict = {}
        n_acc, t0 = 0, time.time()
        while self.step < total_steps(cfg):
            s = self.step
            if self.stage == "vq" and s >= cfg.steps and not self.model.codes_frozen:   # decoder fine-tune
                self.model.freeze_codes()
                self.wrap()
            torch.manual_seed((cfg.seed * 1_000_003 + s * 7_919 + self.rank * 104_729 + 17) % (2 ** 63))
            batch = self.local_batch(self.train_data, step_generator(cfg.seed, s))
            loss, m = self.loss(batch)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            self.sched.step()
            self.step = s + 1
            if self.world > 1:                                        # log the mean over ranks
                t = torch.tensor([m[k] for k in sorted(m)], dtype=torch.float64)
                dist.all_reduce(t)
                m = {k: float(v) / self.world for k, v in zip(sorted(m), t)}
            for k, v in m.items():
                acc[k] = acc.get(k, 0.0) + v
            n_acc += 1
            last = self.step == total_steps(cfg)
            if self.step % cfg.log_every == 0 or last:
                rec = {"step": self.step, "split": "train", **{k: v / n_acc for k, v in acc.items()},
                       "lr": self.sched.get_last_lr()[0], "sec_per_step": (time.time() - t0) / n_acc}
                acc, n_acc, t0 = {}, 0, time.time()
                if mf:
                    mf.write(json.dumps(rec) + "\n")
                    mf.flush()
                    bar.set_postfix({k: f"{rec[k]:.4g}" for k in ("loss", "perplexity", "acc") if k in rec})
            if self.step % cfg.eval_every == 0 or last:
                v = self.validate()
                if v is not None and mf:
                    mf.write(json.dumps({"step": self.step, "split": "val", **v}) + "\n")
                    mf.flush()
                if mf:
                    plot_curves(read_jsonl(metrics_path), out / "curves.png")
            if self.step % cfg.ckpt_every == 0 or last:
                self.save()
            if bar:
                bar.update(1)
            if kill_at and self.step == kill_at and self.rank == 0:
                os.kill(os.getpid(), signal.SIGKILL)
        if bar:
            bar.close()
        if mf:
            mf.close()
        if self.world > 1:               # rank 0 saves last; no rank tears the group down before it is done
            dist.barrier()
        return 0


def open_checkpoint(path, stage: str, device="cpu"):
    """RUN dir or its ckpt.pt -> (path, checkpoint dict) of a `stage` ("vq" | "gpt") run, else a clear error."""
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
    from attt2m.models.config import TrainVQConfig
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


def build_parser():
    ap = argparse.ArgumentParser(prog="attt2m train", description="train the VQ-VAE (vq) or the GLA generator (gpt)")
    ap.add_argument("stage", choices=["vq", "gpt"])
    ap.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout")
    ap.add_argument("--out", required=True, help="run folder (resumed when it holds ckpt.pt)")
    ap.add_argument("--vq", help="gpt only: the VQ run folder or its ckpt.pt")
    ap.add_argument("--init", help="start a new run (step 0, fresh optimiser and lr schedule) from this run's "
                    "weights and model config (--set on top; e.g. a VQ decoder that reads the caption: FiLM layers "
                    "start at zero; a generator trained longer: pass another --set seed for other batches)")
    ap.add_argument("--preset", default="cpu", help="cpu (default, the shipped model) | paper | tiny")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config field, e.g. --set steps=3000 --set d_model=128")
    ap.add_argument("--no-bpst", action="store_true", help="vq: plain temporal conv encoder (w/o BPST, AS4)")
    ap.add_argument("--no-local", action="store_true", help="gpt: drop Trans_local (w/o LA)")
    ap.add_argument("--no-global", action="store_true", help="gpt: drop the sentence token from Trans_global (w/o GA)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.stage == "gpt" and not a.vq:
        raise SystemExit("attt2m train gpt: --vq RUN/vq is required (the frozen VQ-VAE that tokenises motions)")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() and a.device != "cpu" else "gloo")
    try:
        ck_path = Path(a.out) / CKPT
        cls = TrainVQConfig if a.stage == "vq" else TrainGPTConfig
        if ck_path.exists():                               # resume: the run's own config (+ --set steps=...)
            cfg = from_dict(cls, read_checkpoint(ck_path)["config"])
            a.init = None                                  # the run's own checkpoint wins
        else:
            cfg = preset(a.stage, a.preset)
            if a.init:                                     # the model the weights belong to
                cfg.model = from_dict(VQConfig if a.stage == "vq" else GLAConfig,
                                      open_checkpoint(a.init, a.stage)[1]["config"]["model"])
        apply_overrides(cfg, a.set)
        if getattr(cfg, "init_global_layers", "") and not a.init and not ck_path.exists():
            raise ValueError(f"init_global_layers {cfg.init_global_layers!r}: only with --init (the run whose blocks to take)")
        if a.no_bpst:
            cfg.model.bpst = False
        if a.no_local:
            cfg.model.local_attention = False
        if a.no_global:
            cfg.model.global_attention = False
        return Trainer(a.stage, cfg, a).run()
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


if __name__ == "__main__":
    sys.exit(main())
