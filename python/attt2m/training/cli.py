"""`attt2m train vq|gpt|residual`: one stage's run.

    attt2m train vq  --data DIR --out RUN/vq  [--preset cpu|paper|tiny] [--set steps=3000 ...] [--no-bpst]
    attt2m train gpt --data DIR --vq RUN/vq --out RUN/gpt [--preset ...] [--no-local] [--no-global]
    attt2m train residual --data DIR --vq RUN/vq --out RUN/residual [--preset cpu|tiny]   (a VQ with residual layers)
    torchrun --nproc_per_node N -m attt2m.cli train ...     (data parallel: gloo on CPU, nccl on GPU)

The loop and its exact resume: attt2m.training.loop; the stages: attt2m.training.vq, .gpt, .residual; a chain
of runs as data: attt2m.training.recipe."""
from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import sys
from pathlib import Path

import torch
import torch.distributed as dist

from attt2m.models.config import (GLAConfig, ResidualConfig, TrainGPTConfig, TrainResidualConfig, TrainVQConfig,
                                  VQConfig, from_dict, preset)
from attt2m.training.checkpoint import CKPT, open_checkpoint, read_checkpoint
from attt2m.training.loop import total_steps


def parse_value(old, text: str):
    if isinstance(old, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected a boolean, got {text!r}")
    if isinstance(old, tuple):
        return tuple(float(t) for t in text.split(","))
    return type(old)(text)


def apply_overrides(cfg, sets: list[str]):
    """`--set key=value` on the training config or (`model.key` or a unique model field) its model."""
    for s in sets:
        if "=" not in s:
            raise ValueError(f"--set {s!r}: expected key=value")
        key, val = s.split("=", 1)
        key = key.removeprefix("model.")
        target = cfg if key in {f.name for f in dataclasses.fields(cfg)} and key != "model" else cfg.model
        if key not in {f.name for f in dataclasses.fields(target)}:
            raise ValueError(f"--set {key}: no such field in {type(cfg).__name__} or {type(cfg.model).__name__}")
        setattr(target, key, parse_value(getattr(target, key), val))
    return cfg



def make_trainer(stage: str, cfg, args):
    """The Trainer of `stage` ("vq" | "gpt" | "residual") for a config and `attt2m train`'s arguments."""
    if stage == "vq":
        from attt2m.training.vq import VQTrainer

        return VQTrainer(cfg, args)
    if stage == "gpt":
        from attt2m.training.gpt import GPTTrainer

        return GPTTrainer(cfg, args)
    if stage == "residual":
        from attt2m.training.residual import ResidualTrainer

        return ResidualTrainer(cfg, args)
    raise ValueError(f"stage {stage!r}: expected vq, gpt or residual")


def build_parser():
    ap = argparse.ArgumentParser(prog="attt2m train", description="train the VQ-VAE (vq), the GLA generator (gpt) "
                                 "or the residual codes' generator (residual)")
    ap.add_argument("stage", choices=["vq", "gpt", "residual"])
    ap.add_argument("--data", required=True, help="dataset folder in the HumanML3D layout")
    ap.add_argument("--out", required=True, help="run folder (resumed when it holds ckpt.pt)")
    ap.add_argument("--vq", help="gpt, residual: the VQ run folder or its ckpt.pt")
    ap.add_argument("--init", help="start a new run (step 0, fresh optimiser and lr schedule) from this run's "
                    "weights and model config (--set on top; e.g. a VQ decoder that reads the caption: FiLM layers "
                    "start at zero; a generator trained longer: pass another --set seed for other batches)")
    ap.add_argument("--preset", default="cpu", help="cpu (default, the shipped model) | paper | tiny")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config field, e.g. --set steps=3000 --set d_model=128")
    ap.add_argument("--no-bpst", action="store_true", help="vq: plain temporal conv encoder (w/o BPST, AS4)")
    ap.add_argument("--no-local", action="store_true", help="gpt: drop Trans_local (w/o LA)")
    ap.add_argument("--no-global", action="store_true", help="gpt: drop the sentence token from Trans_global (w/o GA)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.stage in ("gpt", "residual") and not a.vq:
        raise SystemExit(f"attt2m train {a.stage}: --vq RUN/vq is required (the frozen VQ-VAE that tokenises motions)")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() and a.device != "cpu" else "gloo")
    trainer = None
    try:
        ck_path = Path(a.out) / CKPT
        cls, model_cls = {"vq": (TrainVQConfig, VQConfig), "gpt": (TrainGPTConfig, GLAConfig),
                          "residual": (TrainResidualConfig, ResidualConfig)}[a.stage]
        own = read_checkpoint(ck_path) if ck_path.exists() else None
        if own is not None:                                # resume: the run's own config (+ --set steps=...)
            cfg = from_dict(cls, own["config"])
            a.init = None                                  # the run's own checkpoint wins
        else:
            cfg = preset(a.stage, a.preset)
            if a.init:                                     # the model the weights belong to
                cfg.model = from_dict(model_cls, open_checkpoint(a.init, a.stage)[1]["config"]["model"])
        apply_overrides(cfg, a.set)
        if getattr(cfg, "init_global_layers", "") and not a.init and not ck_path.exists():
            raise ValueError(f"init_global_layers {cfg.init_global_layers!r}: only with --init (the run whose blocks to take)")
        if own is not None and int(own["step"]) >= total_steps(cfg):
            # finished (a restored stage of a recipe): nothing to train, so no data or codes to prepare
            print(f"[train] {ck_path}: finished at step {int(own['step'])} of {total_steps(cfg)}, nothing to train",
                  file=sys.stderr)
            return 0
        if a.no_bpst:
            cfg.model.bpst = False
        if a.no_local:
            cfg.model.local_attention = False
        if a.no_global:
            cfg.model.global_attention = False
        trainer = make_trainer(a.stage, cfg, a)
        return trainer.run()
    finally:
        if dist.is_initialized():
            # the trainer's DDP wrappers (their reducers hold the group's pending work) go first, while
            # the group and the interpreter are alive; then the group
            trainer = None
            gc.collect()
            dist.destroy_process_group()



if __name__ == "__main__":
    sys.exit(main())
