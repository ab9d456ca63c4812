"""all-MiniLM-L6-v2 -> `text_encoder.onnx` (contract: in input_ids, attention_mask int64 [1, L];
out word_features f32 [1, L, 384], sentence_feature f32 [1, 384] L2-normalised), weight-only int8,
plus the tokenizer files the web and the onnxruntime backend read."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from attt2m.data.text import model_dir

from .quantize import quantize_weights_int8

MAX_TOKENS = 64  # contract: at most 64 ids including [CLS] and [SEP]
DIM = 384


class MiniLMFeatures(nn.Module):
    """Last hidden state (every position) + sentence-transformers' sentence feature."""

    def __init__(self, bert: nn.Module):
        super().__init__()
        self.bert = bert

    def forward(self, input_ids: torch.Tensor, attention_mask: torch.Tensor):
        h = self.bert(input_ids=input_ids, attention_mask=attention_mask).last_hidden_state  # (B, L, 384)
        m = attention_mask.unsqueeze(-1).to(h.dtype)  # (B, L, 1)
        s = (h * m).sum(1) / m.sum(1).clamp(min=1e-9)  # (B, 384) masked mean, CLS/SEP included
        s = s / s.norm(dim=-1, keepdim=True).clamp(min=1e-12)  # (B, 384)
        return h, s


def load_minilm() -> MiniLMFeatures:
    from transformers import BertModel

    bert = BertModel.from_pretrained(str(model_dir()), add_pooling_layer=False, attn_implementation="eager")
    return MiniLMFeatures(bert.eval()).eval()


def export_fp32(path: Path, model: MiniLMFeatures | None = None) -> Path:
    model = model or load_minilm()
    ids = torch.tensor([[101, 1037, 2711, 10457, 2830, 102]], dtype=torch.int64)
    mask = torch.ones_like(ids)
    with torch.no_grad():
        torch.onnx.export(
            model, (ids, mask), str(path), dynamo=False, opset_version=17,
            input_names=["input_ids", "attention_mask"],
            output_names=["word_features", "sentence_feature"],
            dynamic_axes={"input_ids": {0: "B", 1: "L"}, "attention_mask": {0: "B", 1: "L"},
                          "word_features": {0: "B", 1: "L"}, "sentence_feature": {0: "B"}},
        )
    return path


def export_text_encoder(out: Path, work: Path, matmul: str = "folded") -> Path:
    """fp32 export into `work`, weight-only int8 into `out/text_encoder.onnx` (`matmul`: how the
    MatMul weights are stored, `quantize.quantize_weights_int8`)."""
    fp32 = export_fp32(work / "text_encoder_fp32.onnx")
    q = quantize_weights_int8(onnx.load(str(fp32)), matmul=matmul)
    path = out / "text_encoder.onnx"
    onnx.save(q, str(path))
    return path


def write_tokenizer_files(out: Path) -> tuple[Path, Path]:
    """MiniLM's tokenizer.json with the contract's truncation (64 ids) and no padding (the shipped
    file pads to 128), and its tokenizer_config.json with model_max_length = 64."""
    src = model_dir()
    tok = json.loads((src / "tokenizer.json").read_text(encoding="utf-8"))
    tok["truncation"] = {"direction": "Right", "max_length": MAX_TOKENS, "strategy": "LongestFirst", "stride": 0}
    tok["padding"] = None
    cfg = json.loads((src / "tokenizer_config.json").read_text(encoding="utf-8"))
    cfg["model_max_length"] = MAX_TOKENS
    tj, tc = out / "tokenizer.json", out / "tokenizer_config.json"
    tj.write_text(json.dumps(tok, ensure_ascii=False), encoding="utf-8")
    tc.write_text(json.dumps(cfg, indent=1), encoding="utf-8")
    return tj, tc


def special_ids(tokenizer_json: Path) -> dict:
    from tokenizers import Tokenizer

    tok = Tokenizer.from_file(str(tokenizer_json))
    ids = {k: tok.token_to_id(t) for k, t in
           (("cls_id", "[CLS]"), ("sep_id", "[SEP]"), ("pad_id", "[PAD]"), ("unk_id", "[UNK]"))}
    for k, v in ids.items():
        if v is None:
            raise ValueError(f"{tokenizer_json}: vocabulary has no token for {k}")
    return ids


def cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cosine of (..., D) arrays."""
    return (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
