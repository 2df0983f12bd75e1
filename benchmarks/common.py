"""What the benchmark scripts share: one spelling per idea on their command lines, and the episode loop two of them
ran by hand.

The ideas, and how every script spells them:
  * a checkpoint: positional, `checkpoint` (one, defaulting to the released `checkpoints/midas-2M-full` where a
    script has a sensible default) or `checkpoints` (several, for the scripts that compare policies). Positional
    because most scripts and the docs that quote them already took it so, and because the comparing scripts take a
    list, which a flag spells badly;
  * `--episodes-per-task N`, as the `midas` verbs spell it (each script's help says what its episodes are);
  * `--json PATH`: also write the script's figures to PATH;
  * `--tasks T1,T3,...`: a comma list of names, aliases or T-numbers, or `all`, resolved by midas's own parser
    (`midas.evaluate.suites.parse_tasks`);
  * `--level L1` (one level) or `--levels L1,L3` (several), short or VIMA names, resolved by
    `midas.bench.partitions.resolve_partition`.

Nothing of midas is imported when this module is: `benchmarks/train_speed.py --src DIR` times another checkout's
midas, which must not be imported from this one first. Scripts run by path (`python benchmarks/NAME.py`) put the
checkout's root on `sys.path` themselves (their first lines), so `benchmarks.common` imports either way."""

from __future__ import annotations

import argparse
import collections
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RELEASE = "release"  # add_checkpoint's default: this checkout's released policy


def release_checkpoint() -> Path:
    """The released full-suite policy in this checkout, absolute so a script finds it from any working folder. Its
    folder has one home, `midas.experiments.release.RELEASE_DIR`, imported here only when a script asks for it."""
    from midas.experiments.release import RELEASE_DIR

    return ROOT / RELEASE_DIR


def add_checkpoint(
    ap: argparse.ArgumentParser | argparse._ActionsContainer,
    default: str | Path | None = RELEASE,
    help: str = "policy checkpoint",
    required: bool = False,
) -> None:
    """The positional `checkpoint`: required, or optional with `default` (the release unless said otherwise; None
    where the script has another policy to fall back on)."""
    if default == RELEASE:
        default = release_checkpoint()
    if required:
        ap.add_argument("checkpoint", metavar="CHECKPOINT", help=help)
    else:
        said = help if default is None else f"{help} (default: {default})"
        ap.add_argument("checkpoint", metavar="CHECKPOINT", nargs="?", default=default and str(default), help=said)


def add_checkpoints(ap: argparse.ArgumentParser, help: str, at_least_one: bool = False) -> None:
    """The positional `checkpoints` of the scripts that compare several policies."""
    ap.add_argument("checkpoints", metavar="CHECKPOINT", nargs="+" if at_least_one else "*", help=help)


def add_episodes_per_task(ap: argparse.ArgumentParser, default: int, help: str = "episodes per task") -> None:
    ap.add_argument("--episodes-per-task", type=int, default=default, metavar="N", help=help)


def add_json(ap: argparse.ArgumentParser, help: str = "also write the figures here") -> None:
    ap.add_argument("--json", default=None, metavar="PATH", help=help)


def comma_list(value: str) -> list[str]:
    """`a,b,c` -> ["a", "b", "c"], blanks dropped; no names are resolved (train_speed's --src must import nothing)."""
    return [v.strip() for v in value.split(",") if v.strip()]


def add_tasks(ap: argparse.ArgumentParser, default: str | None, help: str = "comma list of tasks, or all") -> None:
    """`--tasks`, kept as the string given: a script resolves it with `task_names`, knowing what its `all` is."""
    ap.add_argument("--tasks", default=default, metavar="T1,T3,...", help=help)


def task_names(spec: str, every: Iterable[str] | None = None) -> list[str]:
    """Canonical task names for a `--tasks` value; `all` means `every` (the script's own set of tasks), by default
    every task the benchmark implements."""
    from midas.evaluate.suites import parse_tasks

    names = parse_tasks(spec)
    if names is not None:
        return names
    if every is None:
        from midas.bench.tasks import TASKS

        every = TASKS
    return list(every)


def level(name: str) -> str:
    """An argparse type: a level's short name ("L1") for a short or VIMA name, unknown ones refused with the list."""
    from midas.bench.partitions import resolve_partition

    try:
        return resolve_partition(name)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def levels(value: str) -> list[str]:
    """An argparse type: `L1,L3` -> ["L1", "L3"], each resolved as `level` does."""
    return [level(v) for v in comma_list(value)]


def add_level(ap: argparse.ArgumentParser, default: str = "L1") -> None:
    ap.add_argument("--level", type=level, default=default, help="the level (partition) its episodes are drawn from")


def add_levels(ap: argparse.ArgumentParser, default: str) -> None:
    ap.add_argument("--levels", type=levels, default=default, metavar="L1,L3,...", help="comma list of levels")


@dataclass
class PolicyEpisode:
    """One evaluation episode of a checkpoint, reset and its prompt handed to the policy; `steps` plays it."""

    env: Any
    runner: Any
    obs: dict

    def steps(self) -> Iterator[tuple[int, tuple[str, str] | None]]:
        """Play the episode: after each step, (its number, how it ended the episode or None while it goes on).
        Episodes end by the benchmark's one rollout rule (`Rollout.step`), as in the evaluator; a policy that
        returns no action ends it as `NO_ACTION` at the step it did not take."""
        from midas.bench.runner import NO_ACTION, Rollout

        rollout, ended = Rollout(self.env, int(self.env.step_limit)), None
        while ended is None:
            action = self.runner.act(self.obs)
            if action is None:
                yield rollout.steps + 1, NO_ACTION
                return
            self.obs, ended = rollout.step(action)
            yield rollout.steps, ended

    def play(self) -> tuple[str, str]:
        """Play the episode to its end and say how it ended (the last step's `steps` outcome)."""
        return collections.deque(self.steps(), maxlen=1)[0][1]


def policy_episodes(checkpoint: str, task: str, level: str, episodes: int) -> Iterator[PolicyEpisode]:
    """The first `episodes` evaluation seeds (the protocol's, `EVAL_SEED_BASE + i`) of `task` at `level`, each
    reset with the checkpoint's policy told its prompt; the env is closed when the loop ends."""
    from midas.bench import make_env
    from midas.contract import EVAL_SEED_BASE
    from midas.policy.inference import load_policy

    runner = load_policy(checkpoint)
    env = make_env(task, level)
    try:
        for i in range(episodes):
            obs, _ = env.reset(seed=EVAL_SEED_BASE + i)
            runner.reset(env.prompt, env.prompt_assets, env.meta_info)
            yield PolicyEpisode(env, runner, obs)
    finally:
        env.close()


@dataclass
class TwinScene:
    """One scene in both simulators: the original's, reset at an evaluation seed, and midas built from its
    `scene_description()` (`MidasEnv.reset(options={"scene": spec})`). `seed` is the seed the original settled on
    (its reset retries may move past the one asked for); a script that replays the scene resets both with it."""

    index: int
    seed: int
    spec: Any
    vima: Any
    midas: Any
    vima_obs: dict
    midas_obs: dict

    def replay(self) -> tuple[dict, dict]:
        """Reset both simulators to this scene again (for another action sequence); their first observations."""
        v_obs, _ = self.vima.reset(seed=self.seed)
        m_obs, _ = self.midas.reset(seed=self.seed, options={"scene": self.spec})
        return v_obs, m_obs


def twin_tasks(script: str, spec: str) -> list[str] | int:
    """The tasks a twin-scene script runs for its `--tasks` value (`all`: the original's T1-T17), or the exit code
    it returns instead: 0 where the original VIMA-Bench (`vima_bench`) is not importable, so there is nothing to
    compare (said in one line), and 2 for a task the original lacks or an unknown name (one line on stderr)."""
    import importlib.util

    if importlib.util.find_spec("vima_bench") is None:
        print(f"{script}: the original VIMA-Bench (vima_bench) is not importable here; nothing to compare")
        return 0
    from midas.contract import VIMA_TASKS

    try:
        tasks = task_names(spec, VIMA_TASKS)
    except ValueError as err:
        print(f"{script}: {err}", file=sys.stderr)
        return 2
    if missing := [t for t in tasks if t not in VIMA_TASKS]:
        print(f"{script}: the original has tasks T1-T17 only, not {missing}", file=sys.stderr)
        return 2
    return tasks


def twin_scenes(task: str, level: str, scenes: int) -> Iterator[TwinScene]:
    """The first `scenes` evaluation seeds of `task` at `level` as twin scenes, both envs closed when the loop ends.
    The original's env is built first, at its first reset, so it gets pybullet client 0 (its code assumes it); the
    midas env is built at the first scene. A midas builder that refuses a scene raises out of the loop."""
    from midas.bench.env import MidasEnv
    from midas.contract import EVAL_SEED_BASE
    from midas.evaluate.backends import VimaBenchEnv

    vima, midas = VimaBenchEnv(task, level), None
    try:
        for i in range(scenes):
            v_obs, info = vima.reset(seed=EVAL_SEED_BASE + i)
            seed, spec = int(info["reset_seed"]), vima.scene_description()
            midas = midas or MidasEnv(task, level)
            m_obs, _ = midas.reset(seed=seed, options={"scene": spec})
            yield TwinScene(i, seed, spec, vima, midas, v_obs, m_obs)
    finally:
        vima.close()
        if midas is not None:
            midas.close()
