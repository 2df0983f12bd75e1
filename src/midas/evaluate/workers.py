"""The local executor: K spawned worker processes (`WorkerPool`), each with its own agent and `EnvPool`, over a
`JobBook` that both executors (this one and `ray_pool.RayPool`) use, so a crash is treated the same way on both.

Why this shape:
- Spawned workers (not forked) so a policy holding torch threads or pybullet clients never inherits a parent's
  state, and one that crashes takes only its own episodes down: the parent notices the dead process, starts a
  replacement, and reruns each unfinished episode once as a job of its own (so an episode that kills its worker
  every time takes no other episode with it). An episode whose rerun crashes too is recorded as "worker
  crashed": lost, reported apart and left out of the success rates (results.py), never counted as a failure;
  rerunning the evaluation with the same `out` runs the lost episodes again.
- Work is handed out one job at a time (up to `envs_per_worker` episodes of one task), so a crash costs at most one
  job and a slow task does not leave the other worker idle.
- Jobs are cut from the episode list the same way whatever the number of workers (`make_jobs`), so every
  episode faces the same lock-step batch in any run."""

from __future__ import annotations

import os
import sys
import traceback
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing import connection, get_context
from pathlib import Path
from typing import Any

from midas.errors import MidasError
from midas.evaluate.lockstep import Emit, EnvPool, EpisodeKey, EpisodeRecord, run_job
from midas.evaluate.policies import PolicySpec, error_summary
from midas.evaluate.results import CRASHED
from midas.evaluate.suites import EvalItem


def _worker_main(
    conn: connection.Connection, spec: PolicySpec, backend: str, video_dir: str | None, threads: int
) -> None:
    """Worker process: build the agent once, then run jobs until told to stop."""
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    os.environ.setdefault("MKL_NUM_THREADS", str(threads))
    try:
        agent = spec.build()
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(threads)
        pool = EnvPool(backend)
    except BaseException as err:  # reported to the parent, which stops the run with it
        # An expected failure (a damaged checkpoint: exit 3) goes up as itself, so the run ends with its one line.
        conn.send(("fatal", None, (traceback.format_exc(), err if isinstance(err, MidasError) else None)))
        return
    conn.send(("ready", None, None))
    vdir = Path(video_dir) if video_dir else None
    try:
        while True:
            msg = conn.recv()
            if msg[0] == "stop":
                break
            _, job_id, items = msg
            try:
                run_job(agent, pool, items, vdir, lambda rec, job_id=job_id: conn.send(("episode", job_id, rec)))
            except Exception as err:  # an evaluator bug fails the job's remaining episodes only
                conn.send(("job_error", job_id, f"evaluator error {error_summary(err)}"))
            conn.send(("done", job_id, None))
    finally:
        pool.close()


def make_jobs(items: Sequence[EvalItem], envs_per_worker: int) -> list[list[EvalItem]]:
    """Consecutive episodes of one (group, task, level), at most `envs_per_worker` per job."""
    jobs: list[list[EvalItem]] = []
    for item in items:
        if jobs and len(jobs[-1]) < envs_per_worker and jobs[-1][0].env_key == item.env_key:
            jobs[-1].append(item)
        else:
            jobs.append([item])
    return jobs


class JobBook:
    """The jobs of a run and what became of them, whoever runs them (`WorkerPool` here, `RayPool` on a cluster),
    so both executors treat a crash the same way.

    A crashed job's unfinished episodes are each queued again as a job of their own (ids from len(jobs) on), so
    an episode that kills its worker every time takes no other episode with it; one whose rerun crashes too is
    recorded as CRASHED ("lost"). When no worker is left, the jobs never run are recorded as CRASHED too."""

    def __init__(self, jobs: list[list[EvalItem]], emit: Emit, max_restarts: int) -> None:
        self.pending = deque(enumerate(jobs))
        self.emit, self.max_restarts = emit, max_restarts
        self.first_rerun_id = len(jobs)
        self.crashes = 0
        self.reruns: set[int] = set()  # ids of the one-episode jobs that rerun an episode lost to a crash

    def take(self) -> tuple[int, list[EvalItem]] | None:
        return self.pending.popleft() if self.pending else None

    def settle(self, outstanding: dict[EpisodeKey, EvalItem], outcome: str, reason: str) -> None:
        """Record every unfinished episode of a job with one outcome."""
        for item in outstanding.values():
            self.emit(EpisodeRecord.of(item, outcome, reason))

    def crashed(self, job_id: int | None, outstanding: dict[EpisodeKey, EvalItem], how: str) -> None:
        """A worker died (`how`: its exit code, or what Ray said), holding `outstanding` of job `job_id`."""
        self.crashes += 1
        if not outstanding:
            return
        if job_id in self.reruns:
            self.settle(outstanding, CRASHED, f"{CRASHED} ({how}) twice: in its job, then rerun alone")
            return
        for item in reversed(list(outstanding.values())):
            rerun_id = self.first_rerun_id + len(self.reruns)
            self.reruns.add(rerun_id)
            self.pending.appendleft((rerun_id, [item]))

    @property
    def may_replace(self) -> bool:
        """Whether to start a replacement worker: work is left and the crash budget is not spent."""
        return bool(self.pending) and self.crashes <= self.max_restarts

    def give_up(self) -> None:
        reason = f"{CRASHED}: too many worker crashes ({self.crashes}), job never ran"
        while self.pending:
            self.settle({it.key: it for it in self.pending.popleft()[1]}, CRASHED, reason)

    @property
    def result(self) -> tuple[int, int]:
        """(worker crashes, episodes rerun), as `evaluate`'s timing reports them."""
        return self.crashes, len(self.reruns)


@dataclass
class _Worker:
    """A worker process as the pool sees it: its pipe, its current job and that job's unfinished episodes."""

    proc: Any
    conn: connection.Connection
    job: tuple[int, list[EvalItem]] | None = None
    outstanding: dict[EpisodeKey, EvalItem] = field(default_factory=dict)
    stopping: bool = False


class WorkerPool:
    """Spawned worker processes over a `JobBook`, one job per worker at a time. A worker that dies takes only its
    job down: the book reruns its episodes, and the pool starts a replacement while restarts are left. A worker
    that cannot build its agent stops the run with that error."""

    def __init__(
        self, spec: PolicySpec, backend: str, jobs: list[list[EvalItem]], video_dir: Path | None, emit: Emit,
        threads: int, max_restarts: int,
    ) -> None:  # fmt: skip
        self.spec, self.backend, self.video_dir = spec, backend, video_dir
        self.threads = threads
        self.book = JobBook(jobs, emit, max_restarts)
        self.live: list[_Worker] = []
        self._ctx = get_context("spawn")

    def run(self, workers: int) -> tuple[int, int]:
        """Drive `workers` processes until every job has an outcome; returns (worker crashes, episodes rerun)."""
        for _ in range(min(workers, len(self.book.pending))):
            self._spawn()
        try:
            while self.live:
                connection.wait([w.conn for w in self.live] + [w.proc.sentinel for w in self.live], timeout=1.0)
                for w in list(self.live):
                    self._serve(w)
                if not self.live and self.book.pending:
                    self.book.give_up()
        finally:
            for w in self.live:
                if w.proc.is_alive():
                    w.proc.terminate()
                w.proc.join(timeout=5)
        return self.book.result

    def _spawn(self) -> None:
        parent, child = self._ctx.Pipe()
        video_dir = str(self.video_dir) if self.video_dir else None
        proc = self._ctx.Process(
            target=_worker_main, args=(child, self.spec, self.backend, video_dir, self.threads), daemon=True
        )
        proc.start()
        child.close()
        self.live.append(_Worker(proc, parent))

    def _serve(self, w: _Worker) -> None:
        """Handle what `w` sent; a worker found dead is reaped."""
        dead = False
        try:
            while w.conn.poll():
                kind, _, payload = w.conn.recv()
                self._handle(w, kind, payload)
        except (EOFError, ConnectionResetError, BrokenPipeError):
            dead = True
        if dead or not w.proc.is_alive():
            self._reap(w)

    def _handle(self, w: _Worker, kind: str, payload: Any) -> None:
        if kind == "fatal":
            raise_fatal(self.spec, *payload)
        if kind == "ready":
            self._assign(w)
        elif kind == "episode":
            w.outstanding.pop(payload.key, None)
            self.book.emit(payload)
        elif kind == "job_error":
            self.book.settle(w.outstanding, "error", payload)
            w.outstanding, w.job = {}, None
        elif kind == "done":
            w.job = None
            self._assign(w)

    def _assign(self, w: _Worker) -> None:
        job = self.book.take()
        if job is not None:
            w.job = job
            w.outstanding = {it.key: it for it in job[1]}
            w.conn.send(("job", *job))
        elif not w.stopping:
            w.stopping = True
            w.conn.send(("stop", None, None))

    def _reap(self, w: _Worker) -> None:
        """A finished or dead worker: a crash when it died with work (or before being told to stop)."""
        w.proc.join(timeout=5)
        self.live.remove(w)
        if w.outstanding or w.job is not None or not w.stopping:
            self.book.crashed(w.job[0] if w.job else None, w.outstanding, f"exit code {w.proc.exitcode}")
            w.outstanding, w.job = {}, None
        if self.book.may_replace:
            self._spawn()


def raise_fatal(spec: PolicySpec, text: str, expected: MidasError | None) -> None:
    """A worker could not build its agent: stop the run with that error (an expected one, such as a damaged
    checkpoint, as itself, so the run ends with its one line and exit code)."""
    if expected is not None:
        raise expected
    raise RuntimeError(f"a worker could not build the policy {spec.label!r}:\n{text}")


def run_in_process(
    spec: PolicySpec, backend: str, jobs: list[list[EvalItem]], video_dir: Path | None, emit: Emit
) -> None:
    if not jobs:
        return
    agent = spec.build()
    pool = EnvPool(backend)
    try:
        for job in jobs:
            run_job(agent, pool, job, video_dir, emit)
    finally:
        pool.close()
