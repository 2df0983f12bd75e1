"""The demo: an experiment on its packaged scale, with its folders under --out; its report's training-curve plot
reads the keys the trainer really writes, the page links it, and the released full-suite checkpoint gets its L1-L4
tables beside the demo's own policy (or one line when absent)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from midas.experiments.demo import (
    RELEASED,
    RELEASED_EPISODES,
    curves_png,
    demo_experiment,
    evaluate_released,
    write_report,
)


def _metrics(run: Path, rows: list[dict]) -> None:
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_curves_use_the_trainer_metric_keys(tmp_path: Path) -> None:
    rows = [{"stage": "pretrain", "step": s, "loss": 4.0 - s / 100, "lr": 1e-4} for s in (10, 20, 30)]
    rows += [{"stage": "finetune", "step": 20, "val_loss": 3.5}]
    _metrics(tmp_path / "run", rows)
    png = curves_png(tmp_path / "run", tmp_path, "2M")
    assert png is not None and png.stat().st_size > 1000


def test_curves_without_losses_are_skipped(tmp_path: Path) -> None:
    _metrics(tmp_path / "run", [{"stage": "finetune", "step": 1, "lr": 1e-4}])
    assert curves_png(tmp_path / "run", tmp_path, "2M") is None


def test_report_tables_every_policy_and_links_the_bar_chart_and_curves(tmp_path: Path) -> None:
    _metrics(tmp_path / "run", [{"stage": "finetune", "step": 1, "loss": 2.0}])
    results = _saved(tmp_path, midas=_results("L1", "rotate", 1), random=_results("L1", "rotate", 0))
    (tmp_path / "eval" / "midas" / "plots").mkdir(parents=True)
    (tmp_path / "eval" / "midas" / "plots" / "L1.png").write_bytes(b"png")
    page = write_report(tmp_path, demo_experiment(tmp_path), results, 1.0).read_text()
    assert "training_curves.png" in page
    assert "eval/midas/plots/L1.png" in page
    assert "<td>50% [9, 91]</td><td>0% [0, 66]</td>" in page
    assert "| rotate | 50% [9, 91] | 0% [0, 66] |" in (tmp_path / "index.md").read_text()


def test_the_report_is_the_results_explorer_of_the_demo_evaluations(tmp_path: Path) -> None:
    results = _saved(tmp_path, midas=_results("L1", "rotate", 2), random=_results("L1", "rotate", 0))
    page = write_report(tmp_path, demo_experiment(tmp_path), results, 1.0).read_text()
    assert "<tr class='task-row' data-key='L1/T3'" in page and "<th>Δ random</th>" in page
    assert '<script id="midas-data" type="application/json">' in page and "function episodeRows" in page
    assert page.index("Success rate (L1)") < page.index("id='results'") < page.index("Training curves")


def _results(partition: str, tasks: str | None, wins: int) -> dict:
    """A results document from the real builder: 2 episodes per task, `wins` of them won."""
    from midas.contract import EVAL_SEED_BASE
    from midas.evaluate.lockstep import episode_record
    from midas.evaluate.results import build_results
    from midas.evaluate.suites import plan

    cells, items = plan(partition, tasks, 2, EVAL_SEED_BASE, 0)
    from midas.evaluate.settings import EvalSettings

    settings = EvalSettings(partition=partition, episodes_per_task=2).described("test", "test", "now", None, None)
    return build_results(
        cells, [episode_record(it, "success" if it.index < wins else "step limit", "") for it in items], settings, {}
    )


def _saved(out: Path, **docs: dict) -> dict[str, dict]:
    """The documents as the demo's evaluations leave them, out/eval/<label>/results.json."""
    for label, doc in docs.items():
        (out / "eval" / label).mkdir(parents=True, exist_ok=True)
        (out / "eval" / label / "results.json").write_text(json.dumps(doc))
    return docs


def test_report_shows_the_released_checkpoint_on_every_level_beside_the_demo_policy(tmp_path: Path) -> None:
    own = _results("L1", "visual_manipulation,rotate,follow_order", 2)
    page = write_report(
        tmp_path, demo_experiment(tmp_path), _saved(tmp_path, midas=own), 1.0, released=_results("all", None, 1)
    )
    page = page.read_text()
    for level in ("L1", "L2", "L3", "L4"):
        assert f"<h3>{level}</h3>" in page
    released = f"<td>released midas-2M-full ({RELEASED_EPISODES} episodes per task)</td>"
    assert page.count(released) == 4 and page.count("<td>paper (reference): MIDAS w/ Pretrain</td>") == 4
    l1, rest = page.split("<h3>L1</h3>")[1].split("<h3>L2</h3>")
    assert "<td>this demo&#x27;s policy (50 episodes per task)</td><td>100 [34, 100]</td><td>-</td>" in l1
    assert "<td>100.0 (3/13 tasks)</td>" in l1 and "this demo" not in rest
    assert "intervals are wide (5 of 10 is [24, 76])" in page
    md = (tmp_path / "index.md").read_text()
    assert f"| released midas-2M-full ({RELEASED_EPISODES} episodes per task) | 50 [9, 91] |" in md


def test_without_a_released_checkpoint_the_demo_says_so_and_carries_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.chdir(tmp_path)
    assert evaluate_released(tmp_path / "demo") is None
    assert (
        capsys.readouterr().out.strip()
        == "no released checkpoint at checkpoints/midas-2M-full; skipping its L1-L4 table"
    )
    page = write_report(
        tmp_path, demo_experiment(tmp_path), _saved(tmp_path, midas=_results("L1", "rotate", 1)), 1.0
    ).read_text()
    assert "No released checkpoint at checkpoints/midas-2M-full." in page and "<h3>L1</h3>" not in page


def test_a_new_release_is_evaluated_in_a_folder_of_its_own(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    calls: list[dict] = []
    monkeypatch.setattr("midas.evaluate.runner.evaluate", lambda spec, **kw: calls.append({"spec": spec, **kw}) or {})
    RELEASED.mkdir(parents=True)
    (RELEASED / "config.json").write_text("{}")
    for weights in (b"first", b"second", b"first"):
        (RELEASED / "model.safetensors").write_bytes(weights)
        evaluate_released(tmp_path / "demo")
    assert [c["partition"] for c in calls] == ["all"] * 3 and calls[0]["episodes_per_task"] == RELEASED_EPISODES
    outs = [c["out"] for c in calls]
    assert outs[0] == outs[2] != outs[1] and outs[0].parent == tmp_path / "demo" / "eval"


def test_without_torch_the_demo_names_what_it_needs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    import importlib.util

    from midas.cli import main

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real(name, *a))
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 5
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs torch" in err[0] and "midas-robot[torch]" in err[0]
    assert not (tmp_path / "demo").exists()


def test_the_demo_is_an_experiment_on_its_packaged_scale_with_its_folders_under_out(tmp_path: Path) -> None:
    """The recipe the README states (2 tasks x 1000 demonstrations, 2M, 150 + 2250 steps at batch 16, 50 L1
    episodes per task) comes from demo.yaml, read and checked as every scale is; the folders are --out's."""
    exp = demo_experiment(tmp_path)
    c = exp.config
    assert exp.data.tasks == c.data.tasks == ["visual_manipulation", "rotate"] and exp.data.episodes_per_task == 1000
    assert (c.pretrain.steps, c.finetune.steps, c.optim.batch_size, exp.scale.train["policy"]) == (150, 2250, 16, "2M")
    assert exp.eval_target() == ("L1", ["visual_manipulation", "rotate"]) and exp.scale.eval.episodes_per_task == 50
    assert (c.out, c.data.path, exp.eval_dir) == (
        str(tmp_path / "run"),
        str(tmp_path / "data"),
        tmp_path / "eval" / "midas",
    )


def test_the_demo_runs_the_experiment_pipeline_then_its_floors_and_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    """Data, training and the trained policy's evaluation go through `run.run_stages` (the pipeline of `experiment
    run`), the random floor and the oracle ceiling follow on the same plan without videos, then the report."""
    from midas.experiments.demo import run_demo

    monkeypatch.chdir(tmp_path)  # no released checkpoint here: its table is skipped
    out = tmp_path / "demo"
    calls: dict[str, list] = {"generate": [], "train": [], "evaluate": []}

    def fake_train(config, resume: bool) -> str:
        calls["train"].append(config.out)
        final = Path(config.out) / "finetune" / "final"
        final.mkdir(parents=True)
        (final / "model.safetensors").write_bytes(b"w")
        return str(final)

    def fake_evaluate(policy: str, **kw) -> dict:
        calls["evaluate"].append((policy, kw["out"], kw["videos_per_task"], kw["tasks"]))
        doc = _results("L1", "visual_manipulation,rotate", 2 if policy != "random" else 0)
        return _saved(out, **{kw["out"].name: doc})[kw["out"].name]

    monkeypatch.setattr("midas.data.generate.generate", lambda path, **kw: calls["generate"].append((path, kw)))
    monkeypatch.setattr("midas.train.train", fake_train)
    monkeypatch.setattr("midas.evaluate.runner.evaluate", fake_evaluate)
    assert run_demo(out) == 0
    ((path, kw),) = calls["generate"]
    assert path == str(out / "data") and (kw["episodes_per_task"], kw["workers"], kw["executor"]) == (1000, 2, "local")
    assert calls["train"] == [str(out / "run")]
    tasks = ["visual_manipulation", "rotate"]
    assert calls["evaluate"] == [
        (str(out / "run" / "finetune" / "final"), out / "eval" / "midas", 2, tasks),
        ("random", out / "eval" / "random", 0, tasks),
        ("oracle", out / "eval" / "oracle", 0, tasks),
    ]
    printed = capsys.readouterr().out
    assert [line for line in printed.splitlines() if line.startswith("=== ")] == [
        "=== [1/5] generate oracle demonstrations ===",
        "=== [2/5] pretrain (inverse dynamics) and fine-tune the policy ===",
        "=== [3/5] evaluate: trained policy, random floor, oracle ceiling ===",
        f"=== [4/5] evaluate the released checkpoint on every task-level ({RELEASED_EPISODES} episodes each) ===",
        "=== [5/5] report ===",
    ]
    page = (out / "index.html").read_text()
    assert "<td>100% [34, 100]</td><td>0% [0, 66]</td><td>100% [34, 100]</td>" in page
    assert "150\ninverse-dynamics pretraining + 2250 fine-tuning steps (batch 16)" in page
    assert (out / "run" / "wall_times.json").is_file()
