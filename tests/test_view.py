"""`midas view`: the static results explorer. Some tests read the generated HTML and its embedded data; the
`browser` ones (in the default and the slow suite) load the page in headless Chromium, skipped, saying why, when
/usr/bin/chromium is absent, and one of them reads the released checkpoint's committed full-suite results."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest
from PIL import Image

from midas.contract import EVAL_SEED_BASE, SCENE_VERSION
from midas.evaluate.view import _prompt_picks, build_view, load_runs

sys.path.insert(0, str(Path(__file__).parent))
from chromium import CHROMIUM  # noqa: E402

FULL = Path(__file__).parents[1] / "experiments" / "results" / "full_midas_pretrain_inject"
# In both suites (the `browser` marker); skipped, saying why, where the browser is not installed.
needs_chromium = pytest.mark.skipif(
    not CHROMIUM.is_file(), reason=f"no browser at {CHROMIUM} (apt-get install -y chromium)"
)


def write_run(folder: Path, wins: dict[str, int], episodes: int = 10, policy: str = "oracle", gif: bool = True) -> Path:
    """A results folder from the real builder for L1 T1 and T9: `wins[task]` of `episodes` won (the first ones);
    failures alternate between a step limit and the task's failure condition. Episode 0 of T1 has a GIF."""
    from midas.evaluate.lockstep import episode_record
    from midas.evaluate.results import build_results
    from midas.evaluate.suites import plan

    cells, items = plan("L1", "visual_manipulation,twist", episodes, EVAL_SEED_BASE, 0)
    rows = []
    for it in items:
        won = it.index < wins[it.task]
        outcome = "success" if won else ("step limit" if it.index % 2 else "task failure")
        row = dict(episode_record(it, outcome, "success" if won else f"why {outcome}"), steps=1, step_limit=5)
        if gif and it.task == "visual_manipulation" and it.index == 0:
            row["video"] = "videos/L1_T01_visual_manipulation_10000000.gif"
        rows.append(row)
    settings = {"policy": policy, "partition": "L1", "episodes_per_task": episodes, "backend": "midas",
                "scene_version": SCENE_VERSION, "videos_per_task": 1, "seed_base": EVAL_SEED_BASE,
                "pure_text": False, "step_cap": "oracle max steps + 2", "segmentation": "ground truth"}  # fmt: skip
    doc = build_results(cells, rows, settings, {"episodes": len(rows)})
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps(doc))
    if gif:
        (folder / "videos").mkdir()
        frames = [Image.new("RGB", (40, 20), c) for c in ("red", "blue")]
        frames[0].save(folder / "videos" / "L1_T01_visual_manipulation_10000000.gif", save_all=True,
                       append_images=frames[1:], duration=100)  # fmt: skip
    return folder


def page_data(page: Path) -> dict:
    m = re.search(r'<script id="midas-data" type="application/json">(.*?)</script>', page.read_text(), re.S)
    assert m is not None
    return json.loads(m.group(1).replace("<\\/", "</"))


@pytest.fixture
def two_runs(tmp_path: Path) -> list[Path]:
    return [
        write_run(tmp_path / "good", {"visual_manipulation": 10, "twist": 5}),
        write_run(tmp_path / "bad", {"visual_manipulation": 0, "twist": 4}, policy="random", gif=False),
    ]


def test_page_has_the_table_the_cards_data_prompts_and_gifs(tmp_path: Path, two_runs: list[Path]) -> None:
    page = build_view(two_runs, tmp_path / "site", prompts_per_task=2, progress=lambda _: None)
    text = page.read_text()
    rows = re.findall(r"<tr class='task-row' data-key='([^']+)'", text)
    assert rows == ["L1/T1", "L1/T9"]
    # the reports' cell text and the paper column, then compare's difference, marked where beyond noise
    t1 = text.split("data-key='L1/T1'")[1].split("</tr>")[0]
    assert "<td>100.0 [72.2, 100.0]</td><td>0.0 [0.0, 27.8]</td><td>98.5</td>" in t1
    assert "<td class='beyond-noise' title='beyond noise'>-100.0 ●</td>" in t1
    t9 = text.split("data-key='L1/T9'")[1].split("</tr>")[0]
    assert "<td>-10.0</td>" in t9 and "beyond-noise" not in t9
    assert "<th>Δ bad</th>" in text
    mean = text.split("<td>mean over 2 common tasks</td>")[1].split("</tr>")[0]
    assert mean.startswith("<td>75.0</td><td>20.0</td><td></td><td class='beyond-noise'")  # compare's pooled test
    data = page_data(page)
    assert [r["label"] for r in data["runs"]] == ["good", "bad"]
    t9_eps = data["cells"]["L1/T9"]["runs"][1]["episodes"]
    assert len(t9_eps) == 10 and sum(not e["ok"] for e in t9_eps) == 6
    assert {e["reason"] for e in t9_eps if not e["ok"]} == {"why step limit", "why task failure"}
    # prompts of 2 episodes per task-level, with their images on disk; the GIF copied beside the page
    t1_prompts = data["prompts"]["L1/T1"]
    assert sorted(t1_prompts) == ["0", "1"]  # the one with a GIF, then the first failed (all fail in "bad")
    p = t1_prompts["0"]
    assert "{" in p["text"] and p["dragged"] and p["images"]
    for rel in p["images"].values():
        assert Image.open(page.parent / rel).size[0] > 10
    gif = data["cells"]["L1/T1"]["runs"][0]["episodes"][0]["gif"]
    assert gif == "gifs/0/L1_T01_visual_manipulation_10000000.gif" and (page.parent / gif).is_file()
    assert data["cells"]["L1/T1"]["runs"][1]["episodes"][0]["gif"] == ""


def test_prompt_picks_prefer_gifs_then_failures(tmp_path: Path) -> None:
    runs = load_runs([write_run(tmp_path / "a", {"visual_manipulation": 10, "twist": 7})])
    assert _prompt_picks(runs, "L1/T1", 3) == [0, 1, 2]  # the GIF first, then by index (none failed)
    assert _prompt_picks(runs, "L1/T9", 2) == [7, 8]  # no GIF: the failed ones


def test_one_run_has_no_difference_column_and_zero_prompts_rebuilds_none(tmp_path: Path) -> None:
    run = write_run(tmp_path / "a", {"visual_manipulation": 3, "twist": 3})
    page = build_view([run], tmp_path / "site", prompts_per_task=0, progress=lambda _: None)
    assert "Δ" not in page.read_text() and page_data(page)["prompts"] == {}
    assert "<td>mean over tasks</td><td>30.0</td><td>99.2 (same 2 tasks)</td>" in page.read_text()
    assert not (tmp_path / "site" / "prompts").exists()


def test_another_scene_revision_is_not_rebuilt(tmp_path: Path) -> None:
    run = write_run(tmp_path / "a", {"visual_manipulation": 3, "twist": 3})
    doc = json.loads((run / "results.json").read_text())
    doc["settings"]["scene_version"] = SCENE_VERSION - 1
    (run / "results.json").write_text(json.dumps(doc))
    data = page_data(build_view([run], tmp_path / "site", prompts_per_task=1, progress=lambda _: None))
    assert "scene revision" in data["prompts"]["L1/T1"]["0"]["error"]


def test_cli_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from midas.cli import main

    assert main(["view", str(tmp_path / "missing"), "--out", str(tmp_path / "site")]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "results.json" in err
    assert main(["view", str(tmp_path), "--out", str(tmp_path / "site"), "--prompts", "-1"]) != 0
    assert not (tmp_path / "site").exists()


# -- in a browser ---------------------------------------------------------------------------------------------------
@pytest.fixture
def browser():
    from chromium import Browser

    b = Browser()
    yield b
    b.close()


def _count(b) -> str:
    return b.js("document.querySelector('#episodes .count').textContent")


@pytest.mark.browser
@needs_chromium
def test_browser_filters_images_gifs_and_marked_difference(tmp_path: Path, two_runs: list[Path], browser) -> None:
    page = build_view(two_runs, tmp_path / "site", prompts_per_task=2, progress=lambda _: None)
    browser.goto(page.as_uri())
    assert browser.js("document.querySelector(\"tr[data-key='L1/T1'] td.beyond-noise\").textContent") == "-100.0 ●"
    assert browser.js("document.querySelectorAll('td.beyond-noise').length") == 2  # T1 and the L1 mean
    browser.js("document.querySelector(\"tr[data-key='L1/T9']\").click()")
    assert _count(browser).startswith("showing 10 of 10 episodes")
    browser.js("const c = document.querySelector('input.failed-only'); c.click();")
    assert _count(browser).startswith("showing 6 of 10 episodes (matching per run: good 5, bad 6)")
    options = browser.js("[...document.querySelector('select.reason').options].map(o => o.textContent)")
    assert "task failure: why task failure (5)" in options  # episodes over both runs
    browser.js(
        "const s = document.querySelector('select.reason'); s.value = 'task failure: why task failure';"
        "s.dispatchEvent(new Event('change'));"
    )
    assert _count(browser).startswith("showing 3 of 10")
    dragged = browser.js("[...document.querySelector('select.dragged').options].slice(1).map(o => o.value)")
    assert dragged  # the objects T9 moves in its 2 rebuilt prompts
    browser.js(f"const d = document.querySelector('select.dragged'); d.value = {json.dumps(dragged[0])};"
               "const r = document.querySelector('select.reason'); r.value = ''; r.dispatchEvent(new Event('change'));"
               "d.dispatchEvent(new Event('change'));")  # fmt: skip
    shown = browser.js("[...document.querySelectorAll('.episode')].map(e => e.dataset.index)")
    assert 1 <= len(shown) <= 2 and _count(browser).startswith(f"showing {len(shown)} of 10")
    browser.js("document.querySelector(\"tr[data-key='L1/T1']\").click()")
    wait_images = """Promise.all([...document.querySelectorAll('#episodes img')].map(i => { i.loading = 'eager';
        return i.complete ? 0 : new Promise(r => { i.onload = i.onerror = r; }); }))"""
    browser.js(wait_images)
    loaded = browser.js(
        "[...document.querySelectorAll('#episodes img')].map(i => [i.className, i.naturalWidth > 0, i.src])"
    )
    assert any(c == "gif" and ok for c, ok, _ in loaded), loaded
    assert any(c == "" and ok and src.endswith(".png") for c, ok, src in loaded), loaded
    assert all(ok for _, ok, _ in loaded), loaded
    assert "no GIF" in browser.js("document.querySelector('#episodes').innerText")
    browser.settle(0.3)
    assert browser.errors == []


@pytest.mark.browser
@needs_chromium
@pytest.mark.skipif(not (FULL / "results.json").is_file(), reason=f"no committed results at {FULL}")
def test_browser_on_the_released_full_suite_results(tmp_path: Path, browser) -> None:
    """Every task-level is in the table, and the failure filter of T9 twist lists exactly its failed episodes,
    with the reasons results.json gives."""
    doc = json.loads((FULL / "results.json").read_text())
    page = build_view([FULL], tmp_path / "site", prompts_per_task=1, progress=lambda _: None)
    browser.goto(page.as_uri())
    keys = browser.js("[...document.querySelectorAll('tr.task-row')].map(r => r.dataset.key)")
    assert sorted(keys) == sorted(f"{c['group']}/T{c['task_number']}" for c in doc["tasks"]) and len(keys) == 42
    for level in ("L1", "L2", "L3"):
        failed = [e for e in doc["episodes"] if e["group"] == level and e["task_number"] == 9 and not e["success"]]
        took = browser.js(f"(() => {{ const t = performance.now(); document.querySelector(\"tr[data-key='{level}/T9']\")"
                          ".click(); return performance.now() - t; })()")  # fmt: skip
        assert took < 2000, f"opening {level} T9 took {took:.0f} ms"  # one page of cards, not all 4,200
        browser.js("document.querySelector('input.failed-only').click()")
        assert _count(browser) == f"showing {len(failed)} of 100 episodes"
        while browser.js("!document.querySelector('button.more').hidden"):
            browser.js("document.querySelector('button.more').click()")
        shown = browser.js(
            "[...document.querySelectorAll('.episode')].map(e => [+e.dataset.index, e.querySelector('.reason').textContent])"
        )
        assert shown == [[e["index"], e["reason"]] for e in failed]
    assert browser.errors == []
