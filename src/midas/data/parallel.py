"""Run K worker processes that each write their own shards, with the parent as sole writer of the manifest.

Shared by generation and VIMA import, because both must survive `kill -9` at any moment:
- a run holds `<out>/.lock`, so two runs never write one folder;
- each worker holds `<out>/.worker-<k>.lock` while alive and exits (dropping its unfinished shard) once its
  parent is gone, and a new run waits for those locks before looking at the folder, so an orphaned worker of
  a killed run can never publish a shard the new run does not know about;
- published shards reach the manifest through the parent; ones published just before a crash are adopted by
  `manifest.reconcile` on the next run."""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import queue
import signal
import time
import traceback
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from tqdm import tqdm

from midas.data.format import SHARD_RE, Episode, ShardInfo, shard_name
from midas.data.manifest import (
    Manifest,
    check_unique,
    drop_damaged,
    manifest_path,
    read_manifest,
    reconcile,
    write_manifest,
)
from midas.data.writer import ShardWriter
from midas.errors import (
    BAD_INPUT,
    DAMAGED,
    ENVIRONMENT,
    ConfigError,
    DamagedError,
    EnvironmentFault,
    MidasError,
    describe,
    exit_code,
)
from midas.files import LOCK_NAME, lock_holder, take_lock

RUN_TOKEN = ".run-token"  # rewritten by every run that opens the folder; a Ray task of an older run then stops
ORPHAN_WAIT_S = 300.0  # an orphaned worker finishes at most its current episode before it notices
MANIFEST_INTERVAL_S = 2.0


def resolve(ref: str | Callable[..., Any]) -> Callable[..., Any]:
    """'package.module:function' -> the function (spawned workers receive names, not closures)."""
    if callable(ref):
        return ref
    mod, _, name = ref.partition(":")
    if not name:
        raise ValueError(f"{ref!r}: expected 'package.module:function'")
    return getattr(importlib.import_module(mod), name)


@dataclass
class Output:
    """An output folder opened for writing: locked, reconciled, with its current manifest."""

    root: str
    manifest: Manifest
    lock_fd: int
    repaired: list[str] = field(default_factory=list)  # damaged shards dropped on opening (`drop_damaged`)
    token: str = ""  # this run's RUN_TOKEN

    def close(self) -> None:
        os.close(self.lock_fd)


def open_output(
    root: str,
    origin: dict[str, Any],
    compatible: Callable[[dict, dict], str | None],
    merge: Callable[[dict, dict], dict] = lambda old, new: new,
) -> Output:
    """Lock the folder, wait out orphaned workers, clean up after an interruption, drop damaged shards (missing
    or of the wrong size: the caller makes their trajectories again) and load (or start) the manifest.
    `compatible(old_origin, new_origin)` returns why a resume is refused, or None (then ConfigError, exit 2);
    `merge(old, new)` is the origin to record, so a rerun that asks for less does not rewrite what the folder
    holds. Another run holding the lock, or a worker of an earlier run that stays alive, is EnvironmentFault."""
    os.makedirs(root, exist_ok=True)
    lock = os.path.join(root, LOCK_NAME)
    fd = take_lock(lock)
    if fd is None:
        holder = lock_holder(lock)
        raise EnvironmentFault(
            f"{root} is being written by another run{f' (pid {holder})' if holder else ''} "
            f"(it holds {lock}); wait for it to finish, or stop it and rerun: finished shards "
            "are kept"
        )
    try:
        for name in sorted(os.listdir(root)):
            if name.startswith(".worker-") and name.endswith(".lock"):
                wfd = take_lock(os.path.join(root, name), wait_s=ORPHAN_WAIT_S)
                if wfd is None:
                    raise EnvironmentFault(
                        f"{os.path.join(root, name)}: a worker of an earlier run is still alive "
                        f"after {ORPHAN_WAIT_S:.0f} s; stop it and rerun"
                    )
                os.close(wfd)
        # The folder is this run's before anything in it is examined: a Ray task of a killed run stops publishing
        # once it sees the new token, so none can rename its shard while `reconcile` decides what is stray.
        token = _new_token(root)
        if os.path.exists(os.path.join(root, "manifest.json")):
            manifest = read_manifest(root, log=tqdm.write)
            why = compatible(manifest.origin, origin)
            if why:
                raise ConfigError(
                    f"{root}: cannot resume: {why}; rerun with the folder's settings or use another --out"
                )
            manifest.origin = merge(manifest.origin, origin)
        else:
            manifest = Manifest(origin=origin)
        reconcile(root, manifest, log=tqdm.write)
        repaired = drop_damaged(root, manifest, log=tqdm.write)
        check_unique(manifest_path(root), manifest)  # what no entry restored from its shard explains
        write_manifest(root, manifest)
        return Output(root, manifest, fd, repaired, token)
    except BaseException:
        os.close(fd)
        raise


def _new_token(root: str) -> str:
    """Mark the folder as this run's. Local workers notice a dead parent by their own means; a Ray task cannot
    (its driver may be on another machine), so it checks that the folder's token is still its run's before it
    publishes (`run_token`)."""
    token = uuid.uuid4().hex
    tmp = os.path.join(root, RUN_TOKEN + ".tmp")
    with open(tmp, "w") as f:
        f.write(token)
    os.replace(tmp, os.path.join(root, RUN_TOKEN))
    return token


def run_token(root: str) -> str | None:
    """The token of the run that last opened `root` (None if unreadable)."""
    try:
        with open(os.path.join(root, RUN_TOKEN)) as f:
            return f.read()
    except OSError:
        return None


class ShardSink:
    """What a worker function writes episodes into: rolls over to a new shard every `shard_size` episodes and
    reports each published shard to the parent."""

    def __init__(
        self, root: str, worker: int, shard_size: int, send: Callable[[tuple], None], orphaned: Callable[[], bool]
    ) -> None:
        self.root, self.worker, self.shard_size, self._send, self._orphaned = root, worker, shard_size, send, orphaned
        ks = [int(m.group(2)) for n in os.listdir(root) if (m := SHARD_RE.match(n)) and int(m.group(1)) == worker]
        self._next_k = max(ks, default=-1) + 1
        self._writer: ShardWriter | None = None

    def add(self, ep: Episode) -> None:
        if self._writer is None:
            self._writer = ShardWriter(os.path.join(self.root, shard_name(self.worker, self._next_k)), self.shard_size)
            self._next_k += 1
        self._writer.add(ep)
        if self._writer.full:
            self.flush()

    def flush(self) -> None:
        """Publish the current shard, unless the parent died: then nobody would list it, so drop it."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        if self._orphaned():
            writer.abort()
            raise SystemExit(f"worker {self.worker}: parent gone, unfinished shard dropped")
        info = writer.close()
        if info is not None:
            self._send(("shard", info.to_json()))

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.abort()
            self._writer = None


@dataclass
class WorkerContext:
    """Passed to a worker function: the sink for episodes, a way to report progress / skips, an orphan check to
    call between episodes, and the shards an earlier attempt of this same work already published (a Ray task
    retried after its worker died: the function continues after them instead of making them again)."""

    sink: ShardSink
    send: Callable[[tuple], None]
    orphaned: Callable[[], bool]
    published_before: list[ShardInfo] = field(default_factory=list)

    def progress(self, ok: int = 0, failed: int = 0) -> None:
        self.send(("progress", ok, failed))


def _worker_main(root: str, worker: int, fn_ref: str, payload: Any, shard_size: int, q: Any, parent: int) -> None:
    lock = take_lock(os.path.join(root, f".worker-{worker}.lock"), wait_s=ORPHAN_WAIT_S)
    if lock is None:
        q.put(
            (
                "fault",
                worker,
                ENVIRONMENT,
                f"could not take {os.path.join(root, f'.worker-{worker}.lock')} within "
                f"{ORPHAN_WAIT_S:.0f} s (a worker of an earlier run is still alive)",
            )
        )
        return
    orphaned = lambda: os.getppid() != parent  # noqa: E731
    sink = ShardSink(root, worker, shard_size, q.put, orphaned)
    try:
        result = resolve(fn_ref)(payload, WorkerContext(sink, q.put, orphaned))
        sink.flush()
        q.put(("done", worker, result))
    except SystemExit:
        sink.abort()
    except BaseException as exc:
        sink.abort()
        code = exit_code(exc)  # an expected failure (a full disk, ...) goes up as its one line; a bug as traceback
        q.put(("fault", worker, code, describe(exc)) if code is not None else ("error", worker, traceback.format_exc()))
    finally:
        os.close(lock)


@dataclass
class RunResult:
    results: dict[int, Any] = field(default_factory=dict)
    messages: list[tuple] = field(default_factory=list)  # everything not handled here (e.g. "skip")
    failed: int = 0


def run_workers(out: Output, fn_ref: str, payloads: list[Any], total: int, desc: str, shard_size: int) -> RunResult:
    """Run `fn_ref(payload, ctx)` in one spawned process per payload; returns their results once all are done.
    A worker that raised an expected failure (disk full, ...) or died without reporting (SIGKILL, the OOM
    killer) makes this raise that failure in one line (EnvironmentFault for a dead worker); a worker that hit a
    bug, RuntimeError with its traceback. Either way the others finish first and every published shard stays in
    the manifest, so rerunning the same command resumes."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = {
        w: ctx.Process(target=_worker_main, args=(out.root, w, fn_ref, p, shard_size, q, os.getpid()), daemon=True)
        for w, p in enumerate(payloads)
    }
    for p in procs.values():
        p.start()
    res, errors, faults, pending, last_write = RunResult(), {}, {}, set(procs), 0.0
    dirty = False
    bar = tqdm(total=total, desc=desc, unit="ep", smoothing=0.05, dynamic_ncols=True)
    try:
        for msg in _messages(q, procs, pending, faults):
            kind = msg[0]
            if kind == "shard":
                out.manifest.shards.append(ShardInfo.from_json(msg[1]))
                dirty = True
            elif kind == "progress":
                bar.update(msg[1])
                res.failed += msg[2]
                if msg[2]:
                    bar.set_postfix(failed=res.failed, refresh=False)
            elif kind == "done":
                res.results[msg[1]] = msg[2]
                pending.discard(msg[1])
            elif kind == "error":
                errors[msg[1]] = msg[2]
                pending.discard(msg[1])
            elif kind == "fault":
                faults[msg[1]] = (msg[2], msg[3])
                pending.discard(msg[1])
            else:
                res.messages.append(msg)
            if dirty and time.monotonic() - last_write > MANIFEST_INTERVAL_S:
                write_manifest(out.root, out.manifest)
                dirty, last_write = False, time.monotonic()
    finally:
        bar.close()
        for p in procs.values():
            if p.is_alive():
                p.terminate()
            p.join()
        write_manifest(out.root, out.manifest)
    raise_failures(out.root, errors, faults)
    return res


_FAULTS: dict[int, type[MidasError]] = {ENVIRONMENT: EnvironmentFault, BAD_INPUT: ConfigError, DAMAGED: DamagedError}


def raise_failures(root: str, errors: dict[int, str], faults: dict[int, tuple[int, str]], who: str = "worker") -> None:
    """After every worker (or Ray task) finished: raise bugs as RuntimeError with their tracebacks, else the
    expected failures as one line of the gravest kind; nothing if all went well. Finished shards stay listed."""
    if errors:
        raise RuntimeError("; ".join(f"{who} {w} failed:\n{tb}" for w, tb in sorted(errors.items())))
    if faults:
        code = max(c for c, _ in faults.values())
        what = "; ".join(f"{who} {w}: {line}" for w, (_, line) in sorted(faults.items()))
        raise _FAULTS.get(code, MidasError)(
            f"{what} (in {root}; finished shards are kept, rerun the same command to resume)"
        )


def _death(exitcode: int) -> str:
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


def _messages(q: Any, procs: dict[int, Any], pending: set[int], faults: dict[int, tuple[int, str]]) -> Iterator[tuple]:
    """Yield worker messages until every worker reported done or error; a worker that died silently (killed,
    segfault) becomes an environment fault once its queued messages are drained."""
    dead_since: dict[int, float] = {}
    while pending:
        try:
            yield q.get(timeout=0.2)
            continue
        except queue.Empty:
            pass
        for w in list(pending):
            if procs[w].exitcode is not None:
                dead_since.setdefault(w, time.monotonic())
                if time.monotonic() - dead_since[w] > 2.0:
                    faults[w] = (
                        ENVIRONMENT,
                        f"process {procs[w].pid} {_death(procs[w].exitcode)} without reporting "
                        "(out of memory? killed by hand?)",
                    )
                    pending.discard(w)
