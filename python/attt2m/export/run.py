"""Export trained checkpoints to what the web app serves (docs/contract.md, docs/export.md):

    .venv/bin/python -m attt2m.export --vq runs/vq --gpt runs/gpt --out public/models \
        [--residual runs/residual] [--eval runs/eval/results.json] [--training-data "..."] [--vocabulary DATA]
        [--model-version V]

writes text_encoder.onnx (int8 weights), word_kv.onnx, generator_step.onnx, vq_decoder.onnx, tokenizer.json,
tokenizer_config.json, golden.json and manifest.json (sizes + sha256 of every file) into --out; with
--residual (a residual generator of the VQ-VAE's residual layers) also residual_step.onnx, and the
decoder then reads every layer's codes. Before the manifest is written, the graphs are checked
against PyTorch (logits, decoded features within 1e-4): a failed check writes no manifest.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

from attt2m import manifest as manifest_mod
from attt2m.data.vocabulary import training_vocabulary
from attt2m.models.residual_sample import RESIDUAL_STREAM, default_residual_sampling, residual_settings
from attt2m.models.sample import DEFAULT_SAMPLING, check_guidance, default_guidance
from attt2m.training.checkpoint import check_residual, vq_residual_sizes

from . import golden as golden_mod
from . import prepare as prepare_mod
from . import text_encoder as te
from .generator_step import export_generator_prefill, export_generator_step, export_word_kv
from .quantize import BLOCK, MATMUL_MODES, round_weights_like, store_fp16, store_int8
from .residual_step import export_residual_step, residual_inputs
from .vq_decoder import DecoderGraph, decoder_inputs, export_vq_decoder

MAX_BYTES = 40_000_000
PARITY_ATOL = 1e-4
FILES = {"text_encoder": "text_encoder.onnx", "word_kv": "word_kv.onnx", "generator_step": "generator_step.onnx",
         "generator_prefill": "generator_prefill.onnx", "vq_decoder": "vq_decoder.onnx", "tokenizer": "tokenizer.json",
         "tokenizer_config": "tokenizer_config.json"}
RESIDUAL_FILE = "residual_step.onnx"     # files.residual_step, with --residual only
GRAPH_WEIGHTS = ("fp32", "fp16", "int8")
# --graph-weights int8: the ops whose large weights each graph stores as int8 (the rest fp16)
INT8_OPS = {"word_kv": ("MatMul", "Gather"), "generator_step": ("MatMul", "Gather"), "generator_prefill": ("MatMul", "Gather"),
            "residual_step": ("MatMul", "Gather"), "vq_decoder": ("Conv",)}


def graph_precision(graph_weights: str, key: str) -> str:
    """The manifest's precision line of a generator-side or decoder graph."""
    if graph_weights == "int8":
        what = "conv weights per output channel" if INT8_OPS[key] == ("Conv",) else f"weights in blocks of {BLOCK}"
        return f"int8 {what} (fp16 scales), the rest fp16, fp32 compute"
    return f"{graph_weights} weights, fp32 compute"


def check_parity(gpt, graph: DecoderGraph, out: Path, atol: float | None = PARITY_ATOL, residual=None) -> dict:
    """Max |onnx - torch| of the written generator/decoder graphs on random inputs (the thorough
    version is export/tests/test_parity.py); with `residual` (a ResidualTransformer) also
    residual_step.onnx's logits of every pass r = 1..R, and the decoder at every depth L = 1..1 + R.
    Raises when a difference exceeds `atol` (None: only measure)."""
    import onnxruntime as ort
    import torch

    g = torch.Generator().manual_seed(0)
    cfg = gpt.cfg
    N = 6
    sentence = torch.randn(1, cfg.text_dim, generator=g)
    words = torch.randn(1, N, cfg.text_dim, generator=g)
    mask = torch.ones(1, N)
    past = gpt.empty_cache(1)
    kv = ort.InferenceSession(str(out / FILES["word_kv"]), providers=["CPUExecutionProvider"])
    word_key, word_value = kv.run(None, {"words": words.numpy()})
    step = ort.InferenceSession(str(out / FILES["generator_step"]), providers=["CPUExecutionProvider"])
    worst = {"logits": 0.0, "cross_attention": 0.0, "prefill_logits": 0.0, "features": 0.0}
    code, fed = 0, []                                          # fed: the codes at positions 1..p
    for p in range(min(cfg.max_codes, 8)):
        fed += [code] if p else []
        with torch.no_grad():
            logits, k, v, cross = gpt.step(torch.tensor([[code]]), torch.tensor([p]), sentence, words, mask, *past)
        o_logits, _, _, o_cross = step.run(None, {
            "code": np.array([[code]], np.int64), "position": np.array([p], np.int64),
            "sentence": sentence.numpy(), "word_key": word_key, "word_value": word_value, "word_mask": mask.numpy(),
            "past_key": past[0].numpy(), "past_value": past[1].numpy()})
        worst["logits"] = max(worst["logits"], float(np.abs(o_logits - logits.numpy()).max()))
        worst["cross_attention"] = max(worst["cross_attention"], float(np.abs(o_cross - cross.numpy()).max()))
        past = (k, v)
        code = int(torch.randint(0, cfg.codebook_size, (1,), generator=g))
    prefill = ort.InferenceSession(str(out / FILES["generator_prefill"]), providers=["CPUExecutionProvider"])
    with torch.no_grad():                                      # positions 0..p at once, against torch's prefill
        ref, _, _, ref_cross = gpt.prefill_kv(torch.tensor([fed]), sentence, torch.from_numpy(word_key),
                                              torch.from_numpy(word_value), mask)
    o_logits, _, _, o_cross = prefill.run(None, {"codes": np.array([fed], np.int64), "sentence": sentence.numpy(),
                                                 "word_key": word_key, "word_value": word_value, "word_mask": mask.numpy()})
    worst["prefill_logits"] = max(float(np.abs(o_logits - ref.numpy()).max()), float(np.abs(o_cross - ref_cross.numpy()).max()))
    dec = ort.InferenceSession(str(out / FILES["vq_decoder"]), providers=["CPUExecutionProvider"])
    s_dec = sentence if graph.vq.reads_sentence else None
    if graph.residual:                          # codes (1, 7, 1 + R), each layer's from its codebook
        codes = torch.stack([torch.randint(0, q.K, (1, 7), generator=g) for q in graph.vq.quantizers], -1)
        depths = [codes[..., :L] for L in range(1, codes.shape[-1] + 1)]
    else:
        depths = [torch.randint(0, cfg.codebook_size, (1, 7), generator=g)]
    for c in depths:
        feeds = {"codes": c.numpy(), **({"sentence": sentence.numpy()} if s_dec is not None else {})}
        with torch.no_grad():
            ref = graph(c, s_dec).numpy()
        worst["features"] = max(worst["features"], float(np.abs(dec.run(None, feeds)[0] - ref).max()))
    if residual is not None:
        rc = residual.cfg
        sess = ort.InferenceSession(str(out / RESIDUAL_FILE), providers=["CPUExecutionProvider"])
        M = min(rc.max_codes, 7)
        codes = torch.cat([torch.randint(0, rc.codebook_size, (1, M, 1), generator=g),
                           torch.randint(0, rc.residual_codebook_size, (1, M, rc.residual_layers), generator=g)], -1)
        inputs = {"codes": codes, "sentence": sentence, "words": words, "word_mask": mask, "code_mask": torch.ones(1, M)}
        worst["residual_logits"] = 0.0
        for r in range(1, rc.residual_layers + 1):
            layer = torch.tensor([r])
            with torch.no_grad():
                ref = residual.forward_layer(layer, codes, sentence, words, mask, inputs["code_mask"]).numpy()
            got = sess.run(None, {k: (layer if k == "layer" else inputs[k]).numpy() for k in residual_inputs(rc)})[0]
            worst["residual_logits"] = max(worst["residual_logits"], float(np.abs(got - ref).max()))
    bad = {k: v for k, v in worst.items() if atol is not None and not v <= atol}
    if bad:
        raise RuntimeError(f"export parity check failed (max |onnx - torch| > {atol}): {bad}")
    return worst


def export(vq: str | Path | None, gpt: str | Path, out: str | Path, *, evaluation: str | Path | None = None,
           training_data: str | None = None, vocabulary_from: str | Path | None = None,
           model_version: str | None = None,
           temperature: float = DEFAULT_SAMPLING["temperature"], top_k: int = DEFAULT_SAMPLING["top_k"],
           min_codes: int = DEFAULT_SAMPLING["min_codes"], guidance: float | None = None,
           max_bytes: int = MAX_BYTES,
           graph_weights: str = "fp32", text_matmul: str = "folded", prompts=golden_mod.PROMPTS,
           residual: str | Path | None = None, residual_temperature: float | None = None,
           residual_top_k: int | None = None, residual_guidance: float | None = None,
           residual_layers: int | None = None, prepare: bool = False) -> dict:
    """`prepare`: the graphs prepared at the end (attt2m.export.prepare: onnxruntime's optimised
    graphs, their weights in files of their own; the same model, opened faster). `residual`: a residual generator run (`attt2m train residual`) of the VQ-VAE's residual layers;
    its sampling defaults are `default_residual_sampling` unless given. `residual_layers` n: the
    model decodes the base codes and the first n residual layers alone (its generator runs n passes;
    `VQVAE.first_layers`, `ResidualTransformer.first_layers`), default all of them."""
    import copy

    import onnx
    import torch

    from attt2m.runtime.onnx_backend import OnnxBackend
    from attt2m.motion.skeleton import get_skeleton
    from attt2m.training.checkpoint import load_gpt, load_residual, load_vq

    torch.set_num_threads(min(torch.get_num_threads(), 2))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    evaluation_dict = manifest_mod.read_evaluation(Path(evaluation) if evaluation else None)
    vocabulary = training_vocabulary(vocabulary_from) if vocabulary_from else None  # read first: a bad path fails fast
    gpt_model, gpt_meta = load_gpt(gpt)
    vq = vq or gpt_meta.get("vq")
    if not vq:
        raise ValueError(f"{gpt}: the checkpoint names no VQ-VAE; pass --vq")
    if residual_layers is not None and residual is None:
        raise ValueError(f"--residual-layers {residual_layers}: only with --residual (the layers' generator)")
    if graph_weights not in GRAPH_WEIGHTS:
        raise ValueError(f"--graph-weights {graph_weights!r}: choose one of {', '.join(GRAPH_WEIGHTS)}")
    vq_model, vq_meta = load_vq(vq)
    mean, std = vq_meta["mean"], vq_meta["std"]
    skel = get_skeleton(vq_model.skel_name)
    cfg = gpt_model.cfg
    cond_drop = float(gpt_meta["config"].get("cond_drop", 0.0))
    if guidance is None:                 # the default needs the empty caption that cond_drop trains
        guidance = default_guidance(cond_drop)
    check_guidance(guidance, cond_drop, f"the generator {gpt_meta['path']}", flag="--guidance")
    if vq_model.cfg.codebook_size != cfg.codebook_size:
        raise ValueError(f"{vq_meta['path']}: codebook_size {vq_model.cfg.codebook_size} != "
                         f"{gpt_meta['path']}: {cfg.codebook_size}")
    res_model = res_sampling = None
    if residual is not None:             # refused before any file is written
        res_model, res_meta = load_residual(residual)
        check_residual(res_model, res_meta["path"], vq_model, vq_meta["path"], cfg.max_codes)
        n = res_model.cfg.residual_layers        # the layers it writes: the VQ-VAE's R, or its first n
        if residual_layers is not None:
            R = vq_model.cfg.residual_layers
            if not 1 <= residual_layers <= R:
                raise ValueError(f"--residual-layers {residual_layers}: the VQ-VAE {vq_meta['path']} has residual "
                                 f"layers 1..{R} (export without --residual for the base codes alone)")
            if residual_layers > n:
                raise ValueError(f"--residual-layers {residual_layers}: the residual generator {res_meta['path']} "
                                 f"writes layers 1..{n}")
            n = residual_layers
        if n < vq_model.cfg.residual_layers:
            vq_model = vq_model.first_layers(n)
        if n < res_model.cfg.residual_layers:
            res_model = res_model.first_layers(n)
        res_cond_drop = float(res_meta["config"].get("cond_drop", 0.0))
        res_sampling = residual_settings(default_residual_sampling(res_model.cfg.residual_codebook_size),
                                         residual_temperature, residual_top_k, residual_guidance)
        if not (res_sampling["temperature"] >= 0 and res_sampling["top_k"] >= 0):
            raise ValueError(f"--residual-temperature {res_sampling['temperature']} and --residual-top-k "
                             f"{res_sampling['top_k']} must be >= 0")
        check_guidance(res_sampling["guidance"], res_cond_drop, f"the residual generator {res_meta['path']}",
                       flag="--residual-guidance")

    for stale in ("manifest.json", "golden.json"):  # a half-finished export must not look complete
        (out / stale).unlink(missing_ok=True)
    for key in manifest_mod.GRAPH_KEYS:              # an earlier prepared export's weights files
        (out / f"{key}.weights").unlink(missing_ok=True)
    files = dict(FILES, **({"residual_step": RESIDUAL_FILE} if res_model is not None else {}))
    if res_model is None:
        (out / RESIDUAL_FILE).unlink(missing_ok=True)   # an earlier export's, which this manifest would not name
    with tempfile.TemporaryDirectory() as work:
        te.export_text_encoder(out, Path(work), matmul=text_matmul)
    te.write_tokenizer_files(out)
    export_word_kv(gpt_model, out / FILES["word_kv"])
    export_generator_step(gpt_model, out / FILES["generator_step"])
    export_generator_prefill(gpt_model, out / FILES["generator_prefill"])
    decoder = DecoderGraph(vq_model, mean, std, residual=res_model is not None)
    export_vq_decoder(decoder, out / FILES["vq_decoder"])
    if res_model is not None:
        export_residual_step(res_model, out / RESIDUAL_FILE)
    graphs = [k for k in ("word_kv", "generator_step", "generator_prefill", "vq_decoder", "residual_step") if k in files]
    if graph_weights == "fp32":
        parity = check_parity(gpt_model, decoder, out, residual=res_model)
        deviation = None
    else:  # fp16 / int8 storage: exact against torch with the same rounded weights; say how far from fp32
        ref_gpt, ref_decoder, ref_res = copy.deepcopy(gpt_model), copy.deepcopy(decoder), copy.deepcopy(res_model)
        int8 = {"gpt": {}, "decoder": {}, "residual": {}}   # each model's int8 weights, from its graphs
        owner = {"word_kv": "gpt", "generator_step": "gpt", "generator_prefill": "gpt", "vq_decoder": "decoder",
                 "residual_step": "residual"}
        for key in graphs:
            g = onnx.load(str(out / files[key]))
            if graph_weights == "int8":
                g, chosen = store_int8(g, ops=INT8_OPS[key])
                int8[owner[key]].update({f"{key}:{k}": v for k, v in chosen.items()})
            else:
                g = store_fp16(g)
            onnx.save(g, str(out / files[key]))
        for m, k in ((ref_gpt, "gpt"), (ref_decoder, "decoder"), (ref_res, "residual")):
            if m is not None:
                round_weights_like(m, int8[k])              # fp16 storage: no int8 weights, all fp16
        parity = check_parity(ref_gpt, ref_decoder, out, residual=ref_res)
        deviation = check_parity(gpt_model, decoder, out, atol=None, residual=res_model)

    if model_version is None:  # content-addressed: the graphs' sha256 (residual_step.onnx's too when there)
        model_version = "attt2m-" + manifest_mod.hash_files([out / files[k] for k in ["text_encoder", *graphs]])[:12]
    if training_data is None:  # the checkpoints do not record their dataset
        training_data = "not recorded (export without --training-data)"
    common = dict(
        out=out, skel=skel, mean=mean, std=std,
        text={"max_tokens": te.MAX_TOKENS, "dim": te.DIM, **te.special_ids(out / FILES["tokenizer"]),
              "lowercase": True, **({"vocabulary": vocabulary} if vocabulary else {}),
              "files": {"tokenizer": FILES["tokenizer"],
                                           "tokenizer_config": FILES["tokenizer_config"]}},
        generator={"codebook_size": cfg.codebook_size, "end_id": cfg.end_id, "pad_id": cfg.pad_id,
                   "max_codes": cfg.max_codes, "frames_per_code": vq_model.frames_per_code,
                   "n_layer_global": cfg.n_layer_global,
                   "n_layer_local": cfg.n_layer_local if cfg.local_attention else 0,
                   "n_head": cfg.n_head, "head_dim": cfg.head_dim, "d_model": cfg.d_model,
                   "cond_drop": cond_drop},
        sampling={"rng": "mulberry32", "temperature": float(temperature), "top_k": int(top_k),
                  "min_codes": int(min_codes), "guidance": float(guidance)},
        decoder={"inputs": decoder_inputs(vq_model), "reads_sentence": vq_model.reads_sentence,
                 "code_layers": 1 + (res_model.cfg.residual_layers if res_model is not None else 0)},
        residual=None if res_model is None else {
            "layers": res_model.cfg.residual_layers, "codebook_size": res_model.cfg.residual_codebook_size,
            "d_model": res_model.cfg.d_model, "n_layer": res_model.cfg.n_layer, "n_head": res_model.cfg.n_head,
            "word_attention": bool(res_model.cfg.word_attention), "inputs": residual_inputs(res_model.cfg),
            "cond_drop": res_cond_drop,
            "sampling": {"rng": "mulberry32", "seed_xor": RESIDUAL_STREAM, **res_sampling}},
        model_version=model_version, training_data=training_data, evaluation=evaluation_dict,
        precision={"text_encoder": f"int8 weights (blocks of {BLOCK}), fp32 compute" if text_matmul == "folded"
                   else f"int8 weights (blocks of {BLOCK}, MatMulNBits 8-bit), fp32 compute",
                   **{k: graph_precision(graph_weights, k) for k in graphs}})

    # golden.json comes from the exported files themselves, read through a manifest of them
    manifest_mod.write_manifest(manifest_mod.build_manifest(files=files, **common), out)
    backend = OnnxBackend(out)
    golden_mod.write_golden(golden_mod.build_golden(backend, skel, prompts), out)
    files = {**files, "golden": "golden.json"}
    manifest = manifest_mod.build_manifest(files=files, **common)
    try:
        total = manifest_mod.check_budget(manifest["files"], max_bytes)
    except RuntimeError:
        (out / "manifest.json").unlink()  # over budget: no manifest, the web will not load it
        raise
    manifest_mod.write_manifest(manifest, out)
    if prepare:
        prepare_mod.prepare_export(out, max_bytes)     # refused (the folder as it was) over max_bytes
        manifest = manifest_mod.read_manifest(out)
        total = manifest_mod.check_budget(manifest["files"], max_bytes)
    return {"out": str(out), "model_version": model_version, "gpt": gpt_meta["path"], "gpt_step": gpt_meta["step"],
            "vq": vq_meta["path"], "vq_step": vq_meta["step"],
            **({"residual": res_meta["path"], "residual_step": res_meta["step"]} if res_model is not None else {}),
            "graph_weights": graph_weights, "text_matmul": text_matmul,
            "max_abs_vs_fp32_torch": deviation, "total_bytes": total, "parity_max_abs": parity,
            "files": {k: e["bytes"] for k, e in manifest["files"].items()}, "prepared": prepare}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m attt2m.export", description=__doc__.split("\n")[0])
    ap.add_argument("--vq", default=None, help="attt2m train vq run dir (RUN/ckpt.pt) or checkpoint file "
                    "(default: the VQ-VAE the gpt checkpoint names)")
    ap.add_argument("--gpt", required=True, help="attt2m train gpt run dir or checkpoint file")
    ap.add_argument("--residual", default=None, metavar="RUN/residual",
                    help="attt2m train residual run dir or checkpoint file: residual_step.onnx, and a decoder that "
                         "reads every layer (its K, K_res and R must be the VQ-VAE's)")
    ap.add_argument("--residual-temperature", type=float, default=None,
                    help="the residual codes' sampling temperature (default 1; 0 = argmax)")
    ap.add_argument("--residual-top-k", type=int, default=None, help="default: ceil(0.1 K_res)")
    ap.add_argument("--residual-guidance", type=float, default=None,
                    help="the residual passes' classifier-free guidance (default 1 = none; != 1 needs cond_drop)")
    ap.add_argument("--residual-layers", type=int, default=None, metavar="N",
                    help="with --residual: decode the base codes and the first N residual layers alone (N passes of "
                         "the residual generator; the depth quantizer dropout trained the decoder for); default all")
    ap.add_argument("--out", default="public/models", help="output folder (default public/models)")
    ap.add_argument("--eval", default=None, help="results.json of `attt2m evaluate run` (else evaluation: null)")
    ap.add_argument("--training-data", default=None, help="description of the training data for the manifest")
    ap.add_argument("--vocabulary", default=None, metavar="DATA",
                    help="the training dataset: its train captions' word forms go into the manifest (text.vocabulary)")
    ap.add_argument("--model-version", default=None, help="default: attt2m-<sha256 of the graphs, 12 hex>")
    ap.add_argument("--temperature", type=float, default=DEFAULT_SAMPLING["temperature"],
                    help="sampling default for the web (attt2m.models.sample.DEFAULT_SAMPLING; 1 = the paper)")
    ap.add_argument("--top-k", type=int, default=DEFAULT_SAMPLING["top_k"], help="sampling default for the web (0 = full softmax)")
    ap.add_argument("--min-codes", type=int, default=DEFAULT_SAMPLING["min_codes"],
                    help="sampling default: end is blocked before this many codes (1: never an empty motion)")
    ap.add_argument("--guidance", type=float, default=None,
                    help="sampling default: classifier-free guidance scale (1 = none; != 1 needs a generator "
                         "trained with cond_drop; default: %s for such a generator, else 1)" % DEFAULT_SAMPLING["guidance"])
    ap.add_argument("--prepare", action="store_true",
                    help="prepare the graphs (onnxruntime's optimised graphs, their weights in files of their own: "
                         "the same model, opened faster; docs/export.md \"Prepared graphs\")")
    ap.add_argument("--max-bytes", type=int, default=MAX_BYTES, help="fail when the files total more (default 40 MB)")
    ap.add_argument("--graph-weights", choices=GRAPH_WEIGHTS, default="fp32",
                    help="storage of the generator/decoder weights (fp16: half the bytes, fp32 compute on "
                         "fp16-rounded weights, so no longer token-exact with the fp32 checkpoint; int8: the "
                         "generator-side graphs' large MatMul / Gather weights int8 in blocks of 64, the rest fp16)")
    ap.add_argument("--text-matmul", choices=MATMUL_MODES, default="folded",
                    help="text encoder MatMul weights: folded (int8 in the file, fp32 after session creation; "
                         "default) or nbits (com.microsoft MatMulNBits, 8-bit in memory: faster session "
                         "creation, slower runs; docs/bench.md)")
    a = ap.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch
    import transformers

    # the tracer's notes on constant shapes are expected (the parity check below is what counts)
    warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx")
    warnings.filterwarnings("ignore", message=".*legacy TorchScript-based ONNX export.*")
    transformers.logging.set_verbosity_error()
    report = export(a.vq, a.gpt, a.out, evaluation=a.eval, training_data=a.training_data, vocabulary_from=a.vocabulary,
                    model_version=a.model_version, temperature=a.temperature, top_k=a.top_k,
                    min_codes=a.min_codes, guidance=a.guidance, max_bytes=a.max_bytes, graph_weights=a.graph_weights,
                    text_matmul=a.text_matmul, residual=a.residual, residual_temperature=a.residual_temperature,
                    residual_top_k=a.residual_top_k, residual_guidance=a.residual_guidance,
                    residual_layers=a.residual_layers, prepare=a.prepare)
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
