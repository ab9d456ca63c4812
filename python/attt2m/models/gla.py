"""Stage 2: the Global and Local Attention (GLA) generative transformer (paper Sec. 3.3).

Inputs: motion codes C = {c_i} (K codes, end_id = K, pad_id = K + 1), word features e_w (N, 384),
sentence feature e_Omega (384).
- Trans_local (Eq. 5-6): every motion-code token (code embedding + position) is the query of a
  cross-attention over the projected word features (keys/values); padding words are masked, every
  real word is visible to every motion token (no causal mask over words). Then an FFN. The output
  is C_w. Each block's attention weights (B, H, T, N) can be returned (the paper's Fig. 8).
- Trans_global: the projected sentence feature is prepended to C_w (position 0) and causal
  self-attention runs over [e_Omega, C_w]; a head predicts the next code or the end token.
  Logits at position p predict code p (0-based): position 0 (the sentence alone) gives the first.

Ablation switches (the paper's Table 3; BPST is the stage-1 switch `VQConfig.bpst`):
- AS5 full model: local_attention = global_attention = True.
- AS2 "w/o LA" (global only, = T2M-GPT's conditional transformer): code embeddings go straight
  into Trans_global after the sentence token.
- AS3 "w/o GA" (local only): no sentence token takes part in the self-attention. Position 0 holds a
  learned start token; it and every code token pass through Trans_local (so the first code still
  sees the words); the causal stack then runs over the motion tokens only (it is still needed to
  generate autoregressively), with no motion-sentence attention.
- AS1 both off, "vanilla transformer with concatenation": every token (learned start token, then
  the codes) is concatenated channel-wise with the sentence feature, projected to d_model, and a
  vanilla causal transformer runs over them; words are not used.
AS4 = AS5 with the w/o-BPST VQ-VAE.

`step()` is one incremental decoding step with a KV cache of the global layers: `word_kv` (the
words' keys / values, once per prompt) then `step_kv` (one code); the export traces those two as
they are (docs/contract.md: word_kv, generator_step).
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from attt2m.models.config import GLAConfig

__all__ = ["GLAConfig", "GLATransformer", "TorchStepper", "empty_condition", "with_empty_condition"]


def empty_condition(sentence, words):
    """The empty caption of classifier-free guidance (not in the paper): zero sentence and word
    features, the same shapes (a row keeps its word count N and mask). Every word then has the same
    key and value, so what the cross-attention reads does not depend on N.
    sentence (B, 384), words (B, N, 384) -> the same shapes, zeros."""
    return torch.zeros_like(sentence), torch.zeros_like(words)


def with_empty_condition(sentence, words, word_mask):
    """Guidance's batch: rows 0..B-1 the captions, rows B..2B-1 their empty captions (the same word
    masks). (B, 384), (B, N, 384), (B, N) -> (2B, 384), (2B, N, 384), (2B, N)."""
    e_sent, e_words = empty_condition(sentence, words)
    return torch.cat([sentence, e_sent]), torch.cat([words, e_words]), torch.cat([word_mask, word_mask])


def word_pad(word_mask):
    """word_mask (B, N) 1 = word, 0 = padding -> the additive attention mask (B, 1, 1, N)."""
    return (1.0 - word_mask)[:, None, None, :] * -1e9


def ffn(d: int, mult: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d, mult * d), nn.GELU(), nn.Linear(mult * d, d), nn.Dropout(dropout))


class CrossAttention(nn.Module):
    """Eq. 5-6: Q = W_q C, K = W_k e_w, V = W_v e_w; softmax(Q K^T / sqrt(D) + pad mask) V.
    The words' side (K, V) and the motion side (Q, the softmax) are two methods, so that a
    generator computes K, V once per prompt (`GLATransformer.word_kv`)."""

    def __init__(self, d: int, n_head: int, dropout: float):
        super().__init__()
        self.n_head = n_head
        self.W_q, self.W_k, self.W_v = nn.Linear(d, d), nn.Linear(d, d), nn.Linear(d, d)
        self.proj = nn.Linear(d, d)
        self.drop = nn.Dropout(dropout)

    def keys_values(self, e_w):                          # e_w (B, N, d) -> K, V (B, H, N, Dh)
        B, N, d = e_w.shape
        H = self.n_head
        return (self.W_k(e_w).view(B, N, H, d // H).transpose(1, 2),
                self.W_v(e_w).view(B, N, H, d // H).transpose(1, 2))

    def attend(self, q, k, v, pad):                     # q (B, H, T, Dh), k / v (B, H, N, Dh), pad (B, 1, 1, N)
        Dh = self.proj.out_features // self.n_head
        att = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(Dh) + pad, dim=-1)   # (B, H, T, N)
        return self.drop(att) @ v, att                              # (B, H, T, Dh), (B, H, T, N)

    def forward(self, c, e_w, word_mask):                # c (B, T, d), e_w (B, N, d), word_mask (B, N)
        return self.over(c, lambda: (*self.keys_values(e_w), word_pad(word_mask)))

    def over(self, c, words):                           # T tokens c (B, T, d); words() -> K, V (B, H, N, Dh), pad
        # the words' side is computed after the queries: one op order in every graph exported through
        # forward (an ONNX graph's op order decides how much memory onnxruntime-web plans for it)
        B, T, d = c.shape
        H = self.n_head
        q = self.W_q(c).view(B, T, H, d // H).transpose(1, 2)       # (B, H, T, Dh)
        y, att = self.attend(q, *words())
        return self.proj(y.transpose(1, 2).reshape(B, T, d)), att   # (B, T, d), (B, H, T, N)

    def step(self, c, k, v, pad):                       # one token: c (B, 1, d), k / v (B, H, N, Dh)
        # with T = 1, (B, 1, H, Dh) and (B, H, 1, Dh) are the same memory: the heads are split and
        # merged by a reshape alone (constant sizes, -1 for B: no Shape ops in an exported graph)
        d, H = self.proj.out_features, self.n_head
        y, att = self.attend(self.W_q(c).view(-1, H, 1, d // H), k, v, pad)
        return self.proj(y.reshape(-1, 1, d)), att                  # (B, 1, d), (B, H, 1, N)


class LocalBlock(nn.Module):
    """Trans_local block: cross-attention to the words, then FFN (pre-norm residuals)."""

    def __init__(self, cfg: GLAConfig):
        super().__init__()
        d = cfg.d_model
        self.ln_c, self.ln_w, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.cross = CrossAttention(d, cfg.n_head, cfg.dropout)
        self.ffn = ffn(d, cfg.ffn_mult, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, c, e_w, word_mask):
        return self.then_ffn(c, *self.cross(self.ln_c(c), self.ln_w(e_w), word_mask))

    def over(self, c, k, v, pad):                       # T tokens c (B, T, d) over the words' K, V
        return self.then_ffn(c, *self.cross.over(self.ln_c(c), lambda: (k, v, pad)))

    def then_ffn(self, c, y, att):                      # the attention's residual, then the FFN's
        c = c + self.drop(y)
        return c + self.ffn(self.ln2(c)), att

    def keys_values(self, e_w):                          # e_w (B, N, d) -> K, V (B, H, N, Dh)
        return self.cross.keys_values(self.ln_w(e_w))

    def step(self, c, k, v, pad):                       # one token c (B, 1, d) over the words' K, V
        y, att = self.cross.step(self.ln_c(c), k, v, pad)
        c = c + y
        return c + self.ffn(self.ln2(c)), att


class GlobalBlock(nn.Module):
    """Trans_global block: causal self-attention (optionally over a KV cache), then FFN."""

    def __init__(self, cfg: GLAConfig):
        super().__init__()
        d = cfg.d_model
        self.n_head = cfg.n_head
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ffn = ffn(d, cfg.ffn_mult, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)
        self.p_drop = cfg.dropout

    def forward(self, x, past_k=None, past_v=None):      # x (B, S, d); past (B, H, P, Dh)
        B, S, d = x.shape
        q, k, v = self.qkv(self.ln1(x)).view(B, S, 3, self.n_head, d // self.n_head).permute(2, 0, 3, 1, 4)
        if past_k is None:                               # full sequence: causal mask
            y = F.scaled_dot_product_attention(q, k, v, is_causal=True,
                                               dropout_p=self.p_drop if self.training else 0.0)
        else:                                            # one new token sees the whole cache and itself
            k = torch.cat([past_k, k], dim=2)            # (B, H, P+1, Dh)
            v = torch.cat([past_v, v], dim=2)
            y = F.scaled_dot_product_attention(q, k, v)
        x = x + self.drop(self.proj(y.transpose(1, 2).reshape(B, S, d)))
        return x + self.ffn(self.ln2(x)), k, v

    def step(self, x, past_k, past_v):                   # one token x (B, 1, d) over the cache (B, H, P, Dh)
        """`forward` for one new token that sees the whole cache and itself. The attention is written
        out as torch.onnx exports `F.scaled_dot_product_attention` (q and k^T each times
        sqrt(1/sqrt(Dh)), a constant), with constant-size reshapes, so that the exported step has no
        Shape ops and its values are the exported SDPA's bit for bit."""
        d, H = self.proj.out_features, self.n_head
        Dh = d // H
        q, k, v = self.qkv(self.ln1(x)).view(-1, 3 * H, 1, Dh).split(H, dim=1)   # each (B, H, 1, Dh)
        k = torch.cat([past_k, k], dim=2)                # (B, H, P+1, Dh)
        v = torch.cat([past_v, v], dim=2)
        s = math.sqrt(1.0 / math.sqrt(Dh))
        att = torch.softmax((q * s) @ (k.transpose(-1, -2) * s), dim=-1)        # (B, H, 1, P+1)
        x = x + self.proj((att @ v).reshape(-1, 1, d))
        return x + self.ffn(self.ln2(x)), k, v


class GLATransformer(nn.Module):
    def __init__(self, cfg: GLAConfig):
        super().__init__()
        self.cfg = cfg
        d, K = cfg.d_model, cfg.codebook_size
        self.tok_emb = nn.Embedding(K + 2, d)                        # codes, end, pad
        self.pos_emb = nn.Parameter(torch.zeros(cfg.max_codes + 1, d))  # 0 = sentence / start token
        nn.init.normal_(self.pos_emb, std=0.02)
        if cfg.global_attention:
            self.sent_proj = nn.Linear(cfg.text_dim, d)              # e_Omega -> the first token
        else:
            self.start = nn.Parameter(torch.zeros(1, 1, d))
            nn.init.normal_(self.start, std=0.02)
        if cfg.local_attention:
            self.word_proj = nn.Linear(cfg.text_dim, d)              # e_w -> model width (keys / values)
            self.local = nn.ModuleList([LocalBlock(cfg) for _ in range(cfg.n_layer_local)])
        else:
            self.local = nn.ModuleList()
        if not cfg.local_attention and not cfg.global_attention:
            self.concat_proj = nn.Linear(d + cfg.text_dim, d)        # AS1: [token, e_Omega] -> d
        self.blocks = nn.ModuleList([GlobalBlock(cfg) for _ in range(cfg.n_layer_global)])
        self.ln_f = nn.LayerNorm(d)
        self.head = nn.Linear(d, K + 1)                              # next code or end
        self.drop = nn.Dropout(cfg.dropout)
        self.apply(self._init)

    @staticmethod
    def _init(m):
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)

    def corrupt(self, codes, generator=None):
        """T2M-GPT's input corruption: each real code is kept with probability pkeep, else random."""
        K = self.cfg.codebook_size
        keep = torch.rand(codes.shape, generator=generator, device=codes.device) < self.cfg.pkeep
        rand = torch.randint(0, K, codes.shape, generator=generator, device=codes.device)
        return torch.where(keep | (codes >= K), codes, rand)

    def _local(self, c, words, word_mask):             # c (B, T, d) -> C_w (B, T, d), [(B, H, T, N)]
        e_w = self.word_proj(words)                      # (B, N, d)
        atts = []
        for blk in self.local:
            c, att = blk(c, e_w, word_mask)
            atts.append(att)
        return c, atts

    def embed(self, codes, sentence, words, word_mask):
        """codes (B, T) -> the global stack's input (B, 1+T, d) and the local attentions."""
        B, T = codes.shape
        cfg = self.cfg
        c = self.tok_emb(codes) + self.pos_emb[1:T + 1]             # (B, T, d)
        atts = []
        if cfg.global_attention:
            s = self.sent_proj(sentence).unsqueeze(1) + self.pos_emb[:1]  # (B, 1, d)
            if cfg.local_attention:
                c, atts = self._local(c, words, word_mask)
            x = torch.cat([s, c], dim=1)
        else:
            x = torch.cat([self.start.expand(B, 1, -1) + self.pos_emb[:1], c], dim=1)  # (B, 1+T, d)
            if cfg.local_attention:
                x, atts = self._local(x, words, word_mask)
            else:
                x = self.concat_proj(torch.cat([x, sentence.unsqueeze(1).expand(-1, 1 + T, -1)], dim=-1))
        return self.drop(x), atts

    def forward(self, codes, sentence, words, word_mask, return_attention: bool = False):
        """codes (B, T) previous codes (pad allowed), sentence (B, 384), words (B, N, 384), word_mask (B, N)
        -> logits (B, 1+T, K+1) [, list of n_layer_local attention maps (B, H, T(+1), N)]."""
        if codes.shape[1] > self.cfg.max_codes:
            raise ValueError(f"GLATransformer: {codes.shape[1]} input codes > max_codes {self.cfg.max_codes}")
        x, atts = self.embed(codes, sentence, words, word_mask)
        for blk in self.blocks:
            x, _, _ = blk(x)
        logits = self.head(self.ln_f(x))
        return (logits, atts) if return_attention else logits

    def word_kv(self, words):
        """The words' side of every Trans_local block, once per prompt (it does not change from step
        to step): words (B, N, 384) -> word_key, word_value (n_layer_local, B, H, N, Dh)."""
        cfg = self.cfg
        if not cfg.local_attention:                      # nothing reads the words
            z = words.new_zeros(0, words.shape[0], cfg.n_head, words.shape[1], cfg.head_dim)
            return z, z.clone()
        e_w = self.word_proj(words)                      # (B, N, d)
        keys, values = zip(*(blk.keys_values(e_w) for blk in self.local))
        return torch.stack(keys), torch.stack(values)

    def step_kv(self, code, position, sentence, word_key, word_value, word_mask, past_key, past_value):
        """One KV-cache step over the words' keys / values (`word_kv`): what `generator_step.onnx`
        is (docs/contract.md). No data-dependent Python control flow and constant-size reshapes, so
        torch.onnx.export traces it.
        code (B, 1) int64 previous code (ignored at position 0); position (1,) int64; sentence (B, 384);
        word_key / word_value (n_layer_local, B, H, N, Dh); word_mask (B, N) f32;
        past_key / past_value (n_layer_global, B, H, P, Dh), P = position.
        -> logits (B, K+1), present_key / present_value (n_layer_global, B, H, P+1, Dh),
           cross_attention (n_layer_local, B, H, N) (zeros at position 0 when the sentence token is used)."""
        cfg = self.cfg
        B = sentence.shape[0]
        pos = self.pos_emb[position].unsqueeze(0)                  # (1, 1, d)
        first = (position == 0).to(sentence.dtype).view(1, 1, 1)   # 1.0 at the sentence / start token
        c = self.tok_emb(code) + pos                                # (B, 1, d)
        atts = []

        def local(c):                                              # Trans_local for one token
            pad = word_pad(word_mask)                              # (B, 1, 1, N)
            for l, blk in enumerate(self.local):
                c, att = blk.step(c, word_key[l], word_value[l], pad)
                atts.append(att)                                   # (B, H, 1, N)
            return c

        if cfg.global_attention:
            s = self.sent_proj(sentence).unsqueeze(1) + pos          # (B, 1, d)
            if cfg.local_attention:
                c = local(c)
                atts = [a * (1.0 - first) for a in atts]
            x = first * s + (1.0 - first) * c
        else:
            x = first * (self.start.expand(B, 1, -1) + pos) + (1.0 - first) * c
            if cfg.local_attention:
                x = local(x)
            else:
                x = self.concat_proj(torch.cat([x, sentence.unsqueeze(1)], dim=-1))
        keys, values = [], []
        for l, blk in enumerate(self.blocks):
            x, k, v = blk.step(x, past_key[l], past_value[l])
            keys.append(k)
            values.append(v)
        logits = self.head(self.ln_f(x))[:, 0]                      # (B, K+1)
        cross = (torch.stack([a[:, :, 0] for a in atts]) if atts
                 else sentence.new_zeros(0, B, cfg.n_head, word_mask.shape[1]))   # (n_layer_local, B, H, N)
        return logits, torch.stack(keys), torch.stack(values), cross

    def prefill_kv(self, codes, sentence, word_key, word_value, word_mask):
        """Positions 0..T at once from an empty cache, over the words' keys / values (`word_kv`):
        the sentence token and the codes fed at positions 1..T, through `forward`'s causal stack;
        what `generator_prefill.onnx` is (docs/contract.md). Equal to T + 1 `step_kv` calls from
        position 0 within float rounding; a timeline segment prefills its prefix with it.
        codes (B, T) int64, T >= 1; sentence (B, 384); word_key / word_value (n_layer_local, B, H, N, Dh);
        word_mask (B, N) f32 -> logits (B, K+1) at position T, present_key / present_value
        (n_layer_global, B, H, 1+T, Dh), cross_attention (n_layer_local, B, H, 1+T, N) (row 0, the
        sentence token's, zeros)."""
        cfg = self.cfg
        if not (cfg.global_attention and cfg.local_attention):
            raise ValueError("prefill_kv: a full GLA generator only (the sentence token and the words)")
        T = codes.shape[1]
        pos = self.pos_emb[torch.arange(T + 1)]                           # (1+T, d): a Gather, as the step's
        c = self.tok_emb(codes) + pos[1:]                                 # (B, T, d)
        pad = word_pad(word_mask)                                         # (B, 1, 1, N)
        atts = []
        for l, blk in enumerate(self.local):
            c, att = blk.over(c, word_key[l], word_value[l], pad)
            atts.append(torch.cat([torch.zeros_like(att[:, :, :1]), att], dim=2))   # (B, H, 1+T, N)
        x = torch.cat([self.sent_proj(sentence).unsqueeze(1) + pos[:1], c], dim=1)   # (B, 1+T, d)
        keys, values = [], []
        for blk in self.blocks:
            x, k, v = blk(x)                                              # causal; k, v (B, H, 1+T, Dh)
            keys.append(k)
            values.append(v)
        logits = self.head(self.ln_f(x[:, -1:]))[:, 0]                    # (B, K+1), the step's MatMul
        return logits, torch.stack(keys), torch.stack(values), torch.stack(atts)

    def step(self, code, position, sentence, words, word_mask, past_key, past_value):
        """One KV-cache step from the word features: `step_kv` over `word_kv(words)`.
        words (B, N, 384); the rest and the outputs as `step_kv`."""
        return self.step_kv(code, position, sentence, *self.word_kv(words), word_mask, past_key, past_value)

    def empty_cache(self, B: int = 1, device=None):
        cfg = self.cfg
        z = torch.zeros(cfg.n_layer_global, B, cfg.n_head, 0, cfg.head_dim, device=device)
        return z, z.clone()


class TorchStepper:
    """A step function for `attt2m.models.sample.sample_tokens`: `stepper(prev_code, position) -> logits (K+1,)`.
    `kv_cache=False` recomputes the whole prefix with `forward` every step (the reference behaviour)."""

    def __init__(self, model: GLATransformer, words, sentence, kv_cache: bool = True, guided: bool = False):
        self.model, self.kv_cache, self.guided = model.eval(), kv_cache, guided
        self.sentence = torch.as_tensor(sentence, dtype=torch.float32).reshape(1, -1)   # (1, 384)
        self.words = torch.as_tensor(words, dtype=torch.float32).unsqueeze(0)           # (1, N, 384)
        self.word_mask = torch.ones(1, self.words.shape[1])
        if guided:                                                 # row 1: the empty caption
            self.sentence, self.words, self.word_mask = with_empty_condition(self.sentence, self.words, self.word_mask)
        self.B = self.sentence.shape[0]
        with torch.no_grad():
            self.word_key, self.word_value = model.word_kv(self.words)   # once per prompt
        self.past = model.empty_cache(self.B)
        self.codes: list[int] = []
        self.attention: list = []                                  # per step (n_layer_local, H, N)

    @torch.no_grad()
    def __call__(self, prev_code: int, position: int):
        """-> logits (K+1,), or (2, K+1) (the caption's row, the empty caption's) when guided."""
        if position > 0:
            self.codes.append(int(prev_code))
        if self.kv_cache:
            logits, k, v, att = self.model.step_kv(torch.full((self.B, 1), max(int(prev_code), 0)), torch.tensor([position]),
                                                   self.sentence, self.word_key, self.word_value, self.word_mask, *self.past)
            self.past = (k, v)
            self.attention.append(att[:, 0].numpy())
        else:
            codes = torch.tensor([self.codes] * self.B, dtype=torch.long).reshape(self.B, -1)
            logits = self.model(codes, self.sentence, self.words, self.word_mask)[:, -1]
        return logits.numpy() if self.guided else logits[0].numpy()

    @torch.no_grad()
    def prefill(self, codes: list[int]):
        """Positions 0..L at once (`prefill_kv`, the prefix fed at 1..L), as generator_prefill.onnx:
        -> the logits at position L, (K+1,) or (2, K+1) when guided (kv_cache only)."""
        self.codes.extend(int(c) for c in codes)
        c = torch.tensor([list(codes)] * self.B, dtype=torch.long)                  # (B, L)
        logits, k, v, att = self.model.prefill_kv(c, self.sentence, self.word_key, self.word_value, self.word_mask)
        self.past = (k, v)
        self.attention.extend(att[:, 0].permute(2, 0, 1, 3).numpy())                # (1+L, n_layer_local, H, N)
        return logits.numpy() if self.guided else logits[0].numpy()
