"""docs/results.md from the ablation runner's outputs: our tables beside the paper's, the
paper's claims checked one by one against ours, and the plots (PNG).

    python -m attt2m.evaluation.results_page --ablation runs/ablation --out docs/results.md

Reads ABL/plan.json (what was run, budgets), ABL/eval/results.json (attt2m evaluate run over
the five rows), ABL/table4.json (VQ-VAE errors with / without BPST) and every run's metrics.jsonl.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# The paper's Table 3 (HumanML3D test; mean, 95% half-interval) and Table 4.
PAPER_TABLE3 = {
    "AS1": dict(bpst=False, ga=False, la=False, top1=(0.472, 0.002), top2=(0.665, 0.002), top3=(0.759, 0.002), fid=(0.359, 0.007)),
    "AS2": dict(bpst=True, ga=True, la=False, top1=(0.484, 0.002), top2=(0.670, 0.003), top3=(0.769, 0.002), fid=(0.183, 0.005)),
    "AS3": dict(bpst=True, ga=False, la=True, top1=(0.493, 0.002), top2=(0.681, 0.002), top3=(0.779, 0.002), fid=(0.156, 0.004)),
    "AS4": dict(bpst=False, ga=True, la=True, top1=(0.495, 0.002), top2=(0.682, 0.002), top3=(0.781, 0.002), fid=(0.213, 0.004)),
    "AS5": dict(bpst=True, ga=True, la=True, top1=(0.499, 0.003), top2=(0.690, 0.002), top3=(0.786, 0.002), fid=(0.112, 0.006)),
}
PAPER_TABLE4 = {"w/o BPST": dict(rec=0.6512, commit=2.1943), "w/ BPST": dict(rec=0.6427, commit=2.0701)}
PAPER_TABLE1 = {"Real": dict(top1=0.511, top2=0.703, top3=0.797, fid=0.002, mm_dist=2.974, diversity=9.503),
                "Ours": dict(top1=0.499, top2=0.690, top3=0.786, fid=0.112, mm_dist=3.038, diversity=9.700,
                             multimodality=2.452)}
ROWS = list(PAPER_TABLE3)
R_KEYS = ("top1", "top2", "top3")


def _tick(b: bool) -> str:
    return "✓" if b else ""


def compare(ours: dict, a: str, b: str, key: str, lower_is_better: bool) -> str:
    """'better' / 'worse' / 'tie' of row a against row b on key, 'tie' when the 95% intervals overlap."""
    (ma, ca), (mb, cb) = ours[a][key], ours[b][key]
    if abs(ma - mb) <= ca + cb:
        return "tie"
    a_better = ma < mb if lower_is_better else ma > mb
    return "better" if a_better else "worse"


def claims(ours: dict) -> list[tuple[str, str, str]]:
    """The paper's ablation claims (Sec. 4.4) as (claim, paper says, what we measured) rows."""
    out = []

    def verdict(a, b, keys, want):
        res = {k: compare(ours, a, b, k, k == "fid") for k in keys}
        agree = [k for k, v in res.items() if v == want]
        tie = [k for k, v in res.items() if v == "tie"]
        opp = [k for k, v in res.items() if v not in (want, "tie")]
        parts = []
        if agree:
            parts.append(f"agrees on {', '.join(agree)}")
        if tie:
            parts.append(f"not resolved (95% intervals overlap) on {', '.join(tie)}")
        if opp:
            parts.append(f"**disagrees** on {', '.join(opp)}")
        return "; ".join(parts)

    keys = R_KEYS + ("fid",)
    out.append(("BPST helps: AS4 (no BPST) is worse than AS5", "R-precision lower, FID clearly higher",
                verdict("AS4", "AS5", keys, "worse")))
    out.append(("Local attention helps: AS2 (no LA) is worse than AS5", "R-precision clearly lower, FID higher",
                verdict("AS2", "AS5", keys, "worse")))
    out.append(("Global attention helps: AS3 (no GA) is worse than AS5", "R-precision lower, FID higher",
                verdict("AS3", "AS5", keys, "worse")))
    out.append(("LA matters more than GA: AS2 is worse than AS3", "R-precision and FID of AS2 worse",
                verdict("AS2", "AS3", keys, "worse")))
    out.append(("Removing BPST and GLA (AS1) is worst: AS1 worse than AS5", "every metric much worse",
                verdict("AS1", "AS5", keys, "worse")))
    return out


def plot_training_curves(runs: dict[str, Path], png: Path) -> list[str]:
    """One panel per run: its training (and validation) loss from RUN/metrics.jsonl."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logs = {}
    for name, run in runs.items():
        p = Path(run) / "metrics.jsonl"
        if p.exists():
            recs = [json.loads(line) for line in open(p) if line.strip()]
            logs[name] = [r for r in recs if "step" in r and "loss" in r]
    logs = {k: v for k, v in logs.items() if v}
    if not logs:
        return []
    n = len(logs)
    cols = min(4, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.8 * rows), squeeze=False)
    for ax, (name, recs) in zip(axes.flat, logs.items()):
        for split in ("train", "val"):
            pts = [(r["step"], r["loss"]) for r in recs if r.get("split") == split]
            if pts:
                ax.plot(*zip(*pts), label=split, lw=1, marker="o" if split == "val" else None, ms=3)
        if all(r["loss"] > 0 for r in recs):
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return list(logs)


def plot_ablation(ours_by_split: dict[str, dict], png: Path) -> None:
    """R-precision top-3 and FID of AS1-AS5 with 95% intervals: ours per split (top row), the
    paper's (bottom row; its own scale: the evaluators differ, only the orderings compare)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(10, 6))
    x = np.arange(len(ROWS))
    panels = [("ours", list(ours_by_split.items())),
              ("paper", [("HumanML3D", {r: {k: PAPER_TABLE3[r][k] for k in ("top3", "fid")} for r in ROWS})])]
    for i, (who, series) in enumerate(panels):
        w = 0.8 / max(len(series), 1)
        for k, (label, rows) in enumerate(series):
            for j, key in enumerate(("top3", "fid")):
                m = [rows[r][key][0] if r in rows else np.nan for r in ROWS]
                c = [rows[r][key][1] if r in rows else 0 for r in ROWS]
                ax[i, j].bar(x + (k - (len(series) - 1) / 2) * w, m, w, yerr=c, label=label, capsize=2,
                             color=f"C{k if who == 'ours' else 3}")
        for j, title in enumerate(("R-precision top-3 ↑", "FID ↓")):
            ax[i, j].set_xticks(x, ROWS)
            ax[i, j].set_title(f"{who}: {title}")
            ax[i, j].legend(fontsize=7)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


def fmt(v, nd=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, (list, tuple)):
        return f"{v[0]:.{nd}f} ± {v[1]:.{nd}f}"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def render(abl: Path, out_md: Path, img_dir: Path) -> str:
    plan = json.loads((abl / "plan.json").read_text())
    res = json.loads((abl / "eval" / "results.json").read_text())
    t4 = json.loads((abl / "table4.json").read_text()) if (abl / "table4.json").exists() else None
    rel = lambda p: Path(p).resolve().relative_to(out_md.parent.resolve()).as_posix()

    L = ["# Results: the paper's ablations on the built-in corpus", ""]
    L.append("Generated by `python -m attt2m.evaluation.results_page` from the ablation runner's outputs "
             f"(`{plan.get('out', str(abl))}`, created {res['meta']['created']}). Numbers are ours unless a "
             "column says *paper*. The paper's numbers are on HumanML3D with the released T2M evaluator; "
             "ours are on the built-in corpus with an evaluator of the same design trained on the corpus "
             "(MiniLM word features instead of GloVe): **absolute values are not comparable across the "
             "two columns, only the ordering of the rows is.**")
    L.append("")
    if plan.get("budget_note"):
        L.append(f"> **Reduced budget: {plan['budget_note']}.** The rows below are only as good as that budget; "
                 "do not read them as a reproduction of the paper.")
        L.append("")
    L.append("## What was run")
    L.append("")
    L.append(f"- data: `{plan['data']}`; model size: the shipped CPU preset (`{plan.get('preset', 'cpu')}`).")
    L.append(f"- budget, identical for every row: VQ-VAE {plan['vq_steps']} steps, generator {plan['gpt_steps']} steps"
             + (" (**reduced budget**: " + plan["budget_note"] + ")" if plan.get("budget_note") else "") + ".")
    L.append(f"- evaluator: `{res['meta']['evaluator']}` (step {res['meta'].get('evaluator_step')}).")
    for split, r in res["splits"].items():
        if r["deviations"]:
            L.append(f"- {split}: reduced / non-standard evaluation settings: " + "; ".join(r["deviations"]) + ".")
    L.append("")

    ours_by_split = {}
    for split, r in res["splits"].items():
        rows = {name: v for name, v in r["rows"].items() if name in PAPER_TABLE3}
        ours_by_split[split] = rows
        L.append(f"## Table 3 (ablation), {split} ({r['n_items']} motions)")
        L.append("")
        L.append("| Row | BPST | GA | LA | Top-1 ↑ | Top-2 ↑ | Top-3 ↑ | FID ↓ | MM-Dist ↓ | Diversity → | MModality ↑ "
                 "| *paper* Top-1 | *paper* Top-3 | *paper* FID |")
        L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        if "Real" in r["rows"]:
            v = r["rows"]["Real"]
            L.append("| Real | | | | " + " | ".join(fmt(v.get(k)) for k in ("top1", "top2", "top3", "fid", "mm_dist",
                                                                         "diversity", "multimodality"))
                     + f" | {PAPER_TABLE1['Real']['top1']} | {PAPER_TABLE1['Real']['top3']} | {PAPER_TABLE1['Real']['fid']} |")
        for name in ROWS:
            p = PAPER_TABLE3[name]
            v = rows.get(name, {})
            L.append(f"| {name} | {_tick(p['bpst'])} | {_tick(p['ga'])} | {_tick(p['la'])} | "
                     + " | ".join(fmt(v.get(k)) for k in ("top1", "top2", "top3", "fid", "mm_dist", "diversity",
                                                          "multimodality"))
                     + f" | {fmt(p['top1'])} | {fmt(p['top3'])} | {fmt(p['fid'])} |")
        L.append("")
        cons = {n: v["consistency"] for n, v in r["rows"].items() if "consistency" in v}
        if cons:
            from attt2m.evaluation.evaluate import consistency_table

            L += consistency_table(cons)
        if all(n in rows for n in ROWS):
            L.append(f"### The paper's claims against our {split} numbers")
            L.append("")
            L.append("| Claim (Sec. 4.4) | Paper | Ours |")
            L.append("|---|---|---|")
            for c, p, o in claims(rows):
                L.append(f"| {c} | {p} | {o} |")
            L.append("")

    if t4:
        L.append(f"## Table 4: VQ-VAE errors with and without BPST ({t4['split']} split)")
        L.append("")
        L.append("| VQ-VAE | Recon. error ↓ | Commit error ↓ | *paper* Recon. | *paper* Commit |")
        L.append("|---|---|---|---|---|")
        for k in ("w/o BPST", "w/ BPST"):
            L.append(f"| {k} | {fmt(t4['rows'][k]['rec'], 4)} | {fmt(t4['rows'][k]['commit'], 4)} | "
                     f"{PAPER_TABLE4[k]['rec']} | {PAPER_TABLE4[k]['commit']} |")
        L.append("")
        L.append(t4.get("definition", ""))
        a, b = t4["rows"]["w/ BPST"], t4["rows"]["w/o BPST"]
        said = []
        for key, word in (("rec", "reconstruction"), ("commit", "commitment")):
            said.append(f"{word}: the paper has BPST lower; ours is "
                        + ("lower too (agrees)" if a[key] < b[key] else "**not lower (disagrees)**")
                        + f" ({a[key]:.4f} vs {b[key]:.4f})")
        L.append("")
        L.append("- " + "\n- ".join(said))
        L.append("")

    img_dir.mkdir(parents=True, exist_ok=True)
    plot_ablation(ours_by_split, img_dir / "ablation.png")
    L += ["## Plots", "", f"![R-precision top-3 and FID of AS1-AS5]({rel(img_dir / 'ablation.png')})", ""]
    runs = {k: abl / v for k, v in plan.get("runs", {}).items()}
    if plan.get("evaluator_run"):
        runs["evaluator"] = Path(plan["evaluator_run"])
    if plot_training_curves(runs, img_dir / "training_curves.png"):
        L += [f"![training curves of every run]({rel(img_dir / 'training_curves.png')})", ""]
    text = "\n".join(L)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    out_md.write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m attt2m.evaluation.results_page", description=__doc__.split("\n")[0])
    ap.add_argument("--ablation", default="runs/ablation", help="the ablation runner's output folder")
    ap.add_argument("--out", default="docs/results.md")
    ap.add_argument("--img", default=None, help="folder for the PNGs (default: OUT's folder / results)")
    a = ap.parse_args(argv)
    abl = Path(a.ablation)
    for need in ("plan.json", "eval/results.json"):
        if not (abl / need).exists():
            print(f"results_page: {abl / need} missing: run `python -m attt2m.evaluation.ablation run` first", file=sys.stderr)
            return 2
    out = Path(a.out)
    render(abl, out, Path(a.img) if a.img else out.parent / "results")
    print(json.dumps({"page": str(out)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
