"""The agent interface the evaluator drives, its batched form, and the two reference agents.

An agent is whatever acts in the benchmark: a trained policy (midas.policy's `Policy` is the model; its runner is
an agent), the oracle or the random floor. It sees what a VIMA agent sees: the prompt, its image assets and the
meta info at reset, then one observation per step. The evaluator runs several envs of one task in lock-step, so it
talks to the batched form; `as_batch_agent` turns any single-env agent into it by looping. The oracle (ceiling
row) is the only agent that needs the env itself, which it receives through `bind_envs` before each batch."""

from __future__ import annotations

import copy
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from midas.bench.runner import random_action, random_generator
from midas.contract import ACTION_HIGH, ACTION_LOW

PromptContext = tuple[str, dict, dict]  # (prompt, prompt_assets, meta_info)


@runtime_checkable
class Agent(Protocol):
    """One env at a time. `act` returns an env action dict (pose0/pose1 position and rotation), or None to stop."""

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None: ...

    def act(self, obs: dict) -> dict | None: ...


@runtime_checkable
class BatchAgent(Protocol):
    """Several envs in lock-step. `reset_batch` starts one episode per slot; `act_batch` gets one entry per slot,
    in the same order, with None for slots whose episode has already ended (return None there). A slot's entry in
    the returned list may be an `ActionError` to fail that episode alone; raising fails every live slot."""

    def reset_batch(self, contexts: Sequence[PromptContext]) -> None: ...

    def act_batch(self, observations: Sequence[dict | None]) -> list[Any]: ...


@dataclass(frozen=True)
class ActionError:
    """A per-slot failure inside a batch: the episode is recorded as failed with `reason`, the others go on."""

    reason: str


def error_summary(err: BaseException, frames: int = 3) -> str:
    """`Type: message (at file:line in fn, ...)`: enough to find the bug without a full traceback per episode."""
    tb = traceback.extract_tb(err.__traceback__)[-frames:]
    where = " <- ".join(f"{Path(f.filename).name}:{f.lineno} in {f.name}" for f in reversed(tb))
    msg = f"{type(err).__name__}: {err}"
    return f"{msg} (at {where})" if where else msg


class LoopedBatchAgent:
    """The batched interface over a single-env agent, by looping over the slots.

    A single-env agent keeps one episode's state, so each slot gets its own copy: the given object serves slot 0
    and slots 1.. get deep copies made before any episode starts (a loaded checkpoint is read from disk once)."""

    def __init__(self, agent: Agent) -> None:
        self._slots: list[Agent] = [agent]
        self._errors: list[str | None] = []
        self._envs: Sequence[Any] = ()

    def bind_envs(self, envs: Sequence[Any]) -> None:
        self._envs = envs

    def reset_batch(self, contexts: Sequence[PromptContext]) -> None:
        while len(self._slots) < len(contexts):
            self._slots.append(copy.deepcopy(self._slots[0]))
        self._errors = []
        for k, (prompt, assets, meta) in enumerate(contexts):
            agent = self._slots[k]
            bind = getattr(agent, "bind_envs", None)
            if callable(bind):
                bind(list(self._envs[k : k + 1]))
            try:
                agent.reset(prompt, assets, meta)
                self._errors.append(None)
            except Exception as err:  # a broken episode must not stop the run
                self._errors.append(f"policy.reset raised {error_summary(err)}")

    def act_batch(self, observations: Sequence[dict | None]) -> list[Any]:
        actions: list[Any] = []
        for k, obs in enumerate(observations):
            error = self._errors[k] if k < len(self._errors) else "act_batch called with more slots than reset_batch"
            if obs is None:
                actions.append(None)
            elif error is not None:
                actions.append(ActionError(error))
            else:
                try:
                    actions.append(self._slots[k].act(obs))
                except Exception as err:  # a broken episode must not stop the run
                    actions.append(ActionError(f"policy.act raised {error_summary(err)}"))
        return actions


def as_batch_agent(agent: Any) -> Any:
    """`agent` itself when it has reset_batch/act_batch; otherwise a `LoopedBatchAgent` around it."""
    if callable(getattr(agent, "reset_batch", None)) and callable(getattr(agent, "act_batch", None)):
        return agent
    if not (callable(getattr(agent, "reset", None)) and callable(getattr(agent, "act", None))):
        raise TypeError(f"{type(agent).__name__} is not a policy: it needs reset()/act() or reset_batch()/act_batch()")
    return LoopedBatchAgent(agent)


class OracleAgent:
    """The task oracle of each bound env: the ceiling row of every table. Its actions depend only on the env state,
    so it needs `bind_envs` (the evaluator calls it) rather than the observation."""

    def __init__(self) -> None:
        self._envs: Sequence[Any] = ()

    def bind_envs(self, envs: Sequence[Any]) -> None:
        self._envs = envs

    def reset_batch(self, contexts: Sequence[PromptContext]) -> None:
        if len(self._envs) < len(contexts):
            raise RuntimeError(
                f"OracleAgent has {len(self._envs)} bound envs for {len(contexts)} episodes; call bind_envs first"
            )

    def act_batch(self, observations: Sequence[dict | None]) -> list[Any]:
        actions: list[Any] = []
        for k, obs in enumerate(observations):
            if obs is None:
                actions.append(None)
                continue
            try:
                actions.append(self._envs[k].oracle_action())
            except Exception as err:  # an oracle bug fails its episode only
                actions.append(ActionError(f"oracle_action raised {error_summary(err)}"))
        return actions

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        self.reset_batch([(prompt, prompt_assets, meta_info)])

    def act(self, obs: dict) -> dict | None:
        action = self.act_batch([obs])[0]
        if isinstance(action, ActionError):
            raise RuntimeError(action.reason)
        return action


class RandomAgent:
    """Uniform pick and place points in the action bounds and a uniform place yaw: the floor row.

    Each episode's generator is seeded from its own env seed (`meta_info["seed"]`), so results do not depend on
    how episodes are batched or spread over workers."""

    def __init__(self) -> None:
        self._rngs: list[Any] = []
        self._bounds: list[tuple[Any, Any]] = []

    def reset_batch(self, contexts: Sequence[PromptContext]) -> None:
        self._rngs, self._bounds = [], []
        for _, _, meta in contexts:
            if "seed" not in meta:
                raise ValueError("RandomAgent needs meta_info['seed'] to stay reproducible")
            bounds = meta.get("action_bounds", {"low": ACTION_LOW, "high": ACTION_HIGH})
            self._rngs.append(random_generator(int(meta["seed"])))
            self._bounds.append((bounds["low"], bounds["high"]))

    def act_batch(self, observations: Sequence[dict | None]) -> list[Any]:
        return [
            None if obs is None else random_action(rng, *bounds)
            for obs, rng, bounds in zip(observations, self._rngs, self._bounds, strict=True)
        ]

    def reset(self, prompt: str, prompt_assets: dict, meta_info: dict) -> None:
        self.reset_batch([(prompt, prompt_assets, meta_info)])

    def act(self, obs: dict) -> dict | None:
        return self.act_batch([obs])[0]


@dataclass(frozen=True)
class PolicySpec:
    """How a worker process builds its policy: picklable, so each spawned worker loads the policy once itself.

    kind "oracle" and "random" are the reference rows; "checkpoint" loads `midas.policy.load_policy(checkpoint)`;
    "factory" calls a module-level zero-argument callable (tests and custom policies)."""

    kind: str
    checkpoint: str | None = None
    factory: Callable[[], Any] | None = None

    @property
    def label(self) -> str:
        if self.kind == "checkpoint":
            return f"checkpoint:{self.checkpoint}"
        if self.kind == "factory":
            return f"factory:{getattr(self.factory, '__module__', '?')}.{getattr(self.factory, '__qualname__', '?')}"
        return self.kind

    def build(self) -> Any:
        """The batched agent this spec names (called inside the worker)."""
        if self.kind == "oracle":
            return OracleAgent()
        if self.kind == "random":
            return RandomAgent()
        if self.kind == "checkpoint":
            return as_batch_agent(load_checkpoint_policy(self.checkpoint or ""))
        if self.kind == "factory" and self.factory is not None:
            return as_batch_agent(self.factory())
        raise ValueError(f"unknown policy spec {self!r}")


def parse_policy_spec(value: PolicySpec | str | Callable[[], Any]) -> PolicySpec:
    """ "oracle", "random", a checkpoint directory, or a picklable zero-argument callable returning a policy."""
    if isinstance(value, PolicySpec):
        return value
    if callable(value):
        return PolicySpec("factory", factory=value)
    if value in ("oracle", "random"):
        return PolicySpec(value)
    path = Path(value)
    if not path.exists():
        raise FileNotFoundError(f"policy {value!r} is neither 'oracle', 'random' nor an existing checkpoint directory")
    return PolicySpec("checkpoint", checkpoint=str(path.resolve()))


def load_checkpoint_policy(checkpoint_dir: str) -> Any:
    """`midas.policy.load_policy(checkpoint_dir)`, imported late so evaluating oracle/random never needs torch.
    Loading checks the files (`Policy.from_pretrained`): a training checkpoint's weights and config must match
    the sha256 recorded when it was saved, so damaged weights stop the run as DamagedError (exit 3) naming the
    file instead of being measured as a policy; a released checkpoint (no record) must parse."""
    from midas.policy import load_policy

    return load_policy(checkpoint_dir)
