"""The `vima` backend's adapter, tested against a fake `vima_bench` module that reproduces the original's three
traps: its end effectors act on pybullet client 0 only, its reset fails on some seeds (the original's evaluation
retries with seed + 1), and its oracle-only goals advance only when the oracle is stepped with
`skip_oracle=False`. The real package is exercised by the last test where it is installed (and by
benchmarks/fidelity.py); CI has only the fake."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from gymnasium import spaces

import benchmarks.fidelity as fidelity
from midas.errors import ConfigError, EnvironmentFault
from midas.evaluate.backends import RESET_TRIES, VimaBenchEnv, get_backend
from midas.evaluate.lockstep import EnvPool
from midas.evaluate.runner import evaluate

ACTION_SPACE = {
    "pose0_position": spaces.Box(np.array([0.25, -0.5], np.float32), np.array([0.75, 0.5], np.float32)),
    "pose0_rotation": spaces.Box(-1.0, 1.0, (4,), np.float32),
    "pose1_position": spaces.Box(np.array([0.25, -0.5], np.float32), np.array([0.75, 0.5], np.float32)),
    "pose1_rotation": spaces.Box(-1.0, 1.0, (4,), np.float32),
}


class FakePybullet:
    """pybullet's client table: connect takes the lowest free id, as the real one does."""

    def __init__(self) -> None:
        self.clients: set[int] = set()

    def connect(self) -> int:
        client = min(set(range(len(self.clients) + 1)) - self.clients)
        self.clients.add(client)
        return client

    def disconnect(self, client: int) -> None:
        self.clients.remove(client)


class FakeTask:
    def __init__(self, env: FakeEnv) -> None:
        self.env = env
        self.oracle_max_steps = 1
        self.oracle_goal_done = False  # the oracle-only goal: advanced only by a step with skip_oracle=False

    def oracle(self, env: FakeEnv) -> FakeOracle:
        return FakeOracle(env)


class FakeOracle:
    def __init__(self, env: FakeEnv) -> None:
        self.env = env

    def act(self, obs: dict) -> dict:
        # Out of bounds on purpose: the adapter clips into the action space, as the original's scripts do.
        return {"pose0_position": [0.9, 0.0], "pose0_rotation": [0, 0, 0, 1.0],
                "pose1_position": [0.5, 0.1], "pose1_rotation": [0, 0, 0, 1.0]}  # fmt: skip


class FakeEnv:
    """The old-gym env: seeded at construction and by seed(), reset() -> obs, step() -> 4-tuple. Success needs the
    env to own client 0 (the end effector's pybullet calls carry no client id) and the oracle-only goal done."""

    fail_seeds: set[int] = set()

    def __init__(self, bullet: FakePybullet, task_name: str, seed: int) -> None:
        self.bullet, self.task_name = bullet, task_name
        self.client_id = bullet.connect()
        self.task = FakeTask(self)
        self.action_space = ACTION_SPACE
        self.prompt, self.prompt_assets, self.meta_info = f"Do {task_name}.", {}, {}
        self.skip_flags: list[bool] = []
        self.seed(seed)

    def seed(self, seed: int) -> None:
        self._seed = seed

    def reset(self) -> dict:
        if self._seed in self.fail_seeds:
            raise ValueError(f"no free space for seed {self._seed}")
        self.task.oracle_goal_done = False
        self.meta_info = {"seed": self._seed}
        return {"rgb": {}, "segm": {}, "ee": 0}

    def step(self, action: dict, skip_oracle: bool = True) -> tuple[dict, float, bool, dict]:
        assert all(ACTION_SPACE[k].contains(np.asarray(v, np.float32)) for k, v in action.items())
        self.skip_flags.append(skip_oracle)
        self.task.oracle_goal_done |= not skip_oracle
        success = self.client_id == 0 and self.task.oracle_goal_done
        return {"rgb": {}, "segm": {}, "ee": 0}, 0.0, success, {"success": success, "failure": False}

    def close(self) -> None:
        self.bullet.disconnect(self.client_id)


@pytest.fixture
def fake_vima(monkeypatch: pytest.MonkeyPatch) -> FakePybullet:
    """Install the fake as `vima_bench`; returns its client table, so tests can see which envs are alive."""
    bullet = FakePybullet()
    module = types.ModuleType("vima_bench")
    levels = ("placement_generalization", "combinatorial_generalization", "novel_object_generalization",
              "novel_task_generalization")  # fmt: skip
    module.PARTITION_TO_SPECS = {"test": {level: {} for level in levels}}
    module.make = lambda task_name, *, modalities, task_kwargs, seed: FakeEnv(bullet, task_name, seed)
    monkeypatch.setitem(sys.modules, "vima_bench", module)
    monkeypatch.setattr(FakeEnv, "fail_seeds", set())
    return bullet


def test_missing_package_is_a_one_line_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "vima_bench", None)  # makes `import vima_bench` raise ImportError
    with pytest.raises(ConfigError, match=r"`vima_bench` package.*cannot be imported") as err:
        get_backend("vima")
    assert "\n" not in str(err.value)


def test_an_env_on_another_pybullet_client_is_refused(fake_vima: FakePybullet) -> None:
    other = fake_vima.connect()  # someone else holds client 0
    env = VimaBenchEnv("visual_manipulation", "L1")
    with pytest.raises(EnvironmentFault, match="pybullet client 1, not 0"):
        env.reset(seed=5)
    assert fake_vima.clients == {other}  # the refused env was closed, not leaked


def test_pool_keeps_one_live_vima_env_per_process(fake_vima: FakePybullet) -> None:
    pool = EnvPool("vima")
    first = pool.get("visual_manipulation", "L1", 1)[0]
    first.reset(seed=0)
    assert fake_vima.clients == {0}
    second = pool.get("rotate", "L1", 1)[0]  # the midas backend would keep the first set cached beside it
    second.reset(seed=0)
    assert fake_vima.clients == {0} and second._env.client_id == 0
    assert pool.get("rotate", "L1", 1)[0] is second  # the live env is still reused across jobs
    with pytest.raises(ConfigError, match="at most 1 live env"):
        pool.get("rotate", "L1", 2)
    pool.close()
    assert fake_vima.clients == set()


def test_reset_retries_with_the_next_seeds_as_the_original_does(fake_vima: FakePybullet) -> None:
    FakeEnv.fail_seeds = {100, 101}
    env = VimaBenchEnv("visual_manipulation", "L1")
    _, info = env.reset(seed=100)  # the first reset also builds the env
    assert info["reset_seed"] == 102 and env.meta_info["seed"] == 102
    _, info = env.reset(seed=101)  # later resets re-seed the built env
    assert info["reset_seed"] == 102
    FakeEnv.fail_seeds = set(range(200, 200 + RESET_TRIES))
    with pytest.raises(RuntimeError, match=f"failed {RESET_TRIES} times.*seed {199 + RESET_TRIES}"):
        env.reset(seed=200)
    env.close()


def test_oracle_actions_step_with_skip_oracle_false_and_others_do_not(fake_vima: FakePybullet) -> None:
    env = VimaBenchEnv("rearrange", "L1")
    env.reset(seed=0)
    action = env.oracle_action()
    assert action is not None and action["pose0_position"][0] == np.float32(0.75)  # clipped into the space
    env.step({k: v.copy() for k, v in action.items()})  # a copy (as a recorder may pass) is still the oracle's
    other = {k: v.copy() for k, v in action.items()}
    other["pose1_position"] = np.array([0.3, 0.2], np.float32)
    env.step(other)
    env.step(action)  # handed out once: stepping it again is not the oracle stepping
    assert env._env.skip_flags == [False, True, True]
    env.close()


def test_oracle_succeeds_through_the_evaluator(fake_vima: FakePybullet) -> None:
    """The whole path (plan, jobs, pool, lock-step rollout) with one env per job: a task switch must not leave the
    first task's env alive on client 0, and every episode must start on client 0 and step the oracle as VIMA."""
    FakeEnv.fail_seeds = {7}
    results = evaluate("oracle", partition="L1", tasks="T1,T3", episodes_per_task=3, workers=0,
                       backend="vima", seed_base=6, allow_training_seeds=True, progress=False)  # fmt: skip
    rows = results["episodes"]
    assert len(rows) == 6 and all(r["outcome"] == "success" for r in rows), rows
    assert fake_vima.clients == set()
    assert results["settings"]["envs_per_worker"] == 1  # the default 4 became the backend's one live env


def test_the_real_package_runs_an_oracle_episode() -> None:
    pytest.importorskip("vima_bench")
    from midas.evaluate.backends import VimaBenchBackend

    env = VimaBenchBackend().make("visual_manipulation", "L1")
    obs, info = env.reset(seed=42)
    assert set(obs["rgb"]) == {"front", "top"} and env.step_limit == 5 and "{" in env.prompt
    _, _, terminated, truncated, info = env.step(env.oracle_action())
    assert terminated and info["success"]
    env.close()


def test_fidelity_says_so_in_one_line_and_exits_0_without_the_original(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.setitem(sys.modules, "vima_bench", None)
    monkeypatch.setattr(sys, "argv", ["fidelity.py"])
    assert fidelity.main() == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and "not importable" in out


def test_fidelity_template_ignores_drawn_words_but_not_fixed_ones_or_slots() -> None:
    match = fidelity.template_match
    vima = ["Rotate the {dragged_obj} 30 degrees.", "Rotate the {dragged_obj} 150 degrees."]
    assert match(["Rotate the {dragged_obj} 90 degrees.", "Rotate the {dragged_obj} 60 degrees."], vima) == "same"
    assert match(["Turn the {dragged_obj} 90 degrees."], vima) == "+Turn -Rotate"
    assert match(["Rotate the {dragged_obj_1} 90 degrees."], vima) == "+{dragged_obj_1} -{dragged_obj}"
