"""Config dataclasses of both stages and their training runs.

Defaults = the shipped CPU model (trains in 1-2 hours on a 2-core CPU, README; runs 49 generator
steps in the browser in ~100 ms). `preset("paper")` gives the paper's sizes (the authors'
released configuration: VQ width 128 / code 512 x 512, GPT width 1024, 2 local + 18 global).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


@dataclass
class VQConfig:
    skeleton: str = "t2m"         # attt2m.motion.skeleton name: t2m (263 dims) or kit (251 dims)
    bpst: bool = True             # False = the "w/o BPST" baseline: plain temporal conv encoder
    spatial_width: int = 64       # token width of the BPST spatial transformer
    spatial_layers: int = 1
    spatial_heads: int = 4
    spatial_ffn: int = 128
    width: int = 256              # TCN channels (encoder and decoder)
    depth: int = 2                # residual blocks per resolution (dilations 9, 3, 1 cycled ... ending in 1)
    down_t: int = 2               # number of stride-2 downsamplings: 2 -> x4 (one code = 4 frames)
    codebook_size: int = 256      # K
    code_dim: int = 256           # D_C
    ema_decay: float = 0.99
    reset_share: float = 0.125    # reset a code used less than this share of N / K per batch (vqvae.py)
    # Residual quantisation (MoMask; not in the paper): R more EMA codebooks after the base one, layer r
    # coding what the layers before it left of F_st; the decoder reads the sum (vqvae.py). 0 = one codebook.
    residual_layers: int = 0
    residual_codebook_size: int = 0  # K of each residual layer; 0 = codebook_size (MoMask's choice)
    quantizer_dropout: float = 0.2  # training: with this probability a batch keeps a uniform 0..R residual layers
    dropout: float = 0.1
    # loss (Eq. 3-4); L_emb is replaced by the EMA codebook update, as in the paper / T2M-GPT
    alpha_vel: float = 0.5
    alpha_pos_vel: float = 0.0    # smooth-L1 (beta POS_VEL_BETA) on the frame-to-frame change of the ric positions
    alpha_end_speed: float = 0.0  # L1 on the per-frame speed of the chain ends (hands, feet, head; vqvae.py)
    alpha_end_peak: float = 0.0   # L1 on each 8-frame window's peak speed of the chain ends (vqvae.py)
    # The decoder may also read the caption (not in the paper): FiLM from the sentence feature after
    # its first ReLU and after each upsampling (vqvae.py). 0 = codes only (the paper); 384 = MiniLM.
    decoder_text_dim: int = 0
    film_rank: int = 64           # the sentence feature's shared projection before the per-site FiLM layers
    beta_commit: float = 0.02


@dataclass
class GLAConfig:
    codebook_size: int = 256      # K; end_id = K, pad_id = K + 1
    max_codes: int = 49           # at most 49 codes = 196 frames; block = 1 sentence + 49 codes
    text_dim: int = 384           # MiniLM feature size
    d_model: int = 256
    n_head: int = 4
    n_layer_local: int = 2        # Trans_local: motion-word cross-attention blocks
    n_layer_global: int = 4       # Trans_global: causal motion-sentence self-attention blocks
    ffn_mult: int = 4
    dropout: float = 0.1
    pkeep: float = 0.5            # training input corruption (T2M-GPT): keep a code with this probability
    local_attention: bool = True  # LA switch (ablations AS1-AS5, see gla.py)
    global_attention: bool = True # GA switch

    @property
    def end_id(self) -> int:
        return self.codebook_size

    @property
    def pad_id(self) -> int:
        return self.codebook_size + 1

    @property
    def head_dim(self) -> int:
        return self.d_model // self.n_head


@dataclass
class ResidualConfig:
    """The residual generator (models/residual.py; MoMask's residual transformer, not in the paper).
    The three code sizes come from the VQ checkpoint when training starts."""
    codebook_size: int = 256      # K of the base layer (the GLA's codes)
    residual_codebook_size: int = 256  # K_res of each residual layer
    residual_layers: int = 3      # R: the layers 1..R this model writes, one pass each
    max_codes: int = 49           # positions (codes of 4 frames) of a motion
    text_dim: int = 384           # MiniLM feature size
    d_model: int = 256
    n_head: int = 4
    n_layer: int = 4              # blocks: bidirectional self-attention, cross-attention to the words, FFN
    ffn_mult: int = 4
    dropout: float = 0.1
    word_attention: bool = True   # False: no cross-attention to the words (the sentence token alone)

    @property
    def head_dim(self) -> int:
        return self.d_model // self.n_head


@dataclass
class TrainVQConfig:
    model: VQConfig = field(default_factory=VQConfig)
    steps: int = 2400            # the shipped model (README); the paper: 300k
    batch_size: int = 40
    window: int = 48              # frames per training window (motions shorter than this are left out:
                                  # at 64, 39% of the single-arm clips of the corpus were)
    ae_warmup: int = 300          # first steps as a plain autoencoder, no codebook (vqvae.py); paper: 0
    decoder_steps: int = 4800     # after `steps`: the decoder alone learns on the fixed codes (VQVAE.freeze_codes); paper: 0
    generator: str = ""           # decoder-only steps on a generator's codes too (not in the paper): a GLA run
                                  # whose teacher-forced samples (given the clip's true earlier codes and a
                                  # caption) replace the codes of a share of the windows, so the decoder learns
                                  # to draw the true motion from the codes a generator writes
    generator_share: float = 0.5  # the share of a batch's windows whose codes the generator writes
    generator_temperature: float = 0.7
    residual_generator: str = ""  # with `generator`: a residual generator run that writes the first
                                  # `residual_generator_layers` residual layers over those windows' base codes
                                  # (one pass a layer, top 10 % of K_res), so the decoder reads what an export
                                  # with --residual-layers N gives it; "": those windows decode their base codes alone
    residual_generator_layers: int = 1
    residual_generator_temperature: float = 1.0
    lr: float = 2e-4
    warmup: int = 100
    lr_decay_at: float = 0.8      # lr x lr_decay after this fraction of the steps
    lr_decay: float = 0.05
    weight_decay: float = 0.0
    betas: tuple = (0.9, 0.99)
    seed: int = 0
    log_every: int = 10
    eval_every: int = 250
    ckpt_every: int = 100


@dataclass
class TrainGPTConfig:
    model: GLAConfig = field(default_factory=GLAConfig)
    steps: int = 3000            # the shipped model (README); the paper: 300k
    batch_size: int = 64
    lr: float = 3e-4
    warmup: int = 100
    lr_decay_at: float = 0.75
    lr_decay: float = 0.05
    weight_decay: float = 1e-6
    betas: tuple = (0.5, 0.9)
    phases: int = 2               # frame offsets at which motions are tokenised (1-4; 4 = every 4-frame phase)
    cond_drop: float = 0.0        # classifier-free guidance: a caption is replaced by the empty condition
                                  # (gla.empty_condition) with this probability; not in the paper
    teacher: str = ""             # guidance distillation (not in the paper): a generator run trained with
                                  # cond_drop; the loss is then the KL divergence from its guided next-code
                                  # distribution (scale teacher_guidance), so one row samples like two
    teacher_guidance: float = 1.5
    init_global_layers: str = ""  # with --init from a deeper generator: which of its Trans_global blocks
                                  # this model's n_layer_global blocks start from, e.g. "0,3" ("" = all)
    continuation_share: float = 0.0  # continuation (not in the paper; training/gpt.py): this share of the samples
                                  # is the last <= 12 codes of a timed segment, then the next segment's codes and
                                  # end, given that segment's caption; no loss on the prefix. 0 = no continuation
    attribute_mask_share: float = 0.0  # attribute masking (not in the paper; training/gpt.py): this share of the
                                  # samples reads the sentence feature of its caption without the speed,
                                  # repetition, direction, path and side phrases (data.text.attribute_free)
    teacher_reads_caption: bool = False  # with a teacher and attribute masking: the teacher reads the caption's own
                                  # sentence feature where the student reads the attribute-free one, so the
                                  # student learns to take the attributes from the words (training/gpt.py)
    seed: int = 0
    log_every: int = 10
    eval_every: int = 250
    ckpt_every: int = 100


@dataclass
class TrainResidualConfig:
    model: ResidualConfig = field(default_factory=ResidualConfig)
    steps: int = 3000             # ~1 hour at 1 thread for the cpu size (docs/models.md)
    batch_size: int = 64
    lr: float = 3e-4
    warmup: int = 100
    lr_decay_at: float = 0.75
    lr_decay: float = 0.05
    weight_decay: float = 1e-6
    betas: tuple = (0.9, 0.99)
    phases: int = 2               # frame offsets at which motions are tokenised (as TrainGPTConfig.phases)
    cond_drop: float = 0.1        # a caption is replaced by the empty condition with this probability (guidance)
    layers: int = 0               # learn the VQ-VAE's residual layers 1..n alone (0: all R); the model writes those n,
                                  # as `attt2m export --residual-layers n` exports a model of all R
    init_blocks: str = ""         # with --init from a deeper residual generator: which of its blocks this
                                  # model's n_layer blocks start from, e.g. "0,3" ("" = all)
    seed: int = 0
    log_every: int = 10
    eval_every: int = 250
    ckpt_every: int = 100


PRESETS = {
    "cpu": {},
    "paper": {
        "vq": dict(spatial_width=128, spatial_layers=2, spatial_heads=4, spatial_ffn=512, width=512,
                   depth=3, codebook_size=512, code_dim=512, dropout=0.2),
        "vq_train": dict(steps=300_000, batch_size=256, window=64, warmup=1000, lr_decay_at=2 / 3, ae_warmup=0,
                         decoder_steps=0),
        "gpt": dict(codebook_size=512, d_model=1024, n_head=16, n_layer_local=2, n_layer_global=18),
        "gpt_train": dict(steps=300_000, batch_size=128, lr=1e-4, warmup=1000, lr_decay_at=0.5, phases=4),
    },
    # tiny: for tests only (seconds per step on one thread)
    "tiny": {
        "vq": dict(spatial_width=16, spatial_layers=1, spatial_heads=2, spatial_ffn=32,
                   width=32, depth=1, codebook_size=32, code_dim=16),
        "vq_train": dict(steps=6, batch_size=4, window=16, warmup=2, ae_warmup=2, decoder_steps=0, log_every=1, eval_every=3,
                         ckpt_every=2),
        "gpt": dict(codebook_size=32, d_model=32, n_head=2, n_layer_local=1, n_layer_global=2, max_codes=12),
        "gpt_train": dict(steps=6, batch_size=4, warmup=2, log_every=1, eval_every=3, ckpt_every=2, phases=4),
        "residual": dict(codebook_size=32, residual_codebook_size=32, residual_layers=2, d_model=32, n_head=2,
                         n_layer=2, max_codes=12),
        "residual_train": dict(steps=6, batch_size=4, warmup=2, log_every=1, eval_every=3, ckpt_every=2, phases=4),
    },
}


def preset(stage: str, name: str = "cpu"):
    """A training config for `stage` ('vq' | 'gpt' | 'residual') with the named preset applied."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    p = PRESETS[name]
    if stage == "vq":
        return TrainVQConfig(model=VQConfig(**p.get("vq", {})), **p.get("vq_train", {}))
    if stage == "gpt":
        return TrainGPTConfig(model=GLAConfig(**p.get("gpt", {})), **p.get("gpt_train", {}))
    if stage == "residual":
        return TrainResidualConfig(model=ResidualConfig(**p.get("residual", {})), **p.get("residual_train", {}))
    raise ValueError(f"unknown stage {stage!r}; choose 'vq', 'gpt' or 'residual'")


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(cls, d: dict):
    """Rebuild a (nested) config dataclass from `to_dict` output; unknown keys are an error."""
    names = {f.name: f for f in dataclasses.fields(cls)}
    bad = sorted(set(d) - set(names))
    if bad:
        raise ValueError(f"{cls.__name__}: unknown config field(s) {bad}")
    kw = {}
    for k, v in d.items():
        t = names[k].type
        sub = {"VQConfig": VQConfig, "GLAConfig": GLAConfig, "ResidualConfig": ResidualConfig}.get(t if isinstance(t, str) else getattr(t, "__name__", ""))
        kw[k] = from_dict(sub, v) if sub is not None and isinstance(v, dict) else (tuple(v) if k == "betas" else v)
    return cls(**kw)
