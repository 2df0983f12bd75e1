"""Run K worker processes that each write their own shards, with the parent as sole writer of the manifest.

Shared by generation and VIMA import, because both must survive `kill -9` at any moment:
- a run holds `<out>/.lock`, so two runs never write one folder;
- each worker holds `<out>/.worker-<k>.lock` while alive and exits (dropping its unfinished shard) once its
  parent is gone, and a new run waits for those locks before looking at the folder, so an orphaned worker of
  a killed run can never publish a shard the new run does not know about;
- published shards reach the manifest through the parent; ones published just before a crash are adopted by
  `manifest.reconcile` on the next run."""

from __future__ import annotations

import fcntl
import importlib
import multiprocessing as mp
import os
import queue
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from tqdm import tqdm

from midas.data.format import SHARD_RE, DatasetError, Episode, ShardInfo, shard_name
from midas.data.manifest import Manifest, read_manifest, reconcile, write_manifest
from midas.data.writer import ShardWriter

LOCK_NAME = ".lock"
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


def _flock(path: str, blocking: bool, timeout: float = 0.0) -> int | None:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + timeout
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if not blocking or time.monotonic() > deadline:
                os.close(fd)
                return None
            time.sleep(0.1)


@dataclass
class Output:
    """An output folder opened for writing: locked, reconciled, with its current manifest."""

    root: str
    manifest: Manifest
    lock_fd: int

    def close(self) -> None:
        os.close(self.lock_fd)


def open_output(root: str, origin: dict[str, Any], compatible: Callable[[dict, dict], str | None]) -> Output:
    """Lock the folder, wait out orphaned workers, clean up after an interruption and load (or start) the
    manifest. `compatible(old_origin, new_origin)` returns why a resume is refused, or None."""
    os.makedirs(root, exist_ok=True)
    fd = _flock(os.path.join(root, LOCK_NAME), blocking=False)
    if fd is None:
        raise RuntimeError(f"{root} is being written by another run (lock {LOCK_NAME} held)")
    try:
        for name in sorted(os.listdir(root)):
            if name.startswith(".worker-") and name.endswith(".lock"):
                wfd = _flock(os.path.join(root, name), blocking=True, timeout=ORPHAN_WAIT_S)
                if wfd is None:
                    raise RuntimeError(f"{root}/{name}: a worker of an earlier run is still alive")
                os.close(wfd)
        if os.path.exists(os.path.join(root, "manifest.json")):
            manifest = read_manifest(root)
            why = compatible(manifest.origin, origin)
            if why:
                raise DatasetError(f"{root}: cannot resume: {why}")
        else:
            manifest = Manifest(origin=origin)
        manifest.origin = origin
        reconcile(root, manifest, log=tqdm.write)
        write_manifest(root, manifest)
        return Output(root, manifest, fd)
    except BaseException:
        os.close(fd)
        raise


class ShardSink:
    """What a worker function writes episodes into: rolls over to a new shard every `shard_size` episodes and
    reports each published shard to the parent."""

    def __init__(self, root: str, worker: int, shard_size: int, send: Callable[[tuple], None],
                 orphaned: Callable[[], bool]) -> None:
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
    """Passed to a worker function: the sink for episodes, a way to report progress / skips, and an orphan
    check to call between episodes."""

    sink: ShardSink
    send: Callable[[tuple], None]
    orphaned: Callable[[], bool]

    def progress(self, ok: int = 0, failed: int = 0) -> None:
        self.send(("progress", ok, failed))


def _worker_main(root: str, worker: int, fn_ref: str, payload: Any, shard_size: int, q: Any, parent: int) -> None:
    lock = _flock(os.path.join(root, f".worker-{worker}.lock"), blocking=True, timeout=ORPHAN_WAIT_S)
    if lock is None:
        q.put(("error", worker, "could not take the worker lock"))
        return
    orphaned = lambda: os.getppid() != parent  # noqa: E731
    sink = ShardSink(root, worker, shard_size, q.put, orphaned)
    try:
        result = resolve(fn_ref)(payload, WorkerContext(sink, q.put, orphaned))
        sink.flush()
        q.put(("done", worker, result))
    except SystemExit:
        sink.abort()
    except BaseException:
        sink.abort()
        q.put(("error", worker, traceback.format_exc()))
    finally:
        os.close(lock)


@dataclass
class RunResult:
    results: dict[int, Any] = field(default_factory=dict)
    messages: list[tuple] = field(default_factory=list)  # everything not handled here (e.g. "skip")
    failed: int = 0


def run_workers(out: Output, fn_ref: str, payloads: list[Any], total: int, desc: str, shard_size: int) -> RunResult:
    """Run `fn_ref(payload, ctx)` in one spawned process per payload; returns their results once all are done.
    Raises RuntimeError listing failed workers (their published shards stay in the manifest)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = {w: ctx.Process(target=_worker_main, args=(out.root, w, fn_ref, p, shard_size, q, os.getpid()),
                            daemon=True) for w, p in enumerate(payloads)}
    for p in procs.values():
        p.start()
    res, errors, pending, last_write = RunResult(), {}, set(procs), 0.0
    dirty = False
    bar = tqdm(total=total, desc=desc, unit="ep", smoothing=0.05, dynamic_ncols=True)
    try:
        for msg in _messages(q, procs, pending, errors):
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
    if errors:
        raise RuntimeError("; ".join(f"worker {w} failed:\n{tb}" for w, tb in sorted(errors.items())))
    return res


def _messages(q: Any, procs: dict[int, Any], pending: set[int], errors: dict[int, str]) -> Iterator[tuple]:
    """Yield worker messages until every worker reported done or error; a worker that died silently (killed,
    segfault) becomes an error once its queued messages are drained."""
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
                    errors[w] = f"exited with code {procs[w].exitcode} without reporting"
                    pending.discard(w)
