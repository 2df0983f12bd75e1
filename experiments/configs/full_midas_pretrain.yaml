description: Full suite — MIDAS w/ Pretrain, all 13 training tasks, every level (the paper's Table 1 method)
paper_row: MIDAS w/ Pretrain
scale: full
overrides: []
