"""The training process's heap (midas.train.memory): `allocator: jemalloc` restarts the command on jemalloc where
the library is installed, says so in one line where it is not, and trains the same values as the system heap."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_train_helpers import tiny_train_config, write_tiny_dataset

from midas.train import memory
from midas.train.config import ALLOCATORS, TrainConfig, apply_overrides

HAS_JEMALLOC = memory.find_jemalloc() is not None and sys.platform.startswith("linux")
needs_jemalloc = pytest.mark.skipif(not HAS_JEMALLOC, reason="no jemalloc library here (apt-get install libjemalloc2)")
PRINT_ALLOCATOR = "from midas.train.memory import allocator_in_use; print(allocator_in_use())"


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", memory.RESTARTED_ENV)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**clean, **env})


@needs_jemalloc
def test_jemalloc_restarts_the_command_with_jemalloc_loaded():
    start = (
        "import sys; from midas.train.memory import exec_with_allocator, allocator_in_use; "
        f"print(allocator_in_use(), flush=True); exec_with_allocator('jemalloc', [sys.executable, '-c', {PRINT_ALLOCATOR!r}])"
    )
    done = _python(start)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["system", "jemalloc"]  # the same process image, restarted on jemalloc


def test_without_the_library_or_after_a_restart_it_says_so_and_goes_on(monkeypatch, capsys):
    monkeypatch.setattr(memory, "allocator_in_use", lambda: "system")
    monkeypatch.setattr(os, "execve", lambda *a: pytest.fail("restarted"))
    monkeypatch.setattr(memory, "find_jemalloc", lambda: None)
    memory.exec_with_allocator("jemalloc")
    assert "jemalloc not found (Debian/Ubuntu: apt-get install libjemalloc2)" in capsys.readouterr().err
    monkeypatch.setattr(memory, "find_jemalloc", lambda: "libjemalloc.so.2")
    monkeypatch.setenv(memory.RESTARTED_ENV, "1")  # the loader ignored the preload: no restart loop
    memory.exec_with_allocator("jemalloc")
    assert "jemalloc did not load; running on the system allocator" in capsys.readouterr().err
    memory.exec_with_allocator("system")
    assert capsys.readouterr().err == ""


def test_the_allocator_is_a_checked_choice():
    assert ALLOCATORS == ("system", "jemalloc") and TrainConfig().allocator == "system"
    with pytest.raises(ValueError, match="allocator"):
        TrainConfig.from_dict(apply_overrides({}, ["allocator=tcmalloc"]))


@needs_jemalloc
@pytest.mark.slow
def test_training_on_jemalloc_logs_the_same_losses_bit_for_bit(tmp_path: Path):
    """What `allocator` may not change: a tiny fp32 run's every logged loss on either heap."""
    tests = Path(__file__).parent
    code = (
        f"import json, sys; sys.path.insert(0, {str(tests)!r})\n"
        "from test_train_helpers import tiny_train_config, write_tiny_dataset\n"
        "from midas.train import train\n"
        "out = sys.argv[1]\n"
        "train(tiny_train_config(write_tiny_dataset(out + '/data'), out + '/run', pretrain_steps=3, finetune_steps=3))"
    )
    runs = {}
    for name, env in (("system", {}), ("jemalloc", {"LD_PRELOAD": memory.find_jemalloc()})):
        out = tmp_path / name
        clean = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
        done = subprocess.run(
            [sys.executable, "-c", code, str(out)], capture_output=True, text=True, env={**clean, **env}
        )
        assert done.returncode == 0, done.stderr
        assert f"allocator {name}" in done.stderr  # the trainer's start line names the heap it runs on
        runs[name] = [
            (r["stage"], r["step"], r.get("loss"), r.get("val_loss"))
            for r in map(json.loads, (out / "run" / "metrics.jsonl").read_text().splitlines())
        ]
    assert runs["system"] == runs["jemalloc"] and len(runs["system"]) >= 6


@needs_jemalloc
@pytest.mark.slow
def test_midas_train_with_allocator_jemalloc_runs_on_jemalloc(tmp_path: Path):
    """The CLI restarts itself (its own command line, via sys.orig_argv) before training starts."""
    config = tiny_train_config(write_tiny_dataset(tmp_path / "data"), tmp_path / "run", 2, 2)
    config.save(tmp_path / "config.json")
    clean = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", memory.RESTARTED_ENV)}
    command = [sys.executable, "-m", "midas", "train", "--config", str(tmp_path / "config.json")]
    done = subprocess.run([*command, "--override", "allocator=jemalloc"], capture_output=True, text=True, env=clean)
    assert done.returncode == 0, done.stderr
    assert "allocator jemalloc" in done.stderr and (tmp_path / "run" / "finetune" / "final").is_dir()
