description: Recipe sweep — sweep_2k_2k_match with a tenth of the matching loss's weight (policy.match_weight=0.1)
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy.object_activation=gelu, policy.match_weight=0.1]
