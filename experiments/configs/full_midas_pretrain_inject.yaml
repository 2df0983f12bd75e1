description: Full suite — MIDAS w/ Pretrain with the light matching loss and the matched prompt context (policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true), which lifted T16 from 37 to 90 in the recipe sweep
paper_row: null
scale: full
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
