"""The shipped text encoder: int8 ONNX vs fp32 PyTorch MiniLM (the features the generator was
trained on), and the tokenizer files."""
import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from tokenizers import Tokenizer

from attt2m.export import text_encoder as te

PROMPTS = [
    "a person waves with the left hand",
    "A man walks forward, turns around and sits down on a chair quickly.",
    "jump",
    "🙂",
    "someone does a cartwheel -- then bows; 3 times!",
    "the person raises both arms over the head and then lowers them slowly " * 6,  # > 64 ids
]


def session(path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


@pytest.fixture(scope="module")
def tok(text_encoder_dir):
    return Tokenizer.from_file(str(text_encoder_dir / "tokenizer.json"))


@pytest.fixture(scope="module")
def torch_features(tok):
    m = te.load_minilm()
    out = []
    for p in PROMPTS:
        ids = torch.tensor([tok.encode(p).ids])
        with torch.no_grad():
            h, s = m(ids, torch.ones_like(ids))
        out.append((ids.numpy(), h.numpy()[0], s.numpy()[0]))
    return out


def test_tokenizer_file_truncates_to_64_without_padding(tok, text_encoder_dir):
    short = tok.encode("jump")
    assert short.tokens == ["[CLS]", "jump", "[SEP]"]
    long = tok.encode(PROMPTS[-1])
    assert len(long.ids) == te.MAX_TOKENS and long.ids[0] == 101 and long.ids[-1] == 102
    cfg = json.loads((text_encoder_dir / "tokenizer_config.json").read_text())
    assert cfg["model_max_length"] == te.MAX_TOKENS and cfg["do_lower_case"] is True
    assert te.special_ids(text_encoder_dir / "tokenizer.json") == {"cls_id": 101, "sep_id": 102, "pad_id": 0, "unk_id": 100}


def test_int8_encoder_matches_fp32_torch(text_encoder_dir, torch_features):
    s8 = session(text_encoder_dir / "text_encoder.onnx")
    for p, (ids, h, s) in zip(PROMPTS, torch_features):
        words, sent = s8.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        assert words.shape == (1, ids.shape[1], te.DIM) and sent.shape == (1, te.DIM)
        assert abs(np.linalg.norm(sent) - 1) < 1e-5
        assert te.cosine(sent[0], s) >= 0.999, p
        assert te.cosine(words[0], h).min() >= 0.999, p


def test_fp32_graph_matches_torch(text_encoder_dir, torch_features):
    s32 = session(text_encoder_dir / "text_encoder_fp32.onnx")
    for ids, h, s in torch_features:
        words, sent = s32.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        np.testing.assert_allclose(words[0], h, atol=1e-4)
        np.testing.assert_allclose(sent[0], s, atol=1e-5)


def test_int8_file_holds_no_large_fp32_weights(text_encoder_dir):
    m = onnx.load(str(text_encoder_dir / "text_encoder.onnx"))
    fp32 = [t for t in m.graph.initializer if t.data_type == onnx.TensorProto.FLOAT]
    big = [t.name for t in fp32 if int(np.prod(t.dims)) >= 16384 and not t.name.endswith("_scale")]
    assert big == []
    size = (text_encoder_dir / "text_encoder.onnx").stat().st_size
    assert sum(4 * int(np.prod(t.dims)) for t in fp32) < 0.05 * size
    assert size < 0.3 * (text_encoder_dir / "text_encoder_fp32.onnx").stat().st_size, size


def test_fp32_graph_with_padding_in_a_batch(text_encoder_dir, tok, torch_features):
    """The mask is honoured: a padded batch row equals the same prompt alone."""
    s32 = session(text_encoder_dir / "text_encoder_fp32.onnx")
    a, b = tok.encode(PROMPTS[0]).ids, tok.encode(PROMPTS[2]).ids
    ids = np.zeros((2, len(a)), np.int64)
    mask = np.zeros_like(ids)
    ids[0], mask[0] = a, 1
    ids[1, :len(b)], mask[1, :len(b)] = b, 1
    words, sent = s32.run(None, {"input_ids": ids, "attention_mask": mask})
    _, h, s = torch_features[2]
    np.testing.assert_allclose(words[1, :len(b)], h, atol=1e-4)
    np.testing.assert_allclose(sent[1], s, atol=1e-5)


def test_sentence_feature_is_what_sentence_transformers_gives(text_encoder_dir):
    from sentence_transformers import SentenceTransformer

    st = SentenceTransformer(str(te.model_dir()), device="cpu")
    ref = st.encode(PROMPTS[:5], normalize_embeddings=True)
    tok = Tokenizer.from_file(str(text_encoder_dir / "tokenizer.json"))
    s32 = session(text_encoder_dir / "text_encoder_fp32.onnx")
    for p, r in zip(PROMPTS[:5], ref):
        ids = np.array([tok.encode(p).ids])
        _, sent = s32.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        np.testing.assert_allclose(sent[0], r, atol=1e-5)


def test_matches_project_text_encoder(text_encoder_dir):
    """The generator is trained on attt2m.data.text.TextEncoder features: the browser's must agree."""
    text = pytest.importorskip("attt2m.data.text")
    enc = text.TextEncoder()
    words_ref, sent_ref = enc.encode(PROMPTS)
    tok = Tokenizer.from_file(str(text_encoder_dir / "tokenizer.json"))
    s8 = session(text_encoder_dir / "text_encoder.onnx")
    for p, w_ref, s_ref in zip(PROMPTS, words_ref, sent_ref):
        ids = np.array([tok.encode(p).ids])
        assert ids[0].tolist() == enc.ids(p)
        words, sent = s8.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        assert te.cosine(sent[0], s_ref) >= 0.999
        assert te.cosine(words[0, 1:-1], w_ref).min() >= 0.999


def test_embedding_tables_stay_int8_at_run_time(text_encoder_dir):
    """The Gather tables are gathered as int8 and dequantised per row after the Gather, so
    onnxruntime cannot fold them into fp32 tables (the WASM heap of the browser; docs/bench.md)."""
    m = onnx.load(str(text_encoder_dir / "text_encoder.onnx"))
    inits = {t.name for t in m.graph.initializer}
    gathers = [n for n in m.graph.node if n.op_type == "Gather" and n.input[0] in inits]
    tables = {n.input[0] for n in gathers}
    assert "bert.embeddings.word_embeddings.weight_int8" in tables
    assert "bert.embeddings.word_embeddings.weight" not in inits
    produced = {o for n in m.graph.node for o in n.output}
    assert not any(t.endswith("_int8") and t[:-5] in produced for t in tables)  # no fp32 table rebuilt


def test_matmul_nbits_form_matches_the_folded_form(text_encoder_dir, tok):
    """`--text-matmul nbits`: MatMulNBits 8-bit with the same q and scales gives the folded graph's
    features within float rounding, and keeps no fp32 MatMul weight."""
    from attt2m.export.quantize import quantize_weights_int8

    path = text_encoder_dir / "text_encoder_nbits.onnx"
    onnx.save(quantize_weights_int8(onnx.load(str(text_encoder_dir / "text_encoder_fp32.onnx")), matmul="nbits"), str(path))
    m = onnx.load(str(path))
    assert sum(n.op_type == "MatMulNBits" for n in m.graph.node) == 36  # 6 layers x (q, k, v, out, ffn in, ffn out)
    assert not any(n.op_type == "Reshape" and n.output[0].endswith(".weight") for n in m.graph.node)
    folded, nbits = session(text_encoder_dir / "text_encoder.onnx"), session(path)
    for p in PROMPTS:
        ids = np.array([tok.encode(p).ids])
        a = folded.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        b = nbits.run(None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        np.testing.assert_allclose(b[0], a[0], atol=2e-5)
        np.testing.assert_allclose(b[1], a[1], atol=2e-6)
