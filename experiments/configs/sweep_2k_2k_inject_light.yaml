description: Recipe sweep — sweep_2k_2k_match_light (matching loss 0.1, whose crop ViT finds T17's container in 98%) plus the matched prompt context on the table's tokens (policy.match_inject=true)
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
