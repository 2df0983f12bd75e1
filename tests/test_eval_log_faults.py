"""A damaged or edited episodes.jsonl line stops the resumed evaluation with one line naming it (issue 40),
instead of a TypeError or an edited outcome going into results.json as measured."""

from __future__ import annotations

import json

import pytest

from midas.cli import main
from midas.errors import DamagedError
from midas.evaluate.episode_log import EPISODE_LOG
from midas.evaluate.runner import evaluate

RUN = dict(partition="L1", tasks="T1", episodes_per_task=2, workers=0, videos_per_task=0, progress=False)


@pytest.fixture
def log(tmp_path):
    evaluate("random", out=tmp_path, **RUN)
    return tmp_path / EPISODE_LOG


def _rewrite(log, number: int, change) -> None:
    lines = log.read_text().splitlines()
    lines[number - 1] = change(lines[number - 1])
    log.write_text("\n".join(lines) + "\n")


def test_a_line_that_is_not_a_record_is_named(log, capsys):
    _rewrite(log, 2, lambda line: "{}")
    argv = ["eval", "--policy", "random", "--partition", "L1", "--tasks", "T1", "--episodes-per-task", "2"]
    assert main([*argv, "--workers", "0", "--videos", "0", "--quiet", "--out", str(log.parent)]) == 3
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert f"{log} line 2 is not an episode record" in err and "delete that line" in err


def test_an_edited_outcome_is_refused(log):
    def flip(line: str) -> str:
        row = json.loads(line)
        row["success"], row["outcome"] = not row["success"], "success" if not row["success"] else "step limit"
        return json.dumps(row)

    _rewrite(log, 3, flip)
    with pytest.raises(DamagedError, match="line 3 does not match its sha256"):
        evaluate("random", out=log.parent, **RUN)


def test_deleting_the_named_line_reruns_its_episode(log):
    whole = evaluate("random", out=log.parent, **RUN)
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:2]) + "\n")
    again = evaluate("random", out=log.parent, **RUN)
    strip = lambda r: {k: v for k, v in r.items() if "seconds" not in k}  # noqa: E731
    assert [strip(r) for r in again["episodes"]] == [strip(r) for r in whole["episodes"]]
