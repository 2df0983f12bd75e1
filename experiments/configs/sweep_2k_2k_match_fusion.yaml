description: Recipe sweep — sweep_2k_2k_gelu plus the prompt-to-scene matching loss on the fusion MLP's outputs (policy.match_weight=1.0, policy.match_features=fusion)
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy.object_activation=gelu, policy.match_weight=1.0, policy.match_features=fusion]
