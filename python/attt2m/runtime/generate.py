"""`attt2m generate PROMPT --seed S --out motion.npy motion.json motion.bvh`

Backends (same three calls: `text(prompt)`, `sample(text, seed, ...)`, `decode(codes)`):
- torch: `--checkpoint RUN` (RUN/vq/ckpt.pt + RUN/gpt/ckpt.pt), or `--gpt GPT_RUN` (its checkpoint
  names the VQ run it was trained on) with an optional `--vq VQ_RUN`;
- onnx (default when no checkpoint is given): `attt2m.runtime.onnx_backend.OnnxBackend` over the shipped
  files in public/models (or `--models DIR`), no torch imported.

Outputs, chosen by extension (several `--out` files at once):
- .npy: joints (T, J, 3) float32, metres, y up, frame 0 facing +z (HumanML3D `new_joints`);
- .json: {text, seed, fps, tokens, joints (T x J x 3), frames, skeleton, backend, sampling}, sampling =
  {temperature, top_k, min_codes, guidance}: every setting it sampled with (temperature is the
  variety, `--variety`), enough to sample it again;
- .bvh: the rigid skeleton's rotations, the rig's offsets (attt2m.motion.bvh); re-read, it gives the
  joints back.
Joints are attt2m.motion.features.motion_joints of the de-normalised decoded features (the rigid
skeleton, grounded, feet locked where the contact channels say they are down).
Torch imports stay inside the torch backend.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attt2m.models.sample import DEFAULT_SAMPLING, check_guidance, default_guidance, sample_tokens, settings
from attt2m.data.vocabulary import note


@dataclass
class Text:
    ids: list[int]
    pieces: list[str]
    words: np.ndarray          # (N, 384) f32
    sentence: np.ndarray       # (384,) f32


class TorchBackend:
    """Trained checkpoints through PyTorch (TorchStepper: KV-cache steps of GLATransformer.step)."""

    def __init__(self, gpt: str | Path, vq: str | Path | None = None, device: str = "cpu"):
        import torch

        from attt2m.motion.skeleton import get_skeleton
        from attt2m.data.text import TextEncoder
        from attt2m.training.checkpoint import load_gpt, load_vq

        self.gpt, gmeta = load_gpt(gpt, device)
        vq = vq or gmeta.get("vq")
        if vq is None:
            raise ValueError(f"{gpt}: the GPT checkpoint names no VQ run; pass --vq")
        self.vq, vmeta = load_vq(vq, device)
        K = self.gpt.cfg.codebook_size
        if vmeta["config"]["model"]["codebook_size"] != K:
            raise ValueError(f"codebook mismatch: GPT {gpt} has K={K}, VQ {vq} has "
                             f"{vmeta['config']['model']['codebook_size']}")
        self.mean, self.std = vmeta["mean"], vmeta["std"]
        self.skel = get_skeleton(vmeta["config"]["model"]["skeleton"])
        self.encoder = TextEncoder(int8=True)      # the shipped text encoder's weights: same features, same tokens
        self.cond_drop = float(gmeta["config"].get("cond_drop", 0.0))
        self.sampling = {**DEFAULT_SAMPLING, "guidance": default_guidance(self.cond_drop)}
        self.name = "torch"
        self._torch = torch

    def text(self, prompt: str) -> Text:
        enc = self.encoder.tokenizer.encode(prompt)
        words, sentence = self.encoder.encode([prompt])
        return Text(ids=list(enc.ids), pieces=list(enc.tokens[1:-1]), words=words[0], sentence=sentence[0])

    def sample(self, text: Text, seed: int, temperature=None, top_k=None, min_codes=None, guidance=None):
        from attt2m.models.gla import TorchStepper

        s = settings(self.sampling, temperature, top_k, min_codes, guidance)
        check_guidance(s["guidance"], self.cond_drop, "this generator")
        step = TorchStepper(self.gpt, text.words, text.sentence, kv_cache=True, guided=s["guidance"] != 1)
        codes = sample_tokens(step, seed=seed, end_id=self.gpt.cfg.end_id, max_codes=self.gpt.cfg.max_codes, **s)
        return codes, np.stack(step.attention)

    def decode(self, codes: list[int], sentence: np.ndarray | None = None) -> np.ndarray:
        """codes (M,) [+ the prompt's sentence feature (S,), for a decoder that reads it] ->
        de-normalised features (4M, D)."""
        if not codes:
            return np.zeros((0, len(self.mean)), np.float32)
        torch = self._torch
        s = None if sentence is None or not self.vq.reads_sentence else torch.as_tensor(np.asarray(sentence, np.float32))[None]
        with torch.no_grad():
            x = self.vq.decode(torch.tensor([codes], dtype=torch.long), s)[0].numpy()
        return (x * self.std + self.mean).astype(np.float32)


def make_backend(args):
    if args.checkpoint or args.gpt:
        gpt = args.gpt or Path(args.checkpoint) / "gpt"
        vq = args.vq or (Path(args.checkpoint) / "vq" if args.checkpoint else None)
        return TorchBackend(gpt, vq)
    from attt2m.runtime.onnx_backend import OnnxBackend

    b = OnnxBackend(args.models)
    b.name = "onnx"
    return b


def backend_skeleton(backend):
    from attt2m.motion.skeleton import get_skeleton

    if hasattr(backend, "skel"):
        return backend.skel
    return get_skeleton(backend.manifest["skeleton"]["name"])


def run(backend, prompt: str, seed: int, outs: list[str], **sampling) -> dict:
    from attt2m.motion.features import motion_joints

    skel = backend_skeleton(backend)
    text = backend.text(prompt)
    codes, attention = backend.sample(text, seed, **sampling)
    if not codes:
        raise ValueError(f"generate: the model ended at once for {prompt!r} (seed {seed}); use --min-codes > 0")
    features = backend.decode(codes, text.sentence)
    joints = motion_joints(features, skel)                                       # (T, J, 3)
    result = {"text": prompt, "seed": int(seed), "fps": float(skel.fps), "tokens": [int(c) for c in codes],
              "frames": int(len(joints)), "skeleton": skel.name, "backend": getattr(backend, "name", "?"),
              "sampling": settings(backend.sampling, **sampling),                 # what it sampled with
              "joints": np.round(joints.astype(np.float64), 5).tolist()}
    for out in outs:
        p = Path(out)
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".npy":
            np.save(p, joints.astype(np.float32))
        elif p.suffix == ".json":
            p.write_text(json.dumps(result))
        elif p.suffix == ".bvh":
            from attt2m.motion.bvh import write_bvh

            write_bvh(p, joints, skel)
        else:
            raise ValueError(f"--out {out}: unknown extension {p.suffix!r} (use .npy, .json or .bvh)")
    result["attention"] = attention
    return result


def variety(s: str) -> float:
    """`--variety`'s value: the sampling temperature, a finite number > 0."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number: give the sampling temperature, e.g. 0.85 "
                                         "(lower: closer to the most likely motion, higher: more varied)") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{s} is not a sampling temperature: use a number > 0, e.g. 0.85 "
                                         "(the app offers 0.3 to 1.3)")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="attt2m generate", description="generate a motion from a prompt")
    ap.add_argument("prompt")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", nargs="+", required=True, help="motion.npy motion.json motion.bvh (any of them)")
    ap.add_argument("--checkpoint", help="run folder with vq/ckpt.pt and gpt/ckpt.pt (torch backend)")
    ap.add_argument("--gpt", help="GPT run folder or ckpt.pt (torch backend)")
    ap.add_argument("--vq", help="VQ run folder or ckpt.pt (default: the one the GPT was trained on)")
    ap.add_argument("--models", help="ONNX model folder with manifest.json (default public/models)")
    ap.add_argument("--variety", dest="temperature", type=variety, metavar="T",
                    help="variety: the sampling temperature, > 0 (lower: closer to the most likely motion, higher: "
                         "more varied; default: the model's, the manifest's sampling.temperature)")
    ap.add_argument("--temperature", dest="temperature", type=variety, help=argparse.SUPPRESS)   # the same setting
    ap.add_argument("--top-k", type=int)
    ap.add_argument("--min-codes", type=int)
    ap.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the model's; 1 = none)")
    a = ap.parse_args(argv)
    backend = make_backend(a)
    vocabulary = (getattr(backend, "manifest", None) or {}).get("text", {}).get("vocabulary")
    said = vocabulary and note(a.prompt, vocabulary)      # an exported model knows its training words
    if said:
        print(f"attt2m generate: note: {said}", file=sys.stderr)
    r = run(backend, a.prompt, a.seed, a.out, temperature=a.temperature, top_k=a.top_k, min_codes=a.min_codes,
            guidance=a.guidance)
    print(json.dumps({"text": r["text"], "seed": r["seed"], "codes": len(r["tokens"]), "frames": r["frames"],
                      "backend": r["backend"], "out": a.out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
