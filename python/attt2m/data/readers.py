"""Readers for the released on-disk layout of HumanML3D and KIT-ML (and of the built-in corpus,
which writes the same layout):

    ROOT/new_joint_vecs/NAME.npy   (T, D) features, D = 263 (t2m) or 251 (KIT)
    ROOT/texts/NAME.txt            lines `caption#word/POS word/POS ...#start#end`
    ROOT/Mean.npy, ROOT/Std.npy    (D,) normalisation statistics
    ROOT/train.txt, val.txt, test.txt, ... (any SPLIT.txt): one NAME per line

`load_dataset` follows T2M's loader: a caption with start = end = 0 describes the whole clip;
any other caption describes frames [int(start * fps), int(end * fps)) of it, which become an
entry of their own named `NAME@a-b` (captions with the same frames share it). Entries outside
[min_frames, max_frames] are left out, as in T2M (it keeps < 200 frames and crops to 196; pass
max_frames=199 for that). Anything malformed raises `DatasetError` naming the file and the
problem; nothing real is skipped silently.
"""
from __future__ import annotations

import logging
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from attt2m.motion.skeleton import Skeleton, skeleton_for_dim

log = logging.getLogger(__name__)


class DatasetError(ValueError):
    """A dataset file is missing or malformed; the message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


@dataclass(frozen=True)
class Caption:
    text: str
    tokens: tuple[str, ...]  # `word/POS` as released
    start: float = 0.0  # seconds; start = end = 0: the whole motion
    end: float = 0.0

    @property
    def whole(self) -> bool:
        return self.start == 0.0 and self.end == 0.0


@dataclass(eq=False)
class Entry:
    name: str  # NAME, or NAME@a-b for the sub-clip of frames [a, b)
    features: np.ndarray  # (T, D) float32
    captions: list[Caption]  # all describe the whole of `features` (start = end = 0)
    clip: str = ""  # the file NAME the entry comes from
    start_frame: int = 0  # where `features` starts in that file
    timed: list[Caption] = field(default_factory=list)  # sub-clip captions with their own times

    def __post_init__(self):
        self.clip = self.clip or self.name


def read_split(root, split: str) -> list[str]:
    """Names listed in ROOT/SPLIT.txt, in file order."""
    path = Path(root) / f"{split}.txt"
    if not path.is_file():
        have = sorted(p.stem for p in Path(root).glob("*.txt")) if Path(root).is_dir() else []
        raise DatasetError(path, f"no split file {split!r} (splits here: {have or 'none'})")
    names, seen = [], {}
    for i, line in enumerate(_read_lines(path), 1):
        name = line.strip()
        if not name:
            continue
        if any(c in name for c in "/\\ \t"):
            raise DatasetError(path, f"line {i}: {name!r} is not a clip name")
        if name in seen:
            raise DatasetError(path, f"line {i}: {name!r} is listed twice (first on line {seen[name]})")
        seen[name] = i
        names.append(name)
    if not names:
        raise DatasetError(path, "the split lists no clips")
    return names


def read_mean_std(root, skel: Skeleton | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std), each (D,) float32, from ROOT/Mean.npy and ROOT/Std.npy."""
    out = []
    for fname in ("Mean.npy", "Std.npy"):
        path = Path(root) / fname
        a = _load_npy(path)
        if a.ndim != 1:
            raise DatasetError(path, f"expected shape (D,), got {a.shape}")
        if skel is not None and len(a) != skel.feature_dim:
            raise DatasetError(path, f"has {len(a)} dims, skeleton {skel.name} needs {skel.feature_dim}")
        _check_finite(path, a)
        out.append(a.astype(np.float32))
    mean, std = out
    if len(mean) != len(std):
        raise DatasetError(Path(root) / "Std.npy", f"has {len(std)} dims but Mean.npy has {len(mean)}")
    if (std <= 0).any():
        raise DatasetError(Path(root) / "Std.npy", f"std <= 0 at dim {int(np.argmax(std <= 0))} "
                                                   "(normalising would divide by zero)")
    return mean, std


def read_motion(path, skel: Skeleton | None = None) -> np.ndarray:
    """(T, D) float32 features from a `new_joint_vecs` file; `skel=None` infers it from D."""
    path = Path(path)
    a = _load_npy(path)
    if a.ndim != 2:
        raise DatasetError(path, f"expected features (T, D), got shape {a.shape}")
    if skel is None:
        skel = infer_skeleton(a.shape[1], path)
    if a.shape[1] != skel.feature_dim:
        raise DatasetError(path, f"has feature dim {a.shape[1]}, skeleton {skel.name} needs {skel.feature_dim}")
    if len(a) == 0:
        raise DatasetError(path, "has no frames")
    _check_finite(path, a)
    return a.astype(np.float32)


def infer_skeleton(feature_dim: int, path="features") -> Skeleton:
    """263 -> t2m, 251 -> KIT; anything else is a DatasetError naming `path`."""
    try:
        return skeleton_for_dim(int(feature_dim))
    except ValueError as e:
        raise DatasetError(path, str(e)) from None


def read_texts(path) -> list[Caption]:
    """The captions of one `texts/NAME.txt`, in file order (blank lines ignored)."""
    path = Path(path)
    caps = []
    for i, line in enumerate(_read_lines(path), 1):
        line = line.strip()
        if line:
            caps.append(parse_caption(line, path, i))
    if not caps:
        raise DatasetError(path, "no captions")
    return caps


def parse_caption(line: str, path="caption", lineno: int = 0) -> Caption:
    """`caption#tokens#start#end` (the caption itself may contain '#'). A start or end of
    'nan' counts as 0, as in T2M's loader."""
    where = f"line {lineno}" if lineno else "line"
    parts = line.rsplit("#", 3)
    if len(parts) != 4:
        raise DatasetError(path, f"{where}: expected 'caption#tokens#start#end', got {line!r}")
    text, tokens, start, end = (p.strip() for p in parts)
    if not text:
        raise DatasetError(path, f"{where}: empty caption")
    toks = tuple(tokens.split())
    if not toks:
        raise DatasetError(path, f"{where}: no tokens after the caption")
    bad = [t for t in toks if t.count("/") < 1 or t.startswith("/") or t.endswith("/")]
    if bad:
        raise DatasetError(path, f"{where}: token {bad[0]!r} is not word/POS")
    try:
        a, b = float(start), float(end)
    except ValueError:
        raise DatasetError(path, f"{where}: start/end {start!r}/{end!r} are not numbers") from None
    a, b = (0.0 if math.isnan(v) else v for v in (a, b))
    if math.isinf(a) or math.isinf(b) or a < 0 or b < 0:
        raise DatasetError(path, f"{where}: start/end {start}/{end} must be finite and >= 0")
    if not (a == b == 0.0) and b <= a:
        raise DatasetError(path, f"{where}: end {end} is not after start {start}")
    return Caption(text, toks, a, b)


def load_dataset(root, split: str, skel: Skeleton | None = None, *, min_frames: int | None = None,
                 max_frames: int | None = None) -> list[Entry]:
    """The entries of ROOT/SPLIT.txt: whole clips with their whole-clip captions, plus one entry
    per distinct sub-clip of the timed captions. `skel=None` infers the skeleton from the first
    motion's dim (all must agree). Length limits default to the skeleton's (t2m 40..196,
    KIT 24..196 frames)."""
    root = Path(root)
    names = read_split(root, split)
    for sub in ("new_joint_vecs", "texts"):
        if not (root / sub).is_dir():
            raise DatasetError(root / sub, f"missing folder (the split {split!r} needs it)")
    entries, dropped = [], 0
    for name in names:
        mpath = root / "new_joint_vecs" / f"{name}.npy"
        tpath = root / "texts" / f"{name}.txt"
        for p in (mpath, tpath):
            if not p.is_file():
                raise DatasetError(p, f"missing: listed in {root / (split + '.txt')} but there is no such file")
        feats = read_motion(mpath, skel)
        if skel is None:
            skel = infer_skeleton(feats.shape[1], mpath)
        lo = skel.min_frames if min_frames is None else min_frames
        hi = skel.max_frames if max_frames is None else max_frames
        caps = read_texts(tpath)
        whole = [c for c in caps if c.whole]
        spans: dict[tuple[int, int], list[Caption]] = {}
        for c in caps:
            if not c.whole:
                spans.setdefault((int(c.start * skel.fps), int(c.end * skel.fps)), []).append(c)
        cands = [Entry(name, feats, whole, name, 0, [c for c in caps if not c.whole])] if whole else []
        for (a, b), cs in spans.items():
            b = min(b, len(feats))
            cands.append(Entry(f"{name}@{a}-{b}", feats[a:b], [Caption(c.text, c.tokens) for c in cs],
                               name, a, list(cs)))
        for e in cands:
            if max(lo, 1) <= len(e.features) <= hi:
                entries.append(e)
            else:
                dropped += 1
    if dropped:
        log.info("%s/%s: %d entries outside %d..%d frames left out", root, split, dropped, lo, hi)
    return entries


# --- file helpers ------------------------------------------------------------------------------

def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise DatasetError(path, "missing file") from None
    except UnicodeDecodeError as e:
        raise DatasetError(path, f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise DatasetError(path, f"unreadable ({e.strerror})") from None


def _load_npy(path: Path) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(path, "missing file")
    try:
        a = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
        raise DatasetError(path, f"unreadable or corrupt .npy ({type(e).__name__}: {e})") from None
    if not isinstance(a, np.ndarray):
        a.close()
        raise DatasetError(path, "is an .npz archive, expected a single .npy array")
    if not np.issubdtype(a.dtype, np.floating):
        raise DatasetError(path, f"dtype {a.dtype}, expected floating point")
    return a


def _check_finite(path: Path, a: np.ndarray) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"frame {idx[0]}, dim {idx[1]}" if a.ndim == 2 else f"index {idx}"
        raise DatasetError(path, f"{int(bad.sum())} NaN/inf values (first at {where})")
