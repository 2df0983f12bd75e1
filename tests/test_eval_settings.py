"""`EvalSettings` checks every knob when it is made: a bad value is one line naming the knob (exit code 2, bad
input) before any worker starts, whether it comes from `midas eval`, a scale's `eval:` section or Python."""

from __future__ import annotations

import pytest

from midas.errors import ConfigError, exit_code
from midas.evaluate.settings import EvalSettings


@pytest.mark.parametrize(
    ("knobs", "message"),
    [
        ({"episodes_per_task": 0}, "episodes_per_task must be >= 1, got 0"),
        ({"workers": -1}, "workers must be >= 0, got -1"),
        ({"envs_per_worker": 0}, "envs_per_worker must be >= 1, got 0"),
        ({"videos_per_task": -1}, "videos_per_task must be >= 0, got -1"),
        ({"threads_per_worker": 0}, "threads_per_worker must be >= 1, got 0"),
        ({"max_worker_restarts": -1}, "max_worker_restarts must be >= 0, got -1"),
        ({"seed_base": -5}, "seed_base must be >= 0, got -5"),
        ({"episodes_per_task": "10"}, "episodes_per_task must be an integer, got '10'"),
        ({"workers": True}, "workers must be an integer, got True"),
        ({"pure_text": "yes"}, "pure_text must be true or false, got 'yes'"),
        ({"partition": 1}, "partition must be a string, got 1"),
        ({"tasks": 3}, "tasks must be a list, got 3"),
        ({"backend": "vimma"}, "unknown backend 'vimma'; valid backends: midas, vima"),
        ({"executor": "ray", "workers": 0}, "--executor ray needs --workers >= 1"),
    ],
)
def test_every_knob_is_checked_when_the_settings_are_made(knobs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match="^[^\n]*$") as err:
        EvalSettings(**knobs)
    assert message in str(err.value) and exit_code(err.value) == 2


def test_good_settings_pass_and_keep_their_values() -> None:
    s = EvalSettings(partition="L1", tasks=["rotate"], episodes_per_task=3, workers=0, max_worker_restarts=0)
    assert (s.partition, s.tasks, s.episodes_per_task, s.restarts) == ("L1", ["rotate"], 3, 0)
