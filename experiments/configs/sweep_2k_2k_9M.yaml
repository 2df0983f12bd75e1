description: Recipe sweep — MIDAS w/ Pretrain on T5, T9, T16, T17, 2000 demonstrations per task, 500 + 1500 steps, at the 9M preset (the size lever, beside sweep_2k_2k)
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy=9M]
