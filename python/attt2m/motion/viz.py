"""`attt2m viz FILE --out sheet.png`: a motion as a PNG contact sheet (matplotlib, Agg).

FILE is one of
  - features `.npy` (T, 263) or (T, 251): joints from `features.motion_joints` (as the app shows a
    motion: rigid bones, grounded and locked feet)
    (the caption comes from ../texts/NAME.txt when FILE lies in a dataset's new_joint_vecs/);
  - joints `.npy` (T, 22, 3) or (T, 21, 3) (at the skeleton's fps);
  - the JSON that `attt2m generate` writes: {text, seed, fps, tokens, joints (T, J, 3)}.
The sheet: a row of frames seen from the front, the same frames from the side, and the root
trajectory from above (with the facing direction), the caption as title.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attt2m.data.readers import DatasetError, read_motion, read_texts
from .features import facing, motion_joints
from .skeleton import Skeleton, skeleton_for_dim, skeleton_for_joints

FIGSIZE, DPI = (16.0, 9.0), 100  # the sheet is 1600 x 900 pixels
N_FRAMES = 8


class VizError(ValueError):
    """A motion file that cannot be drawn; the message names the file and the problem."""


@dataclass
class Motion:
    joints: np.ndarray  # (T, J, 3) float64, y up
    skel: Skeleton
    fps: float
    title: str


def load_motion(path) -> Motion:
    path = Path(path)
    if not path.is_file():
        raise VizError(f"{path}: no such file")
    if path.suffix == ".json":
        return _load_json(path)
    if path.suffix != ".npy":
        raise VizError(f"{path}: unsupported file type {path.suffix!r} (expected .npy or .json)")
    try:
        a = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise VizError(f"{path}: unreadable or corrupt .npy ({e})") from None
    if a.ndim == 2:
        try:
            skel = skeleton_for_dim(a.shape[1])
            feats = read_motion(path, skel)
            joints = motion_joints(feats, skel)
        except (DatasetError, ValueError) as e:
            raise VizError(f"{path}: {getattr(e, 'problem', e)}") from None
        return Motion(joints.astype(np.float64), skel, skel.fps, _dataset_caption(path) or path.stem)
    if a.ndim == 3:
        skel = _skel_for(path, a)
        return Motion(_check_joints(path, a), skel, skel.fps, _dataset_caption(path) or path.stem)
    raise VizError(f"{path}: shape {a.shape} is neither features (T, D) nor joints (T, J, 3)")


def _skel_for(path: Path, joints: np.ndarray) -> Skeleton:
    try:
        return skeleton_for_joints(joints.shape[1])
    except ValueError as e:
        raise VizError(f"{path}: {e}") from None


def _check_joints(path: Path, a) -> np.ndarray:
    try:
        a = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise VizError(f"{path}: joints are not a numeric (T, J, 3) array") from None
    if a.ndim != 3 or a.shape[2] != 3 or len(a) == 0:
        raise VizError(f"{path}: joints must be (T, J, 3) with T >= 1, got shape {a.shape}")
    if not np.isfinite(a).all():
        t, j = np.argwhere(~np.isfinite(a))[0][:2]
        raise VizError(f"{path}: joints contain NaN/inf (first at frame {t}, joint {j})")
    _skel_for(path, a)
    return a


def _load_json(path: Path) -> Motion:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise VizError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(d, dict) or "joints" not in d:
        raise VizError(f"{path}: expected an object with 'joints' (the output of attt2m generate)")
    joints = _check_joints(path, d["joints"])
    fps = d.get("fps", 0.0)
    if not isinstance(fps, (int, float)) or fps < 0:
        raise VizError(f"{path}: field 'fps' must be a number >= 0, got {fps!r}")
    text = d.get("text")
    title = f"{text}" if isinstance(text, str) and text else path.stem
    if "seed" in d:
        title += f"  (seed {d['seed']})"
    return Motion(joints, _skel_for(path, joints), float(fps), title)


def _dataset_caption(path: Path) -> str | None:
    """The first caption of DATASET/texts/NAME.txt for DATASET/new_joint_vecs/NAME.npy (or
    DATASET/new_joints/NAME.npy)."""
    texts = path.parent.parent / "texts" / f"{path.stem}.txt"
    if path.parent.name not in ("new_joint_vecs", "new_joints") or not texts.is_file():
        return None
    try:
        return read_texts(texts)[0].text
    except DatasetError:
        return None


def _segments(skel: Skeleton):
    """(chain, colour) per kinematic chain, by its body part: left blue, right red, torso black."""
    colours = {"left": "#1f5fbf", "right": "#c8322d", "torso": "#222222"}
    for chain in skel.kinematic_chain:
        part = next(p for p, toks in skel.body_parts.items() if set(chain[1:]) <= set(toks))
        yield list(chain), colours[part.split("_")[0]]


def draw_sheet(m: Motion, out, n_frames: int = N_FRAMES) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    J, T = m.joints, len(m.joints)
    frames = np.unique(np.linspace(0, T - 1, min(n_frames, T)).round().astype(int))
    height = float(J[..., 1].max() - min(J[..., 1].min(), 0.0)) or 1.0
    half = 0.55 * height  # half-width of a frame panel
    floor = min(J[..., 1].min(), 0.0)

    fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
    grid = fig.add_gridspec(3, n_frames, height_ratios=[1, 1, 1.1], hspace=0.25, wspace=0.05)
    for row, (label, horiz, sign) in enumerate([("front", 0, 1.0), ("side", 2, 1.0)]):
        for col, t in enumerate(frames):
            ax = fig.add_subplot(grid[row, col])
            x = sign * (J[t, :, horiz] - J[t, 0, horiz])  # centred on the root
            for chain, colour in _segments(m.skel):
                ax.plot(x[chain], J[t, chain, 1], "-o", color=colour, lw=2, ms=2.5)
            ax.axhline(floor, color="#999999", lw=1)
            ax.set_xlim(-half, half)
            ax.set_ylim(floor - 0.05 * height, floor + 1.1 * height)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            when = f"{t / m.fps:.2f}s" if m.fps else f"frame {t}"
            ax.set_title(when if row == 0 else "", fontsize=8)
            if col == 0:
                ax.set_ylabel("front (seen from +z)" if label == "front" else "right side (+z to the right)",
                              fontsize=9)

    ax = fig.add_subplot(grid[2, 1:n_frames - 1])
    root = J[:, 0]
    ax.plot(root[:, 0], root[:, 2], "-", color="#444444", lw=1.5)
    ax.plot(root[0, 0], root[0, 2], "o", color="#2a9d3f", label="start")
    ax.plot(root[-1, 0], root[-1, 2], "s", color="#c8322d", label="end")
    f = facing(J[frames], m.skel)  # (n, 3)
    arrow = 0.15 * height
    ax.quiver(root[frames, 0], root[frames, 2], f[:, 0] * arrow, f[:, 2] * arrow, angles="xy",
              scale_units="xy", scale=1, color="#1f5fbf", width=0.004, label="facing")
    ext = np.ptp(root[:, [0, 2]], axis=0).max() / 2 + arrow * 2
    cx, cz = root[:, [0, 2]].min(0) / 2 + root[:, [0, 2]].max(0) / 2
    ax.set_xlim(cx - ext, cx + ext)
    ax.set_ylim(cz - ext, cz + ext)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x")
    ax.set_ylabel("z")
    ax.set_title("root trajectory from above", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)

    secs = f", {T / m.fps:.2f} s at {m.fps:g} fps" if m.fps else ""
    fig.suptitle(f"{m.title}\n{m.skel.name}: {T} frames{secs}", fontsize=12)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="attt2m viz", description=__doc__.split("\n\n")[0])
    p.add_argument("file", help="features .npy, joints .npy or the JSON of attt2m generate")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--title", help="title instead of the caption / file name")
    p.add_argument("--frames", type=int, default=N_FRAMES, help="frames per row (default 8)")
    args = p.parse_args(argv)
    if args.frames < 1:
        p.error("--frames must be >= 1")
    try:
        m = load_motion(args.file)
    except VizError as e:
        print(f"attt2m viz: {e}", file=sys.stderr)
        return 2
    if args.title:
        m.title = args.title
    out = draw_sheet(m, args.out, args.frames)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
