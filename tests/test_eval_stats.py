"""Aggregation on hand-made episode rows: Wilson intervals, cell and level summaries, and the written tables."""

from __future__ import annotations

import csv
import io
import json

import pytest

from midas.evaluate.compare import beyond_noise, compare, compare_markdown
from midas.evaluate.results import build_results, csv_text, load_results, markdown, write_outputs
from midas.evaluate.stats import intervals_overlap, two_proportion_z, wilson_interval


@pytest.mark.parametrize(
    "s,n,lo,hi",
    [  # computed by hand from p, z = 1.96: centre (p + z²/2n)/(1 + z²/n), half-width z/(1+z²/n)·sqrt(p(1-p)/n + z²/4n²)
        (8, 10, 0.4902, 0.9433),
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (50, 100, 0.4038, 0.5962),
        (95, 100, 0.8883, 0.9785),
    ],
)
def test_wilson_matches_hand_computed(s: int, n: int, lo: float, hi: float) -> None:
    got = wilson_interval(s, n)
    assert got == pytest.approx((lo, hi), abs=1e-3)


def test_wilson_rejects_impossible_counts() -> None:
    with pytest.raises(ValueError):
        wilson_interval(11, 10)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_two_proportion_z() -> None:
    z, p = two_proportion_z(50, 100, 70, 100)  # pooled 0.6: se = sqrt(.24 * .02) = 0.0693 -> z = 2.887
    assert z == pytest.approx(2.887, abs=1e-3)
    assert p == pytest.approx(0.00389, abs=1e-4)
    assert two_proportion_z(100, 100, 100, 100) == (0.0, 1.0)
    assert intervals_overlap((0.1, 0.3), (0.3, 0.5)) and not intervals_overlap((0.1, 0.2), (0.3, 0.5))


def _row(group: str, task: str, num: int, i: int, success: bool, outcome: str | None = None, reason: str = "") -> dict:
    outcome = outcome or ("success" if success else "step limit")
    return {"group": group, "level": group, "task": task, "task_number": num, "index": i, "seed": 10_000_000 + i,
            "prompt_mode": "original", "success": success, "outcome": outcome, "reason": reason or outcome,
            "steps": 1 if success else 5, "step_limit": 5, "seconds": 0.1, "cpu_seconds": 0.1, "video": ""}  # fmt: skip


def _cell(group: str, task: str, num: int, status: str = "ok") -> dict:
    return {"group": group, "level": group, "task": task, "task_number": num, "prompt_mode": "original", "status": status,
            "reason": "" if status == "ok" else "task not implemented"}  # fmt: skip


SETTINGS = {"policy": "hand", "backend": "midas", "partition": "all", "episodes_per_task": 10, "seed_base": 10_000_000,
            "seeds": "10000000 + i", "step_cap": "max + 2", "segmentation": "ground truth", "pure_text": False,
            "workers": 2, "envs_per_worker": 4, "git_commit": None}  # fmt: skip
TIMING = {"wall_seconds": 1.0, "episodes": 0, "episodes_per_second": None, "worker_crashes": 0}


def hand_results(
    rates: dict[tuple[str, str, int], int], n: int = 10, not_implemented: tuple = (), settings: dict | None = None
) -> dict:
    """Results where cell (group, task, number) has `rates[...]` successes out of `n`."""
    cells, rows = [], []
    for (group, task, num), wins in rates.items():
        cells.append(_cell(group, task, num))
        rows += [_row(group, task, num, i, i < wins) for i in range(n)]
    cells += [_cell(g, t, k, "not implemented") for g, t, k in not_implemented]
    return build_results(cells, rows, settings or SETTINGS, dict(TIMING, episodes=len(rows)))


def test_cell_and_level_aggregation() -> None:
    res = hand_results(
        {("L1", "visual_manipulation", 1): 8, ("L1", "rotate", 3): 10, ("L4", "follow_motion", 10): 0},
        not_implemented=(("L1", "twist", 9),),
    )
    cells = {(c["group"], c["task_number"]): c for c in res["tasks"]}
    t1 = cells[("L1", 1)]
    assert (t1["successes"], t1["episodes"], t1["success_pct"]) == (8, 10, 80.0)
    assert t1["ci95_pct"] == pytest.approx([49.02, 94.33], abs=0.01)
    assert t1["outcomes"] == {"step limit": 2, "success": 8}
    assert t1["paper_pct"] == 98.5 and cells[("L4", 10)]["paper_pct"] == 41.0
    assert cells[("L1", 9)]["status"] == "not implemented" and cells[("L1", 9)]["success_pct"] is None
    levels = {g["group"]: g for g in res["groups"]}
    assert levels["L1"]["mean_success_pct"] == 90.0  # mean of 80 and 100; the unimplemented T9 is left out
    assert (levels["L1"]["tasks_evaluated"], levels["L1"]["tasks_planned"]) == (2, 3)
    assert levels["L1"]["tasks_not_implemented"] == ["T9"]
    assert levels["L1"]["paper_mean_same_tasks_pct"] == pytest.approx((98.5 + 100.0) / 2)
    assert levels["L4"]["mean_success_pct"] == 0.0


def test_level_mean_is_mean_of_task_rates_not_pooled() -> None:
    cells = [_cell("L1", "visual_manipulation", 1), _cell("L1", "rotate", 3)]
    rows = [_row("L1", "visual_manipulation", 1, i, True) for i in range(4)]  # 4/4
    rows += [_row("L1", "rotate", 3, i, i < 1) for i in range(16)]  # 1/16
    res = build_results(cells, rows, SETTINGS, TIMING)
    assert res["groups"][0]["mean_success_pct"] == pytest.approx((100 + 6.25) / 2, abs=0.01)


def test_error_reasons_are_counted() -> None:
    cells = [_cell("L1", "rotate", 3)]
    rows = [_row("L1", "rotate", 3, i, False, "error", "policy.act raised ValueError: boom") for i in range(3)]
    rows.append(_row("L1", "rotate", 3, 3, True))
    c = build_results(cells, rows, SETTINGS, TIMING)["tasks"][0]
    assert c["error_reasons"] == [{"reason": "policy.act raised ValueError: boom", "episodes": 3}]


def test_tables_and_files(tmp_path) -> None:
    res = hand_results({("L1", "visual_manipulation", 1): 8, ("L2", "visual_manipulation", 1): 9, ("L1", "rotate", 3): 10},
                       not_implemented=(("L2", "rotate", 3),))  # fmt: skip
    md = markdown(res)
    assert "| T1 visual_manipulation | 80.0 [49.0, 94.3] | 98.5 | 90.0 [59.6, 98.2] | 98.5 |" in md
    assert "| T3 rotate | 100.0 [72.2, 100.0] | 100.0 | not implemented | 100.0 |" in md
    assert "paper (reference, original VIMA-Bench, 650K demos)" in md and "ground truth" in md
    table = list(csv.DictReader(io.StringIO(csv_text(res))))
    assert [r["task_number"] for r in table] == ["1", "3", ""]
    assert table[0]["L1_success_pct"] == "80.00" and table[0]["L1_paper_pct"] == "98.5"
    assert table[1]["L2_status"] == "not implemented"
    assert table[2]["L1_success_pct"] == "90.00"
    written = write_outputs(res, tmp_path)
    assert {p.name for p in written} >= {"results.json", "results.md", "results.csv", "L1.png", "L2.png"}
    assert (tmp_path / "plots" / "L1.png").read_bytes()[:4] == b"\x89PNG"
    assert load_results(tmp_path)["tasks"] == json.loads((tmp_path / "results.json").read_text())["tasks"]


def test_compare_flags_only_differences_beyond_noise(tmp_path) -> None:
    a = hand_results({("L1", "visual_manipulation", 1): 50, ("L1", "rotate", 3): 50}, n=100)
    b = hand_results({("L1", "visual_manipulation", 1): 75, ("L1", "rotate", 3): 55}, n=100)
    write_outputs(a, tmp_path / "A")
    write_outputs(b, tmp_path / "B")
    for test in ("ztest", "overlap"):
        cmp = compare([tmp_path / "A", tmp_path / "B"], test=test)
        rows = {(r["group"], r["task_number"]): r for r in cmp["rows"]}
        assert rows[("L1", 1)]["diffs"][0] == {"points": 25.0, "beyond_noise": True}
        assert rows[("L1", 3)]["diffs"][0] == {"points": 5.0, "beyond_noise": False}
    mean = next(r for r in cmp["rows"] if r["kind"] == "mean")
    assert mean["runs"][0]["success_pct"] == 50.0 and mean["runs"][1]["success_pct"] == 65.0
    text = compare_markdown(compare([tmp_path / "A", tmp_path / "B"]))
    assert "**+25.0**" in text and "| +5.0 |" in text and "two-proportion z-test" in text


def test_compare_tests_can_disagree_and_warn_on_settings(tmp_path) -> None:
    # 50/100 vs 64/100: z-test p = 0.047 (beyond), but the Wilson intervals [40.4, 59.6] and [54.2, 72.8] overlap.
    assert beyond_noise(50, 100, 64, 100, "ztest") and not beyond_noise(50, 100, 64, 100, "overlap")
    write_outputs(hand_results({("L1", "rotate", 3): 5}), tmp_path / "A")
    write_outputs(
        hand_results({("L1", "rotate", 3): 5}, settings=dict(SETTINGS, episodes_per_task=200)), tmp_path / "B"
    )
    cmp = compare([tmp_path / "A", tmp_path / "B"])
    assert any("episodes_per_task" in w for w in cmp["warnings"])
    with pytest.raises(ValueError):
        compare([tmp_path / "A"])
    with pytest.raises(FileNotFoundError):
        compare([tmp_path / "A", tmp_path / "missing"])
