"""End-to-end training on a tiny on-disk dataset: stages, falling loss, checkpoints, clear failures."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import torch
from test_train_helpers import kill_after_step_code, tiny_train_config, write_tiny_dataset

from midas.data.format import DatasetError
from midas.data.reader import TrajectoryDataset
from midas.errors import ConfigError
from midas.policy.model import Policy
from midas.train import TrainConfig, train
from midas.train.dataset import Collator
from midas.train.loop import Trainer
from midas.train.stages import UNREAD_FIELDS, plan_stages


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> str:
    return write_tiny_dataset(tmp_path_factory.mktemp("data"))


def _records(out: Path) -> list[dict]:
    return [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines() if ln.strip()]


def test_pretrain_then_finetune_loss_falls(data, tmp_path):
    cfg = tiny_train_config(
        data,
        tmp_path / "run",
        pretrain_steps=12,
        finetune_steps=12,
        policy=dict(dropout=0.0),
        log=dict(eval_every=6, checkpoint_every=6),
    )
    final = train(cfg)
    assert final == tmp_path / "run" / "finetune" / "final"
    assert (final / "model.safetensors").is_file() and (final / "train_config.json").is_file()
    assert TrainConfig.load(final / "train_config.json") == cfg
    Policy.from_pretrained(final)
    recs = _records(tmp_path / "run")
    assert not any("match_loss" in r for r in recs)  # matching is off by default
    for stage in ("pretrain", "finetune"):
        losses = [r["loss"] for r in recs if r["stage"] == stage and "loss" in r]
        assert len(losses) == 12
        assert sum(losses[-3:]) / 3 < sum(losses[:3]) / 3, (stage, losses)
        assert any("val_loss" in r for r in recs if r["stage"] == stage)
        assert (tmp_path / "run" / stage / "best" / "model.safetensors").is_file()
    # Each task's validation loss too. Validation reads one batch (the first 4 held-out 2-step trajectories), so
    # val_loss is the tasks' losses weighted by how many of the 4 each task has.
    val = TrajectoryDataset(data, None, "val", val_fraction=cfg.data.val_fraction)
    assert cfg.log.val_batches == 1 and len(val) >= cfg.optim.batch_size
    held = Counter(val.record(i).task for i in range(cfg.optim.batch_size))
    assert len(held) == 2
    for r in (r for r in recs if "val_loss" in r):
        by_task = {k.removeprefix("val_loss/"): v for k, v in r.items() if k.startswith("val_loss/")}
        assert set(by_task) == set(held)
        weighted = sum(by_task[t] * n for t, n in held.items()) / sum(held.values())
        assert weighted == pytest.approx(r["val_loss"], rel=1e-5)
    # and the last record's per-task figures are the final weights' losses on each task's trajectories
    last = [r for r in recs if "val_loss" in r][-1]
    assert (last["stage"], last["step"]) == ("finetune", 12)
    policy, collator = Policy.from_pretrained(final).eval(), Collator(cfg)
    for task in held:
        batch = collator([val[i] for i in range(cfg.optim.batch_size) if val.record(i).task == task])
        with torch.no_grad():
            assert float(policy(batch).loss) == pytest.approx(last[f"val_loss/{task}"], rel=1e-5)


def _run_cli(cfg: TrainConfig, tmp_path: Path, resume: bool, kill_after: int | None = None) -> int:
    path = tmp_path / "cfg.json"
    cfg.save(path)
    code = kill_after_step_code(kill_after) if kill_after is not None else ""
    code += (
        "import sys, torch; torch.set_num_threads(1); from midas.train import TrainConfig, train; "
        f"train(TrainConfig.load({str(path)!r}), resume={resume})"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    return proc.returncode if proc.returncode == 0 or proc.returncode == -9 else pytest.fail(proc.stderr[-3000:])


def test_resume_after_sigkill_reproduces_loss_curve(data, tmp_path):
    """Dropout on, so the torch RNG state must be restored too; killed mid-way through pretraining."""
    ref = tiny_train_config(data, tmp_path / "ref", pretrain_steps=6, finetune_steps=2)
    train(ref)
    cut = tiny_train_config(data, tmp_path / "cut", pretrain_steps=6, finetune_steps=2)
    assert _run_cli(cut, tmp_path, False, kill_after=3) == -9  # killed after step 3; checkpoint at 2
    assert not (tmp_path / "cut" / "pretrain" / "final").exists()
    train(cut, resume=True)

    def strip(recs: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if k not in ("samples_per_s", "data_wait_frac")} for r in recs]

    assert strip(_records(tmp_path / "cut")) == strip(_records(tmp_path / "ref"))


def test_mismatched_config_and_existing_run_refused(data, tmp_path):
    cfg = tiny_train_config(data, tmp_path / "run", pretrain_steps=2, finetune_steps=0, finetune=dict(enabled=False))
    train(cfg)
    with pytest.raises(ConfigError, match="--resume"):
        train(cfg)
    other = tiny_train_config(
        data,
        tmp_path / "run",
        pretrain_steps=2,
        finetune=dict(enabled=False),
        optim=dict(lr=1e-3, min_lr=1e-5, warmup_fraction=0.1, batch_size=4),
    )
    with pytest.raises(ConfigError, match=r"optim\.lr: checkpoint 0\.003 vs requested 0\.001"):
        train(other, resume=True)


def test_a_pretraining_stage_reads_none_of_its_unread_fields(data, tmp_path, capsys):
    """UNREAD_FIELDS is a promise rows rely on when they borrow a stage (midas.experiments.borrow): change every
    field it names for `pretrain` and the stage's weights are the same bit for bit; a run then resumes its finished
    pretraining under another fine-tuning section instead of refusing it."""
    import torch
    from safetensors.torch import load_file

    a = tiny_train_config(data, tmp_path / "a", pretrain_steps=3, finetune_steps=2)
    b = tiny_train_config(
        data,
        tmp_path / "b",
        pretrain=dict(steps=3, two_step=True, two_step_steps=1),
        finetune=dict(enabled=False, steps=5, modified_ft_prob=0.5, inverse_dynamics_prob=0.5),
    )
    # (the turn stage's fields are exercised in tests/test_train_turn_stage.py, on real twist data)
    assert {"finetune", "turn", "pretrain.two_step", "pretrain.two_step_steps"} == UNREAD_FIELDS["pretrain"]
    train(a)
    train(b)
    wa, wb = (load_file(tmp_path / r / "pretrain" / "final" / "model.safetensors") for r in "ab")
    assert wa.keys() == wb.keys() and all(torch.equal(wa[k], wb[k]) for k in wa)
    capsys.readouterr()
    then_finetune = tiny_train_config(
        data, tmp_path / "b", finetune_steps=2, pretrain=dict(steps=3, two_step=True, two_step_steps=1)
    )
    train(then_finetune, resume=True)
    err = capsys.readouterr().err
    assert "stage pretrain already finished" in err and "stage pretrain2 already finished" in err
    assert (tmp_path / "b" / "finetune" / "final" / "model.safetensors").is_file()


def test_missing_or_corrupted_dataset_is_clear(data, tmp_path):
    with pytest.raises(DatasetError, match="does not exist"):
        train(tiny_train_config(str(tmp_path / "nope"), tmp_path / "a"))
    bad = tmp_path / "bad"
    shutil.copytree(data, bad)
    shard = sorted(bad.glob("shard-*.h5"))[0]
    shard.write_bytes(shard.read_bytes()[:1000])
    with pytest.raises(DatasetError, match=shard.name):
        train(tiny_train_config(str(bad), tmp_path / "b"))
    assert not (tmp_path / "b" / "pretrain").exists()


def test_two_step_pretraining_keeps_only_object_encoder(data, tmp_path):
    import torch

    cfg = tiny_train_config(
        data,
        tmp_path / "run",
        pretrain_steps=2,
        finetune_steps=1,
        pretrain=dict(steps=2, two_step=True, two_step_steps=2, augment=True),
    )
    train(cfg)
    first_dir = tmp_path / "run" / "pretrain" / "final"
    assert (tmp_path / "run" / "pretrain2" / "final").is_dir() and (tmp_path / "run" / "finetune" / "final").is_dir()
    first = Policy.from_pretrained(first_dir)
    stage = next(s for s in plan_stages(cfg) if s.name == "pretrain2")
    start = Trainer(cfg)._build_policy(stage, first_dir, 1)
    for name, p in first.object_encoder.state_dict().items():
        assert torch.equal(p, start.object_encoder.state_dict()[name]), name
    assert not torch.equal(start.decoder.blocks[0].attn.q.weight, first.decoder.blocks[0].attn.q.weight)
    assert not torch.equal(start.heads[0][0].weight, first.heads[0][0].weight)


def test_the_sample_cache_changes_no_loss_and_keeps_its_budget(data, tmp_path):
    """Several epochs with decoded samples held in memory train exactly as reading every sample from disk: the
    cache hands out samples that nothing downstream writes into (Modified FT and the pretraining rewrite, in both
    stages, run on them every epoch)."""
    from midas.data.reader import TrajectoryDataset, sample_nbytes

    kw = dict(
        pretrain_steps=8,
        finetune_steps=8,
        finetune=dict(modified_ft_prob=0.5, inverse_dynamics_prob=0.5),
        log=dict(eval_every=4),
    )
    train(tiny_train_config(data, tmp_path / "disk", **kw))
    train(tiny_train_config(data, tmp_path / "cached", data=dict(cache_gb=1.0), **kw))
    losses = lambda run: [(r["step"], r.get("loss"), r.get("val_loss")) for r in _records(run)]  # noqa: E731
    assert losses(tmp_path / "cached") == losses(tmp_path / "disk")
    one = sample_nbytes(TrajectoryDataset(data)[0])
    ds = TrajectoryDataset(data, cache_bytes=int(2.5 * one))
    first = [ds[i] for i in range(len(ds))]
    assert 0 < ds.cached_bytes <= 2.5 * one and len(ds._cache) == 2  # only what fits is kept
    assert ds[0] is first[0] and ds[5] is not first[5]


def test_the_sample_cache_needs_the_loader_in_process(data, tmp_path):
    with pytest.raises(ConfigError, match="data.cache_gb=1 needs data.workers=0"):
        tiny_train_config(data, tmp_path / "run", data=dict(cache_gb=1.0, workers=2)).validate()


def test_the_cli_fine_tunes_from_scratch_only_when_asked(data, tmp_path, capsys):
    """`midas train` with pretraining disabled is the w/o Pretrain recipe (fine-tuning from scratch); `midas finetune`
    without --init is refused in one line, so a forgotten checkpoint never trains from scratch by accident."""
    from midas.cli import main

    path = tmp_path / "cfg.json"
    tiny_train_config(data, tmp_path / "run", finetune_steps=2).save(path)
    assert main(["finetune", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("midas finetune: error: --init CKPT") and len(err.splitlines()) == 1
    assert not (tmp_path / "run").exists()
    assert main(["train", "--config", str(path), "--override", "pretrain.enabled=false"]) == 0
    assert (tmp_path / "run" / "finetune" / "final" / "model.safetensors").is_file()
    assert not (tmp_path / "run" / "pretrain").exists()


def test_the_matching_loss_trains_beside_the_action_loss_and_is_logged_apart(data, tmp_path):
    cfg = tiny_train_config(data, tmp_path / "run", pretrain_steps=3, finetune_steps=1, policy=dict(match_weight=1.0))
    train(cfg)
    recs = [r for r in _records(tmp_path / "run") if "loss" in r]
    pretrain = [r for r in recs if r["stage"] == "pretrain"]
    # Inverse dynamics names every frame object's table slot, so each pretraining step has matching targets.
    assert len(pretrain) == 3 and all(0.0 <= r["match_accuracy"] <= 1.0 and r["match_loss"] > 0 for r in pretrain)
    policy = Policy.from_pretrained(tmp_path / "run" / "pretrain" / "final")
    assert policy.match_head is not None and policy.config.match_weight == 1.0


def test_the_stages_share_one_dataset_and_its_sample_cache(data, tmp_path, monkeypatch):
    """Pretraining and fine-tuning read the same trajectories through one TrajectoryDataset pair: a dataset per
    stage kept a second sample cache of the same samples (data.cache_gb twice over) and re-read from disk in
    fine-tuning what pretraining had cached."""
    from midas.train.loop import Trainer

    made = []
    real = Trainer._loaders_base
    monkeypatch.setattr(Trainer, "_loaders_base", lambda self, tasks: made.append(real(self, tasks)) or made[-1])
    trainer = Trainer(
        tiny_train_config(data, tmp_path / "run", pretrain_steps=2, finetune_steps=2, data=dict(cache_gb=1.0))
    )
    trainer.run()
    assert len(made) == 1 and made[0][0].cached_bytes > 0


def test_training_returns_freed_memory_every_trim_interval(data, tmp_path, monkeypatch):
    """glibc keeps the holes of a step's variable-size tensors in its heap (11 MB a step on the full suite,
    docs/training.md); the trainer trims it every `memory.TRIM_EVERY` optimizer steps of each stage."""
    from midas.train import memory

    calls = []
    monkeypatch.setattr(memory, "TRIM_EVERY", 2)
    monkeypatch.setattr(memory, "release_freed_memory", lambda: calls.append(1) or True)
    Trainer(tiny_train_config(data, tmp_path / "run", pretrain_steps=4, finetune_steps=5)).run()
    assert len(calls) == 2 + 2  # pretraining steps 2 and 4, fine-tuning steps 2 and 4


def test_release_freed_memory_trims_where_glibc_offers_it():
    import ctypes.util

    from midas.train import memory

    has_glibc = ctypes.util.find_library("c") is not None and sys.platform.startswith("linux")
    assert memory.release_freed_memory() is has_glibc
