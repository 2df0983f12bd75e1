"""`midas eval` / `midas compare` registration and handlers, the policy adapters, and the VIMA-Bench backend."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from midas.evaluate.cli import add_eval_commands
from midas.evaluate.policies import (
    ActionError,
    LoopedBatchAgent,
    OracleAgent,
    PolicySpec,
    RandomAgent,
    as_batch_agent,
    parse_policy_spec,
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="midas")
    add_eval_commands(parser.add_subparsers(dest="cmd", required=True))
    return parser


def test_eval_arguments() -> None:
    args = _parser().parse_args(["eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1,T3",
                                 "--episodes-per-task", "5", "--workers", "2", "--out", "x", "--videos", "1"])  # fmt: skip
    assert (args.policy, args.checkpoint, args.partition, args.tasks, args.episodes_per_task, args.workers, args.videos) == (
        "oracle", None, "L1", ["T1", "T3"], 5, 2, 1)  # fmt: skip
    with pytest.raises(SystemExit):
        _parser().parse_args(["eval", "--policy", "oracle", "--checkpoint", "d", "--out", "x"])  # one policy only
    with pytest.raises(SystemExit):
        _parser().parse_args(["eval", "--out", "x"])  # a policy is required


def test_eval_command_runs_and_returns_zero(tmp_path, capsys) -> None:
    args = _parser().parse_args(["eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1", "--episodes-per-task", "2",
                                 "--workers", "0", "--out", str(tmp_path / "run"), "--videos", "0", "--quiet"])  # fmt: skip
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "L1" in out and "1/1 tasks" in out and "(paper reference over the same 1 tasks: 98.5%)" in out
    assert (tmp_path / "run" / "results.md").is_file()
    args = _parser().parse_args(
        ["compare", str(tmp_path / "run"), str(tmp_path / "run"), "--out", str(tmp_path / "cmp.md")]
    )
    assert args.func(args) == 0
    assert "| L1 | T1 visual_manipulation |" in (tmp_path / "cmp.md").read_text()


def test_policy_specs() -> None:
    assert parse_policy_spec("oracle") == PolicySpec("oracle")
    assert isinstance(parse_policy_spec("random").build(), RandomAgent)
    assert parse_policy_spec(RandomAgent).kind == "factory"
    with pytest.raises(FileNotFoundError):
        parse_policy_spec("/definitely/not/a/checkpoint")


class _Single:
    def __init__(self) -> None:
        self.seed = None

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        if meta_info["seed"] == 2:
            raise KeyError("no such asset")
        self.seed = meta_info["seed"]

    def act(self, obs: dict) -> dict:
        return {"seed": self.seed, "obs": obs["x"]}


def test_looping_adapter_keeps_one_state_per_slot_and_contains_errors() -> None:
    policy = as_batch_agent(_Single())
    assert isinstance(policy, LoopedBatchAgent)
    policy.reset_batch([("p", {}, {"seed": 1}), ("p", {}, {"seed": 2}), ("p", {}, {"seed": 3})])
    out = policy.act_batch([{"x": 10}, {"x": 20}, None])
    assert out[0] == {"seed": 1, "obs": 10}
    assert isinstance(out[1], ActionError) and "KeyError" in out[1].reason and "policy.reset raised" in out[1].reason
    assert out[2] is None
    assert policy.act_batch([None, None, {"x": 30}]) == [None, None, {"seed": 3, "obs": 30}]
    assert as_batch_agent(RandomAgent()).__class__ is RandomAgent  # already batched: used as is
    with pytest.raises(TypeError):
        as_batch_agent(object())


def test_random_policy_is_per_episode_reproducible_and_in_bounds() -> None:
    meta = {"seed": 7, "action_bounds": {"low": [0.25, -0.5], "high": [0.75, 0.5]}}
    a, b = RandomAgent(), RandomAgent()
    a.reset_batch([("", {}, dict(meta, seed=5)), ("", {}, meta)])
    b.reset("", {}, meta)  # the same episode alone, unbatched
    act_a = a.act_batch([{}, {}])[1]
    act_b = b.act({})
    for key in act_a:
        np.testing.assert_array_equal(act_a[key], act_b[key])
    assert 0.25 <= act_a["pose0_position"][0] <= 0.75 and -0.5 <= act_a["pose1_position"][1] <= 0.5
    assert np.linalg.norm(act_a["pose1_rotation"]) == pytest.approx(1.0, abs=1e-6)


def test_oracle_needs_bound_envs() -> None:
    class Env:
        def oracle_action(self) -> dict:
            return {"ok": 1}

    oracle = OracleAgent()
    with pytest.raises(RuntimeError, match="bind_envs"):
        oracle.reset_batch([("", {}, {})])
    oracle.bind_envs([Env(), Env()])
    oracle.reset_batch([("", {}, {}), ("", {}, {})])
    assert oracle.act_batch([{}, None]) == [{"ok": 1}, None]


def test_importing_the_policy_leaves_hf_hub_offline_alone() -> None:
    """The LM loads with local_files_only; the process-wide switch would leak into the host program and its
    subprocesses."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE")}
    code = (
        "import os; from midas.policy.prompt_tokenizer import PromptTokenizer, minilm_path; "
        "PromptTokenizer(str(minilm_path())); print(os.environ.get('HF_HUB_OFFLINE'))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == "None"
