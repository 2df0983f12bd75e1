"""The knobs of an evaluation (`EvalSettings`), each checked when the settings are made, so a bad value is one
line naming the knob before any worker starts; and what results.json's `settings` records of them, with the
provenance (`git_commit`) that makes a number traceable. The partition and task names are checked against the
suites by `suites.plan`, the first thing `evaluate` does with them."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from midas.cluster import check_executor
from midas.contract import EVAL_SEED_BASE
from midas.errors import ConfigError
from midas.evaluate.backends import BACKENDS


def git_commit(short: bool = True) -> str | None:
    """The commit of this source tree (None outside a git checkout): results and model cards record it."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", *(["--short"] if short else []), "HEAD"],
            check=False,
            cwd=Path(__file__).parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


MAX_EPISODES_PER_TASK = 1_000_000  # a million episodes per task-level is weeks of simulation: more is a typo


def check_eval_seeds(seed_base: int, episodes_per_task: int, allow_training_seeds: bool) -> None:
    """Refuse seeds an evaluation must not use (called once both are known to be integers >= their floor): counts
    past any real run (refused here, before planning lists them all), seeds past the largest scene seed and, unless
    allowed, seeds below EVAL_SEED_BASE, where `midas data generate` draws the training episodes: a policy scored
    there is scored on the scenes it was trained on, which is no test result."""
    if episodes_per_task > MAX_EPISODES_PER_TASK:
        raise ConfigError(f"--episodes-per-task must be in [1, {MAX_EPISODES_PER_TASK:,}], got {episodes_per_task:,}")
    if seed_base + episodes_per_task > 2**32:
        raise ConfigError(f"--seed {seed_base} + {episodes_per_task:,} episodes passes 2**32, the largest scene seed")
    if seed_base < EVAL_SEED_BASE and not allow_training_seeds:
        raise ConfigError(
            f"--seed {seed_base} is inside the training seed range (below {EVAL_SEED_BASE}): these are the episodes "
            "`midas data generate` trains on; use a seed >= that, or pass --allow-training-seeds to measure on "
            "training scenes (results.json records it)"
        )


@dataclass(frozen=True)
class EvalSettings:
    """The knobs of an evaluation (`evaluate`'s arguments after the policy); see `evaluate` for what they do."""

    partition: str = "all"
    tasks: str | list[str] | None = None
    episodes_per_task: int = 100
    workers: int = 2
    out: str | Path | None = None
    seed_base: int = EVAL_SEED_BASE
    videos_per_task: int = 2
    pure_text: bool = False
    envs_per_worker: int = 4
    backend: str = "midas"
    progress: bool = True
    threads_per_worker: int = 1
    max_worker_restarts: int | None = None
    executor: str = "local"
    ray_address: str | None = None
    allow_training_seeds: bool = False

    def __post_init__(self) -> None:
        _typed(self, "partition", str)
        if self.tasks is not None and not isinstance(self.tasks, str):
            _typed(self, "tasks", list)
        for knob, least in (("episodes_per_task", 1), ("workers", 0), ("envs_per_worker", 1), ("seed_base", 0),
                            ("videos_per_task", 0), ("threads_per_worker", 1)):  # fmt: skip
            _at_least(self, knob, least)
        if self.max_worker_restarts is not None:
            _at_least(self, "max_worker_restarts", 0)
        for knob in ("pure_text", "progress", "allow_training_seeds"):
            _typed(self, knob, bool)
        check_eval_seeds(self.seed_base, self.episodes_per_task, self.allow_training_seeds)
        if self.backend not in BACKENDS:
            raise ConfigError(f"unknown backend {self.backend!r}; valid backends: {', '.join(BACKENDS)}")
        if self.out is not None:
            _typed(self, "out", (str, Path))
        check_executor(self.executor, self.ray_address)
        if self.executor == "ray" and self.workers == 0:
            raise ConfigError("--executor ray needs --workers >= 1 (the number of Ray actors)")

    @property
    def out_dir(self) -> Path | None:
        return Path(self.out) if self.out is not None else None

    @property
    def videos(self) -> int:
        """GIFs per cell: none without an out folder to hold them."""
        return self.videos_per_task if self.out else 0

    @property
    def video_dir(self) -> Path | None:
        return self.out_dir / "videos" if self.out_dir is not None and self.videos_per_task > 0 else None

    @property
    def tasks_text(self) -> str | None:
        return self.tasks if isinstance(self.tasks, str) or self.tasks is None else ",".join(self.tasks)

    @property
    def restarts(self) -> int:
        return self.max_worker_restarts if self.max_worker_restarts is not None else 2 * self.workers + 2

    def plan(self, fingerprint: str, scene_version: int | None, rules_version: int | None) -> dict:
        """What the episode log checks on resume: everything that changes which episodes run, or how."""
        return {"policy": fingerprint, "backend": self.backend, "scene_version": scene_version,
                "rules_version": rules_version,
                "partition": self.partition, "tasks": self.tasks_text,
                "episodes_per_task": self.episodes_per_task, "seed_base": self.seed_base,
                "videos_per_task": self.videos, "pure_text": self.pure_text,
                "envs_per_worker": self.envs_per_worker}  # fmt: skip

    def described(
        self, label: str, fingerprint: str, started: str, scene_version: int | None, rules_version: int | None
    ) -> dict:
        """results.json's `settings`: the knobs and the protocol facts that make numbers differ between papers."""
        seeds = (f"episode i of every task uses seed {self.seed_base} + i (i = 0..{self.episodes_per_task - 1}); "
                 f"training seeds are below {EVAL_SEED_BASE}"
                 + ("; training seeds allowed (--allow-training-seeds): not a test result"
                    if self.allow_training_seeds and self.seed_base < EVAL_SEED_BASE else ""))  # fmt: skip
        return {
            "policy": label, "policy_fingerprint": fingerprint, "backend": self.backend,
            "scene_version": scene_version, "rules_version": rules_version,
            "partition": self.partition, "tasks": self.tasks_text, "episodes_per_task": self.episodes_per_task,
            "seed_base": self.seed_base, "seeds": seeds, "allow_training_seeds": self.allow_training_seeds,
            "step_cap": "the env's step_limit (oracle max steps + 2), as VIMA's evaluation",
            "segmentation": "ground truth: observations carry the simulator's segmentation masks (as in the paper)",
            "pure_text": self.pure_text, "workers": self.workers, "envs_per_worker": self.envs_per_worker,
            "executor": self.executor, "videos_per_task": self.videos, "started": started, "git_commit": git_commit(),
            "python": sys.version.split()[0],
        }  # fmt: skip


_KINDS = {int: "an integer", bool: "true or false", str: "a string", list: "a list", Path: "a path"}


def _typed(settings: EvalSettings, knob: str, kind: type | tuple[type, ...]) -> None:
    value = getattr(settings, knob)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        names = " or ".join(_KINDS[k] for k in (kind if isinstance(kind, tuple) else (kind,)))
        raise ConfigError(f"evaluation setting {knob} must be {names}, got {value!r}")


def _at_least(settings: EvalSettings, knob: str, least: int) -> None:
    _typed(settings, knob, int)
    value = getattr(settings, knob)
    if value < least:
        raise ConfigError(f"evaluation setting {knob} must be >= {least}, got {value}")
