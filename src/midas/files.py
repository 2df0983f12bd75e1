"""File checksums and file locks: one home for both, below data/, policy/, train/ and evaluate/, so that a
dataset shard, a training checkpoint checked by the trainer and the same checkpoint loaded by the evaluator are
hashed and locked the same way. Imports only the standard library and midas.errors.

Locks are `flock`s on a small file: the OS drops one when its holder dies (kill -9 too), so a stale file never
blocks a later run, and the pid written into it only names the holder in the message of the run it stops."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

from midas.errors import DamagedError, EnvironmentFault

LOCK_NAME = ".lock"  # the whole-job lock in a dataset folder (generation) or a run folder (training)
LOCK_POLL_S = 0.1
# A training checkpoint's trainer_state.json records, under "sha256", the digest of every file of its folder
# (midas.train.checkpoint writes it). Whoever loads a file from such a folder checks it against that record:
# the trainer on resume, `Policy.from_pretrained` (and so evaluation) for the policy files. Released policy
# folders have no record and load with structural checks only.
SHA256_RECORD = "trainer_state.json"
SHA256_KEY = "sha256"


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of a file's bytes, read in blocks (a shard or a weights file can be gigabytes)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def recorded_sha256(folder: str | os.PathLike) -> dict[str, str] | None:
    """The file digests `folder`'s SHA256_RECORD holds, or None when it has none (no record file, or one written
    before checksums were recorded). A record that does not parse is DamagedError naming it."""
    path = Path(folder) / SHA256_RECORD
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DamagedError(f"checkpoint {folder} is damaged: {SHA256_RECORD} is not valid JSON ({err})") from err
    sums = record.get(SHA256_KEY) if isinstance(record, dict) else None
    if sums is not None and not isinstance(sums, dict):
        raise DamagedError(f"checkpoint {folder} is damaged: {SHA256_RECORD} {SHA256_KEY!r} is not a mapping")
    return sums


def check_sha256(
    folder: str | os.PathLike,
    sums: Mapping[str, str],
    names: Iterable[str] | None = None,
    error: type[DamagedError] = DamagedError,
) -> None:
    """Compare the files `names` of `folder` (default: every file `sums` lists) with their recorded digests;
    `error` (a DamagedError, exit 3) names the first one that is missing, unrecorded or different."""
    folder = Path(folder)
    for name in sums if names is None else names:
        if not (folder / name).is_file():
            raise error(f"checkpoint {folder} is incomplete: {name} missing")
        if name not in sums:
            raise error(f"checkpoint {folder} is damaged: {SHA256_RECORD} records no sha256 for {name}")
        if sha256_file(folder / name) != sums[name]:
            raise error(f"checkpoint {folder} is damaged: {name} does not match the sha256 recorded when it was saved")


def take_lock(path: str | os.PathLike, wait_s: float = 0.0) -> int | None:
    """An exclusive flock on `path` (created if absent), waiting up to `wait_s` seconds for its holder: the open
    descriptor, which holds the lock until closed, with this process's pid written into the file; None when
    another process still holds it."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                return None
            time.sleep(LOCK_POLL_S)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def lock_holder(path: str | os.PathLike) -> str:
    """The pid recorded in a lock file ("" when none is), for a message naming who holds it."""
    try:
        return Path(path).read_text(errors="replace").strip()[:32]
    except OSError:
        return ""


class FolderLock:
    """A context manager holding `take_lock(path)` for a whole job, so two jobs never write one folder at once.
    A held lock is EnvironmentFault (exit 5) naming the lock file and its holder's pid: `<path> is held by
    <what> (pid N); <advice>`."""

    def __init__(self, path: str | os.PathLike, what: str, advice: str) -> None:
        self.path, self.what, self.advice = Path(path), what, advice
        self.fd: int | None = None

    def __enter__(self) -> FolderLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = take_lock(self.path)
        if self.fd is None:
            holder = lock_holder(self.path)
            raise EnvironmentFault(
                f"{self.path} is held by {self.what}{f' (pid {holder})' if holder else ''}; {self.advice}"
            )
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
