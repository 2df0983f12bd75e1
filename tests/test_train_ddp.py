"""Two CPU processes with gloo: DDP keeps parameters identical across ranks; only rank 0 writes."""

from __future__ import annotations

import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file, save_file
from test_train_helpers import tiny_train_config, write_tiny_dataset

from midas.train.loop import Trainer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, data: str, out: str) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank)
    )
    torch.set_num_threads(1)
    cfg = tiny_train_config(data, os.path.join(out, "run"), pretrain_steps=2, finetune_steps=2)
    trainer = Trainer(cfg)
    trainer.run()
    assert trainer.policy is not None
    save_file(
        {k: v.contiguous() for k, v in trainer.policy.state_dict().items() if "prompt_encoder.lm." not in k},
        os.path.join(out, f"rank{rank}.safetensors"),
    )


@pytest.mark.slow  # ~60 s on two shared cores: two spawned interpreters each import torch + the LM
def test_ddp_two_gloo_processes_identical_parameters(tmp_path):
    data = write_tiny_dataset(tmp_path / "data")
    mp.spawn(_worker, args=(2, _free_port(), data, str(tmp_path)), nprocs=2, join=True)
    a, b = load_file(tmp_path / "rank0.safetensors"), load_file(tmp_path / "rank1.safetensors")
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert (tmp_path / "run" / "finetune" / "final" / "model.safetensors").is_file()
    steps = [ln for ln in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines() if '"loss"' in ln]
    assert len(steps) == 4  # rank 0 alone logs: 2 pretrain + 2 finetune steps
