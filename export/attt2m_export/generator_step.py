"""`GLATransformer.step` -> `generator_step.onnx` (docs/contract.md): one new code in, the KV cache
of the global layers in and out, the logits of the next code and this step's cross-attention out."""
from __future__ import annotations

from pathlib import Path

import onnx
import torch
from torch import nn

INPUTS = ["code", "position", "sentence", "words", "word_mask", "past_key", "past_value"]
OUTPUTS = ["logits", "present_key", "present_value", "cross_attention"]


class StepGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, code, position, sentence, words, word_mask, past_key, past_value):
        # code (B, 1) int64, position (1,) int64, sentence (B, 384), words (B, N, 384), word_mask (B, N),
        # past_key / past_value (n_layer_global, B, H, P, Dh)
        return self.model.step(code, position, sentence, words, word_mask, past_key, past_value)


def example_inputs(cfg, B: int = 1, N: int = 5, P: int = 2):
    """Traced with a non-empty cache (P > 0); the graph is checked at P = 0 in the tests."""
    L, H, Dh = cfg.n_layer_global, cfg.n_head, cfg.head_dim
    return (torch.zeros(B, 1, dtype=torch.int64), torch.tensor([P], dtype=torch.int64),
            torch.randn(B, cfg.text_dim), torch.randn(B, N, cfg.text_dim), torch.ones(B, N),
            torch.randn(L, B, H, P, Dh), torch.randn(L, B, H, P, Dh))


def export_generator_step(model: nn.Module, path: Path) -> Path:
    graph = StepGraph(model)
    with torch.no_grad():
        torch.onnx.export(
            graph, example_inputs(model.cfg), str(path), dynamo=False, opset_version=17,
            input_names=INPUTS, output_names=OUTPUTS,
            dynamic_axes={
                "code": {0: "B"}, "sentence": {0: "B"}, "words": {0: "B", 1: "N"},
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
