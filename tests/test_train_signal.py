"""SIGTERM (a scheduler's pre-emption) during training: a checkpoint is saved at the step reached and named,
the exit code is 128 + 15, and `midas train --resume` continues from exactly that step."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

from test_train_helpers import kill_after_step_code, tiny_train_config, write_tiny_dataset


def test_sigterm_saves_a_checkpoint_and_resume_continues_from_it(tmp_path):
    data = write_tiny_dataset(tmp_path / "data")
    # Periodic checkpoints far apart, so the one found after the signal can only be the signal's.
    cfg = tiny_train_config(
        data,
        tmp_path / "run",
        pretrain_steps=100_000,
        finetune_steps=2,
        log={"checkpoint_every": 50_000, "eval_every": 50_000},
    )
    cfg.save(tmp_path / "cfg.json")
    cmd = [sys.executable, "-m", "midas", "train", "--config", str(tmp_path / "cfg.json")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = tmp_path / "run" / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while not (metrics.is_file() and metrics.read_text().strip()):  # the first step is done
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1][-3000:]
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err[-3000:]
    found = re.search(
        r"midas train: SIGTERM: saved checkpoint (\S+) at pretrain step (\d+)/100000; continue with "
        r"--resume",
        err,
    )
    assert found, err[-3000:]
    step = int(found.group(2))
    assert os.path.isdir(found.group(1)) and found.group(1).endswith(f"step_{step:08d}")

    main = "import sys; from midas.cli import main; sys.exit(main(sys.argv[1:]))"
    again = subprocess.run(
        [sys.executable, "-c", kill_after_step_code(step + 1) + main, *cmd[3:], "--resume"],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert again.returncode == -signal.SIGKILL, again.stderr[-3000:]  # stopped by the test hook one step later
    assert f"resuming pretrain at step {step} from {found.group(1)}" in again.stderr
