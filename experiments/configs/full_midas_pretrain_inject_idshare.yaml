description: Full suite — the released recipe with a quarter of the fine-tuning samples trained on their inverse-dynamics rewrite (the pretraining task kept alive), for T10 follow_motion and L4
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35's second pretraining lever, beside full_midas_pretrain_inject (its only difference:
# finetune.inverse_dynamics_prob). Measured first: teacher-forced on 80 T10 oracle episodes the fine-tuned release
# gets pick y right in 91-95% but the place in 16-22% at step 1, whichever frames the prompt shows: fine-tuning on
# the 13 tasks' own prompts has unlearnt reading the place from the frames, which is all follow_motion asks.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true,
            finetune.inverse_dynamics_prob=0.25]
