description: Data-size sweep — MIDAS w/ Pretrain on 100% of the training trajectories
paper_row: null
overrides: [data.max_trajectories=3000]
