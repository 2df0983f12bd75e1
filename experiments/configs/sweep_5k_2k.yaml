description: Recipe sweep — MIDAS w/ Pretrain on T5, T9, T16, T17, 5000 demonstrations per task, 500 + 1500 steps
paper_row: null
scale: sweep
overrides: []
