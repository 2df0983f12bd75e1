description: Full suite — the released recipe again with seed 1, to measure how far two training runs of one recipe differ (the noise every lever row is judged against)
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35: `midas compare`'s intervals are evaluation noise only (100 episodes per task-level of one policy), but
# the lever rows moved T17 by 30-37 points and T16 by 13-19 with unchanged teacher-forced losses (T17 validation
# loss 0.25-0.30 in all three; the matching at 91-93% in training), and the v8 and v10 releases differed on T17 by
# 33 points. A second seed of the release recipe says how much of such a difference one training run makes alone.
overrides: [seed=1, policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
