description: Full suite — the released recipe with three times the pretraining (7500 inverse-dynamics steps, as many as fine-tuning, which is unchanged), for the paper's claim that pretraining lifts T10 follow_motion, T9 twist and L4
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35's pretraining lever, beside full_midas_pretrain_inject (its only difference: pretrain.steps). Measured
# first: after the release's 2500 steps its pretraining has not learnt its own task in y (teacher-forced on the
# inverse-dynamics rewrite, `benchmarks/action_accuracy.py <run>/pretrain/final <data> --objective
# inverse_dynamics`: pick y within 5 bins 14-33% on 12 of 13 tasks, pick x 47-100%; docs/results.md), and the paper
# pretrains twice as long as it fine-tunes (103K and 52K steps). Keeps every pretraining checkpoint (keep_last) so the
# accuracy can be read along the way.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true, pretrain.steps=7500,
            log.keep_last=9]
