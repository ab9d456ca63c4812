"""`attt2m evaluate`: the field's metrics (T2M protocol) for real data and trained generators.

    attt2m evaluate train-evaluator --data DIR --out runs/evaluator
    attt2m evaluate run --data DIR --evaluator runs/evaluator/evaluator.pt \
        --gpt full=runs/gpt/ckpt.pt [--gpt NAME=CKPT ...] [--models NAME=DIR ...] --out runs/eval

A --gpt row generates with the PyTorch checkpoints (batched); a --models row with an exported model
folder through onnxruntime, as `attt2m generate` and the app do (its residual layers included).

Per split (test, test_unseen) and repetition (20): every test motion is drawn once with one
random caption (T2M's loader: shuffled, random crop), real and generated motions and the
captions are embedded by the evaluator (attt2m.evaluation.evaluator), and
- R-precision top-1/2/3 over batches of 32 and MM-Dist (captions vs the row's motions),
- FID (real motions of this repetition vs the row's motions),
- Diversity (300 random pairs of the row's motions),
- MultiModality (100 captions x 30 generations, 10 pairs each; generators only)
are computed; each figure is reported as mean +- 1.96 sigma / sqrt(reps). The "Real" row uses a
second independent draw of the real motions in place of generations.
With a corpus (labels/NAME.json present), the caption-consistency checks
(attt2m.corpus.checks.check_motion) run on the joints of every generated motion of the first
repetition, and on the real motions, and their pass rate per check kind is reported.
Results: OUT/results.json and OUT/results.md. Reduced settings are printed in both.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attt2m.evaluation import metrics

FIELD = dict(reps=20, mm_texts=100, mm_samples=30, mm_pairs=10, diversity_pairs=300, batch=32)


@dataclass
class Settings:
    reps: int = 20
    mm_texts: int = 100
    mm_samples: int = 30
    mm_pairs: int = 10
    diversity_pairs: int = 300
    batch: int = 32               # R-precision batch (1 true caption + 31 others)
    seed: int = 0
    temperature: float = 1.0      # sampler settings for generation (the paper: full softmax)
    top_k: int = 0
    guidance: float = 1.0         # classifier-free guidance scale (1 = none, the paper)
    min_codes: int = 1            # the evaluator needs at least one 4-frame step
    gen_batch: int = 64           # sequences decoded together

    def deviations(self, n_items: int | None = None) -> list[str]:
        """Every way this run differs from the field's protocol, in words."""
        out = []
        for k in ("reps", "mm_texts", "mm_samples", "mm_pairs", "diversity_pairs", "batch"):
            if getattr(self, k) != FIELD[k]:
                out.append(f"{k} = {getattr(self, k)} (field: {FIELD[k]})")
        if n_items is not None and n_items < self.diversity_pairs:
            out.append(f"diversity over {n_items} pairs: the split has only {n_items} motions (field: 300)")
        if n_items is not None and n_items < self.mm_texts:
            out.append(f"MultiModality over {n_items} captions: the split has only {n_items} motions")
        return out


# ----------------------------------------------------------------------------- generators


class TorchGenerator:
    """Batched seeded generation from a trained GLA transformer + VQ-VAE (torch checkpoints).
    The one seeded sampler (`attt2m.models.sample.sample_batch`, each sequence its own Mulberry32
    stream) drives the model's incremental `step_kv` for the whole batch at once."""

    def __init__(self, gpt, vq, mean: np.ndarray, std: np.ndarray, cache, settings: Settings):
        self.gpt, self.vq = gpt.eval(), vq.eval()
        self.mean, self.std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        self.cache, self.s = cache, settings

    def codes(self, captions: list[str], seeds: list[int]) -> list[list[int]]:
        import torch

        from attt2m.models.gla import with_empty_condition
        from attt2m.models.sample import sample_batch
        from attt2m.data.text import caption_batch

        sentence, words, word_mask = caption_batch([self.cache[c] for c in captions])   # (B, 384), (B, N, 384), (B, N)
        B = len(captions)
        guided = self.s.guidance != 1
        if guided:                                       # rows B..2B-1: the empty caption of row b - B
            sentence, words, word_mask = with_empty_condition(sentence, words, word_mask)
        with torch.no_grad():
            word_key, word_value = self.gpt.word_kv(words)
        past = self.gpt.empty_cache(sentence.shape[0])

        @torch.no_grad()
        def step(prev: list[int], i: int):               # -> (B, K+1), or (B, 2, K+1) when guided
            nonlocal past
            code = torch.tensor(prev).clamp(min=0)[:, None]                 # (B, 1)
            logits, k, v, _ = self.gpt.step_kv(torch.cat([code, code]) if guided else code, torch.tensor([i]),
                                               sentence, word_key, word_value, word_mask, *past)
            past = (k, v)
            logits = logits.numpy()
            return np.stack([logits[:B], logits[B:]], 1) if guided else logits

        cfg = self.gpt.cfg
        return sample_batch(step, seeds, end_id=cfg.end_id, max_codes=cfg.max_codes, min_codes=self.s.min_codes,
                            temperature=self.s.temperature, top_k=self.s.top_k, guidance=self.s.guidance)

    def __call__(self, captions: list[str], seeds: list[int]) -> list[np.ndarray]:
        """-> raw (de-normalised) features (4 * n_codes, D) per caption."""
        import torch

        motions = []
        for a in range(0, len(captions), self.s.gen_batch):
            batch = captions[a:a + self.s.gen_batch]
            for cap, c in zip(batch, self.codes(batch, seeds[a:a + self.s.gen_batch])):
                s = torch.from_numpy(self.cache[cap][1])[None] if self.vq.reads_sentence else None   # (1, 384)
                with torch.no_grad():
                    x = self.vq.decode(torch.tensor([c], dtype=torch.long), s)[0].numpy()  # (4M, D)
                motions.append(x * self.std + self.mean)
        return motions


class OnnxGenerator:
    """Generation from an exported model folder (`attt2m.runtime.onnx_backend.OnnxBackend`: what
    `attt2m generate` and the app run, its own int8 text encoder, its residual layers when the
    manifest has them), one motion at a time, with the Settings' temperature, top_k, min_codes and
    guidance."""

    def __init__(self, models: str | Path, settings: Settings):
        from attt2m.runtime.onnx_backend import OnnxBackend

        self.be, self.s = OnnxBackend(models, threads=1), settings

    def __call__(self, captions: list[str], seeds: list[int]) -> list[np.ndarray]:
        out = []
        for cap, seed in zip(captions, seeds):
            t = self.be.text(cap)
            codes, _ = self.be.sample(t, seed, temperature=self.s.temperature, top_k=self.s.top_k,
                                      min_codes=self.s.min_codes, guidance=self.s.guidance)
            out.append(self.be.features(t, codes, seed))
        return out


def load_generator(gpt_ckpt: str | Path, cache, settings: Settings, vq_ckpt: str | Path | None = None):
    """A TorchGenerator from `attt2m train gpt` / `attt2m train vq` run folders or checkpoints
    (the VQ-VAE is the one the gpt run was trained on unless `vq_ckpt` is given)."""
    from attt2m.training.checkpoint import load_gpt, load_vq

    gpt, meta = load_gpt(gpt_ckpt)
    vq_path = vq_ckpt or meta.get("vq")
    if not vq_path:
        raise ValueError(f"{gpt_ckpt}: the checkpoint names no VQ-VAE; pass --vq")
    vq, vmeta = load_vq(vq_path)
    return TorchGenerator(gpt, vq, vmeta["mean"], vmeta["std"], cache, settings)


# ----------------------------------------------------------------------------- protocol


def _progress(it, total: int, desc: str, enabled: bool):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, total=total, desc=desc, file=sys.stderr, leave=False)


def _labels(data: Path, clip: str):
    p = data / "labels" / f"{clip}.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{p}: not valid JSON ({e})") from e


def consistency(data: Path, items, motions, skel) -> dict | None:
    """Pass rate per check kind of check_motion on the joints of `motions` (raw features; the joints
    are `motion_joints`, what the product shows, for the real motions as for the generated), each
    judged against labels/CLIP.json of its item's clip ("all" = every check of a motion passed).
    Only whole clips are judged (a timed segment does not carry its clip's labels).
    None when the dataset has no labels/ folder."""
    if not (data / "labels").is_dir():
        return None
    from attt2m.corpus.checks import check_motion
    from attt2m.motion.features import motion_joints

    passed: dict[str, list[bool]] = {}
    only: dict[str, int] = {}                      # kind -> motions that fail this check and no other
    skipped = judged = 0
    for it, m in zip(items, motions):
        labels = _labels(data, it.clip) if it.name == it.clip else None
        if labels is None:
            skipped += 1
            continue
        res = check_motion(motion_joints(np.asarray(m, np.float32), skel), labels)
        judged += 1
        for kind, ok in res.items():
            passed.setdefault(kind, []).append(bool(ok))
        failed = [k for k, ok in res.items() if k != "all" and not ok]
        if len(failed) == 1:
            only[failed[0]] = only.get(failed[0], 0) + 1
    return {"rate": {k: float(np.mean(v)) for k, v in sorted(passed.items())},
            "n": {k: len(v) for k, v in sorted(passed.items())}, "not_judged": skipped,
            "only_failure": {k: only[k] / judged for k in sorted(only)}}


def evaluate_split(model, items, cache, rows: dict, s: Settings, data: Path, skel,
                   progress: bool = True) -> dict:
    """rows: name -> generator (callable(captions, seeds) -> raw motions) or None for "Real".
    Returns {name: {metric: [mean, ci], "consistency": {...}}}."""
    from attt2m.evaluation.evaluator import caption_texts, crop, embed_motions, embed_texts

    n = len(items)
    if n < s.batch:
        raise ValueError(f"the split has {n} usable motions; R-precision needs at least one batch of {s.batch}")
    div_pairs = min(s.diversity_pairs, n)
    per: dict[str, dict[str, list[float]]] = {name: {} for name in rows}
    cons: dict[str, dict] = {}
    for rep in _progress(range(s.reps), s.reps, "repetitions", progress):
        rng = np.random.default_rng([s.seed, rep])
        order = rng.permutation(n)
        its = [items[i] for i in order]
        caps = [caption_texts(it)[rng.integers(len(it.captions))] for it in its]
        real = [crop(it.features, model.cfg, rng) for it in its]
        text_emb = embed_texts(model, [cache[c][0] for c in caps])
        real_emb = embed_motions(model, real)
        seeds = rng.integers(0, 2 ** 32, size=n).tolist()
        mm_idx = rng.choice(n, min(s.mm_texts, n), replace=False)
        mm_seeds = rng.integers(0, 2 ** 32, size=(len(mm_idx), s.mm_samples)).tolist()
        for name, gen in rows.items():
            # each row draws from its own stream: its numbers do not depend on the other rows
            row_rng = np.random.default_rng([s.seed, rep, zlib.crc32(name.encode())])
            t_row = time.time()
            if gen is None:  # Real: a second, independent draw of the real motions
                motions = [crop(it.features, model.cfg, row_rng) for it in its]
            else:
                motions = gen(caps, seeds)
            emb = embed_motions(model, motions)
            top, mmd = metrics.r_precision(text_emb, emb, batch_size=s.batch)
            r = {"top1": top[0], "top2": top[1], "top3": top[2], "mm_dist": mmd,
                 "fid": metrics.fid(real_emb, emb),
                 "diversity": metrics.diversity(emb, div_pairs, row_rng)}
            if gen is not None and s.mm_texts > 0:
                mm_caps = [c for c in (caps[i] for i in mm_idx) for _ in range(s.mm_samples)]
                mm_m = gen(mm_caps, [x for row in mm_seeds for x in row])
                mm_emb = embed_motions(model, mm_m).reshape(len(mm_idx), s.mm_samples, -1)
                r["multimodality"] = metrics.multimodality(mm_emb, s.mm_pairs, row_rng)
            for k, v in r.items():
                per[name].setdefault(k, []).append(float(v))
            if progress:
                print(f"  rep {rep + 1}/{s.reps} {name}: top3 {r['top3']:.3f} fid {r['fid']:.3f} "
                      f"({time.time() - t_row:.1f}s)", file=sys.stderr, flush=True)
            if rep == 0:
                c = consistency(data, its, motions, skel)
                if c is not None:
                    cons[name] = c
    out = {}
    for name in rows:
        out[name] = {k: list(metrics.mean_interval(v)) for k, v in per[name].items()}
        if name in cons:
            out[name]["consistency"] = cons[name]
    return out


# ----------------------------------------------------------------------------- reports

COLUMNS = [("top1", "Top-1 ↑"), ("top2", "Top-2 ↑"), ("top3", "Top-3 ↑"), ("fid", "FID ↓"),
           ("mm_dist", "MM-Dist ↓"), ("diversity", "Diversity →"), ("multimodality", "MModality ↑")]


def fmt(v) -> str:
    if v is None:
        return "-"
    mean, ci = v
    return f"{mean:.3f} ± {ci:.3f}"


def consistency_table(cons: dict) -> list[str]:
    """Markdown lines: rows x check kinds, pass rates ("all" last), then per row the share of the
    motions that fail one check and no other (what fixing that check alone would add to "all")."""
    kinds = sorted({k for c in cons.values() for k in c["rate"]} - {"all"})
    kinds += ["all"] if any("all" in c["rate"] for c in cons.values()) else []
    n = max((max(c["n"].values(), default=0) for c in cons.values()), default=0)
    lines = [f"Caption-consistency pass rate (corpus checks on the joints, first repetition, "
             f"up to {n} motions; a check counts only the motions whose labels it applies to):", "",
             "| Method | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
    for name, c in cons.items():
        lines.append(f"| {name} | " + " | ".join(f"{c['rate'][k]:.3f}" if k in c["rate"] else "-" for k in kinds) + " |")
    lines.append("")
    for name, c in cons.items():
        only = c.get("only_failure") or {}
        if only:
            lines.append(f"{name}: motions failing only this check: "
                         + ", ".join(f"{k} {v:.3f}" for k, v in sorted(only.items(), key=lambda kv: -kv[1])) + ".")
    return lines + [""]


def markdown(results: dict) -> str:
    lines = ["# Evaluation results", ""]
    meta = results["meta"]
    lines.append(f"Data: `{meta['data']}`; evaluator: `{meta['evaluator']}`.")
    lines.append(f"Settings: {meta['settings']['reps']} repetitions, 95% interval = 1.96 σ / √reps; "
                 f"R-precision batches of {meta['settings']['batch']}; Diversity {meta['settings']['diversity_pairs']} pairs; "
                 f"MultiModality {meta['settings']['mm_texts']} texts × {meta['settings']['mm_samples']} samples, "
                 f"{meta['settings']['mm_pairs']} pairs; sampler temperature {meta['settings']['temperature']}, "
                 f"top_k {meta['settings']['top_k']}, guidance {meta['settings'].get('guidance', 1.0)}, "
                 f"min_codes {meta['settings']['min_codes']}.")
    lines.append("")
    for split, res in results["splits"].items():
        lines += [f"## {split} ({res['n_items']} motions)", ""]
        if res["deviations"]:
            lines.append("**Reduced / non-standard settings:** " + "; ".join(res["deviations"]) + ".")
            lines.append("")
        lines.append("| Method | " + " | ".join(h for _, h in COLUMNS) + " |")
        lines.append("|---|" + "---|" * len(COLUMNS))
        for name, r in res["rows"].items():
            lines.append(f"| {name} | " + " | ".join(fmt(r.get(k)) for k, _ in COLUMNS) + " |")
        lines.append("")
        cons = {n: r["consistency"] for n, r in res["rows"].items() if "consistency" in r}
        if cons:
            lines += consistency_table(cons)
    return "\n".join(lines)


def run(data: str | Path, evaluator_ckpt: str | Path, gpts: dict[str, tuple[str, str | None]],
        splits: list[str], s: Settings, out: str | Path, progress: bool = True,
        generators: dict | None = None, models: dict[str, str] | None = None) -> dict:
    """Evaluate the Real row and every generator on each split; writes OUT/results.{json,md}.
    gpts: name -> (gpt checkpoint, vq checkpoint or None = the one the gpt run names).
    models: name -> an exported model folder (OnnxGenerator).
    generators: name -> ready callable (captions, seeds) -> raw motions (used by tests and the
    ablation runner in place of checkpoints)."""
    from attt2m.evaluation import evaluator as ev
    from attt2m.data.text import ensure_cache

    data, out = Path(data), Path(out)
    from attt2m.data.readers import read_mean_std

    model, ck = ev.load(evaluator_ckpt)
    mean, std = read_mean_std(data)
    if mean.shape != model.mean.shape or not (np.allclose(mean, model.mean.numpy(), atol=1e-6)
                                             and np.allclose(std, model.std.numpy(), atol=1e-6)):
        raise ValueError(f"{data}/Mean.npy, Std.npy differ from the statistics the evaluator {evaluator_ckpt} "
                         f"was trained with (on {ck.get('data')}): it measures another dataset; train one on "
                         f"this folder with `attt2m evaluate train-evaluator --data {data}`")
    cache = ensure_cache(data)
    rows: dict = {"Real": None}
    for name, (g, v) in gpts.items():
        rows[name] = load_generator(g, cache, s, v)
    for name, d in (models or {}).items():
        rows[name] = OnnxGenerator(d, s)
    rows.update(generators or {})
    results = {"meta": {"data": str(data), "evaluator": str(evaluator_ckpt),
                        "evaluator_trained_on": ck.get("data"), "evaluator_step": ck.get("step"),
                        "settings": dataclasses.asdict(s),
                        "generators": {k: list(map(str, v)) for k, v in gpts.items()},
                        "models": {k: str(v) for k, v in (models or {}).items()},
                        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())},
               "splits": {}}
    for split in splits:
        if not (data / f"{split}.txt").exists():
            raise FileNotFoundError(f"{data / (split + '.txt')}: split {split!r} not found")
        items, skel = ev.split_items(data, split, model.cfg)
        if skel.feature_dim != model.cfg.feature_dim:
            raise ValueError(f"{data}: {skel.feature_dim}-dim features, the evaluator {evaluator_ckpt} "
                             f"was trained on {model.cfg.feature_dim}-dim")
        if progress:
            print(f"evaluate {split}: {len(items)} motions of {model.cfg.min_motion_length}..199 frames, "
                  f"rows {list(rows)}", file=sys.stderr, flush=True)
        res = evaluate_split(model, items, cache, rows, s, data, skel, progress)
        results["splits"][split] = {"n_items": len(items),
                                    "deviations": s.deviations(len(items)), "rows": res}
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "results.md").write_text(markdown(results))
    return results


# ----------------------------------------------------------------------------- CLI


def _parse_gpt(spec: str) -> tuple[str, str]:
    name, _, path = spec.rpartition("=")
    return (name or Path(path).parent.name or "generator"), path


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except (FileNotFoundError, ValueError) as e:   # bad input: one clear line, no traceback
        print(f"attt2m evaluate: {e}", file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    ap = argparse.ArgumentParser(prog="attt2m evaluate", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train-evaluator", help="train the T2M-design evaluator on DATA's train split")
    t.add_argument("--data", default="data/corpus", help="dataset folder (HumanML3D layout); default data/corpus")
    t.add_argument("--out", default="runs/evaluator", help="run folder: evaluator.pt, metrics.jsonl, curves.png")
    t.add_argument("--steps", type=int, default=None)
    t.add_argument("--batch-size", type=int, default=None)
    t.add_argument("--lr", type=float, default=None)
    t.add_argument("--seed", type=int, default=None)
    t.add_argument("--size", choices=["cpu", "t2m"], default="cpu",
                   help="cpu: the small default; t2m: the released T2M evaluator's sizes")

    r = sub.add_parser("run", help="metrics for the Real row and generators")
    r.add_argument("--data", default="data/corpus")
    r.add_argument("--evaluator", default="runs/evaluator/evaluator.pt")
    r.add_argument("--gpt", action="append", default=[], metavar="[NAME=]CKPT",
                   help="a generator checkpoint (attt2m train gpt); repeat for several rows")
    r.add_argument("--models", action="append", default=[], metavar="[NAME=]DIR",
                   help="an exported model folder (what the app runs, residual layers included); repeat for several rows")
    r.add_argument("--vq", default=None, help="VQ-VAE checkpoint, when the gpt run does not name its own")
    r.add_argument("--splits", nargs="+", default=None,
                   help="default: test, and test_unseen when DATA has it (the corpus)")
    r.add_argument("--out", default="runs/eval")
    r.add_argument("--reps", type=int, default=20, help="repetitions (field: 20)")
    r.add_argument("--mm-texts", type=int, default=100, help="MultiModality captions (field: 100; 0 = skip)")
    r.add_argument("--mm-samples", type=int, default=30, help="generations per MultiModality caption (field: 30)")
    r.add_argument("--diversity-pairs", type=int, default=300)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--temperature", type=float, default=1.0)
    r.add_argument("--top-k", type=int, default=0)
    r.add_argument("--guidance", type=float, default=1.0,
                   help="classifier-free guidance scale (1 = none; a generator trained with cond_drop)")
    r.add_argument("--min-codes", type=int, default=1)
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    for p in (t, r):
        p.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    a = ap.parse_args(argv)
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)

    if a.cmd == "train-evaluator":
        from attt2m.evaluation import evaluator as ev

        cfg = ev.EvaluatorConfig.t2m() if a.size == "t2m" else ev.EvaluatorConfig()
        tcfg = ev.EvaluatorTrainConfig(**{k: v for k, v in dict(steps=a.steps, batch_size=a.batch_size,
                                                                 lr=a.lr, seed=a.seed).items() if v is not None})
        path = ev.train(a.data, a.out, cfg, tcfg)
        print(json.dumps({"evaluator": str(path)}))
        return 0

    s = Settings(reps=a.reps, mm_texts=a.mm_texts, mm_samples=a.mm_samples,
                 diversity_pairs=a.diversity_pairs, seed=a.seed, temperature=a.temperature,
                 top_k=a.top_k, guidance=a.guidance, min_codes=a.min_codes)
    if s.reps < 1:
        ap.error(f"--reps must be >= 1, got {s.reps}")
    if s.mm_texts > 0 and s.mm_samples < s.mm_pairs:
        ap.error(f"--mm-samples {s.mm_samples} < {s.mm_pairs} pairs per text")
    gpts = {name: (path, a.vq) for name, path in map(_parse_gpt, a.gpt)}
    models = {(name if "=" in spec else Path(path).name): path for spec in a.models for name, path in [_parse_gpt(spec)]}
    splits = a.splits or ["test"] + (["test_unseen"] if (Path(a.data) / "test_unseen.txt").exists() else [])
    results = run(a.data, a.evaluator, gpts, splits, s, a.out, progress=not a.quiet, models=models)
    for split, res in results["splits"].items():
        if res["deviations"]:
            print(f"{split}: reduced settings: " + "; ".join(res["deviations"]))
    print(markdown(results))
    print(json.dumps({"results": str(Path(a.out) / "results.json"), "table": str(Path(a.out) / "results.md")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
