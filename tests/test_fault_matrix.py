"""benchmarks/fault_matrix.py: its comparisons see the differences a broken resume would make and ignore what
only measures time (fast), and the matrix itself passes at 2 kills per job kind (slow)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

import benchmarks.fault_matrix as fm


def _dataset(folder: Path, shards: list[list[tuple[str, int, np.ndarray]]], counts: dict[str, int]) -> Path:
    folder.mkdir()
    for i, trajectories in enumerate(shards):
        with h5py.File(folder / f"shard-{i}.h5", "w") as f:
            for j, (task, seed, actions) in enumerate(trajectories):
                g = f.create_group(f"traj_{j:06d}")
                g.attrs.update(task=task, seed=seed, prompt="Put the {a} into the {b}.")
                g.create_dataset("actions/pose0_position", data=actions)
    (folder / "manifest.json").write_text(json.dumps({"counts": counts}))
    return folder


def test_generation_compares_trajectories_by_content_not_by_shard(tmp_path):
    a0, a1 = np.zeros((1, 2), np.float32), np.ones((1, 2), np.float32)
    ref = _dataset(tmp_path / "ref", [[("rotate", 0, a0), ("rotate", 1, a1)]], {"rotate": 2})
    resharded = _dataset(tmp_path / "resharded", [[("rotate", 1, a1)], [("rotate", 0, a0)]], {"rotate": 2})
    assert fm.diff_generation(ref, resharded) == []
    changed = _dataset(tmp_path / "changed", [[("rotate", 0, a0), ("rotate", 1, a1 * 2)]], {"rotate": 2})
    assert fm.diff_generation(ref, changed) == ["trajectory ('rotate', 1): actions/pose0_position differs"]
    retyped = _dataset(tmp_path / "retyped", [[("rotate", 0, a0.astype(np.float64)), ("rotate", 1, a1)]], {"rotate": 2})
    assert fm.diff_generation(ref, retyped) == ["trajectory ('rotate', 0): actions/pose0_position differs"]
    short = _dataset(tmp_path / "short", [[("rotate", 0, a0)]], {"rotate": 1})
    assert fm.diff_generation(ref, short) == [
        "trajectory ('rotate', 1) only in the reference",
        "manifest counts {'rotate': 2} vs {'rotate': 1}",
    ]


def test_evaluation_ignores_timing_only():
    results = {
        "settings": {"policy": "random", "started": "t0"},
        "timing": {"wall_seconds": 1.0},
        "tasks": [{"success_pct": 50.0}],
        "episodes": [{"seed": 1, "success": True, "seconds": 0.1, "cpu_seconds": 0.1, "policy_cpu_seconds": 0}],
    }
    other = copy.deepcopy(results)
    other["settings"]["started"], other["timing"]["wall_seconds"] = "t1", 9.0
    other["episodes"][0].update(seconds=5.0, cpu_seconds=4.0)
    assert fm.without_timing(results) == fm.without_timing(other)
    other["episodes"][0]["success"] = False
    assert fm.without_timing(results) != fm.without_timing(other)


def test_training_compares_weights_bit_for_bit_and_metrics_without_throughput(tmp_path):
    from safetensors.numpy import save_file

    def run(name: str, weight: np.ndarray, loss: float, rate: float) -> Path:
        folder = tmp_path / name
        (folder / "finetune" / "final").mkdir(parents=True)
        save_file({"w": weight}, folder / "finetune" / "final" / "model.safetensors")
        (folder / "metrics.jsonl").write_text(
            json.dumps({"stage": "finetune", "step": 1, "loss": loss, "samples_per_s": rate}) + "\n"
        )
        return folder

    w = np.arange(4, dtype=np.float32)
    ref = run("ref", w, 0.5, 10.0)
    assert fm.diff_training(ref, run("slower", w, 0.5, 3.0)) == []
    nudged = w.copy()
    nudged[3] = np.nextafter(nudged[3], np.float32(4))  # one unit in the last place
    assert fm.diff_training(ref, run("nudged", nudged, 0.5, 10.0)) == ["finetune/final/model.safetensors: w differs"]
    assert fm.diff_training(ref, run("loss", w, 0.25, 10.0)) == ["metrics.jsonl differs from record 1 (1 vs 1 records)"]


def test_the_table_reports_range_counts_and_mean():
    row = fm.Row("eval", kill_times=[0.5, 2.0], passed=1, failed=1, seconds=[3.0, 5.0])
    assert fm.table([row])[-1] == "| eval | 2 | 0.50-2.00 | 1 | 1 | 4.0 |"


@pytest.mark.slow
def test_every_job_kind_survives_kill_9_at_random_moments(capsys):
    assert fm.main(["--kills", "2", "--seed", "20"]) == 0
    out = capsys.readouterr().out
    assert "seed 20" in out and all(f"| {kind} | 2 |" in out for kind in fm.KINDS)


def test_the_probes_are_named_once_with_a_documented_exit_code():
    names = [p.name for p in fm.PROBES]
    assert len(names) == len(set(names)) and all(p.code in (2, 3, 5) and p.line for p in fm.PROBES)
    docs = (Path(__file__).parents[1] / "docs" / "reliability.md").read_text()
    assert all(f"| {name} | " in docs for name in names)  # the table there lists every probe


@pytest.mark.slow
def test_every_probe_gives_its_one_line_and_exit_code(capsys):
    assert fm.main(["--probes"]) == 0
    assert "FAILED" not in capsys.readouterr().out
