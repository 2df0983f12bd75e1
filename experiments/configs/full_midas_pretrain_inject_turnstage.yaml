description: Full suite — the released recipe plus the turn stage for T9 twist (the turn's own crop ViT and head trained alone on twist's pictures between pretraining and fine-tuning, the turn handed to the decoder)
paper_row: MIDAS w/ Pretrain
scale: full
# Issue 35's T9 lever, beside full_midas_pretrain_inject. Measured first (docs/policy.md, "A turn stage first"): the
# turn loss inside fine-tuning never left its prior, while trained alone at batch 32 and LR 1e-3 it names 92% of
# held-out pairs by step 2000, and the release fine-tuned on T9 from there scores 88 / 89 / 67 on T9 L1-L3 (98 / 98 /
# 84 on the original VIMA-Bench) against 13 without it. Here the stage sits inside the recipe, on all 13 tasks.
overrides: [policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true,
            policy.turn_features=own, policy.turn_weight=1.0, policy.turn_inject=true, turn.steps=2000]
