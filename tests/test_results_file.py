"""The typed reader of results.json: every committed results file reads; a file missing a field the readers use,
or holding one of the wrong type, is one line naming the file and the dotted key."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from midas.errors import ConfigError
from midas.evaluate.lockstep import episode_record
from midas.evaluate.results import build_results, load_results
from midas.evaluate.results_file import read_results
from midas.evaluate.suites import plan

REPO = Path(__file__).resolve().parents[1]


def _document() -> dict:
    cells, items = plan("L1", ["rotate", "twist"], 2, 0, 0)
    rows = [episode_record(it, "success" if it.index == 0 else "step limit", "") for it in items]
    settings = {"policy": "oracle", "backend": "midas", "partition": "L1", "episodes_per_task": 2, "seed_base": 0,
                "pure_text": False, "step_cap": "env", "segmentation": "ground truth", "scene_version": 3}  # fmt: skip
    return build_results(cells, rows, settings, {})


def test_the_reader_types_what_the_builder_writes(tmp_path: Path) -> None:
    (tmp_path / "results.json").write_text(json.dumps(_document()))
    r = read_results(tmp_path)
    assert r.path == tmp_path / "results.json" and r.document == load_results(tmp_path)
    assert (r.settings.policy, r.settings.scene_version, r.settings.policy_fingerprint) == ("oracle", 3, None)
    assert [(c.task, c.episodes, c.successes, c.success_pct) for c in r.tasks] == [
        ("rotate", 2, 1, 50.0),
        ("twist", 2, 1, 50.0),
    ]
    assert (r.groups[0].group, r.groups[0].mean_success_pct, r.groups[0].tasks_evaluated) == ("L1", 50.0, 2)


def test_every_committed_results_file_reads() -> None:
    paths = sorted((REPO / "experiments" / "results").glob("*/results.json"))
    assert paths and all(read_results(p).tasks for p in paths)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["tasks"][1].pop("successes"), r"missing key\(s\) \['tasks\[1\].successes'\]"),
        (lambda d: d["settings"].update(episodes_per_task="two"), r"settings.episodes_per_task: expected an integer"),
        (lambda d: d.update(settings=None), r"settings is not a mapping"),
    ],
)
def test_a_damaged_file_is_one_line_naming_the_file_and_the_key(tmp_path: Path, change, message: str) -> None:
    doc = _document()
    change(doc)
    (tmp_path / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=message) as err:
        read_results(tmp_path)
    assert str(tmp_path / "results.json") in str(err.value) and "\n" not in str(err.value)
