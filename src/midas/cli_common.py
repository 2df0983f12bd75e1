"""The flags every `midas` verb shares, defined once so the same idea has the same spelling everywhere.

`--tasks` (a comma list, or `all`), `--episodes-per-task`, `--seed` (the first seed), `--out` (the output folder),
`--videos N`, `--workers`, `--quiet`; help shows every default. Older spellings (`--episodes`, `--seed-base`,
`--video DIR`, ...) still parse, hidden from the help, with a one-line warning, so existing scripts keep running.
Errors a user can fix are printed as `midas <verb>: error: <what is wrong>`, with the exit code of their kind
(midas.errors: 2 for bad input, the code argparse uses for a bad flag). Imports nothing heavy: building the parser must stay instant."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from midas.errors import BAD_INPUT


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help with `(default: ...)` after every flag that has one; a `None` default is left unsaid (the help text
    says what happens instead)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or isinstance(action.default, bool) or action.default == []:
            return action.help or ""
        return super()._get_help_string(action)


def add_verb(sub: argparse._SubParsersAction, name: str, help: str, **kwargs: Any) -> argparse.ArgumentParser:
    """A sub-command parser with the shared help formatter and its program name recorded for error messages."""
    p = sub.add_parser(
        name, help=help, description=kwargs.pop("description", help), formatter_class=Formatter, **kwargs
    )
    p.set_defaults(prog=p.prog)
    return p


class _Deprecated(argparse.Action):
    """An old spelling: stores into the new flag's dest and says which flag to use instead."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str, **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, values)


def deprecated(p: argparse.ArgumentParser, old: str, new: str, dest: str, **kwargs: Any) -> None:
    p.add_argument(old, dest=dest, action=_Deprecated, new=new, default=argparse.SUPPRESS, **kwargs)


def task_list(value: str) -> list[str]:
    """`--tasks a,b,c`; names are resolved (and refused) by the verb, which knows what `all` means there."""
    return [t.strip() for t in value.split(",") if t.strip()]


def add_tasks(
    p: argparse.ArgumentParser, help: str, default: str | None = None, deprecated_flag: str | None = None, **kwargs: Any
) -> None:
    p.add_argument(
        "--tasks",
        type=task_list,
        default=default if default is None else task_list(default),
        metavar="T1,T3,...",
        help=help,
        **kwargs,
    )
    if deprecated_flag:
        deprecated(p, deprecated_flag, "--tasks", "tasks", type=task_list)


def add_episodes(p: argparse.ArgumentParser, default: int, help: str) -> None:
    p.add_argument("--episodes-per-task", type=int, default=default, metavar="N", help=help)
    deprecated(p, "--episodes", "--episodes-per-task", "episodes_per_task", type=int)


def add_seed(p: argparse.ArgumentParser, default: int | None, help: str, old: str | None = None) -> None:
    p.add_argument("--seed", type=int, default=default, help=help)
    if old:
        deprecated(p, old, "--seed", "seed", type=int)


def add_workers(p: argparse.ArgumentParser, default: int, help: str = "worker processes") -> None:
    p.add_argument("--workers", type=int, default=default, help=help)


def add_executor(p: argparse.ArgumentParser, default: str | None = "local") -> None:
    """`--executor local|ray` and `--ray-address`: where the work runs (docs/scaling.md)."""
    p.add_argument(
        "--executor",
        choices=["local", "ray"],
        default=default,
        help="local: worker processes here; ray: Ray tasks (needs midas-robot[ray])",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="the Ray cluster to join (auto: the one `ray start` made this machine part of; or HOST:6379); "
        "default: a new local Ray instance of --workers CPUs",
    )


def add_videos(p: argparse.ArgumentParser, default: int, help: str) -> None:
    p.add_argument("--videos", type=int, default=default, metavar="N", help=help)


def add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars or per-episode lines")


def quiet_progress_bars() -> None:
    """`--quiet` for code whose tqdm bars take no switch (generation's parent and its workers): tqdm reads
    TQDM_DISABLE, and spawned workers inherit it. Set in the `midas` process only, never by the library."""
    import os

    os.environ["TQDM_DISABLE"] = "1"


def fail(args: argparse.Namespace, message: object) -> int:
    """Print a user error in the one style and return the bad-input exit code."""
    print(f"{getattr(args, 'prog', 'midas')}: error: {message}", file=sys.stderr)
    return BAD_INPUT
