"""The `midas` command as a new user meets it: instant help, one vocabulary, old spellings still accepted,
one error style with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from midas.cli import build_parser, main

HEAVY = ("torch", "transformers")


def _imports_after(code: str) -> list[str]:
    probe = f"{code}\nimport sys\nprint(__import__('json').dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_help_and_bench_list_import_neither_torch_nor_transformers():
    assert _imports_after("from midas.cli import build_parser; build_parser().format_help()") == []
    assert (
        _imports_after(
            "import contextlib, io\nfrom midas.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()): main(['bench', 'list'])"
        )
        == []
    )


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("midas 0.")


def _all_parsers(parser=None, path=()):
    import argparse

    parser = parser or build_parser()
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _all_parsers(child, (*path, name))


def test_every_flag_has_help():
    import argparse

    missing = [
        (" ".join(path), a.option_strings or a.dest)
        for path, p in _all_parsers()
        for a in p._actions
        if not a.help and not isinstance(a, argparse._SubParsersAction)
    ]
    assert missing == []


def test_shared_flags_have_one_spelling():
    verbs = {
        " ".join(path): {o for a in p._actions if a.help != "==SUPPRESS==" for o in a.option_strings}
        for path, p in _all_parsers()
    }
    for verb in ("bench run", "data generate", "eval"):
        assert {"--tasks", "--episodes-per-task", "--seed", "--out", "--quiet"} <= verbs[verb], verb
    assert {"--videos"} <= verbs["bench run"] & verbs["eval"]
    assert not {"--episodes", "--seed-base", "--seed-offset", "--video", "--task"} & set().union(*verbs.values())


def test_defaults_are_shown(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 100)" in text and "(default: all)" in text and "4,200" in text


def test_deprecated_spellings_still_parse_with_a_warning(capsys):
    args = build_parser().parse_args(["bench", "run", "--task", "T1", "--episodes", "3", "--video", "v"])
    assert (args.tasks, args.episodes_per_task, args.out) == (["T1"], 3, "v")
    args = build_parser().parse_args(["eval", "--policy", "oracle", "--out", "o", "--seed-base", "7"])
    assert args.seed == 7
    args = build_parser().parse_args(["data", "generate", "--out", "o", "--seed-offset", "5"])
    assert args.seed == 5
    err = capsys.readouterr().err
    assert "midas bench run: warning: --task is deprecated; use --tasks" in err
    assert "--seed-base is deprecated; use --seed" in err


@pytest.mark.parametrize(
    "argv, message, code",
    [
        (
            ["data", "generate", "--out", "{tmp}/d", "--tasks", "T99"],
            "midas data generate: error: unknown task 'T99'",
            2,
        ),
        (["data", "info", "{tmp}/nothing"], "midas data info: error: ", 3),
        (["bench", "run", "--tasks", "T1,nope"], "midas bench run: error: unknown task 'nope'", 2),
        (
            ["eval", "--policy", "oracle", "--partition", "L7", "--out", "{tmp}/e"],
            "midas eval: error: unknown partition",
            2,
        ),
        (["train"], "midas train: error: --config FILE is required", 2),
    ],
)
def test_expected_failures_are_one_line_on_stderr_with_the_code_of_their_kind(tmp_path, capsys, argv, message, code):
    """2 = bad input, 3 = missing or damaged data (midas.errors)."""
    assert main([a.format(tmp=tmp_path) for a in argv]) == code
    out, err = capsys.readouterr()
    assert err.strip().startswith(message) and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in out + err
    assert not (tmp_path / "d").exists()


def test_bench_run_takes_a_task_list_and_writes_results(tmp_path, capsys):
    assert (
        main(
            [
                "bench",
                "run",
                "--tasks",
                "T1,T3",
                "--episodes-per-task",
                "1",
                "--out",
                str(tmp_path),
                "--videos",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "visual_manipulation @ L1 (oracle): success 100.0% over 1 episodes" in out and "seed " not in out
    assert sorted(json.loads((tmp_path / "results.json").read_text())["tasks"]) == ["rotate", "visual_manipulation"]


def test_train_print_config_lists_every_field(capsys):
    assert main(["train", "--print-config", "--seed", "3", "--override", "optim.lr=0.01"]) == 0
    import yaml

    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["seed"] == 3 and printed["optim"]["lr"] == 0.01
    assert {"data", "policy", "optim", "pretrain", "finetune", "log"} <= set(printed)


def test_debug_shows_the_traceback_that_the_one_line_hides(tmp_path):
    with pytest.raises(Exception, match="no manifest"):
        main(["--debug", "data", "info", str(tmp_path / "nothing")])


def test_a_full_disk_is_an_environment_failure_naming_the_file():
    import errno

    from midas.errors import describe, exit_code

    err = OSError(errno.ENOSPC, "No space left on device", "/runs/x/metrics.jsonl")
    assert exit_code(err) == 5 and "disk full writing /runs/x/metrics.jsonl" in describe(err)
    assert exit_code(RuntimeError("a bug")) is None
