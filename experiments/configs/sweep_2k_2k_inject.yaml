description: Recipe sweep — sweep_2k_2k_match plus the matched prompt context on the table's tokens (policy.match_inject=true), which hands the decoder which table object looks like which prompt object
paper_row: null
scale: sweep
overrides: [data.max_trajectories=8000, policy.object_activation=gelu, policy.match_weight=1.0, policy.match_inject=true]
