"""attt2m corpus build --out DIR [--seed S] [--limit N] [--workers W]"""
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
    args = ap.parse_args(argv)
    if args.limit is not None and args.limit < 2:
        ap.error(f"--limit must be >= 2 (a motion and its mirror), got {args.limit}")
    if args.out.exists() and any(args.out.iterdir()):
        ap.error(f"--out {args.out} exists and is not empty; give a new folder")
    from .build import build
    build(args.out, seed=args.seed, limit=args.limit, workers=args.workers)
    return 0
