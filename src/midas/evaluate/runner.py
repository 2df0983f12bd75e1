"""Run an evaluation: K spawned worker processes (`WorkerPool`), each with its own agent and envs, several envs
in lock-step (`LockstepJob`), each finished episode an `EpisodeRecord`.

Why this shape:
- Spawned workers (not forked) so a policy holding torch threads or pybullet clients never inherits a parent's
  state, and one that crashes takes only its own episodes down: the parent notices the dead process, starts a
  replacement, and reruns each unfinished episode once as a job of its own (so an episode that kills its worker
  every time takes no other episode with it). An episode whose rerun crashes too is recorded as "worker
  crashed": lost, reported apart and left out of the success rates (results.py), never counted as a failure;
  rerunning the evaluation with the same `out` runs the lost episodes again.
- Work is handed out one job at a time (up to `envs_per_worker` episodes of one task), so a crash costs at most one
  job and a slow task does not leave the other worker idle.
- Inside a job the envs advance in lock-step so the agent sees one batch per step (`BatchAgent`); each env is
  stepped through the benchmark's `Rollout`, the one rule for how a step ends an episode (`midas bench run`
  uses it too).
- Episode i of every cell uses seed `seed_base + i`; jobs are cut from the episode list the same way whatever the
  number of workers, and the reference policies draw from per-episode generators, so a rerun reproduces every
  episode (timings aside).
- With an `out` folder every finished episode is appended to `episodes.jsonl` at once, so a run killed after
  hours resumes: a rerun skips the jobs whose episodes are all recorded and reruns a half-finished job whole
  (its episodes then face the same lock-step batch as in an uninterrupted run)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
import traceback
from collections import OrderedDict, deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from multiprocessing import connection, get_context
from pathlib import Path
from typing import Any

from midas.bench.runner import NO_ACTION, Rollout
from midas.cluster import check_executor
from midas.contract import EVAL_SEED_BASE
from midas.errors import ConfigError, DamagedError, MidasError
from midas.evaluate.backends import EvalEnv, get_backend
from midas.evaluate.policies import ActionError, PolicySpec, error_summary, parse_policy_spec
from midas.evaluate.results import CRASHED
from midas.evaluate.suites import EvalItem, PromptTransform, plan, prompt_transform

ENV_CACHE_KEYS = 2  # (task, level) env sets a worker keeps open; jobs arrive grouped by task, so 2 covers a switch
EPISODE_LOG = "episodes.jsonl"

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


def _run_in_process(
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


def policy_fingerprint(spec: PolicySpec) -> str:
    """What identifies the policy an evaluation measured: a checkpoint by the content of its weights and config
    (retrained weights at the same path are another policy; the same files elsewhere are not), others by label."""
    if spec.kind != "checkpoint":
        return spec.label
    digest = hashlib.sha1()
    for name in ("config.json", "model.safetensors"):
        path = Path(spec.checkpoint or "") / name
        if path.is_file():
            with path.open("rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    digest.update(block)
    return f"checkpoint sha1:{digest.hexdigest()}"


class EpisodeLog:
    """`out/episodes.jsonl`: a header line naming the evaluation, then one line per finished episode, flushed as
    it is written. It is what lets a killed evaluation resume without rerunning finished work, so it refuses to
    mix a changed plan or policy into it; after kill -9 a partial last line is dropped."""

    def __init__(self, path: Path, header: dict) -> None:
        self.path, self.header = path, header

    def load(self) -> tuple[dict[EpisodeKey, EpisodeRecord], str | None]:
        """The recorded episodes by key (a rerun job's later record wins) and when the log was started; an absent
        log is started now."""
        if not self.path.is_file():
            self._start()
            return {}, None
        data = self.path.read_bytes()
        complete = data[: data.rfind(b"\n") + 1]
        if len(complete) < len(data):
            with self.path.open("r+b") as f:
                f.truncate(len(complete))
        lines = complete.decode().splitlines()
        if not lines:
            self._start()
            return {}, None
        try:
            head, rows = json.loads(lines[0]), [json.loads(ln) for ln in lines[1:]]
        except json.JSONDecodeError as err:
            raise ValueError(f"{self.path} is corrupt ({err}); delete it to evaluate from scratch") from None
        differ = [
            f"{k} {head.get('plan', {}).get(k)!r} -> {v!r}"
            for k, v in self.header["plan"].items()
            if head.get("plan", {}).get(k) != v
        ]
        if differ:
            raise ValueError(
                f"{self.path} holds episodes of another evaluation ({'; '.join(differ)}); "
                "use another out folder or delete it"
            )
        records = [self._record(n, r, checked=bool(head.get(LINE_SHA256))) for n, r in enumerate(rows, start=2)]
        return {r.key: r for r in records}, head.get("started")

    def _record(self, number: int, row: object, checked: bool) -> EpisodeRecord:
        """Line `number` as a record; one that is not a record, or (in a log whose header says its lines carry
        one) does not match its sha256, is DamagedError naming the line, since an edited outcome would otherwise
        go into results.json as measured."""
        fix = f"delete that line (its episodes are run again) or {self.path.name}, and rerun"
        try:
            body = dict(row)  # type: ignore[call-overload]
            digest = body.pop(LINE_SHA256, None)
            record = EpisodeRecord(**body)
        except (TypeError, ValueError) as err:
            raise DamagedError(f"{self.path} line {number} is not an episode record ({err}); {fix}") from None
        if checked and digest != _row_digest(record.as_row()):
            raise DamagedError(f"{self.path} line {number} does not match its sha256 (edited?); {fix}")
        return record

    def _start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps({**self.header, LINE_SHA256: True}) + "\n")

    def append(self, record: EpisodeRecord) -> None:
        row = record.as_row()
        with self.path.open("a") as f:
            f.write(json.dumps({**row, LINE_SHA256: _row_digest(row)}) + "\n")
            f.flush()


LINE_SHA256 = "sha256"  # in each line of a log whose header has it: the digest of the line's record


def _row_digest(row: dict) -> str:
    return hashlib.sha256(json.dumps(row, sort_keys=True).encode()).hexdigest()


MAX_EPISODES_PER_TASK = 1_000_000  # a million episodes per task-level is weeks of simulation: more is a typo


def check_eval_seeds(seed_base: int, episodes_per_task: int, allow_training_seeds: bool) -> None:
    """Refuse seeds an evaluation must not use: negative ones (no scene has them) and, unless allowed, those below
    EVAL_SEED_BASE, where `midas data generate` draws the training episodes: a policy scored there is scored on
    the scenes it was trained on, which is no test result."""
    if not 1 <= episodes_per_task <= MAX_EPISODES_PER_TASK:  # refused here, before planning lists them all
        raise ConfigError(f"--episodes-per-task must be in [1, {MAX_EPISODES_PER_TASK:,}], got {episodes_per_task:,}")
    if seed_base < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed_base}")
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
        check_eval_seeds(self.seed_base, self.episodes_per_task, self.allow_training_seeds)
        if self.videos_per_task < 0:
            raise ConfigError(f"--videos must be >= 0, got {self.videos_per_task}")
        if self.workers < 0 or self.envs_per_worker < 1:
            raise ValueError(
                f"need workers >= 0 and envs_per_worker >= 1, got {self.workers} and {self.envs_per_worker}"
            )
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


def _resume(
    jobs: list[list[EvalItem]], recorded: dict[EpisodeKey, EpisodeRecord]
) -> tuple[list[EpisodeRecord], list[list[EvalItem]]]:
    """(the recorded episodes of finished jobs, the jobs to run). A job is finished when each of its episodes has
    an outcome; one lost to a crashed worker is run again, and so is a half-finished job, whole."""
    done = [all(it.key in recorded and recorded[it.key].outcome != CRASHED for it in job) for job in jobs]
    rows = [recorded[it.key] for job, ok in zip(jobs, done) if ok for it in job]
    return rows, [job for job, ok in zip(jobs, done) if not ok]


def _run_jobs(spec: PolicySpec, settings: EvalSettings, jobs: list[list[EvalItem]], emit: Emit) -> tuple[int, int]:
    """Run `jobs` in this process (`workers=0`), a `WorkerPool` or, with executor "ray", a `RayPool`; returns
    (worker crashes, episodes rerun)."""
    s = settings
    if s.workers == 0:
        _run_in_process(spec, s.backend, jobs, s.video_dir, emit)
        return 0, 0
    if s.executor == "ray":
        from midas.evaluate.ray_pool import RayPool

        ray_pool = RayPool(spec, s.backend, jobs, s.video_dir, emit, s.threads_per_worker, s.restarts, s.ray_address)
        return ray_pool.run(s.workers)
    pool = WorkerPool(spec, s.backend, jobs, s.video_dir, emit, s.threads_per_worker, s.restarts)
    return pool.run(s.workers)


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
    if args and isinstance(args[0], EvalSettings):
        settings = replace(args[0], **knobs)
    else:
        settings = EvalSettings(*args, **knobs)
    be = get_backend(settings.backend)
    if be.max_live_envs is not None and settings.envs_per_worker > be.max_live_envs:
        # a simulator that allows fewer live envs per process (the original VIMA-Bench: one) gets smaller jobs;
        # results.json and the episode log record the value used
        settings = replace(settings, envs_per_worker=be.max_live_envs)
    s = settings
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
    rows, todo = _resume(jobs, recorded)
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


__all__ = [
    "CRASHED",
    "EPISODE_LOG",
    "EVAL_SEED_BASE",
    "EnvPool",
    "EpisodeLog",
    "EpisodeRecord",
    "EvalSettings",
    "JobBook",
    "LockstepJob",
    "WorkerPool",
    "episode_record",
    "evaluate",
    "git_commit",
    "make_jobs",
    "policy_fingerprint",
    "run_job",
]
