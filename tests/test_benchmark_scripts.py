"""Every benchmark script spells the shared ideas as `benchmarks.common` does (a positional checkpoint,
`--episodes-per-task`, `--json`, `--tasks`, `--level`/`--levels`), and benchmarks/README.md lists every script.
The parsers are built, not run: nothing is measured here."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.stem for p in BENCHMARKS.glob("*.py") if p.stem not in ("__init__", "common"))
# The one spelling of each idea, by the argparse dest that holds it: None means positional.
SPELLING = {
    "checkpoint": None,
    "checkpoints": None,
    "episodes_per_task": "--episodes-per-task",
    "json": "--json",
    "tasks": "--tasks",
    "level": "--level",
    "levels": "--levels",
}
# Spellings the scripts used before they shared one: none may come back.
OLD = {"--checkpoint", "--eval-checkpoint", "--episodes", "--seeds", "--partition"}


def parsers(script: str) -> list[argparse.ArgumentParser]:
    """The script's parser and those of its sub-commands."""
    found = [importlib.import_module(f"benchmarks.{script}").parser()]
    for p in found:
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                found.extend(action.choices.values())
    return found


@pytest.mark.parametrize("script", SCRIPTS)
def test_every_script_spells_the_shared_ideas_one_way(script: str) -> None:
    for p in parsers(script):
        for action in p._actions:
            if action.help == argparse.SUPPRESS:
                continue
            assert not set(action.option_strings) & OLD, (script, action.option_strings)
            if action.dest in SPELLING:
                want = SPELLING[action.dest]
                assert action.option_strings == ([] if want is None else [want]), (script, action.dest)
                assert action.dest != "tasks" or action.nargs is None, f"{script}: --tasks is one comma list"


def test_the_readme_table_lists_every_script() -> None:
    readme = (BENCHMARKS / "README.md").read_text()
    missing = [s for s in SCRIPTS if f"`{s}.py`" not in readme]
    assert not missing, missing


def test_shared_levels_and_tasks_parse_with_midas_own_parsers() -> None:
    from benchmarks.common import level, levels, task_names

    assert level("placement_generalization") == "L1" and levels("L1,l3") == ["L1", "L3"]
    assert task_names("T1,rotate") == ["visual_manipulation", "rotate"]
    assert task_names("all", ["rotate"]) == ["rotate"]
    with pytest.raises(argparse.ArgumentTypeError, match="valid partitions"):
        level("L9")


def test_twin_tasks_says_why_a_twin_script_has_nothing_to_run(monkeypatch, capsys) -> None:
    """The twin-scene scripts' shared set-up: exit 0 with one line where the original is not importable, exit 2
    with one line for a task the original lacks or an unknown name, else the original's tasks for `all`."""
    import importlib.util

    from benchmarks.common import twin_tasks
    from midas.contract import VIMA_TASKS

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "vima_bench" else real(name, *a))
    assert twin_tasks("twins", "all") == 0
    assert (
        capsys.readouterr().out.strip()
        == "twins: the original VIMA-Bench (vima_bench) is not importable here; nothing to compare"
    )

    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: object() if name == "vima_bench" else real(name, *a)
    )
    assert twin_tasks("twins", "all") == list(VIMA_TASKS)
    assert twin_tasks("twins", "T16,T17") == ["manipulate_old_neighbor", "pick_in_order_then_restore"]
    assert twin_tasks("twins", "T18") == 2
    assert "T1-T17 only" in capsys.readouterr().err
    assert twin_tasks("twins", "bogus") == 2
    assert capsys.readouterr().err.startswith("twins: unknown task 'bogus'")


def test_scene_stats_distance_and_rows() -> None:
    """scene_stats' total-variation distance (0 same, 1 disjoint) and its per-statistic rows, where a statistic one
    side lacks in an episode (fewer oracle steps) counts as "-"."""
    from benchmarks.scene_stats import compare, total_variation

    assert total_variation(["a", "b"], ["b", "a"]) == 0.0 and total_variation(["a"], ["b"]) == 1.0
    assert total_variation(["a", "a", "b", "b"], ["a", "a", "a", "a"]) == 0.5
    sides = {"midas": [{"slots": "FLL", "pick 1": "slot 1"}], "vima": [{"slots": "LLF"}]}
    rows = {r["stat"]: r for r in compare("visual_manipulation", sides)}
    assert rows["slots"]["tv"] == 1.0 and rows["pick 1"]["original"] == "- 100%" and rows["pick 1"]["tv"] == 1.0
