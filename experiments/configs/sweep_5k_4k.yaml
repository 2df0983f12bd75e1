description: Recipe sweep — MIDAS w/ Pretrain on T5, T9, T16, T17, 5000 demonstrations per task, 1000 + 3000 steps
paper_row: null
scale: sweep
overrides: [pretrain.steps=1000, finetune.steps=3000]
