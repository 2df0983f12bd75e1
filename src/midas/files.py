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
# Every policy folder `Policy.save_pretrained` writes (a release, a training checkpoint, an export) holds
# CHECKSUMS_NAME, {"sha256": {file name: hex digest}} for its policy files, and whoever loads one checks them.
# A training checkpoint's trainer_state.json records, under the same key, the digest of every file of its folder
# (midas.train.checkpoint writes it); training checkpoints saved before CHECKSUMS_NAME existed are checked
# against that. A folder with neither record is refused unless SKIP_ENV is set (docs/reliability.md).
CHECKSUMS_NAME = "checksums.json"
POLICY_FILES = ("config.json", "model.safetensors")  # what `Policy.save_pretrained` writes beside the record
SHA256_RECORD = "trainer_state.json"
SHA256_KEY = "sha256"
SKIP_ENV = "MIDAS_SKIP_CHECKSUMS"


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of a file's bytes, read in blocks (a shard or a weights file can be gigabytes)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_checksums(folder: str | os.PathLike, names: Iterable[str]) -> None:
    """Record the sha256 of the files `names` of `folder` in its CHECKSUMS_NAME (through a temp file and a
    rename, so a kill leaves the old record or the new one)."""
    folder = Path(folder)
    sums = {name: sha256_file(folder / name) for name in names}
    tmp = folder / (CHECKSUMS_NAME + ".tmp")
    tmp.write_text(json.dumps({SHA256_KEY: sums}, indent=1, sort_keys=True) + "\n")
    tmp.replace(folder / CHECKSUMS_NAME)


def recorded_sha256(folder: str | os.PathLike) -> dict[str, str] | None:
    """The file digests recorded in `folder`: its CHECKSUMS_NAME, else its SHA256_RECORD's; None when it has
    neither (a folder saved before checksums were recorded, or a record without the key). A record that does
    not parse is DamagedError naming it."""
    for name in (CHECKSUMS_NAME, SHA256_RECORD):
        path = Path(folder) / name
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise DamagedError(f"checkpoint {folder} is damaged: {name} is not valid JSON ({err})") from err
        sums = record.get(SHA256_KEY) if isinstance(record, dict) else None
        if sums is None and name == SHA256_RECORD:
            continue
        if not isinstance(sums, dict) or not all(isinstance(v, str) for v in sums.values()):
            raise DamagedError(f"checkpoint {folder} is damaged: {name} {SHA256_KEY!r} is not a mapping of digests")
        return sums
    return None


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
            raise error(f"checkpoint {folder} is damaged: its checksum record has no sha256 for {name}")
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


def main(argv: list[str] | None = None) -> int:
    """`python -m midas.files record DIR...`: write the checksum record of policy folders saved before records
    existed, after checking by hand that they are the files you mean (the record vouches for them from then on)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2 or args[0] != "record":
        print("usage: python -m midas.files record POLICY_DIR...", file=sys.stderr)
        return 2
    for folder in args[1:]:
        if not all((Path(folder) / n).is_file() for n in POLICY_FILES):
            print(f"midas.files: error: {folder} lacks one of {', '.join(POLICY_FILES)}", file=sys.stderr)
            return 2
        write_checksums(folder, POLICY_FILES)
        print(f"recorded {Path(folder) / CHECKSUMS_NAME}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
