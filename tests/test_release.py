"""`midas experiment release`: a row's final checkpoint becomes config.json + model.safetensors without the prompt
LM, plus a model card from the row's data, and reloads as the same policy; a run without a final checkpoint or
results, or with results measured on another checkpoint, is refused in one line with a non-zero exit."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from safetensors.torch import load_file

from midas.cli import main
from midas.contract import EVAL_SEED_BASE, RULES_VERSION, SCENE_VERSION
from midas.evaluate.episode_log import policy_fingerprint
from midas.evaluate.lockstep import episode_record
from midas.evaluate.policies import PolicySpec
from midas.evaluate.results import build_results
from midas.evaluate.suites import EvalItem, plan
from midas.experiments.catalog import STORE_ENV
from midas.experiments.release import RELEASE_DIR
from midas.policy.config import PRESETS
from midas.policy.model import LM_PREFIX, Policy

NAME = "full_row"


@pytest.fixture
def layout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """experiments/ with a stored scale and one row, run from `tmp_path` (the CLI reads ./experiments)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(STORE_ENV, raising=False)
    root = tmp_path / "experiments"
    (root / "configs").mkdir(parents=True)
    scale = {"store": str(tmp_path / "store"),
             "data": {"partition": "train", "tasks": ["visual_manipulation", "rotate"], "episodes_per_task": 7, "workers": 1},
             "train": {"policy": "2M", "optim": {"batch_size": 4}, "pretrain": {"steps": 5}, "finetune": {"steps": 9}},
             "eval": {"partition": "all", "tasks": "all", "episodes_per_task": 2, "workers": 1, "videos_per_task": 0}}  # fmt: skip
    (root / "full.yaml").write_text(yaml.safe_dump(scale))
    row = {"description": "a stand-in row", "scale": "full", "paper_row": "MIDAS w/ Pretrain", "overrides": []}
    (root / "configs" / f"{NAME}.yaml").write_text(yaml.safe_dump(row))
    return tmp_path


def _final(base: Path) -> Path:
    return base / "store" / "full" / "runs" / NAME / "finetune" / "final"


def _train_stand_in(base: Path) -> Policy:
    """A random-weights 2M policy where the trainer leaves a finished fine-tune stage (frozen LM not stored)."""
    torch.manual_seed(0)
    policy = Policy(replace(PRESETS["2M"]), load_lm=False)
    policy.save_pretrained(_final(base), include_prompt_lm=False)
    return policy


def _write_results(
    base: Path,
    checkpoint: Path,
    out: Path | None = None,
    backend: str = "midas",
    episodes: int = 2,
    succeeds: Callable[[EvalItem], bool] = lambda it: it.index == 0,
    seed_base: int = EVAL_SEED_BASE,
) -> None:
    """results.json of `checkpoint` (the row's, unless `out` names another folder) as `midas eval` writes it."""
    cells, items = plan("all", None, episodes, seed_base, 0)
    rows = [episode_record(it, "success" if succeeds(it) else "step limit", "") for it in items]
    settings = {"policy": f"checkpoint:{checkpoint}", "policy_fingerprint": policy_fingerprint(PolicySpec("checkpoint", checkpoint=str(checkpoint))),
                "partition": "all", "episodes_per_task": episodes, "seed_base": seed_base, "git_commit": "abc1234",
                "scene_version": SCENE_VERSION, "rules_version": RULES_VERSION, "backend": backend, "pure_text": False, "step_cap": "env",
                "segmentation": "ground truth"}  # fmt: skip
    out = out or base / "experiments" / "results" / NAME
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(build_results(cells, rows, settings, {})))
    (out / "command.txt").write_text(
        f"midas experiment run {NAME}\n# wall time 1.0 min in 1 session(s): data 1.0 min\n"
    )


def test_release_strips_the_lm_writes_a_card_and_reloads_as_the_same_policy(layout: Path) -> None:
    policy = _train_stand_in(layout)
    _write_results(layout, _final(layout))
    out = layout / RELEASE_DIR
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "checksums.json", "config.json", "model.safetensors"]
    assert sum(p.stat().st_size for p in out.iterdir()) < 25 * 2**20
    state = load_file(out / "model.safetensors")
    assert not [k for k in state if k.startswith(LM_PREFIX)]
    reloaded = Policy.from_pretrained(out)
    assert reloaded.config == policy.config
    own = {k: v for k, v in policy.state_dict().items() if not k.startswith(LM_PREFIX)}
    assert state.keys() == own.keys() and all(torch.equal(state[k], own[k]) for k in own)
    card = (out / "README.md").read_text()
    assert "7 oracle demonstrations per task, `train` partition, 2 tasks: T1 visual_manipulation, T3 rotate." in card
    assert "pretrain 5 steps, then finetune 9 steps; batch 4" in card
    assert "evaluated at commit `abc1234`" in card and "wall time 1.0 min" in card
    assert "| L1 | 50.0 | 13/13 | 26 | 97.8 |" in card and "| L4 | 50.0 | 4/4 | 8 | 59.1 |" in card
    assert "Task-levels under 50% (weakest first), where the policy is not yet usable: none." in card
    assert f"midas experiment release {NAME} --out {out}" in card
    # the stand-in run has no data folder, so only the evaluation's scene revision is known
    assert "generated on SCENE_VERSION unknown (its manifest is not on this machine)" in card
    assert f"the evaluation ran on SCENE_VERSION {SCENE_VERSION} and RULES_VERSION {RULES_VERSION} " in card


def test_the_card_names_the_data_the_checkpoint_was_trained_on(layout: Path) -> None:
    """After a scene revision the row's data key points at a folder not yet generated; the card reads the data
    folder from the checkpoint's own train_config.json, so it still names the scenes the weights learnt from."""
    from midas.data.manifest import Manifest, write_manifest

    _train_stand_in(layout)
    _write_results(layout, _final(layout))
    data = layout / "old_data"
    data.mkdir()
    write_manifest(data, Manifest(origin={"kind": "generate", "scene_version": 5}))
    (_final(layout) / "train_config.json").write_text(json.dumps({"data": {"path": str(data)}}))
    out = layout / RELEASE_DIR
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 0
    assert "the demonstrations were generated on SCENE_VERSION 5 and" in (out / "README.md").read_text()


def test_the_card_names_the_weak_task_levels_weakest_first(layout: Path) -> None:
    _train_stand_in(layout)
    _write_results(layout, _final(layout))
    path = layout / "experiments" / "results" / NAME / "results.json"
    results = json.loads(path.read_text())
    rates = {("L1", 9): 13.0, ("L4", 10): 0.0, ("L1", 5): 49.0}
    for c in results["tasks"]:
        c["success_pct"] = rates.get((c["group"], c["task_number"]), 90.0)
    path.write_text(json.dumps(results))
    out = layout / "rel"
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 0
    assert (
        "not yet usable: L4 T10 follow_motion 0, L1 T9 twist 13, L1 T5 rearrange_then_restore 49."
        in (out / "README.md").read_text()
    )


def test_release_without_a_final_checkpoint_or_results_is_refused(layout: Path, capsys: pytest.CaptureFixture) -> None:
    out = layout / "checkpoints" / "x"
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"experiment {NAME!r} has no final checkpoint at {_final(layout)}; run" in err
    _final(layout).mkdir(parents=True)
    (_final(layout) / "model.safetensors").write_bytes(b"weights")
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 2
    assert f"experiment {NAME!r} has no results" in capsys.readouterr().err
    assert not out.exists()


def test_results_of_another_checkpoint_are_refused(layout: Path, capsys: pytest.CaptureFixture) -> None:
    _final(layout).mkdir(parents=True)
    (_final(layout) / "model.safetensors").write_bytes(b"retrained weights")
    other = layout / "other"
    other.mkdir()
    (other / "model.safetensors").write_bytes(b"weights")
    _write_results(layout, other)
    assert main(["experiment", "release", NAME, "--out", str(layout / "rel")]) == 2
    assert "was not measured on" in capsys.readouterr().err and not (layout / "rel").exists()


def test_the_card_shows_the_original_simulator_beside_midas(layout: Path) -> None:
    """Measured on the release folder (the fingerprint without the LM), 20 episodes on the original: T17 fails there
    in every episode (beyond noise against 1 of 2), T1 at L1 succeeds in 15 (within noise); the rest in 10."""
    _train_stand_in(layout)
    _write_results(layout, _final(layout))
    out = layout / "rel"
    assert main(["experiment", "release", NAME, "--out", str(out)]) == 0  # the release the original then measured
    original = layout / "orig"

    def on_original(it: EvalItem) -> bool:
        if it.task == "pick_in_order_then_restore":
            return False
        if it.task == "visual_manipulation" and it.group == "L1":
            return it.index < 15
        return it.index % 2 == 0

    _write_results(layout, out, original, backend="vima", episodes=20, succeeds=on_original)
    assert main(["experiment", "release", NAME, "--out", str(out), "--original", str(original)]) == 0
    card = (out / "README.md").read_text()
    assert "## On the original VIMA-Bench" in card and "20 episodes per task-level from the same seed base" in card
    # L1: 13 tasks at 50 on midas; on the original T1 75, T17 0, eleven at 50 -> 48.1
    assert "| L1 | 50.0 | 48.1 | -1.9 | 13 |" in card
    assert "| L3 | 50.0 | 45.8 | -4.2 | 12 |" in card  # T17 0, eleven at 50
    assert "(3 of 42; midas -> original):\nL1 T17 pick_in_order_then_restore 50 -> 0, L2 T17" in card
    assert "--backend vima --partition all --episodes-per-task 20 --envs-per-worker 1 --out ORIGINAL" in card
    assert "and measured on it and on\n  the original simulator (above)" in card


def test_original_results_of_another_backend_policy_or_seeds_are_refused(
    layout: Path, capsys: pytest.CaptureFixture
) -> None:
    _train_stand_in(layout)
    _write_results(layout, _final(layout))
    out, original = layout / "rel", layout / "orig"
    cases = [
        ({"backend": "midas"}, "was measured with --backend midas, not on the original VIMA-Bench"),
        ({"seed_base": EVAL_SEED_BASE + 1}, "the two simulators must run the same episodes"),
    ]
    for kwargs, message in cases:
        _write_results(layout, _final(layout), original, **{"backend": "vima", **kwargs})
        assert main(["experiment", "release", NAME, "--out", str(out), "--original", str(original)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err and not out.exists()
    other = layout / "other"
    other.mkdir()
    (other / "model.safetensors").write_bytes(b"weights")
    _write_results(layout, other, original, backend="vima")
    assert main(["experiment", "release", NAME, "--out", str(out), "--original", str(original)]) == 2
    assert "nor on its release (policy fingerprints differ)" in capsys.readouterr().err
    assert not out.exists() and not out.with_name("rel.tmp").exists()


COMMITTED = Path(__file__).resolve().parents[1] / RELEASE_DIR
# T1 visual_manipulation, L1, seed EVAL_SEED_BASE, first step. Re-recorded whenever the scenes or the release change
# on purpose: issue 21's camera and lighting (d6bdee7), issue 19's object sizes (SCENE_VERSION 3), and the release
# trained on SCENE_VERSION 4 (issue 14; the weights before it are at 33e8804), and the release with the matched prompt
# context (full_midas_pretrain_inject; the weights before it are at 94df6bf), and the release retrained on SCENE_VERSION 8
# (the weights before it are at 6f34333: only the place rotation's last component moved, 0.2 to 0.08), and the release
# retrained on SCENE_VERSION 10 (the weights before it are at a0b1084: the place rotation moved, (-0.96, 0.08) to
# (-0.12, 0.96)).
RELEASED_ACTION = {
    "pose0_position": [0.64, 0.1],
    "pose0_rotation": [0.0, 0.0, 0.0, 1.0],
    "pose1_position": [0.49, -0.19],
    "pose1_rotation": [0.0, 0.0, -0.12, 0.96],
}


@pytest.mark.skipif(not (COMMITTED / "model.safetensors").is_file(), reason="no released checkpoint in this checkout")
def test_the_committed_release_loads_and_acts_on_a_fixed_observation() -> None:
    """The clean-clone promise: the folder loads with the LM from its package and acts, the same way twice."""
    from midas.evaluate.backends import get_backend
    from midas.policy import load_policy

    assert not [k for k in load_file(COMMITTED / "model.safetensors") if k.startswith(LM_PREFIX)]
    runner = load_policy(str(COMMITTED))
    assert runner.policy.config.variant == "midas"
    env = get_backend("midas").make("visual_manipulation", "L1")
    try:
        actions = []
        for _ in range(2):
            obs, _ = env.reset(seed=EVAL_SEED_BASE)
            runner.reset(env.prompt, env.prompt_assets, env.meta_info)
            actions.append(runner.act(obs))
    finally:
        env.close()
    assert set(actions[0]) >= {"pose0_position", "pose1_position"}
    assert all(torch.equal(torch.as_tensor(actions[0][k]), torch.as_tensor(actions[1][k])) for k in actions[0])
    # The action the released weights chose at release time (bins decode to exact grid values): a changed
    # checkpoint, prompt LM package, observation pipeline or decoding shows up here.
    for key, value in RELEASED_ACTION.items():
        np.testing.assert_allclose(actions[0][key], value, atol=1e-6, err_msg=key)
