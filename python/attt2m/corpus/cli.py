"""attt2m corpus build --out DIR [--seed S] [--limit N] [--workers W] [--variety V] [--crossed]
attt2m corpus stats DIR   (rewrite Mean.npy / Std.npy from the train split, HumanML3D's way)"""
from __future__ import annotations

import argparse
from pathlib import Path


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="attt2m corpus", description="build the built-in text-motion corpus")
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="write the corpus in the HumanML3D layout")
    b.add_argument("--out", type=Path, required=True, help="output folder")
    b.add_argument("--seed", type=int, default=0, help="same seed -> byte-identical files")
    b.add_argument("--limit", type=int, default=None, help="at most N motions (quick builds)")
    b.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    b.add_argument("--variety", type=float, default=0.0,
                   help="how differently each clip is performed (0 = the shipped model's corpus, 1 = human variety)")
    b.add_argument("--crossed", action="store_true",
                   help="every gait also backward, jogs also sideways (outside the held-out pairs)")
    st = sub.add_parser("stats", help="rewrite DIR/Mean.npy and DIR/Std.npy from DIR/train.txt (HumanML3D's group Std)")
    st.add_argument("dir", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "stats":
        from attt2m.data.readers import read_split

        from .build import write_stats
        train = read_split(args.dir, "train")          # a missing / empty split file: DatasetError naming it
        write_stats(args.dir, train)
        print(f"{args.dir}: Mean.npy, Std.npy from {len(train)} train motions")
        return 0
    if args.limit is not None and args.limit < 2:
        ap.error(f"--limit must be >= 2 (a motion and its mirror), got {args.limit}")
    if not 0.0 <= args.variety <= 2.0:
        ap.error(f"--variety must be between 0 and 2, got {args.variety}")
    if args.out.exists() and any(args.out.iterdir()):
        ap.error(f"--out {args.out} exists and is not empty; give a new folder")
    from .build import build
    build(args.out, seed=args.seed, limit=args.limit, workers=args.workers, variety=args.variety,
          crossed=args.crossed)
    return 0
