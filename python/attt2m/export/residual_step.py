"""`ResidualTransformer` -> `residual_step.onnx`: one pass of the residual generator
(`ResidualTransformer.forward_layer`, models/residual.py), traced as it is; its logits equal
torch's within 1e-4 (python/tests/test_residual_generator.py).

In:  codes int64 [B, M, 1 + R] (layers 0..r-1 read; layers >= r any valid code, e.g. 0),
     layer int64 [1] (r in 1..R, the layer this pass writes, the same for every row),
     sentence f32 [B, 384], words f32 [B, N, 384], word_mask f32 [B, N] (1 = a word piece),
     code_mask f32 [B, M] (1 = a position of the motion, 0 = padding).
Out: logits f32 [B, M, K_res] (layer r's codes at every position).
A generator without word attention (`ResidualConfig.word_attention` False) has no words / word_mask inputs."""
from __future__ import annotations

from pathlib import Path

import onnx
import torch
from torch import nn

INPUTS = ["codes", "layer", "sentence", "words", "word_mask", "code_mask"]
OUTPUTS = ["logits"]


def residual_inputs(cfg) -> list[str]:
    """The graph's inputs for a ResidualConfig."""
    return INPUTS if cfg.word_attention else [n for n in INPUTS if n not in ("words", "word_mask")]


class ResidualStepGraph(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, codes, layer, sentence, words, word_mask, code_mask):
        # codes (B, M, 1 + R) int64, layer (1,) int64, sentence (B, 384), words (B, N, 384),
        # word_mask (B, N), code_mask (B, M) -> logits (B, M, K_res)
        return self.model.forward_layer(layer, codes, sentence, words, word_mask, code_mask)


def example_inputs(cfg, B: int = 1, M: int = 6, N: int = 5):
    return (torch.zeros(B, M, 1 + cfg.residual_layers, dtype=torch.int64), torch.tensor([1], dtype=torch.int64),
            torch.randn(B, cfg.text_dim), torch.randn(B, N, cfg.text_dim), torch.ones(B, N), torch.ones(B, M))


def export_residual_step(model: nn.Module, path: Path) -> Path:
    with torch.no_grad():
        torch.onnx.export(
            ResidualStepGraph(model), example_inputs(model.cfg), str(path), dynamo=False, opset_version=17,
            input_names=INPUTS, output_names=OUTPUTS,
            dynamic_axes={"codes": {0: "B", 1: "M"}, "sentence": {0: "B"}, "words": {0: "B", 1: "N"},
                          "word_mask": {0: "B", 1: "N"}, "code_mask": {0: "B", 1: "M"}, "logits": {0: "B", 1: "M"}},
        )
    names = [i.name for i in onnx.load(str(path), load_external_data=False).graph.input]
    if names != residual_inputs(model.cfg):  # the exporter drops inputs the model never reads
        raise ValueError(f"{path}: inputs {names}, expected {residual_inputs(model.cfg)}")
    return path
