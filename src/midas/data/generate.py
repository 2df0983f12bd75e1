"""Generate oracle demonstrations with the simulator, in parallel, resumable after `kill -9`.

Work is cut into units (task, chunk c): unit c must collect its share of successful episodes from its own
disjoint seed range (`midas.data.seeds`), trying seeds in order and skipping any that fail or raise, as VIMA's
generator did. Because a unit's kept seeds depend only on the env, the seed set is the same however many
workers run and however often the run is interrupted; resume continues each unit after its largest stored
seed. Units are dealt round-robin to workers; every worker writes its own shards (`midas.data.parallel`)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from midas.cluster import check_executor
from midas.contract import SCENE_VERSION
from midas.data.format import Episode, ShardInfo
from midas.data.manifest import Manifest, write_manifest
from midas.data.parallel import Output, WorkerContext, open_output, resolve, run_workers
from midas.data.seeds import CHUNK_EPISODES, SEED_INFLATION, TRAIN_SEED_BASE, check_train_seed
from midas.errors import ConfigError

DEFAULT_ENV_FACTORY = "midas.bench.env:make_env"
_RESUME_KEYS = ("kind", "partition", "seed_base", "chunk_episodes", "seed_inflation", "scene_version")


class EnvSanityError(RuntimeError):
    """The env produced observations no policy could learn from (e.g. no object visible in any view). Not a
    per-seed failure: generation stops instead of silently filling a dataset with blank episodes."""


@dataclass(frozen=True)
class Unit:
    task: str
    chunk: int
    target: int  # successful episodes this unit must hold in total
    seed_start: int
    seed_stop: int
    done: int  # already stored
    next_seed: int
    skip: tuple[int, ...] = ()  # stored seeds at or after next_seed (a repair restarts below them)


@dataclass
class GenerateReport:
    out: str
    generated: int = 0
    failed_attempts: int = 0
    already_present: int = 0
    seconds: float = 0.0
    per_worker_episodes_per_s: list[float] = field(default_factory=list)
    shortfalls: list[str] = field(default_factory=list)  # units whose seed range ran out
    repaired: list[str] = field(default_factory=list)  # damaged shards dropped and made again

    def __str__(self) -> str:
        rate = self.generated / self.seconds if self.seconds else 0.0
        lines = [
            f"{self.out}: {self.generated} new episodes ({self.already_present} already present), "
            f"{self.failed_attempts} failed attempts, {self.seconds:.0f} s, {rate:.2f} episodes/s"
        ]
        lines += [f"repaired: {r}" for r in self.repaired]
        lines += [f"shortfall: {s}" for s in self.shortfalls]
        return "\n".join(lines)


ALL = "all"


def default_tasks(partition: str) -> list[str]:
    """The partition's task list, from the simulator package: for `train`, L1 and L2 the 13 training tasks, L3
    12 of them, L4 its 4 held-out tasks."""
    from midas.bench.partitions import LEVEL_TASKS, resolve_partition

    return list(LEVEL_TASKS[resolve_partition(partition)])


def resolve_tasks(partition: str, tasks: Sequence[str] | None) -> tuple[str, list[str]]:
    """(canonical partition, canonical task names) for a generation request, checked before anything is written:
    a bad name must fail in one line here, not in a worker after the output folder and its manifest exist, and
    aliases (T1, old VIMA names) must not become task names in the data, where `data.exclude_tasks` would miss
    them. `None` or "all" means the partition's tasks (`default_tasks`); duplicates are dropped, order kept."""
    from midas.bench.partitions import resolve_partition
    from midas.bench.tasks import resolve_task

    level = resolve_partition(partition)
    names = [t.strip() for t in tasks or [] if t.strip()]
    if tasks is not None and not names:
        raise ValueError("the task list is empty; give 'all' or names such as T1,T3")
    if not names or any(t.lower() == ALL for t in names):
        if len(names) > 1:
            raise ValueError(f"'all' cannot be combined with other tasks (got {','.join(names)})")
        return level, default_tasks(level)
    chosen = list(dict.fromkeys(resolve_task(t) for t in names))
    # `train` takes any task (the ICL rows train on an L4 task); a level's scenes follow its rules only for its
    # own tasks, so data "of L4" for T1 would be mislabelled
    outside = [t for t in chosen if t not in default_tasks(level)] if level != "train" else []
    if outside:
        raise ConfigError(
            f"{', '.join(outside)} {'is' if len(outside) == 1 else 'are'} not in partition {level} "
            f"(its tasks: {', '.join(default_tasks(level))}); pick that task's partition (`midas bench list`)"
        )
    return level, chosen


def plan_units(
    tasks: Sequence[str],
    episodes_per_task: int,
    seed_base: int,
    stored: dict[str, list[int]],
    chunk_episodes: int = CHUNK_EPISODES,
    lost: dict[str, list[int]] | None = None,
) -> list[Unit]:
    """All units with work left, in (task, chunk) order. `stored` maps task -> seeds already in the dataset,
    `lost` task -> seeds of trajectories dropped with a damaged shard. A unit continues after its largest stored
    seed, or, when it lost seeds, from the smallest of them, skipping the stored ones: the seeds before it
    still fail or are stored, so the unit makes exactly the lost trajectories again (the env is deterministic)
    and the repaired dataset equals one that was never damaged."""
    width = chunk_episodes * SEED_INFLATION
    n_chunks = math.ceil(episodes_per_task / chunk_episodes)
    check_train_seed(seed_base)
    check_train_seed(seed_base + n_chunks * width - 1)
    units = []
    for task in tasks:
        seeds = np.sort(np.asarray(stored.get(task, []), np.int64))
        for c in range(n_chunks):
            lo, hi = seed_base + c * width, seed_base + (c + 1) * width
            target = min(chunk_episodes, episodes_per_task - c * chunk_episodes)
            mine = seeds[(seeds >= lo) & (seeds < hi)]
            gone = sorted(set(s for s in (lost or {}).get(task, []) if lo <= s < hi) - set(mine.tolist()))
            if len(mine) < target:
                start = gone[0] if gone else int(mine[-1]) + 1 if len(mine) else lo
                units.append(Unit(task, c, target, lo, hi, len(mine), start, tuple(int(s) for s in mine if s >= start)))
    return units


def _copy_obs(obs: dict) -> dict:
    """Own copies: an env may reuse its observation buffers between steps."""
    return {
        "rgb": {k: np.array(v, np.uint8) for k, v in obs["rgb"].items()},
        "segm": {k: np.array(v, np.uint8) for k, v in obs["segm"].items()},
        "ee": int(obs["ee"]),
    }


def run_episode(env: Any, task: str, partition: str, seed: int) -> Episode | None:
    """One oracle episode; the Episode if it succeeded within env.max_steps (read after reset, as its value
    can change at reset), else None. Exceptions from the env propagate: the caller bumps the seed."""
    obs, _ = env.reset(seed=seed)
    prompt, assets, meta = env.prompt, env.prompt_assets, dict(env.meta_info)
    ids = [int(i) for i in meta["obj_id_to_info"]]
    if not any(np.isin(np.asarray(obs["segm"][v]), ids).any() for v in obs["segm"]):
        raise EnvSanityError(
            f"{task} seed {seed}: none of the objects {ids} appears in the segmentation of "
            "any view at reset (blank render?)"
        )
    observations, actions = [_copy_obs(obs)], []
    for _ in range(int(env.max_steps)):
        action = env.oracle_action()
        if action is None:
            return None
        action = {k: np.array(v, np.float32) for k, v in action.items()}
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(action)
        observations.append(_copy_obs(obs))
        if info.get("success"):
            return Episode(
                prompt=prompt,
                prompt_assets=assets,
                meta_info=meta,
                observations=observations,
                actions=actions,
                success=True,
                task=task,
                partition=partition,
                seed=seed,
            )
        if terminated or truncated or info.get("failure"):
            return None
    return None


def continue_after(u: Unit, published: Sequence[ShardInfo]) -> Unit:
    """`u` once the trajectories an earlier attempt of it published are counted: it goes on after the largest
    of their seeds, so a retried unit makes each trajectory once."""
    seeds = [
        t.seed for s in published for t in s.trajectories if t.task == u.task and u.seed_start <= t.seed < u.seed_stop
    ]
    if not seeds:
        return u
    return replace(u, done=u.done + len(seeds), next_seed=max(max(seeds) + 1, u.next_seed))


def generate_worker(payload: dict, ctx: WorkerContext) -> dict:
    """Worker body (a spawned process, or a Ray task): work through its units, one env per task, kept open."""
    factory = resolve(payload["env_factory"])
    envs: dict[str, Any] = {}
    made = sum(len(s.trajectories) for s in ctx.published_before)  # an earlier attempt's count as this run's
    t0, failed, shortfalls = time.monotonic(), 0, []
    try:
        for u in (continue_after(Unit(**d), ctx.published_before) for d in payload["units"]):
            done, seed, skip = u.done, u.next_seed, set(u.skip)
            while done < u.target and seed < u.seed_stop:
                if ctx.orphaned():
                    raise SystemExit("parent gone")
                if seed in skip:
                    seed += 1
                    continue
                if u.task not in envs:
                    envs[u.task] = factory(u.task, payload["partition"], **payload["env_kwargs"])
                try:
                    ep = run_episode(envs[u.task], u.task, payload["partition"], seed)
                except EnvSanityError:
                    raise
                except Exception:  # a raising env (failed pose sampling, ...) costs the seed, as in VIMA
                    ep = None
                    envs.pop(u.task).close()
                seed += 1
                if ep is None:
                    failed += 1
                    ctx.progress(failed=1)
                    continue
                ctx.sink.add(ep)
                done += 1
                made += 1
                ctx.progress(ok=1)
            if done < u.target:
                shortfalls.append(
                    f"{u.task} chunk {u.chunk}: {done}/{u.target} after seeds [{u.seed_start}, {u.seed_stop})"
                )
    finally:
        for env in envs.values():
            env.close()
    return {"episodes": made, "failed": failed, "seconds": time.monotonic() - t0, "shortfalls": shortfalls}


def _compatible(old: dict, new: dict) -> str | None:
    for k in _RESUME_KEYS:
        if old.get(k) != new.get(k):
            return f"origin {k} is {old.get(k)!r} in the folder, {new.get(k)!r} now"
    return None


def _merge(old: dict, new: dict) -> dict:
    """The origin of a folder a rerun extends: every task asked so far (in first-asked order) and the largest
    per-task target, so a rerun for fewer tasks or episodes (a no-op) does not rewrite what the folder holds.
    The manifest's counts say how many each task has."""
    tasks = list(dict.fromkeys([*old.get("tasks", []), *new["tasks"]]))
    return dict(new, tasks=tasks, episodes_per_task=max(int(old.get("episodes_per_task", 0)), new["episodes_per_task"]))


def generate(
    out: str,
    partition: str = "train",
    tasks: Sequence[str] | None = None,
    episodes_per_task: int = 1000,
    workers: int = 1,
    seed_offset: int = 0,
    shard_size: int = 256,
    env_factory: str = DEFAULT_ENV_FACTORY,
    env_kwargs: dict | None = None,
    chunk_episodes: int = CHUNK_EPISODES,
    executor: str = "local",
    ray_address: str | None = None,
) -> GenerateReport:
    """Fill `out` until every task holds `episodes_per_task` successful oracle episodes; rerunning with the same
    arguments after an interruption continues without duplicating a seed. Seeds are TRAIN_SEED_BASE +
    seed_offset + (unit range); they must stay below EVAL_SEED_BASE. chunk_episodes sets the unit size (a
    resume must use the same). `tasks`: names, aliases or T-numbers, or None / ["all"] for the partition's
    tasks; they are resolved (and a bad one refused) before the output folder is created. `executor`: "local"
    (`workers` processes here) or "ray" (one Ray task per unit on the cluster at `ray_address`, or on a local
    Ray instance of `workers` CPUs; the same trajectories either way, and either may resume the other's run)."""
    sizes = {"episodes_per_task": episodes_per_task, "workers": workers, "shard_size": shard_size}
    for name, value in {**sizes, "chunk_episodes": chunk_episodes}.items():
        if value < 1:
            raise ConfigError(f"{name} must be >= 1, got {value}")
    check_executor(executor, ray_address)
    partition, task_list = resolve_tasks(partition, tasks)
    seed_base = TRAIN_SEED_BASE + seed_offset
    origin = {
        "kind": "generate",
        "partition": partition,
        "seed_base": seed_base,
        "chunk_episodes": chunk_episodes,
        "seed_inflation": SEED_INFLATION,
        "scene_version": SCENE_VERSION,
        "env_factory": env_factory,
        "tasks": task_list,
        "episodes_per_task": episodes_per_task,
    }
    plan_units(task_list, episodes_per_task, seed_base, {}, chunk_episodes)  # the seed range, before a folder exists
    output = open_output(out, origin, _compatible, _merge)
    try:
        units = plan_units(
            task_list, episodes_per_task, seed_base, _stored(output.manifest), chunk_episodes, output.manifest.lost
        )
        report = GenerateReport(out, already_present=output.manifest.total, repaired=output.repaired)
        if units:
            payload = {"partition": partition, "env_factory": env_factory, "env_kwargs": env_kwargs or {}}
            _run_units(output, units, payload, workers, shard_size, report, executor, ray_address)
            _forget_repaired(out, output.manifest)
        return report
    finally:
        output.close()


def _run_units(
    output: Output, units: list[Unit], payload: dict, workers: int, shard_size: int, report: GenerateReport,
    executor: str = "local", ray_address: str | None = None,
) -> None:  # fmt: skip
    """Run the units, dealt round-robin to at most `workers` local processes or one Ray task each, and add what
    they made to `report`."""
    todo = sum(u.target - u.done for u in units)
    desc, worker = f"generate {payload['partition']}", "midas.data.generate:generate_worker"
    t0 = time.monotonic()
    if executor == "ray":
        from midas.data.ray_executor import run_ray_tasks

        payloads = [{"units": [asdict(u)], **payload} for u in units]
        res = run_ray_tasks(output, worker, payloads, todo, desc, shard_size, ray_address, workers)
    else:
        n = min(workers, len(units))
        payloads = [{"units": [asdict(u) for u in units[w::n]], **payload} for w in range(n)]
        res = run_workers(output, worker, payloads, todo, desc, shard_size)
    report.seconds = time.monotonic() - t0
    for r in res.results.values():
        report.generated += r["episodes"]
        report.failed_attempts += r["failed"]
        report.shortfalls += r["shortfalls"]
        report.per_worker_episodes_per_s.append(r["episodes"] / r["seconds"] if r["seconds"] else 0.0)


def _forget_repaired(out: str, manifest: Manifest) -> None:
    """Lost seeds that are stored again are repaired: drop them from the manifest's `lost`; the rest wait for the
    next run."""
    if not manifest.lost:
        return
    stored = _stored(manifest)
    manifest.lost = {
        t: left for t, seeds in manifest.lost.items() if (left := sorted(set(seeds) - set(stored.get(t, []))))
    }
    write_manifest(out, manifest)


def _stored(manifest: Manifest) -> dict[str, list[int]]:
    stored: dict[str, list[int]] = {}
    for s in manifest.shards:
        for t in s.trajectories:
            stored.setdefault(t.task, []).append(t.seed)
    return stored
