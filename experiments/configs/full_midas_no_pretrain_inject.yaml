description: Full suite — MIDAS w/o Pretrain with the matched prompt context (the release's switches, fine-tuning only), so the pretraining comparison holds at the released recipe
paper_row: MIDAS w/o Pretrain
scale: full
overrides: [pretrain.enabled=false, policy.object_activation=gelu, policy.match_weight=0.1, policy.match_inject=true]
