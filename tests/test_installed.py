"""midas as a user gets it from pip: the wheel built from this checkout, installed into a fresh venv outside the
checkout, run from a folder that is not a checkout. It catches what an editable install hides: package data left
out of the wheel (the view page's script), code that reads files relative to the checkout, and commands that say
nothing when the checkout's folders are not there.

Nothing is downloaded: the wheel is built without build isolation and installed without dependencies, and the
venv sees the dependencies of the interpreter running the tests through a .pth line (a path line only: that
interpreter's own editable midas is not on it)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import pytest

from midas.experiments.release import RELEASE_DIR

REPO = Path(__file__).parents[1]
CHECKPOINT = REPO / RELEASE_DIR

pytestmark = pytest.mark.slow


def _run(cmd: list[str], cwd: Path, env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    """(the venv's bin folder, an environment without this checkout on PYTHONPATH, seconds per step)."""
    root = tmp_path_factory.mktemp("installed")
    seconds = {}
    t0 = time.time()
    source = root / "source"  # what the sdist holds, copied: an in-tree build would leave build/ in the checkout
    shutil.copytree(REPO / "src", source / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    build = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                  "-w", str(root / "dist"), str(source)], cwd=root, env=dict(os.environ))  # fmt: skip
    assert build.returncode == 0, build.stderr
    wheel = next((root / "dist").glob("midas_robot-*.whl"))
    seconds["build wheel"] = time.time() - t0
    t0 = time.time()
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    site = next((venv / "lib").glob("python3*/site-packages"))
    (site / "deps-of-the-test-interpreter.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    install = _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q",
                    "--no-deps", str(wheel)], cwd=root, env=env)  # fmt: skip
    assert install.returncode == 0, install.stderr
    seconds["venv + install"] = time.time() - t0
    return venv / "bin", env, seconds


def test_the_installed_wheel_runs_outside_a_checkout(installed: tuple[Path, dict, dict], tmp_path: Path) -> None:
    bin_dir, env, seconds = installed
    midas = str(bin_dir / "midas")
    where = _run([str(bin_dir / "python"), "-c", "import midas; print(midas.__file__)"], tmp_path, env)
    assert str(bin_dir.parent) in where.stdout, where  # the wheel's midas, not this checkout's

    def step(name: str, *args: str, ok: bool = True) -> subprocess.CompletedProcess:
        t0 = time.time()
        r = _run([midas, *args], tmp_path, env)
        seconds[name] = time.time() - t0
        assert (r.returncode == 0) == ok, f"{name}: rc {r.returncode}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        return r

    assert step("--version", "--version").stdout.startswith("midas ")
    assert "success" in step("bench run", "bench", "run", "--tasks", "T1", "--episodes-per-task", "2").stdout
    oracle = tmp_path / "oracle"
    step("eval oracle", "eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1,T9",
         "--episodes-per-task", "2", "--workers", "1", "--quiet", "--out", str(oracle))  # fmt: skip
    assert (oracle / "results.json").is_file() and list((oracle / "videos").glob("*.gif"))
    if CHECKPOINT.is_dir():
        step("eval checkpoint", "eval", "--checkpoint", str(CHECKPOINT), "--partition", "L1", "--tasks", "T1",
             "--episodes-per-task", "2", "--workers", "1", "--quiet", "--out", str(tmp_path / "ckpt"))  # fmt: skip
        assert (tmp_path / "ckpt" / "results.json").is_file()
    # the page's script and styles are package data: the page is whole only if the wheel carries them
    step("view", "view", str(oracle), "--out", str(tmp_path / "site"), "--prompts", "1")
    page = (tmp_path / "site" / "index.html").read_text()
    assert "function episodeRows" in page and "tr.task-row" in page
    # outside a checkout `experiment` names where it looked, and the environment variable points it elsewhere
    r = step("experiment list (no checkout)", "experiment", "list", ok=False)
    assert r.returncode == 2 and f"no experiments at {tmp_path / 'experiments'}" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "MIDAS_EXPERIMENTS" in r.stderr
    t0 = time.time()
    r = _run([midas, "experiment", "list"], tmp_path, dict(env, MIDAS_EXPERIMENTS=str(REPO / "experiments")))
    seconds["experiment list (MIDAS_EXPERIMENTS)"] = time.time() - t0
    assert r.returncode == 0 and "full_midas_pretrain_inject" in r.stdout
    print("seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in seconds.items()))
