"""Stage 1: the BPST VQ-VAE (paper Sec. 3.2, Eq. 3-4).

x_norm (B, T, D) -> [BPST spatial transformer] -> f_s (B, T, (n+1) W) -> TCN_enc (x4 down in time)
-> F_st (B, T/4, D_C) -> EMA codebook C (K x D_C, dead-code reset) -> TCN_dec (x4 up) -> x_hat (B, T, D).
With `VQConfig.bpst = False` the TCN reads the D-dim vectors directly (the "w/o BPST" baseline, AS4).

Training may start with `TrainVQConfig.ae_warmup` steps of a plain autoencoder (the decoder reads
F_st unquantised); the codebook is then seeded from encoder outputs at the first quantised step.
On a short CPU budget this keeps the encoder from collapsing small motions (an arm raised left or
right) onto one code before it has learnt to tell them apart (measured: docs/models.md).

Loss (Eq. 3): L = L_rec + alpha L_vel + beta L_com, with smooth-L1 reconstruction, smooth-L1 on the
local-velocity dims (the true velocities of the HumanML3D vector), and commitment ||F_st - sg[C]||^2.
The paper writes L1; the authors' code and T2M-GPT use smooth-L1, and so do we: under plain L1
every error pulls equally, so the few large errors of a raised arm lose to the many small ones
elsewhere (measured, docs/models.md: an arm moves 0.09 of its real amount after 200 autoencoder
steps with L1, 0.42 with smooth-L1). L_emb is
carried out by the EMA codebook update (as T2M-GPT / the paper's [47] do) rather than by a gradient.

Departure from the paper (`VQConfig.decoder_text_dim`, used by the shipped model): the decoder may
also read the caption's sentence feature through FiLM layers. Measured on the built-in corpus, the
codes carry where a limb is but not how fast it gets there ("quickly" and "slowly" clips share
codes), so a codes-only decoder draws every movement at one mean pace; with the caption and a loss
on each window's peak speed (`alpha_end_peak`) it draws the pace the caption asks for
(docs/models.md, "Where the pace is lost").

Residual quantisation (MoMask, Guo et al. 2024; `VQConfig.residual_layers` R, default 0 = the paper's
single codebook): after the base codebook C_0 codes F_st, residual layer r (its own EMA codebook C_r
with dead-code reset) codes what the layers before it left, F_st - sum_{s<r} C_s[c_s]; the decoder
reads the sum of the layers' vectors. Each layer's commitment term is on its own residual, and the
loss sums them. Quantizer dropout (`quantizer_dropout`): in training a batch keeps, with that
probability, only a uniform 0..R of its residual layers, so the decoder learns to draw from fewer.
The base codes are the same as a single codebook's: `encode` gives them (what the GLA generator is
trained on); `encode_residual` gives every layer's (B, M, 1 + R), and `decode` reads either.
"""
from __future__ import annotations

import torch
import torch.distributed as dist
import torch.nn as nn
import torch.nn.functional as F

from attt2m.models.bpst import BPST
from attt2m.models.config import VQConfig

__all__ = ["VQVAE", "VQConfig", "QuantizeEMAReset"]


def get_skel(name: str):
    from attt2m.motion.skeleton import get_skeleton

    return get_skeleton(name)


class ResBlock(nn.Module):
    def __init__(self, width: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, 1)

    def forward(self, x):                                            # x (B, C, T)
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


def res_stack(width: int, depth: int) -> nn.Sequential:
    return nn.Sequential(*[ResBlock(width, 3 ** d) for d in reversed(range(depth))])   # dilations ..., 9, 3, 1


class TCNEncoder(nn.Module):
    """(B, C_in, T) -> (B, D_C, T / 2^down_t)."""

    def __init__(self, c_in: int, width: int, code_dim: int, depth: int, down_t: int):
        super().__init__()
        layers = [nn.Conv1d(c_in, width, 3, padding=1), nn.ReLU()]
        for _ in range(down_t):
            layers += [nn.Conv1d(width, width, 4, stride=2, padding=1), res_stack(width, depth)]
        layers += [nn.Conv1d(width, code_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


class FiLM(nn.Module):
    """Feature-wise modulation by the caption: h * (1 + gamma(s)) + beta(s) at each of `sites`
    decoder layers. s (B, S) -> a shared rank-r projection -> per-site (gamma, beta) of `width`
    channels; the per-site layers start at zero, so a fresh FiLM leaves the decoder as it was."""

    def __init__(self, text_dim: int, rank: int, width: int, sites: int):
        super().__init__()
        self.proj = nn.Linear(text_dim, rank)
        self.out = nn.ModuleList(nn.Linear(rank, 2 * width) for _ in range(sites))
        for f in self.out:
            nn.init.zeros_(f.weight)
            nn.init.zeros_(f.bias)

    def forward(self, s):                                            # s (B, S) -> [(gamma, beta) (B, W, 1)]
        r = self.proj(s)                                             # (B, r)
        return [f(r).unsqueeze(-1).chunk(2, 1) for f in self.out]


class TCNDecoder(nn.Module):
    """(B, D_C, M) [+ sentence (B, S)] -> (B, D, M * 2^down_t)."""

    def __init__(self, code_dim: int, width: int, c_out: int, depth: int, down_t: int,
                 text_dim: int = 0, film_rank: int = 64):
        super().__init__()
        layers = [nn.Conv1d(code_dim, width, 3, padding=1), nn.ReLU()]
        for _ in range(down_t):
            layers += [res_stack(width, depth), nn.Upsample(scale_factor=2, mode="nearest"),
                       nn.Conv1d(width, width, 3, padding=1)]
        layers += [nn.Conv1d(width, width, 3, padding=1), nn.ReLU(), nn.Conv1d(width, c_out, 3, padding=1)]
        self.net = nn.Sequential(*layers)
        # FiLM sites: after the first ReLU and after each upsampling's conv (net indices 1, 4, 7, ...)
        self.sites = [1 + 3 * i for i in range(down_t + 1)] if text_dim else []
        self.film = FiLM(text_dim, film_rank, width, len(self.sites)) if text_dim else None

    def forward(self, x, s=None):                                    # x (B, D_C, M), s (B, S)
        if self.film is None:
            return self.net(x)
        if s is None:
            raise ValueError("this VQ decoder reads the caption: pass the sentence feature (B, S)")
        mods = dict(zip(self.sites, self.film(s)))
        for i, layer in enumerate(self.net):
            x = layer(x)
            if i in mods:
                gamma, beta = mods[i]
                x = x * (1 + gamma) + beta
        return x


class QuantizeEMAReset(nn.Module):
    """EMA codebook C (K, D_C) with reset of dead codes: a code whose EMA count (uses per batch)
    falls below `reset_share` x N / K (N vectors per batch) takes a random encoder output.
    T2M-GPT resets below a count of 1 at N / K = 8 (batch 256 x 16 codes, K = 512): share 1/8.
    A fixed 1 at our N / K = 2 would reset every code used less than half the uniform rate each
    step, so rare motions never keep a code. Under torch.distributed the EMA statistics are summed
    over ranks and resets come from rank 0."""

    def __init__(self, K: int, dim: int, decay: float, reset_share: float = 0.125):
        super().__init__()
        self.K, self.dim, self.decay, self.reset_share = K, dim, decay, reset_share
        self.register_buffer("codebook", torch.zeros(K, dim))
        self.register_buffer("code_sum", torch.zeros(K, dim))
        self.register_buffer("code_count", torch.zeros(K))
        self.register_buffer("initted", torch.zeros((), dtype=torch.bool))

    def _random_rows(self, x, n):                                    # x (N, D_C) -> (n, D_C)
        reps = (n + x.shape[0] - 1) // x.shape[0]
        xr = x.repeat(reps, 1) if reps > 1 else x
        xr = xr + torch.randn_like(xr) * (0.01 / max(self.dim, 1) ** 0.5) if reps > 1 else xr
        out = xr[torch.randperm(xr.shape[0], device=x.device)[:n]].contiguous()
        if dist.is_available() and dist.is_initialized():
            dist.broadcast(out, src=0)
        return out

    def quantize(self, x):                                           # x (N, D_C) -> codes (N,)
        d = (x.pow(2).sum(1, keepdim=True) - 2 * x @ self.codebook.t() + self.codebook.pow(2).sum(1)[None])
        return d.argmin(1)

    def dequantize(self, codes):                                     # codes (...) -> (..., D_C)
        return F.embedding(codes, self.codebook)

    @torch.no_grad()
    def _init(self, x):                                              # first batch seeds the codebook
        init = self._random_rows(x, self.K)
        self.codebook.copy_(init)
        self.code_sum.copy_(init)
        self.code_count.fill_(1.0)
        self.initted.fill_(True)

    @torch.no_grad()
    def _update(self, x, codes):                                     # EMA update + dead-code reset
        onehot = F.one_hot(codes, self.K).type(x.dtype)              # (N, K)
        code_sum, code_count = onehot.t() @ x, onehot.sum(0)         # (K, D_C), (K,)
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(code_sum)
            dist.all_reduce(code_count)
        self.code_sum.mul_(self.decay).add_(code_sum, alpha=1 - self.decay)
        self.code_count.mul_(self.decay).add_(code_count, alpha=1 - self.decay)
        alive = self.reset_share * float(code_count.sum()) / self.K   # uses per batch a live code keeps
        usage = (self.code_count >= alive).unsqueeze(1).type(x.dtype)  # (K, 1)
        updated = self.code_sum / self.code_count.clamp(min=1e-8).unsqueeze(1)
        random = self._random_rows(x, self.K)
        self.codebook.copy_(usage * updated + (1 - usage) * random)
        return code_count

    def nearest(self, x, learn: bool = True):                       # x (N, D_C)
        """-> the nearest codes' vectors x_q (N, D_C) (the codebook before this batch's update), codes (N,),
        commitment ||x - sg[x_q]||^2 and the batch's perplexity; in training (and `learn`) the EMA update
        and dead-code reset follow."""
        if self.training and learn:
            if not bool(self.initted):
                self._init(x.detach())
            codes = self.quantize(x.detach())
            x_q = self.dequantize(codes)                             # the codebook before this update
            counts = self._update(x.detach(), codes)
            prob = counts / counts.sum().clamp(min=1)
        else:
            codes = self.quantize(x)
            x_q = self.dequantize(codes)
            prob = torch.bincount(codes, minlength=self.K).type(x.dtype) / max(codes.numel(), 1)
        perplexity = torch.exp(-(prob * torch.log(prob + 1e-7)).sum())
        commit = F.mse_loss(x, x_q.detach())
        return x_q, codes, commit, perplexity

    def forward(self, x):                                            # x (N, D_C)
        x_q, codes, commit, perplexity = self.nearest(x)
        return x + (x_q - x).detach(), codes, commit, perplexity     # straight-through


POS_VEL_BETA = 0.05  # normalised units; a frame-to-frame change of the ric dims is ~0.06 on average
PEAK_WINDOW = 8      # frames of a window of VQVAE.end_peak


class VQVAE(nn.Module):
    def __init__(self, cfg: VQConfig, skel=None):
        super().__init__()
        self.cfg = cfg
        skel = skel or get_skel(cfg.skeleton)
        self.skel_name, self.n_joints, self.feature_dim = skel.name, skel.n_joints, skel.feature_dim
        D = skel.feature_dim
        self.vel_slice = skel.layout["local_velocity"]                     # local velocities
        self.ric_slice = skel.layout["ric"]                                # root-relative positions
        # the ric dims (x, y, z) of the chain ends: hands, feet, head (joint j > 0 sits at 3(j-1))
        ends = [c[-1] for c in skel.kinematic_chain]
        self.register_buffer("end_dims", torch.tensor(
            [self.ric_slice.start + 3 * (j - 1) + k for j in ends for k in range(3)]), persistent=False)
        # the ends whose peak speed `end_peak` asks for: hands and head, not the feet (on the feet it
        # lifts walking feet off the floor together: "flight", measured in docs/models.md)
        feet = set(skel.feet_left) | set(skel.feet_right)
        self.register_buffer("peak_ends", torch.tensor([i for i, j in enumerate(ends) if j not in feet]),
                             persistent=False)
        self.frames_per_code = 2 ** cfg.down_t
        if cfg.bpst:
            self.spatial = BPST(skel, cfg.spatial_width, cfg.spatial_layers, cfg.spatial_heads,
                                cfg.spatial_ffn, cfg.dropout)
            c_in = self.spatial.out_dim
        else:
            self.spatial = None
            c_in = D
        self.encoder = TCNEncoder(c_in, cfg.width, cfg.code_dim, cfg.depth, cfg.down_t)
        self.quantizer = QuantizeEMAReset(cfg.codebook_size, cfg.code_dim, cfg.ema_decay, cfg.reset_share)
        if cfg.residual_layers < 0 or not 0 <= cfg.quantizer_dropout <= 1:
            raise ValueError(f"VQConfig: residual_layers {cfg.residual_layers} must be >= 0 and quantizer_dropout "
                             f"{cfg.quantizer_dropout} in [0, 1]")
        K_res = cfg.residual_codebook_size or cfg.codebook_size
        self.residual_quantizers = nn.ModuleList(QuantizeEMAReset(K_res, cfg.code_dim, cfg.ema_decay, cfg.reset_share)
                                                 for _ in range(cfg.residual_layers))
        self.decoder = TCNDecoder(cfg.code_dim, cfg.width, D, cfg.depth, cfg.down_t,
                                  cfg.decoder_text_dim, cfg.film_rank)
        self.codes_frozen = False

    def freeze_codes(self):
        """From here on only the decoder learns (TrainVQConfig.decoder_steps): BPST, encoder and
        codebooks (the residual ones too) get no gradient and stay in eval mode (no dropout, no EMA
        update, no reset), so every motion keeps the codes the generator is trained on. Quantizer
        dropout still picks how many residual layers the decoder reads, so it stays good at every depth
        (the base codes alone are what a generator without residual layers gives it)."""
        self.codes_frozen = True
        for m in self._code_side():
            m.requires_grad_(False)
        return self.train(self.training)

    def _code_side(self) -> list[nn.Module]:                        # what turns a motion into codes
        return [m for m in (self.spatial, self.encoder, self.quantizer, self.residual_quantizers) if m is not None]

    @property
    def quantizers(self) -> list[QuantizeEMAReset]:                  # C_0 (the base), C_1 .. C_R
        return [self.quantizer, *self.residual_quantizers]

    def first_layers(self, n: int) -> "VQVAE":
        """A copy that codes and decodes with the base layer and the first n residual layers alone
        (0 <= n <= R): the depth quantizer dropout trains the decoder to read (`attt2m export
        --residual-layers`)."""
        import copy
        import dataclasses

        R = self.cfg.residual_layers
        if not 0 <= n <= R:
            raise ValueError(f"first_layers({n}): this VQ-VAE has {R} residual layers")
        m = copy.deepcopy(self)
        m.cfg = dataclasses.replace(self.cfg, residual_layers=n)
        m.residual_quantizers = nn.ModuleList(list(m.residual_quantizers)[:n])
        return m

    def train(self, mode: bool = True):
        super().train(mode)
        if self.codes_frozen:
            for m in self._code_side():
                m.eval()
        return self

    def _check(self, x):
        if x.dim() != 3 or x.shape[-1] != self.feature_dim:
            raise ValueError(f"VQVAE expects (B, T, {self.feature_dim}) features, got {tuple(x.shape)}")
        if x.shape[1] % self.frames_per_code:
            raise ValueError(f"VQVAE: T = {x.shape[1]} frames is not a multiple of {self.frames_per_code}")

    def features(self, x):                                          # x (B, T, D) -> F_st (B, T/4, D_C)
        self._check(x)
        f = self.spatial(x) if self.spatial is not None else x       # (B, T, C_in)
        return self.encoder(f.transpose(1, 2)).transpose(1, 2)

    def kept_layers(self, layers=None) -> int:
        """q, the residual layers a pass codes: `layers` (0..R), or all R when None."""
        R = self.cfg.residual_layers
        if layers is None:
            return R
        if not 0 <= layers <= R:
            raise ValueError(f"layers {layers}: this VQ-VAE has {R} residual layers")
        return layers

    def dropout_layers(self) -> int:
        """Quantizer dropout (MoMask), one draw per batch: with probability `quantizer_dropout` a uniform
        q in 0..R, else R; rank 0's draw under torch.distributed (every rank then updates the same layers)."""
        R, p = self.cfg.residual_layers, self.cfg.quantizer_dropout
        if not (R and p):
            return R
        drop, q = torch.rand(()) < p, torch.randint(0, R + 1, ())
        q = torch.where(drop, q, R).to(self.quantizer.codebook.device)
        if dist.is_available() and dist.is_initialized():
            dist.broadcast(q, src=0)
        return int(q)

    def quantise(self, F_st, layers=None, learn: bool = True):
        """F_st (B, M, D_C) -> z (B, M, D_C), codes (B, M, 1 + q), commit (), perplexities [1 + R].
        C_0 codes F_st, residual layer r codes residual_r = F_st - sum_{s<r} x_q_s; z = F_st + sg[sum_s x_q_s
        - F_st] (straight-through: the encoder's gradient passes once). commit sums each layer's
        ||residual_r - sg[x_q_r]||^2. q: `layers`, else R, or in training (and `learn`) quantizer dropout's.
        In training a dropped layer (r > q) is measured (its perplexity, no update) but neither learnt from
        nor decoded. `learn=False`: no EMA update or reset, no dropout, whatever the mode; layers 0..q only."""
        B, M, C = F_st.shape
        learn = learn and self.quantizer.training
        q = self.dropout_layers() if layers is None and learn else self.kept_layers(layers)
        x = F_st.reshape(B * M, C)
        residual, codes, perplexities = x, [], []
        for r, quantizer in enumerate(self.quantizers if learn else self.quantizers[:1 + q]):
            x_q, c, commit_r, perplexity = quantizer.nearest(residual, learn=learn and r <= q)
            perplexities.append(perplexity)
            if r <= q:
                z_hat = x_q if r == 0 else z_hat + x_q                   # (N, D_C) the sum of the layers' vectors
                commit = commit_r if r == 0 else commit + commit_r
                codes.append(c)
            residual = residual - x_q
        z = x + (z_hat - x).detach()
        return z.reshape(B, M, C), torch.stack(codes, -1).view(B, M, -1), commit, perplexities

    def encode_residual(self, x_norm, layers=None):                 # (B, T, D) -> codes (B, T/4, 1 + q)
        """Every layer's codes, the base first (q = `layers`, or all R); no codebook update in any mode."""
        return self.quantise(self.features(x_norm), layers, learn=False)[1]

    def encode(self, x_norm):                                        # (B, T, D) -> codes (B, T/4)
        """The base codes (those of a single codebook, what the generator writes)."""
        return self.encode_residual(x_norm, 0)[..., 0]

    @property
    def reads_sentence(self) -> bool:                                # the decoder's FiLM (VQConfig.decoder_text_dim)
        return self.decoder.film is not None

    def dequantise(self, codes):                                     # codes (B, M) or (B, M, 1 + q) -> z (B, M, D_C)
        """The sum of the layers' vectors: (B, M) base codes alone, (B, M, 1 + q) the base and q residual layers."""
        if codes.dim() == 2:
            return self.quantizer.dequantize(codes)
        if not 1 <= codes.shape[-1] <= len(self.quantizers):
            raise ValueError(f"codes {tuple(codes.shape)}: this VQ-VAE has 1 + {self.cfg.residual_layers} layers")
        for r, (quantizer, c) in enumerate(zip(self.quantizers, codes.unbind(-1))):
            z = quantizer.dequantize(c) if r == 0 else z + quantizer.dequantize(c)
        return z

    def decode(self, codes, sentence=None):                          # codes (B, M [, 1 + q]) [, s (B, S)] -> x_norm (B, 4M, D)
        z = self.dequantise(codes)                                   # (B, M, D_C)
        return self.decoder(z.transpose(1, 2), sentence).transpose(1, 2)

    def end_speeds(self, x):                                         # x (B, T, D) -> (B, T-1, E)
        """|p_t+1 - p_t| of each chain end (hands, feet, head) in the ric dims: the pace that the
        captions' "quickly" / "slowly" are about (normalised units, one Std for all ric dims)."""
        d = (x[:, 1:, self.end_dims] - x[:, :-1, self.end_dims]).unflatten(-1, (-1, 3))
        return torch.sqrt(d.square().sum(-1) + 1e-8)

    def end_peak(self, x_hat, x):
        """Mean |peak decoded speed - peak true speed| of the hands and head in 8-frame windows (two
        offsets, half a window apart): a quick arm must reach its speed somewhere in the window;
        where exactly is left to the other terms. (B, T, D) x2 -> ()."""
        a, b = (self.end_speeds(t)[..., self.peak_ends] for t in (x_hat, x))   # (B, T-1, E')
        out = []
        for o in (0, PEAK_WINDOW // 2):
            n = (a.shape[1] - o) // PEAK_WINDOW * PEAK_WINDOW
            wa, wb = (t[:, o:o + n].unflatten(1, (-1, PEAK_WINDOW)) for t in (a, b))   # (B, n/W, W, E)
            out.append((wa.amax(2) - wb.amax(2)).abs().mean())
        return torch.stack(out).mean()

    def forward(self, x, quantise: bool = True, sentence=None, codes=None):   # x (B, T, D), sentence (B, S)
        """quantise=False (training warm-up only): the decoder reads F_st itself, no codebook.
        `sentence`: the caption's sentence feature, for a decoder with FiLM (VQConfig.decoder_text_dim).
        `codes` (B, T/4 [, 1 + q]) int64: codes from elsewhere for the decoder to read, as `decode` reads
        them (a generator's base codes during the decoder-only steps, TrainVQConfig.generator); a base
        code -1 keeps the encoder's codes there."""
        F_st = self.features(x)
        if quantise:
            frozen_depth = self.dropout_layers() if self.codes_frozen and self.training else None
            z, kept, commit, perplexities = self.quantise(F_st, frozen_depth)
            layers = kept.shape[-1] - 1
        else:
            z, commit, layers = F_st, F_st.new_zeros(()), 0
            perplexities = [F_st.new_zeros(())] * len(self.quantizers)
        if codes is not None:
            base = codes if codes.dim() == 2 else codes[..., 0]
            z = torch.where((base >= 0)[..., None], self.dequantise(codes.clamp(min=0)), z)
        x_hat = self.decoder(z.transpose(1, 2), sentence).transpose(1, 2)  # (B, T, D)
        rec = F.smooth_l1_loss(x_hat, x)
        vel = F.smooth_l1_loss(x_hat[..., self.vel_slice], x[..., self.vel_slice])
        # the velocity dims above are separate outputs that the joint recovery never reads; this
        # term asks the decoded positions themselves to move at the right pace (B, T-1, 3(J-1))
        d_hat, d = (a[:, 1:, self.ric_slice] - a[:, :-1, self.ric_slice] for a in (x_hat, x))
        pos_vel = F.smooth_l1_loss(d_hat, d, beta=POS_VEL_BETA)
        # a blurred oscillation of a hand scores well on the terms above and badly on this one (off by
        # default: it did not bring back the pace at this budget, docs/models.md "Where the pace is lost")
        end_speed = F.l1_loss(self.end_speeds(x_hat), self.end_speeds(x))
        # the peak speed of each window: with the caption (FiLM) this brings back "quickly" (docs/models.md)
        end_peak = self.end_peak(x_hat, x)
        loss = (rec + self.cfg.alpha_vel * vel + self.cfg.alpha_pos_vel * pos_vel
                + self.cfg.alpha_end_speed * end_speed + self.cfg.alpha_end_peak * end_peak
                + self.cfg.beta_commit * commit)
        out = {"loss": loss, "rec": rec, "vel": vel, "pos_vel": pos_vel, "end_speed": end_speed,
               "end_peak": end_peak, "commit": commit, "perplexity": perplexities[0]}
        if self.residual_quantizers:                                 # each residual layer's use, the layers kept
            out.update({f"perplexity_{r}": p for r, p in enumerate(perplexities[1:], 1)},
                       layers_kept=F_st.new_tensor(float(layers)))
        return x_hat, out
