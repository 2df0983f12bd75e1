"""The MIDAS paper's success rates (%), as a labelled reference column for our tables.

Transcribed from the appendix tables of Li et al., ICML 2024 (spec/midas-paper.tex): the full per-level tables
(row "Our Method w/ Pretrain", 92M, 200 episodes per task), the in-context-learning table (row "Our Method",
T9 and T11 held out from training), the four new tasks (row "Our Method"), and the pure-text table. They were
measured on the original VIMA-Bench with 650K demonstrations, so they frame our numbers; they are never results
of this project."""

from __future__ import annotations

PAPER_LABEL = "paper (reference, original VIMA-Bench, 650K demos)"

# Per-task success rates keyed by result group, then by T-number.
PAPER_TASK_RATES: dict[str, dict[int, float]] = {
    "L1": {1: 98.5, 2: 100.0, 3: 100.0, 4: 99.5, 5: 94.0, 6: 100.0, 7: 100.0, 9: 100.0, 11: 100.0, 12: 94.0,
           15: 95.5, 16: 94.0, 17: 96.5},
    "L2": {1: 98.5, 2: 100.0, 3: 100.0, 4: 99.0, 5: 96.5, 6: 99.5, 7: 100.0, 9: 100.0, 11: 100.0, 12: 95.5,
           15: 95.0, 16: 93.0, 17: 96.0},
    "L3": {1: 98.0, 2: 99.0, 3: 100.0, 4: 99.5, 5: 94.0, 6: 97.5, 7: 99.0, 9: 97.0, 11: 96.5, 15: 95.0,
           16: 47.0, 17: 98.0},
    "L4": {8: 97.5, 10: 41.0, 13: 1.0, 14: 97.0},
    "icl": {9: 26.5, 10: 74.0, 11: 8.0},
    "new": {18: 13.5, 19: 14.5, 20: 22.0, 21: 10.0},
    "text-L1": {1: 100.0, 3: 100.0, 16: 92.0, 17: 97.0},
    "text-L2": {1: 100.0, 3: 99.5, 16: 91.5, 17: 97.0},
    "text-L3": {1: 100.0, 3: 99.5, 16: 91.5, 17: 97.0},
}  # fmt: skip

# The paper's own "Overall" column (its rounding; e.g. ICL overall 36.2 is the paper's figure).
PAPER_GROUP_MEANS: dict[str, float] = {
    "L1": 97.8, "L2": 97.9, "L3": 93.4, "L4": 59.1, "icl": 36.2, "new": 15.0,
}  # fmt: skip

# The paper's comparison rows (Table 1 per level, the ICL table's overall and the new tasks' overall), keyed by the `paper_row` names the
# experiment configs use, for the side-by-side report of `midas experiment report`.
PAPER_ROW_MEANS: dict[str, dict[str, float]] = {
    "VIMA": {"L1": 87.2, "L2": 87.0, "L3": 84.0, "L4": 49.6},
    "Gato OBJ": {"L1": 87.5, "L2": 87.5, "L3": 84.4, "L4": 49.6},
    "MIDAS w/o Pretrain": {"L1": 91.6, "L2": 91.8, "L3": 88.3, "L4": 49.1},
    "MIDAS w/ Pretrain": {"L1": 97.8, "L2": 97.9, "L3": 93.4, "L4": 59.1},
    "MIDAS w/ Masked Pretrain": {"L1": 86.0, "L2": 86.3, "L3": 86.0, "L4": 48.5},
    "MIDAS w/ Encoder-Decoder": {"L1": 91.0, "L2": 90.5, "L3": 87.2, "L4": 69.8},
    "ICL MIDAS": {"icl": 36.2, "new": 15.0},
    "ICL w/o Modified FT": {"icl": 23.3},
    "ICL pretrain only": {"icl": 8.5, "new": 5.3},
    "ICL w/o Pretrain": {"icl": 0.7, "new": 0.1},
    "ICL VIMA": {"new": 0.1},
}  # fmt: skip

# Per-task rates by the `paper_row` names of the experiment configs, where the paper prints a row per task: its main
# row on every level, and the ICL table's rows (its "Our Method" is the ICL MIDAS row; T9 / T10 / T11).
PAPER_ROW_TASK_RATES: dict[str, dict[str, dict[int, float]]] = {
    "MIDAS w/ Pretrain": {g: PAPER_TASK_RATES[g] for g in ("L1", "L2", "L3", "L4")},
    "ICL MIDAS": {g: PAPER_TASK_RATES[g] for g in ("icl", "new")},
    "ICL w/o Modified FT": {"icl": {9: 10.0, 10: 43.5, 11: 16.5}},
    "ICL pretrain only": {"icl": {9: 8.0, 10: 2.0, 11: 15.5}},
    "ICL w/o Pretrain": {"icl": {9: 1.5, 10: 0.5, 11: 0.0}},
}

PAPER_SOURCES: dict[str, str] = {
    "L1": "Table L1 (appendix), MIDAS w/ Pretrain, 92M",
    "L2": "Table L2 (appendix), MIDAS w/ Pretrain, 92M",
    "L3": "Table L3 (appendix), MIDAS w/ Pretrain, 92M",
    "L4": "Table L4 (appendix), MIDAS w/ Pretrain, 92M",
    "icl": "ICL table (Sec. 5), MIDAS with Modified FT, T9/T11 held out of training, edited prompts",
    "new": "New-task table (appendix D), MIDAS, trained on full VIMA-Bench",
    "text-L1": "Pure-text table (appendix E.1), MIDAS with Modified FT",
    "text-L2": "Pure-text table (appendix E.1), MIDAS with Modified FT",
    "text-L3": "Pure-text table (appendix E.1), MIDAS with Modified FT",
}


def paper_rate(group: str, task_number: int) -> float | None:
    """The paper's rate in percent, or None where the paper has no such cell."""
    return PAPER_TASK_RATES.get(group, {}).get(task_number)


def paper_mean(group: str) -> float | None:
    return PAPER_GROUP_MEANS.get(group)
