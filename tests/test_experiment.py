"""`midas experiment`: configs resolve to valid training configs at the CPU scale, data directories are shared
exactly when the data is the same, and the report puts rows of one group side by side."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from midas import experiment
from midas.evaluate.results import SCHEMA
from midas.experiment import ROOT, data_dir, data_section, experiment_names, load_experiment, report, train_config
from midas.train.loop import plan_stages

REPO_EXPERIMENTS = Path(__file__).resolve().parents[1] / ROOT


def test_unknown_experiment_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid experiments: .*midas_pretrain"):
        load_experiment("midas_pretrian", REPO_EXPERIMENTS)


@pytest.mark.parametrize("name", experiment_names(REPO_EXPERIMENTS))
def test_every_committed_experiment_fits_the_shared_scale(name: str) -> None:
    """Each row's overrides apply cleanly, and no stage runs longer than the scale's longest stage: a default
    left in place (e.g. the paper's 25790 two-step pretraining steps) would turn a 30-minute row into a day."""
    scale, exp = load_experiment(name, REPO_EXPERIMENTS)
    config = train_config(name, REPO_EXPERIMENTS)
    budget = max(scale["train"]["pretrain"]["steps"], scale["train"]["finetune"]["steps"])
    assert all(stage.steps <= budget for stage in plan_stages(config)), [(s.name, s.steps) for s in plan_stages(config)]
    assert config.out == str(REPO_EXPERIMENTS / "runs" / name)
    assert Path(config.data.path) == data_dir(data_section(scale, exp), REPO_EXPERIMENTS)


def test_rows_share_data_unless_their_data_section_differs() -> None:
    scale, pre = load_experiment("midas_pretrain", REPO_EXPERIMENTS)
    _, vima = load_experiment("vima", REPO_EXPERIMENTS)
    _, icl = load_experiment("icl_modified_ft", REPO_EXPERIMENTS)
    assert data_dir(data_section(scale, pre)) == data_dir(data_section(scale, vima))
    icl_data = data_section(scale, icl)
    assert "follow_motion" in icl_data["tasks"] and icl_data["episodes_per_task"] == scale["data"]["episodes_per_task"]
    assert data_dir(icl_data) != data_dir(data_section(scale, pre))


def test_a_misspelt_data_key_is_refused_not_ignored() -> None:
    scale, _ = load_experiment("midas_pretrain", REPO_EXPERIMENTS)
    with pytest.raises(ValueError, match=r"unknown data keys \['task'\]"):
        data_section(scale, {"data": {"task": ["rotate"]}})


def _results(group: str, cells: list[tuple[int, str, float]]) -> dict:
    return {"schema": SCHEMA, "tasks": [
        {"group": group, "task": task, "task_number": n, "success_pct": pct, "ci95_pct": [pct - 5, pct + 5]}
        for n, task, pct in cells]}


def test_report_has_one_table_per_group_with_the_paper_row(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(yaml.safe_dump({"data": {"tasks": ["rotate"]}, "train": {}}))
    rows = {"a": ("MIDAS w/ Pretrain", _results("L1", [(1, "visual_manipulation", 40.0), (3, "rotate", 60.0)])),
            "b": ("VIMA", _results("L1", [(1, "visual_manipulation", 10.0)])),
            "c": ("ICL MIDAS", _results("icl", [(10, "follow_motion", 20.0)])),
            "d": (None, None)}  # configured, never run: not in the report
    for name, (paper_row, results) in rows.items():
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"paper_row": paper_row, "overrides": []}))
        if results:
            (tmp_path / "results" / name).mkdir(parents=True)
            (tmp_path / "results" / name / "results.json").write_text(json.dumps(results))
    text = report(tmp_path).read_text()
    l1, icl = text.split("## L1")[1].split("## icl")
    assert "| a | 40 [35, 45] | 60 [55, 65] | 50.0 | 97.8 |" in l1
    assert "| b | 10 [5, 15] | - | 10.0 | 87.2 |" in l1
    assert "| c | 20 [15, 25] | 20.0 | 36.2 |" in icl and "| c |" not in l1
    assert "| d |" not in text


def test_a_queue_checks_every_row_before_running_the_first(monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[str] = []
    monkeypatch.setattr(experiment, "run_experiment", lambda name, root: ran.append(name))
    with pytest.raises(ValueError, match="unknown experiment 'midas_pretrian'"):
        experiment.run_experiments(["midas_pretrain", "midas_pretrian"], REPO_EXPERIMENTS)
    assert ran == []
    experiment.run_experiments(["midas_pretrain", "vima"], REPO_EXPERIMENTS)
    assert ran == ["midas_pretrain", "vima"]
