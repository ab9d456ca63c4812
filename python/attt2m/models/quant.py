"""Weight-only int8 of the shipped text encoder, as numbers: one definition for the ONNX export
(`python/attt2m/export/quantize.py` stores q + scale in the graph) and for PyTorch
(`int8_weights_minilm`: the same rounded weights in the torch model, so both paths compute the
same text features and a seeded generation gives the same tokens).

Symmetric, w ~= q * scale, q in [-127, 127]:
- MatMul weight W (K, N) (a torch Linear's weight.T): one scale per output column and per block of
  `BLOCK` rows of K;
- Gather table E (V, D) (an Embedding): one scale per row.
Only weights with at least `MIN_ELEMENTS` entries are quantised (MiniLM's token-type table stays fp32).
"""
from __future__ import annotations

import numpy as np

BLOCK = 64
MIN_ELEMENTS = 16384


def symmetric(w: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    amax = np.abs(w).max(axis=axis, keepdims=True).astype(np.float32)
    scale = np.where(amax > 0, amax / 127.0, 1.0).astype(np.float32)
    q = np.clip(np.rint(w / scale), -127, 127).astype(np.int8)
    return q, scale


def quantize_blocks(w: np.ndarray, block: int = BLOCK) -> tuple[np.ndarray, np.ndarray]:
    """W (K, N) -> q int8 (K/block, block, N), scale f32 (K/block, 1, N)."""
    K, N = w.shape
    if K % block:
        raise ValueError(f"MatMul weight of shape {w.shape}: K={K} is not a multiple of block={block}")
    return symmetric(w.reshape(K // block, block, N), axis=1)


def quantize_rows(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """E (V, D) -> q int8 (V, D), scale f32 (V, 1)."""
    return symmetric(e, axis=1)


def dequantize_blocks(w: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """W (K, N) -> the fp32 values the int8 graph computes (Cast -> Mul -> Reshape)."""
    q, scale = quantize_blocks(w, block)
    return (q.astype(np.float32) * scale).reshape(w.shape)


def dequantize_rows(e: np.ndarray) -> np.ndarray:
    q, scale = quantize_rows(e)
    return q.astype(np.float32) * scale


def int8_weights_minilm(model) -> int:
    """In place on a transformers BertModel: every Linear / Embedding weight the export quantises is
    replaced by its int8-rounded value. Returns how many tensors changed."""
    import torch

    n = 0
    with torch.no_grad():
        for mod in model.modules():
            w = getattr(mod, "weight", None)
            if w is None or w.dim() != 2 or w.numel() < MIN_ELEMENTS:
                continue
            if isinstance(mod, torch.nn.Linear):                   # ONNX MatMul B = weight.T (K, N)
                w.copy_(torch.from_numpy(dequantize_blocks(w.detach().numpy().T.copy()).T.copy()))
            elif isinstance(mod, torch.nn.Embedding):              # ONNX Gather table (V, D)
                w.copy_(torch.from_numpy(dequantize_rows(w.detach().numpy())))
            else:
                continue
            n += 1
    return n
