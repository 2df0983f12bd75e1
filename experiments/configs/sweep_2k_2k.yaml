description: Recipe sweep — MIDAS w/ Pretrain on T5, T9, T16, T17, 2000 demonstrations per task (a seed-major prefix of the 5000), 500 + 1500 steps
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000]
