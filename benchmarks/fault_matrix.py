"""Fault matrix (issue 20): kill -9 each job kind at random moments, resume it, and check nothing changed.

For each job kind (data generation, training, evaluation) at tiny sizes: run the job once uninterrupted as the
reference, then `--kills` times start it as a subprocess (`python -m midas ...`), SIGKILL it at a moment drawn
uniformly within the reference's run time (a seeded RNG; the seed is printed so a failure can be replayed), rerun
the same command (training with `--resume`) until it finishes, and compare with the reference:

  gen    every trajectory's arrays and attributes (keyed by task and seed, whichever shard holds it; the
         shard's `created` time aside) and the manifest's counts
  train  the final weights bit for bit, and metrics.jsonl (its throughput fields aside)
  eval   results.json, timing fields aside (wall and CPU seconds, `timing`, the run's start time)

Everything is written below one temporary folder, removed at the end. Run:
    python benchmarks/fault_matrix.py --kills 50 [--kinds gen,train,eval] [--seed S]

`--probes` runs instead the bad-input probes (`PROBES`, issue 40): each a `midas` command on a prepared folder,
the exit code it must give and a fragment of the one error line it must print (no traceback); the table they
print is the one in docs/reliability.md."""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

KINDS = ("gen", "train", "eval")
TASKS = "T1,T3"  # one-step oracle tasks: the cheapest episodes
GEN_ARGS = ["--tasks", TASKS, "--episodes-per-task", "3", "--workers", "1", "--shard-size", "2", "--seed", "0"]
EVAL_ARGS = [
    "--policy",
    "random",
    "--partition",
    "L1",
    "--tasks",
    TASKS,
    "--episodes-per-task",
    "3",
    "--workers",
    "1",
    "--envs-per-worker",
    "2",
    "--videos",
    "0",
]
METRIC_TIMING = ("samples_per_s", "data_wait_frac")
EPISODE_TIMING = ("seconds", "cpu_seconds", "policy_cpu_seconds")
MAX_RERUNS = 3  # a killed job must finish within this many reruns
JOB_TIMEOUT_S = 600


# -- comparisons: each returns the differences found, [] when equal --------------------------------------------
def read_trajectories(root: Path) -> dict[tuple[str, int], dict[str, Any]]:
    """Every trajectory of a dataset folder as {(task, seed): {"attr:<name>" or "<dataset path>": value}}, so two
    datasets compare by content whatever shard each trajectory landed in."""
    import h5py

    found: dict[tuple[str, int], dict[str, Any]] = {}
    for shard in sorted(root.glob("*.h5")):
        with h5py.File(shard, "r") as f:
            for group in f.values():
                items = {f"attr:{k}": _plain(v) for k, v in group.attrs.items()}
                group.visititems(
                    lambda name, obj, items=items: (
                        items.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None
                    )
                )
                found[(str(group.attrs["task"]), int(group.attrs["seed"]))] = items
    return found


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, np.ndarray) else value.decode() if isinstance(value, bytes) else value


def diff_values(a: dict[str, Any], b: dict[str, Any], where: str) -> list[str]:
    """Keys missing on either side, and values (numpy arrays compared exactly, dtype and shape included) that
    differ."""
    out = [f"{where}: {k} only in the {'reference' if k in a else 'resumed run'}" for k in sorted(set(a) ^ set(b))]
    for k in sorted(set(a) & set(b)):
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            same = (
                isinstance(x, np.ndarray)
                and isinstance(y, np.ndarray)
                and x.dtype == y.dtype
                and x.shape == y.shape
                and np.array_equal(x, y)
            )
        else:
            same = x == y
        if not same:
            out.append(f"{where}: {k} differs")
    return out


def diff_generation(ref: Path, run: Path) -> list[str]:
    a, b = read_trajectories(ref), read_trajectories(run)
    out = [f"trajectory {k} only in the {'reference' if k in a else 'resumed run'}" for k in sorted(set(a) ^ set(b))]
    for key in sorted(set(a) & set(b)):
        out += diff_values(a[key], b[key], f"trajectory {key}")
    counts = [json.loads((p / "manifest.json").read_text())["counts"] for p in (ref, run)]
    return out + ([f"manifest counts {counts[0]} vs {counts[1]}"] if counts[0] != counts[1] else [])


def metrics(path: Path) -> list[dict[str, Any]]:
    """metrics.jsonl records without their throughput fields (those depend on the machine's load)."""
    return [
        {k: v for k, v in json.loads(ln).items() if k not in METRIC_TIMING}
        for ln in path.read_text().splitlines()
        if ln.strip()
    ]


def diff_training(ref: Path, run: Path) -> list[str]:
    from safetensors.numpy import load_file

    out = []
    finals = sorted(p.relative_to(ref) for p in ref.glob("*/final/model.safetensors"))
    for rel in finals:
        if not (run / rel).is_file():
            out.append(f"{rel} missing")
            continue
        out += diff_values(load_file(ref / rel), load_file(run / rel), str(rel))
    a, b = metrics(ref / "metrics.jsonl"), metrics(run / "metrics.jsonl")
    if a != b:
        first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        out.append(f"metrics.jsonl differs from record {first + 1} ({len(a)} vs {len(b)} records)")
    return out


def without_timing(results: dict[str, Any]) -> dict[str, Any]:
    """results.json less what measures time rather than outcome: `timing`, the start time, per-episode seconds."""
    out = {k: v for k, v in results.items() if k != "timing"}
    out["settings"] = {k: v for k, v in results["settings"].items() if k != "started"}
    out["episodes"] = [{k: v for k, v in e.items() if k not in EPISODE_TIMING} for e in results["episodes"]]
    return out


def diff_evaluation(ref: Path, run: Path) -> list[str]:
    a, b = (without_timing(json.loads((p / "results.json").read_text())) for p in (ref, run))
    return [f"results.json {k} differs" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


# -- jobs -------------------------------------------------------------------------------------------------------
@dataclass
class Job:
    """One job kind: the command that starts it in a folder, the one that resumes it, and how to compare."""

    kind: str
    start: Callable[[Path], list[str]]
    resume: Callable[[Path], list[str]]
    compare: Callable[[Path, Path], list[str]]


def _midas(*args: str) -> list[str]:
    return [sys.executable, "-m", "midas", *args]


def _train_config(data: Path, root: Path) -> Path:
    """A tiny two-stage run on CPU in fp32 with a checkpoint every other step: the settings under which a resume
    is bit-exact."""
    from midas.policy.synthetic import tiny_config
    from midas.train.config import DataConfig, FinetuneConfig, LogConfig, OptimConfig, PretrainConfig, TrainConfig

    cfg = TrainConfig(
        out=str(root / "unused"),
        precision="fp32",
        device="cpu",
        threads=1,
        data=DataConfig(path=str(data), val_fraction=0.2, workers=0),
        policy=tiny_config(prompt_encoder="none"),
        optim=OptimConfig(lr=3e-3, min_lr=1e-5, warmup_fraction=0.1, batch_size=2),
        pretrain=PretrainConfig(steps=6),
        finetune=FinetuneConfig(steps=4),
        log=LogConfig(log_every=1, eval_every=3, val_batches=1, checkpoint_every=2, tensorboard=False, progress=False),
    )
    path = root / "train_config.json"
    cfg.save(path)
    return path


def make_jobs(root: Path, kinds: list[str]) -> list[Job]:
    jobs = []
    if "gen" in kinds:
        gen = lambda out: _midas("data", "generate", "--out", str(out), *GEN_ARGS, "--quiet")  # noqa: E731
        jobs.append(Job("gen", gen, gen, diff_generation))
    if "train" in kinds:
        data = root / "train_data"
        subprocess.run(
            _midas("data", "generate", "--out", str(data), *GEN_ARGS, "--quiet"),
            check=True,
            capture_output=True,
            timeout=JOB_TIMEOUT_S,
        )
        cfg = _train_config(data, root)
        jobs.append(
            Job(
                "train",
                lambda out: _midas("train", "--config", str(cfg), "--out", str(out), "--quiet"),
                lambda out: _midas("train", "--config", str(cfg), "--out", str(out), "--resume", "--quiet"),
                diff_training,
            )
        )
    if "eval" in kinds:
        ev = lambda out: _midas("eval", *EVAL_ARGS, "--out", str(out), "--quiet")  # noqa: E731
        jobs.append(Job("eval", ev, ev, diff_evaluation))
    return jobs


def _run(cmd: list[str]) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=JOB_TIMEOUT_S, env=_env())
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stderr[-2000:]}")


def _env() -> dict[str, str]:
    """One thread per process: the jobs are tiny and the machine may be busy."""
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def kill_after(cmd: list[str], delay: float) -> int | None:
    """Start `cmd` and SIGKILL it after `delay` seconds: None when it was killed, else its exit code (it finished
    first)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_env())
    try:
        return proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        return None


def finish(job: Job, out: Path) -> None:
    """Rerun a killed job until it exits 0, at most MAX_RERUNS times."""
    for _ in range(MAX_RERUNS):
        done = subprocess.run(job.resume(out), capture_output=True, text=True, timeout=JOB_TIMEOUT_S, env=_env())
        if done.returncode == 0:
            return
    raise RuntimeError(f"not finished after {MAX_RERUNS} reruns (exit {done.returncode}): {done.stderr.strip()[-300:]}")


@dataclass
class Row:
    kind: str
    kill_times: list[float] = field(default_factory=list)
    passed: int = 0
    failed: int = 0
    seconds: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)


def run_kind(job: Job, root: Path, kills: int, rng: random.Random) -> Row:
    """The reference run, then `kills` kill-and-resume cycles, each compared with the reference."""
    ref = root / f"{job.kind}_reference"
    t0 = time.perf_counter()
    _run(job.start(ref))
    reference_s = time.perf_counter() - t0
    row = Row(job.kind)
    for k in range(kills):
        out = root / f"{job.kind}_{k:03d}"
        delay = rng.uniform(0.0, reference_s)
        t0 = time.perf_counter()
        try:
            code = kill_after(job.start(out), delay)
            if code is None:
                finish(job, out)
            elif code != 0:
                raise RuntimeError(f"exited {code} before the kill")
            problems = job.compare(ref, out)
        except (RuntimeError, subprocess.SubprocessError, OSError, KeyError, ValueError) as err:
            problems = [f"{type(err).__name__}: {err}"]
        row.seconds.append(time.perf_counter() - t0)
        row.kill_times.append(delay)
        if problems:
            row.failed += 1
            row.failures.append(f"{job.kind} kill {k} at {delay:.2f} s: " + "; ".join(problems[:5]))
        else:
            row.passed += 1
    return row


# -- probes: bad input gives one line and its exit code ---------------------------------------------------------
@dataclass
class Probe:
    """`argv` (with `{tmp}` for the probe folder and `{data}` / `{ckpt}` / `{evald}` for the prepared ones) must
    exit with `code` and print one error line containing `line`; `prepare(tmp)` damages what it needs first."""

    name: str
    argv: list[str]
    code: int
    line: str
    prepare: Callable[[Path], None] | None = None


EVAL_T1 = ["--partition", "L1", "--tasks", "T1", "--episodes-per-task", "1", "--workers", "0", "--videos", "0"]
GEN_T1 = ["--tasks", "T1", "--episodes-per-task", "1", "--workers", "1"]


def _edit_json(path: Path, change: Callable[[dict], None]) -> None:
    d = json.loads(path.read_text())
    change(d)
    path.write_text(json.dumps(d))


def _copy_release(tmp: Path, flip: bool = False, unrecorded: bool = False) -> None:
    import shutil

    from midas.experiments.release import RELEASE_DIR

    shutil.copytree(Path(__file__).resolve().parents[1] / RELEASE_DIR, tmp / "ckpt")
    if flip:
        weights = tmp / "ckpt" / "model.safetensors"
        raw = bytearray(weights.read_bytes())
        raw[len(raw) // 2] ^= 1
        weights.write_bytes(bytes(raw))
    if unrecorded:
        (tmp / "ckpt" / "checksums.json").unlink()


def _tiny_data(tmp: Path) -> None:
    subprocess.run(_midas("data", "generate", "--out", str(tmp / "data"), *GEN_T1, "--quiet"), check=True,
                   capture_output=True, timeout=JOB_TIMEOUT_S, env=_env())  # fmt: skip


def _edited_counts(tmp: Path) -> None:
    _tiny_data(tmp)
    _edit_json(tmp / "data" / "manifest.json", lambda d: d.update(counts={k: v + 5 for k, v in d["counts"].items()}))


def _edited_episode_log(tmp: Path) -> None:
    subprocess.run(_midas("eval", "--policy", "oracle", *EVAL_T1, "--out", str(tmp / "evald"), "--quiet"),
                   check=True, capture_output=True, timeout=JOB_TIMEOUT_S, env=_env())  # fmt: skip
    log = tmp / "evald" / "episodes.jsonl"
    lines = log.read_text().splitlines()
    row = json.loads(lines[1])
    row["success"], row["outcome"] = not row["success"], "step limit" if row["success"] else "success"
    log.write_text("\n".join([lines[0], json.dumps(row), *lines[2:]]) + "\n")


def _a_file(tmp: Path) -> None:
    (tmp / "afile").write_text("not a folder")


PROBES = [
    Probe("lr .inf", ["train", "--print-config", "--override", "optim.lr=.inf"], 2,
          "optim.lr must be > 0 and <= 10, got inf"),
    Probe("lr 1e30", ["train", "--print-config", "--override", "optim.lr=1e30"], 2,
          "optim.lr must be > 0 and <= 10, got 1e+30"),
    Probe("threads 1000000", ["train", "--print-config", "--override", "threads=1000000"], 2,
          "threads must be <= 1024, got 1000000"),
    Probe("released checkpoint, one flipped byte", ["eval", "--checkpoint", "{tmp}/ckpt", *EVAL_T1, "--out",
          "{tmp}/e"], 3, "model.safetensors does not match the sha256", lambda t: _copy_release(t, flip=True)),
    Probe("checkpoint without a checksum record", ["eval", "--checkpoint", "{tmp}/ckpt", *EVAL_T1, "--out",
          "{tmp}/e"], 3, "has no checksum record", lambda t: _copy_release(t, unrecorded=True)),
    Probe("eval --seed 5", ["eval", "--policy", "oracle", *EVAL_T1, "--seed", "5", "--out", "{tmp}/e"], 2,
          "--seed 5 is inside the training seed range"),
    Probe("eval --seed -1", ["eval", "--policy", "oracle", *EVAL_T1, "--seed", "-1", "--out", "{tmp}/e"], 2,
          "evaluation setting seed_base must be >= 0, got -1"),
    Probe("eval --videos -1", ["eval", "--policy", "oracle", *EVAL_T1, "--videos", "-1", "--out", "{tmp}/e"], 2,
          "evaluation setting videos_per_task must be >= 0, got -1"),
    Probe("eval --episodes-per-task 10**12", ["eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1",
          "--episodes-per-task", str(10**12), "--out", "{tmp}/e"], 2, "--episodes-per-task must be in [1, 1,000,000]"),
    Probe("generate a task outside its partition", ["data", "generate", "--partition", "L4", *GEN_T1, "--out",
          "{tmp}/d"], 2, "visual_manipulation is not in partition L4"),
    Probe("generate --episodes-per-task 10**12", ["data", "generate", "--tasks", "T1", "--episodes-per-task",
          str(10**12), "--out", "{tmp}/d"], 2, "outside"),
    Probe("generate --out a file", ["data", "generate", *GEN_T1, "--out", "{tmp}/afile"], 2,
          "is a file, not a folder", _a_file),
    Probe("eval --out a file", ["eval", "--policy", "oracle", *EVAL_T1, "--out", "{tmp}/afile"], 2,
          "is a file, not a folder", _a_file),
    Probe("generate --out read-only", ["data", "generate", *GEN_T1, "--out", "/sys/midas-probe"], 5,
          "point --out at a writable folder"),
    Probe("manifest counts edited", ["data", "info", "{tmp}/data"], 3, "does not match its shard entries",
          _edited_counts),
    Probe("episode log outcome edited", ["eval", "--policy", "oracle", *EVAL_T1, "--out", "{tmp}/evald"], 3,
          "line 2 does not match its sha256", _edited_episode_log),
]  # fmt: skip


def run_probe(probe: Probe, root: Path) -> tuple[int, str, str | None]:
    """(exit code, the error line, why it failed or None)."""
    tmp = root / f"probe-{PROBES.index(probe)}"
    tmp.mkdir()
    if probe.prepare is not None:
        probe.prepare(tmp)
    argv = [a.replace("{tmp}", str(tmp)) for a in probe.argv]
    done = subprocess.run(_midas(*argv), capture_output=True, text=True, timeout=JOB_TIMEOUT_S, env=_env())
    errors = [ln for ln in done.stderr.splitlines() if ": error: " in ln]
    line = errors[0] if errors else ""
    why = None
    if "Traceback" in done.stderr or len(errors) != 1:
        why = f"not one error line: {done.stderr[-500:]!r}"
    elif done.returncode != probe.code or probe.line not in line:
        why = f"exit {done.returncode} (want {probe.code}), line {line!r} (want {probe.line!r})"
    return done.returncode, line, why


def probe_table(root: Path) -> tuple[list[str], list[str]]:
    """Markdown rows (probe, exit code, line) and the failures."""
    lines, failures = ["| probe | exit | line |", "|---|---|---|"], []
    for probe in PROBES:
        code, line, why = run_probe(probe, root)
        shown = line.split(": error: ", 1)[-1].replace(str(root / f"probe-{PROBES.index(probe)}"), "DIR")
        lines.append(f"| {probe.name} | {code} | {shown.replace('`', '').replace('|', '/')} |")
        print(lines[-1], flush=True)
        if why:
            failures.append(f"{probe.name}: {why}")
    return lines, failures


def table(rows: list[Row]) -> list[str]:
    """Markdown: job kind, kills, kill-time range, passed, failed, mean seconds per kill-and-resume cycle."""
    lines = ["| job | kills | kill time (s) | passed | failed | mean s |", "|---|---|---|---|---|---|"]
    for r in rows:
        span = f"{min(r.kill_times):.2f}-{max(r.kill_times):.2f}" if r.kill_times else "-"
        mean = f"{statistics.mean(r.seconds):.1f}" if r.seconds else "-"
        lines.append(f"| {r.kind} | {len(r.kill_times)} | {span} | {r.passed} | {r.failed} | {mean} |")
    return lines


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=50, help="kill-and-resume cycles per job kind")
    ap.add_argument("--kinds", default=",".join(KINDS), help="comma list of gen, train, eval")
    ap.add_argument("--seed", type=int, default=None, help="the kill times' RNG seed (default: drawn, printed)")
    ap.add_argument("--probes", action="store_true", help="run the bad-input probes instead of the kills")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if args.probes:
        with tempfile.TemporaryDirectory(prefix="midas-probes-") as tmp:
            lines, failures = probe_table(Path(tmp))
        print("\n".join(lines))
        for failure in failures:
            print(f"FAILED {failure}")
        return 1 if failures else 0
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown or args.kills < 1:
        ap.error(f"--kinds takes {','.join(KINDS)} (got {unknown}) and --kills >= 1")
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**32)
    print(f"fault matrix: seed {seed}, {args.kills} kills per job kind", flush=True)
    rng = random.Random(seed)
    rows = []
    with tempfile.TemporaryDirectory(prefix="midas-fault-matrix-") as tmp:
        root = Path(tmp)
        for job in make_jobs(root, kinds):
            rows.append(run_kind(job, root, args.kills, rng))
            print(table(rows[-1:])[-1], flush=True)
    print("\n".join(table(rows)))
    for r in rows:
        for failure in r.failures:
            print(f"FAILED {failure}")
    return 1 if any(r.failed for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
