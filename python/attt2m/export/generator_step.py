"""`GLATransformer` -> two graphs (docs/contract.md):
- `word_kv.onnx`: the words' cross-attention keys / values of every local layer, computed once per
  prompt (they do not change from step to step);
- `generator_step.onnx`: one `GLATransformer.step` that reads those keys / values, with the KV cache
  of the global layers in and out, the logits of the next code and this step's cross-attention out.

The step is `GLATransformer.step` (attt2m/gla.py) with `CrossAttention.forward` split in two: the
word side (word_proj, each block's ln_w, W_k, W_v) moves to `word_kv`; the motion side (ln_c, W_q,
the softmax over the words, proj, FFN) stays per step. Same modules, same op order: the outputs
equal the single-graph step's bit for bit in onnxruntime (measured) and torch's within 1e-4 (tested)."""
from __future__ import annotations

import math
from pathlib import Path

import onnx
import torch
from torch import nn

INPUTS = ["code", "position", "sentence", "word_key", "word_value", "word_mask", "past_key", "past_value"]
OUTPUTS = ["logits", "present_key", "present_value", "cross_attention"]
WORD_KV_INPUTS, WORD_KV_OUTPUTS = ["words"], ["word_key", "word_value"]


def _needs_words(model: nn.Module) -> None:
    cfg = model.cfg
    if not cfg.local_attention:  # w/o LA: no word keys / values (and the web needs word_mask)
        raise ValueError(f"generator (local_attention={cfg.local_attention}, global_attention={cfg.global_attention}) "
                         f"does not read ['word_key', 'word_mask', 'word_value']: export a full model")


def word_kv(model: nn.Module, words: torch.Tensor):
    """words (B, N, 384) -> word_key, word_value (n_layer_local, B, H, N, Dh)."""
    e_w = model.word_proj(words)                                       # (B, N, d)
    B, N, d = e_w.shape
    H = model.cfg.n_head
    keys, values = [], []
    for blk in model.local:
        w = blk.ln_w(e_w)
        keys.append(blk.cross.W_k(w).view(B, N, H, d // H).transpose(1, 2))      # (B, H, N, Dh)
        values.append(blk.cross.W_v(w).view(B, N, H, d // H).transpose(1, 2))
    return torch.stack(keys), torch.stack(values)


# One token per step, so every reshape below is written with constant sizes (-1 for B): the traced
# graph then has no Shape -> Gather -> Concat chains to rebuild the sizes at every step. And with
# T = 1, (B, 1, H, Dh) and (B, H, 1, Dh) are the same memory: the heads are split and merged by a
# reshape alone, without the Transpose that `.transpose(1, 2)` would add.


def _local(model: nn.Module, c, word_key, word_value, word_mask):
    """Trans_local over precomputed word keys / values: `GLATransformer._local` for one token."""
    d, H = model.cfg.d_model, model.cfg.n_head
    pad = (1.0 - word_mask)[:, None, None, :] * -1e9                   # (B, 1, 1, N)
    atts = []
    for l, blk in enumerate(model.local):
        q = blk.cross.W_q(blk.ln_c(c)).view(-1, H, 1, d // H)                     # (B, H, 1, Dh)
        att = torch.softmax(q @ word_key[l].transpose(-1, -2) / math.sqrt(d // H) + pad, dim=-1)  # (B, H, 1, N)
        y = (att @ word_value[l]).reshape(-1, 1, d)                                # (B, 1, H * Dh)
        c = c + blk.cross.proj(y)
        c = c + blk.ffn(blk.ln2(c))
        atts.append(att)
    return c, atts


def _global(blk: nn.Module, x, past_k, past_v, H: int):
    """`GlobalBlock.forward` for one token over the cache. The attention is written out the way
    torch.onnx exports `F.scaled_dot_product_attention` (q and k^T each times sqrt(1/sqrt(Dh))), with
    the scale a constant, so the values are the exported SDPA's bit for bit."""
    d = blk.proj.out_features
    Dh = d // H
    q, k, v = blk.qkv(blk.ln1(x)).view(-1, 3 * H, 1, Dh).split(H, dim=1)     # each (B, H, 1, Dh)
    k = torch.cat([past_k, k], dim=2)                                  # (B, H, P+1, Dh)
    v = torch.cat([past_v, v], dim=2)
    s = math.sqrt(1.0 / math.sqrt(Dh))
    att = torch.softmax((q * s) @ (k.transpose(-1, -2) * s), dim=-1)  # (B, H, 1, P+1)
    x = x + blk.proj((att @ v).reshape(-1, 1, d))
    return x + blk.ffn(blk.ln2(x)), k, v


def step(model: nn.Module, code, position, sentence, word_key, word_value, word_mask, past_key, past_value):
    """`GLATransformer.step` with the words' keys / values given (same outputs)."""
    cfg = model.cfg
    B = sentence.shape[0]
    pos = model.pos_emb[position].unsqueeze(0)                         # (1, 1, d)
    first = (position == 0).to(sentence.dtype).view(1, 1, 1)
    c = model.tok_emb(code) + pos                                      # (B, 1, d)
    if cfg.global_attention:
        s = model.sent_proj(sentence).unsqueeze(1) + pos
        c, atts = _local(model, c, word_key, word_value, word_mask)
        atts = [a * (1.0 - first) for a in atts]
        x = first * s + (1.0 - first) * c
    else:
        x = first * (model.start.expand(B, 1, -1) + pos) + (1.0 - first) * c
        x, atts = _local(model, x, word_key, word_value, word_mask)
    keys, values = [], []
    for l, blk in enumerate(model.blocks):
        x, k, v = _global(blk, x, past_key[l], past_value[l], cfg.n_head)
        keys.append(k)
        values.append(v)
    logits = model.head(model.ln_f(x))[:, 0]
    cross = torch.stack([a[:, :, 0] for a in atts])                    # (n_layer_local, B, H, N)
    return logits, torch.stack(keys), torch.stack(values), cross


class WordKVGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()

    def forward(self, words):
        return word_kv(self.model, words)


class StepGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, code, position, sentence, word_key, word_value, word_mask, past_key, past_value):
        # code (B, 1) int64, position (1,) int64, sentence (B, 384), word_key / word_value
        # (n_layer_local, B, H, N, Dh), word_mask (B, N), past_key / past_value (n_layer_global, B, H, P, Dh)
        return step(self.model, code, position, sentence, word_key, word_value, word_mask, past_key, past_value)


def example_inputs(cfg, B: int = 1, N: int = 5, P: int = 2):
    """Traced with a non-empty cache (P > 0); the graph is checked at P = 0 in the tests."""
    L, H, Dh, nL = cfg.n_layer_global, cfg.n_head, cfg.head_dim, cfg.n_layer_local
    return (torch.zeros(B, 1, dtype=torch.int64), torch.tensor([P], dtype=torch.int64),
            torch.randn(B, cfg.text_dim), torch.randn(nL, B, H, N, Dh), torch.randn(nL, B, H, N, Dh),
            torch.ones(B, N), torch.randn(L, B, H, P, Dh), torch.randn(L, B, H, P, Dh))


def export_word_kv(model: nn.Module, path: Path) -> Path:
    _needs_words(model)
    with torch.no_grad():
        torch.onnx.export(
            WordKVGraph(model), (torch.randn(1, 5, model.cfg.text_dim),), str(path), dynamo=False, opset_version=17,
            input_names=WORD_KV_INPUTS, output_names=WORD_KV_OUTPUTS,
            dynamic_axes={"words": {0: "B", 1: "N"}, "word_key": {1: "B", 3: "N"}, "word_value": {1: "B", 3: "N"}},
        )
    return path


def export_generator_step(model: nn.Module, path: Path) -> Path:
    _needs_words(model)
    graph = StepGraph(model)
    with torch.no_grad():
        torch.onnx.export(
            graph, example_inputs(model.cfg), str(path), dynamo=False, opset_version=17,
            input_names=INPUTS, output_names=OUTPUTS,
            dynamic_axes={
                "code": {0: "B"}, "sentence": {0: "B"}, "word_key": {1: "B", 3: "N"}, "word_value": {1: "B", 3: "N"},
                "word_mask": {0: "B", 1: "N"},
                "past_key": {1: "B", 3: "P"}, "past_value": {1: "B", 3: "P"},
                "logits": {0: "B"}, "present_key": {1: "B", 3: "P1"}, "present_value": {1: "B", 3: "P1"},
                "cross_attention": {1: "B", 3: "N"},
            },
        )
    names = [i.name for i in onnx.load(str(path), load_external_data=False).graph.input]
    if names != INPUTS:  # the exporter drops inputs the model never reads
        cfg = model.cfg
        raise ValueError(f"{path}: inputs {names}, the contract needs {INPUTS}; this generator "
                         f"(local_attention={cfg.local_attention}, global_attention={cfg.global_attention}) "
                         f"does not read {sorted(set(INPUTS) - set(names))}: export a full model")
    return path
