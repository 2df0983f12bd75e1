description: "Recipe sweep — sweep_2k_4k with a second decoder layer (policy.n_layers=2, four blocks at the 2M width): is matching the prompt's pictures a question of depth?"
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, pretrain.steps=1000, finetune.steps=3000, policy.n_layers=2]
