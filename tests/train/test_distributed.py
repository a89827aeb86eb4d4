"""torchrun with 2 CPU processes (gloo): training runs and both ranks end with identical weights."""

import os
import subprocess
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file

WORKER = Path(__file__).with_name("ddp_worker.py")


def test_torchrun_two_processes_hold_identical_weights(tmp_path, make_config):
    config = make_config([
        {"name": "joint", "kind": "joint", "data": "synthdrive", "train_clips": 2, "steps": 2, "batch_size": 1},
    ])
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MASTER_ADDR": "127.0.0.1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
         str(WORKER), config, str(out)],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    a, b = load_file(str(out / "rank0.safetensors")), load_file(str(out / "rank1.safetensors"))
    # parameters are all-reduced every step; batch-norm running statistics are per rank between
    # steps (DDP broadcasts rank 0's at every forward, and rank 0 writes the checkpoint)
    params = [k for k in a if "running_" not in k and "num_batches_tracked" not in k]
    assert len(params) > 100
    for k in params:
        assert torch.equal(a[k], b[k]), k
    assert (out / "model.safetensors").is_file()
    # the weights moved away from their seeded initialisation: the step was taken on both ranks
    from deepv2cd.train import load_config

    cfg = load_config(config)
    torch.manual_seed(cfg.seed)
    from deepv2cd.models import DeepV2cD

    init = DeepV2cD(cfg.model_config()).state_dict()
    assert any(not torch.equal(init[k], a[k]) for k in params)
