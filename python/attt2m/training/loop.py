"""The training loop both stages share (paper Sec. 4.1 trains them one after the other).

Reads any folder in the HumanML3D layout (attt2m.data.readers). Writes RUN/ckpt.pt (atomic),
RUN/metrics.jsonl, RUN/curves.png and RUN/config.json. Running the same command again on an
existing RUN resumes from ckpt.pt exactly: every step's batch and every random draw (dropout, code
corruption, codebook reset) come from generators seeded by (seed, step, rank), so a resumed run
repeats the uninterrupted one bit for bit; optimizer, scheduler and RNG states are saved too, and
metrics past the checkpoint are dropped from metrics.jsonl on resume. Several processes
(`torchrun`) split the global batch (data parallel: gloo on CPU, nccl on GPU).

A stage (attt2m.training.vq, attt2m.training.gpt) subclasses `Trainer` and defines its model and
data (`setup`) and its loss (`loss`)."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from attt2m.models.config import to_dict
from attt2m.training.checkpoint import (CKPT, atomic_save, load_gpt, open_checkpoint, read_checkpoint, refuse_decoder_only,
                                        state_digest)


# ---------------------------------------------------------------- helpers
def rank_world():
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def step_generator(seed: int, step: int, salt: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed((seed * 1_000_003 + step * 7_919 + salt) % (2 ** 63))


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


def load_split(root, split, skel):
    from attt2m.data.readers import load_dataset

    return load_dataset(root, split, skel=skel)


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



# ---------------------------------------------------------------- the loop
class Trainer:
    def __init__(self, cfg, args):
        self.cfg, self.args = cfg, args
        self.out = Path(args.out)
        self.rank, self.world = rank_world()
        if cfg.batch_size % self.world:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by {self.world} processes")
        self.device = torch.device(args.device if args.device != "auto" else
                                   (f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if torch.cuda.is_available() else "cpu"))
        self.data_dir = Path(args.data)
        # the run's own checkpoint, read once: a stage's setup may read it (the VQ stage: its Mean/Std),
        # run() resumes from it
        ck_path = self.out / CKPT
        self.own_checkpoint = read_checkpoint(ck_path, self.device) if ck_path.exists() else None
        torch.manual_seed(cfg.seed)                                   # the initial weights
        self.setup()                                                  # the stage's model and data
        self.wrap()
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas),
                                     weight_decay=cfg.weight_decay)
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lr_lambda(cfg))
        self.step = 0

    # ---- what a stage defines
    stage = ""                  # "vq" | "gpt": the checkpoint's stage
    new_at_init: tuple = ()     # tensor name prefixes that `--init` may leave at their initial values

    def setup(self):
        """self.model, self.skel, self.mean, self.std, self.train_data, self.val_data (None: no
        validation); the weights are initialised right after torch.manual_seed(cfg.seed)."""
        raise NotImplementedError

    def loss(self, batch):
        """-> (the loss to minimise, {metric name: float})."""
        raise NotImplementedError

    def init_state(self, ck: dict, path) -> dict:
        """The state dict that `--init` loads from a trained run's checkpoint (checked by the stage)."""
        return ck["model"]

    def before_step(self, step: int):
        """Called before each training step."""

    def extra_state(self) -> dict:
        """The stage's own fields of a checkpoint."""
        return {}

    def init_from(self, path):
        """A new run starting from a trained one's weights (`--init`): every tensor must be there, but
        for those whose names start with `new_at_init` (they keep their initial values)."""
        p, ck = open_checkpoint(path, self.stage)
        refuse_decoder_only(ck.get("decoder_only"), "--init", p)
        ck["model"] = self.init_state(ck, p)
        mine = self.model.state_dict()
        shapes = [f"{k} {tuple(v.shape)} != {tuple(mine[k].shape)}" for k, v in ck["model"].items()
                  if k in mine and v.shape != mine[k].shape]
        if shapes:
            raise ValueError(f"--init {p}: its model does not match this config: {shapes[:4]}")
        missing, unexpected = self.model.load_state_dict(ck["model"], strict=False)
        bad = [k for k in missing if not k.startswith(self.new_at_init)] + list(unexpected)
        if bad:
            raise ValueError(f"--init {p}: its model does not match this config: {bad[:6]}")
        if self.rank == 0:
            new = sorted({pre for k in missing for pre in self.new_at_init if k.startswith(pre)})
            print(f"[train] initialised from {p} (step {ck['step']})" + (f"; new: {len(missing)} tensors "
                  f"({', '.join(n.rstrip('.') for n in new)})" if missing else ""), file=sys.stderr)

    def code_source(self, sizes) -> dict:
        """The VQ-VAE (`--vq`) whose codes a generator stage learns: frozen, refused when decoder-only
        (its encoder would tokenise the clips); `sizes(vq config, path)` -> {this stage's model field:
        the VQ's value} overwrite the model config, each change said once. Sets self.vq, self.skel,
        self.mean, self.std; -> the VQ's meta, with `weights`: the state_digest of its weights and Mean/Std."""
        from attt2m.motion.skeleton import get_skeleton
        from attt2m.training.checkpoint import load_vq

        self.vq, meta = load_vq(self.args.vq, self.device)
        refuse_decoder_only(meta["decoder_only"], "--vq", meta["path"])
        for k, v in sizes(meta["config"], meta["path"]).items():      # the generator must speak the VQ's codes
            if getattr(self.cfg.model, k) != v:
                if self.rank == 0:
                    print(f"[train] {k} {getattr(self.cfg.model, k)} -> {v} (from the VQ checkpoint)", file=sys.stderr)
                setattr(self.cfg.model, k, v)
        self.skel = get_skeleton(meta["config"]["model"]["skeleton"])
        self.mean, self.std = meta["mean"], meta["std"]
        meta["weights"] = state_digest(sorted(self.vq.state_dict().items()), self.mean, self.std)  # keys the codes caches
        return meta

    def text_cache(self, **kw):
        """The data's text features (`data.text.ensure_cache`): built by rank 0, read by the others."""
        from attt2m.data.text import ensure_cache

        text = ensure_cache(self.data_dir, **kw) if self.rank == 0 else None
        if self.world > 1:
            dist.barrier()
            text = text or ensure_cache(self.data_dir, **kw)
        return text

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
        extra = {"mean": self.mean, "std": self.std, "skeleton": self.skel.name, **self.extra_state()}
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
        self.step = int(ck["step"])
        if "optimizer" not in ck:          # restored packed weights (attt2m.training.weights): fresh optimizer
            self.sched.last_epoch = self.step
            f = lr_lambda(self.cfg)
            for g, base in zip(self.opt.param_groups, self.sched.base_lrs):
                g["lr"] = base * f(self.step)
            self.sched._last_lr = [g["lr"] for g in self.opt.param_groups]
            return
        self.opt.load_state_dict(ck["optimizer"])
        self.sched.load_state_dict(ck["scheduler"])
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
        if self.own_checkpoint is not None:
            self.resume(self.own_checkpoint)
            self.own_checkpoint = None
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
            self.before_step(s)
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
