"""The `midas experiment` verbs: run, plan, list, report, release. Registration imports only the catalogue's
constants; each verb imports its module when it runs, so `midas --help` and the light verbs stay without torch."""

from __future__ import annotations

import argparse
from pathlib import Path

from midas.cli_common import add_executor, add_verb
from midas.experiments.catalog import EXPERIMENTS_ENV, experiment_names, experiments_root


def add_experiment_commands(sub: argparse._SubParsersAction) -> None:
    p = add_verb(sub, "experiment", "the paper's comparison rows as one-command experiments")
    esub = p.add_subparsers(dest="experiment_cmd", required=True)

    def verb(name: str, help: str) -> argparse.ArgumentParser:
        v = add_verb(esub, name, help)
        v.add_argument("--experiments", type=Path, default=None,
                       help=f"the experiments folder (default: ${EXPERIMENTS_ENV}, else ./experiments)")  # fmt: skip
        return v

    def root(a: argparse.Namespace) -> Path:
        return experiments_root(a.experiments)

    def run(a: argparse.Namespace) -> int:
        from midas.experiments.catalog import train_config
        from midas.experiments.run import run_experiments
        from midas.train.memory import JEMALLOC, exec_with_allocator

        # The heap is the process's, chosen at its start: jemalloc if any row asks for it (a restart, before work).
        if any(train_config(name, root(a)).allocator == JEMALLOC for name in a.names):
            exec_with_allocator(JEMALLOC)
        run_experiments(a.names, root(a), executor=a.executor, ray_address=a.ray_address)
        return 0

    def plan(a: argparse.Namespace) -> int:
        from midas.experiments.plan import plan_texts

        print("\n".join(plan_texts(a.names, root(a))))
        return 0

    def listing(a: argparse.Namespace) -> int:
        from midas.experiments.plan import list_lines

        print("\n".join(list_lines(experiment_names(root(a)), root(a))))
        return 0

    def report(a: argparse.Namespace) -> int:
        from midas.experiments.reports import reports

        reports(root(a))
        return 0

    def release(a: argparse.Namespace) -> int:
        from midas.experiments.release import release

        release(a.name, a.out, root(a), a.original)
        return 0

    r = verb("run", "data -> train -> evaluate experiments, one after another (resumable)")
    r.add_argument("names", nargs="+", metavar="name", help="experiments to run, in this order")
    add_executor(r, default=None)  # None: the scale's `executor:` key, else local
    r.set_defaults(func=run)
    pl = verb("plan", "what `run` would do for each experiment, and what is already on disk; runs nothing")
    pl.add_argument("names", nargs="+", metavar="name", help="experiments to plan")
    pl.set_defaults(func=plan)
    ls = verb("list", "the available experiments, each marked done / partial / not run")
    ls.set_defaults(func=listing)
    rep = verb("report", "all finished experiments side by side (report.md, report_<scale>.md)")
    rep.set_defaults(func=report)
    rel = verb("release", "publish a row's final checkpoint (no prompt LM) with a model card")
    rel.add_argument("name", help="the experiment whose checkpoint to release")
    rel.add_argument("--out", required=True, type=Path, help="the release folder, e.g. checkpoints/midas-2M-full")
    rel.add_argument("--original", type=Path, default=None, metavar="RESULTS_DIR", help="the card shows both "
                     "simulators: results of the same policy on the original VIMA-Bench (midas eval --backend vima)")  # fmt: skip
    rel.set_defaults(func=release)
