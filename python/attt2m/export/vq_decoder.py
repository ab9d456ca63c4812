"""VQ decoder -> `vq_decoder.onnx` (contract: in codes int64 [1, M], and for a decoder that reads
the caption (manifest `decoder.reads_sentence`) sentence f32 [1, S]; out features f32 [1, 4M, D],
de-normalised inside the graph: x * std + mean)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn


class DecoderGraph(nn.Module):
    """codes [+ sentence] -> codebook -> TCN_dec -> x_norm -> x = x_norm * Std + Mean."""

    def __init__(self, vq: nn.Module, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        D = vq.feature_dim
        if mean.shape != (D,) or std.shape != (D,):
            raise ValueError(f"Mean/Std must be ({D},), got {mean.shape} / {std.shape}")
        self.vq = vq
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))  # (D,)
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))    # (D,)
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, codes: torch.Tensor, sentence: torch.Tensor | None = None) -> torch.Tensor:
        x_norm = self.vq.decode(codes, sentence)  # codes (1, M) int64, sentence (1, S) -> (1, 4M, D)
        return x_norm * self.std + self.mean


def decoder_inputs(vq: nn.Module) -> list[str]:
    return ["codes", "sentence"] if vq.reads_sentence else ["codes"]


def export_vq_decoder(graph: DecoderGraph, path: Path) -> Path:
    args = (torch.zeros(1, 5, dtype=torch.int64),)
    if graph.vq.reads_sentence:
        args += (torch.randn(1, graph.vq.cfg.decoder_text_dim),)
    with torch.no_grad():
        torch.onnx.export(
            graph, args, str(path), dynamo=False, opset_version=17,
            input_names=decoder_inputs(graph.vq), output_names=["features"],
            dynamic_axes={"codes": {1: "M"}, "features": {1: "T"}},
        )
    return path
