"""PyTorch checkpoints of an exported model, rebuilt from its ONNX graphs: every generator weight
is an initializer of word_kv.onnx / generator_step.onnx, and the codebook and every decoder weight
one of vq_decoder.onnx. The VQ encoder is not shipped, so it comes from a VQ run that must give the
exported model's codes: its codebook must equal the graph's (a rerun of the same recipe and seed,
e.g. `attt2m train vq ... --set decoder_steps=0`: the decoder-only phase changes neither).

For when the training runs are gone (they are not in git) and a stage is to be trained on from the
shipped model:

    .venv/bin/python -m attt2m.export.from_onnx --models public/models \
        --encoder runs/repro/vq --out runs/shipped

writes OUT/gpt/ckpt.pt and OUT/vq/ckpt.pt (weights only: start a new run from them with
`attt2m train vq --init OUT/vq`), after checking the rebuilt models against the graphs with the
export's parity check (logits, cross-attention, decoded features within 1e-4).

The rerun reproduces the codebook only on a CPU like the one that trained it (floating point of
another CPU's kernels drifts over 2,400 steps: on an AMD EPYC the shipped recipe's codebook differs
by up to 19.9). `--decoder-only` then takes any VQ run of the same config for the encoder's
weights: the checkpoints generate and decode as the exported model (the same parity check;
`attt2m generate --checkpoint`, the benchmark's PyTorch row, the evaluation), but the VQ one is
marked `decoder_only`, and `attt2m train` refuses it where its encoder would be used (`train gpt
--vq`, `train vq --init`).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from attt2m.manifest import read_manifest
from attt2m.models.config import GLAConfig, TrainGPTConfig, from_dict, to_dict
from attt2m.models.gla import GLATransformer
from attt2m.training.checkpoint import CKPT, atomic_save, open_checkpoint
from attt2m.models.vqvae import VQVAE

from .generator_step import export_generator_step, export_word_kv

GPT_GRAPHS = ("word_kv", "generator_step")


def graph_weights(path: Path) -> dict[str, np.ndarray]:
    """Float initializers of a graph, by the name the graph computes with (fp16-stored ones: the
    name their Cast writes, values as fp32; deduplicated ones: the name their Identity writes)."""
    g = onnx.load(str(path)).graph
    out = {}
    for t in g.initializer:
        a = numpy_helper.to_array(t)
        if a.dtype in (np.float16, np.float32):
            out[t.name.removesuffix("_fp16")] = a.astype(np.float32)
    for n in g.node:            # identical weights the exporter stored once: Identity copies by name
        if n.op_type == "Identity" and n.input[0] in out:
            out[n.output[0]] = out[n.input[0]]
    return out


def weight_uses(path: Path) -> list[tuple[int, int, np.ndarray]]:
    """(node index, input index, value) of every float weight a node reads, in graph order; the
    Casts of fp16-stored weights and the Identity copies of weights the exporter stored once
    (identical values) are not counted as nodes: their output is the weight, seen at each use."""
    g = onnx.load(str(path)).graph
    init = {t.name: numpy_helper.to_array(t) for t in g.initializer}
    value = {k: v.astype(np.float32) for k, v in init.items() if v.dtype in (np.float16, np.float32)}
    nodes = []
    for n in g.node:
        if ((n.op_type == "Cast" and n.input[0].endswith("_fp16") and n.input[0] in init)
                or (n.op_type == "Identity" and n.input[0] in value)):    # fp16 storage; deduplicated copies
            value[n.output[0]] = value[n.input[0]]
        else:
            nodes.append(n)
    return [(i, j, value[x]) for i, n in enumerate(nodes) for j, x in enumerate(n.input) if x in value]


def check_unprepared(models: Path) -> None:
    """from_onnx reads graphs as exported: a prepared export's are onnxruntime's optimised graphs,
    their weights fused and renamed (docs/export.md "Prepared graphs")."""
    prepared = [k for k, e in read_manifest(models)["files"].items() if "weights" in e]
    if prepared:
        raise ValueError(f"{models}: prepared graphs ({', '.join(prepared)}): from_onnx reads graphs as "
                         "exported (attt2m export without --prepare)")


def gpt_from_graphs(models: Path, gen: dict, **cfg_fields) -> GLATransformer:
    """The generator of `models` (manifest section `gen`; GLAConfig defaults for the rest, or
    `cfg_fields`) as a GLATransformer. A model of the same config with unique random values in
    every parameter is exported the same way; each weight its graphs read is found among its
    parameters by value (as is or transposed), and the shipped graph's weight at the same node
    input gives that parameter's value."""
    check_unprepared(models)
    cfg = GLAConfig(codebook_size=gen["codebook_size"], max_codes=gen["max_codes"], d_model=gen["d_model"],
                    n_head=gen["n_head"], n_layer_local=gen["n_layer_local"], n_layer_global=gen["n_layer_global"],
                    **cfg_fields)
    model = GLATransformer(cfg).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for q in model.parameters():
            q.copy_(torch.randn(q.shape, generator=g))
    params = {k: q.detach().numpy() for k, q in model.named_parameters()}
    new: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory() as d:
        export_word_kv(model, Path(d) / "word_kv.onnx")
        export_generator_step(model, Path(d) / "generator_step.onnx")
        for name in GPT_GRAPHS:
            fresh, shipped = weight_uses(Path(d) / f"{name}.onnx"), weight_uses(models / f"{name}.onnx")
            # the weights in graph order, by input slot and shape: the node indices between them differ
            # between torch versions' exporters (one exports more shape nodes than another)
            if [(j, a.shape) for _, j, a in fresh] != [(j, b.shape) for _, j, b in shipped]:
                raise ValueError(f"{models / name}.onnx is not a {name} graph of a generator with this config "
                                 f"({len(shipped)} weight uses, expected {len(fresh)} of these shapes)")
            for (i, j, a), (_, _, b) in zip(fresh, shipped):
                hit = [(k, t) for k, v in params.items() for t in ((False, True) if v.ndim == 2 else (False,))
                       if (v.T if t else v).shape == a.shape and np.array_equal(v.T if t else v, a)]
                if not hit:                                   # a constant of the graph, not a weight
                    if not np.array_equal(a, b):
                        raise ValueError(f"{models / name}.onnx: node {i} input {j} is no parameter of the "
                                         "generator and differs from this config's constant")
                    continue
                (k, t), = hit
                v = b.T if t else b
                if k in new and not np.array_equal(new[k], v):
                    raise ValueError(f"{models / name}.onnx: two uses of {k} hold different values")
                new[k] = v
    missing = [k for k in params if k not in new]
    if missing:
        raise ValueError(f"{models}: no graph holds the generator's {missing[:6]}")
    with torch.no_grad():
        for k, q in model.named_parameters():
            q.copy_(torch.from_numpy(np.ascontiguousarray(new[k])))
    return model


def vq_from_graph(models: Path, encoder_run, decoder_only: bool = False) -> tuple[VQVAE, dict]:
    """The VQ-VAE of `models`: BPST + encoder of `encoder_run`, codebook and decoder of
    vq_decoder.onnx (a caption-reading one when the graph has FiLM weights). -> (model, the encoder
    run's checkpoint dict with the rebuilt model's config). `decoder_only`: the encoder run's
    codebook may differ (its encoder then does not give the model's codes)."""
    check_unprepared(models)
    p, ck = open_checkpoint(encoder_run, "vq")
    w = graph_weights(models / "vq_decoder.onnx")
    sd = dict(ck["model"])
    cb = w["vq.quantizer.codebook"]
    mine = sd["quantizer.codebook"].numpy()
    if mine.shape != cb.shape:
        raise ValueError(f"{p}: its codebook has shape {tuple(mine.shape)}, {models}/vq_decoder.onnx's {tuple(cb.shape)}: "
                         "not a VQ run of this model's config")
    if not decoder_only and not (np.array_equal(mine, cb) or np.array_equal(mine.astype(np.float16), cb)):
        diff = float(np.abs(mine - cb).max())
        raise ValueError(f"{p}: its codebook is not the one of {models}/vq_decoder.onnx (max |diff| {diff:.3g}): "
                         "this encoder does not give the exported model's codes (--decoder-only: generate and decode only)")
    for k in (("mean", ck["mean"]), ("std", ck["std"])):
        if not np.allclose(w[k[0]], np.asarray(k[1], np.float32)):
            raise ValueError(f"{p}: its {k[0]} differs from the graph's (another dataset?)")
    dec = {k.removeprefix("vq."): torch.from_numpy(v) for k, v in w.items() if k.startswith("vq.decoder.")}
    from attt2m.models.config import TrainVQConfig

    cfg = from_dict(TrainVQConfig, ck["config"])               # the encoder run's, the decoder as in the graph
    proj = dec.get("decoder.film.proj.weight")                 # (film_rank, S): a decoder that reads the caption
    cfg.model.decoder_text_dim, cfg.model.film_rank = ((proj.shape[1], proj.shape[0]) if proj is not None
                                                       else (0, cfg.model.film_rank))
    sd = {**{k: v for k, v in sd.items() if not k.startswith("decoder.")}, **dec}
    sd["quantizer.codebook"] = torch.from_numpy(cb)
    vq = VQVAE(cfg.model)
    try:
        vq.load_state_dict(sd)
    except RuntimeError as e:
        raise ValueError(f"{models}/vq_decoder.onnx does not fit the decoder of {p}'s config: {e}") from None
    return vq.eval(), {**ck, "config": to_dict(cfg)}


def rebuild(models: Path, encoder_run, out: Path, decoder_only: bool = False) -> dict:
    from .run import check_parity
    from .vq_decoder import DecoderGraph

    manifest = read_manifest(models)                                    # validated (attt2m.manifest)
    if manifest["residual"] is not None:       # its decoder reads codes [1, M, L] and residual_step.onnx is a model more
        raise ValueError(f"{models}: a model with a residual generator (manifest residual, {manifest['residual']['layers']} "
                         "layers): from_onnx rebuilds models without one only")
    gpt = gpt_from_graphs(models, manifest["generator"])
    vq, vq_ck = vq_from_graph(models, encoder_run, decoder_only)
    mean, std = np.asarray(vq_ck["mean"], np.float32), np.asarray(vq_ck["std"], np.float32)
    parity = check_parity(gpt, DecoderGraph(vq, mean, std), models)      # raises beyond 1e-4
    source = f"imported from {models} ({manifest['model_version']}); encoder from {Path(encoder_run).resolve()}"
    extra = {"decoder_only": f"{source}, whose codebook is not the model's"} if decoder_only else {}
    (out / "vq").mkdir(parents=True, exist_ok=True)
    (out / "gpt").mkdir(parents=True, exist_ok=True)
    # weights only: no optimizer / scheduler state, so `attt2m train` can start from them (--init), not resume
    atomic_save({"stage": "vq", "config": vq_ck["config"], "model": vq.state_dict(), "step": vq_ck["step"],
                 "mean": mean, "std": std, "skeleton": vq_ck.get("skeleton"), "imported": source, **extra}, out / "vq" / CKPT)
    gcfg = TrainGPTConfig(model=gpt.cfg, cond_drop=float(manifest["generator"]["cond_drop"]))
    atomic_save({"stage": "gpt", "config": to_dict(gcfg), "model": gpt.state_dict(), "step": 0,
                 "vq": str((out / "vq").resolve()), "mean": mean, "std": std, "imported": source},
                out / "gpt" / CKPT)
    return {"model_version": manifest["model_version"], "out": str(out), "parity_max_abs": parity}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m attt2m.export.from_onnx", description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="public/models", help="exported model folder (manifest.json)")
    ap.add_argument("--encoder", required=True, help="VQ run whose BPST + encoder give the model's codes")
    ap.add_argument("--out", required=True, help="writes OUT/vq/ckpt.pt and OUT/gpt/ckpt.pt")
    ap.add_argument("--decoder-only", action="store_true",
                    help="the encoder run's codebook may differ: checkpoints to generate and decode with, not to train on")
    a = ap.parse_args(argv)
    try:
        print(json.dumps(rebuild(Path(a.models), a.encoder, Path(a.out), a.decoder_only)))
    except (FileNotFoundError, ValueError, RuntimeError) as e:   # RuntimeError: the parity check failed
        print(f"from_onnx: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
