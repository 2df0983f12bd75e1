"""Run an evaluation: K spawned worker processes, each with its own policy and envs, several envs in lock-step.

Why this shape:
- Spawned workers (not forked) so a policy holding torch threads or pybullet clients never inherits a parent's
  state, and one that crashes takes only its own episodes down: the parent notices the dead process, starts a
  replacement, and reruns each unfinished episode once as a job of its own (so an episode that kills its worker
  every time takes no other episode with it). An episode whose rerun crashes too is recorded as "worker
  crashed": lost, reported apart and left out of the success rates (results.py), never counted as a failure;
  rerunning the evaluation with the same `out` runs the lost episodes again.
- Work is handed out one job at a time (up to `envs_per_worker` episodes of one task), so a crash costs at most one
  job and a slow task does not leave the other worker idle.
- Inside a job the envs advance in lock-step so the policy sees one batch per step (`BatchPolicy`).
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
from dataclasses import dataclass, field
from datetime import datetime, timezone
from multiprocessing import connection, get_context
from pathlib import Path
from typing import TYPE_CHECKING, Any

from midas.contract import EVAL_SEED_BASE
from midas.errors import MidasError
from midas.evaluate.backends import EvalEnv, get_backend
from midas.evaluate.policies import ActionError, PolicySpec, error_summary, parse_policy_spec
from midas.evaluate.results import CRASHED
from midas.evaluate.suites import EvalItem, plan, prompt_transform

if TYPE_CHECKING:
    from midas.bench.video import Recorder  # imported when a video is recorded: it loads pybullet

ENV_CACHE_KEYS = 2  # (task, level) env sets a worker keeps open; jobs arrive grouped by task, so 2 covers a switch
EPISODE_LOG = "episodes.jsonl"


@dataclass
class _Slot:
    """One live episode inside a lock-step job."""

    item: EvalItem
    env: EvalEnv
    obs: dict | None
    prompt: str = ""
    assets: dict = field(default_factory=dict)
    step_limit: int = 0
    steps: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    policy_cpu_seconds: float = 0.0
    recorder: Recorder | None = None  # only for an episode whose video is recorded

    def charge(self, spent: tuple[float, float], share: int = 1, policy: bool = False) -> None:
        """Add (wall, CPU) seconds, split evenly over the `share` episodes that were served together; `policy`
        marks the policy's calls, so a run can say how its CPU time splits between policy and simulator."""
        self.seconds += spent[0] / share
        self.cpu_seconds += spent[1] / share
        if policy:
            self.policy_cpu_seconds += spent[1] / share


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _elapsed(since: tuple[float, float]) -> tuple[float, float]:
    return time.perf_counter() - since[0], time.process_time() - since[1]


def _env_seconds(slot: _Slot, since: tuple[float, float]) -> tuple[float, float]:
    """(wall, CPU) of an env step without the recorder's rendering, so a recorded episode is timed like the rest."""
    wall, cpu = _elapsed(since)
    if slot.recorder is None:
        return wall, cpu
    video_wall, video_cpu = slot.recorder.take_overhead()
    return max(wall - video_wall, 0.0), max(cpu - video_cpu, 0.0)


def episode_record(
    item: EvalItem,
    outcome: str,
    reason: str,
    steps: int = 0,
    step_limit: int = 0,
    seconds: float = 0.0,
    cpu_seconds: float = 0.0,
    video: str = "",
    policy_cpu_seconds: float = 0.0,
) -> dict:
    """The per-episode row of results.json. `outcome` is one of success, task failure, step limit, terminated,
    no action, error, worker crashed; `reason` says more (the traceback summary for errors). `seconds` is wall
    time and `cpu_seconds` this worker's CPU time (env plus its share of each batched policy call): on a shared
    machine the second is the one that predicts run time; `policy_cpu_seconds` is the policy's part of it (the rest
    is the simulator and the runner)."""
    return {
        "group": item.group,
        "level": item.level,
        "task": item.task,
        "task_number": item.task_number,
        "index": item.index,
        "seed": item.seed,
        "prompt_mode": item.prompt_mode,
        "success": outcome == "success",
        "outcome": outcome,
        "reason": reason,
        "steps": steps,
        "step_limit": step_limit,
        "seconds": round(seconds, 4),
        "cpu_seconds": round(cpu_seconds, 4),
        "policy_cpu_seconds": round(policy_cpu_seconds, 4),
        "video": video,
    }


class EnvPool:
    """The envs a worker owns, per (task, level), reused across jobs; the least recently used set is closed."""

    def __init__(self, backend_name: str, keep: int = ENV_CACHE_KEYS) -> None:
        self.backend = get_backend(backend_name)
        self.keep = keep
        self._sets: OrderedDict[tuple[str, str], list[EvalEnv]] = OrderedDict()

    def get(self, task: str, level: str, n: int) -> list[EvalEnv]:
        key = (task, level)
        envs = self._sets.pop(key, [])
        while len(envs) < n:
            envs.append(self.backend.make(task, level))
        self._sets[key] = envs
        while len(self._sets) > self.keep:
            for env in self._sets.popitem(last=False)[1]:
                env.close()
        return envs[:n]

    def close(self) -> None:
        for envs in self._sets.values():
            for env in envs:
                env.close()
        self._sets.clear()


def _write_video(recorder: Recorder, slot: _Slot, outcome: str, video_dir: Path) -> str:
    item = slot.item
    name = f"{item.group}_T{item.task_number:02d}_{item.task}_{item.seed}.gif"
    title = f"{item.group} T{item.task_number} {item.task} seed {item.seed}"
    recorder.write(video_dir / name, slot.prompt, slot.assets, title, outcome)
    return f"videos/{name}"


def run_job(
    policy: Any, pool: EnvPool, items: Sequence[EvalItem], video_dir: Path | None, emit: Callable[[dict], None]
) -> None:
    """Run `items` (episodes of one task and level) in lock-step, calling `emit` with each finished episode's row.

    Every failure is contained to the episodes it concerns: a reset or step that raises fails that episode, an
    ActionError fails its slot, and a batched call that raises fails the episodes still running."""
    first = items[0]
    transform, why = prompt_transform(first.prompt_mode)
    envs = pool.get(first.task, first.level, len(items))
    slots: list[_Slot] = []
    for item, env in zip(items, envs):
        t0 = _now()
        try:
            obs, _ = env.reset(seed=item.seed)
            if transform is None:
                raise RuntimeError(why)
            prompt, assets = transform(item.task, env.prompt, env.prompt_assets)
            slot = _Slot(item, env, obs, prompt, assets, int(env.step_limit))
        except Exception as err:  # one bad scene must not stop the run
            wall, cpu = _elapsed(t0)
            emit(
                episode_record(
                    item,
                    "error",
                    f"episode setup (env.reset, prompt transform) raised {error_summary(err)}",
                    seconds=wall,
                    cpu_seconds=cpu,
                )
            )
            continue
        slot.charge(_elapsed(t0))
        if item.record_video and video_dir is not None:
            from midas.bench.video import Recorder

            slot.recorder = Recorder(env)
            slot.recorder.start(obs)
        slots.append(slot)
    if not slots:
        return

    def finish(slot: _Slot, outcome: str, reason: str) -> None:
        video = ""
        if slot.recorder is not None and video_dir is not None:
            try:
                video = _write_video(slot.recorder, slot, outcome, video_dir)
            except Exception as err:  # a broken GIF must not turn a result into an error
                reason = f"{reason}; video not written: {error_summary(err)}"
        emit(
            episode_record(
                slot.item,
                outcome,
                reason,
                slot.steps,
                slot.step_limit,
                slot.seconds,
                slot.cpu_seconds,
                video,
                slot.policy_cpu_seconds,
            )
        )
        slot.obs = None

    def fail_live(reason: str) -> None:
        for slot in slots:
            if slot.obs is not None:
                finish(slot, "error", reason)

    bind = getattr(policy, "bind_envs", None)
    if callable(bind):
        bind([s.env for s in slots])
    t0 = _now()
    try:
        policy.reset_batch([(s.prompt, s.assets, s.env.meta_info) for s in slots])
    except Exception as err:
        fail_live(f"policy.reset_batch raised {error_summary(err)}")
        return
    spent = _elapsed(t0)
    for s in slots:
        s.charge(spent, len(slots), policy=True)

    while any(s.obs is not None for s in slots):
        live = [s for s in slots if s.obs is not None]
        t0 = _now()
        try:
            actions = list(policy.act_batch([s.obs for s in slots]))
        except Exception as err:
            fail_live(f"policy.act_batch raised {error_summary(err)}")
            return
        spent = _elapsed(t0)
        if len(actions) != len(slots):
            fail_live(f"policy.act_batch returned {len(actions)} actions for {len(slots)} slots")
            return
        for slot, action in zip(slots, actions):
            if slot.obs is None:
                continue
            slot.charge(spent, len(live), policy=True)
            if isinstance(action, ActionError):
                finish(slot, "error", action.reason)
                continue
            if action is None:
                finish(slot, "no action", "the policy returned no action")
                continue
            t1 = _now()
            try:
                obs, _, terminated, truncated, info = (slot.recorder or slot.env).step(action)
            except Exception as err:  # e.g. an out-of-bounds action fails that episode only
                slot.charge(_env_seconds(slot, t1))
                finish(slot, "error", f"env.step raised {error_summary(err)}")
                continue
            slot.charge(_env_seconds(slot, t1))
            slot.steps += 1
            slot.obs = obs
            if info.get("success"):
                finish(slot, "success", "success")
            elif info.get("failure"):
                finish(slot, "task failure", "the task's failure condition fired")
            elif truncated or slot.steps >= slot.step_limit:
                finish(slot, "step limit", f"no success within {slot.step_limit} steps")
            elif terminated:
                finish(slot, "terminated", "the env ended the episode without success or failure")


def _worker_main(
    conn: connection.Connection, spec: PolicySpec, backend: str, video_dir: str | None, threads: int
) -> None:
    """Worker process: build the policy once, then run jobs until told to stop."""
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    os.environ.setdefault("MKL_NUM_THREADS", str(threads))
    try:
        policy = spec.build()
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
                run_job(policy, pool, items, vdir, lambda rec, job_id=job_id: conn.send(("episode", job_id, rec)))
            except Exception as err:  # an evaluator bug fails the job's remaining episodes only
                conn.send(("job_error", job_id, f"evaluator error {error_summary(err)}"))
            conn.send(("done", job_id, None))
    finally:
        pool.close()


@dataclass
class _Worker:
    proc: Any
    conn: connection.Connection
    job: tuple[int, list[EvalItem]] | None = None
    outstanding: dict[tuple[str, str, int], EvalItem] = field(default_factory=dict)
    stopping: bool = False


def _key(row: dict | EvalItem) -> tuple[str, str, int]:
    if isinstance(row, EvalItem):
        return row.group, row.task, row.index
    return row["group"], row["task"], row["index"]


def make_jobs(items: Sequence[EvalItem], envs_per_worker: int) -> list[list[EvalItem]]:
    """Consecutive episodes of one (group, task, level), at most `envs_per_worker` per job."""
    jobs: list[list[EvalItem]] = []
    for item in items:
        if jobs and len(jobs[-1]) < envs_per_worker and jobs[-1][0].env_key == item.env_key:
            jobs[-1].append(item)
        else:
            jobs.append([item])
    return jobs


class _Progress:
    """tqdm bar over episodes with the running success rate."""

    def __init__(self, total: int, label: str, enabled: bool, resumed: Sequence[dict] = ()) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=total, initial=len(resumed), desc=f"eval {label}", unit="ep", disable=not enabled, dynamic_ncols=True
        )
        self.done, self.successes = len(resumed), sum(bool(r["success"]) for r in resumed)

    def add(self, row: dict) -> None:
        self.done += 1
        self.successes += bool(row["success"])
        self.bar.update(1)
        self.bar.set_postfix_str(
            f"success {100 * self.successes / self.done:.1f}% ({row['group']} T{row['task_number']})"
        )

    def close(self) -> None:
        self.bar.close()


def _run_in_process(
    spec: PolicySpec, backend: str, jobs: list[list[EvalItem]], video_dir: Path | None, emit: Callable[[dict], None]
) -> None:
    if not jobs:
        return
    policy = spec.build()
    pool = EnvPool(backend)
    try:
        for job in jobs:
            run_job(policy, pool, job, video_dir, emit)
    finally:
        pool.close()


def _run_workers(
    spec: PolicySpec,
    backend: str,
    jobs: list[list[EvalItem]],
    workers: int,
    video_dir: Path | None,
    emit: Callable[[dict], None],
    threads: int,
    max_restarts: int,
) -> tuple[int, int]:
    """Drive `workers` processes over `jobs`; returns how many workers crashed and how many episodes were rerun
    after a crash. Rerun jobs get ids from len(jobs) on."""
    ctx = get_context("spawn")
    pending = deque(enumerate(jobs))
    live: list[_Worker] = []
    crashes = 0
    reruns: set[int] = set()  # ids of the one-episode jobs that rerun an episode lost to a crash

    def spawn() -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_worker_main,
            args=(child, spec, backend, str(video_dir) if video_dir else None, threads),
            daemon=True,
        )
        proc.start()
        child.close()
        live.append(_Worker(proc, parent))

    def assign(w: _Worker) -> None:
        if pending:
            job_id, job = pending.popleft()
            w.job = (job_id, job)
            w.outstanding = {_key(it): it for it in job}
            w.conn.send(("job", job_id, job))
        elif not w.stopping:
            w.stopping = True
            w.conn.send(("stop", None, None))

    def settle_job(w: _Worker, outcome: str, reason: str) -> None:
        for item in w.outstanding.values():
            emit(episode_record(item, outcome, reason))
        w.outstanding, w.job = {}, None

    def rerun_or_lose(w: _Worker) -> None:
        """A crashed worker's unfinished episodes: each rerun once, alone; lost if that rerun crashes too."""
        assert w.job is not None
        if w.job[0] in reruns:
            settle_job(w, CRASHED, f"{CRASHED} (exit code {w.proc.exitcode}) twice: in its job, then rerun alone")
            return
        for item in reversed(list(w.outstanding.values())):
            job_id = len(jobs) + len(reruns)
            reruns.add(job_id)
            pending.appendleft((job_id, [item]))
        w.outstanding, w.job = {}, None

    for _ in range(min(workers, len(jobs))):
        spawn()
    try:
        while live:
            connection.wait([w.conn for w in live] + [w.proc.sentinel for w in live], timeout=1.0)
            for w in list(live):
                dead = False
                try:
                    while w.conn.poll():
                        kind, _, payload = w.conn.recv()
                        if kind == "fatal":
                            text, expected = payload
                            if expected is not None:
                                raise expected
                            raise RuntimeError(f"a worker could not build the policy {spec.label!r}:\n{text}")
                        if kind == "ready":
                            assign(w)
                        elif kind == "episode":
                            w.outstanding.pop(_key(payload), None)
                            emit(payload)
                        elif kind == "job_error":
                            settle_job(w, "error", payload)
                        elif kind == "done":
                            w.job = None
                            assign(w)
                except (EOFError, ConnectionResetError, BrokenPipeError):
                    dead = True
                if dead or not w.proc.is_alive():
                    w.proc.join(timeout=5)
                    live.remove(w)
                    if w.outstanding:
                        crashes += 1
                        rerun_or_lose(w)
                    elif w.job is not None or not w.stopping:
                        crashes += 1
                    if pending and crashes <= max_restarts:
                        spawn()
            if not live and pending:
                for _, job in pending:
                    for item in job:
                        emit(
                            episode_record(
                                item, CRASHED, f"{CRASHED}: too many worker crashes ({crashes}), job never ran"
                            )
                        )
                pending.clear()
    finally:
        for w in live:
            if w.proc.is_alive():
                w.proc.terminate()
            w.proc.join(timeout=5)
    return crashes, len(reruns)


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

    def load(self) -> tuple[dict[tuple[str, str, int], dict], str | None]:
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
        return {_key(r): r for r in rows}, head.get("started")

    def _start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(self.header) + "\n")

    def append(self, row: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()


def evaluate(
    policy_spec: PolicySpec | str | Callable[[], Any],
    partition: str = "all",
    tasks: str | list[str] | None = None,
    episodes_per_task: int = 100,
    workers: int = 2,
    out: str | Path | None = None,
    seed_base: int = EVAL_SEED_BASE,
    videos_per_task: int = 2,
    pure_text: bool = False,
    envs_per_worker: int = 4,
    backend: str = "midas",
    progress: bool = True,
    threads_per_worker: int = 1,
    max_worker_restarts: int | None = None,
) -> dict:
    """Evaluate a policy on a partition (L1..L4, all) or suite (icl, new, text) and return the results dict.

    `policy_spec`: "oracle", "random", a checkpoint directory, a `PolicySpec`, or a picklable zero-argument
    callable returning a policy. `workers=0` runs in this process (no crash isolation; for profiling). When `out`
    is given, results.json/.md/.csv, plots and `videos_per_task` GIFs per cell are written there, and finished
    episodes go to `out/episodes.jsonl` as they finish: calling again with the same out, policy and plan resumes
    (same results, timings aside); a changed policy or plan is refused (`EpisodeLog`)."""
    from midas.evaluate.results import build_results, write_outputs

    spec = parse_policy_spec(policy_spec)
    if workers < 0 or envs_per_worker < 1:
        raise ValueError(f"need workers >= 0 and envs_per_worker >= 1, got {workers} and {envs_per_worker}")
    be = get_backend(backend)
    videos = videos_per_task if out else 0
    cells, items = plan(partition, tasks, episodes_per_task, seed_base, videos, pure_text, be.available_tasks())
    out_dir = Path(out) if out is not None else None
    video_dir = out_dir / "videos" if out_dir is not None and videos_per_task > 0 else None
    if video_dir is not None:
        video_dir.mkdir(parents=True, exist_ok=True)
    jobs = make_jobs(items, envs_per_worker)
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    fingerprint = policy_fingerprint(spec)
    tasks_text = tasks if isinstance(tasks, str) or tasks is None else ",".join(tasks)
    log = None
    recorded: dict[tuple[str, str, int], dict] = {}
    if out_dir is not None:
        log = EpisodeLog(out_dir / EPISODE_LOG, {"plan": {
            "policy": fingerprint, "backend": backend, "partition": partition, "tasks": tasks_text,
            "episodes_per_task": episodes_per_task, "seed_base": seed_base, "videos_per_task": videos,
            "pure_text": pure_text, "envs_per_worker": envs_per_worker}, "started": started})  # fmt: skip
        recorded, first_started = log.load()
        started = first_started or started
    # A job is done when each of its episodes has an outcome; one lost to a crashed worker is run again.
    finished = [all(_key(it) in recorded and recorded[_key(it)]["outcome"] != CRASHED for it in job) for job in jobs]
    rows = [recorded[_key(it)] for job, done in zip(jobs, finished) if done for it in job]
    todo = [job for job, done in zip(jobs, finished) if not done]
    resumed = len(rows)
    bar = _Progress(len(items), spec.label, progress, rows)

    def emit(row: dict) -> None:
        rows.append(row)
        if log is not None:
            log.append(row)
        bar.add(row)

    t0 = time.perf_counter()
    crashes = rerun = 0
    try:
        if workers == 0:
            _run_in_process(spec, backend, todo, video_dir, emit)
        else:
            restarts = max_worker_restarts if max_worker_restarts is not None else 2 * workers + 2
            crashes, rerun = _run_workers(spec, backend, todo, workers, video_dir, emit, threads_per_worker, restarts)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    settings = {
        "policy": spec.label,
        "policy_fingerprint": fingerprint,
        "backend": backend,
        "partition": partition,
        "tasks": tasks_text,
        "episodes_per_task": episodes_per_task,
        "seed_base": seed_base,
        "seeds": f"episode i of every task uses seed {seed_base} + i (i = 0..{episodes_per_task - 1}); training seeds are below {EVAL_SEED_BASE}",
        "step_cap": "the env's step_limit (oracle max steps + 2), as VIMA's evaluation",
        "segmentation": "ground truth: observations carry the simulator's segmentation masks (as in the paper)",
        "pure_text": pure_text,
        "workers": workers,
        "envs_per_worker": envs_per_worker,
        "videos_per_task": videos,
        "started": started,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
    }
    ran = len(rows) - resumed
    timing = {
        "wall_seconds": round(wall, 2),
        "episodes": len(rows),
        "episodes_resumed": resumed,
        "episodes_per_second": round(ran / wall, 3) if wall > 0 and ran else None,
        "worker_crashes": crashes,
        "episodes_rerun_after_crash": rerun,
        "episodes_lost": sum(r["outcome"] == CRASHED for r in rows),
    }
    results = build_results(cells, rows, settings, timing)
    if out_dir is not None:
        write_outputs(results, out_dir)
    return results


__all__ = [
    "CRASHED",
    "EPISODE_LOG",
    "EVAL_SEED_BASE",
    "EnvPool",
    "EpisodeLog",
    "episode_record",
    "evaluate",
    "git_commit",
    "make_jobs",
    "policy_fingerprint",
    "run_job",
]
