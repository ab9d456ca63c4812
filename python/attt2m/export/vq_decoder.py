"""VQ decoder -> `vq_decoder.onnx` (contract: in codes int64 [1, M], and for a decoder that reads
the caption (manifest `decoder.reads_sentence`) sentence f32 [1, S]; out features f32 [1, 4M, D],
de-normalised inside the graph: x * std + mean).

`DecoderGraph(..., residual=True)` (a VQ-VAE with residual layers, `VQConfig.residual_layers` R):
codes int64 [1, M, L], L in 1..1 + R (the base layer, then L - 1 residual layers), the decoder
reading the sum of the layers' vectors as `VQVAE.decode` does. Without it the graph reads the base
codes [1, M] (the same graph as before residual layers existed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


class DecoderGraph(nn.Module):
    """codes [+ sentence] -> codebook(s) -> TCN_dec -> x_norm -> x = x_norm * Std + Mean."""

    def __init__(self, vq: nn.Module, mean: np.ndarray, std: np.ndarray, residual: bool = False):
        super().__init__()
        D = vq.feature_dim
        if mean.shape != (D,) or std.shape != (D,):
            raise ValueError(f"Mean/Std must be ({D},), got {mean.shape} / {std.shape}")
        self.vq = vq
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))  # (D,)
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))    # (D,)
        self.residual = residual
        if residual:                 # the row of code c of layer l in the layers' stacked codebooks: offsets[l] + c
            if not vq.residual_quantizers:
                raise ValueError("DecoderGraph(residual=True): this VQ-VAE has no residual layers")
            sizes = [q.K for q in vq.quantizers]
            self.register_buffer("offsets", torch.tensor([sum(sizes[:l]) for l in range(len(sizes))]))   # (1 + R,)
        self.eval()  # the wrapper too: torch.onnx.export restores the wrapper's mode recursively

    def forward(self, codes: torch.Tensor, sentence: torch.Tensor | None = None) -> torch.Tensor:
        if not self.residual:
            x_norm = self.vq.decode(codes, sentence)  # codes (1, M) int64, sentence (1, S) -> (1, 4M, D)
            return x_norm * self.std + self.mean
        # codes (1, M, L): one lookup in the stacked codebooks and a sum over L, so one graph reads any L
        table = torch.cat([q.codebook for q in self.vq.quantizers])                   # (K + R K_res, D_C)
        z = F.embedding(codes + self.offsets[:codes.shape[-1]], table).sum(2)         # (1, M, D_C)
        x_norm = self.vq.decoder(z.transpose(1, 2), sentence).transpose(1, 2)         # (1, 4M, D)
        return x_norm * self.std + self.mean


def decoder_inputs(vq: nn.Module) -> list[str]:
    return ["codes", "sentence"] if vq.reads_sentence else ["codes"]


def export_vq_decoder(graph: DecoderGraph, path: Path) -> Path:
    residual = getattr(graph, "residual", False)
    args = (torch.zeros(1, 5, len(graph.vq.quantizers), dtype=torch.int64) if residual
            else torch.zeros(1, 5, dtype=torch.int64),)
    if graph.vq.reads_sentence:
        args += (torch.randn(1, graph.vq.cfg.decoder_text_dim),)
    with torch.no_grad():
        torch.onnx.export(
            graph, args, str(path), dynamo=False, opset_version=17,
            input_names=decoder_inputs(graph.vq), output_names=["features"],
            dynamic_axes={"codes": {1: "M", 2: "L"} if residual else {1: "M"}, "features": {1: "T"}},
        )
    return path
