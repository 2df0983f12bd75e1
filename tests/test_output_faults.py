"""An output folder that is a file, or that cannot be written, is one line with its exit code for every verb that
writes one (issue 40): 2 for a path that is a file (fix the flag), 5 for a read-only or forbidden folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from midas.cli import main

VERBS = {
    "generate": ["data", "generate", "--tasks", "T1", "--episodes-per-task", "1"],
    "eval": ["eval", "--policy", "oracle", "--partition", "L1", "--tasks", "T1", "--episodes-per-task", "1"],
}


@pytest.mark.parametrize("verb", VERBS)
@pytest.mark.parametrize("where", ["file", "below a file", "read-only"])
def test_an_unusable_out_is_one_line(tmp_path, capsys, verb, where):
    (tmp_path / "afile").write_text("x")
    out = {"file": tmp_path / "afile", "below a file": tmp_path / "afile" / "sub", "read-only": Path("/sys/midas-x")}
    assert main([*VERBS[verb], "--out", str(out[where])]) == (5 if where == "read-only" else 2)
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if ": error: " in ln]) == 1, err
    assert ("point --out at a writable folder" if where == "read-only" else "is a file, not a folder") in err


def test_eval_refuses_a_negative_video_count(tmp_path, capsys):
    assert main([*VERBS["eval"], "--videos", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "videos_per_task must be >= 0, got -1" in capsys.readouterr().err
