"""Bad input to every `attt2m` subcommand ends with exit code != 0 and one clear line that names the
file or field, never a Python traceback. Runs `attt2m.cli.main` in-process (what the console script
calls: an exception escaping it is what would print a traceback); one case also goes through the
installed console script in a subprocess."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from attt2m.cli import main as cli

REPO = Path(__file__).resolve().parents[2]


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    """-> (exit code, stderr). An exception other than SystemExit fails the test (= a traceback)."""
    try:
        rc = cli([str(a) for a in argv])
    except SystemExit as e:       # argparse errors, raise SystemExit("message")
        if isinstance(e.code, str):
            print(e.code, file=sys.stderr)
            rc = 1
        else:
            rc = e.code if e.code is not None else 0
    err = capsys.readouterr().err
    return rc, err


def check_error(rc: int, err: str, *names) -> None:
    assert rc != 0, f"exit code 0 on bad input; stderr: {err!r}"
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, "no message on stderr"
    msg = [ln for ln in lines if not ln.startswith("usage:") and not ln.startswith("       ")]  # argparse usage lines
    assert len(msg) == 1, f"expected one message line, got {msg}"
    for n in names:
        assert str(n) in msg[0], f"{n!r} not named in {msg[0]!r}"


def corrupt_npy(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x93NUMPY\x01\x00garbage-not-a-header" + bytes(range(256)))
    return path


def tiny_dataset(root: Path, corrupt: bool) -> Path:
    """A one-clip HumanML3D-layout folder; its motion file is corrupt bytes when `corrupt`."""
    D = 263
    (root / "texts").mkdir(parents=True)
    (root / "new_joint_vecs").mkdir()
    for split in ("train", "val", "test"):
        (root / f"{split}.txt").write_text("clip0\n")
    (root / "texts" / "clip0.txt").write_text("a person walks forward#a/DET person/NOUN walk/VERB forward/ADV#0.0#0.0\n")
    np.save(root / "Mean.npy", np.zeros(D, np.float32))
    np.save(root / "Std.npy", np.ones(D, np.float32))
    if corrupt:
        corrupt_npy(root / "new_joint_vecs" / "clip0.npy")
    else:
        np.save(root / "new_joint_vecs" / "clip0.npy", np.zeros((60, D), np.float32))
    return root


def corrupt_ckpt(run: Path) -> Path:
    run.mkdir(parents=True, exist_ok=True)
    (run / "ckpt.pt").write_bytes(b"PK\x03\x04 this is not a torch checkpoint" * 10)
    return run / "ckpt.pt"


# ---------- corpus ----------
def test_corpus_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    check_error(*run_cli(capsys, "corpus", "build", "--out", f, "--limit", 2), f)


def test_corpus_out_not_empty(tmp_path, capsys):
    (tmp_path / "old").write_text("x")
    check_error(*run_cli(capsys, "corpus", "build", "--out", tmp_path, "--limit", 2), tmp_path)


# ---------- viz ----------
def test_viz_missing_file(tmp_path, capsys):
    check_error(*run_cli(capsys, "viz", tmp_path / "nope.npy", "--out", tmp_path / "o.png"), tmp_path / "nope.npy")


def test_viz_corrupt_npy(tmp_path, capsys):
    f = corrupt_npy(tmp_path / "m.npy")
    check_error(*run_cli(capsys, "viz", f, "--out", tmp_path / "o.png"), f)


# ---------- text-cache ----------
def test_text_cache_missing_dir(tmp_path, capsys):
    check_error(*run_cli(capsys, "text-cache", tmp_path / "nodata"), tmp_path / "nodata")


def test_text_cache_corrupt_cache_file(tmp_path, capsys):
    root = tiny_dataset(tmp_path / "d", corrupt=False)
    (root / "cache").mkdir()
    bad = root / "cache" / "text_minilm.npz"
    bad.write_bytes(b"not a zip file at all")
    check_error(*run_cli(capsys, "text-cache", root), bad)


# ---------- train ----------
def test_train_missing_data(tmp_path, capsys):
    check_error(*run_cli(capsys, "train", "vq", "--data", tmp_path / "nodata", "--out", tmp_path / "run",
                         "--preset", "tiny"), tmp_path / "nodata")


def test_train_corrupt_npy(tmp_path, capsys):
    root = tiny_dataset(tmp_path / "d", corrupt=True)
    check_error(*run_cli(capsys, "train", "vq", "--data", root, "--out", tmp_path / "run", "--preset", "tiny"),
                root / "new_joint_vecs" / "clip0.npy")


def test_train_corrupt_checkpoint_on_resume(tmp_path, capsys):
    root = tiny_dataset(tmp_path / "d", corrupt=False)
    ck = corrupt_ckpt(tmp_path / "run")
    check_error(*run_cli(capsys, "train", "vq", "--data", root, "--out", tmp_path / "run", "--preset", "tiny"), ck)


def test_train_gpt_missing_vq(tmp_path, capsys):
    root = tiny_dataset(tmp_path / "d", corrupt=False)
    check_error(*run_cli(capsys, "train", "gpt", "--data", root, "--out", tmp_path / "run", "--preset", "tiny",
                         "--vq", tmp_path / "novq"), tmp_path / "novq")


# ---------- generate ----------
def test_generate_missing_models(tmp_path, capsys):
    check_error(*run_cli(capsys, "generate", "a person walks", "--models", tmp_path / "nomodels",
                         "--out", tmp_path / "m.npy"), tmp_path / "nomodels" / "manifest.json")


def test_generate_manifest_not_json(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text("{ not json")
    check_error(*run_cli(capsys, "generate", "a person walks", "--models", tmp_path, "--out", tmp_path / "m.npy"),
                tmp_path / "manifest.json")


def test_generate_manifest_missing_field(tmp_path, capsys):
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "attt2m-manifest", "version": 1}))
    check_error(*run_cli(capsys, "generate", "a person walks", "--models", tmp_path, "--out", tmp_path / "m.npy"),
                tmp_path / "manifest.json", "missing")


def test_generate_missing_checkpoint(tmp_path, capsys):
    check_error(*run_cli(capsys, "generate", "a person walks", "--gpt", tmp_path / "nogpt", "--vq", tmp_path / "novq",
                         "--out", tmp_path / "m.npy"), tmp_path / "nogpt")


def test_generate_corrupt_checkpoint(tmp_path, capsys):
    ck = corrupt_ckpt(tmp_path / "gpt")
    check_error(*run_cli(capsys, "generate", "a person walks", "--gpt", tmp_path / "gpt", "--vq", tmp_path / "gpt",
                         "--out", tmp_path / "m.npy"), ck)


@pytest.mark.parametrize("flag,value", [("--variety", "abc"), ("--variety", "0"), ("--variety", "-0.5"),
                                        ("--variety", "nan"), ("--variety", "inf"), ("--temperature", "x1")])
def test_generate_bad_variety(tmp_path, capsys, flag, value):
    """--variety (and its old name --temperature) refuses what is not a finite number > 0, before any model loads."""
    rc, err = run_cli(capsys, "generate", "a person walks", "--models", tmp_path / "nomodels", flag, value,
                      "--out", tmp_path / "m.json")
    check_error(rc, err, flag, value)
    assert "sampling temperature" in err and not (tmp_path / "m.json").exists()


# ---------- evaluate ----------
def test_evaluate_missing_evaluator(tmp_path, capsys):
    check_error(*run_cli(capsys, "evaluate", "run", "--data", tmp_path / "nodata", "--evaluator", tmp_path / "ev.pt",
                         "--out", tmp_path / "eval"), tmp_path / "ev.pt")


def test_evaluate_corrupt_evaluator(tmp_path, capsys):
    root = tiny_dataset(tmp_path / "d", corrupt=False)
    ev = corrupt_ckpt(tmp_path / "ev")
    check_error(*run_cli(capsys, "evaluate", "run", "--data", root, "--evaluator", ev, "--out", tmp_path / "eval",
                         "--quiet"), ev)


# ---------- export ----------
def test_export_missing_checkpoint(tmp_path, capsys):
    check_error(*run_cli(capsys, "export", "--gpt", tmp_path / "nogpt", "--out", tmp_path / "models"), tmp_path / "nogpt")


def test_export_corrupt_checkpoint(tmp_path, capsys):
    ck = corrupt_ckpt(tmp_path / "gpt")
    check_error(*run_cli(capsys, "export", "--gpt", tmp_path / "gpt", "--vq", tmp_path / "gpt",
                         "--out", tmp_path / "models"), ck)
    assert not (tmp_path / "models" / "manifest.json").exists()


# ---------- the real console script ----------
def test_console_script_prints_no_traceback(tmp_path):
    exe = Path(sys.executable).with_name("attt2m")
    if not exe.is_file():
        pytest.skip(f"console script {exe} not installed (pip install -e python)")
    f = corrupt_npy(tmp_path / "m.npy")
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    p = subprocess.run([str(exe), "viz", str(f), "--out", str(tmp_path / "o.png")], capture_output=True, text=True,
                       env=env, timeout=120)
    check_error(p.returncode, p.stderr, f)
