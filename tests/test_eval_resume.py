"""A killed evaluation resumes from out/episodes.jsonl: finished jobs are not rerun, a half-finished job is rerun
whole, a partial last line (kill -9 mid-write) is dropped, and the results equal an uninterrupted run's. A changed
plan or policy is refused rather than mixed in."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from midas.contract import RULES_VERSION, SCENE_VERSION
from midas.evaluate.episode_log import EPISODE_LOG, policy_fingerprint
from midas.evaluate.policies import PolicySpec, RandomAgent
from midas.evaluate.runner import evaluate

TASKS = "T1,T3"  # one-step oracle tasks: the cheapest episodes
RUN = {"partition": "L1", "tasks": TASKS, "episodes_per_task": 3, "workers": 0, "envs_per_worker": 2,
       "videos_per_task": 0, "progress": False}  # jobs: T1 [0, 1], T1 [2], T3 [0, 1], T3 [2]  # fmt: skip


class CountingRandom:
    """The random policy, counting the episodes it starts; it stops the whole run (like a kill) when `stop_after`
    episodes have started."""

    started = 0
    stop_after: int | None = None

    def __init__(self) -> None:
        self.inner = RandomAgent()

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        if CountingRandom.stop_after is not None and CountingRandom.started >= CountingRandom.stop_after:
            raise KeyboardInterrupt
        CountingRandom.started += 1
        self.inner.reset(prompt, prompt_assets, meta_info)

    def act(self, obs: dict) -> dict:
        return self.inner.act(obs)


def _run(out: Path, stop_after: int | None = None, **kw: object) -> dict:
    CountingRandom.started, CountingRandom.stop_after = 0, stop_after
    return evaluate(CountingRandom, out=out, **{**RUN, **kw})


def _no_times(results: dict) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds", "policy_cpu_seconds")}
        for r in results["episodes"]
    ]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("whole")
    return _run(out), out / EPISODE_LOG


def test_an_interrupted_run_resumes_without_rerunning_finished_jobs(
    uninterrupted: tuple[dict, Path], tmp_path: Path
) -> None:
    with pytest.raises(KeyboardInterrupt):
        _run(tmp_path, stop_after=4)  # T1's two jobs finish, T3's first job starts and dies
    lines = (tmp_path / EPISODE_LOG).read_text().splitlines()
    assert [json.loads(ln)["task"] for ln in lines[1:]] == ["visual_manipulation"] * 3
    resumed = _run(tmp_path)
    assert CountingRandom.started == 3  # T3 only
    assert resumed["timing"]["episodes_resumed"] == 3
    assert _no_times(resumed) == _no_times(uninterrupted[0])
    assert json.loads((tmp_path / "results.json").read_text())["tasks"] == uninterrupted[0]["tasks"]


def test_a_partial_last_line_is_dropped_and_a_half_finished_job_rerun_whole(
    uninterrupted: tuple[dict, Path], tmp_path: Path
) -> None:
    data = uninterrupted[1].read_bytes()
    lines = data.splitlines(keepends=True)
    cut = sum(len(ln) for ln in lines[:5]) + len(lines[5]) // 2  # header, T1 x3, T3 #0, half of T3 #1
    (tmp_path / EPISODE_LOG).write_bytes(data[:cut])
    resumed = _run(tmp_path)
    assert CountingRandom.started == 3  # T3's job [0, 1] again in full, then T3 #2
    assert _no_times(resumed) == _no_times(uninterrupted[0])
    assert (tmp_path / EPISODE_LOG).read_bytes().endswith(b"\n")
    again = _run(tmp_path)  # everything recorded: nothing runs, same results
    assert CountingRandom.started == 0 and _no_times(again) == _no_times(uninterrupted[0])


def test_a_changed_plan_is_refused_not_mixed_in(uninterrupted: tuple[dict, Path], tmp_path: Path) -> None:
    (tmp_path / EPISODE_LOG).write_bytes(uninterrupted[1].read_bytes())
    with pytest.raises(ValueError, match=r"another evaluation \(episodes_per_task 3 -> 2\)"):
        _run(tmp_path, episodes_per_task=2)
    with pytest.raises(ValueError, match=r"another evaluation \(policy .*CountingRandom' -> 'random'\)"):
        evaluate("random", out=tmp_path, **RUN)


def test_a_log_of_other_scenes_is_refused_and_results_name_their_scenes(
    uninterrupted: tuple[dict, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Episodes of another scene revision (SCENE_VERSION) score differently, so a resumed log must not mix them
    in, and results.json / results.md / `midas compare` say which revision they were measured on."""
    from midas.evaluate import backends
    from midas.evaluate.compare import compare
    from midas.evaluate.results import write_outputs

    results, log = uninterrupted
    assert results["settings"]["scene_version"] == SCENE_VERSION
    assert results["settings"]["rules_version"] == RULES_VERSION  # the rules' revision sits beside it
    (tmp_path / EPISODE_LOG).write_bytes(log.read_bytes())
    monkeypatch.setattr(backends.MidasBackend, "scene_version", SCENE_VERSION + 1)
    with pytest.raises(
        ValueError, match=rf"another evaluation \(scene_version {SCENE_VERSION} -> {SCENE_VERSION + 1}\)"
    ):
        _run(tmp_path)
    monkeypatch.setattr(backends.MidasBackend, "scene_version", SCENE_VERSION)
    monkeypatch.setattr(backends.MidasBackend, "rules_version", RULES_VERSION + 1)
    with pytest.raises(ValueError, match=rf"rules_version {RULES_VERSION} -> {RULES_VERSION + 1}"):
        _run(tmp_path)
    older = {**results, "settings": {k: v for k, v in results["settings"].items() if k != "scene_version"}}
    for name, res in (("now", results), ("older", older)):
        write_outputs(res, tmp_path / name)
    assert f"- **scene_version**: {SCENE_VERSION} " in (tmp_path / "now" / "results.md").read_text()
    assert f"- **rules_version**: {RULES_VERSION} " in (tmp_path / "now" / "results.md").read_text()
    assert "- **scene_version**: not recorded" in (tmp_path / "older" / "results.md").read_text()
    warnings = compare([tmp_path / "now", tmp_path / "older"])["warnings"]
    assert warnings == [f"setting 'scene_version' differs: now={SCENE_VERSION}, older=None"]


def test_a_checkpoint_is_identified_by_its_content_not_its_path(tmp_path: Path) -> None:
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "config.json").write_text("{}")
        (tmp_path / d / "model.safetensors").write_bytes(b"weights")
    a, b = (policy_fingerprint(PolicySpec("checkpoint", checkpoint=str(tmp_path / d))) for d in ("a", "b"))
    assert a == b
    (tmp_path / "b" / "model.safetensors").write_bytes(b"retrained")
    assert policy_fingerprint(PolicySpec("checkpoint", checkpoint=str(tmp_path / "b"))) != a
