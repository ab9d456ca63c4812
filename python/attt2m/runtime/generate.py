"""`attt2m generate PROMPT --seed S --out motion.npy motion.json motion.bvh`

Backends (same three calls: `text(prompt)`, `sample(text, seed, ...)`, `decode(codes)`):
- torch: `--checkpoint RUN` (RUN/vq/ckpt.pt + RUN/gpt/ckpt.pt, and RUN/residual/ckpt.pt when it
  is there), or `--gpt GPT_RUN` (its checkpoint names the VQ run it was trained on) with an optional
  `--vq VQ_RUN` and `--residual RESIDUAL_RUN` (the residual generator of that VQ-VAE's layers);
- onnx (default when no checkpoint is given): `attt2m.runtime.onnx_backend.OnnxBackend` over the shipped
  files in public/models (or `--models DIR`), no torch imported.

Outputs, chosen by extension (several `--out` files at once):
- .npy: joints (T, J, 3) float32, metres, y up, frame 0 facing +z (HumanML3D `new_joints`);
- .json: {text, seed, fps, tokens, joints (T x J x 3), frames, skeleton, backend, sampling}, sampling =
  {temperature, top_k, min_codes, guidance}: every setting it sampled with (temperature is the
  variety, `--variety`), enough to sample it again; with a residual generator (the onnx backend on
  a manifest with `residual`, the torch backend with a residual run) also `residual_codes`
  (M x (1 + R), column 0 = tokens), which the joints are decoded from;
- .bvh: the rigid skeleton's rotations, the rig's offsets (attt2m.motion.bvh); re-read, it gives the
  joints back.
A timeline (`PROMPT [--seconds S] --then TEXT [--seconds S] ...`, up to 8 segments of 0.4-9.8 s):
each segment continues the codes of the motion before it (attt2m.models.sample.sample_timeline) and
is decoded after that motion's last codes (`decode_timeline`); the outputs hold the whole motion and
the JSON adds `segments` [{text, seconds, start_frame, end_frame, tokens [, residual_codes]}]
(docs/contract.md "Timeline"; a residual generator draws each segment's layers over its own codes).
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
from attt2m.models.residual_sample import residual_settings
from attt2m.data.vocabulary import note


@dataclass
class Text:
    ids: list[int]
    pieces: list[str]
    words: np.ndarray          # (N, 384) f32
    sentence: np.ndarray       # (384,) f32


class TorchBackend:
    """Trained checkpoints through PyTorch (TorchStepper: KV-cache steps of GLATransformer.step; the
    residual generator's passes with `ResidualTransformer.sample`, the seeded draws of OnnxBackend)."""

    def __init__(self, gpt: str | Path, vq: str | Path | None = None, device: str = "cpu",
                 residual: str | Path | None = None):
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
        self.residual, self.residual_sampling = None, None
        if residual is not None:
            from attt2m.models.residual_sample import default_residual_sampling
            from attt2m.training.checkpoint import check_residual, load_residual

            self.residual, rmeta = load_residual(residual, device)
            check_residual(self.residual, str(residual), self.vq, str(vq), self.gpt.cfg.max_codes)
            if self.residual.cfg.residual_layers < self.vq.cfg.residual_layers:   # it writes the first n layers
                self.vq = self.vq.first_layers(self.residual.cfg.residual_layers)
            self.residual_cond_drop = float(rmeta["config"].get("cond_drop", 0.0))
            self.residual_sampling = default_residual_sampling(self.residual.cfg.residual_codebook_size)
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

    @property
    def max_codes(self) -> int:
        return int(self.gpt.cfg.max_codes)

    @property
    def end_id(self) -> int:
        return int(self.gpt.cfg.end_id)

    @property
    def frames_per_code(self) -> int:
        return int(self.vq.frames_per_code)

    def sample(self, text: Text, seed: int, temperature=None, top_k=None, min_codes=None, guidance=None,
               prefix: list[int] | None = None, max_codes: int | None = None):
        """As OnnxBackend.sample: `prefix` codes prefilled, at most `max_codes` new codes."""
        from attt2m.models.gla import TorchStepper

        s = settings(self.sampling, temperature, top_k, min_codes, guidance)
        check_guidance(s["guidance"], self.cond_drop, "this generator")
        step = TorchStepper(self.gpt, text.words, text.sentence, kv_cache=True, guided=s["guidance"] != 1)
        room = self.max_codes - len(prefix or [])
        codes = sample_tokens(step, seed=seed, end_id=self.gpt.cfg.end_id,
                              max_codes=room if max_codes is None else min(int(max_codes), room), prefix=prefix,
                              prefill=step.prefill, **s)
        return codes, np.stack(step.attention)

    def residual_codes(self, text: Text, codes: list[int], seed: int, temperature: float | None = None,
                       top_k: int | None = None, guidance: float | None = None) -> np.ndarray | None:
        """As OnnxBackend.residual_codes: every layer's codes (M, 1 + R) int64, or None without a
        residual generator or without codes."""
        if self.residual is None or not codes:
            return None
        torch = self._torch
        s = residual_settings(self.residual_sampling, temperature, top_k, guidance)
        check_guidance(s["guidance"], self.residual_cond_drop, "the residual generator")
        words = torch.as_tensor(np.asarray(text.words, np.float32))[None]             # (1, N, 384)
        got = self.residual.sample([list(codes)], torch.as_tensor(np.asarray(text.sentence, np.float32))[None],
                                   words, torch.ones(words.shape[:2]), [seed], **s)
        return got[0].numpy().astype(np.int64)

    def decode(self, codes, sentence: np.ndarray | None = None) -> np.ndarray:
        """codes (M,) base codes, or (M, L) every layer's (L in 1..1 + R) [+ the prompt's sentence
        feature (S,), for a decoder that reads it] -> de-normalised features (4M, D)."""
        c = np.asarray(codes, np.int64)
        if c.size == 0:
            return np.zeros((0, len(self.mean)), np.float32)
        torch = self._torch
        s = None if sentence is None or not self.vq.reads_sentence else torch.as_tensor(np.asarray(sentence, np.float32))[None]
        with torch.no_grad():
            x = self.vq.decode(torch.from_numpy(c)[None], s)[0].numpy()
        return (x * self.std + self.mean).astype(np.float32)


def make_backend(args):
    if args.checkpoint or args.gpt:
        gpt = args.gpt or Path(args.checkpoint) / "gpt"
        vq = args.vq or (Path(args.checkpoint) / "vq" if args.checkpoint else None)
        residual = args.residual
        if residual is None and args.checkpoint and (Path(args.checkpoint) / "residual" / "ckpt.pt").is_file():
            residual = Path(args.checkpoint) / "residual"
        return TorchBackend(gpt, vq, residual=residual)
    if args.residual:
        raise ValueError("--residual is a torch run: give it with --checkpoint or --gpt (an exported model "
                         "has its residual generator in its manifest)")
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
    layers = backend.residual_codes(text, codes, seed)                     # None without a residual generator
    features = backend.decode(codes if layers is None else layers, text.sentence)   # a residual model: every layer
    joints = motion_joints(features, skel)                                       # (T, J, 3)
    result = {"text": prompt, "seed": int(seed), "fps": float(skel.fps), "tokens": [int(c) for c in codes],
              **({} if layers is None else {"residual_codes": layers.tolist()}),  # (M, 1 + R), column 0 = tokens
              "frames": int(len(joints)), "skeleton": skel.name, "backend": getattr(backend, "name", "?"),
              "sampling": settings(backend.sampling, **sampling),                 # what it sampled with
              "joints": np.round(joints.astype(np.float64), 5).tolist()}
    write_outputs(result, joints, skel, outs)
    result["attention"] = attention
    return result


# ---------------------------------------------------------------- a timeline of prompts (--then)
DECODE_CONTEXT = 12        # codes of the motion so far that a segment's decode reads before its own
REPLACE_FRAMES = 16        # frames before a boundary that the next segment's decode replaces
BLEND_FRAMES = 8           # frames before those where the motion so far fades into it


@dataclass
class Segment:
    text: str
    seconds: float | None = None     # None: the model decides


def check_timeline(segments: list[Segment]) -> None:
    """Every problem of a timeline at once, each naming its segment (1-based, with its prompt), as
    one ValueError; nothing is sampled before the whole timeline is valid."""
    from attt2m.models.sample import MAX_SEGMENTS, MAX_SECONDS, MIN_SECONDS

    def name(k: int, seg: Segment) -> str:
        what = "the prompt" if k == 0 else f"--then #{k}"
        return f"segment {k + 1} ({what}{f' {seg.text.strip()!r}' if seg.text.strip() else ''})"

    bad = []
    if not segments:
        bad.append("a timeline needs at least one segment")
    if len(segments) > MAX_SEGMENTS:
        bad.append(f"{len(segments)} segments: a timeline holds at most {MAX_SEGMENTS} (about 60 s); "
                   f"remove {len(segments) - MAX_SEGMENTS} from segment {MAX_SEGMENTS + 1} ({segments[MAX_SEGMENTS].text.strip()!r}) on")
    for k, seg in enumerate(segments):
        if not seg.text.strip():
            bad.append(f"{name(k, seg)} is empty: type what the figure does")
        if seg.seconds is not None and not (math.isfinite(seg.seconds) and MIN_SECONDS <= seg.seconds <= MAX_SECONDS):
            bad.append(f"{name(k, seg)}: length {seg.seconds:g} s is outside {MIN_SECONDS:g}-{MAX_SECONDS:g} s")
    if bad:
        raise ValueError("timeline: " + "; ".join(bad))


def decode_timeline(decode, codes: list[list[int]], sentences: list, context: int = DECODE_CONTEXT,
                    replace: int = REPLACE_FRAMES, blend: int = BLEND_FRAMES) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The whole motion's features from its segments' codes (docs/contract.md "Timeline").
    Segment 1 is decoded alone. Segment k >= 2 is decoded after the last C = min(context, codes so
    far) codes of the motion before it, with its own caption's sentence feature (a decoder that reads
    the caption reads one sentence per call): x = decode(context codes + its codes), F = 4 C frames
    of context. With T frames so far, r = min(replace, F), w = min(blend, F - r): frames T-r..T-1
    become x[F-r..F-1] (the previous decode ended there without seeing what follows); frames
    T-r-w+j, j = 0..w-1, become (1 - a_j) old + a_j x[F-r-w+j], a_j = (j + 1) / (w + 1) (float64,
    rounded to float32); then x[F:] is appended. `decode(codes, sentence) -> (4 M, D)`; a segment's
    codes are (n,) base codes or (n, 1 + R) rows of every layer (a residual generator's), and the
    context is then the rows before it.
    -> features (T, D) float32, and each segment's frames [start, end) (they tile T = 4 x all codes)."""
    out, stream, bounds = None, [], []
    for k, (c, sentence) in enumerate(zip(codes, sentences)):
        c = np.asarray(c, np.int64).tolist()                  # (n,) base codes or (n, L) every layer's
        C = min(int(context), len(stream))
        x = np.asarray(decode(stream[len(stream) - C:] + c, sentence), np.float32)
        F = len(x) // (C + len(c)) * C                    # the context's frames
        if out is None:
            out = x[F:].copy()
        else:
            T = len(out)
            r = min(int(replace), F)
            w = min(int(blend), F - r)
            if r:
                out[T - r:] = x[F - r:F]
            if w:
                a = (np.arange(w, dtype=np.float64) + 1) / (w + 1)
                out[T - r - w:T - r] = ((1 - a)[:, None] * out[T - r - w:T - r].astype(np.float64)
                                        + a[:, None] * x[F - r - w:F - r].astype(np.float64)).astype(np.float32)
            out = np.concatenate([out, x[F:]])
        bounds.append((len(out) - (len(x) - F), len(out)))
        stream += c
    return out, bounds


def sample_timeline(backend, segments: list[Segment], seed: int, temperature=None, top_k=None, min_codes=None,
                    guidance=None) -> dict:
    """A checked timeline (check_timeline) through a backend: each segment's text, codes (new codes
    only), prefix length, attention; the whole motion's features and each segment's frames."""
    from attt2m.models.sample import sample_timeline as codes_of, seconds_to_codes, segment_seed

    check_timeline(segments)
    skel = backend_skeleton(backend)
    fpc = backend.frames_per_code
    texts = []
    for k, seg in enumerate(segments):
        try:
            texts.append(backend.text(seg.text))
        except ValueError as e:
            raise ValueError(f"segment {k + 1} ({seg.text.strip()!r}): {e}") from None
    s = settings(backend.sampling, temperature, top_k, min_codes, guidance)
    lengths = [None if seg.seconds is None else seconds_to_codes(seg.seconds, skel.fps, fpc, backend.max_codes)
               for seg in segments]
    attention: dict = {}

    def one(k, prefix, lo, hi, sd):
        codes, att = backend.sample(texts[k], sd, temperature=s["temperature"], top_k=s["top_k"], min_codes=lo,
                                    guidance=s["guidance"], prefix=prefix, max_codes=hi)
        if not codes:
            raise ValueError(f"segment {k + 1} ({segments[k].text.strip()!r}): the model ended at once; use --min-codes > 0")
        attention[k] = att[len(prefix):]                   # row 0: the step whose logits gave code 0
        return codes

    plan = codes_of(one, lengths, seed=seed, end_id=backend.end_id,
                    max_codes=backend.max_codes, min_codes=s["min_codes"])
    for k, p in enumerate(plan):                              # every layer: each segment's own passes, its seed
        layers = backend.residual_codes(texts[k], p["codes"], segment_seed(seed, k))
        if layers is not None:
            p["residual_codes"] = layers                      # (n_k, 1 + R), column 0 = its codes
    features, bounds = decode_timeline(backend.decode, [p.get("residual_codes", p["codes"]) for p in plan],
                                       [t.sentence for t in texts])
    return {"texts": texts, "plan": plan, "features": features, "bounds": bounds, "sampling": s,
            "attention": [attention[k] for k in range(len(segments))]}


def run_timeline(backend, segments: list[Segment], seed: int, outs: list[str], **sampling) -> dict:
    """`run` for a timeline: the whole motion's JSON fields (text = the first segment's prompt,
    tokens = every segment's codes in order) and `segments` [{text, seconds, start_frame, end_frame,
    tokens}]; the .npy / .bvh of the whole motion."""
    from attt2m.motion.features import motion_joints

    skel = backend_skeleton(backend)
    r = sample_timeline(backend, segments, seed, **sampling)
    joints = motion_joints(r["features"], skel)
    layered = lambda p: {} if "residual_codes" not in p else {"residual_codes": p["residual_codes"].tolist()}
    segs = [{"text": seg.text, "seconds": seg.seconds, "start_frame": int(a), "end_frame": int(b),
             "tokens": [int(c) for c in p["codes"]], **layered(p)} for seg, p, (a, b) in zip(segments, r["plan"], r["bounds"])]
    result = {"text": segments[0].text, "seed": int(seed), "fps": float(skel.fps),
              "tokens": [c for sg in segs for c in sg["tokens"]],
              **({} if "residual_codes" not in segs[0] else {"residual_codes": [row for sg in segs for row in sg["residual_codes"]]}),
              "frames": int(len(joints)), "skeleton": skel.name,
              "backend": getattr(backend, "name", "?"), "sampling": r["sampling"], "segments": segs,
              "joints": np.round(joints.astype(np.float64), 5).tolist()}
    write_outputs(result, joints, skel, outs)
    result["attention"] = r["attention"]
    return result


def write_outputs(result: dict, joints: np.ndarray, skel, outs: list[str]) -> None:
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


class _Then(argparse.Action):
    """--then TEXT: one more segment of the timeline."""

    def __call__(self, parser, ns, value, option_string=None):
        ns.timeline = [*(ns.timeline or []), [value, None]]


class _Seconds(argparse.Action):
    """--seconds S: the length of the segment given last (the prompt when no --then came before)."""

    def __call__(self, parser, ns, value, option_string=None):
        ns.timeline = list(ns.timeline or [])
        k = len(ns.timeline)                          # 0: the prompt; k: --then #k
        ns.lengths = dict(ns.lengths or {})
        if k in ns.lengths:
            parser.error(f"--seconds given twice for segment {k + 1} "
                         f"({'the prompt' if k == 0 else repr(ns.timeline[k - 1][0])})")
        ns.lengths[k] = value


def seconds(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a length in seconds (e.g. 2.0)") from None
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="attt2m generate", description="generate a motion from a prompt, or a "
                                 "timeline of prompts (--then), each segment continuing the motion before it")
    ap.add_argument("prompt")
    ap.add_argument("--then", action=_Then, dest="timeline", metavar="TEXT", default=None,
                    help="one more segment after the ones before (up to 8 segments in all)")
    ap.add_argument("--seconds", action=_Seconds, dest="lengths", type=seconds, metavar="S", default=None,
                    help="the length of the segment given just before it (the prompt, or the last --then), "
                         "0.4-9.8 s; default: the model decides")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", nargs="+", required=True, help="motion.npy motion.json motion.bvh (any of them)")
    ap.add_argument("--checkpoint", help="run folder with vq/ckpt.pt and gpt/ckpt.pt (torch backend)")
    ap.add_argument("--gpt", help="GPT run folder or ckpt.pt (torch backend)")
    ap.add_argument("--vq", help="VQ run folder or ckpt.pt (default: the one the GPT was trained on)")
    ap.add_argument("--residual", help="residual generator run folder or ckpt.pt (torch backend; default: "
                    "RUN/residual of --checkpoint when it is there)")
    ap.add_argument("--models", help="ONNX model folder with manifest.json (default public/models)")
    ap.add_argument("--variety", dest="temperature", type=variety, metavar="T",
                    help="variety: the sampling temperature, > 0 (lower: closer to the most likely motion, higher: "
                         "more varied; default: the model's, the manifest's sampling.temperature)")
    ap.add_argument("--temperature", dest="temperature", type=variety, help=argparse.SUPPRESS)   # the same setting
    ap.add_argument("--top-k", type=int)
    ap.add_argument("--min-codes", type=int)
    ap.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the model's; 1 = none)")
    a = ap.parse_args(argv)
    for out in a.out:                                     # before any work
        if Path(out).suffix not in (".npy", ".json", ".bvh"):
            raise ValueError(f"--out {out}: unknown extension {Path(out).suffix!r} (use .npy, .json or .bvh)")
    lengths = a.lengths or {}
    timeline = None
    if a.timeline or lengths:                             # a timeline: the prompt, then each --then
        timeline = [Segment(a.prompt, lengths.get(0))] + [Segment(t, lengths.get(k)) for k, (t, _) in
                                                         enumerate(a.timeline or [], 1)]
        check_timeline(timeline)                          # every bad segment named, before the model loads
    backend = make_backend(a)
    vocabulary = (getattr(backend, "manifest", None) or {}).get("text", {}).get("vocabulary")
    for k, prompt in enumerate([sg.text for sg in timeline] if timeline else [a.prompt]):
        said = vocabulary and note(prompt, vocabulary)    # an exported model knows its training words
        if said:
            print(f"attt2m generate: note: {f'segment {k + 1}: ' if timeline else ''}{said}", file=sys.stderr)
    sampling = dict(temperature=a.temperature, top_k=a.top_k, min_codes=a.min_codes, guidance=a.guidance)
    if timeline:
        r = run_timeline(backend, timeline, a.seed, a.out, **sampling)
    else:
        r = run(backend, a.prompt, a.seed, a.out, **sampling)
    print(json.dumps({"text": r["text"], "seed": r["seed"], "codes": len(r["tokens"]), "frames": r["frames"],
                      "backend": r["backend"], **({"segments": len(r["segments"])} if timeline else {}),
                      "out": a.out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
