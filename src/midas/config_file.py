"""Reading a config file: one home, so that a typo in a training config, an experiment scale or an experiment row
fails the same way, as one line naming the file and the line, never a parser traceback. Imports yaml and
midas.errors only, so the experiment verbs that just read their YAML files do not load torch."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from midas.errors import ConfigError


def read_mapping(path: str | Path) -> dict[str, Any]:
    """A YAML (or JSON) file whose top level is a mapping; an empty file is an empty mapping."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"config file {path} does not exist" if not path.exists() else f"config file {path} is not a file"
        )
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a text file ({err.reason} at byte {err.start})") from err
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: YAML syntax error{where}: {getattr(err, 'problem', None) or err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    return data
