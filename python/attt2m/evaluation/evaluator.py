"""The T2M evaluator (Guo et al., CVPR 2022), retrained on the data at hand.

The field's metrics (FID, R-precision, MM-Dist, Diversity, MultiModality) are distances between
embeddings from two encoders trained contrastively on text-motion pairs:
- text:   word features -> linear -> bi-GRU -> MLP -> embedding (E)
- motion: features without the 4 foot contacts, normalised -> MovementConvEncoder (two stride-2
          convs: /4 in time, one step per code) -> bi-GRU -> MLP -> embedding (E)
Loss (T2M's): matched pairs are pulled together (d^2), mismatched pairs (the batch rolled by a
random shift) pushed past a margin (max(margin - d, 0)^2).

Deviations from the released evaluator, forced by what is obtainable here:
- word features are the frozen MiniLM word-piece features of `attt2m.data.text` (384-d), not GloVe
  (300-d) + part-of-speech one-hots (GloVe cannot be downloaded; word pieces do not align with
  the dataset's lemmatised `word/POS` tokens, so there is no POS input);
- the movement encoder is trained jointly with the rest, not pre-trained as an autoencoder.

`attt2m evaluate train-evaluator --data DIR --out RUN` trains it (RUN/evaluator.pt, reused by
`attt2m evaluate`); see attt2m.evaluation.evaluate.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

N_CONTACT = 4  # the last 4 feature dims are foot contacts in both the t2m and KIT layouts


@dataclass
class EvaluatorConfig:
    feature_dim: int = 263        # D of the dataset (263 t2m, 251 KIT); the encoder sees D - 4
    word_dim: int = 384           # MiniLM word-piece features
    text_hidden: int = 256        # bi-GRU width of the text encoder
    movement_hidden: int = 256    # MovementConvEncoder channels
    movement_latent: int = 256    # one vector per 4 frames
    motion_hidden: int = 256      # bi-GRU width of the motion encoder
    embed_dim: int = 256          # E: the space every metric measures in
    dropout: float = 0.2
    unit_length: int = 4          # frames per movement step (= frames per code)
    max_motion_length: int = 196  # longer motions (< 200 frames are kept, as in T2M) are cropped
    min_motion_length: int | None = None  # None: the skeleton's (T2M: 40 frames t2m, 24 KIT)

    @classmethod
    def t2m(cls, **kw) -> "EvaluatorConfig":
        """The released T2M evaluator's sizes."""
        return cls(**{**dict(text_hidden=512, movement_hidden=512, movement_latent=512,
                             motion_hidden=1024, embed_dim=512), **kw})


@dataclass
class EvaluatorTrainConfig:
    steps: int = 3000
    batch_size: int = 32
    lr: float = 5e-4
    margin: float = 10.0          # T2M's negative margin
    seed: int = 0
    log_every: int = 25
    eval_every: int = 250


class MovementConvEncoder(nn.Module):
    """(B, T, D-4) + frames (B,) -> (B, T/4, latent): two conv(k4, s2) + LeakyReLU, then a linear.
    Frames past each motion's end are zeroed before each conv (what a lone motion's zero padding
    gives), so an embedding does not depend on what else is in the batch."""

    def __init__(self, d_in: int, hidden: int, latent: int, dropout: float):
        super().__init__()
        self.conv1 = nn.Conv1d(d_in, hidden, 4, 2, 1)
        self.conv2 = nn.Conv1d(hidden, latent, 4, 2, 1)
        self.drop = nn.Dropout(dropout)
        self.out = nn.Linear(latent, latent)

    @staticmethod
    def _mask(h, lengths):                                  # h (B, C, S), lengths (B,) valid steps
        return h * (torch.arange(h.shape[-1], device=h.device)[None] < lengths[:, None]).unsqueeze(1)

    def forward(self, x, lengths):                          # x (B, T, D-4), lengths (B,) frames
        h = self._mask(x.transpose(1, 2), lengths)          # (B, D-4, T)
        h = F.leaky_relu(self.drop(self.conv1(h)), 0.2)     # (B, hidden, T/2)
        h = self._mask(h, torch.div(lengths, 2, rounding_mode="floor"))
        h = F.leaky_relu(self.drop(self.conv2(h)), 0.2)     # (B, latent, T/4)
        return self.out(h.transpose(1, 2))                  # (B, T/4, latent)


class BiGRUEncoder(nn.Module):
    """(B, S, d_in) + lengths (B,) -> (B, E): linear -> bi-GRU (packed) -> both last states -> MLP."""

    def __init__(self, d_in: int, hidden: int, d_out: int):
        super().__init__()
        self.input_emb = nn.Linear(d_in, hidden)
        self.gru = nn.GRU(hidden, hidden, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.LayerNorm(hidden),
                                        nn.LeakyReLU(0.2, inplace=True), nn.Linear(hidden, d_out))

    def forward(self, x, lengths):                          # x (B, S, d_in), lengths (B,)
        h = self.input_emb(x)                               # (B, S, H)
        packed = nn.utils.rnn.pack_padded_sequence(h, lengths.cpu(), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed)                          # (2, B, H)
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))  # (B, E)


class Evaluator(nn.Module):
    """Text and motion encoders into one E-dim space. Motion input is raw (de-normalised)
    features; the dataset's Mean/Std the evaluator was trained with live in its buffers."""

    def __init__(self, cfg: EvaluatorConfig, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        self.cfg = cfg
        if mean.shape != (cfg.feature_dim,) or std.shape != (cfg.feature_dim,):
            raise ValueError(f"Mean/Std shapes {mean.shape}/{std.shape} do not match feature_dim {cfg.feature_dim}")
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
        d_motion = cfg.feature_dim - N_CONTACT
        self.movement = MovementConvEncoder(d_motion, cfg.movement_hidden, cfg.movement_latent, cfg.dropout)
        self.motion_encoder = BiGRUEncoder(cfg.movement_latent, cfg.motion_hidden, cfg.embed_dim)
        self.text_encoder = BiGRUEncoder(cfg.word_dim, cfg.text_hidden, cfg.embed_dim)

    def encode_text(self, words, word_lengths):             # (B, N, 384), (B,)
        return self.text_encoder(words, word_lengths)       # (B, E)

    def encode_motion(self, motion, lengths):               # raw (B, T, D), frames (B,), multiples of 4
        x = ((motion - self.mean) / self.std)[..., :-N_CONTACT]      # (B, T, D-4)
        m = self.movement(x, lengths)                       # (B, T/4, latent)
        steps = torch.div(lengths, self.cfg.unit_length, rounding_mode="floor").clamp(min=1)
        return self.motion_encoder(m, steps)                # (B, E)


def contrastive_loss(text_emb, motion_emb, negative_ok, margin: float, shift: int):
    """T2M's loss: d(t_i, m_i)^2 + max(margin - d(t_i, m_{i+shift}), 0)^2 over the pairs whose
    rolled partner is a true negative (`negative_ok` (B,) bool). Returns (loss, pos, neg)."""
    d_pos = F.pairwise_distance(text_emb, motion_emb)                          # (B,)
    d_neg = F.pairwise_distance(text_emb, motion_emb.roll(-shift, dims=0))     # (B,)
    pos = (d_pos ** 2).mean()
    hinge = F.relu(margin - d_neg) ** 2
    neg = (hinge * negative_ok).sum() / negative_ok.sum().clamp(min=1)
    return pos + neg, pos, neg


# ----------------------------------------------------------------------------- data


def caption_texts(entry) -> list[str]:
    return [c.text for c in entry.captions]


def crop(feats: np.ndarray, cfg: EvaluatorConfig, rng: np.random.Generator) -> np.ndarray:
    """T2M's crop: length capped at max_motion_length, cut to a multiple of unit_length (one unit
    fewer with probability 1/3), at a random offset."""
    n = min(len(feats), cfg.max_motion_length)
    u = cfg.unit_length
    n = (n // u - 1) * u if rng.random() < 1 / 3 and n // u > 1 else (n // u) * u
    start = int(rng.integers(0, len(feats) - n + 1))
    return feats[start:start + n]


def pad(seqs: list[np.ndarray]):
    """list of (L_i, D) (motions or word features) -> (B, L_max, D) float tensor (zero padded), lengths (B,)."""
    L = max(len(x) for x in seqs)
    out = np.zeros((len(seqs), L, seqs[0].shape[1]), np.float32)
    for i, x in enumerate(seqs):
        out[i, :len(x)] = x
    return torch.from_numpy(out), torch.tensor([len(x) for x in seqs])


@torch.no_grad()
def embed_texts(model: Evaluator, words: list[np.ndarray], batch: int = 256) -> np.ndarray:
    """list of (N_i, 384) -> (B, E) numpy."""
    model.eval()
    out = [model.encode_text(*pad(words[i:i + batch])) for i in range(0, len(words), batch)]
    return torch.cat(out).numpy() if out else np.zeros((0, model.cfg.embed_dim), np.float32)


@torch.no_grad()
def embed_motions(model: Evaluator, motions: list[np.ndarray], batch: int = 256) -> np.ndarray:
    """list of raw (T_i, D), T_i multiples of 4 (>= 4) -> (B, E) numpy."""
    model.eval()
    for i, m in enumerate(motions):
        if m.ndim != 2 or m.shape[1] != model.cfg.feature_dim:
            raise ValueError(f"motion {i}: shape {m.shape}, expected (T, {model.cfg.feature_dim})")
        if len(m) < model.cfg.unit_length:
            raise ValueError(f"motion {i}: {len(m)} frames, the evaluator needs at least {model.cfg.unit_length}")
    out = [model.encode_motion(*pad(motions[i:i + batch])) for i in range(0, len(motions), batch)]
    return torch.cat(out).numpy() if out else np.zeros((0, model.cfg.embed_dim), np.float32)


# ----------------------------------------------------------------------------- checkpoint


def save(path: Path, model: Evaluator, extra: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"config": dataclasses.asdict(model.cfg), "model": model.state_dict(),
                "mean": model.mean.numpy(), "std": model.std.numpy(), **extra}, tmp)
    tmp.replace(path)


def load(path: str | Path) -> tuple[Evaluator, dict]:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"evaluator checkpoint {path} not found: train one with "
                                f"`attt2m evaluate train-evaluator --data DIR --out {path.parent}`")
    from attt2m.training.checkpoint import read_checkpoint

    ck = read_checkpoint(path)
    for k in ("config", "model", "mean", "std"):
        if k not in ck:
            raise ValueError(f"evaluator checkpoint {path}: field {k!r} missing")
    model = Evaluator(EvaluatorConfig(**ck["config"]), np.asarray(ck["mean"]), np.asarray(ck["std"]))
    model.load_state_dict(ck["model"])
    return model.eval(), ck


# ----------------------------------------------------------------------------- training


def split_items(root: Path, split: str, cfg: EvaluatorConfig):
    """(entries, skeleton) of one split, as T2M's evaluation loader sees it: every whole clip and
    every timed-caption segment is one motion (attt2m.data.readers.load_dataset), kept when it has
    min_motion_length..199 frames."""
    from attt2m.data.readers import load_dataset

    entries = load_dataset(root, split, min_frames=cfg.min_motion_length, max_frames=199)
    if not entries:
        raise ValueError(f"{root}/{split}.txt: no motion of at least "
                         f"{cfg.min_motion_length or 'the skeleton minimum of'} frames")
    from attt2m.motion.skeleton import skeleton_for_dim

    return entries, skeleton_for_dim(entries[0].features.shape[1])


@torch.no_grad()
def validate(model: Evaluator, items: list, cache, rng: np.random.Generator) -> dict:
    """Real-data R-precision (batches of 32) and MM-Dist of one random caption per item."""
    from attt2m.evaluation import metrics

    caps = [caption_texts(it)[rng.integers(len(it.captions))] for it in items]
    t = embed_texts(model, [cache[c][0] for c in caps])
    m = embed_motions(model, [crop(it.features, model.cfg, rng) for it in items])
    order = rng.permutation(len(items))
    if len(items) < 32:
        return {"val_mm_dist": metrics.mm_dist(t, m)}
    top, mmd = metrics.r_precision(t[order], m[order], batch_size=32)
    return {"val_top1": float(top[0]), "val_top3": float(top[2]), "val_mm_dist": float(mmd)}


def train(data: str | Path, out: str | Path, cfg: EvaluatorConfig | None = None,
          tcfg: EvaluatorTrainConfig | None = None, progress: bool = True) -> Path:
    """Contrastive training on DATA's train split (validated on val); writes OUT/evaluator.pt
    (the best val R-precision top-3, or the last when val is too small), OUT/metrics.jsonl and
    OUT/curves.png. Returns the checkpoint path."""
    from attt2m.data.readers import read_mean_std
    from attt2m.data.text import ensure_cache

    data, out = Path(data), Path(out)
    cfg = cfg or EvaluatorConfig()
    tcfg = tcfg or EvaluatorTrainConfig()
    torch.manual_seed(tcfg.seed)
    rng = np.random.default_rng(tcfg.seed)
    items, skel = split_items(data, "train", cfg)
    cfg = dataclasses.replace(cfg, feature_dim=skel.feature_dim,
                              min_motion_length=cfg.min_motion_length or skel.min_frames)
    val_items = split_items(data, "val", cfg)[0] if (data / "val.txt").exists() else []
    cache = ensure_cache(data)
    mean, std = read_mean_std(data)
    model = Evaluator(cfg, np.asarray(mean, np.float32), np.asarray(std, np.float32))
    opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)
    out.mkdir(parents=True, exist_ok=True)
    log = open(out / "metrics.jsonl", "w")
    meta = {"data": str(data.resolve()), "skeleton": skel.name, "train_items": len(items),
            "val_items": len(val_items), "train_config": dataclasses.asdict(tcfg)}
    log.write(json.dumps({"meta": meta}) + "\n")
    best = -1.0
    B = min(tcfg.batch_size, len(items))
    if B < 2:
        raise ValueError(f"{data}/train.txt: {len(items)} usable motions, the evaluator needs at least 2")
    t0 = time.time()
    for step in range(1, tcfg.steps + 1):
        model.train()
        idx = rng.choice(len(items), B, replace=False)
        caps = [caption_texts(items[i])[rng.integers(len(items[i].captions))] for i in idx]
        words, wl = pad([cache[c][0] for c in caps])
        motion, ml = pad([crop(items[i].features, cfg, rng) for i in idx])
        shift = int(rng.integers(1, B))
        names = [items[i].clip for i in idx]
        ok = torch.tensor([names[i] != names[(i + shift) % B] and caps[i] != caps[(i + shift) % B]
                           for i in range(B)], dtype=torch.float32)
        loss, pos, neg = contrastive_loss(model.encode_text(words, wl), model.encode_motion(motion, ml),
                                          ok, tcfg.margin, shift)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % tcfg.log_every == 0 or step == tcfg.steps:
            rec = {"step": step, "split": "train", "loss": loss.item(), "pos": pos.item(), "neg": neg.item(),
                   "time": round(time.time() - t0, 1)}
            log.write(json.dumps(rec) + "\n")
            log.flush()
            if progress:
                print(f"evaluator step {step}/{tcfg.steps} loss {rec['loss']:.3f} "
                      f"(pos {rec['pos']:.3f} neg {rec['neg']:.3f}) {rec['time']:.0f}s", flush=True)
        if step % tcfg.eval_every == 0 or step == tcfg.steps:
            rec = {"step": step, "split": "val"}
            if val_items:
                rec.update(validate(model, val_items, cache, np.random.default_rng(1234)))
            log.write(json.dumps(rec) + "\n")
            log.flush()
            score = rec.get("val_top3", -1.0)
            if progress and val_items:
                print("evaluator val " + " ".join(f"{k} {v:.3f}" for k, v in rec.items() if k.startswith("val_")), flush=True)
            if score >= best:  # without val (too small) every check counts: the last is kept
                best = score
                save(out / "evaluator.pt", model, {**meta, "step": step, "val": rec})
    log.close()
    plot_curves(out / "metrics.jsonl", out / "curves.png")
    return out / "evaluator.pt"


def plot_curves(log_path: Path, png: Path) -> None:
    """Loss (train) and R-precision / MM-Dist (val) against step."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recs = [json.loads(line) for line in open(log_path)]
    tr = [r for r in recs if r.get("split") == "train"]
    va = [r for r in recs if r.get("split") == "val"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot([r["step"] for r in tr], [r["pos"] for r in tr], label="matched d^2")
    ax[0].plot([r["step"] for r in tr], [r["neg"] for r in tr], label="mismatched hinge^2")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].set_title("evaluator training loss")
    ax[0].legend()
    for k in ("val_top1", "val_top3"):
        if any(k in r for r in va):
            ax[1].plot([r["step"] for r in va], [r[k] for r in va], marker="o", label=k)
    ax[1].set_xlabel("step")
    ax[1].set_title("val R-precision (real data)")
    ax[1].set_ylim(0, 1)
    if ax[1].lines:
        ax[1].legend()
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
