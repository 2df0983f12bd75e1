"""`midas experiment`: configs resolve to valid training configs at their scale (the CPU scale in the work tree,
the full suite in a store outside it), data directories are shared exactly when the data is the same, a run
resumes and sums its wall time per stage over sessions, and the reports put rows side by side (one table per
group at the CPU scale, the paper's Table 1 layout at the full scale)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import pytest
import yaml

from midas.bench.partitions import TRAIN_TASKS
from midas.contract import EVAL_SEED_BASE, RULES_VERSION, SCENE_VERSION
from midas.errors import ConfigError
from midas.evaluate.lockstep import episode_record
from midas.evaluate.results import SCHEMA, build_results
from midas.evaluate.suites import plan
from midas.experiments import catalog
from midas.experiments import run as pipeline
from midas.experiments.borrow import Borrowed, borrow_plan
from midas.experiments.catalog import (
    DEFAULT_SCALE,
    ROOT,
    STORE_ENV,
    data_dir,
    data_section,
    executor_of,
    experiment_names,
    load_experiment,
    train_config,
)
from midas.experiments.plan import list_lines, plan_text, row_status
from midas.experiments.reports import report, reports, table1_report
from midas.experiments.run import WALL_TIMES, StageClock, run_experiment, run_experiments
from midas.train.stages import plan_stages

REPO_EXPERIMENTS = Path(__file__).resolve().parents[1] / ROOT
ROWS = {n: load_experiment(n, REPO_EXPERIMENTS)[1].scale for n in experiment_names(REPO_EXPERIMENTS)}
FULL_ROWS = sorted(n for n, scale in ROWS.items() if scale == "full")
ICL_FULL_TASKS = tuple(t for t in TRAIN_TASKS if t not in ("twist", "follow_order"))


def _scale(**sections: dict | str) -> str:
    """A complete scale's YAML (one task, two episodes, one L1 evaluation), with the keys of `sections` changed."""
    scale: dict = {
        "data": {"partition": "train", "tasks": ["rotate"], "episodes_per_task": 2, "workers": 1},
        "train": {},
        "eval": {"partition": "L1", "episodes_per_task": 2, "workers": 1, "videos_per_task": 0},
    }
    for key, value in sections.items():
        scale[key] = {**scale[key], **value} if isinstance(value, dict) and key in scale else value
    return yaml.safe_dump(scale)


@pytest.fixture(autouse=True)
def _no_store_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """Results must not depend on the caller's MIDAS_EXPERIMENT_STORE."""
    monkeypatch.delenv(STORE_ENV, raising=False)


def test_unknown_experiment_names_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="valid experiments: .*midas_pretrain"):
        load_experiment("midas_pretrian", REPO_EXPERIMENTS)


@pytest.mark.parametrize("name", sorted(n for n, scale in ROWS.items() if scale == DEFAULT_SCALE))
def test_every_committed_experiment_fits_the_shared_scale(name: str) -> None:
    """Each row's overrides apply cleanly, and no stage runs longer than the scale's longest stage: a default
    left in place (e.g. the paper's 25790 two-step pretraining steps) would turn a 30-minute row into a day."""
    scale, exp = load_experiment(name, REPO_EXPERIMENTS)
    config = train_config(name, REPO_EXPERIMENTS)
    budget = max(scale.train["pretrain"]["steps"], scale.train["finetune"]["steps"])
    assert all(stage.steps <= budget for stage in plan_stages(config)), [(s.name, s.steps) for s in plan_stages(config)]
    assert config.out == str(REPO_EXPERIMENTS / "runs" / name)
    assert Path(config.data.path) == data_dir(data_section(scale, exp), REPO_EXPERIMENTS)


def test_rows_share_data_unless_their_data_section_differs() -> None:
    scale, pre = load_experiment("midas_pretrain", REPO_EXPERIMENTS)
    _, vima = load_experiment("vima", REPO_EXPERIMENTS)
    _, icl = load_experiment("icl_modified_ft", REPO_EXPERIMENTS)
    assert data_dir(data_section(scale, pre)) == data_dir(data_section(scale, vima))
    icl_data = data_section(scale, icl)
    assert "follow_motion" in icl_data.tasks and icl_data.episodes_per_task == scale.data.episodes_per_task
    assert data_dir(icl_data) != data_dir(data_section(scale, pre))


def test_the_sweep_rows_share_one_generation_and_differ_only_in_data_share_steps_size_depth_activation_matching() -> (
    None
):
    """The sweep generates 5000 demonstrations per task once; a 2000-per-task row keeps a prefix of it (seed-major,
    so each task keeps its share), and every row otherwise trains the full-suite recipe."""
    rows = sorted(n for n, scale in ROWS.items() if scale == "sweep")
    configs = {n: train_config(n, REPO_EXPERIMENTS) for n in rows}
    assert len(rows) == 13 and len({c.data.path for c in configs.values()}) == 1
    scale, exp = load_experiment(rows[0], REPO_EXPERIMENTS)
    tasks = ["rearrange_then_restore", "twist", "manipulate_old_neighbor", "pick_in_order_then_restore"]
    assert data_section(scale, exp).tasks == tasks and scale.data.episodes_per_task == 5000
    for name, config in configs.items():
        assert config.data.max_trajectories == (8000 if name.startswith("sweep_2k") else None)
        steps = (1000, 3000) if "_4k" in name else (500, 1500)
        assert (config.pretrain.steps, config.finetune.steps) == steps
        assert config.policy.embed_dim == (336 if name.endswith("_9M") else 256)
        assert config.policy.object_activation == (
            "gelu" if name.endswith(("_gelu", "_match", "_fusion", "_inject", "_light")) else "relu"
        )
        weight = 0.1 if name.endswith("_light") else 1.0 if name.endswith(("_match", "_fusion", "_inject")) else 0.0
        assert config.policy.match_weight == weight
        assert config.policy.match_inject == ("_inject" in name)
        assert config.policy.match_features == ("fusion" if name.endswith("_fusion") else "vit")
        assert config.policy.n_layers == (2 if name.endswith(("_9M", "_deep")) else 1)


def test_a_new_scene_revision_generates_its_data_anew(monkeypatch) -> None:
    """The same data section under another SCENE_VERSION gets another folder, so a run after a scene change never
    trains on what the older scenes drew."""
    scale, pre = load_experiment("midas_pretrain", REPO_EXPERIMENTS)
    now = data_dir(data_section(scale, pre))
    monkeypatch.setattr(catalog, "SCENE_VERSION", catalog.SCENE_VERSION + 1)
    assert data_dir(data_section(scale, pre)) != now


def test_a_row_file_with_a_yaml_error_is_one_line_naming_the_file_and_line(tmp_path: Path) -> None:
    """Found when a row's description held a bare ": ": the experiment verbs printed the parser's traceback."""
    from midas.errors import exit_code

    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "configs" / "bad.yaml").write_text("description: a row: with a colon\nscale: scale\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: YAML syntax error at line 1: mapping values") as err:
        load_experiment("bad", tmp_path)
    assert exit_code(err.value) == 2 and "\n" not in str(err.value)


@pytest.mark.parametrize("verb", [["plan", "midas_pretrain", "full_midas_pretrain"], ["list"]])
def test_experiment_plan_and_list_do_not_load_torch(verb: list[str]) -> None:
    """`experiment plan` counts every stage's steps (midas.train.stages) and `list` reads every row: both run in a
    fresh process through the real command line and import neither torch nor transformers."""
    import subprocess
    import sys

    code = (
        "import sys; from midas.cli import main; "
        f"code = main(['experiment', *{verb!r}]); "
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'transformers')); "
        "assert code == 0 and not heavy, (code, heavy[:5])"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert ("plan for midas_pretrain" if verb[0] == "plan" else "midas_pretrain") in done.stdout


def test_the_listing_keeps_its_columns_for_the_longest_name() -> None:
    """Every status starts in one column, so a long row name never runs into it."""
    names = experiment_names(REPO_EXPERIMENTS)
    lines = list_lines(names, REPO_EXPERIMENTS)
    longest = max(names, key=len)
    column = len(longest) + 2
    assert all(line[column:].split()[0] in ("done", "stale", "partial", "not") for line in lines)
    assert all(line.startswith(name + " ") for name, line in zip(names, lines))


def test_a_misspelt_data_key_is_refused_not_ignored() -> None:
    scale, row = load_experiment("midas_pretrain", REPO_EXPERIMENTS)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['data.task'\]; valid keys of data: \['partition', "):
        data_section(scale, dataclasses.replace(row, data={"task": ["rotate"]}))


SETTINGS = {"policy": "x", "backend": "midas", "partition": "L1", "episodes_per_task": 100, "seed_base": 0,
            "pure_text": False, "step_cap": "env", "segmentation": "ground truth"}  # fmt: skip
# What the typed reader needs of a results file's settings (midas.evaluate.results_file.RunSettings).


def _results(group: str, cells: list[tuple[int, str, float]]) -> dict:
    """A results document with these cells' rates (intervals of +-5 points), as the typed reader reads it."""
    settings = {**SETTINGS, "partition": group}
    tasks = [
        {"group": group, "task": task, "task_number": n, "status": "ok", "episodes": 100, "successes": int(pct),
         "success_pct": pct, "ci95_pct": [pct - 5, pct + 5]}
        for n, task, pct in cells
    ]  # fmt: skip
    return {"schema": SCHEMA, "settings": settings, "groups": [], "tasks": tasks}


def test_report_has_one_table_per_group_with_the_paper_row(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    rows = {
        "a": ("MIDAS w/ Pretrain", _results("L1", [(1, "visual_manipulation", 40.0), (3, "rotate", 60.0)])),
        "b": ("VIMA", _results("L1", [(1, "visual_manipulation", 10.0)])),
        "c": ("ICL MIDAS", _results("icl", [(10, "follow_motion", 20.0)])),
        "d": (None, None),
    }  # configured, never run: not in the report
    for name, (paper_row, results) in rows.items():
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"paper_row": paper_row, "overrides": []}))
        if results:
            (tmp_path / "results" / name).mkdir(parents=True)
            (tmp_path / "results" / name / "results.json").write_text(json.dumps(results))
    text = report(tmp_path).read_text()
    l1, icl = text.split("## L1")[1].split("## icl")
    assert "| a | 40 [35, 45] | 60 [55, 65] | 50.0 | 97.8 |" in l1
    assert "| b | 10 [5, 15] | - | 10.0 | 87.2 |" in l1
    assert "| c | 20 [15, 25] | 20.0 | 36.2 |" in icl and "| c |" not in l1
    assert "| d |" not in text


def test_a_queue_checks_every_row_before_running_the_first(monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[str] = []
    monkeypatch.setattr(pipeline, "run_experiment", lambda name, root, *engine: ran.append((name, *engine)))
    with pytest.raises(ValueError, match="unknown experiment 'midas_pretrian'"):
        run_experiments(["midas_pretrain", "midas_pretrian"], REPO_EXPERIMENTS)
    with pytest.raises(ConfigError, match="unknown executor 'spark'"):
        run_experiments(["midas_pretrain"], REPO_EXPERIMENTS, executor="spark")
    assert ran == []
    run_experiments(["midas_pretrain", "vima"], REPO_EXPERIMENTS)
    assert ran == [("midas_pretrain", None, None), ("vima", None, None)]


def test_the_executor_comes_from_the_command_line_then_the_scale() -> None:
    scale = load_experiment("midas_pretrain", REPO_EXPERIMENTS)[0]
    assert executor_of(scale) == ("local", None)
    ray = dataclasses.replace(scale, executor="ray", ray_address="auto")
    assert executor_of(ray) == ("ray", "auto")
    assert executor_of(dataclasses.replace(ray, ray_address=None), "local") == ("local", None)
    with pytest.raises(ConfigError, match="needs --executor ray"):
        executor_of(dataclasses.replace(scale, ray_address="auto"))


@pytest.mark.parametrize("name", FULL_ROWS)
def test_every_full_suite_row_fits_the_full_scale(name: str) -> None:
    """The same budget rule at the full scale; its data and run folders live in the store outside the work tree;
    it trains on all 13 training tasks and is evaluated on every task-level."""
    scale, exp = load_experiment(name, REPO_EXPERIMENTS)
    config = train_config(name, REPO_EXPERIMENTS)
    budget = max(scale.train["pretrain"]["steps"], scale.train["finetune"]["steps"])
    assert all(stage.steps <= budget for stage in plan_stages(config)), [(s.name, s.steps) for s in plan_stages(config)]
    store = Path("~/.cache/midas/experiments/full").expanduser()
    assert config.out == str(store / "runs" / name)
    assert Path(config.data.path) == data_dir(data_section(scale, exp), store)
    assert scale.data.partition == "train" and scale.eval.episodes_per_task == 100
    assert tuple(data_section(scale, exp).tasks) == TRAIN_TASKS
    if exp.suite:  # the in-context rows: T9 and T11 held out of the store's 13, measured on their two suites
        assert tuple(t for t in TRAIN_TASKS if t not in config.data.exclude_tasks) == ICL_FULL_TASKS
        assert exp.suite == "icl,new"
    else:
        assert (scale.eval.partition, scale.eval.tasks) == ("all", "all")


def test_the_full_rows_are_the_papers_three_and_ours_on_the_same_data_and_fine_tuning() -> None:
    main = ["full_midas_no_pretrain", "full_midas_no_pretrain_inject", "full_midas_pretrain",
            "full_midas_pretrain_inject", "full_vima"]  # fmt: skip
    assert set(main) <= set(FULL_ROWS)
    configs = {n: train_config(n, REPO_EXPERIMENTS) for n in main}
    assert len({c.data.path for c in configs.values()}) == 1
    stages = {n: {s.name: s.steps for s in plan_stages(c)} for n, c in configs.items()}
    assert len({st["finetune"] for st in stages.values()}) == 1
    assert "pretrain" in stages["full_midas_pretrain"] and "pretrain" not in stages["full_vima"]
    assert configs["full_vima"].policy.variant == "vima"
    ours, paper = configs["full_midas_pretrain_inject"], configs["full_midas_pretrain"]
    assert stages["full_midas_pretrain_inject"] == stages["full_midas_pretrain"]
    assert (ours.policy.object_activation, ours.policy.match_weight, ours.policy.match_inject) == ("gelu", 0.1, True)
    assert (
        dataclasses.replace(ours.policy, object_activation="relu", match_weight=0.0, match_inject=False) == paper.policy
    )  # the switches are its only difference
    assert "pretrain" not in stages["full_midas_no_pretrain_inject"]
    assert configs["full_midas_no_pretrain_inject"].policy == ours.policy  # w/ vs w/o pretraining at our recipe


@pytest.mark.parametrize(
    ("row", "switches", "finetune"),
    [
        ("full_midas_pretrain_inject_turn", {"turn_weight": 0.1, "turn_inject": True}, {}),
        ("full_midas_pretrain_inject_restore", {"start_inject": True}, {}),
        ("full_midas_pretrain_inject_idshare", {}, {"inverse_dynamics_prob": 0.25}),
        ("full_midas_pretrain_inject_fast", {"lm_input_grad": False}, {}),
    ],
)
def test_each_lever_row_is_the_release_row_plus_its_switches(row, switches, finetune) -> None:
    """Issue 35's levers are measured beside the released recipe, on its data and stages: only their switches differ."""
    lever, release = train_config(row, REPO_EXPERIMENTS), train_config("full_midas_pretrain_inject", REPO_EXPERIMENTS)
    assert lever.data.path == release.data.path
    assert {s.name: s.steps for s in plan_stages(lever)} == {s.name: s.steps for s in plan_stages(release)}
    assert lever.policy == dataclasses.replace(release.policy, **switches)
    assert lever.finetune == dataclasses.replace(release.finetune, **finetune)


def test_the_turn_stage_row_is_the_release_row_plus_the_stage() -> None:
    """The T9 lever row: the release's recipe with the turn's own modules, a 2000-step turn stage between its
    pretraining and fine-tuning, the other stages' steps unchanged."""
    lever, release = (
        train_config("full_midas_pretrain_inject_turnstage", REPO_EXPERIMENTS),
        train_config("full_midas_pretrain_inject", REPO_EXPERIMENTS),
    )
    switches = dict(turn_features="own", turn_weight=1.0, turn_inject=True)
    assert lever.policy == dataclasses.replace(release.policy, **switches) and lever.turn.steps == 2000
    assert [(s.name, s.steps) for s in plan_stages(lever)] == [("pretrain", 2500), ("turn", 2000), ("finetune", 7500)]
    assert dataclasses.replace(lever, policy=release.policy, turn=release.turn, out=release.out) == release
    assert "turn      2000 steps at batch 32" in plan_text("full_midas_pretrain_inject_turnstage", REPO_EXPERIMENTS)


def test_the_seed_row_is_the_release_row_with_another_seed() -> None:
    """The run-to-run noise row trains the released recipe unchanged but for the seed."""
    again, release = (
        train_config("full_midas_pretrain_inject_seed1", REPO_EXPERIMENTS),
        train_config("full_midas_pretrain_inject", REPO_EXPERIMENTS),
    )
    assert again.seed == 1 != release.seed
    assert dataclasses.replace(again, seed=release.seed, out=release.out) == release


def test_the_papers_other_rows_on_the_full_suite_change_one_thing_each() -> None:
    """Table 1's remaining rows, the prompt encoder, size and data rows are the paper configuration with the
    paper's one change each, on the same data and steps; the in-context rows read the
    same store with twist and follow_order held out."""
    base = train_config("full_midas_pretrain", REPO_EXPERIMENTS)
    changed = {
        "full_midas_masked_pretrain": lambda c: c.pretrain.objective == "masked",
        "full_midas_encdec": lambda c: c.policy.variant == "midas_encdec",
        "full_gato_obj": lambda c: c.policy.variant == "gato_obj" and not c.pretrain.enabled,
        "full_prompt_lm_only": lambda c: not c.policy.residual_connection,
        "full_size_4M": lambda c: c.policy.embed_dim > base.policy.embed_dim,
        "full_size_9M": lambda c: c.policy.embed_dim > train_config("full_size_4M", REPO_EXPERIMENTS).policy.embed_dim,
        "full_data_10": lambda c: c.data.max_trajectories == 2600,
        "full_data_50": lambda c: c.data.max_trajectories == 13000,
    }
    for name, check in changed.items():
        c = train_config(name, REPO_EXPERIMENTS)
        assert check(c) and c.data.path == base.data.path and c.finetune.steps == base.finetune.steps, name
    icl = [n for n in FULL_ROWS if n.startswith("full_icl_")]
    assert sorted(icl) == ["full_icl_midas", "full_icl_no_modified_ft", "full_icl_no_pretrain", "full_icl_pretrain_only",
                           "full_icl_vima"]  # fmt: skip
    configs = {n: train_config(n, REPO_EXPERIMENTS) for n in icl}
    assert all(c.data.path == base.data.path for c in configs.values())
    assert all(sorted(c.data.exclude_tasks) == ["follow_order", "twist"] for c in configs.values())
    assert (
        configs["full_icl_midas"].finetune.modified_ft_prob > 0
        and configs["full_icl_no_modified_ft"].finetune.modified_ft_prob == 0
    )
    assert (
        not configs["full_icl_pretrain_only"].finetune.enabled and not configs["full_icl_no_pretrain"].pretrain.enabled
    )


def test_the_long_row_doubles_the_full_suite_steps_on_an_extension_of_its_data() -> None:
    """experiments/long.yaml is the full suite with twice the steps and 3000 demonstrations per task. Its data is the
    full suite's extended: generation units are fixed seed ranges per chunk, so the 2000-per-task folder's units are
    exactly the first ones of the 3000-per-task plan, which is why a hard-linked copy of it is a valid start."""
    from midas.data.generate import plan_units

    full_scale, full = load_experiment("full_midas_pretrain", REPO_EXPERIMENTS)
    long_scale, long = load_experiment("long_midas_pretrain", REPO_EXPERIMENTS)
    steps = {
        n: {s.name: s.steps for s in plan_stages(train_config(n, REPO_EXPERIMENTS))}
        for n in ("full_midas_pretrain", "long_midas_pretrain")
    }
    assert steps["long_midas_pretrain"] == {k: 2 * v for k, v in steps["full_midas_pretrain"].items()}
    full_data, long_data = data_section(full_scale, full), data_section(long_scale, long)
    assert (full_data.episodes_per_task, long_data.episodes_per_task) == (2000, 3000)
    assert dataclasses.replace(full_data, episodes_per_task=0) == dataclasses.replace(long_data, episodes_per_task=0)
    assert long_scale.eval == full_scale.eval
    short = plan_units(full_data.tasks, 2000, 0, {})
    extended = plan_units(full_data.tasks, 3000, 0, {})
    per_task = {
        t: [(u.chunk, u.seed_start, u.seed_stop, u.target) for u in extended if u.task == t] for t in full_data.tasks
    }
    for t in full_data.tasks:
        assert [(u.chunk, u.seed_start, u.seed_stop, u.target) for u in short if u.task == t] == per_task[t][:20]


def test_the_store_env_var_moves_full_rows_only(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(STORE_ENV, str(tmp_path))
    full = train_config("full_midas_pretrain", REPO_EXPERIMENTS)
    assert full.out == str(tmp_path / "full" / "runs" / "full_midas_pretrain")
    assert Path(full.data.path).parent == tmp_path / "full" / "data"
    assert train_config("midas_pretrain", REPO_EXPERIMENTS).out == str(REPO_EXPERIMENTS / "runs" / "midas_pretrain")


def test_a_row_naming_an_unknown_scale_is_refused(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "configs" / "x.yaml").write_text("scale: ful\n")
    with pytest.raises(ValueError, match="experiment 'x' names scale 'ful'; valid scales: scale"):
        load_experiment("x", tmp_path)


def _tiny_root(root: Path, store: Path) -> None:
    """A scale with a store, two stages of two steps, and a row on it."""
    (root / "configs").mkdir(parents=True)
    scale = {
        "store": str(store),
        "data": {"partition": "train", "tasks": ["rotate"], "episodes_per_task": 2, "workers": 1},
        "train": {"policy": "2M", "pretrain": {"steps": 2}, "finetune": {"steps": 2}},
        "eval": {"partition": "all", "tasks": "all", "episodes_per_task": 1, "workers": 1, "videos_per_task": 0},
    }
    (root / "tiny.yaml").write_text(yaml.safe_dump(scale))
    (root / "configs" / "row.yaml").write_text(yaml.safe_dump({"scale": "tiny", "paper_row": None, "overrides": []}))


def test_a_run_resumes_from_its_store_and_sums_wall_time_over_sessions(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    root, store = tmp_path / "experiments", tmp_path / "store"
    _tiny_root(root, store)
    calls: dict[str, list] = {"generate": [], "train": [], "evaluate": []}

    def fake_train(config, resume: bool) -> str:
        calls["train"].append(resume)
        for stage in plan_stages(config):
            (Path(config.out) / stage.name / "final").mkdir(parents=True)
            (Path(config.out) / stage.name / "final" / "model.safetensors").write_bytes(b"w")
        return str(Path(config.out) / "finetune" / "final")

    def fake_evaluate(policy: str, **kw) -> dict:
        calls["evaluate"].append((policy, kw))
        for name in ("results.json", "results.md", "results.csv"):
            (Path(kw["out"]) / name).parent.mkdir(parents=True, exist_ok=True)
            (Path(kw["out"]) / name).write_text(name)
        return {}

    monkeypatch.setattr("midas.data.generate.generate", lambda out, **kw: calls["generate"].append(out))
    monkeypatch.setattr("midas.train.train", fake_train)
    monkeypatch.setattr("midas.evaluate.runner.evaluate", fake_evaluate)
    run = store / "tiny" / "runs" / "row"
    run.mkdir(parents=True)
    (run / WALL_TIMES).write_text(json.dumps({"sessions": 2, "seconds": {"data": 60.0, "pretrain": 600.0}}))

    out = run_experiment("row", root)
    assert out == root / "results" / "row" and (out / "results.json").read_text() == "results.json"
    assert Path(calls["generate"][0]).parent == store / "tiny" / "data"
    policy, kw = calls["evaluate"][0]
    assert policy == str(run / "finetune" / "final") and kw["out"] == run / "eval" and kw["tasks"] == "all"
    command = (out / "command.txt").read_text()
    assert f"# scale: {root / 'tiny'}.yaml (store {store / 'tiny'})" in command
    assert "# wall time 11.0 min in 3 session(s): data 1.0, pretrain 10.0, finetune 0.0, evaluate 0.0 min" in command

    run_experiment("row", root)  # a later session: training is finished, only the (resumable) evaluation reruns
    assert calls["train"] == [True] and len(calls["evaluate"]) == 2
    assert json.loads((run / WALL_TIMES).read_text())["sessions"] == 4


def test_a_row_that_differs_only_in_fine_tuning_borrows_the_finished_pretraining(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The second row pretrains nothing: it hard-links the first row's pretraining (made with its config on every
    field pretraining reads), takes its metrics records, and says so in command.txt with the minutes it took there;
    a row with another learning rate borrows nothing, and a row with a checkpoint of its own never borrows."""
    root, store = tmp_path / "experiments", tmp_path / "store"
    _tiny_root(root, store)
    for name, overrides in {"row_ft": ["finetune.steps=3"], "row_lr": ["optim.lr=1e-3"]}.items():
        (root / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"scale": "tiny", "overrides": overrides}))
    trained: dict[str, list[str]] = {}

    def fake_train(config, resume: bool) -> str:
        out = Path(config.out)
        for stage in plan_stages(config):
            final = out / stage.name / "final"
            if not final.is_dir():
                trained.setdefault(out.name, []).append(stage.name)
                final.mkdir(parents=True)
                (final / "model.safetensors").write_bytes(out.name.encode())
                config.save(final / "train_config.json")
                with (out / "metrics.jsonl").open("a") as f:
                    f.write(json.dumps({"stage": stage.name, "step": 2, "loss": 1.0}) + "\n")
        return str(out / "finetune" / "final")

    def fake_evaluate(policy: str, **kw) -> dict:
        for name in ("results.json", "results.md", "results.csv"):
            Path(kw["out"]).mkdir(parents=True, exist_ok=True)
            (Path(kw["out"]) / name).write_text(name)
        return {}

    monkeypatch.setattr("midas.data.generate.generate", lambda out, **kw: None)
    monkeypatch.setattr("midas.train.train", fake_train)
    monkeypatch.setattr("midas.evaluate.runner.evaluate", fake_evaluate)
    runs = store / "tiny" / "runs"
    run_experiment("row", root)
    (runs / "row" / WALL_TIMES).write_text(json.dumps({"sessions": 1, "seconds": {"pretrain": 600.0}}))
    assert "pretrain  2 steps at batch 128 (to borrow from row)" in plan_text("row_ft", root)
    assert "to borrow" not in plan_text("row_lr", root)

    out = run_experiment("row_ft", root)
    assert trained == {"row": ["pretrain", "finetune"], "row_ft": ["finetune"]}
    lent = runs / "row_ft" / "pretrain" / "final" / "model.safetensors"
    assert (
        lent.read_bytes() == b"row"
        and lent.stat().st_ino == (runs / "row" / lent.relative_to(runs / "row_ft")).stat().st_ino
    )
    stages = [json.loads(ln)["stage"] for ln in (runs / "row_ft" / "metrics.jsonl").read_text().splitlines()]
    assert stages == ["pretrain", "finetune"]
    assert "pretrain borrowed from row (not counted, 10.0 min there)" in (out / "command.txt").read_text()

    run_experiment("row_lr", root)
    assert trained["row_lr"] == ["pretrain", "finetune"]
    (runs / "row_own" / "pretrain" / "step_00000001").mkdir(parents=True)
    config = train_config("row_ft", root)
    assert borrow_plan(runs / "row_own", config) is None
    assert borrow_plan(runs / "row_ft2", config) == Borrowed(runs / "row_ft", ("pretrain", "finetune"))  # all of it


def test_the_stage_clock_charges_the_current_stage_and_saves_while_running(tmp_path: Path) -> None:
    stage = ["pretrain"]
    clock = StageClock(tmp_path / WALL_TIMES, tick=0.02)
    with clock.timing(lambda: stage[0]):
        on_disk: dict = {}
        deadline = time.monotonic() + 30  # waits for the clock's thread, however loaded the machine is
        while on_disk.get("pretrain", 0) <= 0.05 and time.monotonic() < deadline:
            time.sleep(0.05)
            path = tmp_path / WALL_TIMES
            on_disk = json.loads(path.read_text())["seconds"] if path.is_file() else {}
        stage[0] = "finetune"
        time.sleep(0.15)
    seconds = clock.data["seconds"]
    assert on_disk.get("pretrain", 0) > 0.05  # a kill -9 here would keep this much
    assert seconds["pretrain"] >= on_disk["pretrain"] and seconds["finetune"] > 0.1
    assert json.loads((tmp_path / WALL_TIMES).read_text())["seconds"] == seconds


def _full_results(partition: str, wins: int, tasks: list[str] | None = None) -> dict:
    """A results document from the real builder: every task of the partition (or `tasks`), 2 episodes, `wins` of
    them won."""
    cells, items = plan(partition, tasks, 2, EVAL_SEED_BASE, 0)
    rows = [episode_record(it, "success" if it.index < wins else "step limit", "") for it in items]
    return build_results(cells, rows, {**SETTINGS, "partition": partition}, {})


def test_a_scale_evaluated_on_one_level_reports_that_level_only_and_says_so(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "sweep.yaml").write_text(_scale(store="x"))
    (tmp_path / "configs" / "sweep_a.yaml").write_text(yaml.safe_dump({"scale": "sweep", "paper_row": None}))
    (tmp_path / "results" / "sweep_a").mkdir(parents=True)
    (tmp_path / "results" / "sweep_a" / "results.json").write_text(json.dumps(_full_results("L1", 1)))
    text = table1_report("sweep", tmp_path).read_text()
    assert "evaluated on L1, on the tasks it trained on, 2 episodes per task-level" in text
    assert "## L1 (placement_generalization)" in text and "| sweep_a | 50 [9, 91] |" in text
    assert "## L2" not in text and "## L4" not in text  # no empty tables for levels it was not evaluated on


def test_a_scale_trained_on_a_few_tasks_reports_only_the_measured_task_columns(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "sweep.yaml").write_text(_scale(store="x"))
    for name, tasks in {"sweep_a": ["rearrange_then_restore", "twist"], "sweep_b": ["twist"]}.items():
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"scale": "sweep", "paper_row": None}))
        (tmp_path / "results" / name).mkdir(parents=True)
        (tmp_path / "results" / name / "results.json").write_text(json.dumps(_full_results("L1", 2, tasks)))
    text = table1_report("sweep", tmp_path).read_text()
    assert "| policy | T5 | T9 | mean |" in text  # T1-T4, T6, T7, T11-T17: measured by no row
    assert "| sweep_b | - | 100 [34, 100] | 100.0 (1/13 tasks) |" in text  # a task one row lacks stays as "-"


def test_the_full_scale_report_is_the_papers_table_1_layout(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "full.yaml").write_text(_scale(store="x", eval={"partition": "all"}))
    rows = {
        "full_a": ("full", "MIDAS w/ Pretrain", _full_results("all", 1)),
        "full_b": ("full", "VIMA", _full_results("L1", 2)),
        "cpu": ("scale", "VIMA", _full_results("L1", 0)),
    }
    for name, (scale, paper_row, results) in rows.items():
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"scale": scale, "paper_row": paper_row}))
        (tmp_path / "results" / name).mkdir(parents=True)
        (tmp_path / "results" / name / "results.json").write_text(json.dumps(results))
    paths = reports(tmp_path)
    assert paths == [tmp_path / "report.md", tmp_path / "report_full.md"]
    assert "full_" not in paths[0].read_text() and "| cpu |" in paths[0].read_text()
    text = paths[1].read_text()
    assert "| cpu |" not in text
    levels = dict(part.split("\n", 1) for part in text.split("## ")[1:])
    assert list(levels) == [
        "L1 (placement_generalization)",
        "L2 (combinatorial_generalization)",
        "L3 (novel_object_generalization)",
        "L4 (novel_task_generalization)",
    ]
    l1, l2, l3, l4 = levels.values()
    half = "50 [9, 91]"
    assert "| policy | T1 | T2 | T3 | T4 | T5 | T6 | T7 | T9 | T11 | T12 | T15 | T16 | T17 | mean |" in l1
    assert (
        f"| full_a | {' | '.join([half] * 13)} | 50.0 |\n| paper (reference): MIDAS w/ Pretrain | 98.5 | 100.0 |" in l1
    )
    assert "| full_b | 100 [34, 100] |" in l1 and "| paper (reference): VIMA | - | - |" in l1 and "| 87.2 |" in l1
    assert "full_b" not in l2 + l3 + l4  # evaluated on L1 only
    assert "| policy | T1 | T2 | T3 | T4 | T5 | T6 | T7 | T9 | T11 | T15 | T16 | T17 | mean |" in l3  # no T12 at L3
    assert (
        f"| policy | T8 | T10 | T13 | T14 | mean |\n|---|---|---|---|---|---|\n| full_a | {' | '.join([half] * 4)} | 50.0 |"
        in l4
    )
    assert "| paper (reference): MIDAS w/ Pretrain | 97.5 | 41.0 | 1.0 | 97.0 | 59.1 |" in l4


def test_list_marks_rows_and_run_prints_its_plan_with_an_estimate(tmp_path: Path) -> None:
    root, store = tmp_path / "experiments", tmp_path / "store"
    _tiny_root(root, store)
    assert row_status("row", root) == "not run"
    assert "estimate  none yet" in plan_text("row", root)
    (store / "tiny" / "runs" / "row" / "pretrain").mkdir(parents=True)
    assert row_status("row", root) == "partial"
    text = plan_text("row", root)
    assert "data      2 oracle episodes (2 x 1 tasks, partition train); 0 already in" in text
    assert "pretrain  2 steps" in text and "finetune  2 steps" in text
    assert "evaluate  " in text and "1 x " in text
    (root / "configs" / "twice.yaml").write_text(yaml.safe_dump({"scale": "tiny", "overrides": ["finetune.steps=6"]}))
    (root / "results" / "twice").mkdir(parents=True)
    (root / "results" / "twice" / "results.json").write_text("{}")
    (root / "results" / "twice" / "command.txt").write_text(
        "midas experiment run twice\n# wall time 16.0 min in 1 session(s)\n"
    )
    assert row_status("twice", root) == "done"
    for scene, rules, status in (
        (SCENE_VERSION, RULES_VERSION, "done"),
        (4, None, "stale"),
        (SCENE_VERSION, 2, "stale"),
    ):
        settings = {"scene_version": scene, "rules_version": rules}
        (root / "results" / "twice" / "results.json").write_text(json.dumps({"settings": settings}))
        assert row_status("twice", root) == status, (scene, rules)
    assert "estimate  ~8 min from scratch (median of 1 timed rows" in plan_text("row", root)  # 16 min x 4 / 8 steps


def test_plan_projects_what_is_left_from_saved_stage_rates(tmp_path: Path) -> None:
    from midas.pipeline_rates import RATES_FILE, StageRates, save_rates

    root, store = tmp_path / "experiments", tmp_path / "store"
    _tiny_root(root, store)
    assert "rates " not in plan_text("row", root)
    rates = StageRates(
        gen_workers=1, gen_episodes_per_s=0.02, gen_startup_s=0.0, policy="2M", batch_size=128,
        steps_per_s={"pretrain": 0.01, "finetune": 0.01}, read_s_per_trajectory=0.0, train_startup_s=0.0,
        eval_workers=1, eval_episodes_per_s=1.0, eval_startup_s=0.0, measured="2026-12-24",
    )  # fmt: skip
    save_rates(root / RATES_FILE, rates)
    line = next(ln for ln in plan_text("row", root).splitlines() if ln.lstrip().startswith("rates"))
    # 2 episodes at 0.02/s, 2 steps at 0.01/s per stage, 42 evaluation episodes at 1/s
    assert "data 1.7, pretrain 3.3, finetune 3.3, evaluate 0.7 min" in line
    assert "measured 2026-12-24" in line


def test_plan_says_what_a_run_would_do_and_runs_nothing(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from midas.cli import main

    monkeypatch.chdir(REPO_EXPERIMENTS.parent)
    monkeypatch.setenv(STORE_ENV, str(tmp_path))
    assert main(["experiment", "plan", "long_midas_pretrain", "full_vima"]) == 0
    out = capsys.readouterr().out
    long, vima = out.split("plan for full_vima")
    assert "39000 oracle episodes (3000 x 13 tasks, partition train); 0 already in" in long
    assert "pretrain  5000 steps" in long and "finetune  15000 steps" in long
    assert "pretrain" not in vima and "evaluate  4200 episodes" in vima
    assert list(tmp_path.iterdir()) == []
    assert main(["experiment", "plan", "long_midas_pretrain", "long_midas_pretrian"]) == 2
    captured = capsys.readouterr()
    assert "plan for" not in captured.out and "unknown experiment 'long_midas_pretrian'" in captured.err


def test_outside_a_checkout_the_commands_say_where_they_looked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    from midas.cli import main

    repo_experiments = Path(__file__).parents[1] / "experiments"
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MIDAS_EXPERIMENTS", raising=False)
    assert main(["experiment", "list"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"no experiments at {tmp_path / 'experiments'}" in err[0] and "MIDAS_EXPERIMENTS" in err[0]
    assert main(["experiment", "list", "--experiments", str(repo_experiments)]) == 0
    assert "full_midas_pretrain_inject" in capsys.readouterr().out
    monkeypatch.setenv("MIDAS_EXPERIMENTS", str(repo_experiments))
    assert main(["experiment", "plan", "full_midas_pretrain_inject"]) == 0


@pytest.mark.parametrize(
    ("scale", "row", "message"),
    [
        (
            _scale(eval={"episodes_per_tasks": 3}),
            {},
            r"unknown key\(s\) \['eval.episodes_per_tasks'\]; valid keys of eval: \['partition', 'episodes_per_task'",
        ),
        (_scale(stor="x"), {}, r"unknown key\(s\) \['stor'\]; valid keys: \['data', 'train', 'eval', 'store'"),
        (_scale(data={"episodes_per_task": "many"}), {}, r"data.episodes_per_task: expected an integer, got 'many'"),
        (_scale(eval={"workers": -1}), {}, r"eval: evaluation setting workers must be >= 0, got -1"),
        (
            yaml.safe_dump({"data": {}, "train": {}, "eval": {}}),
            {},
            r"missing key\(s\) \['data.partition', 'data.tasks'",
        ),
        (
            _scale(),
            {"overides": ["seed=1"]},
            r"configs/row.yaml: unknown key\(s\) \['overides'\]; valid keys: \['description'",
        ),
        (
            _scale(),
            {"data": {"task": ["twist"]}},
            r"unknown key\(s\) \['data.task'\]; valid keys of data: \['partition'",
        ),
        (_scale(), {"overrides": ["optim.lrr=1"]}, r"unknown key\(s\) \['optim.lrr'\]; valid keys of optim: \['lr'"),
    ],
)
def test_a_bad_scale_or_row_is_refused_before_work_starts_naming_the_dotted_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, scale: str, row: dict, message: str
) -> None:
    """Every key of a scale and a row is checked when the row is planned or queued, with the dotted key and the
    valid keys in one line (exit code 2), so a typo costs no generation, training or evaluation."""
    from midas.errors import exit_code

    (tmp_path / "configs").mkdir()
    (tmp_path / "tiny.yaml").write_text(scale)
    (tmp_path / "configs" / "row.yaml").write_text(yaml.safe_dump({"scale": "tiny", **row}))
    monkeypatch.setattr(pipeline, "run_experiment", lambda *a: pytest.fail("a row ran"))
    for verb in (lambda: run_experiments(["row"], tmp_path), lambda: plan_text("row", tmp_path)):
        with pytest.raises(ConfigError, match=message) as err:
            verb()
        assert exit_code(err.value) == 2 and "\n" not in str(err.value)


def test_rows_on_other_scenes_or_rules_never_share_a_table(tmp_path: Path) -> None:
    """One section per (SCENE_VERSION, RULES_VERSION), newest first, each with its own level tables."""
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    (tmp_path / "full.yaml").write_text(_scale(store="x", eval={"partition": "all"}))
    for name, scene, rules in (("old", 4, None), ("new", 10, 3)):
        doc = _full_results("L1", 1)
        doc["settings"] = {**doc["settings"], "scene_version": scene, "rules_version": rules}
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"scale": "full", "paper_row": None}))
        (tmp_path / "results" / name).mkdir(parents=True)
        (tmp_path / "results" / name / "results.json").write_text(json.dumps(doc))
    text = table1_report("full", tmp_path).read_text()
    new, old = text.split("## SCENE_VERSION 10, RULES_VERSION 3")[1].split(
        "## SCENE_VERSION 4, rules version not recorded"
    )
    assert "### L1 (placement_generalization)" in new and "| new |" in new and "| old |" not in new
    assert "### L1 (placement_generalization)" in old and "| old |" in old and "| new |" not in old


def test_the_full_report_draws_its_curves_and_the_in_context_table(tmp_path: Path) -> None:
    """A scale's curves become a table of level means with intervals and a plot, from one revision's rows only;
    an ICL row gets the in-context table with the paper's per-task line for its row."""
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    curves = {"size": {"title": "Model size", "x_label": "M parameters", "rows": {"small": 2, "big": 9, "huge": 20}}}
    (tmp_path / "full.yaml").write_text(_scale(store="x", eval={"partition": "all"}, curves=curves))
    for name, wins, scene, paper_row, partition in (
        ("small", 1, 10, None, "all"),
        ("big", 2, 10, None, "all"),
        ("huge", 2, 4, None, "all"),  # another scene revision: not a point of the SCENE_VERSION 10 curve
        ("icl_row", 1, 10, "ICL MIDAS", "icl"),
    ):
        doc = _full_results(partition, wins)
        doc["settings"] = {**doc["settings"], "scene_version": scene, "rules_version": 3}
        (tmp_path / "configs" / f"{name}.yaml").write_text(yaml.safe_dump({"scale": "full", "paper_row": paper_row}))
        (tmp_path / "results" / name).mkdir(parents=True)
        (tmp_path / "results" / name / "results.json").write_text(json.dumps(doc))
    text = table1_report("full", tmp_path).read_text()
    new, old = text.split("## SCENE_VERSION 10, RULES_VERSION 3")[1].split("## SCENE_VERSION 4, RULES_VERSION 3")
    assert "| 2 | small | 50.0 [" in new and "| 9 | big | 100.0 [" in new and "| huge |" not in new
    assert "Not measured yet: huge." in new and "![Model size](report_full_size_scene10_rules3.png)" in new
    png = tmp_path / "report_full_size_scene10_rules3.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| 20 | huge |" in old and "report_full_size_scene4" not in old  # one point: a table, no plot
    assert not (tmp_path / "report_full_size_scene4_rules3.png").exists()
    icl = new.split("### icl: the in-context suite")[1].split("###")[0]
    assert "| icl_row | 50 [9, 91] | 50 [9, 91] | 50 [9, 91] | 50.0 |" in icl
    assert "| paper (reference): ICL MIDAS | 26.5 | 74.0 | 8.0 | 36.2 |" in icl


def test_a_curve_naming_no_row_of_its_scale_is_refused(tmp_path: Path) -> None:
    (tmp_path / "configs").mkdir()
    (tmp_path / "scale.yaml").write_text(_scale())
    curves = {"size": {"title": "t", "x_label": "x", "rows": {"smal": 2}}}
    (tmp_path / "full.yaml").write_text(_scale(store="x", curves=curves))
    (tmp_path / "configs" / "small.yaml").write_text(yaml.safe_dump({"scale": "full"}))
    with pytest.raises(ConfigError, match=r"curves.size names 'smal', not a row of"):
        table1_report("full", tmp_path)
    (tmp_path / "full.yaml").write_text(_scale(store="x", curves={"size": {"title": "t", "x_label": "x", "rows": 2}}))
    with pytest.raises(ConfigError, match=r"curves.size.rows: expected a mapping"):
        table1_report("full", tmp_path)
