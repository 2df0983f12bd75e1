"""Generation and evaluation on a real local Ray cluster (`--executor ray`): the same trajectories and episode
records as the local executor, a killed Ray worker retried without duplicates, a killed driver resumed, and the
checks that fail in one line. One Ray instance (2 CPUs) serves the whole module; its workers get this process's
import path and the marker variable through the runtime env, as the ones `midas.cluster` starts do."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from test_data_helpers import FakeEnv  # noqa: E402

from midas.cluster import check_shared_folder, import_ray, local_runtime_env  # noqa: E402
from midas.contract import EVAL_SEED_BASE  # noqa: E402
from midas.data.generate import generate  # noqa: E402
from midas.data.manifest import read_manifest  # noqa: E402
from midas.data.reader import TrajectoryDataset  # noqa: E402
from midas.data.validate import validate_dataset  # noqa: E402
from midas.errors import ConfigError, EnvironmentFault  # noqa: E402
from midas.evaluate.episode_log import EPISODE_LOG  # noqa: E402
from midas.evaluate.results import CRASHED  # noqa: E402
from midas.evaluate.runner import evaluate  # noqa: E402

pytestmark = pytest.mark.xdist_group("ray")  # one Ray instance per test process: keep the module together

TESTS = os.path.dirname(os.path.abspath(__file__))
MARKER_ENV = "MIDAS_RAY_TEST_MARKERS"
FAKE = "test_data_helpers:make_fake_env"
ARGS = dict(tasks=["rotate", "rearrange"], episodes_per_task=12, shard_size=4, chunk_episodes=6)
KILL_SEED = 6  # rotate unit 0 keeps seeds 0, 1, 2, 4 (its first shard, published), then 6, 7: killed between them
EVAL = dict(partition="L1", tasks="T1,T3", episodes_per_task=3, envs_per_worker=2, progress=False)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    markers = tmp_path_factory.mktemp("markers")
    env = local_runtime_env()
    env["env_vars"][MARKER_ENV] = str(markers)
    os.environ[MARKER_ENV] = str(markers)  # for the local runs the Ray runs are compared with
    ray.init(
        num_cpus=2,
        runtime_env=env,
        include_dashboard=False,
        log_to_driver=False,
        object_store_memory=100 * 1024 * 1024,
    )
    yield markers
    ray.shutdown()
    del os.environ[MARKER_ENV]


def _once(name: str) -> bool:
    """True the first time `name` is asked for across all Ray workers of the module (a marker file)."""
    marker = Path(os.environ[MARKER_ENV]) / name
    if marker.exists():
        return False
    marker.touch()
    return True


class KillsItsWorkerOnce(FakeEnv):
    """The fake env, except that resetting to KILL_SEED of rotate SIGKILLs the Ray worker, the first time only."""

    def reset(self, seed: int) -> tuple[dict, dict]:
        if self.task == "rotate" and seed == KILL_SEED and _once("gen-kill"):
            os.kill(os.getpid(), signal.SIGKILL)
        return super().reset(seed)


def make_killing_env(task: str, partition: str = "train") -> KillsItsWorkerOnce:
    return KillsItsWorkerOnce(task, partition)


def _episodes(root: str) -> dict[tuple[str, int], object]:
    ds = TrajectoryDataset(root, load_frames=True)
    return {(ds.entries[i].record.task, ds.entries[i].record.seed): ds[i] for i in range(len(ds))}


def _same(a: object, b: object) -> None:
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b)
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name))
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


def _assert_same_data(a: str, b: str) -> None:
    ea, eb = _episodes(a), _episodes(b)
    assert sorted(ea) == sorted(eb)
    for key in ea:
        _same(ea[key], eb[key])


@pytest.fixture(scope="module")
def local_data(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("gen") / "local")
    generate(root, workers=2, env_factory=FAKE, **ARGS)
    return root


def test_ray_generation_equals_local_episode_by_episode(cluster, local_data, tmp_path):
    root = str(tmp_path / "ray")
    report = generate(root, workers=2, env_factory=FAKE, executor="ray", **ARGS)
    assert report.generated == 24 and report.failed_attempts > 0 and not report.shortfalls
    _assert_same_data(local_data, root)
    assert validate_dataset(root) == []
    again = generate(root, workers=2, env_factory=FAKE, executor="ray", **ARGS)  # finished: nothing to do
    assert again.generated == 0 and again.already_present == 24


def test_a_killed_ray_worker_is_retried_without_duplicates(cluster, local_data, tmp_path):
    root = str(tmp_path / "killed")
    report = generate(root, workers=2, env_factory="test_ray:make_killing_env", executor="ray", **ARGS)
    assert (cluster / "gen-kill").exists()  # the worker really died mid-unit
    seeds = [(t.task, t.seed) for s in read_manifest(root).shards for t in s.trajectories]
    assert len(seeds) == len(set(seeds)) == 24 and report.generated == 24
    _assert_same_data(local_data, root)
    assert not [n for n in os.listdir(root) if n.endswith(".tmp")]


def test_a_killed_driver_resumes_and_loses_nothing(cluster, local_data, tmp_path):
    """The driver is SIGKILLed with tasks in flight; its stragglers find the folder's run token replaced and
    publish nothing more; the rerun (here, on the same cluster) completes the data exactly."""
    root = str(tmp_path / "driver")
    address = ray.get_runtime_context().gcs_address
    code = (
        f"import sys; sys.path.insert(0, {TESTS!r}); import ray; from midas.cluster import local_runtime_env; "
        f"ray.init(address={address!r}, runtime_env=local_runtime_env(), log_to_driver=False); "
        "from midas.data.generate import generate; "
        f"generate({root!r}, workers=2, env_factory={FAKE!r}, executor='ray', **{ARGS!r})"
    )
    env = dict(os.environ, FAKE_ENV_DELAY="0.05")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (
        os.path.isdir(root) and any(n.endswith(".h5") for n in os.listdir(root))
    ):
        time.sleep(0.05)  # kill once a shard is published and more are being written
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    report = generate(root, workers=2, env_factory=FAKE, executor="ray", **ARGS)
    assert report.already_present + report.generated == 24
    _assert_same_data(local_data, root)
    assert validate_dataset(root) == []


def _no_times(results: dict) -> list[dict]:
    drop = ("seconds", "cpu_seconds", "policy_cpu_seconds")
    return [{k: v for k, v in r.items() if k not in drop} for r in results["episodes"]]


class KillsItsActorOnce:
    """Stops every episode at once (no action), except that the second episode of T3 SIGKILLs its Ray actor the
    first time: a crash that the rerun gets past."""

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        self.seed, self.task = int(meta_info["seed"]), meta_info.get("task")

    def act(self, obs: dict) -> None:
        if self.seed == EVAL_SEED_BASE + 1 and self.task == "rotate" and _once("eval-kill"):
            os.kill(os.getpid(), signal.SIGKILL)
        return None


class KillsItsActorAlways(KillsItsActorOnce):
    def act(self, obs: dict) -> None:
        if self.seed == EVAL_SEED_BASE + 1 and self.task == "rotate":
            os.kill(os.getpid(), signal.SIGKILL)
        return None


def test_ray_evaluation_equals_local(cluster, tmp_path):
    local = evaluate("oracle", workers=2, **EVAL)
    on_ray = evaluate("oracle", workers=2, executor="ray", out=tmp_path / "ray", videos_per_task=1, **EVAL)
    assert [{**r, "video": ""} for r in _no_times(on_ray)] == _no_times(local)
    assert all(e["outcome"] == "success" for e in on_ray["episodes"])
    assert on_ray["settings"]["executor"] == "ray"
    assert sorted(p.name for p in (tmp_path / "ray" / "videos").iterdir()) == sorted(
        Path(e["video"]).name for e in on_ray["episodes"] if e["video"]
    )  # the GIFs the actors wrote are where the records say


def test_a_killed_actor_costs_nothing_and_a_repeat_killer_is_lost(cluster):
    once = evaluate(KillsItsActorOnce, workers=2, executor="ray", **EVAL)
    t = once["timing"]
    assert (cluster / "eval-kill").exists()
    assert (t["worker_crashes"], t["episodes_rerun_after_crash"], t["episodes_lost"]) == (1, 2, 0)
    assert _no_times(once) == _no_times(evaluate(KillsItsActorOnce, workers=2, **EVAL))
    always = evaluate(KillsItsActorAlways, workers=2, executor="ray", **EVAL)
    crashed = [e for e in always["episodes"] if e["outcome"] == CRASHED]
    assert [(e["task"], e["seed"]) for e in crashed] == [("rotate", EVAL_SEED_BASE + 1)]
    assert crashed[0]["reason"].startswith(f"{CRASHED} (Ray actor died")
    assert always["timing"]["episodes_lost"] == 1


def test_an_evaluation_resumes_across_executors(cluster, tmp_path):
    """A local run cut short (its log truncated to four episodes) is finished by Ray: the finished jobs are taken
    from the log, the half-finished one reruns whole, and the episodes equal an uninterrupted run's."""
    out = tmp_path / "eval"
    full = evaluate("oracle", workers=1, out=out, videos_per_task=0, **EVAL)  # one worker: the log's order is fixed
    log = out / EPISODE_LOG
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:5]) + "\n")  # jobs T1 [0, 1] and T1 [2] done, T3 [0, 1] half done
    resumed = evaluate("oracle", workers=2, executor="ray", out=out, videos_per_task=0, **EVAL)
    assert resumed["timing"]["episodes_resumed"] == 3
    key = lambda r: (r["group"], r["task"], r["index"])  # noqa: E731
    assert sorted(_no_times(resumed), key=key) == sorted(_no_times(full), key=key)
    assert len(log.read_text().splitlines()) == 1 + 4 + 3  # header, the kept four, T3's three run again


def test_bad_requests_fail_in_one_line(cluster, tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="unknown executor 'spark'"):
        generate(str(tmp_path / "x"), env_factory=FAKE, executor="spark", **ARGS)
    assert not (tmp_path / "x").exists()  # refused before the folder is made
    with pytest.raises(ConfigError, match="needs --workers >= 1"):
        evaluate("oracle", workers=0, executor="ray", **EVAL)
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the extra were not installed
    with pytest.raises(ConfigError, match=r"pip install 'midas-robot\[ray\]'"):
        import_ray()


def test_a_folder_some_node_cannot_see_is_refused(cluster, tmp_path):
    """A node that reads something else at the path (its own disk, not the shared one) is named in one line."""

    class OneBlindNode:  # `ray` as check_shared_folder uses it, with a second node whose probe fails
        @staticmethod
        def nodes() -> list[dict]:
            return [*ray.nodes(), {"Alive": True, "NodeID": "ab" * 28}]

        @staticmethod
        def remote(fn):
            class Task:
                def options(self, **_):
                    return self

                def remote(self, path, token):
                    return ("gpu-node-7", "cannot read and write there (No such file or directory)")

            return Task()

        @staticmethod
        def get(answers):
            return answers

    check_shared_folder(ray, tmp_path / "shared")  # every real node sees it
    with pytest.raises(EnvironmentFault, match="not shared by every Ray node: gpu-node-7 cannot read and write"):
        check_shared_folder(OneBlindNode, tmp_path / "shared")
    assert not list((tmp_path / "shared").iterdir())  # the probe files are cleaned up
