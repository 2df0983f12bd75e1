description: Data-size sweep — MIDAS w/ Pretrain on 50% of the training trajectories
paper_row: null
overrides: [data.max_trajectories=1500]
