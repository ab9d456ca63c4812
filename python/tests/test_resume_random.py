"""A training run SIGKILLed at a random step (ATTT2M_KILL_AT_STEP, drawn from RESUME_SEED, default 0,
so a failure is reproducible) resumes and reaches the same loss curve and weights as the
uninterrupted run with the same seed. test_train.py covers one fixed step (7); this draws the step,
including steps before the first checkpoint and right on a checkpoint."""
import os
import random
import signal
import subprocess
import sys

import pytest
import torch

from attt2m.training import cli, loop
from train_helpers import write_dataset

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
STEPS = 9
SEED = int(os.environ.get("RESUME_SEED", "0"))
KILL_STEPS = random.Random(SEED).sample(range(1, STEPS), 2)     # ckpt_every is 2 in the tiny preset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("ds"))


@pytest.fixture(scope="module")
def runs(data, tmp_path_factory):
    """The uninterrupted runs: vq, and gpt on that vq."""
    root = tmp_path_factory.mktemp("full")
    common = ["--data", str(data), "--preset", "tiny", "--set", f"steps={STEPS}", "--threads", "1"]
    assert cli.main(["vq", *common, "--out", str(root / "vq")]) == 0
    assert cli.main(["gpt", *common, "--vq", str(root / "vq"), "--out", str(root / "gpt")]) == 0
    return root, common


def losses(run):
    return [(m["step"], m["split"], m["loss"]) for m in loop.read_jsonl(run / "metrics.jsonl")]


@pytest.mark.parametrize("stage", ["vq", "gpt"])
@pytest.mark.parametrize("kill_at", KILL_STEPS)
def test_killed_at_a_random_step_resumes_to_the_same_curve(stage, kill_at, runs, tmp_path):
    root, common = runs
    extra = ["--vq", str(root / "vq")] if stage == "gpt" else []
    out = tmp_path / stage
    args = [sys.executable, "-m", "attt2m.cli", "train", stage, *common, *extra, "--out", str(out)]
    r = subprocess.run(args, env={**ENV, "ATTT2M_KILL_AT_STEP": str(kill_at)}, capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGKILL, f"RESUME_SEED={SEED} kill_at={kill_at}: {r.stderr[-2000:]}"
    saved = (kill_at // 2) * 2                                       # the last checkpoint before the kill
    if saved:
        assert torch.load(out / "ckpt.pt", weights_only=False)["step"] == saved
    else:
        assert not (out / "ckpt.pt").exists()
    assert cli.main([stage, *common, *extra, "--out", str(out)]) == 0
    full = root / stage
    assert losses(out) == losses(full), f"RESUME_SEED={SEED} kill_at={kill_at}"   # bit-identical floats
    a = torch.load(full / "ckpt.pt", weights_only=False)["model"]
    b = torch.load(out / "ckpt.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
