"""The evaluator end to end on the real simulator: error containment, crashed workers, reproducibility, and the
oracle/random ceiling and floor. Workers are kept at <= 2 (the test machine has two cores)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from midas.contract import EVAL_SEED_BASE
from midas.evaluate.policies import RandomAgent
from midas.evaluate.results import CRASHED, lost_text
from midas.evaluate.runner import evaluate
from midas.evaluate.suites import plan
from midas.evaluate.workers import make_jobs

TASKS = "T1,T3"  # visual_manipulation and rotate: one-step oracle tasks, the cheapest episodes
MARKER_ENV = "MIDAS_TEST_KILLED_MARKER"


class RaisesOnSomeSeeds:
    """Single-env policy (no batch methods, so the looping adapter is exercised) that raises on every third seed."""

    def __init__(self) -> None:
        self.inner = RandomAgent()
        self.seed = -1

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        self.seed = int(meta_info["seed"])
        self.inner.reset(prompt, prompt_assets, meta_info)

    def act(self, obs: dict) -> dict:
        if self.seed % 3 == 0:
            raise ValueError(f"boom on seed {self.seed}")
        return self.inner.act(obs)


class DiesOnOneSeed(RaisesOnSomeSeeds):
    """Kills its worker process outright (no exception, no cleanup) on the second episode of T3; otherwise it stops
    at once (returns no action), which keeps the test fast."""

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        super().reset(prompt, prompt_assets, meta_info)
        self.task = meta_info.get("task")

    def act(self, obs: dict) -> dict | None:
        if self.seed == EVAL_SEED_BASE + 1 and self.task == "rotate":
            os._exit(3)
        return None


def _no_times(results: dict) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds", "policy_cpu_seconds")}
        for r in results["episodes"]
    ]


def test_plan_seeds_jobs_and_missing_tasks() -> None:
    from midas.bench.partitions import LEVEL_TASKS

    cells, items = plan("L1", None, 3, 500, 1)
    assert [c.task for c in cells] == sorted(
        LEVEL_TASKS["L1"], key=lambda t: next(c.task_number for c in cells if c.task == t)
    )
    assert all(c.status == "ok" for c in cells)  # midas.bench has every task
    assert {it.seed for it in items} == {500, 501, 502}
    assert all(it.record_video == (it.index == 0) for it in items)
    jobs = make_jobs(items, 2)
    assert all(len({it.task for it in job}) == 1 and len(job) <= 2 for job in jobs)
    assert sum(len(j) for j in jobs) == len(items)
    with pytest.raises(ValueError, match="not evaluated"):
        plan("L4", "T1", 1, 0, 0)
    with pytest.raises(ValueError, match="unknown partition"):
        plan("L9", None, 1, 0, 0)


def test_exceptions_fail_their_episodes_and_the_run_goes_on() -> None:
    res = evaluate(
        RaisesOnSomeSeeds,
        "L1",
        TASKS,
        episodes_per_task=3,
        workers=1,
        envs_per_worker=2,
        seed_base=29,
        allow_training_seeds=True,
        progress=False,
    )
    eps = res["episodes"]
    assert len(eps) == 6
    for e in eps:
        if e["seed"] % 3 == 0:
            assert e["outcome"] == "error" and not e["success"]
            assert "policy.act raised ValueError: boom on seed" in e["reason"] and "test_eval_runner.py" in e["reason"]
        else:
            assert e["outcome"] in {"step limit", "task failure", "success"}
    assert sum(e["outcome"] == "error" for e in eps) == 2  # seed 30 of each task, the middle of its batch of two


class KilledOnceOnOneSeed(DiesOnOneSeed):
    """SIGKILLs its worker on the second episode of T3 the first time only (a marker file, named by MARKER_ENV,
    remembers it across workers): a crash that a rerun gets past."""

    def act(self, obs: dict) -> dict | None:
        marker = Path(os.environ[MARKER_ENV])
        if self.seed == EVAL_SEED_BASE + 1 and self.task == "rotate" and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return None


def test_an_episode_that_kills_its_worker_every_time_is_lost_not_failed(tmp_path: Path, capsys) -> None:
    """Rerun once alone, it kills its worker again: it is reported as lost, outside the rate, and the summary
    says so; a rerun of the same out runs it again (and loses it again here)."""
    res = evaluate(
        DiesOnOneSeed,
        "L1",
        TASKS,
        episodes_per_task=3,
        workers=2,
        envs_per_worker=2,
        progress=False,
        out=tmp_path,
        videos_per_task=0,
    )
    eps = res["episodes"]
    assert len(eps) == 6
    crashed = [e for e in eps if e["outcome"] == CRASHED]
    assert [(e["task"], e["seed"]) for e in crashed] == [("rotate", EVAL_SEED_BASE + 1)]
    assert crashed[0]["reason"].startswith(f"{CRASHED} (exit code 3) twice")
    t = res["timing"]
    # episodes 0 and 1 of rotate shared a job: both rerun alone; episode 0 finishes, episode 1 kills again
    assert (t["worker_crashes"], t["episodes_rerun_after_crash"], t["episodes_lost"]) == (2, 2, 1)
    assert all(e["outcome"] == "no action" for e in eps if e not in crashed)
    rotate = next(c for c in res["tasks"] if c["task"] == "rotate")
    assert (rotate["episodes"], rotate["lost"], rotate["successes"], rotate["outcomes"]) == (
        2,
        1,
        0,
        {"no action": 2, CRASHED: 1},
    )
    group = res["groups"][0]
    assert (group["episodes"], group["lost"]) == (5, 1)
    assert lost_text(res).startswith("1 episode(s) lost to crashed evaluation workers (L1 T3 1)")
    assert (
        "(1 lost)" in (tmp_path / "results.md").read_text() and lost_text(res) in (tmp_path / "results.md").read_text()
    )
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "L1_lost" and header[2:8] == [
        "L1_success_pct",
        "L1_ci95_low",
        "L1_ci95_high",
        "L1_episodes",
        "L1_status",
        "L1_paper_pct",
    ]
    again = evaluate(
        DiesOnOneSeed,
        "L1",
        TASKS,
        episodes_per_task=3,
        workers=1,
        envs_per_worker=2,
        progress=False,
        out=tmp_path,
        videos_per_task=0,
    )
    # jobs T1 [0, 1], T1 [2], T3 [0, 1], T3 [2]: all but the one holding the lost episode are taken from the log
    assert again["timing"]["episodes_resumed"] == 4
    assert again["timing"]["episodes_lost"] == 1


def test_a_worker_killed_once_costs_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """SIGKILL on one seed, then the rerun gets through: every episode is counted and the episode rows equal an
    uninterrupted run's."""
    monkeypatch.setenv(MARKER_ENV, str(tmp_path / "killed"))
    res = evaluate(KilledOnceOnOneSeed, "L1", TASKS, episodes_per_task=3, workers=2, envs_per_worker=2, progress=False)
    assert (tmp_path / "killed").exists()
    t = res["timing"]
    assert (t["worker_crashes"], t["episodes_rerun_after_crash"], t["episodes_lost"]) == (1, 2, 0)
    assert all(c["lost"] == 0 and c["episodes"] == 3 for c in res["tasks"])
    assert lost_text(res) == ""
    clean = evaluate(
        KilledOnceOnOneSeed, "L1", TASKS, episodes_per_task=3, workers=2, envs_per_worker=2, progress=False
    )
    assert clean["timing"]["worker_crashes"] == 0 and _no_times(clean) == _no_times(res)


def test_reruns_are_identical_whatever_the_worker_count() -> None:
    kwargs = dict(partition="L1", tasks=TASKS, episodes_per_task=2, envs_per_worker=2, progress=False)
    a = evaluate("random", workers=2, **kwargs)
    b = evaluate("random", workers=0, **kwargs)
    assert _no_times(a) == _no_times(b)
    assert [e["seed"] for e in a["episodes"]] == [EVAL_SEED_BASE + i for _ in range(2) for i in range(2)]


def test_oracle_is_the_ceiling_and_random_the_floor(tmp_path) -> None:
    oracle = evaluate(
        "oracle",
        "L1",
        TASKS,
        episodes_per_task=4,
        workers=2,
        out=tmp_path / "oracle",
        videos_per_task=1,
        progress=False,
    )
    for cell in oracle["tasks"]:
        assert cell["success_pct"] >= 80.0, cell
    assert sorted(p.name for p in (tmp_path / "oracle" / "videos").iterdir()) == [
        f"L1_T01_visual_manipulation_{EVAL_SEED_BASE}.gif", f"L1_T03_rotate_{EVAL_SEED_BASE}.gif"]  # fmt: skip
    assert {"results.json", "results.md", "results.csv", "plots"} <= {p.name for p in (tmp_path / "oracle").iterdir()}
    floor = evaluate("random", "L1", TASKS, episodes_per_task=3, workers=0, progress=False)
    assert sum(e["success"] for e in floor["episodes"]) <= 1
    assert all(e["steps"] <= e["step_limit"] for e in floor["episodes"])


@pytest.mark.parametrize("suite,mode", [("icl", "icl"), ("text", "pure_text")])
def test_suites_with_a_prompt_transform_run_every_task_the_benchmark_has(suite: str, mode: str) -> None:
    from midas.bench.tasks import TASKS as IMPLEMENTED

    cells, items = plan(suite, None, 2, 0, 0)
    assert cells and {c.prompt_mode for c in cells} == {mode}
    assert {c.task for c in cells if c.status == "ok"} == {c.task for c in cells} & set(IMPLEMENTED)
    assert {it.prompt_mode for it in items} == {mode}


def test_an_episode_record_is_todays_row() -> None:
    """episodes.jsonl and results.json keep their format: the record's JSON is the row written before it was typed."""
    import json

    from midas.evaluate.lockstep import EpisodeRecord

    _, items = plan("L1", "T3", 1, EVAL_SEED_BASE, 1)
    record = EpisodeRecord.of(items[0], "step limit", "no success within 5 steps", 5, 5, 1.23456, 0.98765,
                              0.12345, "videos/L1_T03_rotate_10000000.gif")  # fmt: skip
    assert json.dumps(record.as_row()) == json.dumps({
        "group": "L1", "level": "L1", "task": "rotate", "task_number": 3, "index": 0, "seed": EVAL_SEED_BASE,
        "prompt_mode": "original", "success": False, "outcome": "step limit", "reason": "no success within 5 steps",
        "steps": 5, "step_limit": 5, "seconds": 1.2346, "cpu_seconds": 0.9877, "policy_cpu_seconds": 0.1235,
        "video": "videos/L1_T03_rotate_10000000.gif",
    })  # fmt: skip
    assert EpisodeRecord(**json.loads(json.dumps(record.as_row()))) == record  # what resuming reads back


def test_eval_and_bench_play_the_same_random_floor() -> None:
    """One random baseline: the evaluator's random agent draws what `midas bench run --policy random` draws."""
    import numpy as np

    from midas.bench.runner import random_action, random_generator

    agent = RandomAgent()
    agent.reset_batch([("", {}, {"seed": 7}), ("", {}, {"seed": 8})])
    ours, rngs = agent.act_batch([{}, {}]), [random_generator(7), random_generator(8)]
    for got, rng in zip(ours, rngs):
        want = random_action(rng)
        assert all(np.array_equal(got[k], want[k]) for k in want)


def test_a_backend_without_a_task_gets_a_not_implemented_cell_and_no_episodes() -> None:
    """The original VIMA-Bench has no T18-T21: the new-tasks suite on it is a table of 'not implemented' cells,
    not an error and not episodes that cannot run."""
    from midas.contract import VIMA_TASKS

    cells, items = plan("new", None, 1, 0, 0, available=set(VIMA_TASKS))
    assert [c.task_number for c in cells] == [18, 19, 20, 21] and {c.group for c in cells} == {"new"}
    assert all(c.status == "not implemented" for c in cells) and items == []
    cells, items = plan("new", None, 1, 0, 0)
    assert all(c.status == "ok" for c in cells) and len(items) == 4


def test_unbuildable_policy_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="neither 'oracle', 'random'"):
        evaluate(str(tmp_path / "nope"), "L1", "T1", episodes_per_task=1, workers=0, progress=False)


class BurnsCpu(RaisesOnSomeSeeds):
    """Spends ~20 ms of CPU in every act, so the policy's share of an episode's CPU time is known to be large."""

    def act(self, obs: dict) -> dict:
        end = time.process_time() + 0.02
        while time.process_time() < end:
            pass
        return self.inner.act(obs)


def test_episodes_record_the_policys_share_of_their_cpu_time() -> None:
    res = evaluate(
        BurnsCpu,
        "L1",
        "T1",
        episodes_per_task=2,
        workers=0,
        envs_per_worker=1,
        seed_base=31,
        allow_training_seeds=True,
        progress=False,
    )
    for e in res["episodes"]:
        assert e["steps"] >= 1
        assert 0.02 * e["steps"] <= e["policy_cpu_seconds"] <= e["cpu_seconds"]
