"""Training faults a user meets (issue 20): each gives one clear line with the exit code of its kind and a way
back. Damaged checkpoints are caught by their checksums and resume falls back to the previous one; a torn
metrics line is dropped; nonsense config values and YAML syntax errors name the key or the file; a held lock, a
full disk or an exhausted GPU are environment failures (exit 5); cosmetic config changes do not block a resume."""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
from pathlib import Path

import pytest
import torch
from safetensors import SafetensorError
from test_train_helpers import tiny_train_config, write_tiny_dataset

from midas.cli import main
from midas.errors import ConfigError, EnvironmentFault, exit_code
from midas.files import CHECKSUMS_NAME, LOCK_NAME
from midas.train import TrainConfig, train
from midas.train import checkpoint as ckpt
from midas.train.config import apply_overrides


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> str:
    return write_tiny_dataset(tmp_path_factory.mktemp("data"))


@pytest.fixture(scope="module")
def finished(data, tmp_path_factory) -> Path:
    """A finished 6-step pretraining run: step_00000002, step_00000004, final and best. Tests copy it."""
    out = tmp_path_factory.mktemp("finished") / "run"
    train(_config(data, out))
    return out


def _config(data_path: str, out: Path, **sections) -> TrainConfig:
    return tiny_train_config(data_path, out, pretrain_steps=6, finetune=dict(enabled=False), **sections)


def _copy(run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(run, dst)
    return dst


def _records(out: Path) -> list[dict]:
    """metrics.jsonl without the throughput fields, which differ between any two runs."""
    records = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines() if ln.strip()]
    return [{k: v for k, v in r.items() if k not in ("samples_per_s", "data_wait_frac")} for r in records]


def _flip_byte(path: Path, offset_from_end: int = 10) -> None:
    raw = bytearray(path.read_bytes())
    raw[-offset_from_end] ^= 0xFF
    path.write_bytes(bytes(raw))


def _cli(cfg: TrainConfig, tmp_path: Path, *extra: str) -> list[str]:
    path = tmp_path / "cfg.json"
    cfg.save(path)
    return ["train", "--config", str(path), *extra]


def _one_error_line(capsys, alone: bool = False) -> str:
    """The one error line on stderr; `alone`: and nothing else there (a failure before any work started)."""
    err = capsys.readouterr().err.strip()
    lines = [ln for ln in err.splitlines() if ": error: " in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not alone or len(err.splitlines()) == 1, err
    return lines[0]


# ------------------------------------------------------------------------------------- 1. checksums


def test_checkpoints_record_the_sha256_of_every_file_and_a_flipped_byte_is_named(finished, tmp_path):
    run = _copy(finished, tmp_path)
    final = run / "pretrain" / "final"
    state = json.loads((final / ckpt.STATE_JSON).read_text())
    assert set(state[ckpt.SHA256]) == {*ckpt.REQUIRED, CHECKSUMS_NAME}
    assert ckpt.verify_checkpoint(final)["progress"]["step"] == 6
    _flip_byte(final / "model.safetensors")
    with pytest.raises(ckpt.CheckpointError, match=r"final is damaged: model\.safetensors does not match the sha256"):
        ckpt.verify_checkpoint(final)
    step4 = run / "pretrain" / "step_00000004"
    state = json.loads((step4 / ckpt.STATE_JSON).read_text())
    state["progress"]["step"] = 5  # a flipped digit in the JSON itself
    (step4 / ckpt.STATE_JSON).write_text(json.dumps(state))
    with pytest.raises(ckpt.CheckpointError, match="trainer_state.json does not match its sha256"):
        ckpt.verify_checkpoint(step4)


def test_the_pre_check_sees_a_flipped_byte_in_a_prompt_by_default(data, tmp_path):
    """A prompt is an HDF5 attribute with no fletcher32: the shard sha256 (on by default) names the change. With it
    off, the HDF5 1.10 object headers shards are written with (issue 39) carry checksums of their own, so the
    edited header is refused as unreadable instead of a changed prompt being read."""
    copy = tmp_path / "data"
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns(".*lock"))
    shard = sorted(copy.glob("*.h5"))[0]
    raw = shard.read_bytes()
    at = raw.index(b"Put the ") if b"Put the " in raw else raw.index(b"{")
    shard.write_bytes(raw[:at] + bytes([raw[at] ^ 0x20]) + raw[at + 1 :])  # same length: sizes still match
    from midas.data.format import DatasetError

    with pytest.raises(DatasetError, match=f"{shard.name}: sha256 does not match the manifest"):
        train(_config(str(copy), tmp_path / "run"))
    assert not (tmp_path / "run" / "pretrain").exists()
    with pytest.raises(DatasetError, match=f"{shard.name}: unreadable"):
        train(_config(str(copy), tmp_path / "unchecked", data=dict(validate_checksums=False)))


def test_checkpoints_without_checksums_still_load_and_truncation_is_still_caught(finished, tmp_path):
    """Checkpoints written before checksums existed: structural checks only."""
    run = _copy(finished, tmp_path)
    cfg = _config(_config_data(finished), run)
    for name in ("final", "step_00000004"):
        path = run / "pretrain" / name
        state = json.loads((path / ckpt.STATE_JSON).read_text())
        del state[ckpt.SHA256]
        (path / ckpt.STATE_JSON).write_text(json.dumps(state))
    from midas.policy.model import Policy

    policy = Policy(cfg.policy)
    opt = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=cfg.optim.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: 1.0)
    assert ckpt.load_checkpoint(run / "pretrain" / "final", policy, opt, sched).step == 6
    tensors = run / "pretrain" / "step_00000004" / ckpt.STATE_TENSORS
    tensors.write_bytes(tensors.read_bytes()[:-100])
    with pytest.raises(ckpt.CheckpointError, match="step_00000004 is damaged: trainer_state.safetensors"):
        ckpt.load_checkpoint(run / "pretrain" / "step_00000004", policy, opt, sched)


def _config_data(run: Path) -> str:
    return json.loads((run / "train_config.json").read_text())["data"]["path"]


# ---------------------------------------------------------------------------------- 2. resume falls back


def test_resume_skips_damaged_checkpoints_and_reproduces_the_run(finished, tmp_path, capsys):
    run = _copy(finished, tmp_path)
    reference = _records(run)
    final = run / "pretrain" / "final"
    (final / "model.safetensors").write_bytes((final / "model.safetensors").read_bytes()[:500])  # cut short
    _flip_byte(run / "pretrain" / "step_00000004" / ckpt.STATE_TENSORS)
    cfg = _config(_config_data(finished), run)
    assert train(cfg, resume=True) == final
    err = capsys.readouterr().err
    assert f"midas train: checkpoint {final} is damaged: model.safetensors" in err
    assert (
        f"checkpoint {run / 'pretrain' / 'step_00000004'} is damaged: trainer_state.safetensors does not match "
        "the sha256 recorded when it was saved; resuming from step_00000002"
    ) in err
    assert "resuming pretrain at step 2" in err
    assert _records(run) == reference  # the redone steps 3-6 are the same steps
    assert ckpt.verify_checkpoint(final)["progress"]["done"]


def test_resume_with_every_checkpoint_damaged_names_the_folder(finished, tmp_path, capsys):
    run = _copy(finished, tmp_path)
    stage = run / "pretrain"
    for path in ckpt.checkpoints(stage):
        (path / ckpt.STATE_JSON).write_text('{"progress": {"st')
    assert main(_cli(_config(_config_data(finished), run), tmp_path, "--resume")) == 3
    line = _one_error_line(capsys, alone=True)
    assert line.startswith(
        f"midas train: error: no usable checkpoint in {stage}: checkpoint {stage / 'final'} is "
        "damaged: trainer_state.json is not valid JSON"
    )
    assert f"move {stage} away" in line


def test_a_failed_save_leaves_no_folder_that_looks_like_a_checkpoint(data, tmp_path, monkeypatch, capsys):
    """A full disk while saving: exit 5 naming the folder, its temp dir removed, earlier checkpoints kept."""
    real = ckpt.save_file
    calls = []

    def full_on_second_save(tensors, path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 2:
            raise SafetensorError("Error while serializing: I/O error: No space left on device (os error 28)")
        return real(tensors, path, *args, **kwargs)

    monkeypatch.setattr(ckpt, "save_file", full_on_second_save)
    out = tmp_path / "run"
    assert main(_cli(_config(data, out), tmp_path)) == 5
    line = _one_error_line(capsys)
    assert line.startswith(
        f"midas train: error: disk full writing {out / 'pretrain' / 'step_00000004.tmp'}; free space"
    )
    assert sorted(p.name for p in (out / "pretrain").iterdir()) == ["best", "step_00000002"]
    monkeypatch.setattr(ckpt, "save_file", real)
    assert main(_cli(_config(data, out), tmp_path, "--resume")) == 0


def test_writing_names_the_file_in_a_full_disk_error(tmp_path):
    target = tmp_path / "metrics.jsonl"
    with pytest.raises(OSError) as caught, ckpt.writing(target):
        raise OSError(errno.ENOSPC, "No space left on device")  # what file.write raises: no file name
    assert caught.value.filename == str(target) and exit_code(caught.value) == 5
    with pytest.raises(SafetensorError), ckpt.writing(target):
        raise SafetensorError("invalid header")  # not an OS error: left as it is


# --------------------------------------------------------------------------------- 3. torn metrics line


def test_a_torn_last_metrics_line_is_dropped_with_a_warning(finished, tmp_path, capsys):
    run = _copy(finished, tmp_path)
    reference = _records(run)
    shutil.rmtree(run / "pretrain" / "final")  # as if killed after step 4 ...
    metrics = run / "metrics.jsonl"
    with metrics.open("a") as f:
        f.write('{"stage": "pretrain", "step": 7, "lo')  # ... mid-way through writing a record
    train(_config(_config_data(finished), run), resume=True)
    err = capsys.readouterr().err
    lines = metrics.read_text().splitlines()
    assert f"midas train: {metrics}: dropped line(s) {len(reference) + 1}, not a complete record" in err
    assert _records(run) == reference and all(json.loads(ln) for ln in lines)


# -------------------------------------------------------------------------------- 4-5. bad config input


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["optim.lr=-1"], "optim.lr must be > 0 and <= 10, got -1"),
        (["threads=1000000"], "threads must be <= 1024, got 1000000"),
        (["pretrain.steps=0"], "pretrain.steps must be >= 1, got 0"),
        (["finetune.steps=-5"], "finetune.steps must be >= 1, got -5"),
        (["optim.batch_size=0"], "optim.batch_size must be >= 1, got 0"),
        (["optim.warmup_fraction=1"], r"optim.warmup_fraction must be in \[0, 1\), got 1"),
        (["data.val_fraction=1.5"], r"data.val_fraction must be in \[0, 1\), got 1.5"),
        (["optim.min_lr=0.1"], r"optim.min_lr must be in \[0, optim.lr=0.0001\], got 0.1"),
        (["optim.betas=[0.9, 1.0]"], r"optim.betas\[1\] must be in \[0, 1\), got 1"),
        (["optim.grad_clip=0"], "optim.grad_clip must be > 0"),
        (["log.log_every=0"], "log.log_every must be >= 1, got 0"),
        (["log.keep_last=0"], "log.keep_last must be >= 1, got 0"),
        (["pretrain.color_jitter=2"], r"pretrain.color_jitter must be in \[0, 1\], got 2"),
        (["data.tasks=[]"], "data.tasks is an empty list"),
        (["pretrain.enabled=false", "finetune.enabled=false"], "nothing to train"),
        (["finetune.init=runs/x/pretrain/final"], "finetune.init is used only when pretraining is off"),
    ],
)
def test_nonsense_values_are_refused_naming_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig.from_dict(apply_overrides(TrainConfig().to_dict(), overrides))


def test_disabled_stages_need_no_steps_and_the_defaults_pass():
    TrainConfig().validate()
    TrainConfig.from_dict(apply_overrides(TrainConfig().to_dict(), ["finetune.enabled=false", "finetune.steps=0"]))


@pytest.mark.parametrize(
    "override, message",
    [
        ("optim.lr=-1", "midas train: error: optim.lr must be > 0 and <= 10, got -1"),
        ("pretrain.steps=0", "midas train: error: pretrain.steps must be >= 1, got 0"),
    ],
)
def test_cli_refuses_a_bad_value_before_any_work(data, tmp_path, capsys, override, message):
    out = tmp_path / "run"
    assert main(_cli(_config(data, out), tmp_path, "--override", override)) == 2
    assert _one_error_line(capsys, alone=True) == message
    assert not out.exists()


@pytest.mark.parametrize(
    "override, message",
    [
        ("data.tasks=[nope]", "midas train: error: data.tasks ['nope'] not in dataset"),
        ("data.exclude_tasks=[rearrange,rotate]", "midas train: error: no tasks left after data.exclude_tasks="),
        ("optim.batch_size=64", "midas train: error: 11 training trajectories cannot fill one micro-batch of 64"),
    ],
)
def test_a_config_that_does_not_fit_the_dataset_is_bad_input(data, tmp_path, capsys, override, message):
    assert main(_cli(_config(data, tmp_path / "run"), tmp_path, "--override", override)) == 2
    assert _one_error_line(capsys).startswith(message)


def test_a_config_changed_after_construction_is_checked_when_the_run_starts(data, tmp_path):
    cfg = _config(data, tmp_path / "run")
    cfg.optim.lr = -1.0
    with pytest.raises(ConfigError, match="optim.lr must be > 0 and <= 10"):
        train(cfg)
    assert not (tmp_path / "run").exists()


def test_cli_names_the_file_and_line_of_a_yaml_syntax_error(tmp_path, capsys):
    path = tmp_path / "x.yaml"
    path.write_text("seed: 1\noptim: {lr: 1e-3\nlog: {progress: false}\n")
    assert main(["train", "--config", str(path)]) == 2
    assert _one_error_line(capsys, alone=True).startswith(f"midas train: error: {path}: YAML syntax error at line 3: ")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_training_stops_at_the_first_non_finite_gradient_naming_stage_step_and_checkpoint(
    data, tmp_path, capsys, monkeypatch, value
):
    """What optim.lr=10 did at step 14: a NaN gradient norm (and loss). The run stops before the optimizer
    writes it into the weights, with one line, exit 2, and nothing saved after the last good checkpoint."""
    clip, calls = torch.nn.utils.clip_grad_norm_, []

    def poisoned(params, max_norm):
        calls.append(1)
        norm = clip(params, max_norm)
        return torch.full_like(norm, value) if len(calls) == 3 else norm

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", poisoned)
    cfg = _config(data, tmp_path / "run")
    assert main(_cli(cfg, tmp_path)) == 2
    line = _one_error_line(capsys)
    assert f"training diverged: gradient norm is {value} at pretrain step 3/6 (optim.lr=0.003)" in line
    assert f"the last checkpoint is {tmp_path / 'run' / 'pretrain' / 'step_00000002'}" in line
    assert "lower optim.lr" in line
    stage = tmp_path / "run" / "pretrain"
    assert sorted(p.name for p in stage.iterdir()) == ["best", "step_00000002"]
    records = [json.loads(ln) for ln in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records if "loss" in r] == [1, 2]


def test_a_diverging_first_step_says_no_checkpoint_was_saved(data, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", lambda params, max_norm: torch.tensor(float("nan")))
    assert main(_cli(_config(data, tmp_path / "run"), tmp_path)) == 2
    assert "at pretrain step 1/6" in (line := _one_error_line(capsys))
    assert "no checkpoint of this stage was saved" in line


@pytest.mark.parametrize("lr", [".inf", "1e30", ".nan"])
def test_a_non_finite_or_absurd_learning_rate_is_refused(data, tmp_path, capsys, lr):
    cfg = _config(data, tmp_path / "run")
    assert main(_cli(cfg, tmp_path, "--override", f"optim.lr={lr}")) == 2
    assert "optim.lr must be > 0 and <= 10, got" in _one_error_line(capsys, alone=True)
    assert not (tmp_path / "run").exists()


def test_resume_with_nothing_to_resume_says_so(data, tmp_path, capsys):
    cfg = _config(data, tmp_path / "run", pretrain=dict(steps=2))
    train(cfg, resume=True)
    assert f"--resume: no run (nothing to resume) in {tmp_path / 'run'} yet" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["file", "read-only"])
def test_an_out_that_is_a_file_or_unwritable_is_one_line(data, tmp_path, capsys, where):
    out = tmp_path / "afile" if where == "file" else Path("/sys/midas-test-run")
    if where == "file":
        out.write_text("x")
    assert main(_cli(_config(data, out), tmp_path)) == (2 if where == "file" else 5)
    line = _one_error_line(capsys, alone=True)
    assert ("is a file, not a folder" if where == "file" else "point --out at a writable folder") in line


# --------------------------------------------------------------------------------- 6. the environment


def test_another_run_holding_the_lock_is_exit_5_naming_lock_and_pid(data, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242\n")
        assert main(_cli(_config(data, out), tmp_path)) == 5
    finally:
        os.close(fd)
    assert _one_error_line(capsys, alone=True) == (
        f"midas train: error: {out / LOCK_NAME} is held by another "
        "training run (pid 4242); wait for it to finish, or choose "
        "another `out`"
    )
    assert not (out / "pretrain").exists()


def test_running_out_of_gpu_memory_says_what_to_change(data, tmp_path, monkeypatch, capsys):
    from midas.policy.model import Policy

    def oom(*args, **kwargs):
        raise torch.cuda.OutOfMemoryError("CUDA out of memory. Tried to allocate 2.00 GiB")

    monkeypatch.setattr(Policy, "forward", oom)
    assert main(_cli(_config(data, tmp_path / "run"), tmp_path)) == 5
    assert _one_error_line(capsys) == (
        "midas train: error: out of GPU memory in pretrain with micro-batches of 4: "
        "raise optim.grad_accum (the same recipe in smaller micro-batches) or lower "
        "optim.batch_size"
    )
    with pytest.raises(EnvironmentFault):
        train(_config(data, tmp_path / "run2"))


def test_a_loader_worker_killed_by_the_os_is_one_line_and_the_run_resumes(data, tmp_path, monkeypatch, capsys):
    """A DataLoader worker SIGKILLed mid-run (what the OOM killer does): exit 5 with one line saying to resume,
    not torch's traceback; the checkpoint before it is kept and `--resume` finishes the run."""
    import os
    import signal

    from torch.utils.data import get_worker_info

    from midas.data.reader import TrajectoryDataset

    read = TrajectoryDataset.__getitem__
    marker = tmp_path / "killed"

    def dies_once_in_a_worker(self, index):
        if get_worker_info() is not None and get_worker_info().id == 0 and not marker.exists():
            if (tmp_path / "run" / "pretrain").is_dir() and any((tmp_path / "run" / "pretrain").glob("step_*")):
                marker.touch()
                os.kill(os.getpid(), signal.SIGKILL)
        return read(self, index)

    monkeypatch.setattr(TrajectoryDataset, "__getitem__", dies_once_in_a_worker)  # forked workers inherit it
    cfg = _config(data, tmp_path / "run", data=dict(workers=1))
    assert main(_cli(cfg, tmp_path)) == 5
    line = _one_error_line(capsys)
    assert marker.exists() and line.startswith("midas train: error: DataLoader worker (pid")
    assert line.endswith("in pretrain (out of memory? killed by hand?); the last checkpoint is kept: rerun with "
                         "--resume (data.workers=0 reads in this process)")  # fmt: skip
    assert main(_cli(cfg, tmp_path, "--resume")) == 0
    assert (tmp_path / "run" / "pretrain" / "final" / "model.safetensors").is_file()


def test_a_damaged_init_checkpoint_is_named(finished, tmp_path, capsys):
    """`midas finetune --init` from a policy-only folder (like a released checkpoint) cut short."""
    init = tmp_path / "init"
    init.mkdir()
    for name in (*ckpt.POLICY_FILES, CHECKSUMS_NAME):
        shutil.copy2(finished / "pretrain" / "final" / name, init / name)
    model = init / "model.safetensors"
    model.write_bytes(model.read_bytes()[:-64])
    cfg = tiny_train_config(
        _config_data(finished), tmp_path / "ft", pretrain=dict(enabled=False), finetune=dict(steps=2, init=str(init))
    )
    assert main(_cli(cfg, tmp_path)) == 3
    assert _one_error_line(capsys).startswith(f"midas train: error: checkpoint {init} is damaged: model.safetensors")


# ------------------------------------------------------------------------------- 7. cosmetic changes


def test_resume_accepts_cosmetic_changes_and_refuses_real_ones(finished, tmp_path, capsys):
    """The cosmetic changes (config.RESUME_MAY_CHANGE) leave the result bit-identical; a real one is refused."""
    from safetensors.torch import load_file

    run = tmp_path / "moved"
    shutil.copytree(finished, run)  # the run folder moved: `out` differs too
    data = _config_data(finished)
    shutil.rmtree(run / "pretrain" / "final")
    cosmetic = _config(
        data, run, data=dict(workers=1), log=dict(progress=True, log_every=3, checkpoint_every=3, keep_last=3)
    )
    train(cosmetic, resume=True)
    assert "resuming pretrain at step 4" in capsys.readouterr().err
    weights = [load_file(r / "pretrain" / "final" / "model.safetensors") for r in (run, finished)]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[1])
    real = _config(data, run, log=dict(eval_every=3))
    with pytest.raises(ConfigError, match=r"differing fields:\n  log\.eval_every: checkpoint 2 vs requested 3\n"):
        train(real, resume=True)


def test_a_field_added_since_a_checkpoint_counts_as_its_default(tmp_path):
    """A run saved before a field existed resumes under code that has it, as long as the field stays at its
    default (what the older code did); a non-default value is a real change and is refused by name."""
    config = tiny_train_config("data", tmp_path / "run")
    saved = config.to_dict()
    del saved["allocator"], saved["finetune"]["inverse_dynamics_prob"]  # the fields older code did not write
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / ckpt.CONFIG_JSON).write_text(json.dumps(saved))
    ckpt.check_config(tmp_path / "ckpt", config)
    changed = TrainConfig.from_dict(apply_overrides(config.to_dict(), ["finetune.inverse_dynamics_prob=0.25"]))
    with pytest.raises(ConfigError, match=r"finetune\.inverse_dynamics_prob: checkpoint 0\.0 vs requested 0\.25"):
        ckpt.check_config(tmp_path / "ckpt", changed)
    saved["finetune"]["a_removed_field"] = 1
    (tmp_path / "ckpt" / ckpt.CONFIG_JSON).write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"finetune\.a_removed_field: checkpoint 1 vs requested None"):
        ckpt.check_config(tmp_path / "ckpt", config)
