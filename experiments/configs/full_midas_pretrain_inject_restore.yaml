description: Full suite — the released recipe plus the start-scene lever for T5 rearrange_then_restore (each object's token carries, through a zero-initialised map, its own token from the episode's first observation)
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35's T5 lever on the full suite, beside full_midas_pretrain_inject (its only difference: policy.start_inject,
# docs/policy.md). No auxiliary loss: an object's identity across steps is its slot, given exactly by the data.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true, policy.start_inject=true]
