description: Full suite — the released recipe plus the turn lever for T9 twist (a light turn loss on the before/after pictures' crop features, and the predicted turn handed to the after-pictures' tokens)
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35's T9 lever on the full suite, beside full_midas_pretrain_inject (its only difference: the two turn
# switches, docs/policy.md). The weight is the matching loss's light 0.1, the one weight measured for its analogue.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true, policy.turn_weight=0.1, policy.turn_inject=true]
