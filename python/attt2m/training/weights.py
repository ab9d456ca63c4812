"""Weights kept in the repository, so a training chain longer than one session goes on from them on
any machine: `pack` keeps a run's weights (fp16 for every float tensor of rank >= 2, the rest as
they are) with what the next stage needs (config, step, mean / std, skeleton), and none of its
optimizer, scheduler or RNG state; `restore` writes them back as a run folder.

    attt2m weights pack RUN FILE [--like OTHER]    # e.g. runs/shipped/vq weights/shipped/vq.pt
    attt2m weights restore FILE RUN [--missing-ok]

`--like OTHER` (a packed file in the same folder) leaves out every tensor that OTHER holds under
the same name with the same values (a stage that trained only part of its model from another, e.g.
a decoder on a frozen encoder) and names OTHER and its sha256 in FILE; `restore` takes those tensors
from OTHER, and refuses when OTHER has changed since.

A restored run is a run like any other for `--vq`, `--init`, evaluation and export. `attt2m train`
on it trains nothing when its steps are done, and otherwise goes on from its step with a fresh
optimizer state (the one thing a packed run does not keep). Weights that were already fp16-rounded
(`attt2m.export.round_fp16`, as the shipped model's are) come back bit for bit."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from attt2m.training.checkpoint import CKPT, atomic_save, read_checkpoint

KEEP = ("stage", "config", "step", "mean", "std", "skeleton", "vq", "weights", "decoder_only")
FORMAT = "attt2m packed weights 1"


def _half(t: torch.Tensor) -> torch.Tensor:
    return t.half() if t.is_floating_point() and t.dim() >= 2 else t


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def pack(run, out, like=None) -> dict:
    """RUN (folder or ckpt.pt) -> FILE [sharing OTHER's equal tensors]; returns {tensors, halved,
    exact, bytes, shared}."""
    p = Path(run)
    p = p / CKPT if p.is_dir() else p
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no checkpoint to pack (train the run first)")
    ck = read_checkpoint(p)
    if "model" not in ck or "stage" not in ck:
        raise ValueError(f"{p}: not an attt2m training checkpoint")
    model = {k: _half(v) for k, v in ck["model"].items()}
    exact = all(torch.equal(model[k].to(v.dtype), v) for k, v in ck["model"].items())
    out = Path(out)
    shared: dict = {}
    if like is not None:
        other = Path(like)
        if other.parent.resolve() != out.parent.resolve():
            raise ValueError(f"--like {other}: it must be in the folder of {out} (restore finds it there)")
        theirs = read_checkpoint(other)
        if theirs.get("format") != FORMAT or "like" in theirs:
            raise ValueError(f"--like {other}: not packed weights that stand alone")
        names = [k for k, v in model.items() if k in theirs["model"] and theirs["model"][k].dtype == v.dtype
                 and theirs["model"][k].shape == v.shape and torch.equal(theirs["model"][k], v)]
        shared = {"file": other.name, "sha256": _sha256(other), "tensors": names}
        model = {k: v for k, v in model.items() if k not in set(names)}
    packed = {"format": FORMAT, **{k: ck[k] for k in KEEP if k in ck}, "model": model, "fp16_exact": exact,
              **({"like": shared} if shared else {})}
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_save(packed, out)
    kept = list(model.values())
    return {"tensors": len(kept) + len(shared.get("tensors", [])), "halved": sum(v.dtype == torch.float16 for v in kept),
            "exact": exact, "bytes": out.stat().st_size, "shared": len(shared.get("tensors", []))}


def restore(file, run) -> Path:
    """FILE -> RUN/ckpt.pt (fp32 weights, no optimizer state). Refuses to overwrite a run."""
    f = Path(file)
    if not f.is_file():
        raise FileNotFoundError(f"{f}: no packed weights")
    ck = read_checkpoint(f)
    if ck.get("format") != FORMAT:
        raise ValueError(f"{f}: not packed weights (format {ck.get('format')!r}; pack a run with `attt2m weights pack`)")
    out = Path(run) / CKPT
    if out.exists():
        raise ValueError(f"{out} exists: restore into a new run folder")
    model = dict(ck["model"])
    if "like" in ck:                                   # the tensors it shares with another packed file
        like = ck["like"]
        other = f.parent / like["file"]
        if not other.is_file():
            raise FileNotFoundError(f"{f}: its shared tensors are in {other}, which is missing")
        if _sha256(other) != like["sha256"]:
            raise ValueError(f"{f}: {other} has changed since it was packed against it (sha256 differs); "
                             "pack the run again")
        theirs = read_checkpoint(other)["model"]
        model.update({k: theirs[k] for k in like["tensors"]})
    out.parent.mkdir(parents=True, exist_ok=True)
    model = {k: v.float() if v.dtype == torch.float16 else v for k, v in model.items()}
    state = {k: ck[k] for k in KEEP if k in ck}
    atomic_save({**state, "model": model, "restored_from": str(f)}, out)
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="attt2m weights", description="keep a run's weights in the repository, and back")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pack", help="RUN -> FILE: weights (fp16) and config, no optimizer state")
    p.add_argument("run")
    p.add_argument("file")
    p.add_argument("--like", metavar="OTHER", help="a packed file in FILE's folder: leave out the tensors it "
                   "holds with the same names and values (restore takes them from it)")
    r = sub.add_parser("restore", help="FILE -> RUN/ckpt.pt")
    r.add_argument("file")
    r.add_argument("run")
    r.add_argument("--missing-ok", action="store_true", help="no FILE: say so and do nothing (a chain's first session)")
    a = ap.parse_args(argv)
    if a.cmd == "pack":
        s = pack(a.run, a.file, a.like)
        also = f", {s['shared']} in {a.like}" if a.like else ""
        print(f"{a.run} -> {a.file}: {s['tensors']} tensors ({s['halved']} in fp16, "
              f"{'exact' if s['exact'] else 'rounded'}{also}), {s['bytes'] / 1e6:.1f} MB")
        return 0
    if a.missing_ok and not Path(a.file).exists():
        print(f"{a.file}: no packed weights yet; nothing restored", file=sys.stderr)
        return 0
    if a.missing_ok and (Path(a.run) / CKPT).exists():
        print(f"{a.run} exists; not restored again", file=sys.stderr)
        return 0
    print(f"{a.file} -> {restore(a.file, a.run)}")
    return 0
