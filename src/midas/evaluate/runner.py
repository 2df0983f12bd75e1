"""Run an evaluation: `evaluate(policy, settings)` plans the episodes (`suites.plan`), cuts them into jobs, resumes
from the episode log (`episode_log`), runs the rest in this process, on local worker processes (`workers`) or on
Ray actors (`ray_pool`), each job a lock-step batch of episodes (`lockstep`), and writes the results folder.

Episode i of every cell uses seed `seed_base + i`; jobs are cut from the episode list the same way whatever the
number of workers, and the reference policies draw from per-episode generators, so a rerun reproduces every
episode (timings aside)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from datetime import datetime, timezone
from typing import Any

from midas.evaluate.backends import get_backend
from midas.evaluate.episode_log import EPISODE_LOG, EpisodeLog, policy_fingerprint, resume_jobs
from midas.evaluate.lockstep import Emit, EpisodeRecord
from midas.evaluate.policies import PolicySpec, parse_policy_spec
from midas.evaluate.results import CRASHED
from midas.evaluate.settings import EvalSettings
from midas.evaluate.suites import EvalItem, plan
from midas.evaluate.workers import WorkerPool, make_jobs, run_in_process


class _Progress:
    """tqdm bar over episodes with the running success rate."""

    def __init__(self, total: int, label: str, enabled: bool, resumed: Sequence[EpisodeRecord] = ()) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=total, initial=len(resumed), desc=f"eval {label}", unit="ep", disable=not enabled, dynamic_ncols=True
        )
        self.done, self.successes = len(resumed), sum(r.success for r in resumed)

    def add(self, record: EpisodeRecord) -> None:
        self.done += 1
        self.successes += record.success
        self.bar.update(1)
        self.bar.set_postfix_str(
            f"success {100 * self.successes / self.done:.1f}% ({record.group} T{record.task_number})"
        )

    def close(self) -> None:
        self.bar.close()


def _run_jobs(spec: PolicySpec, settings: EvalSettings, jobs: list[list[EvalItem]], emit: Emit) -> tuple[int, int]:
    """Run `jobs` in this process (`workers=0`), a `WorkerPool` or, with executor "ray", a `RayPool`; returns
    (worker crashes, episodes rerun)."""
    s = settings
    if s.workers == 0:
        run_in_process(spec, s.backend, jobs, s.video_dir, emit)
        return 0, 0
    if s.executor == "ray":
        from midas.evaluate.ray_pool import RayPool

        ray_pool = RayPool(spec, s.backend, jobs, s.video_dir, emit, s.threads_per_worker, s.restarts, s.ray_address)
        return ray_pool.run(s.workers)
    pool = WorkerPool(spec, s.backend, jobs, s.video_dir, emit, s.threads_per_worker, s.restarts)
    return pool.run(s.workers)


def _settings_for_backend(args: tuple, knobs: dict[str, Any]) -> tuple[EvalSettings, Any]:
    """`evaluate`'s settings (an `EvalSettings` or its fields) and their backend. A simulator that allows fewer live
    envs per process (the original VIMA-Bench: one) gets smaller jobs; results.json and the episode log record the
    value used."""
    settings = replace(args[0], **knobs) if args and isinstance(args[0], EvalSettings) else EvalSettings(*args, **knobs)
    be = get_backend(settings.backend)
    if be.max_live_envs is not None and settings.envs_per_worker > be.max_live_envs:
        settings = replace(settings, envs_per_worker=be.max_live_envs)
    return settings, be


def evaluate(policy_spec: PolicySpec | str | Callable[[], Any], *args: Any, **knobs: Any) -> dict:
    """Evaluate a policy on a partition (L1..L4, all) or suite (icl, new, text) and return the results dict.

    `policy_spec`: "oracle", "random", a checkpoint directory, a `PolicySpec`, or a picklable zero-argument
    callable returning an agent. The rest is an `EvalSettings`, or its fields as arguments (partition and tasks
    may come positionally). `workers=0` runs in this process (no crash isolation; for profiling). When `out` is
    given, results.json/.md/.csv, plots and `videos_per_task` GIFs per cell are written there, and finished
    episodes go to `out/episodes.jsonl` as they finish: calling again with the same out, policy and plan resumes
    (same results, timings aside); a changed policy or plan is refused (`EpisodeLog`)."""
    from midas.evaluate.results import build_results, write_outputs

    spec = parse_policy_spec(policy_spec)
    s, be = _settings_for_backend(args, knobs)
    cells, items = plan(s.partition, s.tasks, s.episodes_per_task, s.seed_base, s.videos, s.pure_text,
                        be.available_tasks())  # fmt: skip
    if s.video_dir is not None:
        s.video_dir.mkdir(parents=True, exist_ok=True)
    jobs = make_jobs(items, s.envs_per_worker)
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    fingerprint = policy_fingerprint(spec)
    log, recorded = None, {}
    if s.out_dir is not None:
        log = EpisodeLog(
            s.out_dir / EPISODE_LOG,
            {"plan": s.plan(fingerprint, be.scene_version, be.rules_version), "started": started},
        )
        recorded, first_started = log.load()
        started = first_started or started
    rows, todo = resume_jobs(jobs, recorded)
    resumed = len(rows)
    bar = _Progress(len(items), spec.label, s.progress, rows)

    def emit(record: EpisodeRecord) -> None:
        rows.append(record)
        if log is not None:
            log.append(record)
        bar.add(record)

    t0 = time.perf_counter()
    try:
        crashes, rerun = _run_jobs(spec, s, todo, emit)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    ran = len(rows) - resumed
    timing = {
        "wall_seconds": round(wall, 2), "episodes": len(rows), "episodes_resumed": resumed,
        "episodes_per_second": round(ran / wall, 3) if wall > 0 and ran else None, "worker_crashes": crashes,
        "episodes_rerun_after_crash": rerun, "episodes_lost": sum(r.outcome == CRASHED for r in rows),
    }  # fmt: skip
    results = build_results(
        cells,
        [r.as_row() for r in rows],
        s.described(spec.label, fingerprint, started, be.scene_version, be.rules_version),
        timing,
    )
    if s.out_dir is not None:
        write_outputs(results, s.out_dir)
    return results
