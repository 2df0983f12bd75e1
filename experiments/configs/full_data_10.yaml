description: Full suite — data size (Fig. 8), MIDAS w/ Pretrain on the first 2600 training trajectories (10% of the 26,000), same steps
paper_row: null
scale: full
# The dataset order is seed-major, so the prefix holds the 13 tasks in equal shares.
overrides: [data.max_trajectories=2600]
