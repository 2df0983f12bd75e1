"""The pictures a person looks at: rollout GIFs show each action's motion with its pick and place points marked,
recording never changes the episode, prompt thumbnails show white objects, `data show` draws the prompt with its
images, and the evaluation plot says what it shows with its legend outside the bars."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from midas.bench import camera as cam
from midas.bench.constants import IMAGE_HEIGHT, IMAGE_WIDTH
from midas.bench.env import MidasEnv
from midas.bench.runner import run_episode
from midas.bench.video import (
    LABEL_H,
    MARGIN,
    SCALE,
    TILE_GREY,
    VIEW_W,
    Recorder,
    action_marks,
    compose_frame,
    prompt_strip,
    thumbnail,
)
from midas.contract import EVAL_SEED_BASE, VIEWS


def _gif_frames(path: Path) -> list[np.ndarray]:
    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    return frames


def _oracle_run(task: str, seed: int, record: bool) -> tuple[list[dict], list, bool, Recorder | None]:
    """Actions, final object positions and success of one oracle episode, stepped through a Recorder or not."""
    env = MidasEnv(task, "L1")
    try:
        obs, _ = env.reset(seed=seed)
        recorder = Recorder(env) if record else None
        if recorder is not None:
            recorder.start(obs)
        actions, info = [], {}
        while (action := env.oracle_action()) is not None:
            actions.append({k: np.asarray(v).tolist() for k, v in action.items()})
            _, _, terminated, truncated, info = (recorder or env).step(action)
            if terminated or truncated:
                break
        poses = [env.world.pose(b)[0].tolist() for b in sorted(env.world.objects)]
        return actions, poses, bool(info.get("success")), recorder
    finally:
        env.close()


@pytest.mark.parametrize("task", ["rearrange", "sweep_without_exceeding"])
def test_recording_renders_frames_during_each_action_and_changes_nothing(task: str) -> None:
    plain = _oracle_run(task, EVAL_SEED_BASE, record=False)
    recorded = _oracle_run(task, EVAL_SEED_BASE, record=True)
    assert recorded[:3] == plain[:3]  # same actions, same final poses (exactly), same outcome
    recorder = recorded[3]
    assert recorder is not None and len(recorder.motion) == len(plain[0]) >= 1
    assert all(len(frames) >= 5 for frames in recorder.motion)  # a pick-and-place is ~55 sim steps, a push ~150
    first, middle = recorder.observations[0]["top"], recorder.motion[0][len(recorder.motion[0]) // 2]["top"]
    assert not np.array_equal(first, middle)  # the frames show the scene changing, not copies of the observation


def test_a_one_step_rollout_gif_has_the_motion_between_its_observations(tmp_path: Path) -> None:
    env = MidasEnv("visual_manipulation", "L1")
    try:
        recorder = Recorder(env)
        result, _ = run_episode(env, EVAL_SEED_BASE, recorder=recorder)
        path = recorder.write(tmp_path / "t1.gif", env.prompt, env.prompt_assets, "T1", result.reason)
    finally:
        env.close()
    assert result.steps == 1
    frames = _gif_frames(path)
    assert len(frames) > 2 + 3  # before, at least a few motion frames, after
    durations = []
    im = Image.open(path)
    for k in range(im.n_frames):
        im.seek(k)
        durations.append(im.info["duration"])
    assert durations[0] > durations[1] and durations[-1] > durations[1]  # observations held, motion played as a clip


def test_projection_matches_the_cameras_pixel_mapping() -> None:
    for x, y in [(0.3, -0.4), (0.5, 0.0), (0.7, 0.35)]:
        assert cam.project(cam.TOP, (x, y, 0.0)) == pytest.approx(cam.world_to_top_pixel(x, y), abs=1e-3)
        assert cam.project(cam.FRONT, (x, y, 0.0))[0] == pytest.approx(177.5 * x - 9.0, abs=1.0)  # the original's
        assert cam.project(cam.FRONT, (x, y, 0.05))[0] < cam.project(cam.FRONT, (x, y, 0.0))[0] - 5  # higher = up


def test_marks_are_drawn_at_the_projected_pick_and_place_points() -> None:
    views = {v: np.full((3, IMAGE_HEIGHT, IMAGE_WIDTH), 50, np.uint8) for v in VIEWS}
    header = Image.new("RGB", (10, 40), "white")
    marks = action_marks((0.4, -0.2), (0.6, 0.25))
    plain = np.asarray(compose_frame(views, header, "caption"))
    marked = np.asarray(compose_frame(views, header, "caption", marks))
    top = header.height + 22 + LABEL_H
    for k, view in enumerate(VIEWS):
        x0 = MARGIN + k * (VIEW_W + MARGIN)
        for row, col in marks[view]:
            r, c = int(top + SCALE * row), int(x0 + SCALE * col)
            patch = (slice(r - 10, r + 11), slice(c - 10, c + 11))
            assert np.abs(marked[patch].astype(int) - plain[patch]).sum() > 0, (view, row, col)
    far = (slice(top + 5, top + 15), slice(MARGIN + 5, MARGIN + 15))  # a corner of the front view, far from both
    assert np.array_equal(marked[far], plain[far])


def test_a_white_object_thumbnail_sits_on_a_grey_tile_with_an_outline() -> None:
    rgb = np.full((3, IMAGE_HEIGHT, IMAGE_WIDTH), 255, np.uint8)  # a white object on the white studio background
    segm = np.full((IMAGE_HEIGHT, IMAGE_WIDTH), 255, np.uint8)
    segm[40:80, 100:140] = 0
    thumb = np.asarray(thumbnail({"rgb": {"top": rgb}, "segm": {"top": segm}, "placeholder_type": "object"}))
    assert tuple(thumb[0, 0]) != (255, 255, 255) and tuple(thumb[0, 0]) == tuple(thumb[0, -1])  # the outline
    assert tuple(thumb[2, 2]) == TILE_GREY  # background inside the outline
    h, w = thumb.shape[:2]
    assert tuple(thumb[h // 2, w // 2]) == (255, 255, 255)  # the object keeps its colour


def test_the_prompt_strip_puts_the_images_where_the_words_refer_to_them() -> None:
    rgb = np.zeros((3, IMAGE_HEIGHT, IMAGE_WIDTH), np.uint8)
    segm = np.full((IMAGE_HEIGHT, IMAGE_WIDTH), 255, np.uint8)
    segm[40:80, 100:140] = 0
    asset = {"rgb": {"top": rgb}, "segm": {"top": segm}, "placeholder_type": "object"}
    with_image = np.asarray(prompt_strip("Put the {dragged_obj}.", {"dragged_obj": asset}))
    text_only = np.asarray(prompt_strip("Put the {dragged_obj}.", {}))
    assert with_image.shape[0] > text_only.shape[0]  # as tall as the thumbnail
    assert (np.abs(with_image.astype(int) - TILE_GREY).sum(axis=-1) == 0).sum() > 50


def test_data_show_draws_the_prompt_images_above_the_frames(tmp_path: Path) -> None:
    from midas.data.generate import generate
    from midas.data.inspect import show_trajectory

    generate(str(tmp_path / "ds"), tasks=["visual_manipulation"], episodes_per_task=1)
    path = Path(show_trajectory(tmp_path / "ds", 0, tmp_path / "show.gif"))
    frames = _gif_frames(path)
    assert len(frames) == 2  # one action: before and after
    views_h = 22 + LABEL_H + SCALE * IMAGE_HEIGHT + MARGIN
    strip = frames[0][: frames[0].shape[0] - views_h]
    assert strip.shape[0] > 60  # a strip tall enough for thumbnails, above the caption and views
    grey = (np.abs(strip.astype(int) - TILE_GREY).max(axis=-1) <= 8).sum()
    assert grey > 200  # the thumbnails' grey tiles: the prompt's images are drawn, not only its words


def test_the_bar_chart_has_a_full_title_axis_labels_and_its_legend_outside(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from midas.evaluate.lockstep import episode_record
    from midas.evaluate.results import build_results, plot_groups
    from midas.evaluate.suites import plan

    cells, items = plan("L1", ["T1", "T12"], 2, EVAL_SEED_BASE, 0)
    rows = [episode_record(it, "success" if it.index == 0 else "step limit", "") for it in items]
    results = build_results(cells, rows, {"policy": "oracle", "episodes_per_task": 2}, {})
    seen: list[Figure] = []
    save = Figure.savefig

    def keep(fig: Figure, *args, **kwargs) -> None:
        seen.append(fig)
        fig.canvas.draw()
        save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    paths = plot_groups(results, tmp_path)
    assert [p.name for p in paths] == ["L1.png"] and paths[0].stat().st_size > 5000
    ax = seen[0].axes[0]
    title = ax.get_title(loc="left")
    assert "L1" in title and "placement generalization" in title
    assert "oracle" in title and "2 episodes per task" in title
    assert ax.get_ylabel() and ax.get_xlabel()
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels[0].startswith("T1\n") and "visual" in labels[0] and "sweep" in labels[1]
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1  # right of the axes, over no bar
