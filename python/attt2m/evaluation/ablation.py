"""The paper's ablations (Table 3: AS1-AS5; Table 4: VQ-VAE errors with / without BPST) on a
dataset folder (the built-in corpus by default), at one model size and one training budget.

    nohup nice -n 10 .venv/bin/python -m attt2m.evaluation.ablation run --data data/corpus --out runs/ablation \
        --vq-steps 1500 --gpt-steps 2000 > runs/ablation.log 2>&1 &
    .venv/bin/python -m attt2m.evaluation.ablation report --out runs/ablation     # -> docs/results.md + PNGs

Rows (switches of `attt2m train`):
    AS1  no BPST, no GA, no LA  vq_plain + gpt --no-local --no-global  (vanilla VQ-VAE + concat transformer)
    AS2  BPST, GA, no LA        vq_bpst  + gpt --no-local
    AS3  BPST, LA, no GA        vq_bpst  + gpt --no-global
    AS4  no BPST, GA + LA       vq_plain + gpt
    AS5  full                   vq_bpst  + gpt
Two VQ-VAEs are trained (vq_bpst, vq_plain) with the same steps, then five generators with the
same steps; the evaluator is trained once (or reused) and `attt2m evaluate run` scores all rows
on test and test_unseen. Each stage is skipped when its run already holds a finished checkpoint
(`attt2m train` resumes an interrupted one), so the command can be rerun after a crash.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROWS = {  # name: (vq run, gpt switches)
    "AS1": ("vq_plain", ["--no-local", "--no-global"]),
    "AS2": ("vq_bpst", ["--no-local"]),
    "AS3": ("vq_bpst", ["--no-global"]),
    "AS4": ("vq_plain", []),
    "AS5": ("vq_bpst", []),
}
VQ_RUNS = {"vq_bpst": [], "vq_plain": ["--no-bpst"]}


def log(msg: str) -> None:
    print(f"[ablation {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def finished(run: Path, steps: int) -> bool:
    ck = run / "ckpt.pt"
    if not ck.exists():
        return False
    import torch

    return int(torch.load(ck, map_location="cpu", weights_only=False)["step"]) >= steps


def sh(cmd: list[str], logfile: Path) -> None:
    """Run one stage as its own process, its output in RUN/stage.log; a failure stops the runner."""
    logfile.parent.mkdir(parents=True, exist_ok=True)
    log(" ".join(cmd) + f"  > {logfile}")
    with open(logfile, "a") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
    if rc != 0:
        raise SystemExit(f"ablation: stage failed (exit {rc}): {' '.join(cmd)}; see {logfile}")


def vq_errors(vq_run: Path, data: Path, split: str) -> dict:
    """Table 4: mean L1 reconstruction error and commitment error (mean squared distance of the
    encoder output to its code) of a trained VQ-VAE over the whole clips of a split, in
    normalised feature units, frame-weighted."""
    import numpy as np
    import torch

    from attt2m.data.readers import load_dataset
    from attt2m.training.checkpoint import load_vq

    vq, meta = load_vq(vq_run)
    from attt2m.motion.skeleton import get_skeleton

    skel = get_skeleton(meta["config"]["model"]["skeleton"])
    entries = load_dataset(data, split, skel=skel)
    text = None
    if vq.reads_sentence:                           # a caption-reading decoder: the clip's first caption
        from attt2m.data.text import ensure_cache

        text = ensure_cache(data)
    fpc = vq.frames_per_code
    rec = commit = frames = 0.0
    with torch.no_grad():
        for e in entries:
            n = len(e.features) // fpc * fpc
            if n == 0 or (text is not None and not e.captions):
                continue
            x = torch.from_numpy(((e.features[:n] - meta["mean"]) / meta["std"]).astype(np.float32))[None]
            s = None if text is None else torch.from_numpy(text[e.captions[0].text][1])[None]
            x_hat, L = vq(x, sentence=s)
            rec += float((x_hat - x).abs().mean()) * n                 # L1 (the training loss is smooth-L1)
            commit += float(L["commit"]) * n
            frames += n
    if not frames:
        raise ValueError(f"{data}/{split}.txt: no clip to measure the VQ-VAE on")
    return {"rec": rec / frames, "commit": commit / frames, "frames": int(frames), "step": meta["step"]}


def run(a) -> int:
    py = [sys.executable, "-m", "attt2m.cli"]
    data, out = Path(a.data), Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    evaluator = Path(a.evaluator) if a.evaluator else out / "evaluator" / "evaluator.pt"
    common = ["--data", str(data), "--preset", a.preset] + (["--threads", str(a.threads)] if a.threads else [])
    plan = {"data": str(data), "out": str(out), "preset": a.preset, "vq_steps": a.vq_steps,
            "gpt_steps": a.gpt_steps, "budget_note": a.budget_note, "evaluator_run": str(evaluator.parent),
            "rows": {k: {"vq": v, "switches": s} for k, (v, s) in ROWS.items()},
            "runs": {**{k: k for k in VQ_RUNS}, **{k: f"gpt_{k}" for k in ROWS}},
            "evaluation": {"reps": a.reps, "mm_texts": a.mm_texts, "mm_samples": a.mm_samples,
                           "splits": a.splits},
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    (out / "plan.json").write_text(json.dumps(plan, indent=1))

    for name, switches in VQ_RUNS.items():
        run_dir = out / name
        if finished(run_dir, a.vq_steps):
            log(f"{name}: done, skipped")
            continue
        sh(py + ["train", "vq", *common, "--out", str(run_dir), "--set", f"steps={a.vq_steps}", *switches],
           run_dir / "stage.log")

    t4 = {"split": a.table4_split, "rows": {}, "definition":
          "Recon. error: mean L1 between the normalised features and their reconstruction; commit error: "
          "mean squared distance between the encoder output and its code (both over the whole clips of the "
          "split, frame-weighted). The paper's Table 4 compares its VQ-VAE with T2M-GPT's on HumanML3D; ours "
          "compares the same VQ-VAE with and without the BPST spatial stage on the corpus."}
    for label, name in (("w/o BPST", "vq_plain"), ("w/ BPST", "vq_bpst")):
        t4["rows"][label] = vq_errors(out / name, data, a.table4_split)
        log(f"table 4 {label}: {t4['rows'][label]}")
    (out / "table4.json").write_text(json.dumps(t4, indent=1))

    for row, (vq_name, switches) in ROWS.items():
        run_dir = out / f"gpt_{row}"
        if finished(run_dir, a.gpt_steps):
            log(f"{row}: done, skipped")
            continue
        sh(py + ["train", "gpt", *common, "--vq", str(out / vq_name), "--out", str(run_dir),
                 "--set", f"steps={a.gpt_steps}", *switches], run_dir / "stage.log")

    if evaluator.exists():
        log(f"evaluator {evaluator}: reused")
    else:
        cmd = py + ["evaluate", "train-evaluator", "--data", str(data), "--out", str(evaluator.parent),
                    *(["--threads", str(a.threads)] if a.threads else [])]
        if a.evaluator_steps:
            cmd += ["--steps", str(a.evaluator_steps)]
        sh(cmd, evaluator.parent / "stage.log")

    cmd = py + ["evaluate", "run", "--data", str(data), "--evaluator", str(evaluator), "--out", str(out / "eval"),
                *(["--splits", *a.splits] if a.splits else []), "--reps", str(a.reps), "--mm-texts", str(a.mm_texts),
                "--mm-samples", str(a.mm_samples), *(["--threads", str(a.threads)] if a.threads else [])]
    for row in ROWS:
        cmd += ["--gpt", f"{row}={out / f'gpt_{row}'}"]
    sh(cmd, out / "eval" / "stage.log")
    plan["finished"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    (out / "plan.json").write_text(json.dumps(plan, indent=1))
    if a.page:
        from attt2m.evaluation import results_page

        results_page.main(["--ablation", str(out), "--out", a.page])
    log("done")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m attt2m.evaluation.ablation", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train every row, then evaluate them")
    r.add_argument("--data", default="data/corpus")
    r.add_argument("--out", default="runs/ablation")
    r.add_argument("--preset", default="cpu", help="model size of every row (attt2m train --preset)")
    r.add_argument("--vq-steps", type=int, default=1500, help="the same for both VQ-VAEs")
    r.add_argument("--gpt-steps", type=int, default=2000, help="the same for all five generators")
    r.add_argument("--budget-note", default="", help="say why the budget is reduced (printed on the results page)")
    r.add_argument("--evaluator", default=None, help="a trained evaluator.pt to reuse (default: OUT/evaluator)")
    r.add_argument("--evaluator-steps", type=int, default=None)
    r.add_argument("--splits", nargs="+", default=None, help="default: test (+ test_unseen when present)")
    r.add_argument("--table4-split", default="test")
    r.add_argument("--reps", type=int, default=20)
    r.add_argument("--mm-texts", type=int, default=100)
    r.add_argument("--mm-samples", type=int, default=30)
    r.add_argument("--threads", type=int, default=0)
    r.add_argument("--page", default=None, help="also write the results page here (e.g. docs/results.md)")
    p = sub.add_parser("report", help="docs/results.md from a finished run")
    p.add_argument("--out", default="runs/ablation")
    p.add_argument("--page", default="docs/results.md")
    a = ap.parse_args(argv)
    if a.cmd == "run":
        return run(a)
    from attt2m.evaluation import results_page

    return results_page.main(["--ablation", a.out, "--out", a.page])


if __name__ == "__main__":
    sys.exit(main())
