"""Generation on a Ray cluster: one Ray task per payload (for generation, one unit: a task and its seed range),
each writing its shards straight into the output folder, which every node must see; the driver alone writes
the manifest, as with local workers (`midas.data.parallel.run_workers`, whose contract this keeps).

Why it is safe to retry: each task writes under a writer number of its own (`shard-<writer>-<k>.h5`, numbers
above every writer the folder has seen), so when Ray reruns a task whose worker died, the rerun finds exactly
the shards its earlier attempt published, deletes that attempt's unfinished one, and continues after them
(`WorkerContext.published_before`). A task also stops, dropping its unfinished shard, once the folder's run token
is no longer its run's: a straggler of a killed driver never publishes into a run that has replaced it."""

from __future__ import annotations

import os
import traceback
from typing import Any

from tqdm import tqdm

from midas.cluster import check_shared_folder, ray_session
from midas.data.format import SHARD_RE, TMP_SUFFIX, ShardInfo
from midas.data.manifest import shard_index, write_manifest
from midas.data.parallel import Output, RunResult, ShardSink, WorkerContext, raise_failures, resolve, run_token
from midas.errors import ENVIRONMENT, describe, exit_code

TASK_RETRIES = 3  # reruns of a task whose worker process died (Ray's count); a raised error is not retried


def first_free_writer(out: Output) -> int:
    """One above every writer number in the folder or its manifest, so this run's tasks share no shard name with
    any earlier run's (local workers are numbered from 0)."""
    names = [n[: -len(TMP_SUFFIX)] if n.endswith(TMP_SUFFIX) else n for n in os.listdir(out.root)]
    names += [s.name for s in out.manifest.shards]
    return 1 + max((int(m.group(1)) for n in names if (m := SHARD_RE.match(n))), default=-1)


def published_by(root: str, writer: int) -> list[ShardInfo]:
    """The shards `writer` published in `root`, after deleting its unfinished one: what an earlier attempt of a
    task left (its trajectories are kept, the unfinished shard's are made again)."""
    infos = []
    for name in sorted(os.listdir(root)):
        if name.endswith(TMP_SUFFIX) and (m := SHARD_RE.match(name[: -len(TMP_SUFFIX)])) and int(m.group(1)) == writer:
            os.remove(os.path.join(root, name))
        elif (m := SHARD_RE.match(name)) and int(m.group(1)) == writer:
            infos.append(shard_index(os.path.join(root, name)))
    return infos


def ray_task(root: str, writer: int, fn_ref: str, payload: Any, shard_size: int, token: str) -> dict:
    """One Ray task: run `fn_ref(payload, ctx)` as a local worker would, and return its messages with its
    result (shards, progress), its expected failure in one line, or its traceback."""
    messages: list[tuple] = []
    orphaned = lambda: run_token(root) != token  # noqa: E731
    if orphaned():
        return {"orphaned": True, "messages": messages}
    before = published_by(root, writer)
    messages += [("shard", s.to_json()) for s in before]
    if before:
        messages.append(("progress", sum(len(s.trajectories) for s in before), 0))
    sink = ShardSink(root, writer, shard_size, messages.append, orphaned)
    try:
        result = resolve(fn_ref)(payload, WorkerContext(sink, messages.append, orphaned, before))
        sink.flush()
        return {"result": result, "messages": messages}
    except SystemExit:  # the run was replaced: drop the unfinished shard, publish nothing more
        sink.abort()
        return {"orphaned": True, "messages": messages}
    except BaseException as exc:
        sink.abort()
        code = exit_code(exc)  # an expected failure (a full disk, ...) as its one line, a bug as its traceback
        failure = {"fault": (code, describe(exc))} if code is not None else {"error": traceback.format_exc()}
        return {**failure, "messages": messages}


def run_ray_tasks(
    out: Output, fn_ref: str, payloads: list[Any], total: int, desc: str, shard_size: int,
    address: str | None, num_cpus: int,
) -> RunResult:  # fmt: skip
    """`run_workers` on Ray: one task per payload (each task is given one CPU), retried when its worker dies;
    returns the results by payload index once all are done, with the manifest listing every published shard.
    Failures are raised after the rest finish, in one line, as the local executor does."""
    with ray_session(address, num_cpus) as ray:
        check_shared_folder(ray, out.root)
        task = ray.remote(ray_task).options(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)
        first = first_free_writer(out)
        refs = {task.remote(out.root, first + i, fn_ref, p, shard_size, out.token): i for i, p in enumerate(payloads)}
        res, errors, faults = RunResult(), {}, {}
        bar = tqdm(total=total, desc=f"{desc} (ray)", unit="ep", smoothing=0.05, dynamic_ncols=True)
        try:
            pending = list(refs)
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                for ref in done:
                    i = refs[ref]
                    try:
                        answer = ray.get(ref)
                    except Exception as err:  # its worker died more often than TASK_RETRIES
                        why = f"its worker died {TASK_RETRIES + 1} times ({type(err).__name__}; out of memory?)"
                        answer = {"fault": (ENVIRONMENT, why)}
                        answer["messages"] = [("shard", s.to_json()) for s in published_by(out.root, first + i)]
                    _collect(out, i, answer, res, errors, faults, bar)
                if done:  # a wait that timed out brought nothing new to list
                    write_manifest(out.root, out.manifest)
        finally:
            bar.close()
            write_manifest(out.root, out.manifest)
    raise_failures(out.root, errors, faults, who="ray task")
    return res


def _collect(
    out: Output, i: int, answer: dict, res: RunResult, errors: dict[int, str], faults: dict[int, tuple[int, str]],
    bar: tqdm,
) -> None:  # fmt: skip
    """Take one finished task's answer: its shards into the manifest (once each), its progress, its outcome."""
    listed = {s.name for s in out.manifest.shards}
    for msg in answer.get("messages", []):
        if msg[0] == "shard":
            info = ShardInfo.from_json(msg[1])
            if info.name not in listed:
                out.manifest.shards.append(info)
                listed.add(info.name)
        elif msg[0] == "progress":
            bar.update(msg[1])
            res.failed += msg[2]
        else:
            res.messages.append(msg)
    if "result" in answer:
        res.results[i] = answer["result"]
    elif "error" in answer:
        errors[i] = answer["error"]
    elif "fault" in answer:
        faults[i] = answer["fault"]
    else:
        faults[i] = (ENVIRONMENT, "stopped: another run opened the folder")
