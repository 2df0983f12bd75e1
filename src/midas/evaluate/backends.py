"""Where episodes run: the midas benchmark (default) or the original VIMA-Bench when `vima_bench` is installed.

The evaluator only needs the small `EvalEnv` surface below, which `midas.bench.env.MidasEnv` has natively. The
original benchmark uses the old gym API (seed at construction, `reset()` returning the observation alone, a
4-tuple `step`, no step cap), so `VimaBenchEnv` adapts it; running the same policy through both backends is how
we check that our simulator ranks policies the way the original does."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from midas.contract import BONUS_STEPS, LEVEL_LONG_NAMES, RULES_VERSION, SCENE_VERSION, VIMA_TASKS
from midas.errors import ConfigError, EnvironmentFault

BACKENDS = ("midas", "vima")  # the simulators `get_backend` adapts
RESET_TRIES = 10  # the original evaluation's reset retries, seed + 1 each (its ResetFaultToleranceWrapper)


class EvalEnv(Protocol):
    """What the evaluator uses of an env (the Gymnasium API plus VIMA's prompt structures and oracle)."""

    prompt: str
    prompt_assets: dict
    meta_info: dict
    step_limit: int

    def reset(self, *, seed: int) -> tuple[dict, dict]: ...

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]: ...

    def oracle_action(self) -> dict | None: ...

    def close(self) -> None: ...


class MidasBackend:
    """The midas benchmark: one `MidasEnv` per (task, level), reset with each episode's seed."""

    name = "midas"
    max_live_envs: int | None = None  # each MidasEnv passes its own pybullet client everywhere: no cap
    # Which revision of the scenes the episodes see: results and episode logs record it, because the same policy
    # scores differently on another revision (docs/results.md) and a resumed log must not mix two.
    scene_version: int | None = SCENE_VERSION
    rules_version: int | None = RULES_VERSION  # likewise the revision of the tasks' success/failure rules

    def available_tasks(self) -> set[str]:
        from midas.bench.tasks import TASKS

        return set(TASKS)

    def make(self, task: str, level: str) -> EvalEnv:
        from midas.bench.env import MidasEnv

        return MidasEnv(task, level)


class VimaBenchEnv:
    """The original VIMA-Bench env behind the `EvalEnv` surface, run the way the original's own scripts run it.

    VIMA seeds at construction and again through `env.seed(s)` before `reset()`, so the env is built at the first
    reset and re-seeded for later episodes. The step cap is read when the env is built, as VIMA's TimeLimitWrapper
    does (so Follow Motion gets 4 + 2 = 6 steps even though its oracle needs 2 after reset).

    Three rules come from the original, and each changes results when broken:
    - its end effectors call pybullet without a `physicsClientId`, so they act on client 0 and only the env that
      owns client 0 can pick anything up: an env built on another client is refused (`EnvironmentFault`), and the
      backend declares `max_live_envs = 1` so the evaluator's `EnvPool` never builds a second one;
    - pose sampling can fail (`ValueError`) and the original's evaluation then retries with seed + 1, up to
      `RESET_TRIES` times; `info["reset_seed"]` tells which seed the episode ran;
    - its scripts step the oracle's actions with `skip_oracle=False`, which advances the oracle-only goals (e.g.
      moving a distractor out of the way in Rearrange); a policy's action keeps the default `skip_oracle=True`."""

    def __init__(self, task: str, level: str) -> None:
        self.task_name, self.level = task, level
        self._env: Any = None
        self._steps = 0
        self._oracle: Any = None
        self._oracle_given: dict | None = None
        self._last_obs: dict | None = None
        self.step_limit = 0

    def _build(self, seed: int) -> None:
        vima_bench = import_vima_bench()
        specs = getattr(vima_bench, "PARTITION_TO_SPECS", None)
        if specs is None:
            from vima_bench.tasks import PARTITION_TO_SPECS as specs
        kwargs = specs["test"][LEVEL_LONG_NAMES[self.level]].get(self.task_name) or {}
        env = vima_bench.make(self.task_name, modalities=["rgb", "segm"], task_kwargs=kwargs, seed=seed)
        client = getattr(env, "client_id", 0)
        if client != 0:
            env.close()
            raise EnvironmentFault(
                f"the original VIMA-Bench env for {self.task_name} got pybullet client {client}, not 0: its end "
                "effectors act on client 0 only, so another pybullet client is open in this process; keep one VIMA "
                "env per process and build it before any other pybullet env"
            )
        self._env = env
        self.step_limit = int(env.task.oracle_max_steps) + BONUS_STEPS

    @property
    def original(self) -> Any:
        """The original env itself (None before the first reset), for measurements past the `EvalEnv` surface:
        benchmarks/fidelity.py reads its pybullet client and object ids."""
        return self._env

    def scene_description(self) -> Any:
        """The scene just reset, as a `midas.bench.twin.SceneSpec` that `MidasEnv.reset(options={"scene": ...})`
        builds: the vima half of a twin episode (benchmarks/twins.py; what is read: `midas.evaluate.vima_scene`)."""
        from midas.evaluate.vima_scene import read_scene

        if self._env is None:
            raise RuntimeError("call reset() before scene_description()")
        return read_scene(self._env, self.task_name)

    @property
    def prompt(self) -> str:
        return self._env.prompt

    @property
    def prompt_assets(self) -> dict:
        return self._env.prompt_assets

    @property
    def meta_info(self) -> dict:
        return self._env.meta_info

    def reset(self, *, seed: int) -> tuple[dict, dict]:
        """Reset with `seed`, or the next seeds when the scene cannot be sampled, as the original's evaluation does."""
        errors: list[str] = []
        for k in range(RESET_TRIES):
            try:
                if self._env is None:
                    self._build(seed + k)
                else:
                    self._env.seed(seed + k)
                obs = self._env.reset()
            except EnvironmentFault:
                raise
            except Exception as err:  # the original retries on any reset error, whatever its type
                errors.append(f"seed {seed + k}: {type(err).__name__}: {err}")
                continue
            self._steps = 0
            self._oracle = self._oracle_given = None
            self._last_obs = obs
            return obs, {"prompt": self.prompt, "success": False, "failure": False, "reset_seed": seed + k}
        raise RuntimeError(f"VIMA-Bench reset failed {RESET_TRIES} times (seeds {seed}..{seed + RESET_TRIES - 1}); "
                           f"last: {errors[-1]}")  # fmt: skip

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        skip_oracle = not _same_action(action, self._oracle_given)
        self._oracle_given = None
        obs, reward, done, info = self._env.step(action, skip_oracle=skip_oracle)
        self._steps += 1
        self._last_obs = obs
        truncated = not done and self._steps >= self.step_limit
        return obs, float(reward), bool(done), truncated, dict(info)

    def oracle_action(self) -> dict | None:
        """VIMA's scripted oracle for the current state, clipped into the action space as VIMA's own scripts do;
        remembered so that stepping it passes `skip_oracle=False`, as those scripts do."""
        if self._oracle is None:
            self._oracle = self._env.task.oracle(self._env)
        action = self._oracle.act(self._last_obs)
        if action is None:
            return None
        space = self._env.action_space
        self._oracle_given = {
            k: np.clip(np.asarray(v, np.float32), space[k].low, space[k].high) for k, v in action.items()
        }
        return self._oracle_given

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


def _same_action(action: dict, oracle: dict | None) -> bool:
    """Whether `action` is the oracle action handed out last (by value: a recorder or a wrapper may copy it)."""
    if oracle is None or set(action) != set(oracle):
        return False
    return all(np.array_equal(np.asarray(action[k]), oracle[k]) for k in oracle)


def import_vima_bench() -> Any:
    """The original package, or a one-line `ConfigError` saying it is missing (and what failed to import)."""
    try:
        import vima_bench
    except ImportError as err:
        raise ConfigError(
            f"backend 'vima' needs the original VIMA-Bench (`vima_bench` package), which cannot be imported here "
            f"({err}); install it beside midas (docs/evaluation.md) or use --backend midas"
        ) from err
    return vima_bench


class VimaBenchBackend:
    """VIMA-Bench's 17 tasks at its four test levels (it has no T18-T21 and no midas prompt transforms).

    `max_live_envs = 1`: the original's end effectors act on pybullet client 0, so one live env per process is
    all that works; `EnvPool` closes the others before building and refuses a job of several at once."""

    name = "vima"
    max_live_envs: int | None = 1
    scene_version: int | None = None  # the original's scenes: its revision is the installed vima_bench
    rules_version: int | None = None  # and its rules

    def __init__(self) -> None:
        import_vima_bench()

    def available_tasks(self) -> set[str]:
        return set(VIMA_TASKS)

    def make(self, task: str, level: str) -> EvalEnv:
        return VimaBenchEnv(task, level)


def get_backend(name: str) -> MidasBackend | VimaBenchBackend:
    if name == "midas":
        return MidasBackend()
    if name == "vima":
        return VimaBenchBackend()
    raise ConfigError(f"unknown backend {name!r}; valid backends: {', '.join(BACKENDS)}")
