description: Long full suite — MIDAS w/ Pretrain, 3000 demonstrations per task, 5000 + 15000 steps (the sweep's lever)
paper_row: MIDAS w/ Pretrain
scale: long
overrides: []
