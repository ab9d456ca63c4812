"""The onnxruntime backend of `attt2m generate`: runs the shipped files of `public/models/` the way
the web app does (manifest.json -> tokenizer.json -> text_encoder / word_kv / generator_step /
vq_decoder graphs), with the same seeded sampler (`attt2m.models.sample.sample_tokens`) as the PyTorch path.

No torch here (tested): numpy, onnxruntime, tokenizers only.

    m = OnnxBackend()                       # public/models/: manifest validated (attt2m.manifest), sha256 of every file checked
    r = m.generate("a person jumps", seed=7)
    r.codes, r.features (4M, D), r.attention (M+1, n_layer_local, H, N), r.pieces
    r.residual_codes                        # (M, 1 + R) with a residual generator (manifest `residual`), else None

With a residual generator the base codes are followed by its R passes over residual_step.onnx
(`attt2m.models.residual_sample.sample_residual`, the manifest's `residual.sampling`), and the
decoder reads every layer (codes [1, M, 1 + R]).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attt2m.manifest import GRAPH_KEYS, ManifestError, read_manifest, sha256, verify_files  # noqa: F401 (re-exported)
from attt2m.models.residual_sample import residual_settings, sample_residual
from attt2m.models.sample import check_guidance, sample_tokens, settings

DEFAULT_MODELS = Path(__file__).resolve().parents[3] / "public" / "models"


@dataclass
class Text:
    ids: list[int]            # [CLS] ... [SEP], at most max_tokens
    pieces: list[str]         # the word pieces (CLS/SEP dropped), one per row of `words`
    words: np.ndarray         # (N, 384) f32
    sentence: np.ndarray      # (384,) f32


@dataclass
class Generation:
    text: Text
    seed: int
    codes: list[int]
    attention: np.ndarray     # (steps, n_layer_local, H, N): each step's cross-attention
    features: np.ndarray      # (4 * len(codes), D) f32, de-normalised (from every layer's codes)
    residual_codes: np.ndarray | None = None   # (M, 1 + R) int64, column 0 = codes; None: no residual generator

    @property
    def pieces(self) -> list[str]:
        return self.text.pieces


class OnnxStepper:
    """`step(prev_code, position) -> logits (K+1,)` over generator_step.onnx with its KV cache; the
    words' cross-attention keys / values come from word_kv.onnx once per prompt. `guided`: a batch
    of two rows, the caption and the empty caption (zero features, the same N), -> logits (2, K+1).
    `prefill(codes)` (with generator_prefill.onnx): positions 0..L in one run from an empty cache."""

    def __init__(self, session, gen: dict, text: Text, word_kv, guided: bool = False, prefill_session=None):
        self.session, self.prefill_session = session, prefill_session
        words, sentence = text.words[None].astype(np.float32), text.sentence[None].astype(np.float32)
        if guided:
            words = np.concatenate([words, np.zeros_like(words)])              # (2, N, 384)
            sentence = np.concatenate([sentence, np.zeros_like(sentence)])     # (2, 384)
        self.B, self.guided = len(words), guided
        word_key, word_value = word_kv.run(None, {"words": words})            # (nL, B, H, N, Dh)
        self.feeds = {"sentence": sentence, "word_key": word_key, "word_value": word_value,
                      "word_mask": np.ones(words.shape[:2], np.float32)}      # (B, N)
        shape = (gen["n_layer_global"], self.B, gen["n_head"], 0, gen["head_dim"])
        self.past_key = np.zeros(shape, np.float32)                            # (L, B, H, 0, Dh)
        self.past_value = np.zeros(shape, np.float32)
        self.attention: list[np.ndarray] = []                                  # per step (L_local, H, N)

    def __call__(self, prev_code: int, position: int) -> np.ndarray:
        logits, self.past_key, self.past_value, cross = self.session.run(None, {
            "code": np.full((self.B, 1), max(int(prev_code), 0), np.int64),
            "position": np.array([position], np.int64),
            "past_key": self.past_key, "past_value": self.past_value, **self.feeds})
        self.attention.append(cross[:, 0])                                     # the caption's row
        return logits if self.guided else logits[0]

    def prefill(self, codes: list[int]) -> np.ndarray:
        """The prefix fed at positions 1..L (position 0: the sentence token) in one run of
        generator_prefill.onnx -> the logits at position L, (K+1,) or guided (2, K+1); the cache
        and one attention row per position, as L + 1 steps leave them."""
        c = np.asarray([codes] * self.B, np.int64)                            # (B, L)
        feeds = {k: self.feeds[k] for k in ("sentence", "word_key", "word_value", "word_mask")}
        logits, self.past_key, self.past_value, cross = self.prefill_session.run(None, {"codes": c, **feeds})
        self.attention.extend(cross[:, 0].transpose(2, 0, 1, 3))              # (1+L, L_local, H, N)
        return logits if self.guided else logits[0]


class OnnxResidualPass:
    """A pass function for `residual_sample.sample_residual` over residual_step.onnx for one prompt:
    (codes (B, M, 1 + R), code_mask (B, M), r) -> logits (B, M, K_res), or with `guided` (B, 2, M,
    K_res): each row's caption and empty caption (zero sentence and words, the same N and word_mask),
    run as one batch of 2B rows. The words are the generator's (CLS/SEP dropped)."""

    def __init__(self, session, inputs: list[str], text: Text, guided: bool = False):
        self.session, self.inputs, self.guided = session, inputs, guided
        words, sentence = text.words[None].astype(np.float32), text.sentence[None].astype(np.float32)
        if guided:
            words = np.concatenate([words, np.zeros_like(words)])              # (2, N, 384)
            sentence = np.concatenate([sentence, np.zeros_like(sentence)])     # (2, 384)
        self.sentence, self.words = sentence, words
        self.word_mask = np.ones(words.shape[:2], np.float32)

    def __call__(self, codes: np.ndarray, code_mask: np.ndarray, layer: int) -> np.ndarray:
        B = len(codes)
        rows = 2 if self.guided else 1
        if B != 1:                                   # one prompt: its text features are one row
            raise ValueError(f"OnnxResidualPass: {B} motions, one prompt's features")
        rep = lambda x: np.concatenate([x] * rows)
        feeds = {"codes": rep(codes.astype(np.int64)), "layer": np.array([layer], np.int64), "sentence": self.sentence,
                 "words": self.words, "word_mask": self.word_mask, "code_mask": rep(code_mask.astype(np.float32))}
        (logits,) = self.session.run(None, {k: feeds[k] for k in self.inputs})   # (rows, M, K_res)
        return logits[None] if self.guided else logits


class OnnxBackend:
    def __init__(self, model_dir: str | Path | None = None, threads: int = 1, verify: bool = True):
        import onnxruntime as ort
        from tokenizers import Tokenizer

        self.dir = Path(model_dir) if model_dir is not None else DEFAULT_MODELS
        self.manifest = m = read_manifest(self.dir)
        if verify:
            verify_files(m, self.dir)
        self.gen, self.sampling, self.text_cfg = m["generator"], m["sampling"], m["text"]
        self.feature_dim = int(m["skeleton"]["feature_dim"])
        self.tokenizer = Tokenizer.from_file(str(self.dir / m["files"]["tokenizer"]["path"]))
        self.tokenizer.no_padding()
        self.tokenizer.enable_truncation(max_length=int(self.text_cfg["max_tokens"]))
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        self.residual = m["residual"]                  # None: no residual generator
        self.sessions = {k: ort.InferenceSession(self.graph(m["files"][k]), so, providers=["CPUExecutionProvider"])
                         for k in GRAPH_KEYS if k in m["files"]}

    def graph(self, entry: dict) -> str | bytes:
        """A graph for onnxruntime: its path, or a prepared graph's bytes with its weights rebuilt
        (attt2m.export.prepare.graph_source)."""
        from attt2m.export.prepare import graph_source

        return graph_source(self.dir, entry)

    def text(self, prompt: str) -> Text:
        enc = self.tokenizer.encode(prompt)
        if len(enc.ids) < 3:  # [CLS] [SEP] only: no word for the cross-attention (contract: N >= 1)
            raise ValueError(f"prompt {prompt!r} has no word pieces: type a description of the motion")
        ids = np.array([enc.ids], np.int64)                                     # (1, L)
        words, sentence = self.sessions["text_encoder"].run(
            None, {"input_ids": ids, "attention_mask": np.ones_like(ids)})
        return Text(ids=list(enc.ids), pieces=list(enc.tokens[1:-1]),
                    words=words[0, 1:-1], sentence=sentence[0])                # (N, 384), (384,)

    def stepper(self, text: Text, guided: bool = False) -> OnnxStepper:
        return OnnxStepper(self.sessions["generator_step"], self.gen, text, self.sessions["word_kv"], guided,
                           self.sessions.get("generator_prefill"))

    @property
    def max_codes(self) -> int:                        # positions of the generator (codes of one motion)
        return int(self.gen["max_codes"])

    @property
    def end_id(self) -> int:
        return int(self.gen["end_id"])

    @property
    def frames_per_code(self) -> int:
        return int(self.gen["frames_per_code"])

    def sample(self, text: Text, seed: int, temperature: float | None = None, top_k: int | None = None,
               min_codes: int | None = None, guidance: float | None = None, prefix: list[int] | None = None,
               max_codes: int | None = None) -> tuple[list[int], np.ndarray]:
        """Manifest sampling settings unless given. `prefix`: codes the new ones continue (prefilled
        into the KV cache, no draws; docs/contract.md), `max_codes`: at most this many new codes
        (default: what the generator's positions leave after the prefix).
        -> codes, attention (steps, L_local, H, N): one row per step run, the prefill's included."""
        s = settings(self.sampling, temperature, top_k, min_codes, guidance)
        check_guidance(s["guidance"], self.gen.get("cond_drop", 0.0), f"the generator of {self.dir}")
        step = self.stepper(text, guided=s["guidance"] != 1)
        room = self.max_codes - len(prefix or [])
        codes = sample_tokens(step, seed=seed, end_id=int(self.gen["end_id"]),
                              max_codes=room if max_codes is None else min(int(max_codes), room), prefix=prefix,
                              prefill=step.prefill if step.prefill_session is not None else None, **s)
        return codes, np.stack(step.attention)

    @property
    def reads_sentence(self) -> bool:                  # the decoder also reads the caption (FiLM)
        return bool(self.manifest["decoder"]["reads_sentence"])

    def residual_codes(self, text: Text, codes: list[int], seed: int, temperature: float | None = None,
                       top_k: int | None = None, guidance: float | None = None) -> np.ndarray | None:
        """Every layer's codes (M, 1 + R) int64 from the base `codes` sampled with `seed`: the R passes of
        the residual generator (`sample_residual`, the manifest's residual.sampling unless given;
        docs/contract.md "Residual codes"). None without a residual generator or without codes."""
        if self.residual is None or not codes:
            return None
        s = residual_settings(self.residual["sampling"], temperature, top_k, guidance)
        check_guidance(s["guidance"], self.residual["cond_drop"], f"the residual generator of {self.dir}")
        step = OnnxResidualPass(self.sessions["residual_step"], self.residual["inputs"], text, guided=s["guidance"] != 1)
        return sample_residual(step, [list(codes)], [seed], residual_layers=int(self.residual["layers"]), **s)[0]

    def decode(self, codes, sentence: np.ndarray | None = None) -> np.ndarray:
        """codes (M,) base codes, or (M, L) every layer's (L in 1..decoder.code_layers) [+ the prompt's
        sentence feature (S,), for a decoder that reads it] -> de-normalised features (4M, D); M = 0
        gives (0, D)."""
        c = np.asarray(codes, np.int64)
        if c.size == 0:
            return np.zeros((0, self.feature_dim), np.float32)
        c = c[:, None] if c.ndim == 1 else c                                    # (M, L)
        layers = int(self.manifest["decoder"]["code_layers"])
        if c.ndim != 2 or not 1 <= c.shape[1] <= layers:
            raise ValueError(f"decode: codes {c.shape}: this decoder reads (M,) or (M, L), L in 1..{layers}")
        for l in range(c.shape[1]):
            K = int(self.gen["codebook_size"] if l == 0 else self.residual["codebook_size"])
            if c[:, l].min() < 0 or c[:, l].max() >= K:
                raise ValueError(f"decode: layer {l}'s codes must lie in [0, {K}), got min {c[:, l].min()} max {c[:, l].max()}")
        feeds = {"codes": c[None] if layers > 1 else c[None, :, 0]}           # (1, M, L) or (1, M)
        if self.reads_sentence:
            if sentence is None:
                raise ValueError("decode: this model's decoder reads the caption: pass the prompt's sentence feature")
            feeds["sentence"] = np.asarray(sentence, np.float32).reshape(1, -1)
        (features,) = self.sessions["vq_decoder"].run(None, feeds)
        return features[0]                                                      # (4M, D)

    def features(self, text: Text, codes: list[int], seed: int) -> np.ndarray:
        """The motion of base `codes` sampled with `seed`: with a residual generator its every layer
        (`residual_codes`, the manifest's residual sampling), decoded -> features (4M, D)."""
        layers = self.residual_codes(text, codes, seed)
        return self.decode(codes if layers is None else layers, text.sentence)

    def generate(self, prompt: str, seed: int, **sampling) -> Generation:
        text = self.text(prompt)
        codes, attention = self.sample(text, seed, **sampling)
        layers = self.residual_codes(text, codes, seed)
        return Generation(text=text, seed=seed, codes=codes, attention=attention, residual_codes=layers,
                          features=self.decode(codes if layers is None else layers, text.sentence))
