"""`GLATransformer` -> three graphs (docs/contract.md):
- `word_kv.onnx`: `GLATransformer.word_kv`, the words' cross-attention keys / values of every local
  layer, computed once per prompt (they do not change from step to step);
- `generator_step.onnx`: `GLATransformer.step_kv`, one step over those keys / values, with the KV
  cache of the global layers in and out, the logits of the next code and this step's
  cross-attention out;
- `generator_prefill.onnx`: `GLATransformer.prefill_kv`, positions 0..T in one run from an empty
  cache (a timeline segment's prefix), the cache, the logits at position T and the cross-attention out.

Both are the model's own methods (attt2m/models/gla.py), traced as they are; their outputs equal
torch's within 1e-4 (tested)."""
from __future__ import annotations

from pathlib import Path

import onnx
import torch
from torch import nn

INPUTS = ["code", "position", "sentence", "word_key", "word_value", "word_mask", "past_key", "past_value"]
OUTPUTS = ["logits", "present_key", "present_value", "cross_attention"]
WORD_KV_INPUTS, WORD_KV_OUTPUTS = ["words"], ["word_key", "word_value"]
PREFILL_INPUTS = ["codes", "sentence", "word_key", "word_value", "word_mask"]


def _needs_words(model: nn.Module) -> None:
    cfg = model.cfg
    if not cfg.local_attention:  # w/o LA: no word keys / values (and the web needs word_mask)
        raise ValueError(f"generator (local_attention={cfg.local_attention}, global_attention={cfg.global_attention}) "
                         f"does not read ['word_key', 'word_mask', 'word_value']: export a full model")


class WordKVGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()

    def forward(self, words):
        return self.model.word_kv(words)


class StepGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, code, position, sentence, word_key, word_value, word_mask, past_key, past_value):
        # code (B, 1) int64, position (1,) int64, sentence (B, 384), word_key / word_value
        # (n_layer_local, B, H, N, Dh), word_mask (B, N), past_key / past_value (n_layer_global, B, H, P, Dh)
        return self.model.step_kv(code, position, sentence, word_key, word_value, word_mask, past_key, past_value)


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


class PrefillGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()

    def forward(self, codes, sentence, word_key, word_value, word_mask):
        # codes (B, T) int64 fed at positions 1..T, sentence (B, 384), word_key / word_value
        # (n_layer_local, B, H, N, Dh), word_mask (B, N)
        return self.model.prefill_kv(codes, sentence, word_key, word_value, word_mask)


def export_generator_prefill(model: nn.Module, path: Path) -> Path:
    _needs_words(model)
    cfg = model.cfg
    if not cfg.global_attention:
        raise ValueError("generator_prefill: a generator without Trans_global has no sentence token to prefill from")
    H, Dh, nL, N, T = cfg.n_head, cfg.head_dim, cfg.n_layer_local, 5, 3
    example = (torch.zeros(1, T, dtype=torch.int64), torch.randn(1, cfg.text_dim), torch.randn(nL, 1, H, N, Dh),
               torch.randn(nL, 1, H, N, Dh), torch.ones(1, N))
    with torch.no_grad():
        torch.onnx.export(
            PrefillGraph(model), example, str(path), dynamo=False, opset_version=17,
            input_names=PREFILL_INPUTS, output_names=OUTPUTS,
            dynamic_axes={
                "codes": {0: "B", 1: "T"}, "sentence": {0: "B"}, "word_key": {1: "B", 3: "N"},
                "word_value": {1: "B", 3: "N"}, "word_mask": {0: "B", 1: "N"},
                "logits": {0: "B"}, "present_key": {1: "B", 3: "T1"}, "present_value": {1: "B", 3: "T1"},
                "cross_attention": {1: "B", 3: "T1", 4: "N"},
            },
        )
    return path
