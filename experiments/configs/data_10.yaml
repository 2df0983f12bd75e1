description: Data-size sweep — MIDAS w/ Pretrain on 10% of the training trajectories
paper_row: null
overrides: [data.max_trajectories=300]
