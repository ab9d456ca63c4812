"""The residual generator: text-conditioned codes of the residual VQ layers (MoMask's residual
transformer, Guo et al. 2024; not in the AttT2M paper).

The residual VQ-VAE (`VQConfig.residual_layers` R) codes a motion as (M, 1 + R) codes: the base
layer 0 (what the GLA generator writes) and R layers that each code what the layers before it
left. This model writes layer r = 1..R in one pass over the whole motion, given the layers 0..r-1:
- input at position m: the sum of the code embeddings of layers 0..r-1 at m, + a learned position;
  layer 0 has its own table (K rows), layer s >= 1 the table `res_emb[s-1]` (K_res rows);
- two prefix tokens: the projected sentence feature e_Omega and a learned embedding of r (which
  layer this pass writes);
- `n_layer` blocks of bidirectional self-attention over [sentence, layer, positions] (padding
  positions masked), cross-attention to the words (`gla.LocalBlock`: e_w as in Trans_local, so the
  pace words "quickly" / "slowly", which the residual layers are there to carry, are read where
  they matter) and an FFN;
- logits of layer r at every position: ln_f(h) @ res_emb[r-1]^T + bias (the table that scores a
  code of layer r is the one that brings it into the later passes, MoMask's share_weight).
Training: one r per sample, uniform in 1..R, cross-entropy on layer r's true codes given the true
layers below (training/residual.py). Generation: R passes (`sample`, models/residual_sample.py for
the seeded draws). `forward_layer` is one pass as the ONNX graph runs it (export/residual_step.py).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from attt2m.models.config import ResidualConfig
from attt2m.models.gla import CrossAttention, LocalBlock, ffn, with_empty_condition
from attt2m.models.residual_sample import sample_residual

__all__ = ["ResidualConfig", "ResidualTransformer", "TorchResidualPass"]


class ResidualBlock(nn.Module):
    """Bidirectional self-attention over the motion (and the two prefix tokens), then cross-attention
    to the words and an FFN (`gla.LocalBlock`), pre-norm residuals. The self-attention is a
    `gla.CrossAttention` of the sequence over itself, its padding masked like padding words."""

    def __init__(self, cfg: ResidualConfig):
        super().__init__()
        d = cfg.d_model
        self.ln1 = nn.LayerNorm(d)
        self.attn = CrossAttention(d, cfg.n_head, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)
        if cfg.word_attention:
            self.local = LocalBlock(cfg)                      # ln_c, ln_w, cross-attention, ln2, FFN
        else:
            self.ln2, self.ffn = nn.LayerNorm(d), ffn(d, cfg.ffn_mult, cfg.dropout)

    def forward(self, x, key_mask, e_w=None, word_mask=None):   # x (B, S, d), key_mask (B, S), e_w (B, N, d)
        h = self.ln1(x)
        y, _ = self.attn(h, h, key_mask)                        # every position sees every real one
        x = x + self.drop(y)
        if e_w is None:
            return x + self.ffn(self.ln2(x))
        return self.local(x, e_w, word_mask)[0]


class ResidualTransformer(nn.Module):
    def __init__(self, cfg: ResidualConfig):
        super().__init__()
        if cfg.residual_layers < 1:
            raise ValueError(f"ResidualConfig: residual_layers {cfg.residual_layers}: nothing to generate")
        self.cfg = cfg
        d, K, Kr, R = cfg.d_model, cfg.codebook_size, cfg.residual_codebook_size, cfg.residual_layers
        self.base_emb = nn.Parameter(torch.randn(K, d) * 0.02)          # layer 0's codes (input only)
        self.res_emb = nn.Parameter(torch.randn(R, Kr, d) * 0.02)       # layer r's codes: input and output
        self.res_bias = nn.Parameter(torch.zeros(R, Kr))                # output bias of each layer
        self.pos_emb = nn.Parameter(torch.randn(cfg.max_codes, d) * 0.02)
        self.layer_emb = nn.Embedding(R, d)                             # the layer r a pass writes (row r-1)
        self.sent_proj = nn.Linear(cfg.text_dim, d)                     # e_Omega -> the sentence token
        self.word_proj = nn.Linear(cfg.text_dim, d) if cfg.word_attention else None
        self.blocks = nn.ModuleList([ResidualBlock(cfg) for _ in range(cfg.n_layer)])
        self.ln_f = nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)
        # the row of code c of layer l in cat([base_emb, res_emb rows]): offsets[l] + c
        self.register_buffer("offsets", torch.tensor([0] + [K + s * Kr for s in range(R)]), persistent=False)
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=0.02)
                if isinstance(m, nn.Linear) and m.bias is not None:
                    nn.init.zeros_(m.bias)

    def first_layers(self, n: int) -> "ResidualTransformer":
        """A copy that writes layers 1..n alone (1 <= n <= R): passes 1..n read and write what they
        do in this model, so their codes are this model's (`attt2m export --residual-layers`)."""
        import copy
        import dataclasses

        R = self.cfg.residual_layers
        if not 1 <= n <= R:
            raise ValueError(f"first_layers({n}): this residual generator writes layers 1..{R}")
        m = copy.deepcopy(self)
        m.cfg = dataclasses.replace(self.cfg, residual_layers=n)
        m.res_emb = nn.Parameter(m.res_emb.data[:n].clone())                 # (n, K_res, d)
        m.res_bias = nn.Parameter(m.res_bias.data[:n].clone())               # (n, K_res)
        m.layer_emb = nn.Embedding.from_pretrained(m.layer_emb.weight.data[:n].clone(), freeze=False)
        m.offsets = m.offsets[:1 + n].clone()
        return m

    def history(self, layer, codes):
        """The sum of the embeddings of layers 0..r-1 at every position.
        layer (B,) or (1,) int64 r in 1..R; codes (B, M, 1 + R) int64 (layers >= r are not read, any
        valid code) -> (B, M, d)."""
        table = torch.cat([self.base_emb, self.res_emb.flatten(0, 1)])         # (K + R K_res, d)
        emb = F.embedding(codes + self.offsets, table)                        # (B, M, 1 + R, d)
        below = (torch.arange(1 + self.cfg.residual_layers, device=codes.device)
                 < layer.view(-1, 1)).to(emb.dtype)                           # (B|1, 1 + R) layers 0..r-1
        return (emb * below[:, None, :, None]).sum(2)

    def forward_layer(self, layer, codes, sentence, words, word_mask, code_mask):
        """One pass: the logits of layer r at every position (what `residual_step.onnx` is).
        layer (B,) or (1,) int64 in 1..R; codes (B, M, 1 + R) int64; sentence (B, 384);
        words (B, N, 384), word_mask (B, N) f32; code_mask (B, M) f32 1 = a position of the motion
        -> logits (B, M, K_res). No data-dependent Python control flow, so torch.onnx.export traces it."""
        M = codes.shape[1]
        x = self.history(layer, codes) + self.pos_emb[:M]                     # (B, M, d)
        s = self.sent_proj(sentence).unsqueeze(1)                             # (B, 1, d)
        l = self.layer_emb(layer - 1).unsqueeze(1).expand_as(s)               # (B, 1, d)
        x = self.drop(torch.cat([s, l, x], dim=1))                            # (B, 2 + M, d)
        one = torch.ones_like(code_mask[:, :1])                                # (B, 1): the prefix is always seen
        key_mask = torch.cat([one, one, code_mask], dim=1)                    # (B, 2 + M)
        e_w = self.word_proj(words) if self.word_proj is not None else None   # (B, N, d)
        for blk in self.blocks:
            x = blk(x, key_mask, e_w, word_mask)
        h = self.ln_f(x[:, 2:])                                               # (B, M, d)
        W = self.res_emb[layer - 1]                                           # (B|1, K_res, d)
        return h @ W.transpose(-1, -2) + self.res_bias[layer - 1].unsqueeze(1)   # (B, M, K_res)

    def forward(self, layer, codes, sentence, words, word_mask, code_mask):
        """Training: `forward_layer` with a layer per sample, layer (B,)."""
        cfg = self.cfg
        if codes.dim() != 3 or codes.shape[-1] != 1 + cfg.residual_layers or codes.shape[1] > cfg.max_codes:
            raise ValueError(f"ResidualTransformer: codes {tuple(codes.shape)}, expected (B, M <= {cfg.max_codes}, "
                             f"{1 + cfg.residual_layers})")
        return self.forward_layer(layer, codes, sentence, words, word_mask, code_mask)

    @torch.no_grad()
    def sample(self, base, sentence, words, word_mask, seeds, *, temperature: float = 1.0, top_k: int = 0,
               guidance: float = 1.0):
        """Every layer's codes from the base codes and the text, R passes with the seeded sampler
        (models/residual_sample.py). base (B, M) int64 (a row's codes, then -1 past its length) or B
        lists; sentence (B, 384), words (B, N, 384), word_mask (B, N); seeds: B ints (the base
        sampler's seeds) -> codes (B, M, 1 + R) int64, -1 past each row's length."""
        rows = [[int(c) for c in row if c >= 0] for row in (base.tolist() if torch.is_tensor(base) else base)]
        step = TorchResidualPass(self, sentence, words, word_mask, guided=guidance != 1)
        got = sample_residual(step, rows, list(seeds), residual_layers=self.cfg.residual_layers,
                              temperature=temperature, top_k=top_k, guidance=guidance)
        out = torch.full((len(rows), max(len(r) for r in rows), 1 + self.cfg.residual_layers), -1, dtype=torch.long)
        for b, c in enumerate(got):
            out[b, :len(c)] = torch.from_numpy(c)
        return out


class TorchResidualPass:
    """A pass function for `residual_sample.sample_residual`: (codes, code_mask, r) -> logits (B, M, K_res)
    numpy, or with `guided` (B, 2, M, K_res) (each row's caption, its empty caption)."""

    def __init__(self, model: ResidualTransformer, sentence, words, word_mask, guided: bool = False):
        self.model, self.guided = model.eval(), guided
        as_f32 = lambda t: torch.as_tensor(np.asarray(t), dtype=torch.float32)
        self.sentence, self.words, self.word_mask = as_f32(sentence), as_f32(words), as_f32(word_mask)
        if guided:                                           # rows B..2B-1: the empty captions
            self.sentence, self.words, self.word_mask = with_empty_condition(self.sentence, self.words, self.word_mask)

    @torch.no_grad()
    def __call__(self, codes, code_mask, layer: int):
        codes, code_mask = torch.as_tensor(codes), torch.as_tensor(code_mask)
        if self.guided:
            codes, code_mask = torch.cat([codes, codes]), torch.cat([code_mask, code_mask])
        logits = self.model.forward_layer(torch.tensor([layer]), codes, self.sentence, self.words, self.word_mask,
                                          code_mask).numpy()
        if self.guided:                                      # (2B, M, K) -> (B, 2, M, K)
            B = logits.shape[0] // 2
            logits = np.stack([logits[:B], logits[B:]], axis=1)
        return logits
