description: Full suite — MIDAS w/ Pretrain with the matched prompt context (GELU object MLPs, light matching loss, matched context on the table's tokens)
paper_row: MIDAS w/ Pretrain
scale: full
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
