"""Evaluation on a Ray cluster: `workers` Ray actors, each building its agent and envs once (as a local worker
process does) and running jobs (up to `envs_per_worker` episodes of one task and level, in lock-step) that the
driver hands out one at a time.

The driver keeps everything a local run keeps: it writes each returned episode to `episodes.jsonl`, so a
killed run resumes from the log whichever executor ran it; the same jobs run with the same lock-step batches, so
the episodes equal a local run's; a dead actor is a crashed worker (`JobBook`: its unfinished episodes rerun
alone once, then count as lost) and is replaced while the crash budget lasts. Only GIFs are written by the
actors, so with videos the out folder must be on storage every node sees (checked before any work is sent)."""

from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path
from typing import Any

from midas.cluster import check_shared_folder, ray_session
from midas.errors import MidasError
from midas.evaluate.lockstep import Emit, EnvPool, EpisodeRecord, run_job
from midas.evaluate.policies import PolicySpec, error_summary
from midas.evaluate.suites import EvalItem
from midas.evaluate.workers import JobBook, raise_fatal


class EvalActor:
    """One evaluation worker on some node: its agent and env pool live as long as the actor."""

    def __init__(self, spec: PolicySpec, backend: str, video_dir: str | None, threads: int) -> None:
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
        self.video_dir = Path(video_dir) if video_dir else None
        self.fatal: tuple[str, MidasError | None] | None = None
        try:
            self.agent = spec.build()
            if "torch" in sys.modules:
                sys.modules["torch"].set_num_threads(threads)
            self.pool = EnvPool(backend)
        except BaseException as err:  # reported by `ready`; the driver stops the run with it
            self.fatal = (traceback.format_exc(), err if isinstance(err, MidasError) else None)

    def ready(self) -> tuple[str, MidasError | None] | None:
        return self.fatal

    def run(self, items: list[EvalItem]) -> tuple[list[EpisodeRecord], str | None]:
        """The job's finished episodes, and why the rest did not finish (an evaluator bug), if they did not."""
        records: list[EpisodeRecord] = []
        try:
            run_job(self.agent, self.pool, items, self.video_dir, records.append)
        except Exception as err:
            return records, f"evaluator error {error_summary(err)}"
        return records, None


class RayPool:
    """`WorkerPool`'s contract on Ray actors (one CPU per policy thread each)."""

    def __init__(
        self, spec: PolicySpec, backend: str, jobs: list[list[EvalItem]], video_dir: Path | None, emit: Emit,
        threads: int, max_restarts: int, address: str | None,
    ) -> None:  # fmt: skip
        self.spec, self.backend, self.video_dir, self.threads, self.address = spec, backend, video_dir, threads, address
        self.book = JobBook(jobs, emit, max_restarts)

    def run(self, workers: int) -> tuple[int, int]:
        """Drive `workers` actors until every job has an outcome; returns (worker crashes, episodes rerun)."""
        n = min(workers, len(self.book.pending))
        if n == 0:
            return self.book.result
        with ray_session(self.address, n * self.threads) as ray:
            if self.video_dir is not None:
                check_shared_folder(ray, self.video_dir)
            self._ray = ray
            self._actor = ray.remote(EvalActor).options(num_cpus=self.threads, max_restarts=0, max_task_retries=0)
            self._calls: dict[Any, tuple[str, Any, tuple[int, list[EvalItem]] | None]] = {}
            try:
                for _ in range(n):
                    self._spawn()
                while self._calls:
                    done, _ = ray.wait(list(self._calls), num_returns=1, timeout=1.0)
                    for ref in done:
                        self._settle(ref)
                if self.book.pending:
                    self.book.give_up()
            finally:
                for _, actor, _ in self._calls.values():
                    ray.kill(actor)
        return self.book.result

    def _spawn(self) -> None:
        video_dir = str(self.video_dir) if self.video_dir else None
        actor = self._actor.remote(self.spec, self.backend, video_dir, self.threads)
        self._calls[actor.ready.remote()] = ("ready", actor, None)

    def _assign(self, actor: Any) -> None:
        job = self.book.take()
        if job is None:
            self._ray.kill(actor)
            return
        self._calls[actor.run.remote(job[1])] = ("run", actor, job)

    def _settle(self, ref: Any) -> None:
        """One call came back: an actor ready (or unable to build its agent), a job's episodes, or a dead actor."""
        kind, actor, job = self._calls.pop(ref)
        outstanding = {it.key: it for it in job[1]} if job else {}
        try:
            answer = self._ray.get(ref)
        except self._ray.exceptions.RayActorError as err:  # the actor's process died (killed, out of memory)
            self._ray.kill(actor)
            how = f"Ray actor died: {type(err).__name__}"
            self.book.crashed(job[0] if job else None, outstanding, how)
            if self.book.may_replace:
                self._spawn()
            return
        if kind == "ready":
            if answer is not None:
                raise_fatal(self.spec, *answer)
        else:
            records, error = answer
            for record in records:
                outstanding.pop(record.key, None)
                self.book.emit(record)
            if error is not None:
                self.book.settle(outstanding, "error", error)
        self._assign(actor)
