"""Where episodes run: the midas benchmark (default) or the original VIMA-Bench when `vima_bench` is installed.

The evaluator only needs the small `EvalEnv` surface below, which `midas.bench.env.MidasEnv` has natively. The
original benchmark uses the old gym API (seed at construction, `reset()` returning the observation alone, a
4-tuple `step`, no step cap), so `VimaBenchEnv` adapts it; running the same policy through both backends is how
we check that our simulator ranks policies the way the original does."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from midas.contract import BONUS_STEPS, LEVEL_LONG_NAMES, VIMA_TASKS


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

    def available_tasks(self) -> set[str]:
        from midas.bench.tasks import TASKS

        return set(TASKS)

    def make(self, task: str, level: str) -> EvalEnv:
        from midas.bench.env import MidasEnv

        return MidasEnv(task, level)


class VimaBenchEnv:
    """The original VIMA-Bench env behind the `EvalEnv` surface.

    VIMA seeds at construction and again through `env.seed(s)` before `reset()`, so the env is built at the first
    reset and re-seeded for later episodes. The step cap is read when the env is built, as VIMA's TimeLimitWrapper
    does (so Follow Motion gets 4 + 2 = 6 steps even though its oracle needs 2 after reset)."""

    def __init__(self, task: str, level: str) -> None:
        self.task_name, self.level = task, level
        self._env: Any = None
        self._steps = 0
        self._oracle: Any = None
        self._last_obs: dict | None = None
        self.step_limit = 0

    def _build(self, seed: int) -> None:
        import vima_bench

        specs = getattr(vima_bench, "PARTITION_TO_SPECS", None)
        if specs is None:
            from vima_bench.tasks import PARTITION_TO_SPECS as specs
        kwargs = specs["test"][LEVEL_LONG_NAMES[self.level]].get(self.task_name) or {}
        self._env = vima_bench.make(self.task_name, modalities=["rgb", "segm"], task_kwargs=kwargs, seed=seed)
        self.step_limit = int(self._env.task.oracle_max_steps) + BONUS_STEPS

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
        if self._env is None:
            self._build(seed)
        else:
            self._env.seed(seed)
        obs = self._env.reset()
        self._steps = 0
        self._oracle = None
        self._last_obs = obs
        return obs, {"prompt": self.prompt, "success": False, "failure": False}

    def step(self, action: dict) -> tuple[dict, float, bool, bool, dict]:
        obs, reward, done, info = self._env.step(action)
        self._steps += 1
        self._last_obs = obs
        truncated = not done and self._steps >= self.step_limit
        return obs, float(reward), bool(done), truncated, dict(info)

    def oracle_action(self) -> dict | None:
        """VIMA's scripted oracle for the current state, clipped into the action space as VIMA's own scripts do."""
        if self._oracle is None:
            self._oracle = self._env.task.oracle(self._env)
        action = self._oracle.act(self._last_obs)
        if action is None:
            return None
        space = self._env.action_space
        return {k: np.clip(np.asarray(v, np.float32), space[k].low, space[k].high) for k, v in action.items()}

    def close(self) -> None:
        if self._env is not None:
            self._env.close()


class VimaBenchBackend:
    """VIMA-Bench's 17 tasks at its four test levels (it has no T18-T21 and no midas prompt transforms)."""

    name = "vima"

    def __init__(self) -> None:
        try:
            import vima_bench  # noqa: F401
        except ImportError as err:
            raise RuntimeError(
                "backend 'vima' needs the original VIMA-Bench (`vima_bench` package), which is not installed; "
                "see docs/evaluation.md"
            ) from err

    def available_tasks(self) -> set[str]:
        return set(VIMA_TASKS)

    def make(self, task: str, level: str) -> EvalEnv:
        return VimaBenchEnv(task, level)


def get_backend(name: str) -> MidasBackend | VimaBenchBackend:
    if name == "midas":
        return MidasBackend()
    if name == "vima":
        return VimaBenchBackend()
    raise ValueError(f"unknown backend {name!r}; valid backends: midas, vima")
