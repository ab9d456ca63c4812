"""`manifest.json`: the one runtime contract between Python and the web app (docs/contract.md)."""
from __future__ import annotations

import datetime as dt
import hashlib
import json
from pathlib import Path

import numpy as np

from attt2m.runtime.onnx_backend import sha256   # the same digest the backend verifies with

FORMAT, VERSION = "attt2m-manifest", 1


def file_entry(out: Path, name: str) -> dict:
    p = out / name
    if not p.is_file():
        raise FileNotFoundError(f"manifest: {p} was not written")
    return {"path": name, "bytes": p.stat().st_size, "sha256": sha256(p)}


def build_manifest(*, out: Path, files: dict[str, str], skel, mean: np.ndarray, std: np.ndarray,
                   text: dict, generator: dict, decoder: dict, sampling: dict, model_version: str,
                   training_data: str, evaluation: dict | None, precision: dict) -> dict:
    """`files`: manifest key -> file name in `out` (each is hashed here)."""
    return {
        "format": FORMAT, "version": VERSION, "model_version": model_version,
        "created": dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat(),
        "skeleton": skel.to_dict(),
        "normalisation": {"mean": [float(v) for v in mean], "std": [float(v) for v in std],
                          "applied_in_decoder": True},
        "text": text,
        "generator": generator,
        "decoder": decoder,
        "sampling": sampling,
        "files": {key: file_entry(out, name) for key, name in files.items()},
        "training_data": training_data,
        "evaluation": evaluation,
        "precision": precision,
    }


def write_manifest(manifest: dict, out: Path) -> Path:
    p = out / "manifest.json"
    p.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return p


def read_evaluation(path: Path | None) -> dict | None:
    """The shipped model's evaluation figures, as `attt2m evaluate` wrote them; None when not given."""
    if path is None:
        return None
    try:
        ev = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"--eval {path}: no such file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"--eval {path}: not JSON ({e})") from None
    if not isinstance(ev, dict) or not ev:
        raise ValueError(f"--eval {path}: expected a non-empty JSON object, got {type(ev).__name__}")
    return ev


def hash_files(paths: list[Path]) -> str:
    """sha256 over the files' sha256 digests, in order."""
    h = hashlib.sha256()
    for p in paths:
        h.update(bytes.fromhex(sha256(p)))
    return h.hexdigest()


def check_budget(files: dict, max_bytes: int) -> int:
    """Total bytes of the manifest's files; RuntimeError naming every file when over max_bytes."""
    total = sum(e["bytes"] for e in files.values())
    if total > max_bytes:
        raise RuntimeError(f"exported files total {total} bytes > --max-bytes {max_bytes}: "
                           + ", ".join(f"{e['path']} {e['bytes']}" for e in files.values()))
    return total
