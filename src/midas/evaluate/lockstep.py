"""Episodes of one task and level stepped in lock-step (`LockstepJob`), so the agent sees one batch per step
(`BatchAgent`), on envs a worker keeps open between jobs (`EnvPool`); each finished episode is an
`EpisodeRecord`.

Each env is stepped through the benchmark's `Rollout`, the one rule for how a step ends an episode (`midas bench
run` uses it too). Every failure is contained to the episodes it concerns, and each episode is timed apart: wall
and CPU seconds, the agent's share of a batched call split evenly over the episodes it served."""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from midas.bench.runner import NO_ACTION, Rollout
from midas.errors import ConfigError
from midas.evaluate.backends import EvalEnv, get_backend
from midas.evaluate.policies import ActionError, error_summary
from midas.evaluate.suites import EvalItem, PromptTransform, prompt_transform

ENV_CACHE_KEYS = 2  # (task, level) env sets a worker keeps open; jobs arrive grouped by task, so 2 covers a switch


EpisodeKey = tuple[str, str, int]  # (group, task, index): what names an episode in the log


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished episode: a line of episodes.jsonl and a row of results.json's `episodes` (`as_row`, in this
    field order). `outcome` is one of success, task failure, step limit, terminated, no action, error, worker
    crashed; `reason` says more (the traceback summary for errors). `seconds` is wall time and `cpu_seconds` this
    worker's CPU time (env plus its share of each batched agent call): on a shared machine the second is the one
    that predicts run time; `policy_cpu_seconds` is the agent's part of it (the rest is the simulator and the
    runner)."""

    group: str
    level: str
    task: str
    task_number: int
    index: int
    seed: int
    prompt_mode: str
    success: bool
    outcome: str
    reason: str
    steps: int = 0
    step_limit: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    policy_cpu_seconds: float = 0.0
    video: str = ""

    @classmethod
    def of(
        cls, item: EvalItem, outcome: str, reason: str, steps: int = 0, step_limit: int = 0,
        seconds: float = 0.0, cpu_seconds: float = 0.0, policy_cpu_seconds: float = 0.0, video: str = "",
    ) -> EpisodeRecord:  # fmt: skip
        """The record of `item`'s episode; times are rounded to 0.1 ms, as the files keep them."""
        return cls(
            item.group, item.level, item.task, item.task_number, item.index, item.seed, item.prompt_mode,
            outcome == "success", outcome, reason, steps, step_limit, round(seconds, 4), round(cpu_seconds, 4),
            round(policy_cpu_seconds, 4), video,
        )  # fmt: skip

    @property
    def key(self) -> EpisodeKey:
        return self.group, self.task, self.index

    def as_row(self) -> dict:
        return asdict(self)


def episode_record(item: EvalItem, outcome: str, reason: str) -> dict:
    """The results row of an episode with no steps or timings: for tables built by hand (tests, report fixtures)."""
    return EpisodeRecord.of(item, outcome, reason).as_row()


Emit = Callable[[EpisodeRecord], None]


@dataclass
class _Slot:
    """One live episode inside a lock-step job; `obs` is None once it has ended."""

    item: EvalItem
    rollout: Rollout
    obs: dict | None
    prompt: str = ""
    assets: dict = field(default_factory=dict)
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    policy_cpu_seconds: float = 0.0

    @property
    def env(self) -> EvalEnv:
        return self.rollout.env

    def charge(self, spent: tuple[float, float], share: int = 1, policy: bool = False) -> None:
        """Add (wall, CPU) seconds, split evenly over the `share` episodes that were served together; `policy`
        marks the agent's calls, so a run can say how its CPU time splits between agent and simulator."""
        self.seconds += spent[0] / share
        self.cpu_seconds += spent[1] / share
        if policy:
            self.policy_cpu_seconds += spent[1] / share

    def record(self, outcome: str, reason: str, video: str = "") -> EpisodeRecord:
        return EpisodeRecord.of(
            self.item, outcome, reason, self.rollout.steps, self.rollout.step_limit, self.seconds, self.cpu_seconds,
            self.policy_cpu_seconds, video,
        )  # fmt: skip


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _elapsed(since: tuple[float, float]) -> tuple[float, float]:
    return time.perf_counter() - since[0], time.process_time() - since[1]


def _env_seconds(slot: _Slot, since: tuple[float, float]) -> tuple[float, float]:
    """(wall, CPU) of an env step without the recorder's rendering, so a recorded episode is timed like the rest."""
    wall, cpu = _elapsed(since)
    if slot.rollout.recorder is None:
        return wall, cpu
    video_wall, video_cpu = slot.rollout.recorder.take_overhead()
    return max(wall - video_wall, 0.0), max(cpu - video_cpu, 0.0)


class EnvPool:
    """The envs a worker owns, per (task, level), reused across jobs; the least recently used set is closed.

    A backend may cap the envs alive in one process (`max_live_envs`; the original VIMA-Bench's end effectors act
    on pybullet client 0, so only one of its envs works per process). The pool then closes the other sets before
    building one, and refuses a job that needs more envs at once than the cap rather than run broken envs."""

    def __init__(self, backend_name: str, keep: int = ENV_CACHE_KEYS) -> None:
        self.backend = get_backend(backend_name)
        self.keep = keep
        self.max_live: int | None = getattr(self.backend, "max_live_envs", None)
        self._sets: OrderedDict[tuple[str, str], list[EvalEnv]] = OrderedDict()

    def get(self, task: str, level: str, n: int) -> list[EvalEnv]:
        if self.max_live is not None and n > self.max_live:
            raise ConfigError(
                f"backend {self.backend.name!r} runs at most {self.max_live} live env(s) per process, but a job "
                f"needs {n} at once; evaluate with envs_per_worker={self.max_live} (--envs-per-worker {self.max_live})"
            )
        key = (task, level)
        envs = self._sets.pop(key, [])
        if self.max_live is not None:
            while self._sets and sum(map(len, self._sets.values())) + max(n, len(envs)) > self.max_live:
                self._close_oldest()
        while len(envs) < n:
            envs.append(self.backend.make(task, level))
        self._sets[key] = envs
        while len(self._sets) > self.keep:
            self._close_oldest()
        return envs[:n]

    def _close_oldest(self) -> None:
        for env in self._sets.popitem(last=False)[1]:
            env.close()

    def close(self) -> None:
        for envs in self._sets.values():
            for env in envs:
                env.close()
        self._sets.clear()


class LockstepJob:
    """Episodes of one task and level stepped together, so the agent gets one batch per step.

    Every failure is contained to the episodes it concerns: a reset or step that raises fails that episode, an
    ActionError fails its slot, and a batched call that raises fails the episodes still running."""

    def __init__(self, agent: Any, items: Sequence[EvalItem], video_dir: Path | None, emit: Emit) -> None:
        self.agent, self.items, self.video_dir, self.emit = agent, items, video_dir, emit
        self.slots: list[_Slot] = []

    def run(self, pool: EnvPool) -> None:
        first = self.items[0]
        envs = pool.get(first.task, first.level, len(self.items))
        transform = prompt_transform(first.prompt_mode)
        self.slots = [s for s in (self._open(it, env, transform) for it, env in zip(self.items, envs)) if s]
        if not self.slots or not self._reset_agent():
            return
        while any(s.obs is not None for s in self.slots) and self._step():
            pass

    def _open(self, item: EvalItem, env: EvalEnv, transform: PromptTransform) -> _Slot | None:
        """Reset the env and transform its prompt; a failure is that episode's error record."""
        t0 = _now()
        try:
            obs, _ = env.reset(seed=item.seed)
            prompt, assets = transform(item.task, env.prompt, env.prompt_assets)
            slot = _Slot(item, Rollout(env, int(env.step_limit)), obs, prompt, assets)
        except Exception as err:  # one bad scene must not stop the run
            wall, cpu = _elapsed(t0)
            reason = f"episode setup (env.reset, prompt transform) raised {error_summary(err)}"
            self.emit(EpisodeRecord.of(item, "error", reason, seconds=wall, cpu_seconds=cpu))
            return None
        slot.charge(_elapsed(t0))
        if item.record_video and self.video_dir is not None:
            from midas.bench.video import Recorder

            slot.rollout.recorder = Recorder(env)
            slot.rollout.recorder.start(obs)
        return slot

    def _finish(self, slot: _Slot, outcome: str, reason: str) -> None:
        video = ""
        recorder = slot.rollout.recorder
        if recorder is not None and self.video_dir is not None:
            item = slot.item
            name = f"{item.group}_T{item.task_number:02d}_{item.task}_{item.seed}.gif"
            title = f"{item.group} T{item.task_number} {item.task} seed {item.seed}"
            try:
                recorder.write(self.video_dir / name, slot.prompt, slot.assets, title, outcome)
                video = f"videos/{name}"
            except Exception as err:  # a broken GIF must not turn a result into an error
                reason = f"{reason}; video not written: {error_summary(err)}"
        self.emit(slot.record(outcome, reason, video))
        slot.obs = None

    def _fail_live(self, reason: str) -> None:
        for slot in self.slots:
            if slot.obs is not None:
                self._finish(slot, "error", reason)

    def _reset_agent(self) -> bool:
        bind = getattr(self.agent, "bind_envs", None)
        if callable(bind):
            bind([s.env for s in self.slots])
        t0 = _now()
        try:
            self.agent.reset_batch([(s.prompt, s.assets, s.env.meta_info) for s in self.slots])
        except Exception as err:
            self._fail_live(f"policy.reset_batch raised {error_summary(err)}")
            return False
        spent = _elapsed(t0)
        for s in self.slots:
            s.charge(spent, len(self.slots), policy=True)
        return True

    def _step(self) -> bool:
        """One batched agent call and one env step per live slot; False when the batch call failed them all."""
        live = [s for s in self.slots if s.obs is not None]
        t0 = _now()
        try:
            actions = list(self.agent.act_batch([s.obs for s in self.slots]))
        except Exception as err:
            self._fail_live(f"policy.act_batch raised {error_summary(err)}")
            return False
        spent = _elapsed(t0)
        if len(actions) != len(self.slots):
            self._fail_live(f"policy.act_batch returned {len(actions)} actions for {len(self.slots)} slots")
            return False
        for slot, action in zip(self.slots, actions):
            if slot.obs is not None:
                slot.charge(spent, len(live), policy=True)
                self._act(slot, action)
        return True

    def _act(self, slot: _Slot, action: Any) -> None:
        if isinstance(action, ActionError):
            self._finish(slot, "error", action.reason)
            return
        if action is None:
            self._finish(slot, *NO_ACTION)
            return
        t0 = _now()
        try:
            slot.obs, ended = slot.rollout.step(action)
        except Exception as err:  # e.g. an out-of-bounds action fails that episode only
            slot.charge(_env_seconds(slot, t0))
            self._finish(slot, "error", f"env.step raised {error_summary(err)}")
            return
        slot.charge(_env_seconds(slot, t0))
        if ended is not None:
            self._finish(slot, *ended)


def run_job(agent: Any, pool: EnvPool, items: Sequence[EvalItem], video_dir: Path | None, emit: Emit) -> None:
    """Run `items` (episodes of one task and level) in lock-step, calling `emit` with each finished episode."""
    LockstepJob(agent, items, video_dir, emit).run(pool)
