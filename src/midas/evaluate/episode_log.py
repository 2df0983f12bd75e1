"""`out/episodes.jsonl`, what lets a killed evaluation resume: a header naming the evaluation (its plan and the
policy's fingerprint), then every finished episode appended and flushed at once. A rerun skips the jobs whose
episodes are all recorded and reruns a half-finished job whole (its episodes then face the same lock-step batch
as in an uninterrupted run); a changed plan or policy is refused rather than mixed in."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from midas.errors import DamagedError
from midas.evaluate.lockstep import EpisodeKey, EpisodeRecord
from midas.evaluate.policies import PolicySpec
from midas.evaluate.results import CRASHED
from midas.evaluate.suites import EvalItem

EPISODE_LOG = "episodes.jsonl"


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


def resume_jobs(
    jobs: list[list[EvalItem]], recorded: dict[EpisodeKey, EpisodeRecord]
) -> tuple[list[EpisodeRecord], list[list[EvalItem]]]:
    """(the recorded episodes of finished jobs, the jobs to run). A job is finished when each of its episodes has
    an outcome; one lost to a crashed worker is run again, and so is a half-finished job, whole."""
    done = [all(it.key in recorded and recorded[it.key].outcome != CRASHED for it in job) for job in jobs]
    rows = [recorded[it.key] for job, ok in zip(jobs, done) if ok for it in job]
    return rows, [job for job, ok in zip(jobs, done) if not ok]
