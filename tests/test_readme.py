"""Every command in README.md runs, in a scratch folder at tiny sizes, and exits 0. Commands are read from the
README itself, so a new or changed line is covered (or must be named in SKIP with the reason) the day it lands."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# Commands too long or needing what a test machine lacks, each with the reason.
SKIP = {
    "make demo": "the 9-minute main job; its parts run below at tiny sizes",
    "make test": "the suite this test belongs to",
    "midas experiment run midas_pretrain": "a 25-minute row; tests/test_experiment.py runs one with a tiny scale",
    "midas experiment run size_4M size_9M": "as above",
    "midas experiment run full_midas_pretrain_inject": "the 70-minute full-suite row; tests/test_experiment.py covers it",
    "midas experiment release full_midas_pretrain_inject": "needs that row's run; tests/test_release.py releases a stand-in",
    "midas data import-vima": "needs the released VIMA data (tests/test_data_import.py converts a synthetic copy)",
    "torchrun": "needs several processes and minutes (tests/test_train_ddp.py)",
}
# README sizes -> tiny ones; applied to the command text before it runs.
TINY = [
    (r"--episodes-per-task \d+", "--episodes-per-task 1"),
    (r"--partition all", "--partition L1 --tasks T1"),
    (r"--workers \d+", "--workers 1"),
    (r" --out reports/bench", " --out reports/bench --videos 0"),
]
TINY_CONFIG = """
out: runs/x
threads: 1
precision: fp32
data: {path: data/train, workers: 0}
policy: {embed_dim: 32, n_layers: 1, n_heads: 2, prompt_encoder: none}
optim: {batch_size: 1}
pretrain: {steps: 1}
finetune: {steps: 1}
log: {tensorboard: false, progress: false, eval_every: 1, checkpoint_every: 1}
"""


def readme_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", text, re.DOTALL)
    lines = [ln.split("  #")[0].strip() for b in blocks for ln in b.splitlines()]
    return [ln.replace(".venv/bin/", "") for ln in lines if ln]


def readme_python() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), re.DOTALL)


@pytest.mark.slow
def test_every_readme_command_runs_at_tiny_sizes(tmp_path):
    shutil.copytree(REPO / "experiments", tmp_path / "experiments", ignore=shutil.ignore_patterns("data", "runs"))
    (tmp_path / "my_run.yaml").write_text(TINY_CONFIG)
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    }
    ran, failures = [], []
    for cmd in readme_commands():
        if any(cmd.startswith(s) for s in SKIP):
            continue
        for pattern, tiny in TINY:
            cmd = re.sub(pattern, tiny, cmd)
        if cmd.startswith("midas compare") and (tmp_path / "results" / "x").is_dir():  # a second folder to compare
            shutil.copytree(tmp_path / "results" / "x", tmp_path / "results" / "y", dirs_exist_ok=True)
        proc = subprocess.run(
            cmd, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600, check=False
        )
        ran.append(cmd)
        if proc.returncode != 0:
            failures.append(f"{cmd}: exit {proc.returncode}\n{proc.stderr[-1500:]}")
    for code in readme_python():
        proc = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        ran.append("python: " + code.splitlines()[0])
        if proc.returncode != 0:
            failures.append(f"README python block: exit {proc.returncode}\n{proc.stderr[-1500:]}")
    assert not failures, "\n\n".join(failures)
    assert any(c.startswith("midas train") for c in ran) and any(c.startswith("midas eval") for c in ran), ran
