"""The failures a user can act on, each with its exit code: one home, so every verb fails the same way.

`midas` prints an expected failure as one line, `midas <verb>: error: <what>, <where>, <what to do>`, and exits
with the code of its kind; only a bug shows a traceback (and `midas --debug` shows one for anything). Scripts and
schedulers can branch on the code: a config error will fail again on retry, a busy lock or a full disk may not,
and a signal-stopped training run continues with `--resume`. Imports nothing: the CLI loads it before any verb.

| code | meaning |
|---|---|
| 0 | done |
| 1 | the job ran but fell short (e.g. fewer episodes than asked), or a bug (then with a traceback) |
| 2 | bad input: a flag, config, name or value (argparse uses 2 for its own usage errors) |
| 3 | damaged or missing data or checkpoint files (the message names the file and how to repair) |
| 5 | the environment: disk full, another run holds the lock, a worker process killed |
| 128+N | stopped by signal N (130 Ctrl-C, 143 SIGTERM); training saved a checkpoint, `--resume` continues |
"""

from __future__ import annotations

import errno

OK, SHORTFALL, BAD_INPUT, DAMAGED, ENVIRONMENT = 0, 1, 2, 3, 5
# A folder the job may not write (a read-only mount, no permission): the machine's setup, not the input.
_UNWRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)


class MidasError(Exception):
    """An expected failure with an exit code. Subclasses name the kind; the message says what, where, and what
    to do, so the CLI prints it as it is."""

    code = SHORTFALL


class ConfigError(MidasError, ValueError):
    """Bad input: a config key or value, a flag, a task name. A ValueError too, so library callers that catch
    ValueError for bad arguments keep working."""

    code = BAD_INPUT


class DivergedError(ConfigError):
    """Training met a non-finite loss or gradient norm: the settings (most often the learning rate) must change,
    so it is bad input (exit 2); retrying the same config diverges again at the same step."""


class DamagedError(MidasError):
    """A file that should be readable is not: truncated, bit-flipped, missing from a set. Retrying will not help;
    repairing (regenerate, fall back to an older checkpoint) will."""

    code = DAMAGED


class EnvironmentFault(MidasError):
    """The machine, not the input: disk full, a lock held by another process, a worker killed by the OS."""

    code = ENVIRONMENT


def exit_code(err: BaseException) -> int | None:
    """The exit code for an expected failure, or None for a bug (which then shows its traceback). A full disk is
    expected wherever it happens, so an OSError with ENOSPC maps to ENVIRONMENT without every writer wrapping it."""
    if isinstance(err, MidasError):
        return err.code
    if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT, *_UNWRITABLE):
        return ENVIRONMENT
    if isinstance(err, (FileNotFoundError, NotADirectoryError, FileExistsError, IsADirectoryError)):
        return BAD_INPUT
    if isinstance(err, ValueError):
        return BAD_INPUT
    return None


def describe(err: BaseException) -> str:
    """One line for the error; a full disk names the file being written and what to do."""
    if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
        where = f" writing {err.filename}" if err.filename else ""
        return f"disk full{where}; free space (or point --out elsewhere) and rerun: finished work is kept"
    if isinstance(err, OSError) and err.errno in _UNWRITABLE:
        where = f"{err.filename}" if err.filename else "the output folder"
        return f"cannot write {where} ({err.strerror}); point --out at a writable folder, or fix its permissions"
    if isinstance(err, (FileExistsError, NotADirectoryError)) and err.filename:
        return f"{err.filename} (or a folder above it) is a file, not a folder; give --out a folder path"
    return " ".join(str(err).split("\n")) if str(err) else type(err).__name__
