"""midas.pipeline_rates: the projection arithmetic the pipeline benchmark and `experiment plan` share."""

from __future__ import annotations

import pytest

from midas.pipeline_rates import Recipe, StageRates, load_rates, project, save_rates


def _rates(**kw) -> StageRates:
    base = dict(
        gen_workers=2, gen_episodes_per_s=10.0, gen_startup_s=5.0, policy="2M", batch_size=16,
        steps_per_s={"pretrain": 2.0, "finetune": 4.0}, read_s_per_trajectory=0.002, train_startup_s=10.0,
        eval_workers=2, eval_episodes_per_s=20.0, eval_startup_s=3.0,
    )  # fmt: skip
    return StageRates(**{**base, **kw})


def _recipe(**kw) -> Recipe:
    base = dict(
        episodes=1000, gen_workers=2, stage_steps={"pretrain": 100, "finetune": 400}, batch_size=16, policy="2M",
        trajectories=500, eval_episodes=200, eval_workers=2,
    )  # fmt: skip
    return Recipe(**{**base, **kw})


def test_projection_is_rates_times_amounts_plus_start_up():
    p = project(_recipe(), _rates())
    assert p.seconds["data"] == pytest.approx(5 + 1000 / 10)
    assert p.seconds["pretrain"] == pytest.approx(10 + 500 * 0.002 + 100 / 2)  # start-up and first reads once
    assert p.seconds["finetune"] == pytest.approx(400 / 4)
    assert p.seconds["evaluate"] == pytest.approx(3 + 200 / 20)
    assert p.total == pytest.approx(sum(p.seconds.values())) and not p.assumptions
    assert p.summary().startswith(f"~{p.total / 60:.0f} min")


def test_nothing_to_do_costs_nothing_and_differences_are_said():
    p = project(_recipe(episodes=0, eval_episodes=0, stage_steps={"pretrain": 0, "finetune": 400}), _rates())
    assert p.seconds["data"] == 0 and p.seconds["evaluate"] == 0 and "pretrain" not in p.seconds
    assert p.seconds["finetune"] == pytest.approx(10 + 500 * 0.002 + 100)  # the first stage that runs pays start-up
    q = project(_recipe(gen_workers=4, batch_size=32, policy="20M", stage_steps={"pretrain2": 10}), _rates())
    assert q.seconds["data"] == pytest.approx(5 + 1000 / 20)
    assert q.seconds["pretrain2"] == pytest.approx(10 + 1 + 10 / (3.0 / 2))  # mean rate, halved by the batch
    assert len(q.assumptions) == 4


def test_rates_round_trip_and_missing_file(tmp_path):
    path = tmp_path / "rates.json"
    assert load_rates(path) is None
    save_rates(path, _rates(note="quiet"))
    assert load_rates(path) == _rates(note="quiet")
    path.write_text("{not json")
    assert load_rates(path) is None


def test_recipe_for_counts_a_training_config_and_skips_finished_stages():
    from midas.pipeline_rates import recipe_for
    from midas.train.config import TrainConfig

    config = TrainConfig.from_dict(
        {"out": "run", "data": {"path": "d", "val_fraction": 0.02}, "optim": {"batch_size": 16},
         "pretrain": {"steps": 25}, "finetune": {"steps": 75}}
    )  # fmt: skip
    r = recipe_for(config, episodes=1000, gen_workers=2, eval_episodes=4200, eval_workers=2, policy="2M")
    assert r.stage_steps == {"pretrain": 25, "finetune": 75} and r.trajectories == 980 and r.batch_size == 16
    done = recipe_for(config, episodes=0, gen_workers=2, eval_episodes=0, eval_workers=2, policy="2M",
                      done_stages={"pretrain"}, dataset_episodes=1000)  # fmt: skip
    assert done.stage_steps == {"pretrain": 0, "finetune": 75} and done.trajectories == 980 and done.episodes == 0
    trained = recipe_for(config, episodes=0, gen_workers=2, eval_episodes=10, eval_workers=2, policy="2M",
                         done_stages={"pretrain", "finetune"}, dataset_episodes=1000)  # fmt: skip
    assert trained.trajectories == 0 and project(trained, _rates()).seconds == {"data": 0.0, "evaluate": 3 + 10 / 20}
