"""The turn stage (`TrainConfig.turn`): between pretraining and fine-tuning it trains the turn's own crop ViT and
head alone on twist's before/after pictures; nothing else changes, pretraining does not depend on it, fine-tuning
starts from it, and a finished one is not trained again."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from test_train_helpers import tiny_train_config

from midas.errors import ConfigError
from midas.train import train
from midas.train.stages import plan_stages
from midas.train.turn_stage import TURN_MODULES


@pytest.fixture(scope="module")
def twist_data(tmp_path_factory) -> str:
    """Four real T9 twist episodes and four rotate ones (the stages before and after read both)."""
    from midas.bench import make_env
    from midas.data.generate import run_episode
    from midas.data.manifest import Manifest, write_manifest
    from midas.data.writer import ShardWriter

    root = tmp_path_factory.mktemp("twist")
    manifest = Manifest(origin={"kind": "test"})
    for k, task in enumerate(("twist", "rotate")):
        env, writer = make_env(task, "L1"), ShardWriter(root / f"shard-000-{k:05d}.h5", 4)
        try:
            for seed in range(4):
                episode = run_episode(env, task, "train", seed)
                assert episode is not None
                writer.add(episode)
        finally:
            env.close()
        manifest.shards.append(writer.close())
    write_manifest(str(root), manifest)
    return str(root)


def _config(data: str, out, turn_steps: int):
    return tiny_train_config(
        data,
        out,
        pretrain_steps=2,
        finetune_steps=2,
        data=dict(path=data, val_fraction=0.0, workers=0),
        policy=dict(turn_weight=1.0, turn_inject=True, turn_features="own"),
        optim=dict(lr=3e-3, min_lr=1e-5, warmup_fraction=0.1, batch_size=2),
        turn=dict(steps=turn_steps, batch_size=2, lr=1e-2),
    )


def test_the_turn_stage_trains_the_turn_modules_alone_between_pretraining_and_fine_tuning(twist_data, tmp_path, capsys):
    with pytest.raises(ConfigError, match="policy.turn_features=own"):
        tiny_train_config(twist_data, tmp_path / "x", turn=dict(steps=3))
    config = _config(twist_data, tmp_path / "run", turn_steps=3)
    assert [(s.name, s.init) for s in plan_stages(config)] == [
        ("pretrain", None),
        ("turn", "previous"),
        ("finetune", "previous"),
    ]
    train(config)
    run = tmp_path / "run"
    pre, turned = (load_file(run / s / "final" / "model.safetensors") for s in ("pretrain", "turn"))
    moved = {k for k in pre if not torch.equal(pre[k], turned[k])}
    assert moved and all(k.startswith(TURN_MODULES) for k in moved)  # the turn's modules, and only they, learnt
    assert any(k.startswith("turn_vit.") for k in moved) and any(k.startswith("turn_head.") for k in moved)
    records = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    turn = [r for r in records if r["stage"] == "turn"]
    assert [r["step"] for r in turn] == [1, 2, 3] and all(np.isfinite(r["turn_loss"]) for r in turn)
    assert [r["stage"] for r in records if r["stage"] != "turn"][:1] == ["pretrain"]  # the earlier records kept
    assert (run / "finetune" / "final" / "model.safetensors").is_file()

    # Pretraining reads nothing of the turn stage: the same run without it pretrains the same weights.
    train(_config(twist_data, tmp_path / "plain", turn_steps=0))
    plain = load_file(tmp_path / "plain" / "pretrain" / "final" / "model.safetensors")
    assert all(torch.equal(plain[k], pre[k]) for k in pre)
    # A finished turn stage is not trained again on resume.
    capsys.readouterr()
    train(_config(twist_data, run, turn_steps=3), resume=True)
    assert "stage turn already finished" in capsys.readouterr().err
    assert load_file(run / "turn" / "final" / "model.safetensors").keys() == turned.keys()
