"""Data-parallel training: the EMA codebook's all-reduce under gloo, and `torchrun --nproc_per_node 2`
of the training CLI for a few steps (CPU, gloo)."""
import gc
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from attt2m.training import cli, loop
from attt2m.models.vqvae import QuantizeEMAReset
from train_helpers import write_dataset

torch.set_num_threads(1)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def setup_quantizer(seed=0):
    g = torch.Generator().manual_seed(seed)
    q = QuantizeEMAReset(K=8, dim=4, decay=0.9).train()
    q.codebook.copy_(torch.randn(8, 4, generator=g))
    q.code_sum.copy_(q.codebook * 50)
    q.code_count.fill_(50.0)                              # every code alive: no reset happens
    q.initted.fill_(True)
    x = torch.randn(64, 4, generator=g)
    return q, x


def _worker(rank, port, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.set_num_threads(1)
    q, x = setup_quantizer()
    q(x[rank::2])                                          # each rank sees half of the batch
    torch.save(q.codebook.clone(), f"{out}/cb{rank}.pt")
    dist.destroy_process_group()


def test_ema_update_is_summed_over_ranks(tmp_path):
    mp.spawn(_worker, args=(free_port(), str(tmp_path)), nprocs=2, join=True)
    q, x = setup_quantizer()
    q(x)                                                   # one process, the whole batch
    for r in (0, 1):
        torch.testing.assert_close(torch.load(tmp_path / f"cb{r}.pt"), q.codebook, atol=1e-6, rtol=1e-6)


def _train_worker(rank, port, data, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.set_num_threads(1)
    gc.disable()                                           # only the code under test collects
    destroy, alive = dist.destroy_process_group, []

    def recording_destroy(*a, **k):
        alive.append(sum(isinstance(o, torch.nn.parallel.DistributedDataParallel) for o in gc.get_objects()))
        destroy(*a, **k)

    dist.destroy_process_group = recording_destroy
    code = cli.main(["vq", "--data", data, "--out", f"{out}/run", "--preset", "tiny", "--set", "steps=2",
                     "--set", "decoder_steps=1"])
    Path(f"{out}/alive{rank}.txt").write_text(f"{code} {alive}")


def test_ddp_wrappers_are_freed_before_the_group(tmp_path):
    """The trainer and its DDP wrappers sit in reference cycles; left to the interpreter's exit they
    outlive the process group, and a gloo process could abort there ("terminate called without an
    active exception"). `attt2m train` frees them before it destroys the group."""
    data = write_dataset(tmp_path / "ds")
    mp.spawn(_train_worker, args=(free_port(), str(data), str(tmp_path)), nprocs=2, join=True)
    for r in (0, 1):
        assert (tmp_path / f"alive{r}.txt").read_text() == "0 [0]"


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None, reason="no torchrun")
@pytest.mark.parametrize("stage", ["vq", "gpt"])
def test_torchrun_two_processes(stage, tmp_path):
    data = write_dataset(tmp_path / "ds")
    extra, n = ["--set", "decoder_steps=2"], 5                # vq: 3 steps, then 2 of the decoder alone (re-wrapped DDP)
    if stage == "gpt":
        assert cli.main(["vq", "--data", str(data), "--out", str(tmp_path / "vq"), "--preset", "tiny", "--set", "steps=2"]) == 0
        extra, n = ["--vq", str(tmp_path / "vq")], 3
    out = tmp_path / "ddp"
    cmd = [str(Path(sys.executable).parent / "torchrun"), "--nproc_per_node", "2", "--master_port", str(free_port()),
           "-m", "attt2m.cli", "train", stage, "--data", str(data), "--out", str(out), "--preset", "tiny",
           "--set", "steps=3", *extra]
    r = subprocess.run(cmd, env={**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"},
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == n and ck["world_size"] == 2
    steps = [m["step"] for m in loop.read_jsonl(out / "metrics.jsonl") if m["split"] == "train"]
    assert steps == list(range(1, n + 1))                  # one writer (rank 0)
