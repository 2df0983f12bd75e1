"""The demo report: its training-curve plot reads the keys the trainer really writes, and the page links it."""

from __future__ import annotations

import json
from pathlib import Path

from midas.demo import _curves_png, write_report


def _metrics(run: Path, rows: list[dict]) -> None:
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def test_curves_use_the_trainer_metric_keys(tmp_path: Path) -> None:
    rows = [{"stage": "pretrain", "step": s, "loss": 4.0 - s / 100, "lr": 1e-4} for s in (10, 20, 30)]
    rows += [{"stage": "finetune", "step": 20, "val_loss": 3.5}]
    _metrics(tmp_path / "run", rows)
    png = _curves_png(tmp_path / "run", tmp_path)
    assert png is not None and png.stat().st_size > 1000


def test_curves_without_losses_are_skipped(tmp_path: Path) -> None:
    _metrics(tmp_path / "run", [{"stage": "finetune", "step": 1, "lr": 1e-4}])
    assert _curves_png(tmp_path / "run", tmp_path) is None


def test_report_tables_every_policy_and_links_the_bar_chart_and_curves(tmp_path: Path) -> None:
    _metrics(tmp_path / "run", [{"stage": "finetune", "step": 1, "loss": 2.0}])
    cell = {"task": "rotate", "success_pct": 25.0, "ci95_pct": [11.2, 46.9]}
    results = {"midas": {"tasks": [cell]}, "random": {"tasks": [dict(cell, success_pct=0.0, ci95_pct=[0.0, 16.1])]}}
    (tmp_path / "eval" / "midas" / "plots").mkdir(parents=True)
    (tmp_path / "eval" / "midas" / "plots" / "L1.png").write_bytes(b"png")
    page = write_report(tmp_path, ["rotate"], results, 1.0).read_text()
    assert "training_curves.png" in page
    assert "eval/midas/plots/L1.png" in page
    assert "25% [11, 47]" in page and "0% [0, 16]" in page
    assert "| rotate | 25% [11, 47] | 0% [0, 16] |" in (tmp_path / "index.md").read_text()
