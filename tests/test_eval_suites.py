"""A comma list of suites is one run over each of them: the in-context rows are measured on icl and new at once."""

from __future__ import annotations

import pytest

from midas.evaluate.suites import ICL_TASKS, NEW_TASKS, plan


def test_a_comma_list_of_suites_plans_each_group_with_its_own_prompt_mode() -> None:
    cells, items = plan("icl,new", None, 2, 0, 0)
    assert [c.group for c in cells] == ["icl"] * len(ICL_TASKS) + ["new"] * len(NEW_TASKS)
    assert {c.task for c in cells if c.group == "icl"} == set(ICL_TASKS)
    assert {c.prompt_mode for c in cells if c.group == "icl"} == {"icl"}
    assert {c.prompt_mode for c in cells if c.group == "new"} == {"original"}
    assert len(items) == 2 * len(cells)
    # Each part keeps its seeds: the icl cells of the combined run face the scenes of an icl run alone.
    alone, alone_items = plan("icl", None, 2, 0, 0)
    assert [(i.task, i.seed, i.prompt_mode) for i in items[: len(alone_items)]] == [
        (i.task, i.seed, i.prompt_mode) for i in alone_items
    ]


def test_a_comma_list_refuses_a_group_twice_and_an_unknown_part() -> None:
    with pytest.raises(ValueError, match="names a group twice"):
        plan("icl,icl", None, 1, 0, 0)
    with pytest.raises(ValueError, match="unknown partition 'L9'"):
        plan("icl,L9", None, 1, 0, 0)
